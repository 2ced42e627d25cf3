"""The least-damped modes of the detailed model against the eigenvalue reference from ANDES's own residual
(validation/andes_fd_eig.py: central differences of the function ANDES's TDS iterates, at its initialised
equilibrium, and the finite eigenvalues of the linearised DAE's pencil), stored with ANDES's EIG of the same build in
tests/data/andes_fd_eig.csv. ANDES does not run here; the case files are read from the installed ANDES."""
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from dess.config.scenario import Scenario
from plant_server.detailed import DetailedPlant
from plant_server.detailed.linear import linearize

DATA = Path(__file__).resolve().parents[1] / "data"
sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "validation"))


def reference(case: str, variant: str, source: str = "fd") -> np.ndarray:
    ref = pd.read_csv(DATA / "andes_fd_eig.csv", comment="#")
    ref = ref[(ref["case"] == case) & (ref["variant"] == variant) & (ref["source"] == source)]
    mu = ref["real"].to_numpy() + 1j * ref["imag"].to_numpy()
    if case == "nordic44":          # no IEEEST: every eigenvalue is the model's
        return mu
    # ANDES's BusFreq devices (its IEEEST's frequency measurement, unused by these stabilisers): -10 and -50 1/s
    return mu[~(np.isclose(mu, -10.0, atol=1e-7) | np.isclose(mu, -50.0, atol=1e-7))]


def least_damped(mu: np.ndarray, k: int = 10) -> np.ndarray:
    osc = mu[mu.imag > 0.1]
    return osc[np.argsort(-osc.real / np.abs(osc))][:k]


def nearest(ref: np.ndarray, ev: np.ndarray) -> np.ndarray:
    return np.array([np.abs(ev - z).min() for z in ref])


def matched(ref: np.ndarray, ev: np.ndarray) -> np.ndarray:
    """One dess eigenvalue per reference eigenvalue (assignment): the distances."""
    from scipy.optimize import linear_sum_assignment
    d = np.abs(ref[:, None] - ev[None, :])
    i, j = linear_sum_assignment(d)
    return d[i, j]


def eigenvalues(sc) -> np.ndarray:
    return np.linalg.eigvals(linearize(DetailedPlant(sc)).A)


def ieee14(tmp_path, variant):
    import andes_ieee14 as AI
    return Scenario(case=str(AI.raw_copy(tmp_path)), dyr=str(AI.variant_dyr(variant, tmp_path)), model="detailed",
                    controller="none", pss="pss1a", governor=True, strict=True, fault_bus=None, trip=[], tf_s=0.1)


def nordic44(tmp_path):
    import andes_nordic44 as N
    return Scenario(case=str(N.RAW), dyr=str(N.write_dyr(tmp_path, "dess", "genrou")), model="detailed",
                    controller="none", governor=True, fault_bus=None, trip=[], tf_s=0.1)


def test_the_reference_is_andes_eig_where_andes_jacobian_is_exact():
    """ieee14 without ESST3A and its stabilisers (no_esst3a): ANDES's Jacobian is the residual's derivative there
    (validation/andes_fd_eig.py --explain: no entry differs by 1e-6) and the FD reference is ANDES's EIG, eigenvalue
    for eigenvalue, within 1e-5 (measured 8.9e-6 at -50.56+35.75j: ANDES adds 1e-8 to some Jacobian diagonals,
    ``diag_eps``, that its residual has not; those slower than -20 1/s within 1e-6, measured 4.7e-7). NPCC's four
    variants: 2.0e-7 (--check)."""
    fd, eig = reference("ieee14", "no_esst3a"), reference("ieee14", "no_esst3a", "eig")
    assert len(fd) == len(eig) == 48
    assert matched(eig, fd).max() < 1e-5
    assert nearest(fd[fd.real > -20], eig).max() < 1e-6


def test_ieee14_every_record_matches_the_reference_not_andes_eig(tmp_path):
    """ieee14 with every record (5 GENROU saturated, 4 ESST3A, EXST1, 2 ST2CUT, IEEEST, 3 TGOV1, 2 IEEEG1): each
    of the reference's 69 eigenvalues within 1e-5 of its own dess eigenvalue (measured 1.1e-6) and the ten
    least-damped within 1e-6 (measured 8.8e-8). ANDES's EIG is 0.030 1/s from the reference on those ten (at
    -1.510+1.091j): 1.9e-3 of it from its Jacobian's ESST3A rows (V_E, a VarService, held constant: e.g.
    d(VB_x)/d(vq) 3.51 in the residual, 0 in ANDES's Jacobian) and 2.9e-2 from its EIG reduction of IEEEST's
    zero-constant filter (validation/andes_fd_eig.py --explain)."""
    fd, eig = reference("ieee14", "full"), reference("ieee14", "full", "eig")
    ev = eigenvalues(ieee14(tmp_path, "full"))
    assert len(ev) == len(fd) == 69
    assert matched(fd, ev).max() < 1e-5
    assert nearest(least_damped(fd), ev).max() < 1e-6
    assert nearest(least_damped(fd), eig).max() > 0.02          # ANDES's EIG: another linearisation


def test_nordic44_every_referenced_record_matches_the_reference(tmp_path):
    """nordic44 with every record that has an ANDES reference (80 GENROU, 14 SEXS, 30 IEESGO, 50 HYGOV;
    validation/andes_nordic44.py; GENSAL as the GENROU ANDES builds from it): each of the reference's 858
    eigenvalues within 1e-5 of its own dess eigenvalue (measured 8.0e-7, the ten least-damped 6.2e-7; the slowest
    pair grows, +0.048+2.727j, in both). ANDES's EIG is exact here: its ten least-damped within 1e-8 of the
    reference (measured 2e-9)."""
    fd, eig = reference("nordic44", "referenced"), reference("nordic44", "referenced", "eig")
    ev = eigenvalues(nordic44(tmp_path))
    assert len(ev) == len(fd) == 858
    assert matched(fd, ev).max() < 1e-5
    assert nearest(least_damped(fd), ev).max() < 1e-6
    assert nearest(least_damped(fd), eig).max() < 1e-8


def test_kundur_ieeest_matches_the_reference_where_andes_eig_is_0_19_off(tmp_path):
    """Kundur with ESST3A (K_I = X_L = 0) and WECC's IEEEST on every machine (validation/andes_models.py ieeest:
    dess's trajectory within 0.011 deg of ANDES's TDS): the ten least-damped modes of the reference within 1e-5 of
    dess's (measured 1.5e-6; every eigenvalue within 1e-4, measured 7.3e-5). ANDES's EIG is 0.19 1/s off
    (-0.576+0.976j): 4.7e-3 from its Jacobian (V_E = |K_P V| held constant, e.g. d(VB_x)/d(vd) 2.75 in the residual,
    0 in ANDES's Jacobian) and 0.186 from its reduction of IEEEST's filter with A1..A6 = 0: 0 = u - y with y a
    state, whose unknown x (dy/dt = x) is in no algebraic equation; EIG's _regularize_dead_columns puts 1 on its
    diagonal, turning the constraint y = u into dy/dt = y - u (validation/andes_fd_eig.py --explain).
    Without IEEEST (esst3a) dess is within 1e-5 too (measured 1.5e-6) and EIG 4.8e-3 off (V_E alone)."""
    import andes_models as AM
    for variant, kw, eig_off in (("ieeest", dict(pss="pss1a"), 0.15), ("esst3a", {}, 4e-3)):
        sc = Scenario(case=str(AM.RAW), dyr=str(AM.variant_dyr(variant, tmp_path)), model="detailed",
                      controller="none", strict=True, fault_bus=None, trip=[], tf_s=0.1, **kw)
        fd, eig = reference("kundur", variant), reference("kundur", variant, "eig")
        ev = eigenvalues(sc)
        assert nearest(least_damped(fd), ev).max() < 1e-5
        assert nearest(fd, ev).max() < 1e-4
        assert nearest(least_damped(fd), eig).max() > eig_off
