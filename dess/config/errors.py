"""Errors that the CLI turns into a one-line message and exit code 2."""


class UsageError(Exception):
    """Bad input from the user (file, option, value). Message is one line, no traceback."""


def check_finite(name: str, value: float) -> float:
    import math
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise UsageError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(v):
        raise UsageError(f"{name} must be finite, got {value!r}")
    return v
