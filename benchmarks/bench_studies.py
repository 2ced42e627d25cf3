"""Studies benchmark: the IEEE 39 N-1 screen (classical model, 5-s horizon, four controllers: every
in-service branch faulted at each end and opened), on 1 and on 2 local worker processes.

    python benchmarks/bench_studies.py [--tol 0.001] [--controllers none,pfl,local,coop] [--jobs 1,2]

Targets (issue 15): the screen <= 60 s on 2 cores; 2 workers >= 1.7x one. Prints figures only; nothing
is asserted. Each run starts from an empty output folder (no cached points).
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from dess.config.scenario import Scenario  # noqa: E402
from dess.studies.executors import make_executor  # noqa: E402
from dess.studies.screen import screen_points  # noqa: E402
from dess.studies.study import Compute, run_points  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--tol", type=float, default=1e-3)
    ap.add_argument("--tf", type=float, default=5.0)
    ap.add_argument("--controllers", default="none,pfl,local,coop")
    ap.add_argument("--jobs", default="1,2")
    a = ap.parse_args()
    pts = screen_points(Scenario(tf_s=a.tf), a.controllers.split(","))
    compute = Compute(("cct",), a.tol, 1.0)
    print(f"N-1 screen: {len(pts)} CCT searches ({len(pts) // len(a.controllers.split(','))} contingencies x "
          f"{a.controllers}), classical, {a.tf:g}-s horizon, tol {a.tol:g} s")
    walls, ref = {}, None
    for jobs in (int(j) for j in a.jobs.split(",")):
        ex = make_executor(jobs)
        with tempfile.TemporaryDirectory() as d:
            t0 = time.perf_counter()
            rows, _ = run_points(pts, compute, Path(d), ex)
            wall = time.perf_counter() - t0
        ex.close()
        runs = sum(r.get("runs", 0) for r in rows)
        key = [(r["cct_s"], r["status"]) for r in rows]
        same = "" if ref is None else ("  rows identical to 1 worker" if key == ref else "  ROWS DIFFER")
        ref = ref or key
        walls[jobs] = wall
        print(f"  {jobs} worker{'s' if jobs > 1 else ' '}: {wall:6.1f} s  {len(rows) / wall:6.1f} CCT searches/s  "
              f"{runs / wall:7.1f} simulations/s{same}")
    if 1 in walls and 2 in walls:
        print(f"  speed-up of 2 workers over 1: {walls[1] / walls[2]:.2f}x")


if __name__ == "__main__":
    main()
