"""Linear model: A_o, B_o against finite differences of the nonlinear model; closed loops."""
import numpy as np
import pytest

from dess.config.scenario import Scenario
from plant_server.linear import closed_loop, eigenvalues, linearize
from plant_server.model import f
from plant_server.plant import Plant
from topology.graph import load_graph


@pytest.mark.parametrize("model", ["terminal", "swing"])
def test_jacobians_match_finite_differences(model):
    p = Plant(Scenario(storage_model=model, D_pu=2.0))
    lm = linearize(p)
    pr, Z = p.params, p._zr[0][0]
    x0 = np.r_[pr.delta0, np.zeros(10)]
    u0 = np.zeros(10)
    h = 1e-6
    A = np.column_stack([(f(0, x0 + h * e, u0, pr, Z) - f(0, x0 - h * e, u0, pr, Z)) / (2 * h) for e in np.eye(20)])
    B = np.column_stack([(f(0, x0, h * e * p.scale, pr, Z) - f(0, x0, -h * e * p.scale, pr, Z)) / (2 * h) for e in np.eye(10)])
    assert np.max(np.abs(A - lm.A_o)) / np.max(np.abs(lm.A_o)) < 1e-5
    assert np.max(np.abs(B - lm.B_o)) / np.max(np.abs(lm.B_o)) < 1e-5


def test_open_loop_has_zero_eigenvalues_and_coop_is_stable():
    sc = Scenario()
    lm = linearize(Plant(sc))
    ev = eigenvalues(lm.A_o)
    assert np.sum(np.abs(ev) < 1e-6) == 2                    # the paper's multiplicity-two zero
    assert np.max(ev.real) < 1e-6
    L = load_graph("paper").laplacian()
    Ac = closed_loop(lm, sc, L)
    n = 10
    # eq. (18)-(19): A_c^{2,1} = M^-1 [K_dd + K_Ps (k_i I + k_ci L)] (storage pu = system pu here)
    A21 = np.diag(1 / lm.M) @ (lm.K_dd + lm.K_Ps @ (sc.k_i * np.eye(n) + sc.k_ci * L))
    A22 = np.diag(1 / lm.M) @ (np.diag(lm.D) + lm.K_Ps @ (sc.k_p * np.eye(n) + sc.k_cp * L))
    assert np.allclose(Ac[n:, :n], -A21) and np.allclose(Ac[n:, n:], -A22)
    assert np.max(eigenvalues(Ac).real) < -0.05


def test_paper_form_close_to_exact():
    p = Plant(Scenario())
    a, b = linearize(p, "exact"), linearize(p, "paper")
    assert np.max(np.abs(a.K_dd - b.K_dd)) / np.max(np.abs(a.K_dd)) < 0.2
    assert np.max(np.abs(a.K_Ps - b.K_Ps)) / np.max(np.abs(a.K_Ps)) < 0.2
