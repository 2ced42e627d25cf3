"""The figures' looks, read off the matplotlib objects before they are saved: one colour per
controller in every figure, a legend entry only for a drawn line, Fig. 4's storage as a time x
agent map with nothing over it, Fig. 6's zoom beside the z-plane (not over it), readable screen
ticks, the paper's CCTs named in the choices legend (not at the top edge), the scenario in a
study's title."""
from __future__ import annotations

import matplotlib
import numpy as np
import pytest

from dess.config.scenario import Scenario
from dess.studies import plots, study_plots


@pytest.fixture
def drawn(monkeypatch):
    """The figures the functions draw (kept open), instead of writing PNGs."""
    figs = []

    def keep(fig, path):
        figs.append(fig)
        return path
    monkeypatch.setattr(plots, "save", keep)
    monkeypatch.setattr(study_plots, "save", keep)
    yield figs
    for f in figs:
        matplotlib.pyplot.close(f)


def _colours(ax, prefix=""):
    """label -> colour of the labelled lines of ``ax``."""
    return {ln.get_label(): matplotlib.colors.to_hex(ln.get_color()) for ln in ax.get_lines()
            if not ln.get_label().startswith("_") and ln.get_label().startswith(prefix)}


def _sweeps(names, settles=("pfl", "coop")):
    return {c: [{"clear_s": cl, "stable": cl < 0.25,
                 "stabilization_time_s": 3.0 + cl if c in settles and cl < 0.2 else None}
                for cl in (0.1, 0.15, 0.2, 0.25)] for c in names}


def test_one_colour_per_controller_everywhere(drawn):
    sc = Scenario()
    plots.fig5(_sweeps(["coop", "pfl"]), "f5.png", sc=sc)
    plots.fig5(_sweeps(["pfl", "local", "coop"]), "f5b.png", sc=sc)        # another order
    rep = {"what": "delay", "values": [0, 50], "criterion": "first-swing",
           "cct_s": {"coop": [0.2, 0.19], "pfl": [0.2, 0.18]}}
    plots.fig_sweep(rep, {"coop": [], "pfl": []}, "sw.png", sc)
    rows = [{"fault_bus": 1, "trip": "1-2", "controller": c, "cct_s": 0.2} for c in ("pfl", "coop")]
    study_plots.fig_screen(rows, "scr.png", sc=sc)
    want = {"PFL": plots.ctrl_look("pfl")["color"], "cooperative (eq. 15)": plots.ctrl_look("coop")["color"]}
    want = {k: matplotlib.colors.to_hex(v) for k, v in want.items()}
    for fig in drawn:
        got = {k: v for k, v in _colours(fig.axes[-1]).items() if k in want}
        assert got == want, (fig.axes[-1].get_title(), got)
    # the five built-ins: five colours; a plug-in its own, the same each time, none a built-in's
    built = {matplotlib.colors.to_hex(plots.ctrl_look(c)["color"]) for c in plots.CTRL_NAMES}
    assert len(built) == 5
    plug = plots.ctrl_look("mylaws:MyLaw")
    assert plug == plots.ctrl_look("mylaws:MyLaw") and matplotlib.colors.to_hex(plug["color"]) not in built
    assert plots.ctrl_look("pfl(alpha=2)") == plots.ctrl_look("pfl")


def test_fig5_legend_only_for_lines(drawn):
    plots.fig5(_sweeps(["none", "pfl", "coop"]), "f5.png", sc=Scenario())   # open loop never settles
    ax = drawn[0].axes[1]
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["PFL", "cooperative (eq. 15)"]
    plots.fig5(_sweeps(["none"]), "f5n.png", sc=Scenario())                 # nothing settles: no legend
    assert drawn[1].axes[1].get_legend() is None


def test_fig4_storage_map(drawn):
    from dess.studies.simulate import simulate
    res = simulate(Scenario(tf_s=1.0))
    plots.fig4(res, "f4.png")
    a3 = drawn[0].axes[2]
    (im,) = a3.get_images()
    data = im.get_array()
    assert data.shape == (len(res.gen_buses), len(res.t_k))               # a row per agent
    frac = np.asarray(res.P_s) / np.asarray(res.limit_pu)[None, :]
    assert np.allclose(data, 100 * frac.T)
    assert im.get_clim() == (-100, 100)
    assert not a3.texts                                                    # no box over the data
    assert "at the limit" in a3.get_title(loc="left")
    assert [t.get_text() for t in a3.get_yticklabels()][:2] == ["G1", "G2"]


def test_fig6_zoom_beside_the_z_plane(drawn):
    z = [[0.99, 0.03], [0.99, -0.03], [1.0004, 0.0], [0.2, 0.0], [-0.5, 0.5]]
    plots.fig6([[0.0, 1.0]], [[-0.1, 1.0]], "f6.png", sampled=z, Ts_s=0.0333)
    ax, zoom = drawn[0].axes[1], drawn[0].axes[2]
    assert not ax.child_axes                                               # nothing over the plane
    assert ax.get_xlim()[0] < -1 and ax.get_xlim()[1] > 1
    x0, x1 = zoom.get_xlim()
    assert 0.8 < x0 < 1.0 < x1 < 1.2 and "zoom" in zoom.get_title()


def test_screen_ticks_readable_and_scenario_named(drawn):
    rows = [{"fault_bus": b, "trip": f"{b}-{b + 1}", "controller": "pfl", "cct_s": 0.2} for b in range(1, 300)]
    study_plots.fig_screen(rows, "scr.png", sc=Scenario())
    ax = drawn[0].axes[0]
    labels = [t for t in ax.get_xticklabels() if t.get_text()]
    assert min(t.get_fontsize() for t in labels) >= 7
    assert len(labels) <= study_plots._SCREEN_LABELS
    assert "ieee39" in ax.get_title() and "classical model" in ax.get_title()


def test_study_title_names_its_scenario(drawn):
    rows = [{"a": a, "b": b, "controller": c, "cct_s": 0.1 + 0.01 * a}
            for a in (0, 1) for b in (0, 1) for c in ("pfl", "coop")]
    study_plots.fig_study(rows, {"a": [0, 1], "b": [0, 1], "controller": ["pfl", "coop"]}, "s.png",
                          title="study x", sc=Scenario(fault_bus=4, trip=[[4, 5]]))
    ax = drawn[0].axes[0]
    t = ax.get_title()
    assert t.startswith("study x: CCT (s) over a, b, controller") and "ieee39: " in t and "bus 4" in t
    assert "cleared after" not in t                                        # a CCT varies the clearing
    got = _colours(ax)                                                     # b / controller
    for b in "01":
        assert got[f"{b} / pfl"] == matplotlib.colors.to_hex(plots.ctrl_look("pfl")["color"])
        assert got[f"{b} / coop"] == matplotlib.colors.to_hex(plots.ctrl_look("coop")["color"])
    styles = {ln.get_label(): ln.get_linestyle() for ln in ax.get_lines()}
    assert styles["0 / pfl"] != styles["1 / pfl"]                          # b by the dash


def test_choices_paper_values_in_the_legend(drawn):
    by = {c: {"status": "found", "cct_s": v} for c, v in (("pfl", 0.19), ("coop", 0.21))}
    combos = [{"values": {"anti_windup": a}, "by": by, "holds": True} for a in ("none", "clamp")]
    study_plots.fig_choices(combos, {"anti_windup": ["none", "clamp"], "controller": ["pfl", "coop"]},
                            "c.png", paper_ms={"pfl": 260.0, "coop": 270.0})
    ax = drawn[0].axes[0]
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "paper PFL: 260 ms" in legend and "paper cooperative (eq. 15): 270 ms" in legend
    assert not [t for t in ax.texts if "paper" in t.get_text()]            # nothing at the top edge
