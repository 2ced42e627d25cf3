"""The analysis analyses the law that runs (issue 20): every law's discrete-time linear form agrees
with a finite-difference linearisation of its own step(), is derived from step() where it is not
declared, and `dess eig` / the delay margin read it with the parameters that run (--param X=v and
the equivalent flag give the same numbers)."""
from __future__ import annotations

import argparse
import json

import numpy as np
import pytest

from agents import plugins
from agents.linear import from_gains, realise, step_markov
from dess.cli import main
from dess.config.errors import UsageError
from dess.config.scenario import Scenario, add_scenario_arguments, load_scenario, scenario_from_args

from helpers import REPO


@pytest.fixture(autouse=True)
def plugin_path(monkeypatch):
    for p in (REPO / "examples" / "controllers", REPO / "tests" / "data" / "plugins"):
        monkeypatch.syspath_prepend(str(p))
    monkeypatch.setattr(plugins, "_CACHE", {})


def parse(*argv):
    return scenario_from_args(add_scenario_arguments(argparse.ArgumentParser()).parse_args(list(argv)))


LAWS = [("coop", {}), ("coop", {"integrator": "backward"}), ("coop", {"anti_windup": "none"}),
        ("coop", {"k_cp": 0.0}), ("coop", {"k_ci": 0.3, "k_i": 0.0}), ("local", {}),
        ("local", {"integrator": "backward"}), ("local", {"anti_windup": "none"}), ("pfl", {}),
        ("pfl", {"beta": 0.5, "alpha": 2.0}), ("pss", {}),
        ("none", {}), ("mylaws:PConsensus", {"k_cp": 0.2}), ("mylaws:PowerSharing", {"k_e": 0.5}),
        ("mylaws:FilteredDroopDeclared", {"T_f": 0.2})]


@pytest.mark.parametrize("ctrl,params", LAWS, ids=[f"{c}{p or ''}" for c, p in LAWS])
@pytest.mark.parametrize("n_nb", [0, 1, 3])
def test_declared_form_is_the_finite_difference_linearisation_of_step(ctrl, params, n_nb):
    sc = Scenario(controller=ctrl, params=params)
    p = plugins.resolve(sc.controller)
    nb = (2, 5, 9)[:n_nb]
    pm = {1: 5.0, 2: 3.0, 5: 7.0, 9: 2.5}
    law = plugins.linear_law(sc, 1, nb, pm, check=False)         # the form as declared, unchecked
    n = n_nb if p.uses_neighbours else 0
    assert law.origin in ("declared", "gains") and law.n_inputs == 3 * (1 + n)
    y0 = [0.0, 5.0, 5.0] + [v for j in nb[:n] for v in (0.0, pm[j], pm[j])]
    H = step_markov(lambda: plugins.build(sc, 1), y0, n, sc.Ts_s, 12, sc.limit_frac, 1, nb[:n])
    assert np.abs(law.markov(12) - H).max() < 1e-8 * (1 + np.abs(H).max())
    if ctrl not in ("none", "pss"):
        assert np.abs(H).max() > 1e-3                                  # the check has something to check


def test_coop_form_holds_its_parameters():
    """The form is built from the law's own parameters: k_cp only on the neighbour speeds, the
    backward integral's Ts (k_i + n k_ci) in the feedthrough."""
    sc = Scenario(controller="coop", params={"k_cp": 0.0, "integrator": "backward"})
    law = plugins.linear_law(sc, 1, (2, 3))
    d = Scenario()
    assert law.D[0, 3] == law.D[0, 6] == pytest.approx(d.Ts_s * d.k_ci)      # no k_cp, the integral's term
    assert law.D[0, 0] == pytest.approx(-(d.k_p + d.Ts_s * (d.k_i + 2 * d.k_ci)))
    assert law.B[0, 3] == pytest.approx(-d.Ts_s * d.k_ci) and not law.D[0, [1, 2, 4, 5, 7, 8]].any()


def test_a_law_without_a_form_gets_it_derived_from_step():
    """FilteredDroop declares nothing: its realisation has one state with the filter's pole
    1 - Ts/T_f and the Markov parameters of FilteredDroopDeclared."""
    a = plugins.linear_law(Scenario(controller="mylaws:FilteredDroop", params={"T_f": 0.2}), 3, (1, 4))
    b = plugins.linear_law(Scenario(controller="mylaws:FilteredDroopDeclared", params={"T_f": 0.2}), 3, (1, 4))
    assert a.origin == "step()" and a.n_states == 1
    assert a.A[0, 0] == pytest.approx(1 - Scenario().Ts_s / 0.2, abs=1e-9)
    assert np.allclose(a.markov(10), b.markov(10), atol=1e-10)
    z = plugins.linear_law(Scenario(controller="badlaws:NoLinear"), 1)
    assert z.n_states == 0 and not z.D.any()
    for bad, why in (("ReturnsText", "TypeError: step returned str '0.1', not a number"), ("Raises", "boom")):
        with pytest.raises(UsageError, match=f"step\\(\\) failed while it was linearised: .*{why}"):
            plugins.linear_law(Scenario(controller=f"badlaws:{bad}"), 1)
    # the realisation of a two-state law (coop's forms, which are declared) from its Markov parameters
    sc = Scenario(controller="pfl", params={"beta": 0.5})
    law = plugins.linear_law(sc, 1)
    r = realise(law.markov(20), sc.Ts_s)
    assert r.n_states == 1 and np.allclose(r.markov(20), law.markov(20), atol=1e-12)


def test_gain_dict_form_is_a_state_space_law():
    law = from_gains({"d_omega": -0.3, "d_delta": -0.1, "nb_d_delta": 0.05, "nb_P_m": 0.2}, 2, 0.5)
    assert law.n_states == 3 and law.origin == "gains"
    H = law.markov(2)
    assert H[0].tolist() == [-0.3, 0, 0, 0, 0, 0.2, 0, 0, 0.2]
    assert H[1].tolist() == pytest.approx([-0.05, 0, 0, 0.025, 0, 0, 0.025, 0, 0])


def test_a_declared_form_that_is_not_step_is_refused_in_one_line():
    with pytest.raises(UsageError, match=r"'badlaws:WrongLinear': its declared linear form disagrees with its "
                                         r"step\(\) \(agent 1, sample 0, input d_omega") as e:
        plugins.linear_law(Scenario(controller="badlaws:WrongLinear"), 1)
    assert "\n" not in str(e.value)
    with pytest.raises(UsageError, match=r"no linear form can be derived from step\(\) \(its response at sample "
                                         r"40 to input d_omega is not that of a linear law with at most 12 states"):
        plugins.linear_law(Scenario(controller="badlaws:LongMemory"), 1)


def _eig(*argv):
    from dess.studies.experiments import eig
    return eig(parse(*argv))


@pytest.mark.parametrize("param,flag,rho", [
    (["--param", "k_cp=0"], ["--k-cp", "0"], 1.0762),
    (["--param", "integrator=backward"], ["--integrator", "backward"], 1.0000),
    (["--controller", "pfl", "--param", "alpha=2.5"], ["--controller", "pfl", "--alpha", "2.5"], None),
    (["--controller", "local", "--param", "k_p=0.5"], ["--controller", "local", "--k-p", "0.5"], None)])
def test_eig_under_param_equals_eig_under_the_flag(param, flag, rho):
    a, b = _eig(*param), _eig(*flag)
    for key in ("sampled_spectral_radius", "closed_max_real", "open_max_real"):
        assert a[key] == b[key], key
    assert a["sampled_eigs"] == b["sampled_eigs"] and a["closed"] == b["closed"]
    assert a["integrator"] == b["integrator"]
    if rho is not None:
        assert round(a["sampled_spectral_radius"], 4) == rho
    assert round(_eig()["sampled_spectral_radius"], 4) == 1.0632      # the default law differs


def test_continuous_loop_is_eq17_for_both_integrals():
    """The continuous loop is the law as Ts -> 0: forward and backward integrals give eq. 17."""
    f, b = _eig(), _eig("--integrator", "backward")
    ef = np.sort_complex(np.array([complex(*e) for e in f["closed"]]))
    eb = np.sort_complex(np.array([complex(*e) for e in b["closed"]]))
    assert f["closed_max_real"] == pytest.approx(b["closed_max_real"], abs=1e-3)
    assert np.abs(ef[np.abs(ef) > 0.1] - eb[np.abs(eb) > 0.1]).max() < 1e-3


def test_delay_margin_uses_the_same_path():
    from dess.studies.sweep import linear_delay_margins, margin_text
    base = Scenario()
    a = linear_delay_margins(base.replace(params={"k_cp": 0.0}), ["coop"], [0.0, 100.0])["coop"]
    b = linear_delay_margins(base.replace(k_cp=0.0), ["coop"], [0.0, 100.0])["coop"]
    assert a["spectral_radius_by_delay_periods"] == b["spectral_radius_by_delay_periods"]
    assert round(a["spectral_radius_by_delay_periods"][0], 4) == 1.0762
    m = linear_delay_margins(base, ["coop", "local", "mylaws:PConsensus"], [0.0, 100.0])
    assert m["coop"]["periods"] is None and "grows even without delay" in margin_text("coop", m["coop"])
    assert m["local"]["beyond_largest_tried"] and m["local"]["largest_tried_periods"] == 3
    assert margin_text("local", m["local"]) == ("linear delay margin (local, forward integral): beyond the largest "
                                                "delay tried (3 periods = 100.0 ms) (no neighbour links: delay "
                                                "does not enter)")
    rh = m["mylaws:PConsensus"]["spectral_radius_by_delay_periods"]
    assert len(rh) == 4 and rh[3] > rh[0]                               # the delay enters a law with links
    bk = linear_delay_margins(base, ["coop"], [0.0, 300.0])
    assert bk["coop"]["periods"] is None
    bw = linear_delay_margins(base.replace(integrator="backward"), ["coop"], [0.0, 300.0])["coop"]
    assert bw["periods"] is not None and bw["integrator"] == "backward"
    from plant_server.linear import delay_margin, linearize
    from plant_server.plant import Plant
    from topology.for_case import graph_for
    sc = base.replace(integrator="backward")
    mm, rhos, _ = delay_margin(linearize(Plant(sc)), sc, graph_for(sc).laplacian(), 9)
    assert mm == bw["periods"] and rhos == bw["spectral_radius_by_delay_periods"]


@pytest.mark.parametrize("argv", [["--controller", "local", "--k-cp", "5"], ["--controller", "local", "--param", "k_cp=5"],
                                  ["--controller", "pfl", "--k-i", "1"], ["--controller", "coop", "--alpha", "2"]])
def test_a_gain_the_law_does_not_take_is_refused_flag_or_param(argv, capsys):
    assert main(["eig"] + argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "takes no parameter" in err
    for cmd in (["simulate"], ["cct"], ["run", "--tf", "1"], ["plant", "--run", "x"], ["agent", "--id", "1", "--run", "x"]):
        assert main(cmd + argv) == 2
        assert capsys.readouterr().err == err, cmd


def test_agent_check_refuses_a_gain_flag_the_law_does_not_take(capsys):
    assert main(["agent-check", "--id", "1", "--controller", "local", "--k-cp", "5"]) == 2
    assert "takes no parameter 'k_cp' (given as --k-cp" in capsys.readouterr().err


def test_a_plugin_gets_its_gain_as_param_not_as_the_builtin_flag(capsys):
    assert main(["eig", "--controller", "mylaws:PConsensus", "--k-cp", "5"]) == 2
    assert "give it to this law as --param k_cp=VALUE" in capsys.readouterr().err


def test_sweep_refuses_a_gain_none_of_its_laws_takes(capsys):
    assert main(["sweep", "delay", "--controllers", "local,pfl", "--k-cp", "5", "--values", "0"]) == 2
    assert capsys.readouterr().err.count("\n") == 1


def test_Ts_as_a_fraction_everywhere(tmp_path, capsys):
    assert parse("--Ts", "2/60").Ts_s == 2 / 60
    assert parse("--Ts", "1/120").Ts_s == 1 / 120
    f = tmp_path / "s.toml"
    f.write_text('[control]\nTs_s = "1/60"\n')
    assert load_scenario(f).Ts_s == 1 / 60
    assert Scenario.from_dict({"Ts_s": "2/60"}).Ts_s == 2 / 60
    assert main(["eig", "--Ts", "2/60", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["Ts_s"] == 2 / 60 and round(d["sampled_spectral_radius"], 4) == 1.0632
    for bad in ("1/0", "x/60", "2/"):
        assert main(["eig", "--Ts", bad]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "fraction" in err
    f.write_text('Ts_s = "1/0"\n')
    assert main(["eig", "--scenario", str(f)]) == 2
    from dess.studies.study import parse_study              # a study's axis (the paper-choices' Ts axis)
    st = parse_study({"base": {"Ts_s": "1/60"}, "axes": {"Ts_s": ["2/60", "1/120", 0.05]}, "compute": {"what": ["eig"]}})
    assert st.axes["Ts_s"] == [2 / 60, 1 / 120, 0.05]
    with pytest.raises(UsageError, match="Ts_s must be a number or a fraction P/Q, got '2/0'"):
        parse_study({"axes": {"Ts_s": ["2/0"]}, "compute": {"what": ["eig"]}})


def test_detailed_delay_margin_is_the_detailed_loop_of_each_law():
    """--model detailed: the margin is the detailed model's (it was the classical one's), with the
    plant of each law ("pss" switches the MB-PSS on): at d = 0 it is eig's sampled loop."""
    from dess.studies.experiments import eig
    from dess.studies.sweep import linear_delay_margins
    base = Scenario(model="detailed")
    m = linear_delay_margins(base, ["pss"], [0.0])["pss"]
    assert m["spectral_radius_by_delay_periods"][0] == pytest.approx(
        eig(base.replace(controller="pss"))["sampled_spectral_radius"], abs=1e-12)


def test_derived_and_declared_forms_give_the_same_loops():
    """eig of a law whose form is derived from step() equals eig of the same law declared."""
    a = _eig("--controller", "mylaws:FilteredDroop")
    b = _eig("--controller", "mylaws:FilteredDroopDeclared")
    ea = np.sort_complex(np.array([complex(*e) for e in a["closed"]]))
    eb = np.sort_complex(np.array([complex(*e) for e in b["closed"]]))
    assert len(ea) == len(eb) == 30 and np.abs(ea - eb).max() < 1e-8          # 20 plant + 10 filter states
    assert a["sampled_spectral_radius"] == pytest.approx(b["sampled_spectral_radius"], abs=1e-12)


def test_the_form_is_python_controls_ss():
    control = pytest.importorskip("control")
    law = plugins.linear_law(Scenario(controller="coop", params={"integrator": "backward"}), 1, (2, 3))
    s = law.ss()
    assert isinstance(s, control.StateSpace) and s.dt == Scenario().Ts_s and (s.ninputs, s.noutputs) == (9, 1)
    u = np.zeros((9, 6))
    u[3, 0] = 1.0                                        # a unit pulse on neighbour 1's speed
    y = control.forced_response(s, T=np.arange(6) * s.dt, U=u).outputs
    assert np.allclose(y, law.markov(5)[:, 3], atol=1e-15)
