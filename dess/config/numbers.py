"""Numbers from the user, checked once: a finite value of the right kind inside its range.

``number`` is the one validator (scenario files and options, link settings, command options);
``positive_float`` / ``nonneg_float`` / ``whole`` wrap it as argparse types (a bad value is
argparse's one-line error, exit 2).
"""
from __future__ import annotations

import argparse
import math

from dess.config.errors import UsageError

# The largest magnitude of a real number from the user (scenario fields, events, links, options):
# none means anything beyond 10^9 in its unit, and larger ones broke what they set (--D 1e150:
# dess eig's LinAlgError traceback, a matrix of inf; --k-p 1e300: a 300-digit spectral radius).
# Integers (seeds, bus numbers) are not bounded by it.
MAX_MAGNITUDE = 1e9

# common ranges: (test, the words after "must")
POSITIVE = (lambda v: v > 0, "be positive")
NONNEG = (lambda v: v >= 0, "not be negative")
PROBABILITY = (lambda v: 0 <= v <= 1, "be a probability in [0, 1]")


def number(name: str, value, *, cast=float, ok=None, must: str = "", kind: str = "a number",
           error: type[Exception] = UsageError):
    """``cast(value)``, finite and (with ``ok``) in range, else ``error`` with one line:
    "{name} must be {kind}", "{name} must be finite" (no ``ok``) or "{name} must {must}"
    (``ok`` given: a non-finite value fails the range too), each with ", got {value!r}".
    A bool is no number (``tf_s = true`` is refused, not read as 1.0)."""
    if isinstance(value, bool):
        raise error(f"{name} must be {kind}, got {value!r}")
    try:
        v = cast(value)
    except (TypeError, ValueError, OverflowError):
        raise error(f"{name} must be {kind}, got {value!r}") from None
    if ok is None:
        if not math.isfinite(v):
            raise error(f"{name} must be finite, got {value!r}")
    elif not (math.isfinite(v) and ok(v)):
        raise error(f"{name} must {must}, got {value!r}")
    if isinstance(v, float) and abs(v) > MAX_MAGNITUDE:
        raise error(f"{name} must be at most {MAX_MAGNITUDE:g} in magnitude, got {value!r}")
    return v


def seed(name: str, value, error: type[Exception] = UsageError) -> int:
    """A random seed: a whole number >= 0 (numpy's SeedSequence takes no negative entropy), else
    ``error`` with one line. The one check of every seed (scenario, links file, attack events)."""
    return number(name, value, cast=integer, ok=lambda v: v >= 0, must="be a whole number >= 0",
                  kind="a whole number >= 0", error=error)


def count_text(n) -> str:
    """A count for a message: 1,000,000 (digits grouped) below 10^15, else 1e+300 (a 300-digit
    number is no one-line message)."""
    return f"{n:,.0f}" if n < 1e15 else f"{float(n):.3g}"


def integer(value) -> int:
    """An int from an int, a whole float or the text of an int; ValueError for anything else
    (a bool, 2.5, "x")."""
    if isinstance(value, bool) or (isinstance(value, float) and not value.is_integer()):
        raise ValueError(value)
    return int(value)


def fraction(value) -> float:
    """A float from a number or its text, or from a fraction written P/Q ("2/60", as --help
    shows the sample period); ValueError otherwise."""
    if isinstance(value, str) and "/" in value:
        p, _, q = value.partition("/")
        q = float(q)
        if q == 0:
            raise ValueError(value)
        return float(p) / q
    if isinstance(value, bool):
        raise ValueError(value)
    return float(value)


def _number_type(name: str, cast, ok, must: str, kind: str = "a number"):
    def conv(s):
        return number(f"--{name}", s, cast=cast, ok=ok, must=must, kind=kind, error=argparse.ArgumentTypeError)
    return conv


# The largest value of a command option (seconds, milliseconds, factors, resolutions): none means
# anything above 10^9, and a larger one broke what it set: --deadline-ms 1e300 crashed the plant
# (OverflowError: a queue wait beyond threading.TIMEOUT_MAX, 9.2e9 s), --connect-timeout 1e300 was
# a Zenoh traceback (its timeout_ms is an integer), 1e12 s hung.
MAX_OPTION = MAX_MAGNITUDE
# local worker processes: a fork-based process pool starts all of them at once (--jobs 100000
# would fork 100,000 interpreters)
JOBS_PER_CORE = 4


def positive_float(name: str):
    return _number_type(name, float, lambda v: 0 < v <= MAX_OPTION, f"be > 0 and at most {MAX_OPTION:g}")


def nonneg_float(name: str):
    return _number_type(name, float, lambda v: 0 <= v <= MAX_OPTION, f"be >= 0 and at most {MAX_OPTION:g}")


def whole(name: str):
    return _number_type(name, int, lambda v: v >= 1, "be >= 1", "a whole number")


def max_jobs() -> int:
    import os
    return JOBS_PER_CORE * (os.cpu_count() or 1)


def jobs(name: str = "jobs"):
    """--jobs N: a whole number from 1 to JOBS_PER_CORE x the machine's cores."""
    n = max_jobs()
    return _number_type(name, int, lambda v: 1 <= v <= n, f"be 1..{n} ({JOBS_PER_CORE} per core)",
                        "a whole number")
