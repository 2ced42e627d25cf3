"""An eigenvalue reference from ANDES's own equations, not its symbolic Jacobian (issue 24).

ANDES's EIG routine (andes/routines/eig.py, ``calc_As``) takes the Jacobians fx, fy, gx, gy that its models' generated
``j_update`` code fills (andes/system/facade.py ``j_update``) and forms A = T^-1 (fx - fy gy^-1 gx), with the
states of zero time constant folded into the algebraic part. Where a model's Jacobian is not the derivative of the
residual its TDS solves (a VarService such as ESST3A's V_E is a constant to ``j_update`` but is re-evaluated from
V and I before every residual, ``s_update_var``), its EIG linearises another model than the one it simulates.

Here, at ANDES's initialised equilibrium (PFlow + TDS.init, the same build as the EIG references), the Jacobian
of the residual is taken by central finite differences of the very function ANDES's TDS Newton iterates,
``TDS._fg_wrapper``: VarServices, then f, then g, through the System's update calls (``TDS.fg_update``), for each
perturbed entry of dae.x and dae.y. Discrete states (limiter flags, anti-windup, the PQ load's t >= 0 indicator)
are held at their values of the equilibrium (the System's ``l_update_var`` / ``l_update_eq`` do nothing while the
columns are taken): this is the linearisation with the active set of the equilibrium, as ANDES's EIG has it
(its ``j_update`` reads the flags; a limiter sitting exactly on its bound, ieee14's bus-6 TGOV1 at V_MIN, stays
inactive, its free side). An anti-windup state pegged on its limit at the equilibrium (ANDES's TDS holds it
there: its equation is reset to 0 and its value to the limit) gets a zero row and column if its equation pushes
it into the limit; one with its equation at 0 is on the kink and keeps its free side (the bus-6 TGOV1 lag, the only
pegged state in these cases: "pegged" 1, "held" 0 in the report). Then, with the dense Jacobian
J = [[fx, fy], [gx, gy]] and E = diag(T, 0) (T: dae.Tf, the states' time constants, 0 for the algebraic rows), the
modes are the finite generalized eigenvalues of the pencil (J, E), E dz/dt = J z, by QZ: no Schur complement, so
nothing depends on how ANDES folds zero-T states, removes "dead" algebraic rows or turns them into constraints on
states (``_fold_zstates``, ``find_dead_algebs``, ``_apply_state_constraints``). That matters for IEEEST with all filter
constants 0 (ieee14, WECC): its Lag2ndOrd F1 is then 0 = u - y with y a state, an algebraic constraint on a state
(an index-2 piece), whose reduction is where ANDES's EIG and this pencil part.

The method is checked where ANDES's Jacobian is exact (``--check``): NPCC's four variants
(tests/data/andes_npcc_eig.csv's builds) within 2.0e-7 of ANDES's EIG, eigenvalue for eigenvalue; ieee14 without
ESST3A (no_esst3a) within 8.9e-6 (ANDES adds 1e-8 to some Jacobian diagonals, ``diag_eps``); nordic44 1.0e-7.

Where EIG parts from it (``--explain``; measured 2026-12-21, validation/README.md): ESST3A's V_E (a VarService) is a
constant to ANDES's Jacobian (the V_B row's vd, vq, Id, Iq entries are 0), and EIG's ``_regularize_dead_columns``
puts 1 on the diagonal of IEEEST's F1_x when A1 = A2 = 0 (0 = u - y becomes dy/dt = y - u). ANDES 2.0's ESST3A also
takes the system-base current with the machine-base K_I, X_L (``esst3a_psse``; WECC variants NAME_psse).

Stored (tests/data/andes_fd_eig.csv): case, variant, source (fd: this reference; eig: ANDES's EIG, the same build
and process), real, imag, for STORED.

Usage:  python validation/andes_fd_eig.py [CASE:VARIANT ...]     (default: every one; the file keeps the others)
        python validation/andes_fd_eig.py --check                 (the method against EIG where EIG is exact)
        python validation/andes_fd_eig.py --explain CASE:VARIANT  (the Jacobian entries and the reduction)
"""
from __future__ import annotations

import argparse
import datetime as _dt
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd
import scipy.linalg

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(REPO))

import andes  # noqa: E402

import andes_cases as AC  # noqa: E402

OUT = REPO / "tests" / "data" / "andes_fd_eig.csv"
EPS = 1e-6               # relative perturbation of each entry of dae.x, dae.y (central differences)


# ------------------------------------------------------------------------------------------------ builds
def _ieee14(variant: str, tmp: str):
    import andes_ieee14 as AI
    AC._quiet_andes()
    AC._CURRENT["name"] = "ieee14"
    ss = andes.load(str(AI.raw_copy(tmp)), addfile=str(AI.variant_dyr(variant, tmp)), setup=False,
                    default_config=True, no_output=True, config_option=AC.andes_options(AI.H_STEP))
    ss.setup()
    return ss


def _wecc(variant: str, tmp: str):
    """validation/andes_wecc.py's build; variant NAME_psse: NAME with ESST3A on the PSS/E base (esst3a_psse)."""
    import andes_wecc as AW
    base, psse = variant.removesuffix("_psse"), variant.endswith("_psse")
    if not psse:
        return AW.build(None, AW.H_STEP, tmp=tmp, variant=base)
    AC._quiet_andes()
    AC._CURRENT["name"] = "wecc"
    ss = andes.load(str(AW.RAW), addfile=str(AW.variant_dyr(tmp, base)), setup=False, default_config=True,
                    no_output=True, config_option=AC.andes_options(AW.H_STEP))
    esst3a_psse(ss)
    ss.setup()
    return ss


def esst3a_psse(ss) -> list[float]:
    """ANDES 2.0's ESST3A takes its machine's Id, Iq (ExtAlgeb of the SynGen) on the system base, the record's K_I
    and X_L being on the machine base, as PSS/E's I_T (andes/models/exciter/esst3a.py, VE): its
    (K_I + K_P X_L) I is MBASE/S_b times PSS/E's. With K_I and X_L times S_b/MBASE, ANDES's equation is PSS/E's
    (and dess's). Before setup; returns the machines' MBASE/S_b."""
    g = ss.GENROU
    zs = []
    for i in range(ss.ESST3A.n):
        k = list(g.idx.v).index(ss.ESST3A.syn.v[i])
        z = float(g.Sn.v[k]) / float(ss.config.mva)
        ss.ESST3A.KI.v[i] /= z
        ss.ESST3A.XL.v[i] /= z
        zs.append(z)
    return zs


def _npcc(variant: str, tmp: str):
    import andes_npcc as AN
    return AN.build(variant, None, AN.H_STEP)


def _nordic44(variant: str, tmp: str):
    """As validation/andes_nordic44.py's run, without the fault."""
    import andes_nordic44 as N
    AC._quiet_andes()
    ss = andes.load(str(N.RAW), addfile=str(N.write_dyr(tmp, "andes")), setup=False, default_config=True,
                    no_output=True, config_option=AC.andes_options(N.H_STEP) + ["System.mva=1000"])
    N._andes_on_the_file_base(ss)
    N._one_static_gen_per_bus(ss)
    ss.setup()
    return ss


def _kundur(variant: str, tmp: str):
    """validation/andes_models.py's Kundur variant (the ANDES side's dyr), without the fault."""
    import andes_models as AM
    AC._quiet_andes()
    AC._CURRENT["name"] = "kundur"
    ss = andes.load(str(AM.RAW), addfile=str(AM.variant_dyr(variant, tmp, "andes")), setup=False, default_config=True,
                    no_output=True, config_option=AC.andes_options(AM.H_STEP))
    ss.setup()
    return ss


BUILDS = {"kundur": _kundur, "ieee14": _ieee14, "wecc": _wecc, "npcc": _npcc, "nordic44": _nordic44}
STORED = ("ieee14:full", "ieee14:no_esst3a", "wecc:full", "wecc:nopss", "wecc:full_psse", "wecc:nopss_psse",
          "nordic44:referenced", "kundur:ieeest", "kundur:esst3a")
CHECKS = ("ieee14:no_esst3a", "npcc:full", "npcc:noexc", "npcc:nogov", "npcc:bare")


def equilibrium(case: str, variant: str, tmp: str):
    ss = BUILDS[case](variant, tmp)
    ss.PFlow.run()
    if not ss.PFlow.converged:
        raise RuntimeError(f"{case}: ANDES power flow did not converge")
    if case == "nordic44":
        import andes_nordic44 as N
        N._check_power_flow(ss)
    ss.TDS.init()
    return ss


# ------------------------------------------------------------------------------------------------ the reference
def _pegged(ss) -> list[int]:
    """dae.x addresses of anti-windup states pegged on their limit at the equilibrium."""
    out = []
    for item in ss.antiwindups:
        for key, _, _ in getattr(item, "x_set", []):
            out.extend(int(k) for k in np.atleast_1d(key))
    return sorted(set(out))


def _held(ss, f0: np.ndarray, tol: float = 1e-9) -> list[int]:
    """The pegged states whose equation pushes them into their limit at the equilibrium (|f| > tol): ANDES's TDS
    holds them there. A pegged state with f = 0 sits on the kink (its input exactly at the limit: ieee14's bus-6
    TGOV1 lag at V_MIN) and is taken on its free side (module docstring)."""
    return [k for k in _pegged(ss) if abs(f0[k]) > tol]


def fd_jacobian(ss, eps: float = EPS) -> np.ndarray:
    """J = d[f; g]/d[x; y] by central differences of TDS._fg_wrapper, discrete states held (module docstring)."""
    dae, tds = ss.dae, ss.TDS
    n, m = dae.n, dae.m
    xy0 = np.concatenate([np.array(dae.x, float), np.array(dae.y, float)])
    saved = {k: ss.__dict__.get(k) for k in ("l_update_var", "l_update_eq")}
    ss.l_update_var = lambda *a, **k: None
    ss.l_update_eq = lambda *a, **k: None
    try:
        f0 = np.array(tds._fg_wrapper(xy0.copy()), float)     # the equations, no anti-windup reset
        J = np.empty((n + m, n + m))
        for k in range(n + m):
            h = eps * max(1.0, abs(xy0[k]))
            xp, xm = xy0.copy(), xy0.copy()
            xp[k] += h
            xm[k] -= h
            fp = np.array(tds._fg_wrapper(xp), float)
            fm = np.array(tds._fg_wrapper(xm), float)
            J[:, k] = (fp - fm) / (2 * h)
        tds._fg_wrapper(xy0.copy())
    finally:
        for k, v in saved.items():
            if v is None:
                ss.__dict__.pop(k, None)
            else:
                ss.__dict__[k] = v
    ss._fd_held = len(_held(ss, f0))
    for k in _held(ss, f0):
        J[k, :] = 0.0
        J[:, k] = 0.0
    return J


def pencil_eigenvalues(ss, J: np.ndarray) -> tuple[np.ndarray, dict]:
    """The finite eigenvalues of the linearised DAE  E dz/dt = J z,  E = diag(T, 0)  (module docstring): the
    generalized eigenvalues of (J, E) by QZ (scipy.linalg.eig), without any elimination: states of zero time
    constant, algebraic constraints on states and degenerate filters are what the pencil says they are. Rows and
    columns that are entirely zero (a variable in no equation and an equation of no variable: ANDES's compacted
    "sink" entries) are dropped first, in equal numbers, else the pencil would be singular."""
    n, m = ss.dae.n, ss.dae.m
    E = np.diag(np.concatenate([np.array(ss.dae.Tf, float), np.zeros(m)]))
    zr = np.where(np.abs(J).max(axis=1) < 1e-12)[0]
    zc = np.where(np.abs(J).max(axis=0) < 1e-12)[0]
    if len(zr) != len(zc):
        raise RuntimeError(f"{len(zr)} zero rows and {len(zc)} zero columns: a singular pencil")
    r = np.setdiff1d(np.arange(n + m), zr)
    c = np.setdiff1d(np.arange(n + m), zc)
    alpha, beta = scipy.linalg.eig(J[np.ix_(r, c)], E[np.ix_(r, c)], right=False, homogeneous_eigvals=True)
    if np.any((np.abs(alpha) < 1e-10) & (np.abs(beta) < 1e-10)):
        raise RuntimeError("a singular pencil (alpha = beta = 0)")
    finite = np.abs(beta) > 1e-9 * np.abs(alpha)
    return alpha[finite] / beta[finite], {"n_states": n, "n_algebraic": m, "T_zero": int(np.sum(ss.dae.Tf == 0)),
                                          "dropped": len(zr), "finite": int(finite.sum()),
                                          "pegged": len(_pegged(ss)), "held": ss._fd_held}


def andes_eig(ss) -> np.ndarray:
    ss.EIG.config.plot = 0
    ss.EIG.run()
    return np.asarray(ss.EIG.mu, complex)


def andes_jacobian(ss) -> np.ndarray:
    """ANDES's own J = [[fx, fy], [gx, gy]] (its j_update, as EIG reads it), dense."""
    from kvxopt import matrix
    d = ss.dae
    fx, fy, gx, gy = (np.array(matrix(m)) for m in (d.fx, d.fy, d.gx, d.gy))
    return np.block([[fx, fy], [gx, gy]])


def eig_reduction(ss, J: np.ndarray) -> np.ndarray:
    """ANDES's EIG routine (calc_As and its eigenvalues) run on ``J`` put in place of dae.fx, fy, gx, gy (restored
    after): EIG's reduction alone, on the residual's derivative."""
    from kvxopt import sparse, matrix
    d = ss.dae
    n = d.n
    saved = (d.fx, d.fy, d.gx, d.gy)
    try:
        d.fx, d.fy = sparse(matrix(J[:n, :n])), sparse(matrix(J[:n, n:]))
        d.gx, d.gy = sparse(matrix(J[n:, :n])), sparse(matrix(J[n:, n:]))
        As = ss.EIG.calc_As()
        return np.linalg.eigvals(np.array(matrix(As)))
    finally:
        d.fx, d.fy, d.gx, d.gy = saved


def explain(case: str, variant: str, top: int = 12) -> None:
    """Where ANDES's EIG parts from the FD reference: (1) the entries of ANDES's Jacobian that differ from the
    residual's derivative, (2) ANDES's own Jacobian in the same pencil: if its eigenvalues are EIG's, the entries
    are the cause; if they are the FD reference's, EIG's reduction (folding, dead rows, regularised columns) is."""
    with tempfile.TemporaryDirectory() as tmp:
        ss = equilibrium(case, variant, tmp)
        mu = andes_eig(ss)
        Ja = andes_jacobian(ss)
        J = fd_jacobian(ss)
        fd, _ = pencil_eigenvalues(ss, J)
        pa, _ = pencil_eigenvalues(ss, Ja)
        # EIG's own reduction (folding, dead rows, state constraints, regularised columns) of the FD Jacobian
        pr = eig_reduction(ss, J)
        # EIG's _regularize_dead_columns alone: 1 on the diagonal of an unknown (zero-T state or algebraic) that is
        # in no algebraic equation while its own row is one (IEEEST's F1_x with A1 = A2 = 0: 0 = u - y, dy/dt = x)
        n, m = ss.dae.n, ss.dae.m
        a = np.concatenate([np.where(np.array(ss.dae.Tf) == 0)[0], n + np.arange(m)])
        blk = J[np.ix_(a, a)]
        reg = np.setdiff1d(a[np.abs(blk).max(axis=0) < 1e-6], a[np.abs(blk).max(axis=1) < 1e-6])
        Jr = J.copy()
        Jr[reg, reg] = 1.0
        pg, _ = pencil_eigenvalues(ss, Jr)
    names = list(ss.dae.x_name) + list(ss.dae.y_name)
    D = np.abs(J - Ja)
    print(f"{case}:{variant}: {int(np.sum(D > 1e-6))} Jacobian entries differ by more than 1e-6; the largest:")
    for k in np.argsort(-D.ravel())[:top]:
        i, j = divmod(int(k), D.shape[1])
        print(f"  d({names[i]})/d({names[j]}): residual {J[i, j]:+.6f}, ANDES {Ja[i, j]:+.6f}")
    ld = least_damped(fd)
    ld_of = least_damped
    for label, ev in (("ANDES EIG", mu), ("ANDES's Jacobian in the pencil", pa),
                      ("EIG's reduction of the FD Jacobian", pr),
                      ("the FD Jacobian with 1 on the diagonal of " + (", ".join(names[i] for i in reg) or "nothing")
                       + ", in the pencil", pg)):
        d = np.array([np.abs(ev - z).min() for z in ld])
        e = np.array([np.abs(mu - z).min() for z in ld_of(ev)])
        print(f"  ten least-damped modes: {label} up to {d.max():.2e} from FD (at {ld[int(np.argmax(d))]:.4f}), "
              f"its own up to {e.max():.2e} from EIG's")


def reference(case: str, variant: str) -> dict:
    """ANDES's EIG and the FD reference of one case and variant, from one build."""
    with tempfile.TemporaryDirectory() as tmp:
        ss = equilibrium(case, variant, tmp)
        t0 = time.perf_counter()
        mu_eig = andes_eig(ss)
        J = fd_jacobian(ss)
        mu_fd, info = pencil_eigenvalues(ss, J)
    info["wall_s"] = round(time.perf_counter() - t0, 1)
    return {"fd": mu_fd, "eig": mu_eig, "info": info}


def least_damped(mu: np.ndarray, k: int = 10) -> np.ndarray:
    """The ``k`` oscillatory eigenvalues (imag > 0.1 rad/s) of smallest damping ratio."""
    osc = mu[mu.imag > 0.1]
    return osc[np.argsort(-osc.real / np.abs(osc))][:k]


def matched_distance(ref: np.ndarray, ev: np.ndarray) -> np.ndarray:
    """One ``ev`` per ``ref`` eigenvalue (assignment), the distances |ref - ev| in ref's order."""
    from scipy.optimize import linear_sum_assignment
    d = np.abs(ref[:, None] - ev[None, :])
    i, j = linear_sum_assignment(d)
    out = np.full(len(ref), np.inf)
    out[i] = d[i, j]
    return out


def write(rows: list[tuple], cmd: str) -> Path:
    """tests/data/andes_fd_eig.csv: the rows of (case, variant) computed now replace their old ones."""
    new = pd.DataFrame(rows, columns=["case", "variant", "source", "real", "imag"])
    if OUT.exists():
        old = pd.read_csv(OUT, comment="#")
        done = set(zip(new["case"], new["variant"]))
        old = old[[(c, v) not in done for c, v in zip(old["case"], old["variant"])]]
        new = pd.concat([old, new], ignore_index=True)
    hdr = [
        f"# ANDES {andes.__version__} at its initialised equilibrium (PFlow + TDS.init): source fd = "
        "the finite generalized eigenvalues of (J, diag(T, 0)), J the central finite differences (relative step "
        f"{EPS:g}) of ANDES's residual TDS._fg_wrapper, discrete states held; source eig = ANDES's EIG routine on "
        "the same build. validation/andes_fd_eig.py.",
        "# Builds: ieee14 = validation/andes_ieee14.py (variants full, no_esst3a), wecc = validation/andes_wecc.py "
        "(full, nopss; NAME_psse: NAME with ESST3A's K_I, X_L times S_b/MBASE, andes_fd_eig.esst3a_psse), kundur = "
        "validation/andes_models.py (ieeest, esst3a), nordic44 = validation/andes_nordic44.py (referenced: every "
        "record with an ANDES reference). Units 1/s.",
        f"# Generated {_dt.date.today().isoformat()} by: {cmd}",
    ]
    with open(OUT, "w", newline="") as fh:
        fh.write("\n".join(hdr) + "\n")
        new.to_csv(fh, index=False, float_format="%.12g", lineterminator="\n")
    return OUT


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("which", nargs="*", metavar="CASE:VARIANT", help=f"default: {' '.join(STORED)}")
    ap.add_argument("--explain", action="store_true", help="the Jacobian entries and the reduction where EIG parts")
    ap.add_argument("--check", action="store_true", help=f"the method where ANDES's EIG is exact: {' '.join(CHECKS)}")
    a = ap.parse_args(argv)
    cmd = "python validation/andes_fd_eig.py " + " ".join(sys.argv[1:] if argv is None else argv)
    if a.explain:
        for cv in a.which:
            explain(*cv.split(":"))
        return 0
    todo = list(CHECKS) if a.check else (a.which or list(STORED))
    rows = []
    for cv in todo:
        case, variant = cv.split(":")
        r = reference(case, variant)
        d = matched_distance(r["eig"], r["fd"]) if len(r["eig"]) == len(r["fd"]) else np.array([np.nan])
        ld = least_damped(r["fd"])
        e = np.array([np.abs(r["eig"] - z).min() for z in ld])
        print(f"{cv}: {r['info']}; EIG vs FD: {len(r['eig'])} / {len(r['fd'])} eigenvalues, largest distance "
              f"{np.nanmax(d):.3e}; ten least-damped FD modes: EIG up to {e.max():.3e} away (at "
              f"{ld[int(np.argmax(e))]:.5f})", flush=True)
        rows += [(case, variant, src, z.real, z.imag) for src in ("fd", "eig")
                 for z in sorted(r[src], key=lambda z: (-z.real, z.imag))]
    if not a.check:
        print(f"wrote {write(rows, cmd.strip())}")
    return 0


if __name__ == "__main__":
    os.environ.setdefault("PYTHONPATH", str(REPO))
    sys.exit(main())
