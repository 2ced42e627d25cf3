"""ANDES reference of dess's plant controller REPCA1 (plant_server/detailed/plant_control.py) on ieee14 (issue 24).

The case of ``andes_ibr.py --case ieee14`` (ANDES's ieee14.raw; ieee14.dyr's GENROU records at buses 1, 3, 6, 8; the
bus-2 generator a REGCA1 + REECA1 with dess's defaults, its helpers reused unmodified) with a REPCA1 record on the
bus-2 unit, read by ANDES and by dess from one dyr file:

  * REPCA1 (REPCA1_DATA below, test data chosen to exercise every path, documented, not tuned to any result):
    voltage control at the unit's bus (RefFlag 1, VCFlag 0) with the reactive droop Kc on the flow of branch 1-2
    (BUS1 = 1, BUS2 = 2: both ends carry a generator, as dess's reduced network needs), a deadband on the
    voltage error, the PI and lead-lag; frequency control (Fflag 1) with the deadbands, droops, the P_line
    error of branch 1-2 held in [femin, femax] and the P PI held in [Pmin, Pmax] (it reaches Pmin here);
  * ANDES's REECA1 has a P-reference lag PSS/E's does not (its config tpfilt = 0.02 s): dess runs it too here
    (param_overrides IB_TPFILT = 0.02);
  * disturbance: a load step, 25 MW + 10 Mvar switched in at bus 4 at 0.5 s (ANDES: a Shunt g = 0.25, b = -0.10 pu
    toggled on; dess: the ``load`` event, constant impedance, S at 1.0 pu). Why not a fault: on a fault ANDES 2.0's
    REECA1 trajectory depends on its Newton guess after the clearing (validation/README.md, andes_ibr.py above
    run14), and ANDES's REPCA1 holds the PI's input below Vfrz where PSS/E (and dess) freeze its integrator. A load
    step keeps every voltage above Vdip and Vfrz, so the reference is a solution of ANDES's own equations: the
    script checks Kirchhoff's law on ANDES's stored steps after the step (max |I mismatch|, stored in the header);
  * trapezoid h = 1/1200 s, Newton tol 1e-8 (andes_cases.andes_options), constant-impedance loads, no governors.

Stored (tests/data/andes_ieee14_repca1.csv): t_s, delta_<bus> (rad), P_2, Q_2 (the unit's P, Q, pu on 100 MVA),
Pext, Qext (REPCA1's outputs) on a 0.01-s grid over 0..5 s.

Usage:  python validation/andes_repca1.py          # reference + comparison with dess (~1-3 min of ANDES here)
"""
from __future__ import annotations

import argparse
import datetime as _dt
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

import andes_ieee39 as A  # noqa: E402
import andes_ibr as IB  # noqa: E402  (ieee14_dyr: the GENROU + REGCA1 + REECA1 file)
import andes_npcc as AN  # noqa: E402

OUT_CSV = REPO / "tests" / "data" / "andes_ieee14_repca1.csv"
UNIT_BUS = IB.IBR14_BUS
LOAD_BUS, LOAD_P, LOAD_Q, T_STEP = 4, 0.25, 0.10, 0.5         # pu on 100 MVA at 1.0 pu
TF = 5.0
DESS_OVERRIDES = {"IB_TPFILT": 0.02}                            # ANDES's REECA1 tpfilt (module docstring)

# the REPCA1 record's values in PSS/E order (plant_server/cases/psse_dyr.py MODELS["REPCA1"])
REPCA1_DATA = {"BUSR": 0, "BUS1": 1, "BUS2": UNIT_BUS, "CKTID": 1, "VCFlag": 0, "RefFlag": 1, "Fflag": 1,
               "Tfltr": 0.02, "Kp": 4.0, "Ki": 1.5, "Tft": 0.1, "Tfv": 0.5, "Vfrz": 0.7, "Rc": 0.0, "Xc": 0.0,
               "Kc": 0.02, "emax": 0.1, "emin": -0.1, "dbd1": -0.002, "dbd2": 0.002, "Qmax": 0.4, "Qmin": -0.4,
               "Kpg": 0.5, "Kig": 1.5, "Tp": 0.05, "fdbd1": -0.0002833, "fdbd2": 0.0002833, "femax": 0.05,
               "femin": -0.05, "Pmax": 0.2, "Pmin": -0.1, "Tg": 0.1, "Ddn": 20.0, "Dup": 20.0}


def write_dyr(folder: Path, for_andes: bool) -> Path:
    """andes_ibr.ieee14_dyr's file with the REPCA1 record appended (for_andes: REGCA1's rates as ANDES needs them)."""
    from plant_server.cases.psse_dyr import MODELS
    path = IB.ieee14_dyr(folder, for_andes=for_andes)
    rec = " ".join(repr(float(REPCA1_DATA[n])) if n != "CKTID" else f"'{int(REPCA1_DATA[n])}'"
                   for n in MODELS["REPCA1"][1])
    out = folder / (path.stem + "_repca1.dyr")
    out.write_text(path.read_text() + f"{UNIT_BUS} 'REPCA1' 1 {rec} /\n")
    return out


def load_event() -> str:
    return f"load t_s={T_STEP} bus={LOAD_BUS} p_mw={LOAD_P * 100:g} q_mvar={LOAD_Q * 100:g}"


def _kirchhoff(ss, t_raw, y) -> float:
    """Max |g| of ANDES's network equations at its stored steps after the step: the algebraic residual ANDES
    itself computes at each stored y (the stored x kept), so a point off its own equations shows."""
    worst = 0.0
    xs = np.asarray(ss.dae.ts.x, float)
    for j in np.nonzero(t_raw > T_STEP)[0][::60]:
        ss.dae.x[:] = xs[j]
        ss.dae.y[:] = y[j]
        ss.vars_to_models()
        ss.g_update(models=ss.exist.pflow_tds)
        worst = max(worst, float(np.max(np.abs(ss.dae.g[: 2 * ss.Bus.n]))))
    return worst


def run(folder: Path, h: float = A.H_STEP, tf: float = TF) -> dict:
    import andes_cases as AC
    AC._quiet_andes()
    AN._restore_angles_too()
    raw = IB.AC_CASES / "ieee14" / "ieee14.raw"
    ss = andes.load(str(raw), addfile=str(write_dyr(folder, for_andes=True)), setup=False, default_config=True,
                    no_output=True, config_option=AC.andes_options(h))
    vn = float(ss.Bus.Vn.v[list(ss.Bus.idx.v).index(LOAD_BUS)])
    ss.add("Shunt", dict(idx="SH_LOAD", bus=LOAD_BUS, Sn=100.0, Vn=vn, g=LOAD_P, b=-LOAD_Q, u=0))
    ss.add("Toggle", dict(idx="TL", model="Shunt", dev="SH_LOAD", t=T_STEP))
    ss.setup()
    if ss.REPCA1.n != 1 or ss.REPCA1.line.v[0] is None:
        raise RuntimeError("ANDES did not attach the REPCA1 record with its branch 1-2")
    ss.PFlow.run()
    ss.TDS.config.tf = float(tf)
    ss.TDS.run()
    t_raw = np.asarray(ss.dae.ts.t, float)
    if t_raw[-1] < tf - 1e-9:
        raise RuntimeError(f"ANDES TDS stopped at t = {t_raw[-1]:.4f} s")
    x, y = np.asarray(ss.dae.ts.x, float), np.asarray(ss.dae.ts.y, float)
    buses = [int(ss.GENROU.bus.v[k]) for k in range(ss.GENROU.n)]
    n = int(round(tf / A.GRID_DT))
    t = np.round(np.arange(n + 1) * A.GRID_DT, 10)
    g = lambda a: A._to_grid(t_raw, y[:, a], t)[:, 0]          # noqa: E731
    out = {"t": t, "buses": buses, "delta": A._to_grid(t_raw, x[:, ss.GENROU.delta.a], t),
           "P": g(ss.REGCA1.Pe.a), "Q": g(ss.REGCA1.Qe.a),
           # REPCA1's own outputs (its Pext/Qext are REECA1's Pref/Qref, P_0 + P_ext and Q_0 + Q_ext)
           "Pext": A._to_grid(t_raw, x[:, ss.REPCA1.s6_y.a], t)[:, 0], "Qext": g(ss.REPCA1.s3_y.a)}
    out["kirchhoff"] = _kirchhoff(ss, t_raw, y)
    return out


def dess_run(folder: Path, tf: float = TF):
    from dess.config.events import parse_flag
    from dess.config.scenario import Scenario
    from plant_server.detailed.plant import DetailedPlant
    sc = Scenario(model="detailed", controller="none", case=str(IB.AC_CASES / "ieee14" / "ieee14.raw"),
                  dyr=str(write_dyr(folder, for_andes=False)), fault_bus=None, trip=[], tf_s=tf,
                  events=[parse_flag(load_event())]).validate()
    p = DetailedPlant(sc, param_overrides=DESS_OVERRIDES)
    while not p.done:
        p.advance(np.zeros(p.n_gen))
    return p, p.result()


def write(res: dict, cmd: str, path: Path = OUT_CSV) -> None:
    cols = {"t_s": res["t"]}
    for j, b in enumerate(res["buses"]):
        cols[f"delta_{b}"] = res["delta"][:, j]
    for k in ("P", "Q"):
        cols[f"{k}_{UNIT_BUS}"] = res[k]
    cols["Pext"], cols["Qext"] = res["Pext"], res["Qext"]
    head = (f"# ANDES {andes.__version__} reference of REPCA1 (validation/andes_repca1.py): ieee14.raw, GENROU at buses "
            f"1, 3, 6, 8, a REGCA1 + REECA1 + REPCA1 for the bus-{UNIT_BUS} generator (the script's REPCA1_DATA); "
            f"load step {load_event()!r}; trapezoid h = 1/1200 s; max |g| of ANDES's network equations on its "
            f"stored steps after the step {res['kirchhoff']:.1e} pu. Made {_dt.date.today()} by: {cmd}\n")
    with open(path, "w") as f:
        f.write(head)
        pd.DataFrame(cols).to_csv(f, index=False, float_format="%.10g")


def compare(ref: pd.DataFrame, res) -> dict:
    t = ref["t_s"].to_numpy()
    col = lambda a: np.interp(t, res.t, a)                       # noqa: E731
    gb = [int(b) for b in res.gen_buses]
    dd = max(float(np.max(np.abs(np.degrees(col(res.delta[:, gb.index(int(c.split("_")[1]))]) - ref[c]))))
             for c in ref.columns if c.startswith("delta_"))
    k = gb.index(UNIT_BUS)
    return {"delta_deg": dd, "P_pu": float(np.max(np.abs(col(res.detail["P_ibr"][:, k]) - ref[f"P_{UNIT_BUS}"]))),
            "Q_pu": float(np.max(np.abs(col(res.detail["Q_ibr"][:, k]) - ref[f"Q_{UNIT_BUS}"])))}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--compare-only", action="store_true", help="dess against the stored reference (no ANDES)")
    a = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        if not a.compare_only:
            ref = run(Path(tmp))
            write(ref, "python validation/andes_repca1.py")
            print({"kirchhoff": ref["kirchhoff"]})
        _, res = dess_run(Path(tmp))
    print(compare(pd.read_csv(OUT_CSV, comment="#"), res))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
