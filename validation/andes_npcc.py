"""ANDES reference for the dess *detailed* model on a PSS/E case: NPCC 140-bus, 48 machines.

The case files are ANDES's own (``andes/cases/npcc/npcc.raw`` + ``npcc_full.dyr``: 27 GENROU, 21 GENCLS, 24 IEEEX1,
29 TGOV1), read from the installed ANDES (GPL-3: not copied into the repository); dess reads the same files with
plant_server.cases and maps the records with plant_server/detailed/dyr.py.

Model (both sides):
  * machines as in the file: GENROU (S10 = S12 = 0 in the file: no saturation on either side; ANDES corrects S12 = 0
    to 1, which is its "no saturation"), GENCLS with x'd = the raw ZSORCE X, R_a = 0 (ZSORCE R = 0);
  * variants (``--variant``): ``full`` = IEEEX1 exciters + TGOV1 governors as in the file; ``noexc`` = the IEEEX1
    records removed; ``nogov`` = the TGOV1 records removed; ``bare`` = both removed; ``wide`` = full with every
    IEEEX1's V_RMAX, V_RMIN at +-99 pu (no regulator reaches a limit); ``ieeet1`` = full with every IEEEX1
    record written as the same exciter in IEEET1 form (TB = TC = 0 in all of them). ANDES and dess read the same
    modified copy of the dyr (``variant_dyr``);
  * power flow: ANDES Newton-Raphson, tol 1e-10, no Q limits; loads constant impedance in the TDS (p2z = q2z = 1);
  * event: three-phase fault (rf = 0, xf = 1e-8 pu) at bus 16 at t = 0.5 s, cleared after ``clear`` s together with
    the opening of line 16-17 (bus 16 feeds the GENROU + IEEEX1 + TGOV1 unit at bus 27); the stored trajectory
    clears after CLEAR[variant] s (0.1 s; bare and nogov 0.05 s, as their CCTs are below or near 0.1 s);
  * ANDES after the clearing: ANDES's Fault restores the pre-fault algebraic variables as the Newton guess for the
    first post-fault step, but keeps the bus angles of the fault's end. From that guess, on this case, Newton
    lands on the degenerate root of the power-balance equations with the faulted bus at V = 0 (P = Q = 0 hold
    for any current there): the fault stays on after its clearing (measured with the line opened one step
    later: bus 16 at 0.000 pu after 0.6 s, and with 0.05-s clearing no convergence at all; with the line opened
    at the clearing: 0.000 pu for 0.05-s clearing, 0.113 pu for 0.1 s with Newton failing within 50 ms). The script also restores the pre-fault bus angles
    (``_restore_angles_too``); it changes only Newton's starting point, not an equation, and the step lands on
    the physical root (bus 16 at 0.856 pu). The line opens at the clearing instant, as in dess;
  * ANDES 2.0's IEEEX1 declares limits V_RMAX V_t, V_RMIN V_t, but its anti-windup block keeps the constant
    V_RMAX, V_RMIN it was built with (IEEEX1Model reassigns LA.upper/lower after LA.lim exists), so ANDES
    integrates constant limits, as PSS/E's IEEEX1 does; dess uses the constant limits;
  * ANDES integration: implicit trapezoid, fixed h = 1/600 s (trajectory and CCT), Newton tol 1e-8;
    stability = 180-degree rotor-angle spread over 5 s, judged here (as validation/andes_cases.py); a CCT run stops
    at ANDES's own 180-degree check (TDS.criteria).
  * what is left after these: full 0.34 deg, wide 0.012 deg, so the residual is the regulators on their limits:
    there ANDES's stored E_fd rises faster than its own equation at the stored values gives (machine 26:1: 1.70
    against 1.40 pu/s; 1.56 against 1.40 at h = 1/1200 s); dess's follows the equation. ANDES's IEEET1 on the same
    exciter (variant ieeet1) is 0.135 deg from its IEEEX1 and 0.206 deg from dess.

Stored (tests/data/andes_npcc_<variant>.csv): delta (rad, absolute, slack-bus voltage angle 0 at t = 0) per machine
(raw generator order, labelled bus_id) on a 0.02-s grid over 0..5 s; the header names the event and the CCT bracket.

Also stored (tests/data/andes_npcc_eig.csv, ``--eig``): ANDES's eigenvalues of the state matrix at the pre-fault
equilibrium (EIG routine, after TDS initialisation), one row per eigenvalue and variant.

Usage:  python validation/andes_npcc.py [--variant full|noexc|nogov|bare|wide ...] [--no-cct] [--guess S]
        python validation/andes_npcc.py --eig [--variant ...]
        python validation/andes_npcc.py --plot [--out logs/validation]   (the stored references against dess:
                                                                          no ANDES run, about 10 s)
"""
from __future__ import annotations

import argparse
import atexit
import datetime as _dt
import os
import re
import shutil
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

import andes_cases as AC  # noqa: E402  (helpers: quiet logging, grid interpolation, ANDES line index)

OUT_DIR = REPO / "tests" / "data"
RAW = AC.ANDES_CASES / "npcc" / "npcc.raw"
DYR = AC.ANDES_CASES / "npcc" / "npcc_full.dyr"
FAULT_BUS = 16
TRIP = (16, 17, "1")
CLEAR = {"full": 0.1, "noexc": 0.1, "nogov": 0.05, "bare": 0.05, "wide": 0.1, "ieeet1": 0.1}   # clearing of the stored trajectory (stable)
T_FAULT = 0.5
TF = 5.0
GRID_DT = 0.02
H_STEP = 1.0 / 600.0     # (1/1200 s: full variant within 0.009 deg of 1/600 s against dess, 0.331 vs 0.340 deg)
H_CCT = 1.0 / 600.0
VARIANTS = {"full": (), "noexc": ("IEEEX1",), "nogov": ("TGOV1",), "bare": ("IEEEX1", "TGOV1"), "wide": (),
            "ieeet1": ()}
WIDE_VR = 99.0           # "wide": full, with every IEEEX1's V_RMAX, V_RMIN at +-99 pu (no regulator limit is reached)
AC.CASES["npcc"] = dict(raw="npcc/npcc.raw", dyr="npcc/npcc_full.dyr", fault_bus=FAULT_BUS, trip=TRIP, clear=0.1)


def variant_dyr(variant: str) -> Path:
    """The dyr of ``variant``, read by both ANDES and dess: the file without the records the variant removes
    (records end with '/', may span lines); "wide" also puts every IEEEX1's V_RMAX, V_RMIN at +-WIDE_VR; "ieeet1" writes every IEEEX1 as the same IEEET1."""
    folder = Path(tempfile.gettempdir()) / f"andes_npcc_{os.getpid()}"
    if not folder.exists():
        folder.mkdir()
        atexit.register(shutil.rmtree, folder, True)
    recs = [r for r in DYR.read_text().split("/") if r.strip()]
    keep = []
    for r in recs:
        if any(re.search(rf"'\s*{m}\s*'", r, re.I) for m in VARIANTS[variant]):
            continue
        if variant == "wide" and re.search(r"'\s*IEEEX1\s*'", r, re.I):
            tok = r.split()                     # bus 'IEEEX1' id TR KA TA TB TC VRMAX VRMIN KE ...
            tok[8], tok[9] = f"{WIDE_VR:g}", f"{-WIDE_VR:g}"
            r = "\n " + " ".join(tok) + " "
        if variant == "ieeet1" and re.search(r"'\s*IEEEX1\s*'", r, re.I):
            tok = r.split()                     # the same exciter as IEEET1: NPCC's IEEEX1 all have TB = TC = 0
            if float(tok[6]) or float(tok[7]):
                raise RuntimeError(f"IEEEX1 of bus {tok[0]} has a lead-lag (TB, TC): no IEEET1 equivalent")
            r = "\n " + " ".join(tok[:1] + ["'IEEET1'"] + tok[2:6] + tok[8:]) + " "
        keep.append(r)
    out = folder / f"npcc_{variant}.dyr"
    out.write_text("/".join(keep) + "/\n")
    return out


def _restore_angles_too() -> None:
    """Make ANDES's Fault restore the pre-fault bus angles along with its other algebraic variables when the
    fault clears (the Newton guess of the first post-fault step; see the module docstring). Idempotent."""
    from andes.models.timer import Fault
    if getattr(Fault, "_dess_angles", False):
        return
    apply0, clear0 = Fault.apply_fault, Fault.clear_fault

    def apply_fault(self, is_time):
        if any(is_time[i] and self.u.v[i] for i in range(self.n)):
            self._angles = np.array(self.system.dae.y[: self.system.Bus.n])
        return apply0(self, is_time)

    def clear_fault(self, is_time):
        action = clear0(self, is_time)
        if action and self.config.restore and getattr(self, "_angles", None) is not None:
            self.system.dae.y[: self.system.Bus.n] = self._angles
        return action

    Fault.apply_fault, Fault.clear_fault, Fault._dess_angles = apply_fault, clear_fault, True


def build(variant: str, clear: float | None, h: float, stop_at_180: bool = False):
    AC._quiet_andes()
    AC._CURRENT["name"] = "npcc"
    _restore_angles_too()
    # CCT runs stop once the spread passes 180 deg (ANDES's own check, the same criterion)
    ss = andes.load(str(RAW), addfile=str(variant_dyr(variant)), setup=False, default_config=True,
                    no_output=True, config_option=AC.andes_options(h, stop_at_180))
    if clear is not None:
        tc = T_FAULT + clear
        ss.add("Fault", dict(idx="F1", bus=FAULT_BUS, tf=T_FAULT, tc=tc, xf=AC.FAULT_XF, rf=0.0))
        ss.add("Toggle", dict(idx="T1", model="Line", dev=AC._line_idx(ss, *TRIP), t=tc))
    ss.setup()
    return ss


def _delta_addresses(ss) -> np.ndarray:
    """State addresses of every machine's delta in the raw's generator order (bus, machine id)."""
    from plant_server.cases.psse_raw import read_raw
    case = read_raw(RAW)
    where = {}
    for name in ("GENROU", "GENCLS"):
        g = getattr(ss, name)
        for k in range(g.n):
            gen = g.gen.v[k]
            for mdl in (ss.PV, ss.Slack):
                ids = list(mdl.idx.v)
                if gen in ids:
                    j = ids.index(gen)
                    where[(int(mdl.bus.v[j]), str(mdl.subidx.v[j]).strip())] = int(g.delta.a[k])
    return np.array([where[gid] for gid in case.gen_ids])


def _check_fault_cleared(ss, t, y, clear: float) -> None:
    """The guard against the false root (module docstring): 10 ms after the clearing the faulted bus must carry
    a voltage again. Measured there: 0.856-0.92 pu on the physical root; without the angle restore 0.000 pu
    (0.05-s clearing) and 0.113 pu (0.1 s; Newton then fails within 50 ms). Below 0.3 pu the run is refused,
    not stored."""
    tc = T_FAULT + clear + 0.01
    if t[-1] < tc:
        return
    v = y[int(np.searchsorted(t, tc)), ss.Bus.v.a[list(ss.Bus.idx.v).index(FAULT_BUS)]]
    if not v > 0.3:
        raise RuntimeError(f"ANDES: bus {FAULT_BUS} at {v:.3f} pu 10 ms after the clearing: a false root of the "
                           f"network equations (see _restore_angles_too)")


def run(variant: str, clear: float, h: float = H_STEP, tf: float = TF, stop_at_180: bool = False) -> dict:
    ss = build(variant, clear, h, stop_at_180)
    t_raw, x, y, wall = AC.run_tds(ss, tf)
    _check_fault_cleared(ss, t_raw, y, clear)
    d = x[:, _delta_addresses(ss)]
    spread = np.degrees(d.max(axis=1) - d.min(axis=1))
    reached = float(t_raw[-1])
    sep = bool(np.any(~np.isfinite(spread)) or spread.max() >= 180)
    t = np.round(np.arange(int(round(tf / GRID_DT)) + 1) * GRID_DT, 10)
    grid = AC._to_grid(t_raw, d, t) if reached >= tf - 1e-9 else None
    return {"t": t, "delta": grid, "wall_s": wall, "reached_s": reached, "max_spread_deg": float(np.nanmax(spread)),
            "stable": (not sep) and reached >= tf - 1e-9}


def stable(variant: str, clear: float, h: float = H_CCT) -> bool:
    """A run that stops early after the machines separated is unstable; one that stops before raises."""
    r = run(variant, clear, h, stop_at_180=True)
    if r["reached_s"] < TF - 1e-9 and r["max_spread_deg"] < 180:
        raise RuntimeError(f"ANDES TDS (clear {clear:.3f} s) stopped at {r['reached_s']:.3f} s before any loss "
                           f"of synchronism")
    return r["stable"]


def cct_bracket(variant: str, lo: float, hi: float, tol: float = 1e-3) -> tuple[float, float]:
    while not stable(variant, lo):
        lo, hi = max(0.01, lo - 2 * (hi - lo)), lo
    while stable(variant, hi):
        lo, hi = hi, hi + 2 * (hi - lo)
    lo_k, hi_k = round(lo / tol), round(hi / tol)
    while hi_k - lo_k > 1:
        mid = (lo_k + hi_k) // 2
        if stable(variant, mid * tol):
            lo_k = mid
        else:
            hi_k = mid
        print(f"  npcc {variant} CCT bracket [{lo_k * tol:.4f}, {hi_k * tol:.4f}] s", flush=True)
    return lo_k * tol, hi_k * tol


def write(variant: str, res: dict, bracket, clear: float, cmd: str, cct_tol: float = 1e-3) -> Path:
    from plant_server.cases.psse_raw import read_raw
    case = read_raw(RAW)
    cols = {"t_s": res["t"]}
    for j, (b, m) in enumerate(case.gen_ids):
        cols[f"delta_{b}_{m}_rad"] = res["delta"][:, j]
    removed = ", ".join(VARIANTS[variant]) or "none"
    if variant == "wide":
        removed += f"; every IEEEX1 V_RMAX/V_RMIN set to +-{WIDE_VR:g} pu"
    hdr = [
        f"# ANDES {andes.__version__} reference for the dess detailed model: npcc/npcc.raw + npcc_full.dyr from the "
        f"ANDES package, records removed: {removed}; GENROU (no saturation: S10=S12=0 in the file), GENCLS "
        "(xd1 = raw ZSORCE X); loads constant impedance in TDS (p2z=q2z=1), power flow NR tol 1e-10, no Q limits.",
        f"# Event: 3-phase fault at bus {FAULT_BUS} (rf=0, xf={AC.FAULT_XF:g} pu) at t={T_FAULT:g} s, cleared after "
        f"{clear:g} s by removing the fault and opening line {TRIP[0]}-{TRIP[1]} circuit {TRIP[2]}; the Newton guess "
        f"after the clearing has the pre-fault bus angles too (see validation/andes_npcc.py). tf={TF:g} s.",
        f"# Integrator: implicit trapezoid, h=1/{round(1 / H_STEP)} s, Newton tol {AC.TDS_TOL:g}; linear "
        f"interpolation to a {GRID_DT:g}-s grid. delta absolute (rad), slack-bus voltage angle 0 at t=0.",
        (f"# CCT bracket (h=1/{round(1 / H_CCT)} s, 180-deg spread over {TF:g} s, {cct_tol * 1e3:g}-ms grid): "
         f"stable {bracket[0]:.4f} s, unstable {bracket[1]:.4f} s" if bracket else "# CCT: not searched (--no-cct)"),
        f"# Generated {_dt.date.today().isoformat()} by: {cmd}",
    ]
    path = OUT_DIR / f"andes_npcc_{variant}.csv"
    with open(path, "w", newline="") as fh:
        fh.write("\n".join(hdr) + "\n")
        pd.DataFrame(cols).to_csv(fh, index=False, float_format="%.10g", lineterminator="\n")
    return path


def eigenvalues(variant: str) -> np.ndarray:
    ss = build(variant, None, H_STEP)
    return AC.eigenvalues_of(ss)


def write_eig(mus: dict, cmd: str) -> Path:
    rows = [(v, z.real, z.imag) for v, mu in mus.items() for z in sorted(mu, key=lambda z: (-z.real, z.imag))]
    hdr = [
        f"# ANDES {andes.__version__} eigenvalues (EIG routine, state matrix after eliminating the algebraic "
        "variables) of npcc/npcc.raw + npcc_full.dyr at the power-flow equilibrium, per variant "
        f"(records removed: {', '.join(f'{v}: ' + ('+'.join(VARIANTS[v]) or 'none') for v in mus)}); loads "
        "constant impedance, power flow NR tol 1e-10, no Q limits. Units 1/s.",
        f"# Generated {_dt.date.today().isoformat()} by: {cmd}",
    ]
    path = OUT_DIR / "andes_npcc_eig.csv"
    with open(path, "w", newline="") as fh:
        fh.write("\n".join(hdr) + "\n")
        pd.DataFrame(rows, columns=["variant", "real", "imag"]).to_csv(fh, index=False, float_format="%.12g",
                                                                      lineterminator="\n")
    return path


# --------------------------------------------------------------------------------------------- dess side
def dess_scenario(variant: str, clear: float, tf: float = TF):
    from dess.config.scenario import Scenario
    # the variant's own dyr (exciter "sexs" = keep the file's exciters, governor on = its TGOV1 records)
    return Scenario(case=str(RAW), dyr=str(variant_dyr(variant)), model="detailed", controller="none", pss="none",
                    exciter="sexs", governor=True,
                    fault_bus=FAULT_BUS, trip=[list(TRIP)], t_fault_s=T_FAULT, clear_s=clear,
                    fault_x_pu=AC.FAULT_XF, tf_s=tf)


def dess_run(variant: str, clear: float, tf: float = TF):
    from plant_server.detailed import DetailedPlant
    p = DetailedPlant(dess_scenario(variant, clear, tf))
    while not p.done:
        p.advance(np.zeros(p.n_gen))
    return p.result()


def compare(ref_t, ref_delta, res) -> dict:
    ours = np.column_stack([np.interp(ref_t, res.t, res.delta[:, i]) for i in range(res.delta.shape[1])])
    d = np.degrees(ours - ref_delta)
    j = np.unravel_index(np.argmax(np.abs(d)), d.shape)
    return {"max_abs_deg": float(np.max(np.abs(d))), "at_t_s": float(ref_t[j[0]]), "machine": int(j[1])}


def plot(out_dir: Path) -> Path:
    """logs/validation/andes_npcc.png: (a) rotor angles of the machines that swing most, ANDES (stored) against
    dess, all models; (b) the largest angle difference over the 48 machines against time, per variant."""
    from dess.studies.plots import plt, save
    names = {"full": "all models", "wide": "IEEEX1 limits at +-99 pu", "noexc": "no IEEEX1", "nogov": "no TGOV1",
             "bare": "generators only", "ieeet1": "IEEEX1 written as IEEET1"}
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(13, 4.6))
    for variant, label in names.items():
        ref = pd.read_csv(OUT_DIR / f"andes_npcc_{variant}.csv", comment="#")
        clear = float(re.search(r"cleared after ([0-9.]+) s", (OUT_DIR / f"andes_npcc_{variant}.csv")
                                .read_text()).group(1))
        res = dess_run(variant, clear)
        t = ref["t_s"].to_numpy()
        cols = [c for c in ref.columns if c.startswith("delta_")]
        a = ref[cols].to_numpy()
        ours = np.column_stack([np.interp(t, res.t, res.delta[:, i]) for i in range(res.delta.shape[1])])
        d = np.abs(np.degrees(ours - a)).max(axis=1)
        ax2.semilogy(t, np.maximum(d, 1e-5), label=f"{label} (clearing {clear * 1e3:.0f} ms): max {d.max():.3f} deg")
        if variant == "full":
            rel = np.degrees(a - a[:, :1])                       # against the first machine (bus 21)
            swing = np.argsort(-np.abs(rel).max(axis=0))[:4]
            for k, j in enumerate(swing):
                c = f"C{k}"
                ax1.plot(t, rel[:, j], c, ls="--", lw=1.2)
                ax1.plot(t, np.degrees(ours[:, j] - ours[:, 0]), c, lw=0.8, label=cols[j][6:-4].replace("_", ":"))
    ax1.set(title="all models, clearing 100 ms: dess (solid) and ANDES 2.0 (dashed)", xlabel="t (s)",
            ylabel="rotor angle against machine 21:1 (deg)")
    ax1.legend(title="machine", fontsize=8)
    ax2.axhline(0.5, color="k", lw=0.8, ls=":")
    ax2.set(title="largest |dess - ANDES| over the 48 machines (0.5 deg: the bound)", xlabel="t (s)", ylabel="deg",
            ylim=(1e-5, 2))
    ax2.legend(fontsize=8, loc="lower right")
    fig.suptitle(f"NPCC 140-bus, detailed: three-phase fault at bus {FAULT_BUS} at {T_FAULT:g} s, line "
                 f"{TRIP[0]}-{TRIP[1]}:{TRIP[2]} opened at the clearing")
    return save(fig, out_dir / "andes_npcc.png")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--variant", action="append", choices=list(VARIANTS), help="(repeatable; default: all)")
    ap.add_argument("--clear", type=float, default=None, help="clearing of the trajectory (default: CLEAR)")
    ap.add_argument("--no-cct", action="store_true")
    ap.add_argument("--guess", type=float, default=None,
                    help="CCT search starts at [guess - 4 ms, guess + 4 ms] (default: dess's CCT)")
    ap.add_argument("--no-write", action="store_true")
    ap.add_argument("--cct-tol", type=float, default=1e-3, help="width of the CCT bracket, s (default 1 ms)")
    ap.add_argument("--eig", action="store_true", help="only the eigenvalues (tests/data/andes_npcc_eig.csv)")
    ap.add_argument("--plot", action="store_true", help="only the figure of the stored references against dess")
    ap.add_argument("--out", type=Path, default=REPO / "logs" / "validation", help="folder of --plot's PNG")
    a = ap.parse_args(argv)
    if a.plot:
        print(f"wrote {plot(a.out)}")
        return 0
    cmd = "python validation/andes_npcc.py " + " ".join(sys.argv[1:] if argv is None else argv)
    if a.eig:
        mus = {v: eigenvalues(v) for v in (a.variant or list(VARIANTS))}
        for v, mu in mus.items():
            print(f"npcc {v}: {len(mu)} eigenvalues, largest real part {mu.real.max():+.5f} 1/s", flush=True)
        if not a.no_write:
            print(f"wrote {write_eig(mus, cmd.strip())}")
        return 0
    for variant in a.variant or list(VARIANTS):
        clear = a.clear if a.clear is not None else CLEAR[variant]
        res = run(variant, clear)
        print(f"npcc {variant}: ANDES TDS {res['wall_s']:.1f} s wall, reached {res['reached_s']:.3f} s, max spread "
              f"{res['max_spread_deg']:.1f} deg", flush=True)
        ours = dess_run(variant, clear)
        if res["delta"] is not None:
            c = compare(res["t"], res["delta"], ours)
            print(f"npcc {variant}: dess vs ANDES max |d delta| = {c['max_abs_deg']:.3f} deg (machine "
                  f"{c['machine'] + 1}, t = {c['at_t_s']:.2f} s)", flush=True)
        bracket = None
        if not a.no_cct:
            g = a.guess
            if g is None:
                from dess.studies.experiments import cct
                g = round(cct(dess_scenario(variant, clear), tol=1e-4).lo_s, 3)
                print(f"npcc {variant}: dess CCT {g:.3f} s: the ANDES search starts there", flush=True)
            bracket = cct_bracket(variant, g - 0.004, g + 0.004, a.cct_tol)
            print(f"npcc {variant}: ANDES CCT bracket [{bracket[0]:.4f}, {bracket[1]:.4f}] s", flush=True)
        if not a.no_write and res["delta"] is not None:
            print(f"wrote {write(variant, res, bracket, clear, cmd.strip(), a.cct_tol)}")
    return 0


if __name__ == "__main__":
    os.environ.setdefault("PYTHONPATH", str(REPO))
    sys.exit(main())
