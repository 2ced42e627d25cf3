"""Detailed-model benchmark: one 10-s run of the detailed IEEE 39-bus model (GENROU + static exciter,
the paper's bus-17 fault), one of NPCC 140-bus with its dyr models (48 machines), a CCT search, and ANDES's same 10-s run (GENROU + ESST1A set up as our static exciter,
validation/andes_genrou.py) as a ratio measured in the same process.

    python benchmarks/bench_detailed.py [--repeat N] [--no-andes] [--andes-h 1/1200,1/480]

Target: the detailed 10-s run >= 50x faster than ANDES's. Figures only; nothing is asserted.
ANDES is timed with the reference settings of the comparison (implicit trapezoid, fixed h = 1/1200 s, Newton
tol 1e-8) and, for a like-for-like step, at h = 1/480 s (our RK4 step) with ANDES's default tol 1e-4.
"""
from __future__ import annotations

import argparse
import sys
from fractions import Fraction
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from dess.studies.experiments import cct  # noqa: E402
from dess.config.scenario import Scenario  # noqa: E402
from dess.studies.simulate import simulate  # noqa: E402
from plant_server.detailed import DT_MAX, DetailedPlant  # noqa: E402
sys.path.insert(0, str(ROOT / "benchmarks"))
from bench_physics import timeit  # noqa: E402  (one timing helper for all benchmarks)




def npcc_scenario():
    """The NPCC detailed scenario of validation/andes_npcc.py (full models), or None without ANDES's case files."""
    try:
        sys.path.insert(0, str(ROOT / "validation"))
        import andes_npcc
    except Exception as e:  # ANDES not installed
        print(f"  NPCC: not measured ({type(e).__name__}: {e})")
        return None
    return andes_npcc.dess_scenario("full", andes_npcc.CLEAR["full"], tf=10.0)


def plant_only(sc):
    p = DetailedPlant(sc)
    z = np.zeros(p.n_gen)
    while not p.done:
        p.advance(z)
    return p.result()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=10)
    ap.add_argument("--no-andes", action="store_true")
    ap.add_argument("--andes-h", default="1/1200,1/480")
    a = ap.parse_args()
    base = Scenario(model="detailed")
    print(f"dess detailed-model benchmark (median / best of {a.repeat}, after warm-up; RK4 step <= 1/{round(1 / DT_MAX)} s)")
    res = {}
    for label, fn in [
        ("plant only, GENROU+SEXS, PSS off", lambda: plant_only(base.replace(controller="none"))),
        ("plant only, GENROU+SEXS, PSS4B  ", lambda: plant_only(base.replace(controller="pss"))),
        ("simulate, coop, PSS off         ", lambda: simulate(base.replace(controller="coop"))),
        ("simulate, coop, PSS4B           ", lambda: simulate(base.replace(controller="coop", pss="pss4b"))),
        ("plant only, two-axis+DC1A       ", lambda: plant_only(base.replace(controller="none", machine="twoaxis",
                                                                               exciter="dc1a"))),
    ]:
        med, best = timeit(fn, a.repeat)
        res[label.strip()] = med
        print(f"  10-s run, {label}: {med * 1e3:7.1f} ms (best {best * 1e3:.1f}) = {10 / med:5.0f}x real time")
    npcc = npcc_scenario()
    if npcc is not None:     # NPCC 140-bus, 48 machines, every model from npcc_full.dyr (validation/andes_npcc.py)
        med, best = timeit(lambda: plant_only(npcc), a.repeat)
        ieee = res["plant only, GENROU+SEXS, PSS off"]
        print(f"  10-s run, NPCC 48 machines (27 GENROU + 21 GENCLS, 24 IEEEX1, 29 TGOV1), plant only: "
              f"{med * 1e3:7.1f} ms (best {best * 1e3:.1f}) = {10 / med:5.0f}x real time; per machine "
              f"{med / 48 * 1e3:.2f} ms vs IEEE 39 {ieee / 10 * 1e3:.2f} ms ({med / 48 / (ieee / 10):.2f}x)")
    med, best = timeit(lambda: cct(base.replace(controller="pss"), tol=1e-3), max(2, a.repeat // 5))
    print(f"  CCT search to 1 ms, MB-PSS: {med:6.2f} s (best {best:.2f})")
    if a.no_andes:
        return 0
    try:
        sys.path.insert(0, str(ROOT / "validation"))
        from andes_genrou import time_10s_run  # noqa: E402
    except Exception as e:  # ANDES not installed
        print(f"  ANDES: not measured ({type(e).__name__}: {e})")
        return 0
    ours = res["plant only, GENROU+SEXS, PSS off"]
    for hs in a.andes_h.split(","):
        h = float(Fraction(hs))
        tol = 1e-8 if h < 1 / 1000 else 1e-4
        w, t_end = time_10s_run(exciter="esst1a", h=h, tol=tol, partial=True)
        note = "" if t_end >= 10.0 - 1e-9 else f" (stopped at t = {t_end:.2f} s: Newton failure after the loss of " \
                                                "synchronism; wall time scaled to 10 s)"
        w10 = w * 10.0 / max(t_end, 1e-9)
        print(f"  ANDES 2.0 same 10-s run (GENROU+ESST1A, trapezoid h = {hs} s, tol {tol:g}): {w10:7.2f} s{note} "
              f"-> dess detailed is {w10 / ours:6.0f}x faster   [target >= 50x]")
    return 0


if __name__ == "__main__":
    sys.exit(main())
