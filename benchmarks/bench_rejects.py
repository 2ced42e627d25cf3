"""Decoder rejects per second: mutated messages of every kind (tests/fuzz.py's recipes) thrown
at dess.runtime.wire.decode; prints rejects/s per kind and for the issue's messages.

    PYTHONPATH=.:tests python3 benchmarks/bench_rejects.py
"""
from __future__ import annotations

import random
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import fuzz  # noqa: E402
from dess.runtime import wire  # noqa: E402

RUN = "bench"


def rate(pairs, decode) -> tuple[float, int]:
    n_rej = 0
    t0 = time.perf_counter()
    for kind, p in pairs:
        try:
            decode(kind, p, run=RUN)
        except wire.WireError:
            n_rej += 1
    return n_rej / (time.perf_counter() - t0), n_rej


def main(n: int = 100_000) -> None:
    rng = random.Random(3)
    for kind in wire.KINDS:
        pairs = []
        while len(pairs) < n:
            r = ([rng.choice(fuzz.OPS) for _ in range(rng.randrange(0, 3))], fuzz.BYTE_OPS,
                 rng.randrange(1 << 30))
            pairs += [(kind, p) for p in fuzz.expand(kind, RUN, r, 500)]
        r_s, n_rej = rate(pairs[:n], wire.decode)
        print(f"{kind:9s} {n_rej:6d} of {n} mutated rejected: {r_s / 1e3:8.1f} k rejects/s")
    burst = fuzz.hostile_burst(RUN, rng, 20_000)
    t0 = time.perf_counter()
    for key, p in burst:
        try:
            wire.decode_key(key, p, run=RUN)
        except wire.WireError:
            pass
    dt = time.perf_counter() - t0
    print(f"hostile burst (decode_key, crafted keys included): {len(burst) / dt / 1e3:8.1f} k/s")
    good = wire.encode("setpoint", {"run": RUN, **fuzz.GOOD["setpoint"]})
    t0 = time.perf_counter()
    for _ in range(n):
        wire.decode("setpoint", good, run=RUN)
    print(f"valid setpoint (for comparison): {n / (time.perf_counter() - t0) / 1e3:8.1f} k "
          f"decodes/s")


if __name__ == "__main__":
    main()
