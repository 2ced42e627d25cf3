"""The [storage] section of a scenario: the storage device's parameters, declared once with units.

    [storage]                 # defaults: the paper's ideal device (today's numbers exactly)
    p_max_frac = 0.1          # power rating as a fraction of |P_m| (= limit_frac, that name still works)
    p_max_mw = ...            # or a rating in MW (not set: p_max_frac)
    energy_mwh = inf          # usable energy capacity per unit (inf: the paper's assumption)
    soc0 = 0.5                # initial state of charge (fraction of energy_mwh)
    soc_min = 0.1             # discharge stops here ...
    soc_max = 0.9             # ... charge stops here
    efficiency = 1.0          # one-way charge and discharge efficiency
    t_conv_s = 0.0            # converter response: first-order lag from setpoint to power (0: instant)
    ramp_mw_per_s = inf       # rate limit of the power
    [storage.units]           # per-generator overrides by bus, e.g. "33" = { energy_mwh = 20 }

The scenario keeps p_max_frac in its field ``limit_frac`` (the name a `set` event and --limit-frac
use); the section's other keys are kept as given (``Scenario.storage``) and read by
``plant_server.storage``, which owns the device's physics. The bus numbers of [storage.units] are
checked against the case there (this layer has no case).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from dess.config.errors import UsageError


@dataclass(frozen=True)
class Key:
    default: float | None
    unit: str
    help: str
    ok: object                    # test of a value (NaN fails every test)
    must: str                     # the words after "must" in the message
    inf_ok: bool = False          # +inf allowed (an unlimited quantity)


_FRAC = (lambda v: 0.0 <= v <= 1.0, "be a fraction in [0, 1]")
KEYS: dict[str, Key] = {
    "p_max_frac": Key(0.1, "", "power rating as a fraction of |P_m|", lambda v: v >= 0, "not be negative"),
    "p_max_mw": Key(None, "MW", "power rating in MW (not set: p_max_frac)", lambda v: v >= 0, "not be negative"),
    "energy_mwh": Key(math.inf, "MWh", "usable energy capacity (inf: unlimited)", lambda v: v > 0, "be positive",
                      inf_ok=True),
    "soc0": Key(0.5, "", "initial state of charge", *_FRAC),
    "soc_min": Key(0.1, "", "discharge stops at this state of charge", *_FRAC),
    "soc_max": Key(0.9, "", "charge stops at this state of charge", *_FRAC),
    "efficiency": Key(1.0, "", "one-way charge and discharge efficiency", lambda v: 0 < v <= 1, "be in (0, 1]"),
    "t_conv_s": Key(0.0, "s", "converter first-order lag from setpoint to power (0: instant)", lambda v: v >= 0,
                    "not be negative"),
    "ramp_mw_per_s": Key(math.inf, "MW/s", "rate limit of the power (inf: none)", lambda v: v > 0, "be positive",
                         inf_ok=True),
}
SECTION_KEYS = tuple(k for k in KEYS if k != "p_max_frac") + ("units",)   # p_max_frac: Scenario.limit_frac


def value(where: str, name: str, v) -> float | None:
    """One key's value as a float, checked against its declaration (one-line UsageError)."""
    key = KEYS[name]
    label = f"{where}{name}"
    if v is None and key.default is None:
        return None
    if v is None and key.inf_ok:          # JSON (scenario.json) writes inf as null
        return math.inf
    if isinstance(v, bool) or not isinstance(v, (int, float, str)):
        raise UsageError(f"{label} must be a number, got {v!r}")
    try:
        x = float(v)
    except ValueError:
        raise UsageError(f"{label} must be a number, got {v!r}") from None
    if math.isnan(x) or (math.isinf(x) and not (key.inf_ok and x > 0)) or not key.ok(x):
        raise UsageError(f"{label} must {key.must}{' (inf: unlimited)' if key.inf_ok else ''}, got {v!r}")
    return x


def checked(table, limit_frac: float, dt_max_s: float) -> dict:
    """The [storage] table (without p_max_frac) checked and normalised: its keys as floats, ``units``
    as {"bus": {key: float}}. Every unit's merged parameters must be consistent."""
    if table is None:
        return {}
    if not isinstance(table, dict):
        raise UsageError(f"[storage] must be a table of name = value, got {table!r}")
    unknown = sorted(set(table) - set(SECTION_KEYS))
    if unknown:
        raise UsageError(f"unknown [storage] key(s): {', '.join(unknown)} (known: p_max_frac, "
                         f"{', '.join(SECTION_KEYS)})")
    out = {k: value("storage ", k, v) for k, v in table.items() if k != "units"}
    units = table.get("units")
    if units is not None:
        if not isinstance(units, dict):
            raise UsageError(f"[storage.units] must be a table of bus = {{ key = value }}, got {units!r}")
        norm = {}
        for bus, over in units.items():
            try:
                b = int(str(bus).strip())
            except ValueError:
                raise UsageError(f"[storage.units] key {bus!r} is not a generator bus number") from None
            if not isinstance(over, dict):
                raise UsageError(f"[storage.units] {bus} must be a table of key = value, got {over!r}")
            bad = sorted(set(over) - set(KEYS))
            if bad:
                raise UsageError(f"unknown [storage.units] {bus} key(s): {', '.join(bad)} (known: {', '.join(KEYS)})")
            norm[str(b)] = {k: value(f"storage unit {b} ", k, v) for k, v in over.items()}
        if norm:
            out["units"] = norm
    for where, p in [("storage", merged(out, None, limit_frac))] + \
            [(f"storage unit {b}", merged(out, b, limit_frac)) for b in out.get("units", {})]:
        if p["soc_min"] > p["soc_max"]:
            raise UsageError(f"{where}: soc_min {p['soc_min']:g} is above soc_max {p['soc_max']:g}")
        if not p["soc_min"] <= p["soc0"] <= p["soc_max"]:
            raise UsageError(f"{where}: soc0 {p['soc0']:g} is outside [soc_min, soc_max] = "
                             f"[{p['soc_min']:g}, {p['soc_max']:g}]")
        if 0 < p["t_conv_s"] < dt_max_s * (1 - 1e-9):
            raise UsageError(f"{where}: t_conv_s {p['t_conv_s']:g} s is shorter than the integration step "
                             f"dt_max_s {dt_max_s:g} s (0 means instant)")
    return out


def merged(table: dict, bus, limit_frac: float) -> dict:
    """The parameters of the unit at ``bus`` (None: the section's): defaults, then the section,
    then the unit's overrides. A unit's own p_max_mw or p_max_frac replaces the section's rating."""
    p = {k: key.default for k, key in KEYS.items()}
    p["p_max_frac"] = limit_frac
    p.update({k: v for k, v in table.items() if k != "units"})
    over = table.get("units", {}).get(str(bus), {}) if bus is not None else {}
    if "p_max_frac" in over and "p_max_mw" not in over:
        p["p_max_mw"] = None              # the unit's fraction replaces a section-wide MW rating
    p.update(over)
    return p


def ideal(p: dict) -> bool:
    """The paper's device: no state (unlimited energy, instant, no ramp limit)."""
    return math.isinf(p["energy_mwh"]) and p["t_conv_s"] == 0 and math.isinf(p["ramp_mw_per_s"])
