"""Detailed model: equilibrium, exact events, the dq <-> network interface, ANDES reference (GENROU +
static exciter, PSS off), PSS4B limits, controller "pss", storage controllers with PSS on and off."""
import io
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import fsolve

from dess.studies.experiments import is_stable
from dess.config.scenario import Scenario
from dess.studies.simulate import simulate
from plant_server.detailed import DetailedPlant
from plant_server.detailed.kernel import evaluate
from plant_server.detailed.layout import A_PE, A_VS, DELTA, ED1, EQ1, P_XDI, P_XQI, PSS0
from plant_server.detailed.machines import interface_emf
from plant_server.network import Topology
from plant_server.plant import make_plant

REF = Path(__file__).resolve().parents[1] / "data" / "andes_ieee39_genrou_bus17.csv"
# ANDES 2.0 CCT bracket (validation/andes_genrou.py: GENROU + ESST1A set up as the static exciter, PSS off,
# h = 1/600 s, 5-s window, 180 deg criterion)
ANDES_CCT_BRACKET = (0.0719, 0.0727)

DET = Scenario(model="detailed")


def run_plant(sc, P_s=None):
    p = make_plant(sc)
    while not p.done:
        p.advance(np.zeros(p.n_gen) if P_s is None else P_s)
    return p, p.result()


@pytest.mark.parametrize("machine,exciter,pss,governor", [
    ("genrou", "sexs", "none", False), ("genrou", "sexs", "pss4b", True), ("genrou", "dc1a", "pss1a", False),
    ("twoaxis", "sexs", "pss4b", False), ("twoaxis", "dc1a", "none", True), ("genrou", "none", "none", False)])
def test_no_fault_run_stays_at_equilibrium(machine, exciter, pss, governor):
    sc = DET.replace(controller="none", fault_bus=None, trip=[], tf_s=10.0, machine=machine, exciter=exciter,
                     pss=pss, governor=governor)
    p, r = run_plant(sc)
    assert isinstance(p, DetailedPlant)
    assert p.init_residual < 1e-10
    assert np.max(np.abs(r.delta - r.delta[0])) < 1e-8
    assert np.max(np.abs(r.d_omega)) < 1e-8
    assert np.max(np.abs(r.detail["E_fd"] - r.detail["E_fd"][0])) < 1e-8


def test_no_fault_equilibrium_with_storage_controllers():
    for ctrl in ("coop", "pfl", "pss"):
        r = simulate(DET.replace(controller=ctrl, fault_bus=None, trip=[], tf_s=10.0))
        assert np.max(np.abs(r.delta - r.delta[0])) < 1e-8
        assert np.max(np.abs(r.P_s)) < 1e-8


def test_initial_state_matches_the_power_flow():
    p = DetailedPlant(DET.replace(controller="none"))
    assert p.init_mismatch_pu < 1e-8                          # P_e of the equilibrium vs the power flow's P_g
    assert np.max(np.abs(p.V - p.pf.V[p.net.gen_idx])) < 1e-8  # terminal voltages


def test_events_and_samples_land_exactly():
    sc = DET.replace(controller="none", clear_s=0.0731, tf_s=1.0)
    _, r = run_plant(sc)
    for te in (0.5, 0.5731):
        assert np.min(np.abs(r.t - te)) < 1e-12
    for k in range(sc.n_steps + 1):
        assert np.min(np.abs(r.t - k * sc.Ts_s)) < 1e-12


def _independent_network_solution(p, X, Ps, topo=Topology()):
    """Solve Kirchhoff at the terminal buses with scipy: V = Z_net (I_machine(V) + I_storage(V)), the machine
    current from the stator equations in dq (no Norton equivalent), Z_net without machine admittances."""
    n = p.n_gen
    Znet = p.net.zr(topo, np.full(n, 1e12))
    P = p.P

    def currents(V):
        I = np.zeros(n, complex)
        for i in range(n):
            d = X[DELTA, i]
            Ed, Eq = interface_emf(X, P, i)
            vdq = V[i] * np.exp(-1j * (d - np.pi / 2))
            Id = (Eq - vdq.imag) / P[P_XDI, i]
            Iq = (vdq.real - Ed) / P[P_XQI, i]
            I[i] = (Id + 1j * Iq) * np.exp(1j * (d - np.pi / 2))
        return I + Ps * V / np.abs(V) ** 2

    def F(z):
        V = z[:n] + 1j * z[n:]
        r = Znet @ currents(V) - V
        return np.r_[r.real, r.imag]

    z = fsolve(F, np.r_[p.V.real, p.V.imag], xtol=1e-12)
    return z[:n] + 1j * z[n:]


@pytest.mark.parametrize("machine", ["twoaxis", "genrou_salient"])
def test_network_interface_with_saliency_and_storage_is_exact(machine):
    """The Norton source + iterated saliency correction reproduces the direct dq solution."""
    md = None
    if machine == "genrou_salient":                      # x''_q != x''_d (not the default data)
        from plant_server.detailed import load_machine_data
        from plant_server.plant import shared_network
        md = load_machine_data(shared_network(None)[0])
        md["xqpp_pu"] = np.minimum(1.6 * md["xqpp_pu"], 0.9 * md["xqp_pu"])
    p = DetailedPlant(DET.replace(controller="none", machine="twoaxis" if machine == "twoaxis" else "genrou"),
                      machine_data=md)
    rng = np.random.default_rng(1)
    X = p.X.copy()
    X[DELTA] += rng.normal(0, 0.2, p.n_gen)              # away from the equilibrium
    X[EQ1] *= 1 + rng.normal(0, 0.05, p.n_gen)
    X[ED1] += rng.normal(0, 0.05, p.n_gen)
    Ps = 0.1 * np.abs(p.P_m0) * rng.choice([-1.0, 1.0], p.n_gen)
    _, aux, V = evaluate(X, p.P, p._zr[0][0], Ps, True, p.v_floor, p.V)
    Vref = _independent_network_solution(p, X, Ps)
    assert np.max(np.abs(V - Vref)) < 1e-9
    # and the power balance at each terminal bus: P_e + P_s = P injected into the network
    Ibus = np.linalg.solve(p.net.zr(Topology(), np.full(p.n_gen, 1e12)), V)
    assert np.max(np.abs((V * np.conj(Ibus)).real - (aux[A_PE] + Ps))) < 1e-7


def test_rk4_step_refinement():
    """Halving the step four times moves the rotor angles by < 0.02 deg over 3 s (limiters included)."""
    import plant_server.detailed.plant as dp
    sc = DET.replace(controller="none", pss="pss4b", tf_s=3.0, clear_s=0.15)
    _, r1 = run_plant(sc)
    old = dp.DT_MAX
    try:
        dp.DT_MAX = old / 16
        _, r2 = run_plant(sc)
    finally:
        dp.DT_MAX = old
    tk = np.arange(0, 3.0 + 1e-9, sc.Ts_s)
    a = np.column_stack([np.interp(tk, r1.t, r1.delta[:, i]) for i in range(10)])
    b = np.column_stack([np.interp(tk, r2.t, r2.delta[:, i]) for i in range(10)])
    assert np.rad2deg(np.max(np.abs(a - b))) < 0.02


def load_ref():
    lines = [ln for ln in REF.read_text().splitlines(keepends=True) if not ln.startswith("#")]
    head = lines[0].strip().split(",")
    data = np.loadtxt(io.StringIO("".join(lines[1:])), delimiter=",")
    col = {h: i for i, h in enumerate(head)}
    return data[:, col["t_s"]], np.column_stack([data[:, col[f"delta_{b}_rad"]] for b in range(30, 40)])


def test_rotor_angles_match_andes_genrou_over_5_s():
    """Issue 5: within 2 deg over 5 s (measured: 0.04 deg; the bound here guards against regressions)."""
    t, ref = load_ref()
    assert t[-1] >= 5.0 - 1e-9
    _, r = run_plant(DET.replace(controller="none", pss="none", tf_s=5.0))
    ours = np.column_stack([np.interp(t, r.t, r.delta[:, i]) for i in range(10)])
    assert np.rad2deg(np.max(np.abs(ours - ref))) < 0.5
    assert np.rad2deg(np.max(np.abs((ours - ours[:, [9]]) - (ref - ref[:, [9]])))) < 0.5


def test_cct_within_5_ms_of_andes():
    lo, hi = ANDES_CCT_BRACKET
    sc = DET.replace(controller="none", pss="none", tf_s=5.0)
    assert is_stable(sc.replace(clear_s=lo - 0.004))
    assert not is_stable(sc.replace(clear_s=hi + 0.004))


def test_pss4b_output_is_limited():
    # the whole stabiliser: a severe fault drives V_s to its +-0.15 pu limit and never beyond
    sc = DET.replace(controller="pss", clear_s=0.15, tf_s=3.0)
    _, r = run_plant(sc)
    vs = r.detail["V_s"]
    assert r.detail["pss"] == "pss4b"
    assert np.max(np.abs(vs)) <= 0.15 + 1e-12
    assert np.max(np.abs(vs)) > 0.15 - 1e-6
    # each band on its own: a huge input on one band's filter state gives that band's limit
    p = DetailedPlant(DET.replace(controller="pss", fault_bus=None, trip=[]))
    for row, lim in ((1, 0.075), (3, 0.15), (5, 0.15)):
        X = p.X.copy()
        X[PSS0 + row] = 10.0
        _, aux, _ = evaluate(X, p.P, p._zr[0][0], np.zeros(10), True, p.v_floor, p.V)
        assert np.allclose(aux[A_VS], lim)


def test_controller_pss_runs_without_storage():
    r = simulate(DET.replace(controller="pss"))
    s = r.summary()
    assert s["stable"]
    assert np.all(r.P_s == 0.0)
    assert np.max(np.abs(r.detail["V_s"])) > 1e-3
    # without the PSS the same fault is unstable on the detailed model (oscillatory, high-gain exciter)
    assert not simulate(DET.replace(controller="none")).summary()["stable"]


@pytest.mark.parametrize("ctrl", ["coop", "local", "pfl"])
def test_storage_controllers_with_pss_on_and_off(ctrl):
    out = {}
    for pss in ("none", "pss4b"):
        r = simulate(DET.replace(controller=ctrl, pss=pss))
        assert r.summary()["stable"]
        assert np.max(np.abs(r.P_s)) > 1e-3
        assert np.all(np.abs(r.P_s) <= r.limit_pu[None, :] * (1 + 1e-12))
        out[pss] = r
    assert np.max(np.abs(out["none"].delta - out["pss4b"].delta)) > 1e-3
    assert np.max(np.abs(out["pss4b"].detail["V_s"])) > 1e-3 and np.all(out["none"].detail["V_s"] == 0.0)


def test_swing_storage_model_runs():
    r = simulate(DET.replace(controller="pfl", storage_model="swing"))
    assert r.summary()["stable"]


def test_linearisation_matches_a_small_nonlinear_perturbation():
    """eig's Jacobian: a 1e-4 rad kick of machine 1 follows expm(A t) x0 over 2 s (PSS off: growing modes)."""
    from scipy.linalg import expm
    from plant_server.detailed.linear import eig_detailed, linearize
    for pss in ("none", "pss4b"):
        p = DetailedPlant(DET.replace(controller="none", pss=pss, fault_bus=None, trip=[], tf_s=2.0))
        lm = linearize(p)
        d0 = p.X[DELTA].copy()
        x0 = np.zeros(lm.A.shape[0])
        x0[lm.states.index((DELTA, 0))] = 1e-4
        p.X[DELTA, 0] += 1e-4
        while not p.done:
            p.advance(np.zeros(p.n_gen))
        lin = lm.C_d @ (expm(lm.A * 2.0) @ x0)
        nl = p.X[DELTA] - d0
        assert np.max(np.abs(nl - lin)) < 1e-3 * np.max(np.abs(nl))
    e = eig_detailed(DET.replace(controller="none"))
    assert e["open_max_real"] > 0.05                      # exciter-driven growing modes without a PSS
    assert eig_detailed(DET.replace(controller="pss"))["open_max_real"] < 1e-6
