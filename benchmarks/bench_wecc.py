"""WECC 179-bus, 29 machines: a 10-s detailed run with every record of wecc_full.dyr (GENROU with saturation,
EXST1, ESDC2A, ESST3A, ST2CUT, IEEEST, IEEEG1; the scenario of validation/andes_wecc.py) against the classical run
of the same case (the same raw and dyr, ``--model classical``: x'd, H, D of the GENROU records), same event (fault
at bus 75 at 0.5 s, cleared after 0.1 s with 68-75:1 opened), controller none, in-process ``simulate``.

    python benchmarks/bench_wecc.py [--repeat N]

The two are run alternately (detailed, classical, detailed, ...) after a warm-up, and timed in process CPU time
(time.process_time: the host is shared), best of N each; the ratio is printed. Target (issue 24): <= 5x.
Figures only; nothing is asserted.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "validation"))

from dess.studies.simulate import simulate  # noqa: E402


def scenarios(folder):
    import andes_wecc as AW
    det = AW.dess_scenario(folder, tf=10.0)
    cls = det.replace(model="classical", pss="none", governor=False)
    return det, cls


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=5)
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        det, cls = scenarios(tmp)
        simulate(det)
        simulate(cls)                               # warm-up (numba compile / cache load)
        best = {"detailed": [], "classical": []}
        for _ in range(a.repeat):
            for name, sc in (("detailed", det), ("classical", cls)):
                t = time.process_time()
                simulate(sc)
                best[name].append(time.process_time() - t)
    d, c = min(best["detailed"]), min(best["classical"])
    print(f"WECC 179-bus, 29 machines, 10-s run, controller none, best of {a.repeat} alternated (CPU s):")
    print(f"  classical (GENCLS from the GENROU records):                  {c * 1e3:8.1f} ms")
    print(f"  detailed, every record of wecc_full.dyr (--strict):           {d * 1e3:8.1f} ms")
    print(f"  ratio detailed / classical: {d / c:.2f}x   [target <= 5x]")
    return 0


if __name__ == "__main__":
    sys.exit(main())
