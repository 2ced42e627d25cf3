"""Figures: titles from the scenario, every run shown in Fig. 5, files written whole."""
import numpy as np
from matplotlib.image import imread

from dess.studies.plots import control_text, fault_text, fig2, fig4, fig5, fig6, model_text
from dess.config.scenario import Scenario


def test_texts_follow_the_scenario():
    assert fault_text(Scenario()) == "solid three-phase fault at bus 17 at 0.5 s, cleared after 100 ms by opening line 16-17"
    t = fault_text(Scenario(fault_bus=4, trip=[[4, 5], [4, 14]], t_fault_s=1.0, clear_s=0.2, fault_x_pu=0.01))
    assert t == "three-phase fault at bus 4 at 1 s, cleared after 200 ms by opening lines 4-5, 4-14"
    assert "17" not in t and fault_text(Scenario(fault_bus=None, trip=[])) == "no fault"
    assert model_text(Scenario()) == "classical model (D = 0)"
    assert "GENROU" in model_text(Scenario(model="detailed"))
    assert control_text(Scenario(topology="ring", integrator="backward")) == \
        "cooperative (eq. 15), storage at the terminal bus, ring graph, backward-Euler integral, anti-windup clamp"
    assert control_text(Scenario(controller="none")) == "open loop"


def _png(path):
    img = imread(path)
    assert img.ndim == 3 and img.shape[0] > 300 and img.shape[1] > 400
    assert img[..., :3].std() > 0.05            # not blank
    return img


def test_fig2_fig6(tmp_path):
    from dess.studies.kron import kron_data
    buses, B = kron_data()
    _png(fig2(B, buses, tmp_path / "f2.png"))
    o = [[0.0, 1.0], [-0.5, 5.0]]
    z = [[0.9, 0.5], [1.0, 0.0], [0.2, 0.0]]
    _png(fig6(o, o, tmp_path / "f6.png", sampled=z, Ts_s=0.0333))
    _png(fig6(o, o, tmp_path / "f6d.png", sampled=z, detailed=True))
    assert not list(tmp_path.glob("*.tmp.png"))


def test_fig5_draws_runs_that_never_settle(tmp_path):
    sw = {"none": [{"clear_s": 0.1, "stable": True, "stabilization_time_s": None},
                   {"clear_s": 0.2, "stable": False, "stabilization_time_s": None}],
          "coop": [{"clear_s": 0.1, "stable": True, "stabilization_time_s": 3.0},
                   {"clear_s": 0.2, "stable": True, "stabilization_time_s": None}]}
    _png(fig5(sw, tmp_path / "f5.png", sc=Scenario(fault_bus=4, trip=[[4, 5]])))
    _png(fig5({"pfl": sw["none"]}, tmp_path / "f5b.png", sc=Scenario()))


def test_fig4_has_storage_panel(tmp_path):
    from dess.studies.simulate import simulate
    res = simulate(Scenario(tf_s=1.5))
    assert np.abs(res.P_s).max() > 0
    _png(fig4(res, tmp_path / "f4.png"))
