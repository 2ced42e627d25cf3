"""Studies benchmark: the IEEE 39 N-1 screen (classical model, 5-s horizon, four controllers: every
in-service branch faulted at each end and opened), on 1 and on 2 local worker processes; and what
batching scenarios into one compiled-kernel call could gain at most.

    python benchmarks/bench_studies.py [--tol 0.001] [--controllers none,pfl,local,coop] [--jobs 1,2]
                                       [--part screen,batching]

Targets (issue 15): the screen <= 60 s on 2 cores; 2 workers >= 1.7x one. Prints figures only; nothing
is asserted. Each run starts from an empty output folder (no cached points).

Batching (issue 15, "where it pays"): a batched kernel would integrate B scenarios (a bisection's
runs, or one topology's contingencies) in one numba call per sample instead of B calls. It saves
the call's fixed cost (argument unboxing and dispatch), not the arithmetic, which is the same per
scenario; the per-sample Python work of each scenario (events, measurements, agents) stays. The
part ``batching`` measures, in one run: a simulation's wall time, the time inside the kernel, the
kernel's calls, and the fixed cost of one call (a call with zero steps). Upper bound of the gain:
the fixed cost times the calls, over the wall time.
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
    ap.add_argument("--part", default="screen,batching")
    a = ap.parse_args()
    if "batching" in a.part:
        batching_bound(a.tf)
    if "screen" in a.part:
        screen(a)


def batching_bound(tf: float, repeat: int = 7):
    import plant_server.classical as classical
    from dess.studies.simulate import simulate
    kernel = classical.integrate_segment
    acc = {"t": 0.0, "n": 0}

    def timed(*args):
        t = time.perf_counter()
        r = kernel(*args)
        acc["t"] += time.perf_counter() - t
        acc["n"] += 1
        return r
    print(f"Batching bound: one {tf:g}-s simulation (classical, cleared after 150 ms), best of {repeat}")
    for ctrl in ("none", "pfl", "coop"):
        sc = Scenario(tf_s=tf, controller=ctrl, clear_s=0.15)
        simulate(sc)
        best = None
        classical.integrate_segment = timed
        try:
            for _ in range(repeat):
                acc.update(t=0.0, n=0)
                t0 = time.perf_counter()
                simulate(sc)
                w = time.perf_counter() - t0
                if best is None or w < best[0]:
                    best = (w, acc["t"], acc["n"])
        finally:
            classical.integrate_segment = kernel
        # the fixed cost of one call: the same arguments, zero steps
        from plant_server.plant import make_plant
        p = make_plant(sc)
        pr = p.params
        args = (p.delta, p.d_omega, p.delta * 0, pr.Emag, pr.xdp, p.Zre, p.Zim, pr.M, pr.D, pr.Pm, pr.inject,
                pr.v_floor_pu, p.Vre, p.Vim, 0.0, 1e-3, 0, p._t, p._d, p._w, p._pe, p._row)
        n_call = 20000
        t0 = time.perf_counter()
        for _ in range(n_call):
            kernel(*args)
        fixed = (time.perf_counter() - t0) / n_call
        w, k, n = best
        print(f"  {ctrl:5s} run {w * 1e3:6.1f} ms, in the kernel {k * 1e3:5.1f} ms ({k / w:4.0%}) in {n} calls; "
              f"fixed cost of a call {fixed * 1e6:4.1f} us -> batching saves at most {fixed * n / w:5.1%} of a run")


def screen(a):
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
