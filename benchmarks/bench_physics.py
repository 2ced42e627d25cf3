"""In-process physics benchmark: one 10-s simulation, one CCT search to 1 ms, and ANDES's same
10-s classical run (when ANDES is installed) as a ratio measured in the same run.

    python benchmarks/bench_physics.py [--repeat N]

Targets: 10-s run <= 20 ms (>= 500x real time); CCT <= 0.5 s; >= 200x faster than ANDES.
Figures only; nothing is asserted (the machines are shared and noisy: compare ratios).
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from dess.studies.experiments import cct  # noqa: E402
from dess.config.scenario import Scenario  # noqa: E402
from dess.studies.simulate import simulate  # noqa: E402


def timeit(fn, repeat):
    fn()                                     # warm-up (numba compile / cache load)
    ts = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return statistics.median(ts), min(ts)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=10)
    a = ap.parse_args()
    print("dess physics benchmark (median / best of %d, after warm-up)" % a.repeat)
    for ctrl in ("none", "coop"):
        med, best = timeit(lambda: simulate(Scenario(controller=ctrl)), a.repeat)
        print(f"  10-s simulation, {ctrl:5s}: {med * 1e3:7.1f} ms (best {best * 1e3:.1f})  = {10 / med:6.0f}x real time"
              f"   [target <= 20 ms]")
    sim_med, _ = timeit(lambda: simulate(Scenario(controller="none")), a.repeat)
    med, best = timeit(lambda: cct(Scenario(controller="coop"), tol=1e-3), max(3, a.repeat // 3))
    print(f"  CCT search to 1 ms, coop: {med:7.3f} s (best {best:.3f})   [target <= 0.5 s]")
    try:
        sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "validation"))
        from andes_ieee39 import time_10s_run  # noqa: E402
    except Exception as e:  # ANDES not installed, or the validation script missing
        print(f"  ANDES: not measured ({type(e).__name__}: {e})")
        return
    ta = time_10s_run()
    print(f"  ANDES 10-s GENCLS run (same case, same fault): {ta:.2f} s -> dess is {ta / sim_med:.0f}x faster"
          f"   [target >= 200x]")


if __name__ == "__main__":
    main()
