"""ANDES reference for the dess detailed model on nordic44 (ANDES's andes/cases/nordic44: N44_BC.raw + N44_BC.dyr,
from ALSETLab's Nordic44-Nordpool; read from the installed ANDES, GPL-3: not copied).

The dyr (``dyr_text``), written here for each side, is N44_BC.dyr with every record that has an ANDES reference:
30 GENROU, 50 GENSAL, 14 SEXS, 30 IEESGO, 50 HYGOV. Dropped on both sides (no reference: ANDES 2.0 has no IEEET2
or STAB2A model and reads SCRX as a SEXS with default data): 12 IEEET2, 54 SCRX, 53 STAB2A. Where ANDES 2.0
departs from PSS/E, both sides get the data on which the two implementations are the same model:

  * GENSAL: ANDES 2.0 has no GENSAL; it builds a GENROU with X'q = X'd, T'q0 = T'd0, X''q = X''d from the record.
    dess's GENSAL is PSS/E's (X'q = X_q, one q-axis circuit), so the dess side gets the same GENROU records
    (``gensal="genrou"``); with the file's GENSAL (``gensal="gensal"``) dess differs from ANDES by that model.
  * HYGOV: ANDES's PI integrates with gain 1 on its system-base gate, PSS/E's with M_B/(S_b r Tr): the dess side
    gets Tr = M_B/(S_b r) (S_b = 1000 MVA, M_B the machine's MBASE; ANDES ignores Tr); ANDES's flow integrator
    and D_turb are not rescaled to the system base: the ANDES side gets TW x S_b/M_B and Dturb x S_b/M_B
    (plant_server/detailed/governor_psse.py; validation/andes_models.py checks HYGOV alone on Kundur).
  * IEESGO: K1 = 0 in every record (no speed feedback), so ANDES's unscaled K1 does not matter here.

Event: a three-phase fault (rf = 0, xf = 1e-8 pu) at bus FAULT_BUS at t = 0.5 s, cleared after CLEAR s with line
TRIP opened (a parallel circuit stays). Both sides: power flow NR tol 1e-10, no Q limits; loads constant impedance
in the TDS; governors on. ANDES implicit trapezoid at h = 1/1200 s with the pre-fault bus angles as the Newton
guess after the clearing (validation/andes_npcc.py's ``_restore_angles_too``); the post-fault network solution is
checked: 10 ms after the clearing the faulted bus must carry a voltage (a false root has it at ~0 V).

ANDES 2.0's raw reader needs two corrections on this file (``_andes_on_the_file_base``), without which its power
flow diverges: it reads the file (SBASE 1000 MVA) with its branch lines' Sn at 100 MVA, so their impedances come out
10 times the file's (``System.mva=1000`` and every Line's Sn = 1000 here), and it drops the branch-end shunts GI, BI,
GJ, BJ (5101-5501: -0.974 and +0.974 pu; added here as bus Shunts). Then the two power flows agree
(``_check_power_flow`` refuses a bus-voltage difference above 1e-4 pu; the raw's own solved voltages are 0.0036 pu
from both, PSS/E's Q limits and tap control not being modelled on either side). Several machines on one bus: one
StaticGen per bus with dess's power split (``_one_static_gen_per_bus``).

Measured 2026-12-21 (dess's file with GENSAL as ANDES's GENROU): rotor angles within 0.0039 deg of ANDES over 5 s;
with the file's GENSAL (PSS/E's, as dess runs it) 6.4 deg (1.3 deg at t = 0): the GENSAL model, not checked.
CCT: dess's is 0.5903 s (search to 0.1 ms: 0.59033-0.59043 s); ANDES is stable at 0.5895 s and unstable at
0.5913 s (``--cct-at``, tests/data/andes_nordic44_cct.csv), so the two differ by less than 1 ms. Those runs need
another Newton guess after the clearing (``_restore_moved_angles``: with the pre-fault angles ANDES lands on a
false root after a 0.59-s fault, bus 6500 at -0.662 pu). An ANDES run takes 2-5 min here.

Stored (tests/data/andes_nordic44.csv): delta (rad, absolute) per machine in the raw's generator order on a
0.01-s grid over 0..5 s.

Usage:  python validation/andes_nordic44.py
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

OUT = REPO / "tests" / "data" / "andes_nordic44.csv"
RAW = AC.ANDES_CASES / "nordic44" / "N44_BC.raw"
DYR = AC.ANDES_CASES / "nordic44" / "N44_BC.dyr"
NO_REFERENCE = ("IEEET2", "SCRX", "STAB2A")
FAULT_BUS, TRIP = 6500, (6500, 6700, "1")
T_FAULT, CLEAR, TF, GRID_DT = 0.5, 0.1, 5.0, 0.01
H_STEP = 1.0 / 1200.0


def _records() -> list[list[str]]:
    """Tokens of each record of N44_BC.dyr (BUS 'MODEL' ID constants)."""
    return [r.split() for r in DYR.read_text().split("/") if r.split()]


def _mbase() -> dict:
    from plant_server.cases.psse_raw import read_raw
    c = read_raw(RAW)
    return {gid: float(m) for gid, m in zip(c.gen_ids, c.gen["mBase_MVA"])}, float(c.base_mva)


def dyr_text(side: str = "dess", gensal: str = "genrou") -> str:
    """The dyr of ``side`` (dess | andes; module docstring); ``gensal`` (dess side): genrou = the GENROU ANDES
    builds from each GENSAL record, gensal = the file's GENSAL."""
    mb, sb = _mbase()
    out = []
    for tok in _records():
        model = tok[1].strip("'").upper()
        if model in NO_REFERENCE:
            continue
        tok = list(tok)
        z = mb[(int(tok[0]), tok[2].strip("'").strip())] / sb
        if model == "GENSAL" and (side == "andes" or gensal == "genrou"):
            # BUS 'GENSAL' ID Td10 Td20 Tq20 H D Xd Xq Xd1 Xd2 Xl S10 S12 -> GENROU with Tq10 = Td10, Xq1 = Xd1
            td10, td20, tq20, h, d, xd, xq, xd1, xd2, xl, s10, s12 = tok[3:15]
            tok = [tok[0], "'GENROU'", tok[2], td10, td20, td10, tq20, h, d, xd, xq, xd1, xd1, xd2, xl, s10, s12]
        if model == "HYGOV":
            # BUS 'HYGOV' ID R r Tr Tf Tg VELM GMAX GMIN TW At Dturb qNL
            if side == "dess":
                tok[5] = f"{z / float(tok[4]):.12g}"
            else:
                tok[11] = f"{float(tok[11]) / z:.12g}"
                tok[13] = f"{float(tok[13]) / z:.12g}"
        out.append(" ".join(tok) + " /")
    return "\n".join(out) + "\n"


def write_dyr(folder, side: str = "dess", gensal: str = "genrou") -> Path:
    p = Path(folder) / f"n44_{side}_{gensal}.dyr"
    p.write_text(dyr_text(side, gensal))
    return p


def _line_idx(ss, a: int, b: int, ckt: str):
    """The ANDES Line of circuit ``ckt`` of a-b (ANDES numbers a raw's branches, then transformers, in file
    order; as andes_cases._line_idx)."""
    from plant_server.cases.psse_raw import read_raw
    return ss.Line.idx.v[read_raw(RAW).branch_index(a, b, ckt)]


def _one_static_gen_per_bus(ss) -> int:
    """ANDES's power flow is singular with several PV (or Slack) generators on one bus (their equations v = v0
    repeat): keep the first StaticGen of each bus, with the bus's total scheduled P, switch the others off and point
    every machine of the bus at the kept one with its share (gammap, gammaq: ANDES's way of several SynGens on one
    StaticGen). The shares are dess's power-flow split (plant_server/powerflow.py: scheduled P each, the swing
    bus's balance by MBASE; Q as the file's Q_g), so both sides start from the same machine powers. Before
    setup. Returns the number of StaticGens switched off."""
    from plant_server.cases.psse_raw import read_raw
    from plant_server.powerflow import solve_power_flow
    case = read_raw(RAW)
    S = solve_power_flow(case).S_gen
    share = {}
    for b in set(int(x) for x in case.gen_buses):
        ks = [k for k, g in enumerate(case.gen_ids) if g[0] == b]
        for k in ks:
            share[case.gen_ids[k]] = (S[k].real / sum(S[j].real for j in ks), S[k].imag / sum(S[j].imag for j in ks))
    static = {}                                     # StaticGen idx -> (model, position, (bus, id))
    for mdl in (ss.Slack, ss.PV):
        for j, idx in enumerate(mdl.idx.v):
            static[idx] = (mdl, j, (int(mdl.bus.v[j]), str(mdl.subidx.v[j]).strip()))
    kept: dict = {}
    off = 0
    for idx, (mdl, j, gid) in static.items():
        if gid[0] not in kept:
            kept[gid[0]] = idx
            continue
        mdl.u.v[j] = 0
        off += 1
    for idx, (mdl, j, gid) in static.items():
        if kept[gid[0]] == idx:
            ks = [k for k, g in enumerate(case.gen_ids) if g[0] == gid[0]]
            mdl.p0.v[j] = float(sum(case.gen["Pg_MW"][k] for k in ks)) / case.base_mva
    g = ss.GENROU
    for i in range(g.n):
        mdl, j, gid = static[g.gen.v[i]]
        g.gen.v[i] = kept[gid[0]]
        g.gammap.v[i], g.gammaq.v[i] = share[gid]
    return off


def _andes_on_the_file_base(ss) -> None:
    """Before setup, what ANDES 2.0's raw reader misses here: the branch lines' base (it gives them Sn = 100 MVA;
    their impedances are on SBASE, 1000 MVA) and the branch-end shunts GI, BI, GJ, BJ (it drops them; branch
    5101-5501 has -0.974 pu at 5101 and +0.974 at 5501; ANDES's Line would put one value at both ends): each is
    added as a bus Shunt (the same admittance while the branch is in service; the tripped line is not one of
    them)."""
    for i in range(ss.Line.n):
        ss.Line.Sn.v[i] = ss.config.mva
    text = RAW.read_text().splitlines()
    a = next(i for i, ln in enumerate(text) if "BEGIN BRANCH DATA" in ln)
    b = next(i for i, ln in enumerate(text) if "END OF BRANCH DATA" in ln)
    vn = dict(zip((int(x) for x in ss.Bus.idx.v), ss.Bus.Vn.v))
    for k, ln in enumerate(text[a + 1:b]):
        f = ln.split(",")
        ends = ((int(f[0]), float(f[9]), float(f[10])), (int(f[1]), float(f[11]), float(f[12])))
        if {ends[0][0], ends[1][0]} == set(TRIP[:2]) and any(g or b_ for _, g, b_ in ends):
            raise RuntimeError("the tripped branch has end shunts: a bus Shunt would stay after the trip")
        for j, (bus, g, b_) in enumerate(ends):
            if g or b_:
                ss.add("Shunt", dict(idx=f"end{k}_{j}", bus=bus, Sn=ss.config.mva, Vn=vn[bus], g=g, b=b_))


def _check_power_flow(ss) -> float:
    """The largest bus-voltage difference (pu, complex) between ANDES's power flow and dess's; above 1e-4 pu the
    two do not solve the same network and no reference is stored."""
    from plant_server.cases.psse_raw import read_raw
    from plant_server.powerflow import solve_power_flow
    case = read_raw(RAW)
    V = solve_power_flow(case).V
    buses = [int(b) for b in ss.Bus.idx.v]
    va = np.array(ss.Bus.v.v) * np.exp(1j * np.array(ss.Bus.a.v))
    dv = float(np.max(np.abs(va - np.array([V[case.bus_index(b)] for b in buses]))))
    if not dv < 1e-4:
        raise RuntimeError(f"ANDES's power flow differs from dess's by {dv:.4f} pu (a bus voltage): not the same "
                           f"network (module docstring)")
    return dv


def _restore_moved_angles() -> None:
    """For the long faults of a CCT run (0.59 s here): the pre-fault bus angles (andes_npcc.py's guess) are too far
    from the post-fault root once the machines have moved (measured: bus 6500 at -0.662 pu 10 ms after a 0.5894-s
    clearing, a false root). The Newton guess of the first post-fault step is then the faulted-state angles of the
    buses that kept a voltage (> 0.5 pu) and, for the others, their pre-fault angles moved by the mean shift of
    those. It changes only Newton's starting point; ``run`` still checks the faulted bus's voltage. Idempotent."""
    from andes.models.timer import Fault
    AN._restore_angles_too()
    if getattr(Fault, "_dess_moved", False):
        return
    clear1 = Fault.clear_fault

    def clear_fault(self, is_time):
        bus = self.system.Bus
        y = self.system.dae.y
        a_now, v_now = np.array(y[bus.a.a]), np.array(y[bus.v.a])
        action = clear1(self, is_time)
        if action and getattr(self, "_angles", None) is not None:
            ok = v_now > 0.5
            a0 = np.asarray(self._angles)
            y[bus.a.a] = np.where(ok, a_now, a0 + np.mean(a_now[ok] - a0[ok]))
        return action

    Fault.clear_fault, Fault._dess_moved = clear_fault, True


def run(clear: float = CLEAR, h: float = H_STEP, tf: float = TF, stop_at_180: bool = False) -> dict:
    AC._quiet_andes()
    AN._restore_angles_too()
    if stop_at_180:
        _restore_moved_angles()
    with tempfile.TemporaryDirectory() as tmp:
        ss = andes.load(str(RAW), addfile=str(write_dyr(tmp, "andes")), setup=False, default_config=True,
                        no_output=True, config_option=AC.andes_options(h, stop_at_180) + ["System.mva=1000"])
        _andes_on_the_file_base(ss)
        gens = {i: ss.GENROU.gen.v[i] for i in range(ss.GENROU.n)}     # before the redirection: (bus, id) below
        where_gen = {}
        for mdl in (ss.PV, ss.Slack):
            for j, idx in enumerate(mdl.idx.v):
                where_gen[idx] = (int(mdl.bus.v[j]), str(mdl.subidx.v[j]).strip())
        _one_static_gen_per_bus(ss)
        tc = T_FAULT + clear
        ss.add("Fault", dict(idx="F1", bus=FAULT_BUS, tf=T_FAULT, tc=tc, xf=AC.FAULT_XF, rf=0.0))
        ss.add("Toggle", dict(idx="T1", model="Line", dev=_line_idx(ss, *TRIP), t=tc))
        ss.setup()
    ss.PFlow.run()
    if not ss.PFlow.converged:
        raise RuntimeError("ANDES power flow did not converge")
    dv = _check_power_flow(ss)
    t_raw, x, y, wall = AC.run_tds(ss, tf)
    if t_raw[-1] < tf - 1e-9 and not stop_at_180:
        raise RuntimeError(f"ANDES stopped at {t_raw[-1]:.3f} s")
    k = int(np.searchsorted(t_raw, T_FAULT + clear + 0.01))
    v_after = float(y[k, ss.Bus.v.a[list(ss.Bus.idx.v).index(FAULT_BUS)]])
    if not v_after > 0.3:
        raise RuntimeError(f"ANDES: bus {FAULT_BUS} at {v_after:.3f} pu 10 ms after the clearing: a false root")
    from plant_server.cases.psse_raw import read_raw
    case = read_raw(RAW)
    g = ss.GENROU
    where = {where_gen[gens[i]]: int(g.delta.a[i]) for i in range(g.n)}
    d = x[:, [where[gid] for gid in case.gen_ids]]
    spread = float(np.nanmax(np.degrees(d.max(axis=1) - d.min(axis=1))))
    if stop_at_180:                        # a CCT run: stable = the spread stays below 180 deg to tf (as dess)
        if t_raw[-1] < tf - 1e-9 and spread < 180:
            raise RuntimeError(f"ANDES stopped at {t_raw[-1]:.3f} s before any loss of synchronism")
        return {"clear": clear, "stable": bool(spread < 180 and t_raw[-1] >= tf - 1e-9), "max_spread_deg": spread,
                "reached_s": float(t_raw[-1]), "wall_s": wall}
    t = np.round(np.arange(int(round(tf / GRID_DT)) + 1) * GRID_DT, 10)
    return {"t": t, "delta": AC._to_grid(t_raw, d, t), "wall_s": wall, "gen_ids": case.gen_ids,
            "v_after": v_after, "pf_dv": dv}


def write(res: dict, cmd: str) -> Path:
    cols = {"t_s": res["t"]}
    for j, (b, m) in enumerate(res["gen_ids"]):
        cols[f"delta_{b}_{m}_rad"] = res["delta"][:, j]
    hdr = [
        f"# ANDES {andes.__version__} reference (validation/andes_nordic44.py): nordic44/N44_BC.raw + N44_BC.dyr "
        "with the records that have an ANDES reference (30 GENROU, 50 GENSAL as ANDES's GENROU, 14 SEXS, 30 IEESGO, "
        "50 HYGOV with TW, Dturb x S_b/M_B); IEEET2, SCRX, STAB2A dropped; governors on; loads constant impedance "
        "in TDS (p2z=q2z=1), power flow NR tol 1e-10, no Q limits; ANDES on the file's 1000-MVA base with the "
        f"branch-end shunts as bus shunts (its power flow {res['pf_dv']:.1e} pu from dess's).",
        f"# Event: 3-phase fault at bus {FAULT_BUS} (rf=0, xf={AC.FAULT_XF:g} pu) at t={T_FAULT:g} s, cleared after "
        f"{CLEAR:g} s by removing the fault and opening line {TRIP[0]}-{TRIP[1]} circuit {TRIP[2]}; pre-fault bus "
        f"angles as the Newton guess after the clearing (bus {FAULT_BUS} at {res['v_after']:.3f} pu 10 ms after "
        f"it). tf={TF:g} s.",
        f"# Integrator: implicit trapezoid, h=1/{round(1 / H_STEP)} s, Newton tol {AC.TDS_TOL:g}; linear "
        f"interpolation to a {GRID_DT:g}-s grid. delta absolute (rad). TDS wall {res['wall_s']:.0f} s.",
        f"# Generated {_dt.date.today().isoformat()} by: {cmd}",
    ]
    with open(OUT, "w", newline="") as fh:
        fh.write("\n".join(hdr) + "\n")
        pd.DataFrame(cols).to_csv(fh, index=False, float_format="%.10g", lineterminator="\n")
    return OUT


CCT_OUT = REPO / "tests" / "data" / "andes_nordic44_cct.csv"


def write_cct(rows: list[dict], cmd: str) -> Path:
    """ANDES's stability at the given clearing times (criterion: rotor-angle spread < 180 deg over TF, as dess)."""
    hdr = [f"# ANDES {andes.__version__} (validation/andes_nordic44.py --cct-at): the event of andes_nordic44.csv "
           f"with the clearing time varied; stable = every machine's rotor-angle spread < 180 deg to tf={TF:g} s "
           f"(ANDES's own 180-deg check ends an unstable run); h=1/{round(1 / H_STEP)} s.",
           f"# Generated {_dt.date.today().isoformat()} by: {cmd}"]
    with open(CCT_OUT, "w", newline="") as fh:
        fh.write("\n".join(hdr) + "\n")
        pd.DataFrame(rows)[["clear", "stable", "max_spread_deg", "reached_s"]].to_csv(
            fh, index=False, float_format="%.6g", lineterminator="\n")
    return CCT_OUT


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cct-at", type=float, nargs="+", metavar="S",
                    help="only ANDES's stability at these clearing times (s) -> tests/data/andes_nordic44_cct.csv")
    a = ap.parse_args(argv)
    if a.cct_at:
        rows = [run(c, stop_at_180=True) for c in a.cct_at]
        for r in rows:
            print(f"clear {r['clear']:.4f} s: stable {r['stable']} (max spread {r['max_spread_deg']:.1f} deg)")
        cmd = "python validation/andes_nordic44.py --cct-at " + " ".join(f"{c:g}" for c in a.cct_at)
        print(write_cct(rows, cmd), flush=True)
        return 0
    res = run()
    print(f"nordic44: ANDES TDS {res['wall_s']:.1f} s wall -> {write(res, 'python validation/andes_nordic44.py')}",
          flush=True)
    return 0


if __name__ == "__main__":
    os.environ.setdefault("PYTHONPATH", str(REPO))
    sys.exit(main())
