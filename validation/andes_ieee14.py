"""ANDES reference for the dess detailed model on IEEE 14 with every record of its dyr.

The case files are ANDES's own (``andes/cases/ieee14/ieee14.raw`` + ``ieee14.dyr``: 5 GENROU with saturation,
4 ESST3A, 1 EXST1, 2 ST2CUT, 1 IEEEST (electrical-power input), 3 TGOV1, 2 IEEEG1), read from the installed ANDES
(GPL-3: not copied); the dyr's two Toggle records (ANDES's disturbance records) are removed (as
validation/andes_cases.py). dess reads the same files (``--pss pss1a`` = the file's stabilisers, ``--governor``).

The raw is read from a copy (``raw_copy``) whose two switched shunts (buses 9 and 14, BINIT 19 and 15 Mvar) are
written as fixed shunts of the same susceptance, read so by both: ANDES holds a switched shunt at BINIT anyway,
and dess's psse_raw.py reads the v32 switched-shunt record wrong today (RMPCT for BINIT, issue 21: bus 14 at
1.336 pu; another engineer's fix). With that fix merged the as-shipped raw gives the same network.

Both sides: power flow NR tol 1e-10, no Q limits; loads constant impedance in the TDS; a three-phase fault (rf = 0,
xf = 1e-8 pu) at bus FAULT_BUS at t = 0.5 s, cleared after CLEAR s with line TRIP opened; ANDES implicit trapezoid
at h = 1/1200 s (trajectory) and 1/600 s (CCT), the pre-fault bus angles as the Newton guess after the clearing
(validation/andes_npcc.py's ``_restore_angles_too``); stability = 180-deg rotor-angle spread over 5 s.

Measured (2026-12-21): dess within 4e-6 deg of ANDES at t = 0 and 0.008 deg over 5 s (0.1-s clearing). The CCT
search does not work with this event: dess's CCT is 0.5250-0.5251 s, and ANDES's Newton fails at the clearing
instant for 0.525 and 0.526 s (TDS stops at 1.025 / 1.026 s, spread below 180 deg), so ANDES decides no bracket
there; the stored file has none (--no-cct). Each ANDES run took 6-8 min on the loaded 2-core host.

Stored (tests/data/andes_ieee14_full.csv): delta (rad, absolute, slack-bus voltage angle 0 at t = 0) per machine in
the raw's generator order on a 0.01-s grid over 0..5 s; the header names the event and the CCT bracket.

Usage:  python validation/andes_ieee14.py [--no-cct] [--guess S]
"""
from __future__ import annotations

import argparse
import datetime as _dt
import os
import sys
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(REPO))

import andes  # noqa: E402

import andes_cases as AC  # noqa: E402
import andes_npcc as AN  # noqa: E402

OUT_DIR = REPO / "tests" / "data"
RAW = AC.ANDES_CASES / "ieee14" / "ieee14.raw"
DYR = AC.ANDES_CASES / "ieee14" / "ieee14.dyr"
FAULT_BUS, TRIP = 4, (4, 5, "1")
T_FAULT, TF, GRID_DT = 0.5, 5.0, 0.01
CLEAR = 0.1
H_STEP, H_CCT = 1.0 / 1200.0, 1.0 / 600.0
AC.CASES["ieee14"] = dict(raw="ieee14/ieee14.raw", dyr="ieee14/ieee14.dyr", fault_bus=FAULT_BUS, trip=TRIP,
                          clear=CLEAR)


def raw_copy(folder) -> Path:
    """ieee14.raw with its switched shunts written as fixed shunts (module docstring)."""
    lines = RAW.read_text().splitlines()
    i_fix = next(i for i, ln in enumerate(lines) if "End of Load data" in ln)
    i_sw = next(i for i, ln in enumerate(lines) if "Begin Switched shunt data" in ln)
    i_end = next(i for i, ln in enumerate(lines) if "End of Switched shunt data" in ln)
    fixed = []
    for ln in lines[i_sw + 1:i_end]:
        f = [x.strip() for x in ln.split(",")]
        fixed.append(f"    {f[0]},'1 ',1,     0.000,    {float(f[9]):.3f}")     # I, ID, STATUS, GL, BL = BINIT
    out = lines[:i_fix + 1] + fixed + lines[i_fix + 1:i_sw + 1] + lines[i_end:]
    p = Path(folder) / "ieee14_fixed_shunts.raw"
    p.write_text("\n".join(out) + "\n")
    return p


def run(clear: float, h: float = H_STEP, tf: float = TF, stop_at_180: bool = False) -> dict:
    AC._quiet_andes()
    AC._CURRENT["name"] = "ieee14"
    AN._restore_angles_too()
    with tempfile.TemporaryDirectory() as tmp:
        ss = andes.load(str(raw_copy(tmp)), addfile=str(AC._filtered_dyr(DYR, tmp)), setup=False, default_config=True,
                        no_output=True, config_option=AC.andes_options(h, stop_at_180))
        tc = T_FAULT + clear
        ss.add("Fault", dict(idx="F1", bus=FAULT_BUS, tf=T_FAULT, tc=tc, xf=AC.FAULT_XF, rf=0.0))
        ss.add("Toggle", dict(idx="T1", model="Line", dev=AC._line_idx(ss, *TRIP), t=tc))
        ss.setup()
    t_raw, x, y, wall = AC.run_tds(ss, tf)
    from plant_server.cases.psse_raw import read_raw
    with tempfile.TemporaryDirectory() as tmp:
        case = read_raw(raw_copy(tmp))
    where = {}
    g = ss.GENROU
    for k in range(g.n):
        for mdl in (ss.PV, ss.Slack):
            ids = list(mdl.idx.v)
            if g.gen.v[k] in ids:
                j = ids.index(g.gen.v[k])
                where[(int(mdl.bus.v[j]), str(mdl.subidx.v[j]).strip())] = int(g.delta.a[k])
    d = x[:, [where[gid] for gid in case.gen_ids]]
    spread = np.degrees(d.max(axis=1) - d.min(axis=1))
    reached = float(t_raw[-1])
    sep = bool(np.any(~np.isfinite(spread)) or np.nanmax(spread) >= 180)
    t = np.round(np.arange(int(round(tf / GRID_DT)) + 1) * GRID_DT, 10)
    grid = AC._to_grid(t_raw, d, t) if reached >= tf - 1e-9 else None
    return {"t": t, "delta": grid, "wall_s": wall, "reached_s": reached, "gen_ids": case.gen_ids,
            "max_spread_deg": float(np.nanmax(spread)), "stable": (not sep) and reached >= tf - 1e-9}


def stable(clear: float) -> bool:
    r = run(clear, H_CCT, stop_at_180=True)
    if r["reached_s"] < TF - 1e-9 and r["max_spread_deg"] < 180:
        raise RuntimeError(f"ANDES TDS (clear {clear:.3f} s) stopped at {r['reached_s']:.3f} s before any loss "
                           f"of synchronism")
    print(f"  clear {clear:.3f} s: {'stable' if r['stable'] else 'unstable'} ({r['max_spread_deg']:.0f} deg)",
          flush=True)
    return r["stable"]


def write(res: dict, bracket, cmd: str) -> Path:
    cols = {"t_s": res["t"]}
    for j, (b, m) in enumerate(res["gen_ids"]):
        cols[f"delta_{b}_{m}_rad"] = res["delta"][:, j]
    hdr = [
        f"# ANDES {andes.__version__} reference for the dess detailed model: ieee14/ieee14.raw (switched shunts at buses 9, 14 written "
        "as fixed shunts of their BINIT, see validation/andes_ieee14.py) + ieee14.dyr from the ANDES package, every record (Toggle records removed): 5 GENROU with saturation, 4 ESST3A, 1 EXST1, 2 ST2CUT, "
        "1 IEEEST, 3 TGOV1, 2 IEEEG1; loads constant impedance in TDS (p2z=q2z=1), power flow NR tol 1e-10, no Q "
        "limits.",
        f"# Event: 3-phase fault at bus {FAULT_BUS} (rf=0, xf={AC.FAULT_XF:g} pu) at t={T_FAULT:g} s, cleared after "
        f"{CLEAR:g} s by removing the fault and opening line {TRIP[0]}-{TRIP[1]} circuit {TRIP[2]}; pre-fault bus "
        f"angles as the Newton guess after the clearing. tf={TF:g} s.",
        f"# Integrator: implicit trapezoid, h=1/{round(1 / H_STEP)} s, Newton tol {AC.TDS_TOL:g}; linear "
        f"interpolation to a {GRID_DT:g}-s grid. delta absolute (rad), slack-bus voltage angle 0 at t=0.",
        (f"# CCT bracket (h=1/{round(1 / H_CCT)} s, 180-deg spread over {TF:g} s, 1-ms grid): stable "
         f"{bracket[0]:.4f} s, unstable {bracket[1]:.4f} s" if bracket else "# CCT: not searched (--no-cct)"),
        f"# Generated {_dt.date.today().isoformat()} by: {cmd}",
    ]
    path = OUT_DIR / "andes_ieee14_full.csv"
    with open(path, "w", newline="") as fh:
        fh.write("\n".join(hdr) + "\n")
        pd.DataFrame(cols).to_csv(fh, index=False, float_format="%.10g", lineterminator="\n")
    return path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--no-cct", action="store_true")
    ap.add_argument("--guess", type=float, default=None, help="CCT search in [guess - 4 ms, guess + 4 ms]")
    a = ap.parse_args(argv)
    cmd = "python validation/andes_ieee14.py " + " ".join(sys.argv[1:] if argv is None else argv)
    res = run(CLEAR)
    if res["delta"] is None:
        raise RuntimeError(f"ANDES stopped at {res['reached_s']:.3f} s")
    print(f"ieee14: ANDES TDS {res['wall_s']:.1f} s wall, max spread {res['max_spread_deg']:.1f} deg", flush=True)
    bracket = None
    if not a.no_cct:
        lo, hi = (a.guess - 0.004, a.guess + 0.004) if a.guess else (0.15, 0.4)
        while not stable(lo):
            lo, hi = max(0.01, lo - 2 * (hi - lo)), lo
        while stable(hi):
            lo, hi = hi, hi + 2 * (hi - lo)
        lo_k, hi_k = round(lo * 1e3), round(hi * 1e3)
        while hi_k - lo_k > 1:
            mid = (lo_k + hi_k) // 2
            if stable(mid * 1e-3):
                lo_k = mid
            else:
                hi_k = mid
        bracket = (lo_k * 1e-3, hi_k * 1e-3)
    print(f"ieee14: CCT bracket {bracket} -> {write(res, bracket, cmd.strip())}")
    return 0


if __name__ == "__main__":
    os.environ.setdefault("PYTHONPATH", str(REPO))
    sys.exit(main())
