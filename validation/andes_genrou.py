"""ANDES cross-check of the dess *detailed* IEEE 39-bus model: GENROU machines + static exciter, PSS off.

The ANDES system is built from our CSVs exactly as validation/andes_ieee39.py builds its GENCLS case (its
``read_case``/``case_to_mpc``/power flow/event helpers are reused; that file is not modified), with the machines
replaced by ANDES ``GENROU`` using plant_server/data/machines_detailed.csv and an exciter on every machine:

  * machines: GENROU, Sn = 100 MVA (our system-base data, no rescaling), M = 2H, D = 0, ra = 0,
    xd, xq, xd1 = x'_d, xq1 = x'_q, xd2 = xq2 = x'', xl, Td10, Tq10, Td20, Tq20, no saturation (S10 = 0, S12 = 1);
  * exciter (``--exciter``):
      - ``esst1a`` (default for the comparison): IEEE ST1A with TR = 0.01, TC/TB = 1/10, KA = 200, TA = 0.015 and the
        regulator limits VAMIN/VAMAX = -5/5 on ANDES's anti-windup lag, every other path neutral (VIMAX/VIMIN =
        +-99, TC1 = TB1 = 1, KF = 0, KC = 0, KLR = 0, VRMAX/VRMIN = +-99 on the terminal-voltage-scaled output
        limiter): block for block the dess static exciter;
      - ``exst1``: ANDES EXST1 with TR, TC, TB, KA, TA as above, VRMAX/VRMIN = 5/-5, KC = 0, KF = 0 (TF = 1),
        VIMAX/VIMIN = +-99. NOTE: in ANDES 2.0.0 EXST1's output hard limiter acts on the *rate-feedback* signal
        WF_y, not on the regulator output LR_y (andes/models/exciter/exst1.py: HLR = HardLimiter(u=WF_y, ...),
        vout = LR_y*HLR_zi + ...); with KF = 0 that signal is 0, so E_fd is never limited. The script reports how
        far E_fd goes beyond +-5 in that run; to compare like with like use esst1a, or compare with the dess run
        whose E_fd limits are removed (printed as "E_fd limits off");
  * stabiliser (``--pss``): none (the reference comparison), or ``pss1a``: ANDES IEEEST against dess's PSS1A (same
    settings; speed input, one lead-lag, washout, +-0.1 pu) — a check of the PSS -> exciter path;
  * loads, fault (bus 17, xf = 1e-8), trip of 16-17, trapezoid with fixed step, tolerance: as andes_ieee39.py.

Measured (ANDES 2.0.0, 2 cores): PSS off, clear 100 ms: max |delta_dess - delta_ANDES| = 0.038 deg over 5 s
(0.019 deg relative to gen 39); CCT (5 s, 180 deg) dess 0.0719-0.0720 s, ANDES 0.0719-0.0727 s. With EXST1 (no
effective E_fd limit in ANDES) against dess without limits: 0.038 deg. PSS1A/IEEEST, clear 150 ms: 0.090 deg over
5 s; no ANDES CCT with the PSS: near the CCT (clearing at 0.17-0.19 s) ANDES's TDS stops at the clearing instant
("time step reduced to zero", tried h = 1/600 and 1/1200 s, tol 1e-6 and 1e-8, max_iter 100, a 1-ms IEEEST
input filter), so andes_stable raises instead of guessing.

Usage:
  python validation/andes_genrou.py                  # reference CSV + comparison with dess (angles, CCT)
  python validation/andes_genrou.py --no-cct         # skip the CCT searches (each ~15 ANDES runs)
  python validation/andes_genrou.py --exciter exst1  # ANDES EXST1 instead (see the note above)
  python validation/andes_genrou.py --pss pss1a --t-clear 0.15 --no-cct   # PSS -> exciter path check
Writes tests/data/andes_ieee39_genrou_bus17.csv (ANDES, esst1a, h = 1/1200 s, 0.01-s grid, 0..5 s).
"""
from __future__ import annotations

import argparse
import datetime as _dt
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(REPO))

import andes  # noqa: E402
from andes.io.matpower import mpc2system  # noqa: E402

import andes_ieee39 as A  # noqa: E402  (the GENCLS cross-check; reused, not modified)

OUT_CSV = REPO / "tests" / "data" / "andes_ieee39_genrou_bus17.csv"
MACH_CSV = REPO / "plant_server" / "data" / "machines_detailed.csv"
SEXS_CSV = REPO / "plant_server" / "data" / "exciters_sexs.csv"
GEN_BUSES = A.GEN_BUSES


def machine_table() -> pd.DataFrame:
    return pd.read_csv(MACH_CSV, comment="#").set_index("bus")


def exciter_table() -> pd.DataFrame:
    return pd.read_csv(SEXS_CSV, comment="#").set_index("bus")


def build_system(t_fault: float | None = 0.5, t_clear: float = 0.1, exciter: str = "esst1a", pss: str = "none",
                 h: float = A.H_STEP, tol: float = A.TDS_TOL, max_iter: int = 50, xf: float = A.FAULT_XF,
                 trip_line=A.TRIP_LINE, fault_bus: int = A.FAULT_BUS):
    """ANDES System (set up, power flow not run) for the detailed comparison."""
    A._quiet_andes()
    case = A.read_case()
    opts = ["PQ.p2p=0", "PQ.p2i=0", "PQ.p2z=1", "PQ.q2q=0", "PQ.q2i=0", "PQ.q2z=1", "PQ.pq2z=0", "PV.pv2pq=0",
            "PFlow.tol=1e-10", "TDS.method=trapezoid", "TDS.fixt=1", "TDS.shrinkt=1", f"TDS.tstep={h!r}",
            f"TDS.tol={tol!r}", f"TDS.max_iter={int(max_iter)}", "TDS.criteria=0", "TDS.no_tqdm=1"]
    ss = andes.System(default_config=True, no_output=True, config_option=opts)
    mpc2system(A.case_to_mpc(case), ss)
    gen_bus = [int(b) for b in case["gen"]["bus"]]
    mach = machine_table()
    exc = exciter_table()
    busv = case["bus"].set_index("bus")
    for b in GEN_BUSES:
        m = mach.loc[b]
        vn = float(busv.loc[b, "baseKV"])
        gidx = gen_bus.index(b) + 1
        syn = f"GENROU_{b}"
        ss.add("GENROU", dict(idx=syn, bus=b, gen=gidx, Sn=A.BASE_MVA, Vn=vn, fn=A.FN_HZ, M=2.0 * float(m["H_s"]),
                              D=0.0, ra=0.0, xl=float(m["xl_pu"]), xd1=float(m["xdp_pu"]), xd=float(m["xd_pu"]),
                              xq=float(m["xq_pu"]), xd2=float(m["xdpp_pu"]), xq1=float(m["xqp_pu"]),
                              xq2=float(m["xqpp_pu"]), Td10=float(m["Td0p_s"]), Td20=float(m["Td0pp_s"]),
                              Tq10=float(m["Tq0p_s"]), Tq20=float(m["Tq0pp_s"]), S10=0.0, S12=1.0))
        e = exc.loc[b]
        if exciter == "esst1a":
            ss.add("ESST1A", dict(idx=f"EX_{b}", syn=syn, TR=float(e["Tr_s"]), VIMAX=99.0, VIMIN=-99.0,
                                  TB=float(e["Tb_s"]), TC=float(e["Tc_s"]), TB1=1.0, TC1=1.0,
                                  VAMAX=float(e["Emax_pu"]), VAMIN=float(e["Emin_pu"]), KA=float(e["Ka"]),
                                  TA=float(e["Ta_s"]), ILR=0.0, KLR=0.0, VRMAX=99.0, VRMIN=-99.0, KF=0.0, TF=1.0,
                                  KC=0.0, UELc=1, VOSc=1))
        elif exciter == "exst1":
            ss.add("EXST1", dict(idx=f"EX_{b}", syn=syn, TR=float(e["Tr_s"]), VIMAX=99.0, VIMIN=-99.0,
                                 TC=float(e["Tc_s"]), TB=float(e["Tb_s"]), KA=float(e["Ka"]), TA=float(e["Ta_s"]),
                                 VRMAX=float(e["Emax_pu"]), VRMIN=float(e["Emin_pu"]), KC=0.0, KF=0.0, TF=1.0))
        elif exciter != "none":
            raise ValueError(exciter)
        if pss == "pss1a":
            # ANDES IEEEST (IEEE ST = PSS1A) with dess's PSS1A settings (plant_server/detailed/pss.py): speed input
            # (MODE 1, omega - 1 pu), no filter (A1..A6 = 0), one lead-lag, washout T5 s/(1 + s T6), T5 = T6 = T_w
            from plant_server.detailed.pss import PSS1A as S
            ss.add("IEEEST", dict(idx=f"PSS_{b}", avr=f"EX_{b}", MODE=1, A1=0, A2=0, A3=0, A4=0, A5=0, A6=0,
                                  T1=S["T1"], T2=S["T2"], T3=0.0, T4=0.0, T5=S["TW"], T6=S["TW"], KS=S["KS"],
                                  LSMAX=S["VSMAX"], LSMIN=-S["VSMAX"], VCU=999.0, VCL=-999.0))
        elif pss != "none":
            raise ValueError(pss)
    if t_fault is not None:
        tc = float(t_fault) + float(t_clear)
        ss.add("Fault", dict(idx="F1", bus=fault_bus, tf=float(t_fault), tc=tc, xf=xf, rf=A.FAULT_RF))
        if trip_line is not None:
            ss.add("Toggle", dict(idx="T1", model="Line", dev=A._line_idx(ss, *trip_line), t=tc))
    ss.setup()
    return ss


def _addr(ss, model: str, var: str) -> np.ndarray:
    mdl = getattr(ss, model)
    v = getattr(mdl, var)
    idx = list(mdl.idx.v)
    out = []
    for b in GEN_BUSES:
        key = f"GENROU_{b}" if model == "GENROU" else f"EX_{b}"
        out.append(v.a[idx.index(key)])
    return np.array(out)


def run(tf: float = 5.0, t_fault: float | None = 0.5, t_clear: float = 0.1, exciter: str = "esst1a",
        grid_dt: float = A.GRID_DT, pss: str = "none", partial: bool = False, **kw) -> dict:
    """One ANDES TDS. A run that stops before tf raises RuntimeError, or with ``partial`` returns what it has
    (``stopped_at_s`` set)."""
    ss = build_system(t_fault=t_fault, t_clear=t_clear, exciter=exciter, pss=pss, **kw)
    A.power_flow(ss)
    ss.TDS.config.tf = float(tf)
    t0 = time.perf_counter()
    ss.TDS.run()
    wall = time.perf_counter() - t0
    ts = ss.dae.ts
    t_raw = np.asarray(ts.t, float)
    stopped = None
    if t_raw[-1] < tf - 1e-9:
        if not partial:
            raise RuntimeError(f"ANDES TDS stopped at t = {t_raw[-1]:.4f} s")
        stopped = float(t_raw[-1])
    x = np.asarray(ts.x, float)
    y = np.asarray(ts.y, float)
    d_raw = x[:, _addr(ss, "GENROU", "delta")]
    w_raw = x[:, _addr(ss, "GENROU", "omega")]
    efd_raw = y[:, _addr(ss, "GENROU", "vf")]
    n = int(round(tf / grid_dt))
    t = np.round(np.arange(n + 1) * grid_dt, 10)
    return {"t": t, "delta": A._to_grid(t_raw, d_raw, t), "omega": A._to_grid(t_raw, w_raw, t),
            "efd": A._to_grid(t_raw, efd_raw, t), "t_raw": t_raw, "delta_raw": d_raw, "efd_raw": efd_raw,
            "wall_time_s": wall, "h": float(ss.TDS.config.tstep), "andes_version": andes.__version__,
            "exciter": exciter, "pss": pss, "stopped_at_s": stopped}


def andes_stable(t_clear: float, tf: float = 5.0, exciter: str = "esst1a", h: float = 1.0 / 600.0,
                 max_angle_deg: float = 180.0, pss: str = "none") -> bool:
    """Same criterion as dess: max rotor-angle spread < max_angle_deg over the horizon. A TDS that stops after
    the machines separated counts as unstable; one that stops before raises RuntimeError (no verdict)."""
    r = run(tf=tf, t_clear=t_clear, exciter=exciter, h=h, grid_dt=0.01, pss=pss, partial=True)
    d = r["delta_raw"]
    ok = bool(np.degrees(np.max(d.max(axis=1) - d.min(axis=1))) < max_angle_deg)
    if r["stopped_at_s"] is not None and ok:
        # the TDS stopped (Newton failure) before the machines separated: no verdict
        raise RuntimeError(f"ANDES TDS at clear = {t_clear:.4f} s stopped at t = {r['stopped_at_s']:.4f} s "
                           f"before any loss of synchronism; try a smaller --cct-h")
    return ok


def bisect(stable, lo: float, hi: float, tol: float = 1e-3):
    """Bracket [lo, hi] (stable at lo, unstable at hi) shrunk to tol; returns (lo, hi, runs)."""
    runs = 0
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        runs += 1
        if stable(mid):
            lo = mid
        else:
            hi = mid
    return lo, hi, runs


# --------------------------------------------------------------------------------------------- dess side
def dess_run(tf: float = 5.0, t_clear: float = 0.1, exciter_limits: bool = True, **changes):
    from dess.config.scenario import Scenario
    from plant_server.detailed import DetailedPlant
    from plant_server.detailed.layout import P_VRMAX, P_VRMIN
    sc = Scenario(model="detailed", machine="genrou", exciter="sexs", pss="none", controller="none",
                  tf_s=tf, clear_s=t_clear).replace(**changes)
    p = DetailedPlant(sc)
    if not exciter_limits:
        p.P[P_VRMAX] = 1e9
        p.P[P_VRMIN] = -1e9
    while not p.done:
        p.advance(np.zeros(p.n_gen))
    return p.result()


def dess_stable(t_clear: float, tf: float = 5.0, exciter_limits: bool = True, pss: str = "none") -> bool:
    r = dess_run(tf=tf, t_clear=t_clear, exciter_limits=exciter_limits, pss=pss)
    return bool(r.summary()["stable"])


def compare(ref: dict, res) -> dict:
    t = ref["t"]
    ours = np.column_stack([np.interp(t, res.t, res.delta[:, i]) for i in range(10)])
    d = np.degrees(ours - ref["delta"])
    rel = np.degrees((ours - ours[:, [9]]) - (ref["delta"] - ref["delta"][:, [9]]))
    j = np.unravel_index(np.argmax(np.abs(d)), d.shape)
    return {"max_abs_deg": float(np.max(np.abs(d))), "at_t_s": float(t[j[0]]), "gen_bus": int(GEN_BUSES[j[1]]),
            "max_rel_deg": float(np.max(np.abs(rel))), "final_abs_deg": float(np.max(np.abs(d[-1])))}


def write_csv(res: dict, path: Path, cmd: str, t_fault: float, t_clear: float) -> None:
    cols = {"t_s": res["t"]}
    for j, b in enumerate(GEN_BUSES):
        cols[f"delta_{b}_rad"] = res["delta"][:, j]
    for j, b in enumerate(GEN_BUSES):
        cols[f"omega_{b}_pu"] = res["omega"][:, j]
    for j, b in enumerate(GEN_BUSES):
        cols[f"efd_{b}_pu"] = res["efd"][:, j]
    h = res["h"]
    hdr = [
        f"# ANDES {res['andes_version']} reference for the dess detailed model: IEEE 39-bus (dess CSVs), GENROU at "
        f"buses 30-39 with plant_server/data/machines_detailed.csv (Sn=100 MVA, M=2H, D=0, ra=0, no saturation).",
        f"# Exciter: ANDES {res['exciter'].upper()} set up as the dess static exciter (TR=0.01, KA=200, TA=0.015, "
        "TB=10, TC=1, E_fd in [-5, 5]); no PSS, no governor.",
        f"# Event: 3-phase fault at bus {A.FAULT_BUS} (xf={A.FAULT_XF:g} pu) at t={t_fault:g} s; cleared at "
        f"t={t_fault + t_clear:g} s by removing the fault and opening line 16-17.",
        "# Loads constant impedance at the power-flow voltage (PQ p2z=q2z=1); power flow slack 31, no Q limits.",
        f"# Integrator: implicit trapezoid, fixed h={h:.10g} s, Newton tol {A.TDS_TOL:g}; values linearly "
        "interpolated to a 0.01-s grid. delta in rad (synchronous frame, slack angle 0 at t=0), omega pu, efd pu.",
        f"# Generated {_dt.date.today().isoformat()} by: {cmd}",
    ]
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as fh:
        fh.write("\n".join(hdr) + "\n")
        pd.DataFrame(cols).to_csv(fh, index=False, float_format="%.10g", lineterminator="\n")


def time_10s_run(exciter: str = "esst1a", h: float = A.H_STEP, tol: float = A.TDS_TOL, partial: bool = False):
    """Wall seconds of ANDES's 10-s TDS of the bus-17 case (after setup and power flow). With ``partial`` a run
    that stops early (Newton failure after the loss of synchronism) returns (wall, t_reached) instead of raising."""
    ss = build_system(t_fault=0.5, t_clear=0.1, exciter=exciter, h=h, tol=tol)
    A.power_flow(ss)
    ss.TDS.config.tf = 10.0
    t0 = time.perf_counter()
    ss.TDS.run()
    wall = time.perf_counter() - t0
    t_end = float(ss.dae.t)
    if t_end < 10.0 - 1e-9 and not partial:
        raise RuntimeError(f"ANDES TDS stopped at t={t_end:.4f} s")
    return (wall, t_end) if partial else wall


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--exciter", default="esst1a", choices=["esst1a", "exst1"])
    ap.add_argument("--tf", type=float, default=5.0)
    ap.add_argument("--t-clear", type=float, default=0.1)
    ap.add_argument("--no-cct", action="store_true")
    ap.add_argument("--cct-h", type=float, default=1.0 / 600.0,
                    help="ANDES step for the CCT runs, s (default 1/600)")
    ap.add_argument("--pss", default="none", choices=["none", "pss1a"],
                    help="pss1a: ANDES IEEEST against dess PSS1A (no reference CSV is written)")
    ap.add_argument("--out", type=Path, default=None, help=f"reference CSV (default {OUT_CSV.name} for esst1a)")
    args = ap.parse_args(argv)
    cmd = "python validation/andes_genrou.py" + ("" if argv is None and len(sys.argv) == 1
                                                 else " " + " ".join(sys.argv[1:] if argv is None else argv))
    ref = run(tf=args.tf, t_clear=args.t_clear, exciter=args.exciter, pss=args.pss)
    efd = ref["efd_raw"]
    print(f"ANDES {ref['andes_version']} GENROU + {args.exciter.upper()}: h = 1/{round(1 / ref['h'])} s, wall "
          f"{ref['wall_time_s']:.1f} s for {args.tf:g} s; E_fd range [{efd.min():.3f}, {efd.max():.3f}] pu")
    out = args.out or (OUT_CSV if args.exciter == "esst1a" and args.pss == "none" else None)
    if out is not None:
        write_csv(ref, out, cmd, 0.5, args.t_clear)
        print(f"wrote {out}")
    for lim in (True, False):
        res = dess_run(tf=args.tf, t_clear=args.t_clear, exciter_limits=lim, pss=args.pss)
        c = compare(ref, res)
        e = res.detail["E_fd"]
        print(f"dess (E_fd limits {'on' if lim else 'off'}): max |d delta| = {c['max_abs_deg']:.3f} deg (gen bus "
              f"{c['gen_bus']}, t = {c['at_t_s']:.2f} s), relative to gen 39: {c['max_rel_deg']:.3f} deg; "
              f"E_fd range [{e.min():.3f}, {e.max():.3f}]")
    if not args.no_cct:
        lo2, hi2, n2 = bisect(lambda c: dess_stable(c, pss=args.pss), 0.02, 0.40, tol=1e-4)
        print(f"dess CCT (E_fd limits on, 5-s window, 180 deg): stable at {lo2:.4f} s, unstable at {hi2:.4f} s "
              f"({n2} runs)")
        # ANDES around the dess value (each ANDES run takes about a minute): widen until bracketed, then bisect
        w = 0.003
        while True:
            a, b = max(0.005, lo2 - w), hi2 + w
            sa = andes_stable(a, exciter=args.exciter, pss=args.pss, h=args.cct_h)
            sb = andes_stable(b, exciter=args.exciter, pss=args.pss, h=args.cct_h)
            if sa and not sb:
                break
            w *= 2
            if w > 0.2:
                raise RuntimeError("could not bracket the ANDES CCT")
        lo, hi, n = bisect(lambda c: andes_stable(c, exciter=args.exciter, pss=args.pss, h=args.cct_h), a, b,
                           tol=1e-3)
        print(f"ANDES CCT ({args.exciter}, pss {args.pss}, h = 1/{round(1 / args.cct_h)} s, 5-s window, 180 deg): "
              f"stable at {lo:.4f} s, unstable at {hi:.4f} s")
        print(f"CCT difference: {abs(0.5 * (lo + hi) - 0.5 * (lo2 + hi2)) * 1e3:.1f} ms "
              f"(bracket widths: ANDES {(hi - lo) * 1e3:.1f} ms, dess {(hi2 - lo2) * 1e3:.2f} ms)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
