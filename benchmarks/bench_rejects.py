"""Decoder rejects per second: mutated messages of every kind (tests/fuzz.py's recipes) thrown
at dess.runtime.wire.decode; prints rejects/s per kind and for the issue's messages.

    PYTHONPATH=.:tests python3 benchmarks/bench_rejects.py
    PYTHONPATH=.:tests python3 benchmarks/bench_rejects.py --acl [PAIRS]

``--acl``: the cost of counting the hub's ACL drops and refused sessions (on by default,
dess.runtime.acl_log): lockstep ``dess run`` steps/s with and without ``--no-acl-count``,
alternated PAIRS times (default 3), medians.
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


def acl_cost(pairs: int = 3, tf: str = "20") -> None:
    import json
    import statistics
    import subprocess
    import tempfile
    rates: dict[str, list[float]] = {"counted": [], "not counted": []}
    with tempfile.TemporaryDirectory() as d:
        for n in range(pairs):
            for what, extra in (("counted", []), ("not counted", ["--no-acl-count"])):
                r = subprocess.run([sys.executable, "-m", "dess.cli", "run", "--tf", tf, "--run",
                                    f"b{n}{len(extra)}", "--logs", d, "--no-fig", "--quiet",
                                    "--json", *extra], capture_output=True, text=True)
                s = json.loads(r.stdout)
                rates[what].append(s["steps_per_s"])
                print(f"{what:12s} {s['steps_per_s']:7.1f} steps/s", flush=True)
    a, b = (statistics.median(rates[k]) for k in ("counted", "not counted"))
    print(f"median: counted {a:.1f}, not counted {b:.1f} steps/s: cost {100 * (1 - a / b):+.1f} %")


if __name__ == "__main__":
    if "--acl" in sys.argv:
        rest = [x for x in sys.argv[1:] if x != "--acl"]
        acl_cost(int(rest[0]) if rest else 3)
    else:
        main()
