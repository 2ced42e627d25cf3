"""ANDES reference for the dess detailed model on WECC 179-bus with every record of wecc_full.dyr.

The case files are ANDES's own (``andes/cases/wecc/wecc.raw`` + ``wecc_full.dyr``: 29 GENROU with saturation,
17 EXST1, 8 ESDC2A, 4 ESST3A, 25 ST2CUT, 4 IEEEST, 29 IEEEG1), read from the installed ANDES (GPL-3: not copied).
Both sides read the same copy of the dyr (``variant_dyr``), changed in one place only: the ESDC2A records' T_R is
written as 0 (it is 0.02 s in the file). ANDES 2.0's ESDC2A builds the T_R transducer but feeds its summing point
the bus voltage itself (``vi = vref - v - WF_y``; andes/models/exciter/esdc2a.py), so it has no T_R at all, where
PSS/E's ESDC2A (and dess) has 1/(1 + s T_R); with T_R = 0 the two define the same model (validation/andes_models.py
esdc2a checks that alone on Kundur). The IEEEG1 records' valve rate limits UO, UC (+-1 pu/s in the file) are
written as +-VALVE_RATE (out of reach on both sides): PSS/E (and dess) applies them to the valve on the machine base,
ANDES 2.0 unscaled to its system-base valve, i.e. 1/12 to 1/69 of PSS/E's rate on these machines (MBASE 1200 to
6900 MVA); with the file's values ANDES is 62 deg from dess over 5 s, and dess never reaches +-1 pu/s (its run is the
same with +-99). dess reads the copy with ``--pss pss1a`` (the file's stabilisers) and
``--governor`` (its IEEEG1 records) under ``--strict``.

Both sides: power flow NR tol 1e-10, no Q limits; loads constant impedance in the TDS; a three-phase fault (rf = 0,
xf = 1e-8 pu) at bus 75 at t = 0.5 s, cleared after CLEAR s with line 68-75 circuit 1 opened (the event of the
classical WECC reference, validation/andes_cases.py); ANDES implicit trapezoid at h = 1/600 s, the pre-fault bus
angles as the Newton guess after the clearing (validation/andes_npcc.py's ``_restore_angles_too``, with its check
that the faulted bus carries a voltage 10 ms after the clearing); stability = 180-deg rotor-angle spread over 5 s.

Measured (2026-12-21): rotor angles within 0.037 deg of ANDES over 5 s (6e-4 deg at t = 0); CCT: ANDES stable at
0.2133 s, unstable at 0.2134 s (four ``--cct-at`` runs), dess 0.21318-0.21328 s. Eigenvalues: the ten
least-damped modes within 1e-3 1/s without the stabilisers (nopss 4.4e-4, noesdc2a 9.8e-4), not with them (ST2CUT
alone 3.6e-3, IEEEST alone 0.076, every record 0.076). ANDES's EIG is not the linearisation of ANDES's own
equations there; validation/andes_fd_eig.py builds that one (central differences of the residual its TDS solves) and
shows why: EIG puts a 1 on the diagonal of the unknown of IEEEST's zero-constant filter (0 = u - y, y a state:
``_regularize_dead_columns``) and holds ESST3A's V_E constant. Against that reference, with ESST3A's K_I and X_L
times S_b/MBASE on the ANDES side (ANDES 2.0's V_E takes the system-base current, 16-53 times PSS/E's here), the ten
least-damped modes of dess with every record are within 7.5e-6 (tests/plant_server/test_wecc_full.py). ANDES's TDS took
5.5-11.5 min wall per run on the loaded 2-core host.

Stored: tests/data/andes_wecc_full.csv, delta (rad, absolute, slack-bus voltage angle 0 at t = 0) per machine in
the raw's generator order on a 0.02-s grid over 0..5 s, the header naming the event and the CCT bracket;
tests/data/andes_wecc_full_eig.csv (``--eig``): ANDES's eigenvalues of the state matrix at the pre-fault
equilibrium (EIG routine, after TDS initialisation).

Usage:  python validation/andes_wecc.py [--no-cct] [--guess S] [--clear S]
        python validation/andes_wecc.py --cct-at S [S ...]    (stability at these clearings -> the stored bracket)
        python validation/andes_wecc.py --eig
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
import andes_npcc as AN  # noqa: E402

OUT_DIR = REPO / "tests" / "data"
RAW = AC.ANDES_CASES / "wecc" / "wecc.raw"
DYR = AC.ANDES_CASES / "wecc" / "wecc_full.dyr"
FAULT_BUS, TRIP = 75, (68, 75, "1")
T_FAULT, TF, GRID_DT = 0.5, 5.0, 0.02
CLEAR = 0.1
H_STEP = H_CCT = 1.0 / 600.0
# variants of the eigenvalue check (records removed from the copy, and the dess scenario fields that remove them)
VARIANTS = {"full": (), "nopss": ("ST2CUT", "IEEEST"), "noieeest": ("IEEEST",), "nost2cut": ("ST2CUT",),
            "noesdc2a": ("ESDC2A", "ST2CUT", "IEEEST")}
VALVE_RATE = 99.0       # IEEEG1 UO, -UC in the copy (pu/s): out of reach on both sides (module docstring)
MODELS = {"machine": {"GENROU": 29}, "exciter": {"EXST1": 17, "ESDC2A": 8, "ESST3A": 4},
          "pss": {"ST2CUT": 25, "IEEEST": 4}, "governor": {"IEEEG1": 29}}


def variant_text(variant: str = "full") -> str:
    """wecc_full.dyr with every ESDC2A's T_R (its first constant) written as 0 and every IEEEG1's valve rate limits
    UO, UC as +-VALVE_RATE (module docstring), without the records ``variant`` removes."""
    recs = DYR.read_text().split("/")
    out = []
    for r in recs:
        if any(re.search(rf"'\s*{m}\s*'", r) for m in VARIANTS[variant]):
            continue
        if re.search(r"'\s*ESDC2A\s*'", r):
            tok = r.split()                     # bus 'ESDC2A' id TR KA TA TB TC VRMAX VRMIN KE TE KF TF1 SW E1 SE1 E2 SE2
            assert len(tok) == 19, tok
            tok[3] = "0.0"
            r = "\n " + " ".join(tok) + " "
        if re.search(r"'\s*IEEEG1\s*'", r):
            tok = r.split()                     # bus 'IEEEG1' id JBUS M K T1 T2 T3 UO UC PMAX ...
            tok[9], tok[10] = f"{VALVE_RATE:g}", f"{-VALVE_RATE:g}"
            r = "\n " + " ".join(tok) + " "
        out.append(r)
    return "/".join(out)


def variant_dyr(folder, variant: str = "full") -> Path:
    p = Path(folder) / f"wecc_{variant}_esdc2a_tr0.dyr"
    p.write_text(variant_text(variant))
    return p


def build(clear: float | None, h: float, stop_at_180: bool = False, tmp: str | None = None, variant: str = "full",
          esst3a_psse: bool = False):
    """ANDES's system for ``variant``; ``esst3a_psse``: ESST3A's K_I, X_L times S_b/MBASE (andes_fd_eig.esst3a_psse:
    ANDES 2.0 feeds them the system-base current, PSS/E the machine base), so its ESST3A is PSS/E's (and dess's)."""
    AC._quiet_andes()
    AC._CURRENT["name"] = "wecc"
    AN._restore_angles_too()
    ss = andes.load(str(RAW), addfile=str(variant_dyr(tmp, variant)), setup=False, default_config=True,
                    no_output=True, config_option=AC.andes_options(h, stop_at_180))
    if clear is not None:
        tc = T_FAULT + clear
        ss.add("Fault", dict(idx="F1", bus=FAULT_BUS, tf=T_FAULT, tc=tc, xf=AC.FAULT_XF, rf=0.0))
        ss.add("Toggle", dict(idx="T1", model="Line", dev=AC._line_idx(ss, *TRIP), t=tc))
    if esst3a_psse:
        import andes_fd_eig
        andes_fd_eig.esst3a_psse(ss)
    ss.setup()
    return ss


def _delta_addresses(ss):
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
    return [where[gid] for gid in case.gen_ids], case.gen_ids


def _check_fault_cleared(ss, t, y, clear: float) -> float:
    """The faulted bus's voltage 10 ms after the clearing; below 0.3 pu ANDES sits on the false root (V = 0 at the
    faulted bus, andes_npcc.py) and the run is refused."""
    tc = T_FAULT + clear + 0.01
    if t[-1] < tc:
        return float("nan")
    v = y[int(np.searchsorted(t, tc)), ss.Bus.v.a[list(ss.Bus.idx.v).index(FAULT_BUS)]]
    if not v > 0.3:
        raise RuntimeError(f"ANDES: bus {FAULT_BUS} at {v:.3f} pu 10 ms after the clearing: a false root of the "
                           f"network equations")
    return float(v)


def run(clear: float, h: float = H_STEP, tf: float = TF, stop_at_180: bool = False, variant: str = "full",
        esst3a_psse: bool = False) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        ss = build(clear, h, stop_at_180, tmp, variant, esst3a_psse)
    t_raw, x, y, wall = AC.run_tds(ss, tf)
    v_after = _check_fault_cleared(ss, t_raw, y, clear)
    cols, gen_ids = _delta_addresses(ss)
    d = x[:, cols]
    spread = np.degrees(d.max(axis=1) - d.min(axis=1))
    reached = float(t_raw[-1])
    sep = bool(np.any(~np.isfinite(spread)) or np.nanmax(spread) >= 180)
    t = np.round(np.arange(int(round(tf / GRID_DT)) + 1) * GRID_DT, 10)
    grid = AC._to_grid(t_raw, d, t) if reached >= tf - 1e-9 else None
    return {"t": t, "delta": grid, "wall_s": wall, "reached_s": reached, "gen_ids": gen_ids, "v_after": v_after,
            "max_spread_deg": float(np.nanmax(spread)), "stable": (not sep) and reached >= tf - 1e-9}


def stable(clear: float) -> bool:
    r = run(clear, H_CCT, stop_at_180=True)
    if r["reached_s"] < TF - 1e-9 and r["max_spread_deg"] < 180:
        raise RuntimeError(f"ANDES TDS (clear {clear:.4f} s) stopped at {r['reached_s']:.3f} s before any loss "
                           f"of synchronism")
    print(f"  clear {clear:.4f} s: {'stable' if r['stable'] else 'unstable'} ({r['max_spread_deg']:.0f} deg, "
          f"{r['wall_s']:.0f} s wall)", flush=True)
    return r["stable"]


def cct_bracket(lo: float, hi: float, tol: float = 1e-3) -> tuple[float, float]:
    while not stable(lo):
        lo, hi = max(0.01, lo - 2 * (hi - lo)), lo
    while stable(hi):
        lo, hi = hi, hi + 2 * (hi - lo)
    lo_k, hi_k = round(lo / tol), round(hi / tol)
    while hi_k - lo_k > 1:
        mid = (lo_k + hi_k) // 2
        if stable(mid * tol):
            lo_k = mid
        else:
            hi_k = mid
        print(f"  wecc CCT bracket [{lo_k * tol:.4f}, {hi_k * tol:.4f}] s", flush=True)
    return lo_k * tol, hi_k * tol


def _header(clear: float) -> list[str]:
    return [
        f"# ANDES {andes.__version__} reference for the dess detailed model: wecc/wecc.raw + wecc_full.dyr from the "
        "ANDES package, every record (29 GENROU with saturation, 17 EXST1, 8 ESDC2A, 4 ESST3A, 25 ST2CUT, 4 IEEEST, "
        "29 IEEEG1), the ESDC2A records' TR written as 0 (ANDES 2.0's ESDC2A has no TR; see validation/andes_wecc.py);"
        " loads constant impedance in TDS (p2z=q2z=1), power flow NR tol 1e-10, no Q limits.",
        f"# Event: 3-phase fault at bus {FAULT_BUS} (rf=0, xf={AC.FAULT_XF:g} pu) at t={T_FAULT:g} s, cleared after "
        f"{clear:g} s by removing the fault and opening line {TRIP[0]}-{TRIP[1]} circuit {TRIP[2]}; pre-fault bus "
        f"angles as the Newton guess after the clearing. tf={TF:g} s.",
    ]


def write(res: dict, bracket, clear: float, cmd: str, cct_tol: float, variant: str = "full",
          esst3a_psse: bool = False) -> Path:
    cols = {"t_s": res["t"]}
    for j, (b, m) in enumerate(res["gen_ids"]):
        cols[f"delta_{b}_{m}_rad"] = res["delta"][:, j]
    hdr = _header(clear) + [
        f"# Integrator: implicit trapezoid, h=1/{round(1 / H_STEP)} s, Newton tol {AC.TDS_TOL:g}; linear "
        f"interpolation to a {GRID_DT:g}-s grid. delta absolute (rad), slack-bus voltage angle 0 at t=0. Bus "
        f"{FAULT_BUS} at {res['v_after']:.3f} pu 10 ms after the clearing.",
        (f"# CCT bracket (h=1/{round(1 / H_CCT)} s, 180-deg spread over {TF:g} s, {cct_tol * 1e3:g}-ms grid): "
         f"stable {bracket[0]:.4f} s, unstable {bracket[1]:.4f} s" if bracket else "# CCT: not searched (--no-cct)"),
        f"# Generated {_dt.date.today().isoformat()} by: {cmd}",
    ]
    name = "andes_wecc_full" + ("" if variant == "full" else f"_{variant}") + ("_psse" if esst3a_psse else "")
    path = OUT_DIR / f"{name}.csv"
    if variant != "full":
        hdr.insert(1, f"# Variant {variant}: records removed: {'+'.join(VARIANTS[variant])}")
    if esst3a_psse:
        hdr.insert(1, "# ESST3A's K_I, X_L times S_b/MBASE on the ANDES side (andes_fd_eig.esst3a_psse): ANDES 2.0 feeds "
                      "them the system-base machine current, PSS/E (and dess) the machine base; with this its ESST3A "
                      "is PSS/E's. dess reads the file as it is.")
    with open(path, "w", newline="") as fh:
        fh.write("\n".join(hdr) + "\n")
        pd.DataFrame(cols).to_csv(fh, index=False, float_format="%.10g", lineterminator="\n")
    return path


def write_bracket(results: dict, cmd: str) -> Path:
    """Replace the CCT line of tests/data/andes_wecc_full.csv by the bracket [largest stable, smallest unstable] of
    ``results`` (clearing time -> stable); refuses points that do not bracket (a stable one above an unstable one)."""
    lo = max((c for c, ok in results.items() if ok), default=None)
    hi = min((c for c, ok in results.items() if not ok), default=None)
    if lo is None or hi is None or lo > hi:
        raise RuntimeError(f"no bracket in {results}")
    path = OUT_DIR / "andes_wecc_full.csv"
    lines = path.read_text().splitlines()
    k = next(i for i, ln in enumerate(lines) if ln.startswith("# CCT"))
    lines[k] = (f"# CCT bracket (h=1/{round(1 / H_CCT)} s, 180-deg spread over {TF:g} s, ANDES's own 180-deg stop): "
                f"stable {lo:.4f} s, unstable {hi:.4f} s; points {sorted(results.items())} by: {cmd}")
    path.write_text("\n".join(lines) + "\n")
    return path


def eigenvalues(variant: str = "full") -> np.ndarray:
    with tempfile.TemporaryDirectory() as tmp:
        ss = build(None, H_STEP, tmp=tmp, variant=variant)
    return AC.eigenvalues_of(ss)


def write_eig(mus: dict, cmd: str) -> Path:
    """tests/data/andes_wecc_full_eig.csv: one row per eigenvalue and variant (variants already stored and not
    recomputed are kept)."""
    path = OUT_DIR / "andes_wecc_full_eig.csv"
    old = pd.read_csv(path, comment="#") if path.exists() else None
    rows = [(v, z.real, z.imag) for v, mu in mus.items() for z in sorted(mu, key=lambda z: (-z.real, z.imag))]
    if old is not None and "variant" in old:
        rows = [tuple(r) for r in old[~old["variant"].isin(list(mus))].itertuples(index=False)] + rows
    hdr = [
        f"# ANDES {andes.__version__} eigenvalues (EIG routine, state matrix after eliminating the algebraic "
        "variables) of wecc/wecc.raw + wecc_full.dyr (ESDC2A TR written as 0, see validation/andes_wecc.py) at the "
        "power-flow equilibrium, per variant (records removed: "
        + ", ".join(f"{v}: " + ("+".join(VARIANTS[v]) or "none") for v in VARIANTS) + "); loads constant "
        "impedance, power flow NR tol 1e-10, no Q limits. Units 1/s.",
        f"# Generated {_dt.date.today().isoformat()} by: {cmd}",
    ]
    with open(path, "w", newline="") as fh:
        fh.write("\n".join(hdr) + "\n")
        pd.DataFrame(rows, columns=["variant", "real", "imag"]).to_csv(fh, index=False, float_format="%.12g",
                                                                      lineterminator="\n")
    return path


# --------------------------------------------------------------------------------------------- dess side
def dess_scenario(folder, clear: float = CLEAR, tf: float = TF):
    from dess.config.scenario import Scenario
    return Scenario(case=str(RAW), dyr=str(variant_dyr(folder)), model="detailed", controller="none", pss="pss1a",
                    exciter="sexs", governor=True, strict=True, fault_bus=FAULT_BUS, trip=[list(TRIP)],
                    t_fault_s=T_FAULT, clear_s=clear, fault_x_pu=AC.FAULT_XF, tf_s=tf)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--no-cct", action="store_true")
    ap.add_argument("--guess", type=float, default=None, help="CCT search in [guess - 2 ms, guess + 2 ms]")
    ap.add_argument("--clear", type=float, default=CLEAR, help="clearing of the stored trajectory, s")
    ap.add_argument("--cct-tol", type=float, default=1e-3, help="width of the CCT bracket, s (default 1 ms)")
    ap.add_argument("--cct-at", type=float, nargs="+", default=None, metavar="S",
                    help="only: stability at these clearing times (s), the bracket they give written into the stored "
                         "trajectory's header (the points may be run as separate processes and merged by hand)")
    ap.add_argument("--eig", action="store_true", help="only the eigenvalues (tests/data/andes_wecc_full_eig.csv)")
    ap.add_argument("--variant", action="append", choices=list(VARIANTS), help="--eig: (repeatable; default all); a trajectory: the first one (default full)")
    ap.add_argument("--esst3a-psse", action="store_true",
                    help="a trajectory with ESST3A on the PSS/E base on the ANDES side (tests/data/andes_wecc_full_psse.csv)")
    a = ap.parse_args(argv)
    cmd = ("python validation/andes_wecc.py " + " ".join(sys.argv[1:] if argv is None else argv)).strip()
    if a.eig:
        mus = {}
        for v in a.variant or list(VARIANTS):
            mus[v] = eigenvalues(v)
            print(f"wecc {v}: {len(mus[v])} eigenvalues, largest real part {mus[v].real.max():+.6f} 1/s", flush=True)
        print(f"wrote {write_eig(mus, cmd)}")
        return 0
    if a.cct_at:
        res = {c: stable(c) for c in a.cct_at}
        print(f"wecc: {res} -> {write_bracket(res, cmd)}")
        return 0
    variant = (a.variant or ["full"])[0]
    res = run(a.clear, variant=variant, esst3a_psse=a.esst3a_psse)
    if res["delta"] is None:
        raise RuntimeError(f"ANDES stopped at {res['reached_s']:.3f} s")
    print(f"wecc: ANDES TDS {res['wall_s']:.1f} s wall, max spread {res['max_spread_deg']:.1f} deg, bus "
          f"{FAULT_BUS} at {res['v_after']:.3f} pu after the clearing", flush=True)
    bracket = None
    if not a.no_cct:
        g = a.guess if a.guess is not None else 0.2
        bracket = cct_bracket(g - 0.002, g + 0.002, a.cct_tol)
    print(f"wecc: CCT bracket {bracket} -> {write(res, bracket, a.clear, cmd, a.cct_tol, variant, a.esst3a_psse)}")
    return 0


if __name__ == "__main__":
    os.environ.setdefault("PYTHONPATH", str(REPO))
    sys.exit(main())
