"""Nonlinear model: equilibrium, accuracy against scipy, events, storage models, saturation."""
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from dess.config.scenario import Scenario
from dess.studies.simulate import simulate
from plant_server.model import f
from plant_server.plant import Plant


def test_no_fault_run_stays_at_equilibrium():
    for ctrl in ("none", "coop"):
        r = simulate(Scenario(controller=ctrl, fault_bus=None, trip=[], tf_s=10.0))
        assert np.max(np.abs(r.delta - r.delta[0])) < 1e-9
        assert np.max(np.abs(r.d_omega)) < 1e-9


def test_integrator_lands_on_events_and_samples():
    sc = Scenario(clear_s=0.0731)
    r = simulate(sc)
    for te in (0.5, 0.5731):
        assert np.min(np.abs(r.t - te)) < 1e-12
    for k in range(sc.n_steps + 1):
        assert np.min(np.abs(r.t - k * sc.Ts_s)) < 1e-12
    assert np.max(np.diff(r.t)) <= sc.dt_max_s + 1e-12


def _reference(sc, Ps_hist):
    """The same sampled-data system integrated by DOP853 at tight tolerance."""
    p = Plant(sc)
    pr = p.params
    x = np.r_[pr.delta0, np.zeros(10)]
    out = [x[:10].copy()]
    for k in range(sc.n_steps):
        t0, t1 = k * sc.Ts_s, (k + 1) * sc.Ts_s
        cuts = [t0] + [te for te, _ in p.topos[1:] if t0 + 1e-9 < te < t1 - 1e-9] + [t1]
        for a, b in zip(cuts[:-1], cuts[1:]):
            p._apply_events_at(a)
            Z, u = p.Zr, Ps_hist[k] * p.scale
            x = solve_ivp(lambda t, y: f(t, y, u, pr, Z), (a, b), x, method="DOP853", rtol=1e-11, atol=1e-12).y[:, -1]
        p._apply_events_at(t1)
        out.append(x[:10].copy())
    return np.array(out)


@pytest.mark.parametrize("ctrl,model", [("none", "terminal"), ("coop", "terminal"), ("pfl", "swing")])
def test_rk4_matches_scipy_dop853(ctrl, model):
    sc = Scenario(controller=ctrl, storage_model=model, tf_s=3.0)
    r = simulate(sc)
    ref = _reference(sc, r.P_s)
    rows = [int(np.argmin(np.abs(r.t - k * sc.Ts_s))) for k in range(sc.n_steps + 1)]
    assert np.max(np.abs(r.delta[rows] - ref)) < 1e-5


def test_storage_models_differ_and_terminal_is_kirchhoff():
    """With storage at the terminal bus, part of P_s goes to the network, not the machine."""
    from plant_server.linear import linearize
    p_t = Plant(Scenario(storage_model="terminal"))
    p_s = Plant(Scenario(storage_model="swing"))
    K_t = linearize(p_t).K_Ps
    K_s = linearize(p_s).K_Ps
    assert np.allclose(K_s, np.eye(10))
    assert np.all(np.diag(K_t) > 0) and np.all(np.diag(K_t) < 1)     # only a share reaches the machine
    a = simulate(Scenario(storage_model="terminal", tf_s=2.0)).delta
    b = simulate(Scenario(storage_model="swing", tf_s=2.0)).delta
    assert np.max(np.abs(a - b)) > 1e-3


def test_saturation_never_exceeded():
    for ctrl in ("local", "coop", "pfl"):
        r = simulate(Scenario(controller=ctrl, clear_s=0.12))
        assert np.all(np.abs(r.P_s) <= r.limit_pu + 1e-12)
        assert np.max(np.abs(r.P_s)) == pytest.approx(np.max(r.limit_pu[np.argmax(np.abs(r.P_s).max(axis=0))]), rel=1e-12) \
            or np.max(np.abs(r.P_s)) <= np.max(r.limit_pu)
    p = Plant(Scenario())
    info = p.advance(np.full(10, 1e3))
    assert info["clipped"] == 10
    assert np.allclose(np.abs(p.P_s), p.limit)
    assert np.allclose(p.limit, 0.1 * p.params.Pm)


def test_plant_rejects_nan_setpoint_as_zero():
    p = Plant(Scenario())
    p.advance([math.nan] + [0.0] * 9)
    assert p.P_s[0] == 0.0


def test_clip_kernel_equals_its_numpy_definition():
    """clip_setpoints (numba) against the numpy statement of the rule, on random setpoints with
    NaN/inf, values just inside the 1e-12 tolerance and far outside."""
    from plant_server.model import clip_setpoints
    rng = np.random.default_rng(3)
    limit = rng.uniform(0.1, 2.0, 10)
    for _ in range(2000):
        P = rng.normal(0, 1.5, 10) * rng.choice([0.0, 0.5, 1.0, 3.0], 10)
        P[rng.random(10) < 0.1] = np.nan
        P[rng.random(10) < 0.05] = np.inf * rng.choice([-1, 1])
        edge = rng.random(10) < 0.1
        P[edge] = limit[edge] * (1 + rng.choice([5e-13, -5e-13])) * rng.choice([-1.0, 1.0], edge.sum())
        ref = P.copy()
        ref[~np.isfinite(ref)] = 0.0
        n_ref = int(np.count_nonzero(np.abs(ref) > limit * (1 + 1e-12)))
        if n_ref:
            np.clip(ref, -limit, limit, out=ref)
        got = P.copy()
        assert clip_setpoints(got, limit) == n_ref
        assert np.array_equal(got, ref)


def test_spread_kernel_and_a_diverged_state_counts_as_unstable():
    from plant_server.model import spread
    x = np.random.default_rng(4).normal(size=10)
    assert spread(x) == x.max() - x.min()
    x[3] = np.nan
    assert spread(x) == np.inf
    p = Plant(Scenario(controller="none"))
    p.delta[2] = np.nan                  # a NaN rotor angle: unstable at the next sample
    p.advance([0.0] * 10)
    assert p.unstable_time == pytest.approx(p.t)
