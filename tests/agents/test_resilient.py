"""The resilient example law (examples/controllers/resilient.py, issue 25): W-MSR keeps what it
should, its declared linear form is the finite-difference linearisation of its step(), and it
rides out a lying neighbour that the cooperative law follows."""
from __future__ import annotations


import numpy as np
import pytest

from agents import plugins
from agents.linear import step_markov
from dess.config.scenario import Scenario
from dess.studies.simulate import simulate

from helpers import REPO
SPEC = "resilient:WMSRConsensus"


@pytest.fixture(autouse=True)
def plugin_path(monkeypatch):
    monkeypatch.syspath_prepend(str(REPO / "examples" / "controllers"))
    monkeypatch.setattr(plugins, "_CACHE", {})


def test_wmsr_discards_the_f_extremes_on_each_side_of_its_own_value():
    from resilient import wmsr
    assert sorted(wmsr(0.0, [5.0, 1.0, -1.0, -7.0, 0.0], 1)) == [-1.0, 0.0, 1.0]
    assert sorted(wmsr(0.0, [5.0, 1.0, -1.0, -7.0], 2)) == []
    assert sorted(wmsr(0.0, [5.0, 4.0, 3.0], 1)) == [3.0, 4.0]
    assert sorted(wmsr(2.0, [1.0, 3.0], 0)) == [1.0, 3.0]


@pytest.mark.parametrize("f", [0, 1, 2])
@pytest.mark.parametrize("n_nb", [0, 1, 3])
def test_declared_form_is_the_linearisation_of_step(f, n_nb):
    sc = Scenario(controller=SPEC, params={"f": f})
    nb = (2, 5, 9)[:n_nb]
    pm = {1: 5.0, 2: 3.0, 5: 7.0, 9: 2.5}
    law = plugins.linear_law(sc, 1, nb, pm, check=False)
    assert law.origin == "declared" and law.n_inputs == 3 * (1 + n_nb)
    y0 = [0.0, 5.0, 5.0] + [v for j in nb for v in (0.0, pm[j], pm[j])]
    H = step_markov(lambda: plugins.build(sc, 1), y0, n_nb, sc.Ts_s, 12, sc.limit_frac, 1, nb)
    assert np.abs(law.markov(12) - H).max() < 1e-8 * (1 + np.abs(H).max())
    d = Scenario()
    kept = max(0, n_nb - f)
    assert law.D[0, 0] == pytest.approx(-(d.k_p + d.k_cp * kept))
    if f == 0:                  # f = 0 is the cooperative law itself
        coop = plugins.linear_law(Scenario(), 1, nb, pm)
        assert np.allclose(law.D, coop.D) and np.allclose(law.B, coop.B)
    plugins.linear_law(sc, 1, nb, pm)          # the check dess runs passes too


def test_f0_runs_exactly_as_coop():
    a, b = simulate(Scenario(tf_s=1.0, controller=SPEC, params={"f": 0})), simulate(Scenario(tf_s=1.0))
    assert np.allclose(a.P_s, b.P_s, rtol=0, atol=1e-12)


def test_a_lying_neighbour_moves_it_less_than_coop():
    """A bias of 0.5 rad/s on agent 4's view of agent 5 over [0.5, 1.5) s: coop's agent 4 goes
    from one storage limit to the other (1.264 pu = 2 x 0.632 off the clean run, measured), the
    W-MSR law's (f = 1) less than half of that (0.592 pu)."""
    base = [{"kind": "fault", "t_s": 0.2, "bus": 16}, {"kind": "clear", "t_s": 0.3, "bus": 16},
            {"kind": "open", "t_s": 0.3, "branch": "16-17"}]
    lie = {"kind": "link_attack", "t_s": 0.5, "until_s": 1.5, "link": "5-4", "mode": "bias", "value": 0.5}
    off = {}
    for ctrl, params in [("coop", {}), (SPEC, {"f": 1})]:
        a, b = (simulate(Scenario.from_dict({"tf_s": 2.0, "controller": ctrl, "params": params, "events": ev}))
                for ev in (base + [lie], base))
        off[ctrl] = np.abs(a.P_s[:, 3] - b.P_s[:, 3]).max()
    assert off["coop"] == pytest.approx(2 * a.limit_pu[3]) and off[SPEC] < 0.5 * off["coop"]
