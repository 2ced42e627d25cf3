"""Decode of a setpoint and a meas: the generated fast path of dess.runtime.wire.check vs the
plain full check (the table-driven per-field checks). Prints both and the ratio.

    python3 benchmarks/bench_wire.py
"""
from __future__ import annotations

import timeit

from dess.runtime import wire

RUN = "bench"
MSGS = {
    "meas": {"run": RUN, "k": 1234, "t": 41.13, "i": 4, "d_omega": 0.0123, "P_e": 6.5,
             "P_m": 6.4},
    "setpoint": {"run": RUN, "k": 1234, "t": 41.13, "i": 4, "P_s": -0.25, "saturated": False,
                 "rejected": 0, "used": {"3": 1234, "5": 1234, "4": 1234}},
}


def full_check(kind, payload):
    """decode without the fast path: msgpack, then wire.check's full per-field checks."""
    fast = wire._FAST.pop(kind)
    try:
        return wire.decode(kind, payload, run=RUN)
    finally:
        wire._FAST[kind] = fast


def main(n: int = 200_000) -> None:
    for kind, msg in MSGS.items():
        payload = wire.encode(kind, msg)
        assert wire.decode(kind, payload, run=RUN) == full_check(kind, payload)
        fast = min(timeit.repeat(lambda: wire.decode(kind, payload, run=RUN), number=n,
                                 repeat=5)) / n
        fast_fn = wire._FAST.pop(kind)
        try:
            full = min(timeit.repeat(lambda: wire.decode(kind, payload, run=RUN), number=n,
                                     repeat=5)) / n
        finally:
            wire._FAST[kind] = fast_fn
        print(f"{kind:9s} decode: fast path {fast * 1e6:6.3f} us, full check "
              f"{full * 1e6:6.3f} us, ratio {full / fast:4.2f}x")


if __name__ == "__main__":
    main()
