"""Checks of the scenario's composite values (the kinds of dess.config.scenario.Param that are
not plain numbers or text): controller parameter tables, per-bus shares, tripped lines."""
from __future__ import annotations

import math

from dess.config.errors import UsageError
from dess.config.numbers import integer, number


def controller_params(v) -> dict:
    """Controller parameters: names -> numbers, booleans or text (checked against the class by
    agents.plugins)."""
    if v is None:
        return {}
    if not isinstance(v, dict):
        raise UsageError(f"controller params must be a table of name = value, got {v!r}")
    out = {}
    for k, x in v.items():
        if not isinstance(k, str) or not k.isidentifier():
            raise UsageError(f"controller parameter name {k!r} is not an identifier")
        if isinstance(x, float) and not math.isfinite(x):
            raise UsageError(f"controller parameter {k} must be finite, got {x}")
        if not isinstance(x, (bool, int, float, str)):
            raise UsageError(f"controller parameter {k} must be a number, true/false or text, got {x!r}")
        out[k] = x
    return out


def shares(label: str, v) -> dict:
    """{generator bus: share in [0, 1)} (TOML keys are text)."""
    if not isinstance(v, dict):
        raise UsageError(f"{label} must be a table {{bus = share}}, got {v!r}")
    out = {}
    for bus, share in v.items():
        b = number(f"{label} bus", bus if not isinstance(bus, str) else bus.strip(), cast=integer,
                   kind="a bus number")
        out[b] = number(f"{label}[{b}]", share, ok=lambda x: 0 <= x < 1, must="be in [0, 1)")
    return out


def line_pair(l) -> list:
    """A tripped line: [A, B] or [A, B, CKT] (CKT: the circuit id as text, as PSS/E writes it)."""
    if isinstance(l, (list, tuple)) and len(l) in (2, 3):
        try:
            out = [integer(l[0]), integer(l[1])]
        except (TypeError, ValueError):
            out = None
        if out is not None:
            if len(l) == 2:
                return out
            ckt = str(l[2]).strip().strip("'\"").strip() if isinstance(l[2], (str, int)) else ""
            if ckt:
                return out + [ckt]
    raise UsageError(f"a tripped line is a pair of buses and an optional circuit id, got {l!r}")
