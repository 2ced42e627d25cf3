"""argparse types for numbers with a range: a bad value is argparse's one-line error, exit 2."""
from __future__ import annotations

import argparse
import math


def _number_type(name: str, cast, ok, what: str, kind: str = "a number"):
    def conv(s):
        try:
            v = cast(s)
        except ValueError:
            raise argparse.ArgumentTypeError(f"--{name} must be {kind}, got {s!r}") from None
        if not (math.isfinite(v) and ok(v)):
            raise argparse.ArgumentTypeError(f"--{name} must be {what}, got {s!r}")
        return v
    return conv


def positive_float(name: str):
    return _number_type(name, float, lambda v: v > 0, "> 0")


def nonneg_float(name: str):
    return _number_type(name, float, lambda v: v >= 0, ">= 0")


def whole(name: str):
    return _number_type(name, int, lambda v: v >= 1, ">= 1", "a whole number")
