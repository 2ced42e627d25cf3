"""Cost of a case: one 10-s classical run of IEEE 39 (10 machines), WECC 179-bus (29) and NPCC
140-bus (48), in process, with the cost per machine and per bus against IEEE 39.

    python benchmarks/bench_cases.py [--repeat N] [--controller none|local|coop]

Each case: a three-phase fault cleared after 0.1 s by opening one circuit (as the ANDES checks).
Printed: the whole ``simulate`` (plant + agents, after a warm-up: the case, its power flow and
its network factorisations are cached per process, as in a CCT loop), and its split into the
plant's integration (``advance``), the plant's measurements and the agents' steps. The WECC and
NPCC files are read from the installed ANDES. Target: <= 100 ms for NPCC on 2 cores. Figures
only, nothing asserted (shared, noisy machine: compare the ratios of one run).
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import andes  # noqa: E402

from dess.config.scenario import Scenario  # noqa: E402
from dess.studies.simulate import InProcessBus, make_agents, simulate  # noqa: E402
from plant_server.case import case_for  # noqa: E402
from plant_server.plant import make_plant  # noqa: E402
from topology.graph import load_graph  # noqa: E402

AC = Path(andes.__file__).parent / "cases"
CASES = {
    "ieee39": dict(case="ieee39", dyr=None, fault_bus=17, trip=[[16, 17]]),
    "wecc": dict(case=str(AC / "wecc" / "wecc.raw"), dyr=str(AC / "wecc" / "wecc_gencls.dyr"), fault_bus=54,
                 trip=[[54, 57, "1"]]),
    "npcc": dict(case=str(AC / "npcc" / "npcc.raw"), dyr=str(AC / "npcc" / "npcc_full.dyr"), fault_bus=30,
                 trip=[[30, 31, "1"]]),
}


def timeit(fn, repeat):
    fn()
    ts = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return statistics.median(ts)


def split(sc):
    """(construct, measure, agents, advance) seconds of one run, the loop of ``simulate``."""
    t0 = time.perf_counter()
    graph = load_graph(sc.topology)
    plant = make_plant(sc)
    agents = make_agents(sc, graph, plant.n_gen)
    bus = InProcessBus(graph, agents.keys())
    order = sorted(agents)
    tc = time.perf_counter() - t0
    tm = ta = tv = 0.0
    while not plant.done:
        k = plant.k
        a = time.perf_counter()
        meas = plant.measure()
        b = time.perf_counter()
        inbox = bus.deliver(meas, k)
        P = [agents[i].step(inbox[i][0], inbox[i][1], k)[0] for i in order]
        c = time.perf_counter()
        plant.advance(P)
        d = time.perf_counter()
        tm += b - a
        ta += c - b
        tv += d - c
    return tc, tm, ta, tv


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--controller", default="none")
    a = ap.parse_args()
    topo = "none" if a.controller in ("none", "local") else "complete"
    print(f"dess case benchmark: 10-s classical run, controller {a.controller}, median of {a.repeat} after warm-up")
    rows = {}
    for name, c in CASES.items():
        sc = Scenario(case=c["case"], dyr=c["dyr"], fault_bus=c["fault_bus"], trip=c["trip"], controller=a.controller,
                      topology=topo)
        case = case_for(sc)
        med = timeit(lambda: simulate(sc), a.repeat)
        parts = [statistics.median(x) for x in zip(*(split(sc) for _ in range(a.repeat)))]
        rows[name] = (case.n_gen, case.n_bus, med, parts)
    g0, b0, t0, _ = rows["ieee39"]
    print(f"  {'case':7s} {'mach':>4s} {'buses':>5s} {'ms':>8s} {'x ieee39':>8s} {'ms/mach':>8s} {'x':>5s} "
          f"{'ms/bus':>7s} {'x':>5s} | setup   measure agents  advance (ms)")
    for name, (g, b, t, (tc, tm, ta, tv)) in rows.items():
        print(f"  {name:7s} {g:4d} {b:5d} {t * 1e3:8.1f} {t / t0:8.2f} {t * 1e3 / g:8.2f} {(t / g) / (t0 / g0):5.2f} "
              f"{t * 1e3 / b:7.3f} {(t / b) / (t0 / b0):5.2f} | {tc * 1e3:6.1f} {tm * 1e3:7.1f} {ta * 1e3:6.1f} "
              f"{tv * 1e3:7.1f}")
    t_npcc = rows["npcc"][2]
    print(f"  NPCC: {t_npcc * 1e3:.1f} ms   [target <= 100 ms on 2 cores: {'met' if t_npcc <= 0.1 else 'NOT met'}]")


if __name__ == "__main__":
    main()
