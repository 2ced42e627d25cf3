"""ANDES reference of dess's inverter-based units (REGCA1 + REECA1) on IEEE 39, the displacement transform.

The same grid and data as validation/andes_genrou.py (GENROU machines from plant_server/data/machines_detailed.csv,
an ESST1A per machine block for block dess's static exciter, PSS off, loads constant impedance; its helpers and
those of andes_ieee39.py are reused, not modified), with ``[model] ibr_share`` = SHARE on every machine, built in
ANDES from the same numbers dess derives (plant_server/detailed/displacement.py):

  * one StaticGen per bus as before; the GENROU takes gammap = gammaq = 1 - SHARE of it, with Sn = 100 (1 - SHARE)
    MVA (the same pu data: system-base reactances / (1 - s), M x (1 - s));
  * a REGCA1 (gammap = gammaq = SHARE, Sn = the unit rating dess uses: SHARE x max(P_max, |S_g|)) with a REECA1,
    both with dess's default data (renewables.REGCA1 / REECA1: ANDES 2.0's defaults, Lvplsw = 0, Imax = 1.1,
    Vref0 = 0 -> the initial bus voltage, flags 0). ANDES 2.0 takes REGCA1's Rrpwr on the system base where
    PSS/E (and dess) take it on Sn: it is given Rrpwr Sn/S_b here, the same limit;
  * fault at bus 17 (xf = 1e-8) at 0.5 s, cleared after CLEAR s with 16-17 opened; trapezoid h = 1/1200 s; the
    pre-fault bus angles as the Newton guess at the clearing (andes_npcc._restore_angles_too) and its guard: the
    faulted bus must carry > 0.3 pu 10 ms after the clearing (a false root otherwise; the run is refused).

Stored (tests/data/andes_ieee39_ibr.csv): t_s, delta_<bus> (rad, ANDES's absolute angle), P_<bus>, Q_<bus> (the unit's
P and Q, pu on 100 MVA) on a 0.01-s grid over 0..5 s.

Usage:  python validation/andes_ibr.py            # reference + comparison with dess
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

import andes_genrou as G  # noqa: E402
import andes_ieee39 as A  # noqa: E402
import andes_npcc as AN  # noqa: E402  (the post-fault Newton guess)

from plant_server.detailed.renewables import REECA1, REGCA1  # noqa: E402

AC_CASES = Path(andes.__file__).parent / "cases"

OUT_CSV = REPO / "tests" / "data" / "andes_ieee39_ibr.csv"
SHARE = 0.3
CLEAR = 0.05
TF = 5.0
_REGCA1_KEYS = ("Tg", "Rrpwr", "Brkpt", "Zerox", "Lvplsw", "Lvpl1", "Volim", "Lvpnt1", "Lvpnt0", "Iolim", "Tfltr",
                "Khv", "Iqrmax", "Iqrmin", "Accel")
_REECA1_SKIP = ("Vbias",)


def andes_rates(z: float) -> dict:
    """REGCA1's rate limits as ANDES 2.0 must be given them to run PSS/E's (and dess's): ANDES's
    LagAntiWindupRate compares the lag's equation T dy/dt = u - y, not dy/dt, with the limit (andes/core/
    discrete.py RateLimiter.check_eq on u.e), so its limit is rate x T_g; and it takes Rrpwr on the system base
    (Iqrmax/Iqrmin it converts from Sn itself: current=True)."""
    tg = REGCA1["Tg"]
    return {"Rrpwr": REGCA1["Rrpwr"] * z * tg, "Iqrmax": REGCA1["Iqrmax"] * tg, "Iqrmin": REGCA1["Iqrmin"] * tg}


def ratings(case) -> dict[int, float]:
    """dess's unit rating rule for ieee39 (displacement.add_units): SHARE x max(P_max, |S_g|), from dess's power flow."""
    from dess.config.scenario import Scenario
    from plant_server.detailed.plant import DetailedPlant
    p = DetailedPlant(Scenario(model="detailed", controller="none", fault_bus=None, trip=[], tf_s=0.1,
                               ibr_share=SHARE).validate())
    pmax = np.asarray(p.case.gen["Pmax_MW"], float)
    r = SHARE * np.maximum(pmax, np.abs(p.pf.S_gen) * p.case.base_mva)
    return {int(b): float(v) for b, v in zip(p.case.gen_buses, r)}


def build(clear: float, h: float = A.H_STEP):
    A._quiet_andes()
    AN._restore_angles_too()
    case = A.read_case()
    opts = ["PQ.p2p=0", "PQ.p2i=0", "PQ.p2z=1", "PQ.q2q=0", "PQ.q2i=0", "PQ.q2z=1", "PQ.pq2z=0", "PV.pv2pq=0",
            "PFlow.tol=1e-10", "TDS.method=trapezoid", "TDS.fixt=1", "TDS.shrinkt=1", f"TDS.tstep={h!r}",
            f"TDS.tol={A.TDS_TOL!r}", "TDS.max_iter=50", "TDS.criteria=0", "TDS.no_tqdm=1"]
    ss = andes.System(default_config=True, no_output=True, config_option=opts)
    mpc2system(A.case_to_mpc(case), ss)
    gen_bus = [int(b) for b in case["gen"]["bus"]]
    mach, exc = G.machine_table(), G.exciter_table()
    busv = case["bus"].set_index("bus")
    rate = ratings(case)
    for b in G.GEN_BUSES:
        m, e = mach.loc[b], exc.loc[b]
        gidx = gen_bus.index(b) + 1
        syn = f"GENROU_{b}"
        k = 1.0 - SHARE
        ss.add("GENROU", dict(idx=syn, bus=b, gen=gidx, Sn=A.BASE_MVA * k, Vn=float(busv.loc[b, "baseKV"]),
                              fn=A.FN_HZ, M=2.0 * float(m["H_s"]), D=0.0, ra=0.0, xl=float(m["xl_pu"]),
                              xd1=float(m["xdp_pu"]), xd=float(m["xd_pu"]), xq=float(m["xq_pu"]),
                              xd2=float(m["xdpp_pu"]), xq1=float(m["xqp_pu"]), xq2=float(m["xqpp_pu"]),
                              Td10=float(m["Td0p_s"]), Td20=float(m["Td0pp_s"]), Tq10=float(m["Tq0p_s"]),
                              Tq20=float(m["Tq0pp_s"]), S10=0.0, S12=1.0, gammap=k, gammaq=k))
        ss.add("ESST1A", dict(idx=f"EX_{b}", syn=syn, TR=float(e["Tr_s"]), VIMAX=99.0, VIMIN=-99.0,
                              TB=float(e["Tb_s"]), TC=float(e["Tc_s"]), TB1=1.0, TC1=1.0,
                              VAMAX=float(e["Emax_pu"]), VAMIN=float(e["Emin_pu"]), KA=float(e["Ka"]),
                              TA=float(e["Ta_s"]), ILR=0.0, KLR=0.0, VRMAX=99.0, VRMIN=-99.0, KF=0.0, TF=1.0,
                              KC=0.0, UELc=1, VOSc=1))
        sn = rate[b]
        gc = {key: REGCA1[key] for key in _REGCA1_KEYS}
        gc.update(andes_rates(sn / A.BASE_MVA))
        ss.add("REGCA1", dict(idx=f"RG_{b}", bus=b, gen=gidx, Sn=sn, gammap=SHARE, gammaq=SHARE, **gc))
        ec = {key: v for key, v in REECA1.items() if key not in _REECA1_SKIP}
        ss.add("REECA1", dict(idx=f"RE_{b}", reg=f"RG_{b}", **ec))
    tc = 0.5 + clear
    ss.add("Fault", dict(idx="F1", bus=A.FAULT_BUS, tf=0.5, tc=tc, xf=A.FAULT_XF, rf=A.FAULT_RF))
    ss.add("Toggle", dict(idx="T1", model="Line", dev=A._line_idx(ss, *A.TRIP_LINE), t=tc))
    ss.setup()
    return ss


def run(clear: float = CLEAR, tf: float = TF, h: float = A.H_STEP) -> dict:
    ss = build(clear, h)
    A.power_flow(ss)
    ss.TDS.config.tf = float(tf)
    t0 = time.perf_counter()
    ss.TDS.run()
    wall = time.perf_counter() - t0
    t_raw = np.asarray(ss.dae.ts.t, float)
    if t_raw[-1] < tf - 1e-9:
        raise RuntimeError(f"ANDES TDS stopped at t = {t_raw[-1]:.4f} s")
    x, y = np.asarray(ss.dae.ts.x, float), np.asarray(ss.dae.ts.y, float)
    vb = y[int(np.searchsorted(t_raw, 0.5 + clear + 0.01)), ss.Bus.v.a[list(ss.Bus.idx.v).index(A.FAULT_BUS)]]
    if not vb > 0.3:
        raise RuntimeError(f"ANDES: bus {A.FAULT_BUS} at {vb:.3f} pu 10 ms after the clearing: a false root")
    rg = list(ss.REGCA1.idx.v)
    ia = [rg.index(f"RG_{b}") for b in G.GEN_BUSES]
    n = int(round(tf / A.GRID_DT))
    t = np.round(np.arange(n + 1) * A.GRID_DT, 10)
    return {"t": t, "delta": A._to_grid(t_raw, x[:, G._addr(ss, "GENROU", "delta")], t),
            "P": A._to_grid(t_raw, y[:, ss.REGCA1.Pe.a[ia]], t), "Q": A._to_grid(t_raw, y[:, ss.REGCA1.Qe.a[ia]], t),
            "wall_time_s": wall, "v_fault_bus_after_clear": float(vb)}


def dess_run(clear: float = CLEAR, tf: float = TF):
    from dess.config.scenario import Scenario
    from plant_server.detailed.plant import DetailedPlant
    sc = Scenario(model="detailed", machine="genrou", exciter="sexs", pss="none", controller="none", tf_s=tf,
                  clear_s=clear, ibr_share=SHARE).validate()
    p = DetailedPlant(sc)
    while not p.done:
        p.advance(np.zeros(p.n_gen))
    return p.result()


def compare(ref_t, ref_delta, ref_P, ref_Q, res) -> dict:
    """Max differences over the grid: angles (deg, absolute), unit P and Q (pu)."""
    col = lambda a: np.column_stack([np.interp(ref_t, res.t, a[:, i]) for i in range(a.shape[1])])  # noqa: E731
    dd = np.degrees(col(res.delta) - ref_delta)
    dP = col(res.detail["P_ibr"]) - ref_P
    dQ = col(res.detail["Q_ibr"]) - ref_Q
    return {"delta_deg": float(np.max(np.abs(dd))), "P_pu": float(np.max(np.abs(dP))),
            "Q_pu": float(np.max(np.abs(dQ))),
            "P_pu_out_of_fault": float(np.max(np.abs(dP[(ref_t < 0.5) | (ref_t > 0.5 + CLEAR + 0.02)]))),
            "Q_pu_out_of_fault": float(np.max(np.abs(dQ[(ref_t < 0.5) | (ref_t > 0.5 + CLEAR + 0.02)])))}


def write(res: dict, cmd: str, path: Path = OUT_CSV) -> None:
    cols = {"t_s": res["t"]}
    for j, b in enumerate(G.GEN_BUSES):
        cols[f"delta_{b}"] = res["delta"][:, j]
    for j, b in enumerate(G.GEN_BUSES):
        cols[f"P_{b}"] = res["P"][:, j]
    for j, b in enumerate(G.GEN_BUSES):
        cols[f"Q_{b}"] = res["Q"][:, j]
    head = (f"# ANDES {andes.__version__} reference of dess's inverter-based units (validation/andes_ibr.py): IEEE 39 "
            f"GENROU + ESST1A, ibr_share = {SHARE} on every machine (REGCA1 + REECA1, dess's defaults), fault bus 17 "
            f"at 0.5 s cleared after {CLEAR} s with 16-17 opened; trapezoid h = 1/1200 s; bus 17 at "
            f"{res['v_fault_bus_after_clear']:.3f} pu 10 ms after the clearing (the physical root). "
            f"Made {_dt.date.today()} by: {cmd}\n")
    with open(path, "w") as f:
        f.write(head)
        pd.DataFrame(cols).to_csv(f, index=False, float_format="%.10g")


# ------------------------------------------------------------------ ieee14: a dyr REGCA1 + REECA1 in place of a machine
OUT14_CSV = REPO / "tests" / "data" / "andes_ieee14_ibr.csv"
IBR14_BUS = 2                 # ieee14's bus-2 generator (40 MW) becomes a REGCA1 + REECA1 unit
FAULT14, TRIP14, CLEAR14 = 4, (4, 5, "1"), 0.05


def _dyr_num(v: float) -> str:
    return repr(float(v))


def ieee14_dyr(folder: Path, for_andes: bool = False) -> Path:
    """ieee14.dyr's GENROU records (saturation included) for the machines at buses 1, 3, 6, 8 (their exciters,
    governors and stabilisers left out: this compares the units, not those models) and, at bus 2, a REGCA1 and a
    REECA1 with dess's default data in PSS/E order (plant_server/cases/psse_dyr.py); ``for_andes``: REGCA1's rate
    limits as ANDES must be given them (andes_rates)."""
    import re
    text = (AC_CASES / "ieee14" / "ieee14.dyr").read_text()
    keep = [r.strip() for r in text.split("/") if re.match(r"\s*\d+\s+'GENROU'", r)
            and int(r.split()[0]) != IBR14_BUS]
    from plant_server.cases.psse_dyr import MODELS
    g = {**REGCA1, **(andes_rates(1.0) if for_andes else {})}      # ieee14's bus-2 MBASE is 100 MVA: z = 1
    gc = " ".join(_dyr_num(g[n]) for n in MODELS["REGCA1"][1])
    ec = " ".join(_dyr_num(0 if n == "BUSR" else (REECA1["Vref1"] if n == "Vbias" else REECA1[n]))
                  for n in MODELS["REECA1"][1])
    keep += [f"{IBR14_BUS} 'REGCA1' 1 {gc}", f"{IBR14_BUS} 'REECA1' 1 {ec}"]
    out = folder / ("ieee14_ibr_andes.dyr" if for_andes else "ieee14_ibr.dyr")
    out.write_text(" /\n".join(keep) + " /\n")
    return out


# The ieee14 unit's 1.2-deg absolute difference (measured 2026-12-21, not fixed): ANDES's side. At the clearing
# ANDES's Fault restores every algebraic variable to its pre-fault value as the Newton guess; REECA1's Ipmax (an
# Algeb) then stays at that restored value, 1.0596 pu, from the clearing (0.551 s) until the voltage dip ends
# (0.571 s), while its own equation sqrt(Imax^2 - Iqcmd^2) gives 0.38-0.80 pu there (Iqcmd 1.03-0.76 pu; dess
# follows the equation). ANDES's I_p rises toward P_ord / v where dess's is held by Ipmax: ANDES's P is 0.3-0.6 %
# higher for 0.3 s after the clearing (dess 0.0035-0.0062 pu lower), 5e-4 pu s of energy, and without governors
# that becomes a common speed offset: 1.2 deg at 5 s. Checked: with Fault.restore = 0 ANDES's Ipmax follows its
# equation (4e-12) but Newton lands on the false root (bus 4 at 0 V: the fault stays on); restoring only the faulted
# bus (pre-fault V, neighbours' angle) also gives that root; keeping the unit's bus at the fault end's 0.17 pu gives
# a low root (bus 4 at 0.22 pu); putting it 0.05 pu below Vdip gives the physical root (bus 4 at 0.742 pu), and there
# ANDES's Ipmax stays at 0.3275 pu (its value at the clearing) for the same 20 ms against its equation's 0.49-0.82,
# so its P is 0.025 pu below dess's and the angles 7.1 deg off. Whatever the guess, ANDES 2.0 holds REECA1's Ipmax
# at its first post-clearing value until the dip ends: its trajectory depends on the Newton guess, not a solution
# of its own equations there. The stored reference is the plain restore's.
def run14(folder: Path, h: float = A.H_STEP, tf: float = TF) -> dict:
    import andes_cases as AC
    AC._quiet_andes()
    AN._restore_angles_too()
    raw = AC_CASES / "ieee14" / "ieee14.raw"
    ss = andes.load(str(raw), addfile=str(ieee14_dyr(folder, for_andes=True)), setup=False, default_config=True, no_output=True,
                    config_option=AC.andes_options(h))
    tc = 0.5 + CLEAR14
    ss.add("Fault", dict(idx="F1", bus=FAULT14, tf=0.5, tc=tc, xf=AC.FAULT_XF, rf=0.0))
    from plant_server.cases.psse_raw import read_raw      # ANDES numbers a raw's lines in file order (andes_cases)
    line = ss.Line.idx.v[read_raw(raw).branch_index(*TRIP14)]
    ss.add("Toggle", dict(idx="T1", model="Line", dev=line, t=tc))
    ss.setup()
    ss.PFlow.run()
    ss.TDS.config.tf = float(tf)
    ss.TDS.run()
    t_raw = np.asarray(ss.dae.ts.t, float)
    if t_raw[-1] < tf - 1e-9:
        raise RuntimeError(f"ANDES TDS stopped at t = {t_raw[-1]:.4f} s")
    x, y = np.asarray(ss.dae.ts.x, float), np.asarray(ss.dae.ts.y, float)
    vb = y[int(np.searchsorted(t_raw, tc + 0.01)), ss.Bus.v.a[list(ss.Bus.idx.v).index(FAULT14)]]
    if not vb > 0.3:
        raise RuntimeError(f"ANDES: bus {FAULT14} at {vb:.3f} pu 10 ms after the clearing: a false root")
    buses = [int(ss.GENROU.bus.v[k]) for k in range(ss.GENROU.n)]
    n = int(round(tf / A.GRID_DT))
    t = np.round(np.arange(n + 1) * A.GRID_DT, 10)
    return {"t": t, "buses": buses, "delta": A._to_grid(t_raw, x[:, ss.GENROU.delta.a], t),
            "P": A._to_grid(t_raw, y[:, ss.REGCA1.Pe.a], t)[:, 0] if ss.REGCA1.n else None,
            "Q": A._to_grid(t_raw, y[:, ss.REGCA1.Qe.a], t)[:, 0] if ss.REGCA1.n else None,
            "v_fault_bus_after_clear": float(vb)}


def dess14(folder: Path, tf: float = TF):
    from dess.config.scenario import Scenario
    from plant_server.detailed.plant import DetailedPlant
    sc = Scenario(model="detailed", controller="none", case=str(AC_CASES / "ieee14" / "ieee14.raw"),
                  dyr=str(ieee14_dyr(folder)), fault_bus=FAULT14, trip=[list(TRIP14)], clear_s=CLEAR14,
                  tf_s=tf).validate()
    p = DetailedPlant(sc)
    while not p.done:
        p.advance(np.zeros(p.n_gen))
    return p, p.result()


def write14(res: dict, cmd: str) -> None:
    cols = {"t_s": res["t"]}
    for j, b in enumerate(res["buses"]):
        cols[f"delta_{b}"] = res["delta"][:, j]
    cols[f"P_{IBR14_BUS}"], cols[f"Q_{IBR14_BUS}"] = res["P"], res["Q"]
    head = (f"# ANDES {andes.__version__} reference (validation/andes_ibr.py --case ieee14): ANDES's ieee14.raw, its "
            f"GENROU records at buses 1, 3, 6, 8 and a REGCA1 + REECA1 (dess's defaults) for the bus-{IBR14_BUS} "
            f"generator; fault bus {FAULT14} at 0.5 s cleared after {CLEAR14} s with {TRIP14[0]}-{TRIP14[1]} opened; "
            f"trapezoid h = 1/1200 s; bus {FAULT14} at {res['v_fault_bus_after_clear']:.3f} pu 10 ms after the "
            f"clearing. Made {_dt.date.today()} by: {cmd}\n")
    with open(OUT14_CSV, "w") as f:
        f.write(head)
        pd.DataFrame(cols).to_csv(f, index=False, float_format="%.10g")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--h", type=float, default=A.H_STEP, help="ANDES step (s); the stored reference: 1/1200")
    ap.add_argument("--out", type=Path, default=OUT_CSV)
    ap.add_argument("--case", choices=("ieee39", "ieee14"), default="ieee39")
    a = ap.parse_args(argv)
    if a.case == "ieee14":
        import tempfile
        with tempfile.TemporaryDirectory() as tmp:
            ref = run14(Path(tmp))
            write14(ref, "python validation/andes_ibr.py --case ieee14")
            print({"v": ref["v_fault_bus_after_clear"]})
        return 0
    ref = run(h=a.h)
    print(f"ANDES TDS {ref['wall_time_s']:.1f} s")
    write(ref, "python validation/andes_ibr.py" + (f" --h {a.h!r} --out {a.out}" if a.out != OUT_CSV else ""),
          a.out)
    print(compare(ref["t"], ref["delta"], ref["P"], ref["Q"], dess_run()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
