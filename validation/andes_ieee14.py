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
at h = 1/1200 s (trajectory) and 1/600 s (CCT); stability = 180-deg rotor-angle spread over 5 s.

ANDES after the clearing (``_neighbour_angle_guess``): ANDES's Fault restores the pre-fault algebraic variables as
the Newton guess of the first post-fault step and keeps the bus angles of the fault's end. validation/andes_npcc.py
restores the pre-fault bus angles too (``_restore_angles_too``); on this case that guess is the cause of the failed
CCT search of the last round: near the CCT (0.525 s of fault) the machines have swung 145 deg apart by the clearing,
the pre-fault angles are far from the post-fault root and Newton fails at the clearing instant (TDS stopped at 1.025
s for 0.525 s, spread below 180 deg; the same for a fault at bus 2 with 2-3 opened at 0.3087 s, its CCT region).
The fault end's angles follow the machines; only the faulted bus's angle is meaningless there (V = 0: the seed of
the false root V = 0 that NPCC showed), so it is taken from its neighbours. The event is kept (bus 4, 4-5 opened):
with this guess ANDES converges at every clearing tried, each run's faulted bus is at 0.71-0.75 pu 10 ms after the
clearing (the physical root; below V_PHYSICAL the run is refused), and the 0.1-s trajectory is the old one within
1.4e-5 deg (the same root from another guess).

Measured (2026-12-21): dess within 4e-6 deg of ANDES at t = 0 and 0.008 deg over 5 s (0.1-s clearing); CCT: ANDES
0.5250-0.5251 s, dess 0.5250-0.5251 s (0.1-ms brackets). ANDES runs took 6-18 min each on the loaded 2-core host.

Eigenvalues (``--eig``, tests/data/andes_ieee14_eig.csv): ANDES's EIG per variant of the dyr (EIG_VARIANTS). Two
causes of difference, found here: (1) ieee14's bus-6 machine has P_m0 = 0.3 pu = its TGOV1 V_MIN: the limiter sits
on its bound at the equilibrium; ANDES linearises it inactive, dess's central differences took the mean of the two
sides (the 1-Hz mode 0.2 1/s off); dess now takes the free side (plant_server/detailed/linear.py): variant
no_esst3a within 1e-6. (2) ANDES 2.0's ESST3A computes V_E = |K_P V + j(K_I + K_P X_L) I| as a VarService
(andes/models/exciter/esst3a.py), which its Jacobian holds constant: its EIG leaves out V_E's dependence on V and I
that its TDS has (and dess's linearisation keeps). With K_I = X_L = 0 the ESST3A-only case is within 9e-4, with
ieee14's K_I, X_L 0.04 (the fast exciter modes); in the full variant the slowest modes differ by up to 0.03 1/s.
So "full" is ANDES's linearisation of a slightly different model, not a reference within 1e-3. The reference is
validation/andes_fd_eig.py (the linearisation of ANDES's residual): dess within 1.1e-6 of it with every record. Of
EIG's 0.030 on the ten least-damped modes 1.9e-3 is V_E and 2.9e-2 EIG's reduction of the IEEEST filter with all
constants 0 (a 1 put on the diagonal of its F1_x).

Stored (tests/data/andes_ieee14_full.csv): delta (rad, absolute, slack-bus voltage angle 0 at t = 0) per machine in
the raw's generator order on a 0.01-s grid over 0..5 s; the header names the event and the CCT bracket.

Usage:  python validation/andes_ieee14.py [--no-cct] [--guess S]
        python validation/andes_ieee14.py --eig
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

OUT_DIR = REPO / "tests" / "data"
RAW = AC.ANDES_CASES / "ieee14" / "ieee14.raw"
DYR = AC.ANDES_CASES / "ieee14" / "ieee14.dyr"
FAULT_BUS, TRIP = 4, (4, 5, "1")
T_FAULT, TF, GRID_DT = 0.5, 5.0, 0.01
CLEAR = 0.1
H_STEP, H_CCT = 1.0 / 1200.0, 1.0 / 600.0
CCT_TOL = 1e-4           # width of the CCT bracket, s
V_PHYSICAL = 0.3         # below this the faulted bus 10 ms after the clearing is the false root (V = 0): refused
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


def _neighbour_angle_guess() -> None:
    """The Newton guess of ANDES's first post-fault step (module docstring): ANDES's Fault restores the pre-fault
    algebraic variables but keeps the bus angles of the fault's end, which follow the machines; here the faulted
    bus's angle (undefined at V = 0: the false root's seed) is taken from its neighbours' (the mean of their unit
    phasors, weighted by 1/|z| of the branches). It changes only Newton's starting point. Idempotent."""
    from andes.models.timer import Fault
    if getattr(Fault, "_dess_neighbours", False):
        return
    clear0 = Fault.clear_fault

    def clear_fault(self, is_time):
        action = clear0(self, is_time)
        if action:
            ss = self.system
            y, buses, ln = ss.dae.y, list(ss.Bus.idx.v), ss.Line
            for i in range(self.n):
                if not is_time[i]:
                    continue
                f = buses.index(self.bus.v[i])
                s = 0j
                for k in range(ln.n):
                    a, b = buses.index(ln.bus1.v[k]), buses.index(ln.bus2.v[k])
                    if f in (a, b) and a != b:
                        s += np.exp(1j * y[b if a == f else a]) / abs(complex(ln.r.v[k], ln.x.v[k]))
                y[f] = np.angle(s)
        return action

    Fault.clear_fault, Fault._dess_neighbours = clear_fault, True


def _v_after_clear(ss, t, y, clear: float) -> float | None:
    """The faulted bus's voltage 10 ms after the clearing (None if the run stopped before)."""
    tc = T_FAULT + clear + 0.01
    if t[-1] < tc:
        return None
    return float(y[int(np.searchsorted(t, tc)), ss.Bus.v.a[list(ss.Bus.idx.v).index(FAULT_BUS)]])


def run(clear: float, h: float = H_STEP, tf: float = TF, stop_at_180: bool = False) -> dict:
    AC._quiet_andes()
    AC._CURRENT["name"] = "ieee14"
    _neighbour_angle_guess()
    with tempfile.TemporaryDirectory() as tmp:
        ss = andes.load(str(raw_copy(tmp)), addfile=str(AC._filtered_dyr(DYR, tmp)), setup=False, default_config=True,
                        no_output=True, config_option=AC.andes_options(h, stop_at_180))
        tc = T_FAULT + clear
        ss.add("Fault", dict(idx="F1", bus=FAULT_BUS, tf=T_FAULT, tc=tc, xf=AC.FAULT_XF, rf=0.0))
        ss.add("Toggle", dict(idx="T1", model="Line", dev=AC._line_idx(ss, *TRIP), t=tc))
        ss.setup()
    t_raw, x, y, wall = AC.run_tds(ss, tf)
    v_clear = _v_after_clear(ss, t_raw, y, clear)
    if v_clear is not None and not v_clear > V_PHYSICAL:
        raise RuntimeError(f"ANDES: bus {FAULT_BUS} at {v_clear:.3f} pu 10 ms after the clearing: a false root of the "
                           f"network equations (the fault stays on)")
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
            "max_spread_deg": float(np.nanmax(spread)), "stable": (not sep) and reached >= tf - 1e-9,
            "v_clear": v_clear}


def stable(clear: float) -> bool:
    r = run(clear, H_CCT, stop_at_180=True)
    if r["reached_s"] < TF - 1e-9 and r["max_spread_deg"] < 180:
        raise RuntimeError(f"ANDES TDS (clear {clear:.3f} s) stopped at {r['reached_s']:.3f} s before any loss "
                           f"of synchronism")
    vc = "" if r["v_clear"] is None else f", bus {FAULT_BUS} at {r['v_clear']:.3f} pu 10 ms after the clearing"
    print(f"  clear {clear:.4f} s: {'stable' if r['stable'] else 'unstable'} ({r['max_spread_deg']:.0f} deg{vc})",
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
        f"{CLEAR:g} s by removing the fault and opening line {TRIP[0]}-{TRIP[1]} circuit {TRIP[2]}; Newton guess after "
        f"the clearing: the fault end's bus angles, the faulted bus's from its neighbours (validation/andes_ieee14.py); "
        f"bus {FAULT_BUS} at {res['v_clear']:.3f} pu 10 ms after the clearing. tf={TF:g} s.",
        f"# Integrator: implicit trapezoid, h=1/{round(1 / H_STEP)} s, Newton tol {AC.TDS_TOL:g}; linear "
        f"interpolation to a {GRID_DT:g}-s grid. delta absolute (rad), slack-bus voltage angle 0 at t=0.",
        (f"# CCT bracket (h=1/{round(1 / H_CCT)} s, 180-deg spread over {TF:g} s, {CCT_TOL * 1e3:g}-ms grid): stable "
         f"{bracket[0]:.4f} s, unstable {bracket[1]:.4f} s" if bracket else "# CCT: not searched (--no-cct)"),
        f"# Generated {_dt.date.today().isoformat()} by: {cmd}",
    ]
    path = OUT_DIR / "andes_ieee14_full.csv"
    with open(path, "w", newline="") as fh:
        fh.write("\n".join(hdr) + "\n")
        pd.DataFrame(cols).to_csv(fh, index=False, float_format="%.10g", lineterminator="\n")
    return path


# eigenvalue variants: records removed from the dyr (both sides read the same copy)
EIG_VARIANTS = {"full": (), "no_esst3a": ("ESST3A", "ST2CUT", "IEEEST")}


def variant_dyr(variant: str, folder) -> Path:
    """ieee14.dyr without its Toggle records and the records ``variant`` removes (EIG_VARIANTS)."""
    import re
    recs = [r for r in AC._filtered_dyr(DYR, str(folder)).read_text().split("/") if r.strip()]
    keep = [r for r in recs if not any(re.search(rf"'\s*{m}\s*'", r, re.I) for m in EIG_VARIANTS[variant])]
    out = Path(folder) / f"ieee14_{variant}.dyr"
    out.write_text("/".join(keep) + "/\n")
    return out


def eigenvalues(variant: str) -> np.ndarray:
    AC._quiet_andes()
    AC._CURRENT["name"] = "ieee14"
    with tempfile.TemporaryDirectory() as tmp:
        ss = andes.load(str(raw_copy(tmp)), addfile=str(variant_dyr(variant, tmp)), setup=False, default_config=True,
                        no_output=True, config_option=AC.andes_options(H_STEP))
        ss.setup()
    return AC.eigenvalues_of(ss)


def write_eig(mus: dict, cmd: str) -> Path:
    rows = [(v, z.real, z.imag) for v, mu in mus.items() for z in sorted(mu, key=lambda z: (-z.real, z.imag))]
    hdr = [
        f"# ANDES {andes.__version__} eigenvalues (EIG routine: the state matrix after eliminating the algebraic "
        "variables, at the TDS initialisation) of ieee14/ieee14.raw (switched shunts as fixed shunts, see "
        "validation/andes_ieee14.py) + ieee14.dyr (Toggle records removed), per variant (records removed: "
        + ", ".join(f"{v}: " + ("+".join(EIG_VARIANTS[v]) or "none") for v in mus) + "); loads constant "
        "impedance, power flow NR tol 1e-10, no Q limits. Units 1/s. ANDES adds 3 BusFreq devices (its PSS's "
        "frequency measurement, unused by these stabilisers: eigenvalues -10 and -50 each, no dess counterpart).",
        f"# Generated {_dt.date.today().isoformat()} by: {cmd}",
    ]
    path = OUT_DIR / "andes_ieee14_eig.csv"
    with open(path, "w", newline="") as fh:
        fh.write("\n".join(hdr) + "\n")
        pd.DataFrame(rows, columns=["variant", "real", "imag"]).to_csv(fh, index=False, float_format="%.12g",
                                                                      lineterminator="\n")
    return path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--no-cct", action="store_true")
    ap.add_argument("--guess", type=float, default=None, help="CCT search from [guess - 0.4 ms, guess + 0.4 ms] (default 0.525: dess's CCT)")
    ap.add_argument("--eig", action="store_true", help="only the eigenvalues (tests/data/andes_ieee14_eig.csv)")
    a = ap.parse_args(argv)
    cmd = "python validation/andes_ieee14.py " + " ".join(sys.argv[1:] if argv is None else argv)
    if a.eig:
        mus = {v: eigenvalues(v) for v in EIG_VARIANTS}
        for v, mu in mus.items():
            print(f"ieee14 {v}: {len(mu)} eigenvalues, largest real part {mu.real.max():+.6f} 1/s", flush=True)
        print(f"wrote {write_eig(mus, cmd.strip())}")
        return 0
    res = run(CLEAR)
    if res["delta"] is None:
        raise RuntimeError(f"ANDES stopped at {res['reached_s']:.3f} s")
    print(f"ieee14: ANDES TDS {res['wall_s']:.1f} s wall, max spread {res['max_spread_deg']:.1f} deg", flush=True)
    bracket = None
    if not a.no_cct:
        g = a.guess if a.guess else 0.525
        lo, hi = g - 4 * CCT_TOL, g + 4 * CCT_TOL
        while not stable(lo):
            lo, hi = lo - 2 * (hi - lo), lo
        while stable(hi):
            lo, hi = hi, hi + 2 * (hi - lo)
        lo_k, hi_k = round(lo / CCT_TOL), round(hi / CCT_TOL)
        while hi_k - lo_k > 1:
            mid = (lo_k + hi_k) // 2
            if stable(mid * CCT_TOL):
                lo_k = mid
            else:
                hi_k = mid
        bracket = (lo_k * CCT_TOL, hi_k * CCT_TOL)
    print(f"ieee14: CCT bracket {bracket} -> {write(res, bracket, cmd.strip())}")
    return 0


if __name__ == "__main__":
    os.environ.setdefault("PYTHONPATH", str(REPO))
    sys.exit(main())
