"""ANDES references for single models of the dess detailed model, each alone on Kundur's two-area case.

The case is ANDES's own ``andes/cases/kundur/kundur.raw`` (read from the installed ANDES, GPL-3: not copied); the
dyr is written here (``variant_dyr``), the same file for ANDES and dess: Kundur's four GENROU records of
``kundur_full.dyr`` (ANDES's data for Kundur's example 12.6) with, per variant, one model changed or added on every
machine, nothing else (no exciter: E_fd constant; no governor: P_m constant), so a difference is that model's:

  * ``sat``: GENROU saturation S(1.0) = 0.09, S(1.2) = 0.38 (the values of ANDES's ieee14.dyr GENROU records) on
    every machine. ANDES: ExcQuadSat(1.0, S10, 1.2, S12) on |psi''|, the q axis scaled by (x_q - x_l)/(x_d - x_l).
  * ``ieeeg1``: an IEEEG1 on every machine with the data of ieee14.dyr's IEEEG1 records (K 20, T1 0.1, T3 0.2,
    PMAX 0.95, PMIN 0, T4 0.1, K7 0.3: normalised to 1 by both) except the valve rate limits UO/UC at +-10 pu/s
    instead of +-1: ANDES applies them unscaled to its system-base valve, PSS/E (and dess) on the machine base
    (MBASE 900 here), so only limits out of reach compare the same model.
  * ``esst3a``: an ESST3A on every machine with the data of ieee14.dyr's ESST3A records (TA = 0, KM 8, TM 0.4,
    KP 3.67 at 3.33 deg, KC 0.01, VBMAX 5.48, VGMAX 3.86, VI +-0.2, VR +-99), except KI = XL = 0: with ieee14's
    KI 0.435, XL 0.0098 ANDES's initialisation fails here (MBASE 900; consistent with ANDES feeding them the
    system-base current where PSS/E, and dess, use the machine base).
  * ``st2cut3``: as ``st2cut`` with the electrical-power input (MODE 3, P_e on MBASE), K1 = -1, T1 = 0.02 s
    (measured 2026-12-21: 0.116 deg over 5 s, ten times the speed-input variant's 0.011; not explained yet).
  * ``esdc2a``: an ESDC2A on every machine with the data of kundur_full.dyr's EXDC2 records (the same parameter
    list; KA 20, TA 0.02, VR 5.2/-4.16 times V_t, KE 1, TE 0.83, KF 0.0754, TF1 1.246), saturation off (E1 SE1 E2
    SE2 = 0: ANDES's ExcQuadSat then has B = 0). Not stored: ANDES 2.0's ESDC2A sums the bus voltage, not its T_R
    transducer's output (it has no TR; PSS/E and dess do), 22.9 deg from dess over 5 s.
  * ``esdc2a0``: ``esdc2a`` with TR = 0, the same model on both sides up to the limits. Measured (2026-12-21):
    0.063 deg between the machines' relative angles, 2.44 deg common-mode drift by 5 s. On a V_t-scaled limit
    (machines 1, 2 during the fault) ANDES holds its V_R state at V_t VRMAX, as dess does (IEEE 421.5 non-windup),
    but its stored E_fd rises faster than its own equation gives at its stored V_R, E_fd (machine 2 over the
    fault: +0.0581 pu stored, +0.0457 integrated; machine 4, off its limits: equal), as for IEEEX1 on NPCC
    (andes_npcc.py); the extra field energy stays in the frequency (no governor): a common-mode drift.
  * ``esdc2aw``: ``esdc2a0`` with VRMAX 99, VRMIN -99 (out of reach): 0.010 deg over 5 s, the passing check.
  * ``ieeest``: ``esst3a`` plus the IEEEST of wecc_full.dyr (all four alike: power input, no filter, lag T4 0.75 s,
    washout T5/T6 1/4.2 s, KS -2, +-0.1) on every machine: 0.011 deg over 5 s (the stabiliser moves the swing by
    143 deg), while ANDES's EIG on the same case puts the 4.0-rad/s mode 0.040 1/s from dess's (validation/
    andes_wecc.py: ANDES's EIG and TDS disagree on IEEEST).
  * ``st2cut``: ``esst3a`` plus an ST2CUT on every machine with the data of ieee14.dyr's ST2CUT at bus 2 (speed
    input, K1 10, washout 3/3 s, three lead-lags 0.15/0.05 s, output +-0.05 pu).
  * ``gensal``: every machine a GENSAL (PSS/E: one q-axis circuit, X''q = X''d) with Kundur's GENROU data (Td10 Td20
    Tq20 H D Xd Xq Xd1 Xd2 Xl, no saturation). ANDES 2.0 has no GENSAL, but its GENROU with X'q = Xq is the same
    circuit (e'_d has no drive and stays 0, and the q-axis damper obeys T''q0 dpsi''_q/dt = -psi''_q + (Xq - X''q)
    I_q), so its file gets GENROU records with Xq1 = Xq (Tq10 then unused). Saturation (PSS/E's GENSAL saturates
    psi''_d only, ANDES's GENROU both axes) is not in this check.
  * ``ieesgo``, ``hygov``, ``gast``: one governor on every machine (data in GOVERNOR_VARIANTS below). Where ANDES 2.0
    departs from PSS/E (MBASE 900 != S_b 100 here) its file gets the data that makes its implementation PSS/E's,
    and the test reads dess's file: IEESGO's K1 x 9 (ANDES does not scale K1 to the system base); HYGOV's TW / 9
    and Dturb / 9 (ANDES does not rescale its flow integrator, and scales Dturb twice), with dess's Tr = 9/r so that
    PSS/E's integral gain M_B/(S_b r Tr) is ANDES's 1. Measured 2026-12-21: 0.012, 0.016, 0.008 deg over 5 s; ANDES
    on dess's file instead is 630 deg (IEESGO) and 41 deg (HYGOV) from itself on the transformed one.

Both sides: power flow NR tol 1e-10, no Q limits; loads constant impedance in the TDS; a three-phase fault (rf = 0,
xf = 1e-8 pu) at bus 7 at t = 0.5 s, cleared after CLEAR s with line 7-8 circuit 1 opened; ANDES implicit
trapezoid at h = 1/1200 s with the pre-fault bus angles as the Newton guess after the clearing (as
validation/andes_npcc.py, whose ``_restore_angles_too`` it reuses).

Stored (tests/data/andes_kundur_<variant>.csv): delta (rad, absolute, slack-bus voltage angle 0 at t = 0) per
machine in the raw's generator order on a 0.01-s grid over 0..5 s.

Usage:  python validation/andes_models.py [--variant sat ...]
"""
from __future__ import annotations

import argparse
import datetime as _dt
import os
import re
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
import andes_npcc as AN  # noqa: E402  (the post-fault Newton guess)

OUT_DIR = REPO / "tests" / "data"
RAW = AC.ANDES_CASES / "kundur" / "kundur.raw"
BASE_DYR = AC.ANDES_CASES / "kundur" / "kundur_full.dyr"
FAULT_BUS, TRIP = 7, (7, 8, "1")
T_FAULT, TF, GRID_DT = 0.5, 5.0, 0.01
H_STEP = 1.0 / 1200.0
CLEAR = {"sat": 0.1, "ieeeg1": 0.1, "esst3a": 0.1, "st2cut": 0.1, "esdc2a": 0.1, "st2cut3": 0.1,
         "ieesgo": 0.1, "hygov": 0.1, "gast": 0.1}
# ESDC2A variants (this block): esdc2a0 = esdc2a with TR = 0 (ANDES 2.0's ESDC2A has no TR: see the docstring),
# esdc2aw = esdc2a0 with the regulator limits out of reach (VRMAX 99, VRMIN -99, times V_t)
CLEAR.update({"esdc2a0": 0.1, "esdc2aw": 0.1, "ieeest": 0.1, "gensal": 0.1})
# IEEEST of wecc_full.dyr (all four records alike; MODE BUSR A1..A6 T1..T6 KS LSMAX LSMIN VCU VCL): power input,
# no filter, one lag T4 0.75 s, washout T5 1 / T6 4.2 s, KS -2, output +-0.1 (variant ieeest: esst3a plus this)
IEEEST = "3 0 0 0 0 0 0 0 0 0 0 0.75 1.0 4.2 -2.0 0.1 -0.1 0 0"
ESDC2A_VARIANTS = {"esdc2a": "ESDC2A", "esdc2a0": "ESDC2A0", "esdc2aw": "ESDC2AW"}
SAT = (0.09, 0.38)            # S(1.0), S(1.2) of ieee14.dyr's GENROU records
# IEEEG1 of ieee14.dyr (JBUS M K T1 T2 T3 UO UC PMAX PMIN T4 K1 K2 T5 K3 K4 T6 K5 K6 T7 K7 K8), UO/UC +-10
IEEEG1 = "0 0 20 0.1 0 0.2 10 -10 0.95 0 0.1 0 0 0 0 0 0 0 0 0 0.3 0"
# ESDC2A with kundur_full.dyr's EXDC2 data (TR KA TA TB TC VRMAX VRMIN KE TE KF TF1 SWITCH E1 SE1 E2 SE2)
ESDC2A = "0.02 20.0 0.02 1.0 1.0 5.2 -4.16 1.0 0.83 0.0754 1.246 0 0 0 0 0"
ESDC2A0 = "0.0 20.0 0.02 1.0 1.0 5.2 -4.16 1.0 0.83 0.0754 1.246 0 0 0 0 0"     # TR = 0
ESDC2AW = "0.0 20.0 0.02 1.0 1.0 99.0 -99.0 1.0 0.83 0.0754 1.246 0 0 0 0 0"   # TR = 0, limits out of reach
# ST2CUT of ieee14.dyr bus 2 (MODE BUSR MODE2 BUSR2 K1 K2 T1 .. T10 LSMAX LSMIN VCU VCL)
ST2CUT = "1 0 0 0 10.0 0.0 0.0 0.0 3.0 3.0 0.15 0.05 0.15 0.05 0.15 0.05 0.05 -0.05 0.0 0.0"
ST2CUT3 = "3 0 0 0 -1.0 0.0 0.02 0.0 3.0 3.0 0.15 0.05 0.15 0.05 0.15 0.05 0.05 -0.05 0.0 0.0"   # MODE 3, K1 -1, T1 0.02
# ESST3A of ieee14.dyr (TR VIMAX VIMIN KM TC TB KA TA VRMAX VRMIN KG KP KI VBMAX KC XL VGMAX THETAP TM VMMAX VMMIN)
ESST3A = "0.02 0.2 -0.2 8.0 1.0 5.0 20.0 0.0 99.0 -99.0 1.0 3.67 0.0 5.48 0.01 0.0 3.86 3.33 0.4 99.0 0.0"


# ---- governors IEESGO, HYGOV, GAST (issue 24; see the module docstring for ANDES's departures from PSS/E)
Z_KUNDUR = 9.0                # M_B / S_b of Kundur's machines (MBASE 900, S_b 100)
# IEESGO of nordic44's N44_BC.dyr (T1 T2 T3 T4 T5 T6 K1 K2 K3 PMAX PMIN) with K1 = 20 (the file's is 0: no
# speed feedback). ANDES 2.0 does not scale K1 to the system base: its file gets K1 x M_B/S_b.
IEESGO = {"dess": "0.01 0.0 0.15 0.3 8.0 0.4 20.0 0.7 0.43 1.0 0.0",
          "andes": f"0.01 0.0 0.15 0.3 8.0 0.4 {20.0 * Z_KUNDUR:g} 0.7 0.43 1.0 0.0"}
# HYGOV of nordic44 (R r Tr Tf Tg VELM GMAX GMIN TW At Dturb qNL) with VELM 1 pu/s (out of reach; the file's 0.1),
# and the data where ANDES 2.0's implementation equals PSS/E's: integral gain 1 (ANDES, on its system-base gate)
# = M_B/(S_b r Tr) (PSS/E), so dess's Tr = 9/0.4 = 22.5 s (ANDES ignores Tr); ANDES's flow integrator is not
# scaled to the system base, so its file gets TW x S_b/M_B, and its D_t is scaled twice, so D_t x S_b/M_B.
HYGOV = {"dess": "0.06 0.4 22.5 0.05 0.2 1.0 1.0 0.0 1.0 1.0577 0.5 0.1",
         "andes": f"0.06 0.4 22.5 0.05 0.2 1.0 1.0 0.0 {1.0 / Z_KUNDUR:.12g} 1.0577 {0.5 / Z_KUNDUR:.12g} 0.1"}
# GAST (R T1 T2 T3 AT KT VMAX VMIN Dturb): PSS/E's example values (R 0.05, T1 0.4, T2 0.1, T3 3, AT 1, KT 2,
# VMAX 1, VMIN -0.05, Dturb 0); the same file on both sides (ANDES scales each power to the system base as PSS/E)
GAST = "0.05 0.4 0.1 3.0 1.0 2.0 1.0 -0.05 0.0"
GOVERNOR_VARIANTS = {"ieesgo": ("IEESGO", IEESGO), "hygov": ("HYGOV", HYGOV), "gast": ("GAST", {"dess": GAST,
                                                                                            "andes": GAST})}


def _genrou_records() -> list[list[str]]:
    """Tokens of kundur_full.dyr's GENROU records (bus 'GENROU' id 14 constants)."""
    recs = [r.split() for r in BASE_DYR.read_text().split("/") if re.search(r"'\s*GENROU\s*'", r)]
    assert len(recs) == 4 and all(len(t) == 17 for t in recs)
    return recs


def variant_text(variant: str, side: str = "dess") -> str:
    """The variant's dyr; ``side`` andes: the governor variants' data as ANDES 2.0 needs it to run the same model."""
    out = []
    for tok in _genrou_records():
        tok = list(tok)
        if variant == "sat":
            tok[15], tok[16] = f"{SAT[0]:g}", f"{SAT[1]:g}"
        if variant == "gensal" and side == "andes":        # GENROU with Xq1 = Xq: GENSAL's circuit
            tok[12] = tok[10]
        if variant == "gensal" and side == "dess":         # bus 'GENSAL' id Td10 Td20 Tq20 H D Xd Xq Xd1 Xd2 Xl S10 S12
            tok = [tok[0], "'GENSAL'", tok[2], tok[3], tok[4], tok[6], tok[7], tok[8], tok[9], tok[10], tok[11],
                   tok[13], tok[14], tok[15], tok[16]]
        out.append(" ".join(tok) + " /")
        if variant in ("esst3a", "st2cut", "st2cut3", "ieeest"):
            out.append(f"{tok[0]} 'ESST3A' {tok[2]} {ESST3A} /")
        if variant in ESDC2A_VARIANTS:
            out.append(f"{tok[0]} 'ESDC2A' {tok[2]} {globals()[ESDC2A_VARIANTS[variant]]} /")
        if variant == "st2cut":
            out.append(f"{tok[0]} 'ST2CUT' {tok[2]} {ST2CUT} /")
        if variant == "st2cut3":
            out.append(f"{tok[0]} 'ST2CUT' {tok[2]} {ST2CUT3} /")
        if variant == "ieeest":
            out.append(f"{tok[0]} 'IEEEST' {tok[2]} {IEEEST} /")
        if variant == "ieeeg1":
            out.append(f"{tok[0]} 'IEEEG1' {tok[2]} {IEEEG1} /")
        if variant in GOVERNOR_VARIANTS:
            model, data = GOVERNOR_VARIANTS[variant]
            out.append(f"{tok[0]} '{model}' {tok[2]} {data[side]} /")
    return "\n".join(out) + "\n"


def variant_dyr(variant: str, folder: str, side: str = "dess") -> Path:
    p = Path(folder) / f"kundur_{variant}.dyr"
    p.write_text(variant_text(variant, side))
    return p


def run(variant: str, clear: float, h: float = H_STEP, tf: float = TF) -> dict:
    AC._quiet_andes()
    AC._CURRENT["name"] = "kundur"
    AN._restore_angles_too()
    with tempfile.TemporaryDirectory() as tmp:
        ss = andes.load(str(RAW), addfile=str(variant_dyr(variant, tmp, "andes")), setup=False, default_config=True,
                        no_output=True, config_option=AC.andes_options(h))
        tc = T_FAULT + clear
        ss.add("Fault", dict(idx="F1", bus=FAULT_BUS, tf=T_FAULT, tc=tc, xf=AC.FAULT_XF, rf=0.0))
        ss.add("Toggle", dict(idx="T1", model="Line", dev=AC._line_idx(ss, *TRIP), t=tc))
        ss.setup()
    t_raw, x, y, wall = AC.run_tds(ss, tf)
    if t_raw[-1] < tf - 1e-9:
        raise RuntimeError(f"ANDES stopped at {t_raw[-1]:.3f} s")
    from plant_server.cases.psse_raw import read_raw
    case = read_raw(RAW)
    where = {}
    g = ss.GENROU
    for k in range(g.n):
        for mdl in (ss.PV, ss.Slack):
            ids = list(mdl.idx.v)
            if g.gen.v[k] in ids:
                j = ids.index(g.gen.v[k])
                where[(int(mdl.bus.v[j]), str(mdl.subidx.v[j]).strip())] = int(g.delta.a[k])
    d = x[:, [where[gid] for gid in case.gen_ids]]
    t = np.round(np.arange(int(round(tf / GRID_DT)) + 1) * GRID_DT, 10)
    return {"t": t, "delta": AC._to_grid(t_raw, d, t), "wall_s": wall, "gen_ids": case.gen_ids}


def write(variant: str, res: dict, clear: float, cmd: str) -> Path:
    cols = {"t_s": res["t"]}
    for j, (b, m) in enumerate(res["gen_ids"]):
        cols[f"delta_{b}_{m}_rad"] = res["delta"][:, j]
    hdr = [
        f"# ANDES {andes.__version__} reference, one model alone (validation/andes_models.py, variant {variant}): "
        "kundur/kundur.raw + the four GENROU records of kundur_full.dyr, no exciter, no governor"
        + (f", GENROU saturation S10={SAT[0]:g} S12={SAT[1]:g} on every machine" if variant == "sat" else "")
        + (" as GENSAL (dess) / GENROU with Xq1 = Xq (ANDES: the same circuit)" if variant == "gensal" else "")
        + (f", IEEEG1 on every machine ({IEEEG1})" if variant == "ieeeg1" else "")
        + (f", ESST3A on every machine ({ESST3A})" if variant in ("esst3a", "st2cut", "st2cut3", "ieeest") else "")
        + (f", IEEEST on every machine ({IEEEST})" if variant == "ieeest" else "")
        + (f", ST2CUT on every machine ({ST2CUT3})" if variant == "st2cut3" else "")
        + (f", ST2CUT on every machine ({ST2CUT})" if variant == "st2cut" else "")
        + (f", ESDC2A on every machine ({globals()[ESDC2A_VARIANTS[variant]]})" if variant in ESDC2A_VARIANTS
           else "")
        + (f", {GOVERNOR_VARIANTS[variant][0]} on every machine (ANDES's data: "
           f"{GOVERNOR_VARIANTS[variant][1]['andes']})" if variant in GOVERNOR_VARIANTS else "") + "; "
        "loads constant impedance in TDS (p2z=q2z=1), power flow NR tol 1e-10, no Q limits.",
        f"# Event: 3-phase fault at bus {FAULT_BUS} (rf=0, xf={AC.FAULT_XF:g} pu) at t={T_FAULT:g} s, cleared after "
        f"{clear:g} s by removing the fault and opening line {TRIP[0]}-{TRIP[1]} circuit {TRIP[2]}; pre-fault bus "
        f"angles as the Newton guess after the clearing. tf={TF:g} s.",
        f"# Integrator: implicit trapezoid, h=1/{round(1 / H_STEP)} s, Newton tol {AC.TDS_TOL:g}; linear "
        f"interpolation to a {GRID_DT:g}-s grid. delta absolute (rad), slack-bus voltage angle 0 at t=0.",
        f"# Generated {_dt.date.today().isoformat()} by: {cmd}",
    ]
    path = OUT_DIR / f"andes_kundur_{variant}.csv"
    with open(path, "w", newline="") as fh:
        fh.write("\n".join(hdr) + "\n")
        pd.DataFrame(cols).to_csv(fh, index=False, float_format="%.10g", lineterminator="\n")
    return path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--variant", action="append", choices=list(CLEAR), help="(repeatable; default: all)")
    a = ap.parse_args(argv)
    cmd = "python validation/andes_models.py " + " ".join(sys.argv[1:] if argv is None else argv)
    for v in a.variant or list(CLEAR):
        res = run(v, CLEAR[v])
        print(f"{v}: ANDES TDS {res['wall_s']:.1f} s wall -> {write(v, res, CLEAR[v], cmd.strip())}", flush=True)
    return 0


if __name__ == "__main__":
    os.environ.setdefault("PYTHONPATH", str(REPO))
    sys.exit(main())
