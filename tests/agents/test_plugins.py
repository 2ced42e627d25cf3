"""Controller plug-ins in process: the contract of docs/controllers.md (the issue's exact class),
the registry (built-ins, module:Class, an entry point of an installed distribution), parameters
from --param and [control.params], bad input as one line, faults held and counted (the linear form: tests/agents/test_linear_form.py)."""
from __future__ import annotations

import argparse
import math
import sys

import numpy as np
import pytest

from agents import plugins
from agents.core import AgentCore
from dess.config.errors import UsageError
from dess.config.scenario import Scenario, add_scenario_arguments, load_scenario, scenario_from_args

from helpers import REPO
EXAMPLES = REPO / "examples" / "controllers"
DATA = REPO / "tests" / "data" / "plugins"

# the issue's class, character for character
ISSUE_LAW = '''
class PConsensus:
    """u_i = -(k_p dω_i + k_cp Σ_j (dω_i - dω_j))"""
    uses_neighbours = True                      # subscribe to the graph's neighbours

    def __init__(self, agent_id, Ts, k_p=0.2653, k_cp=0.0796):   # defaults = parameters
        self.k_p, self.k_cp = k_p, k_cp

    def step(self, own, neighbours):            # called once per control period
        w = own["d_omega"]
        e_d = sum(w - m["d_omega"] for m in neighbours.values())
        return -(self.k_p * w + self.k_cp * e_d)  # unsaturated command, pu; dess saturates it
'''


@pytest.fixture(autouse=True)
def plugin_path(monkeypatch, tmp_path):
    (tmp_path / "issue_laws.py").write_text(ISSUE_LAW)
    for p in (str(tmp_path), str(EXAMPLES), str(DATA), str(DATA / "site")):
        monkeypatch.syspath_prepend(p)
    monkeypatch.setattr(plugins, "_CACHE", {})


def parse(*argv):
    return scenario_from_args(add_scenario_arguments(argparse.ArgumentParser()).parse_args(list(argv)))


def _m(i, k, w, Pe=5.0, Pm=5.0):
    return {"i": i, "k": k, "t": k / 30, "d_omega": w, "P_e": Pe, "P_m": Pm}


def test_the_issue_class_runs_unchanged_and_gets_whole_measurements():
    sc = parse("--controller", "issue_laws:PConsensus", "--param", "k_cp=0.5")
    a = AgentCore(1, sc, [10, 8])
    assert a.neighbours == [8, 10]
    P, sat, used = a.step(_m(1, 0, 0.01), {8: _m(8, 0, 0.02), 10: None}, 0)
    assert P == pytest.approx(-(0.2653 * 0.01 + 0.5 * (0.01 - 0.02))) and not sat
    assert used == {8: 0, 10: None}
    seen = {}
    a.ctrl.step = lambda own, nb: seen.update(own=own, nb=nb) or 0.0
    a._ctrl_step = a.ctrl.step
    a.step(_m(1, 1, 0.0), {8: _m(8, 1, 0.1, Pe=4.0), 10: _m(10, 1, 0.2)}, 1)
    assert list(seen["nb"]) == [8, 10]                               # id order
    assert seen["nb"][8] == {"i": 8, "k": 1, "t": 1 / 30, "d_omega": 0.1, "P_e": 4.0, "P_m": 5.0}
    assert seen["own"]["limit"] == pytest.approx(0.5) and seen["own"]["k"] == 1


def test_registry_lists_builtins_and_an_installed_entry_point():
    names = [p.spec for p in plugins.available()]
    assert names[:5] == ["none", "local", "coop", "pfl", "pss"] and "droop" in names
    p = plugins.resolve("droop")
    assert p.origin.startswith("entry point thirdparty_laws:Droop")
    assert [(q.name, q.default) for q in p.parameters] == [("k", 0.3)]
    sc = Scenario(controller="droop", params={"k": 0.5}).validate()
    assert AgentCore(1, sc, [2]).step(_m(1, 0, 0.1), {}, 0)[0] == pytest.approx(-0.05)
    coop = plugins.resolve("coop")
    assert coop.builtin and coop.uses_neighbours and coop.sha256 and coop.has_linear


def test_params_from_toml_and_flags_and_builtins_keep_their_fields(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text('[control]\ncontroller = "mylaws:PowerSharing"\n[control.params]\nk_e = 0.1\n')
    sc = load_scenario(f)
    assert sc.params == {"k_e": 0.1}
    assert plugins.effective_params(sc) == {"k_p": 0.2653, "k_e": 0.1}
    sc2 = parse("--scenario", str(f), "--param", "k_p=1")
    assert plugins.effective_params(sc2) == {"k_p": 1.0, "k_e": 0.1}
    assert Scenario.from_dict(sc2.to_dict()) == sc2                  # scenario.json round trip
    # built-ins: the scenario gain fields are the defaults; --param overrides one of them
    b = parse("--k-cp", "0.3")
    assert plugins.effective_params(b)["k_cp"] == 0.3 and "params" not in b.to_dict()
    assert plugins.effective_params(parse("--k-cp", "0.3", "--param", "k_cp=0"))["k_cp"] == 0.0
    assert plugins.effective_params(parse("--controller", "pfl", "--alpha", "2")) == {"alpha": 2.0, "beta": 0.0}


@pytest.mark.parametrize("argv, msg", [
    (["--controller", "no_such_module:Law"], "no module named 'no_such_module'"),
    (["--controller", "broken_import:Law"], "importing broken_import failed: ImportError: this plug-in needs"),
    (["--controller", "mylaws:Missing"], "module mylaws has no 'Missing'"),
    (["--controller", "badlaws:NoStep"], "has no step(own, neighbours) method"),
    (["--controller", "nosuchname"], "unknown controller 'nosuchname'"),
    (["--controller", "mylaws:PConsensus", "--param", "k_x=1"], "takes no parameter 'k_x' (it takes k_p, k_cp)"),
    (["--controller", "mylaws:PConsensus", "--param", "k_p=fast"], "parameter k_p must be float, got 'fast'"),
    (["--controller", "badlaws:NoLinear", "--param", "on=3"], "parameter on must be bool"),
    (["--controller", "badlaws:NoLinear", "--param", "n=1.5"], "parameter n must be int"),
    (["--controller", "coop", "--param", "integrator=sideways"], "unknown integrator 'sideways' (forward or backward)"),
    (["--controller", "none", "--param", "k=1"], "takes no parameter 'k' (it takes no parameters)"),
])
def test_bad_controller_input_is_one_line(argv, msg):
    with pytest.raises(UsageError) as e:
        plugins.check(parse(*argv))
    assert msg in str(e.value) and "\n" not in str(e.value)


@pytest.mark.parametrize("cls, faults", [("Raises", 2), ("ReturnsNaN", 3), ("ReturnsText", 6)])
def test_a_failing_step_is_counted_and_the_last_output_held(cls, faults):
    a = AgentCore(1, parse("--controller", f"badlaws:{cls}"), [])
    out = [a.step(_m(1, k, 0.01 * (k + 1)), {}, k)[0] for k in range(6)]
    assert a.faults == faults and a.first_fault.startswith("step ")
    for k in range(1, 6):
        if out[k] != pytest.approx(-0.2 * 0.01 * (k + 1)):
            assert out[k] == out[k - 1]                                # held
    assert all(math.isfinite(x) for x in out)


def test_faults_reach_the_simulate_summary():
    from dess.studies.simulate import simulate
    res = simulate(parse("--controller", "badlaws:Raises", "--tf", "0.3", "--fault-bus", "none", "--trip", "none"))
    assert res.controller_faults["1"]["count"] == 3 and "RuntimeError: boom" in res.controller_faults["1"]["first"]


def test_the_built_in_laws_are_named_once():
    # the scenario's list of built-ins (config layer), the registry's classes and the
    # --controller help name the same laws in the same order
    from agents.controllers import BUILTINS
    from dess.config.scenario import CONTROLLERS, PARAMS
    assert tuple(BUILTINS) == CONTROLLERS
    assert PARAMS["controller"].help.startswith(" | ".join(CONTROLLERS) + " ")
