"""ANDES references for PSS/E cases read by dess: Kundur two-area and WECC 179-bus, classical.

The case files are ANDES's own (``andes/cases/kundur/kundur.raw`` + ``kundur_gencls.dyr``,
``andes/cases/wecc/wecc.raw`` + ``wecc_gencls.dyr``), read from the installed ANDES (GPL-3: we
do not copy them into the repository). dess reads the same files with plant_server.cases.

Model (as dess's classical plant):
  * ANDES reads the raw and dyr itself (``andes.load(raw, addfile=dyr)``); the dyr's Toggle
    records (ANDES's disturbance records) are removed first (a filtered copy in a temporary
    folder); GENCLS with the file's H, D and x'd = the raw ZSORCE X on the machine base;
  * power flow: ANDES Newton-Raphson, tol 1e-10, no Q limits (PV.pv2pq = 0), constant-power
    loads in the power flow (PQ.pq2z = 0);
  * loads: 100 % constant impedance in the TDS (PQ.p2z = q2z = 1) at the power-flow voltage;
  * event: three-phase fault (rf = 0, xf = 1e-8 pu) at ``t_fault`` = 0.5 s, removed at
    t_fault + clear together with a Toggle opening one circuit of a line;
  * integration: implicit trapezoid, fixed step h = 1/1200 s (trajectories) and 1/600 s (the
    CCT bisection, as for IEEE 39), Newton tol 1e-8, up to 50 iterations; no stop criterion:
    stability is the 180-degree spread of the rotor angles over 5 s, judged here (a run ANDES
    cannot finish counts as unstable only if the spread had passed 180 deg before it stopped;
    otherwise the script stops: stability undecided).

Stored (tests/data/andes_<case>_gencls.csv): rotor angles delta (rad, absolute, in the
synchronous frame whose origin is the slack-bus voltage angle at t = 0) and omega (pu) on a
0.01-s grid, 0..5 s; the header names the event and the CCT bracket [stable, unstable] found
with 1-ms resolution.

Power flows (tests/data/andes_cases_pflow.csv): ANDES's Newton-Raphson (tol 1e-10, no Q limits,
constant-power loads) on the raw files (v32 Kundur, WECC, NPCC; v33 ieee39.raw) and the MATPOWER
cases ANDES ships (case5, case14, case118, case300): Vm, Va per bus.

Usage:  python validation/andes_cases.py [kundur] [wecc]      (both by default)
        python validation/andes_cases.py --pflow              (the power flows only)
"""
from __future__ import annotations

import argparse
import datetime as _dt
import logging
import os
import re
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

import andes

REPO = Path(__file__).resolve().parents[1]
OUT_DIR = REPO / "tests" / "data"
ANDES_CASES = Path(andes.__file__).parent / "cases"

H_STEP = 1.0 / 1200.0
H_CCT = 1.0 / 600.0
TDS_TOL = 1e-8
FAULT_XF = 1e-8
T_FAULT = 0.5
TF = 5.0
GRID_DT = 0.01

# case -> raw, dyr, fault bus, tripped circuit (bus, bus, ckt), clearing time of the trajectory
CASES = {
    "kundur": dict(raw="kundur/kundur.raw", dyr="kundur/kundur_gencls.dyr", fault_bus=7, trip=(7, 8, "1"),
                   clear=0.1),
    "wecc": dict(raw="wecc/wecc.raw", dyr="wecc/wecc_gencls.dyr", fault_bus=75, trip=(68, 75, "1"), clear=0.1),
}


def case_paths(name: str) -> tuple[Path, Path]:
    c = CASES[name]
    return ANDES_CASES / c["raw"], ANDES_CASES / c["dyr"]


def andes_options(h: float, stop_at_180: bool = False) -> list[str]:
    """ANDES's options for every reference here: constant-impedance loads in the TDS, NR power flow to 1e-10 without
    Q limits, implicit trapezoid at the fixed step ``h``; ``stop_at_180``: ANDES's own 180-degree check ends a run."""
    return ["PQ.p2p=0", "PQ.p2i=0", "PQ.p2z=1", "PQ.q2q=0", "PQ.q2i=0", "PQ.q2z=1", "PQ.pq2z=0",
            "PV.pv2pq=0", "PFlow.tol=1e-10", "TDS.method=trapezoid", "TDS.fixt=1", "TDS.shrinkt=1",
            f"TDS.tstep={h!r}", f"TDS.tol={TDS_TOL!r}", "TDS.max_iter=50", "TDS.no_tqdm=1",
            f"TDS.criteria={int(stop_at_180)}", "TDS.ddelta_limit=180"]


def _quiet_andes(level: int = logging.WARNING) -> None:
    try:
        andes.config_logger(stream_level=level, file=False)
    except TypeError:
        pass
    logging.getLogger("andes").setLevel(level)


def _filtered_dyr(dyr: Path, folder: str) -> Path:
    """A copy of ``dyr`` without its Toggle / Fault records (one record per line in these files)."""
    keep = [ln for ln in dyr.read_text().splitlines() if not re.search(r"'\s*(toggle|fault)\s*'", ln, re.I)]
    out = Path(folder) / dyr.name
    out.write_text("\n".join(keep) + "\n")
    return out


def _line_idx(ss, a: int, b: int, ckt: str):
    """The ANDES Line of circuit ``ckt`` of a-b: ANDES numbers a raw's lines (branches, then
    transformers) in file order; the k-th a-b line of the file is circuit k's."""
    from plant_server.cases.psse_raw import read_raw
    raw, _ = case_paths(_CURRENT["name"])
    case = read_raw(raw)
    k = case.branch_index(a, b, ckt)
    return ss.Line.idx.v[k]


_CURRENT: dict = {}


def build(name: str, clear: float | None, h: float = H_STEP, tmp: str | None = None):
    _quiet_andes()
    _CURRENT["name"] = name
    c = CASES[name]
    raw, dyr = case_paths(name)
    ss = andes.load(str(raw), addfile=str(_filtered_dyr(dyr, tmp)), setup=False, default_config=True,
                    no_output=True, config_option=andes_options(h))
    if clear is not None:
        tc = T_FAULT + clear
        ss.add("Fault", dict(idx="F1", bus=c["fault_bus"], tf=T_FAULT, tc=tc, xf=FAULT_XF, rf=0.0))
        ss.add("Toggle", dict(idx="T1", model="Line", dev=_line_idx(ss, *c["trip"]), t=tc))
    ss.setup()
    return ss


def _order(ss, name: str) -> list[int]:
    """GENCLS positions in the raw's generator order (bus, machine id)."""
    from plant_server.cases.psse_raw import read_raw
    case = read_raw(case_paths(name)[0])
    g = ss.GENCLS
    key = {}
    for k in range(g.n):
        gen = g.gen.v[k]
        for mdl in (ss.PV, ss.Slack):
            if gen in list(mdl.idx.v):
                j = list(mdl.idx.v).index(gen)
                key[(int(mdl.bus.v[j]), str(mdl.subidx.v[j]).strip())] = k
    return [key[gid] for gid in case.gen_ids]


def _to_grid(t_raw, y_raw, t_grid):
    keep = np.append(np.diff(t_raw) > 0, True)
    t_u, y_u = t_raw[keep], y_raw[keep]
    return np.column_stack([np.interp(t_grid, t_u, y_u[:, j]) for j in range(y_u.shape[1])])


def eigenvalues_of(ss) -> np.ndarray:
    """ANDES's EIG of a built system (power flow, TDS initialisation, EIG: the state matrix after
    eliminating the algebraic variables, at the initialisation): its eigenvalues."""
    ss.PFlow.run()
    if not ss.PFlow.converged:
        raise RuntimeError("ANDES power flow did not converge")
    ss.TDS.init()
    ss.EIG.config.plot = 0
    ss.EIG.run()
    return np.asarray(ss.EIG.mu, complex)


def run_tds(ss, tf: float):
    """Power flow and a TDS to ``tf`` of a built system: (t, x, y) as arrays, wall time of the TDS (s)."""
    ss.PFlow.run()
    if not ss.PFlow.converged:
        raise RuntimeError("ANDES power flow did not converge")
    ss.TDS.config.tf = tf
    t0 = time.perf_counter()
    ss.TDS.run()
    wall = time.perf_counter() - t0
    ts = ss.dae.ts
    return np.asarray(ts.t, float), np.asarray(ts.x, float), np.asarray(ts.y, float), wall


def run(name: str, clear: float, h: float = H_STEP, tf: float = TF) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        ss = build(name, clear, h, tmp)
    t_raw, x, _, wall = run_tds(ss, tf)
    order = _order(ss, name)
    d = x[:, np.asarray(ss.GENCLS.delta.a)[order]]
    w = x[:, np.asarray(ss.GENCLS.omega.a)[order]]
    spread = np.degrees(d.max(axis=1) - d.min(axis=1))
    if t_raw[-1] < tf - 1e-9:
        # a run ANDES cannot finish is unstable only if the spread had already passed 180 deg
        if np.nanmax(spread) >= 180:
            return {"stable": False, "max_spread_deg": float(np.nanmax(spread)), "stopped_s": float(t_raw[-1])}
        raise RuntimeError(f"ANDES TDS stopped at t={t_raw[-1]:.4f} s with the spread at "
                           f"{np.nanmax(spread):.0f} deg: stability undecided")
    t = np.round(np.arange(int(round(tf / GRID_DT)) + 1) * GRID_DT, 10)
    return {"t": t, "delta": _to_grid(t_raw, d, t), "omega": _to_grid(t_raw, w, t), "wall_s": wall,
            "max_spread_deg": float(spread.max()), "stable": bool(np.all(np.isfinite(spread)) and spread.max() < 180),
            "Vm": np.asarray(ss.Bus.v.v, float), "Va": np.asarray(ss.Bus.a.v, float)}


def stable(name: str, clear: float, h: float = H_CCT) -> bool:
    r = run(name, clear, h)
    print(f"  {name} clear {clear:.3f} s: {'stable' if r['stable'] else 'unstable'} (max spread "
          f"{r['max_spread_deg']:.0f} deg{', ANDES stopped at %.3f s' % r['stopped_s'] if 'stopped_s' in r else ''})",
          flush=True)
    return r["stable"]


def cct_bracket(name: str, lo: float = 0.05, hi: float = 0.6, tol: float = 1e-3) -> tuple[float, float]:
    """[largest stable, smallest unstable] clearing time (s), ``tol`` apart, on the 1-ms grid."""
    while not stable(name, lo):
        lo, hi = lo - 2 * (hi - lo), lo
        if lo <= 0:
            raise RuntimeError(f"{name}: unstable at every clearing time")
    while stable(name, hi):
        lo, hi = hi, hi * 1.5
        if hi > TF - T_FAULT:
            raise RuntimeError(f"{name}: stable up to {lo} s")
    lo_k, hi_k = round(lo / tol), round(hi / tol)         # integers of ms
    while hi_k - lo_k > 1:
        mid = (lo_k + hi_k) // 2
        if stable(name, mid * tol):
            lo_k = mid
        else:
            hi_k = mid
        print(f"  {name} CCT bracket [{lo_k * tol:.3f}, {hi_k * tol:.3f}] s", flush=True)
    return lo_k * tol, hi_k * tol


def write(name: str, res: dict, bracket, cmd: str) -> Path:
    from plant_server.cases.psse_raw import read_raw
    c = CASES[name]
    case = read_raw(case_paths(name)[0])
    cols = {"t_s": res["t"]}
    labels = [f"{b}_{m}" for b, m in case.gen_ids]
    for j, lb in enumerate(labels):
        cols[f"delta_{lb}_rad"] = res["delta"][:, j]
    for j, lb in enumerate(labels):
        cols[f"omega_{lb}_pu"] = res["omega"][:, j]
    a, b, ckt = c["trip"]
    hdr = [
        f"# ANDES {andes.__version__} reference: {c['raw']} + {c['dyr']} from the ANDES package (Toggle records "
        f"removed), GENCLS (file H, D; xd1 = raw ZSORCE X), loads constant impedance in TDS (p2z=q2z=1), "
        f"power flow NR tol 1e-10, no Q limits.",
        f"# Event: 3-phase fault at bus {c['fault_bus']} (rf=0, xf={FAULT_XF:g} pu) at t={T_FAULT:g} s, cleared "
        f"after {c['clear']:g} s by removing the fault and opening line {a}-{b} circuit {ckt}. tf={TF:g} s.",
        f"# Integrator: implicit trapezoid, h=1/{round(1 / H_STEP)} s, Newton tol {TDS_TOL:g}; linear "
        f"interpolation to a {GRID_DT:g}-s grid. delta absolute (rad), slack-bus voltage angle 0 at t=0.",
        f"# CCT bracket (h=1/{round(1 / H_CCT)} s, 180-deg spread over {TF:g} s, 1-ms grid): stable "
        f"{bracket[0]:.3f} s, unstable {bracket[1]:.3f} s",
        f"# Generated {_dt.date.today().isoformat()} by: {cmd}",
    ]
    path = OUT_DIR / f"andes_{name}_gencls.csv"
    with open(path, "w", newline="") as fh:
        fh.write("\n".join(hdr) + "\n")
        pd.DataFrame(cols).to_csv(fh, index=False, float_format="%.10g", lineterminator="\n")
    return path


PFLOW_FILES = ("kundur/kundur.raw", "wecc/wecc.raw", "npcc/npcc.raw", "ieee39/ieee39.raw", "ieee14/ieee14.raw",
               "wscc9/wscc9.raw", "matpower/case5.m",
               "matpower/case14.m", "matpower/case118.m", "matpower/case300.m")


def write_pflow(cmd: str) -> Path:
    _quiet_andes(logging.ERROR)
    rows = []
    for f in PFLOW_FILES:
        ss = andes.load(str(ANDES_CASES / f), default_config=True, no_output=True,
                        config_option=["PV.pv2pq=0", "PQ.pq2z=0", "PFlow.tol=1e-10"])
        ss.PFlow.run()
        if not ss.PFlow.converged:
            raise RuntimeError(f"ANDES power flow of {f} did not converge")
        for b, v, a in zip(ss.Bus.idx.v, ss.Bus.v.v, ss.Bus.a.v):
            rows.append({"case": f, "bus": int(b), "Vm_pu": float(v), "Va_deg": float(np.degrees(a))})
        print(f"  {f}: {ss.Bus.n} buses, {ss.PFlow.niter} iterations", flush=True)
    path = OUT_DIR / "andes_cases_pflow.csv"
    with open(path, "w", newline="") as fh:
        fh.write(f"# ANDES {andes.__version__} power flows of case files shipped in andes/cases (NR tol 1e-10, no Q "
                 f"limits: PV.pv2pq=0, constant-power loads: PQ.pq2z=0). Va in degrees, as ANDES's slack sets it.\n")
        fh.write(f"# Generated {_dt.date.today().isoformat()} by: {cmd}\n")
        pd.DataFrame(rows).to_csv(fh, index=False, float_format="%.12g", lineterminator="\n")
    return path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("cases", nargs="*", metavar="CASE", help=f"{', '.join(CASES)} (default: all)")
    ap.add_argument("--no-cct", action="store_true", help="trajectory only (keep the header's bracket as 0 0)")
    ap.add_argument("--guess", type=float, action="append", default=[],
                    help="start the CCT search at [guess - 4 ms, guess + 4 ms] (one per case; ANDES decides)")
    ap.add_argument("--pflow", action="store_true", help="write tests/data/andes_cases_pflow.csv only")
    a = ap.parse_args(argv)
    cmd = "python validation/andes_cases.py " + " ".join(sys.argv[1:] if argv is None else argv)
    if a.pflow:
        print(f"power flows -> {write_pflow(cmd.strip())}")
        return 0
    unknown = set(a.cases) - set(CASES)
    if unknown:
        ap.error(f"unknown case(s) {', '.join(sorted(unknown))} ({', '.join(CASES)})")
    for n, name in enumerate(a.cases or list(CASES)):
        res = run(name, CASES[name]["clear"])
        print(f"{name}: ANDES TDS {res['wall_s']:.1f} s wall, max spread {res['max_spread_deg']:.1f} deg, "
              f"{'stable' if res['stable'] else 'unstable'}", flush=True)
        g = a.guess[n] if n < len(a.guess) else None
        bracket = (0.0, 0.0) if a.no_cct else (cct_bracket(name) if g is None else
                                               cct_bracket(name, g - 0.004, g + 0.004))
        print(f"{name}: CCT bracket {bracket} -> {write(name, res, bracket, cmd.strip())}")
    return 0


if __name__ == "__main__":
    os.environ.setdefault("PYTHONPATH", str(REPO))
    sys.exit(main())
