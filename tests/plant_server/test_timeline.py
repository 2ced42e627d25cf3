"""Both ways of writing a disturbance, and every event kind, on the classical plant in process."""
from __future__ import annotations

import numpy as np
import pytest

from dess.config.events import parse_flag
from dess.config.scenario import Scenario
from dess.studies.simulate import simulate
from plant_server.network import Topology
from plant_server.plant import make_plant


def timeline(*flags, **kw) -> Scenario:
    return Scenario(fault_bus=None, trip=[], events=[parse_flag(f) for f in flags], **kw).validate()


def test_shorthand_and_its_timeline_are_bit_equal():
    a = simulate(Scenario(tf_s=2.0))
    b = simulate(timeline("fault t_s=0.5 bus=17", "clear t_s=0.6 bus=17", "open t_s=0.6 branch=16-17", tf_s=2.0))
    assert np.array_equal(a.t, b.t) and np.array_equal(a.delta, b.delta) and np.array_equal(a.P_s, b.P_s)
    sa, sb = a.summary(), b.summary()
    assert sa["stabilization_time_s"] == sb["stabilization_time_s"] and sa == sb


def test_events_land_exactly_on_their_times():
    r = simulate(timeline("fault t_s=0.51 bus=16", "clear t_s=0.613 bus=16", "load t_s=1.2345 bus=4 p_mw=50",
                          tf_s=2.0))
    for te in (0.51, 0.613, 1.2345):
        assert np.any(r.t == te), te


def test_reclose_gives_back_the_pre_fault_network():
    p = make_plant(timeline("fault t_s=0.5 bus=17", "clear t_s=0.6 bus=17", "open t_s=0.6 branch=16-17",
                            "close after_clear_s=0.5 branch=16-17", tf_s=2.0))
    assert [t for t, _ in p.topos] == [0.0, 0.5, 0.6, pytest.approx(1.1)]
    assert p._zr[3][0] is p._zr[0][0]                     # the same network state, factorised once


def test_gen_trip_network_is_the_machine_behind_an_open_reactance():
    """Out of service = its EMF and x'_d gone: the same Zr as x'_d -> infinity (independent)."""
    p = make_plant(Scenario(tf_s=1.0))
    x = p.params.xdp.copy()
    out = p.net.zr(Topology(gens_out=(3,)), x)
    x[3] = 1e14
    ref = p.net.zr(Topology(), x)
    assert np.max(np.abs(out - ref)) < 1e-9


def test_gen_trip_removes_the_machine_and_its_agent():
    sc = timeline("gen_trip t_s=1.0 gen=4", tf_s=3.0)
    p = make_plant(sc)
    from dess.studies.simulate import make_agents
    r = simulate(sc)
    after = r.t > 1.0           # the row at 1.0 is the state just before the trip
    assert np.all(r.P_e[after, 3] == 0.0)                 # no power from a machine out of service
    assert np.all(r.delta[after, 3] == r.delta[np.argmax(after), 3])   # its rotor frozen
    late = r.t_k >= 1.0
    assert np.all(r.P_s[late, 3] == 0.0) and np.all(np.any(r.P_s[late][5:] != 0.0, axis=0)[[0, 1, 2, 4]])
    assert r.gen_out_s[3] == 1.0 and np.isinf(np.delete(r.gen_out_s, 3)).all()
    s = r.summary()
    assert s["stable"] and s["saturated_time_s_per_agent"][3] <= 1.0 + 1e-9
    # the agent is told: its meas says out (and nothing of the machine), its law is not run
    for _ in range(30):
        p.advance(np.zeros(p.n_gen))
    m = p.measure()[3]
    assert m["out"] is True and m["d_omega"] == m["P_e"] == m["P_m"] == 0.0
    a = make_agents(sc, n_gen=p.n_gen)[4]
    assert a.step(m, {}, p.k)[0] == 0.0 and a.out
    nb = make_agents(sc, n_gen=p.n_gen)[5]                # a neighbour takes no value from it
    assert 4 in nb.neighbours
    _, _, used = nb.step(p.measure()[4], {4: m}, p.k)
    assert used[4] is None


def test_load_step_adds_its_admittance_at_the_bus():
    p = make_plant(timeline("load t_s=1.0 bus=16 p_mw=300 q_mvar=100", tf_s=2.0))
    st = p.topos[1][1]
    dY = (p.net.y_network(st) - p.net.y_network(Topology())).toarray()
    b = p.case.bus_index(16)
    assert dY[b, b] == pytest.approx(complex(3.0, -1.0), abs=1e-12)     # conj(S) / |1.0 pu|^2
    dY[b, b] = 0
    assert np.max(np.abs(dY)) == 0.0
    # the machines slow down: 300 MW more load, no governors
    r = simulate(timeline("load t_s=1.0 bus=16 p_mw=300 q_mvar=100", tf_s=3.0, controller="none"))
    assert r.summary()["final_freq_dev_hz"] < -0.01


def test_set_reaches_the_agents_at_its_time():
    """limit_frac halves at 2 s: the agents saturate at the new limit themselves (the plant clips
    nothing) from the first sample at or after 2 s."""
    sc = timeline("fault t_s=0.5 bus=17", "clear t_s=0.6 bus=17", "open t_s=0.6 branch=16-17",
                  "set t_s=2.0 field=limit_frac value=0.02", tf_s=4.0)
    r = simulate(sc)
    p = make_plant(sc)
    lim = 0.02 * np.abs(p.P_m_store)
    late = r.t_k >= 2.0 - 1e-9
    assert np.all(np.abs(r.P_s[late]) <= lim * (1 + 1e-12))
    assert np.any(np.abs(r.P_s[~late]) > lim * 1.5)
    assert r.clipped == 0
    assert np.array_equal(r.limit_k[late], np.tile(lim, (int(late.sum()), 1)))     # each step's limit kept
    assert np.array_equal(r.limit_k[~late][0], 0.1 * np.abs(p.P_m_store))
    assert simulate(Scenario(tf_s=1.0)).limit_k is None                          # no change: as before
    # a controller parameter: k_cp = 0 from 1 s (coop's law object gets the value)
    from dess.studies.simulate import make_agents
    a = make_agents(timeline("set t_s=1.0 field=k_cp value=0.0", tf_s=2.0), n_gen=10)[1]
    a.apply_set({"k_cp": 0.0})
    assert a.ctrl.law.k_cp == 0.0


@pytest.mark.parametrize("model", ["classical", "detailed"])
def test_gen_trip_at_t0_starts_from_the_equilibrium_before_it(model):
    """An event at t = 0 changes the initial network, not the equilibrium the plant starts from."""
    r = simulate(timeline("gen_trip t_s=0 gen=4", tf_s=0.2, model=model))
    ref = make_plant(Scenario(tf_s=0.2, model=model, fault_bus=None, trip=[]))
    assert np.array_equal(r.delta[0], ref.delta)          # the same initial state
    assert np.all(r.P_e[1:, 3] == 0.0) and r.gen_out_s[3] == 0.0


def test_islanding_by_an_event_is_reported_as_for_the_shorthand():
    from dess.studies.experiments import cct
    short = cct(Scenario(fault_bus=16, trip=[[16, 19]], tf_s=3.0))
    tl = cct(timeline("fault t_s=0.5 bus=16", "clear t_s=0.6 bus=16", "open t_s=0.6 branch=16-19", tf_s=3.0))
    assert short.status == tl.status == "islanded" and short.islands == tl.islands


def test_set_reaches_a_plugin_law_at_its_time(monkeypatch):
    """A plug-in (examples/controllers/mylaws.py:PConsensus) gets the new k_cp at 1 s: from then
    on its command is -k_p d_omega_i alone (saturated), before it is not."""
    from helpers import REPO
    monkeypatch.syspath_prepend(str(REPO / "examples" / "controllers"))
    sc = timeline("fault t_s=0.5 bus=17", "clear t_s=0.6 bus=17", "open t_s=0.6 branch=16-17",
                  "set t_s=1.0 field=k_cp value=0.0", tf_s=2.0, controller="mylaws:PConsensus")
    r = simulate(sc)
    rows = np.searchsorted(r.t, r.t_k - 1e-12)
    w = r.d_omega[rows]
    lim = r.limit_pu[None, :]
    local = np.clip(-0.2653 * w, -lim, lim)
    late = r.t_k >= 1.0 - 1e-9
    assert np.allclose(r.P_s[late], local[late], rtol=0, atol=1e-12)
    assert not np.allclose(r.P_s[~late & (r.t_k > 0.6)], local[~late & (r.t_k > 0.6)], rtol=0, atol=1e-6)
