"""The scenario declaration: every field declared once drives the file, the flags and the checks."""
from __future__ import annotations

import argparse
import json

import pytest

from dess.config.errors import UsageError
from dess.config.numbers import NONNEG, integer, number
from dess.config.scenario import (PARAMS, Scenario, add_scenario_arguments, check_detailed_options, load_scenario,
                                  scenario_from_args)


def parse(*argv, scenario_option=True):
    p = add_scenario_arguments(argparse.ArgumentParser(), scenario_option=scenario_option)
    return p.parse_args(list(argv))


def test_defaults_are_the_papers_and_validate():
    sc = Scenario().validate()
    assert sc.fault_bus == 17 and sc.trip == [[16, 17]] and sc.controller == "coop" and sc.tf_s == 10.0
    assert sc.n_steps == 300 and sc.t_clear_s == pytest.approx(0.6)
    assert Scenario.from_dict(sc.to_dict()) == sc


def test_every_field_is_declared_with_a_known_kind_and_section():
    for name, p in PARAMS.items():
        assert p.kind in ("float", "int", "str", "bool", "bus", "lines", "controller", "params", "storage",
                          "events", "shares"), name
        assert p.section in ("event", "events", "control", "links", "model", "criterion", "storage"), name
        assert p.help, name


def test_todays_flags_map_to_fields():
    a = parse("--tf", "3", "--clear", "0.07", "--t-fault", "0.2", "--Ts", "0.05", "--D", "0.5",
              "--fault-r", "0.01", "--fault-x", "0.02", "--links", "l.toml", "--limit-frac", "0.2",
              "--k-p", "0.3", "--k-i", "2", "--k-cp", "0.1", "--k-ci", "9", "--alpha", "2", "--beta", "0.5",
              "--governor", "--trip", "16-17", "--trip", "15:16", "--fault-bus", "16", "--seed", "4",
              "--drop", "0.1", "--delay-ms", "20", "--jitter-ms", "5", "--jitter-dist", "normal",
              "--stale-limit-s", "0.3", "--model", "detailed", "--machine", "twoaxis", "--exciter", "dc1a",
              "--pss", "pss1a", "--storage-model", "swing", "--anti-windup", "clamp", "--integrator", "backward",
              "--base-mva", "200", "--max-angle-deg", "90", "--controller", "local", "--topology", "ring")
    sc = scenario_from_args(a)
    assert (sc.tf_s, sc.clear_s, sc.t_fault_s, sc.Ts_s, sc.D_pu) == (3.0, 0.07, 0.2, 0.05, 0.5)
    assert (sc.fault_r_pu, sc.fault_x_pu, sc.links_file, sc.limit_frac) == (0.01, 0.02, "l.toml", 0.2)
    assert (sc.k_p, sc.k_i, sc.k_cp, sc.k_ci, sc.alpha, sc.beta) == (0.3, 2.0, 0.1, 9.0, 2.0, 0.5)
    assert sc.governor is True and sc.trip == [[16, 17], [15, 16]] and sc.fault_bus == 16 and sc.seed == 4
    assert (sc.drop, sc.delay_ms, sc.jitter_ms, sc.jitter_dist, sc.stale_limit_s) == (0.1, 20.0, 5.0, "normal", 0.3)
    assert (sc.model, sc.machine, sc.exciter, sc.pss, sc.storage_model) == ("detailed", "twoaxis", "dc1a", "pss1a",
                                                                            "swing")
    assert (sc.anti_windup, sc.integrator, sc.base_mva, sc.max_angle_deg) == ("clamp", "backward", 200.0, 90.0)
    assert (sc.controller, sc.topology) == ("local", "ring")


def test_unset_options_keep_the_file(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text("[event]\nclear_s = 0.05\nfault_bus = 4\n[control]\ncontroller = \"local\"\n[model]\nD_pu = 1.0\n")
    sc = scenario_from_args(parse("--scenario", str(f), "--tf", "2"))
    assert (sc.clear_s, sc.fault_bus, sc.controller, sc.D_pu, sc.tf_s) == (0.05, 4, "local", 1.0, 2.0)
    assert scenario_from_args(parse("--fault-bus", "none", "--trip", "none")).fault_bus is None
    assert scenario_from_args(parse("--trip", "none")).trip == []
    assert scenario_from_args(parse(scenario_option=False)) == Scenario()


def test_json_file_and_positional_scenario_file(tmp_path):
    """What ``dess plant`` / ``dess agent`` read: the JSON ``dess run`` writes, options on top."""
    f = tmp_path / "scenario.json"
    f.write_text(json.dumps(Scenario().replace(controller="local", tf_s=3.0).to_dict()))
    ns = argparse.Namespace(**{**vars(parse("--clear", "0.05")), "scenario_file": str(f)})
    sc = scenario_from_args(ns)
    assert (sc.controller, sc.tf_s, sc.clear_s) == ("local", 3.0, 0.05)
    assert load_scenario(f) == Scenario().replace(controller="local", tf_s=3.0)
    f.write_text("[1, 2]")
    with pytest.raises(UsageError, match="expected a JSON object"):
        load_scenario(f)
    f.write_text("{")
    with pytest.raises(UsageError, match="not valid JSON"):
        load_scenario(f)


@pytest.mark.parametrize("argv,msg", [
    (["--tf", "-3"], "horizon tf must be positive"),
    (["--tf", "x"], "--tf must be a number, got 'x'"),
    (["--k-p", "nan"], "--k-p must be finite"),
    (["--k-i", "-1"], "k_i must not be negative"),
    (["--t-fault", "-1"], "fault time must not be negative"),
    (["--clear", "0"], "clearing must come after the fault"),
    (["--controller", "magic law"], "unknown controller 'magic law'"),
    (["--model", "x"], "unknown model 'x'"),
    (["--storage-model", "x"], "unknown storage model"),
    (["--jitter-dist", "cauchy"], "unknown jitter distribution"),
    (["--drop", "2"], "drop must be a probability in [0, 1]"),
    (["--seed", "1.5"], "--seed must be an integer"),
    (["--fault-bus", "x"], "--fault-bus must be a bus number"),
    (["--trip", "banana"], "a line is written A-B"),
    (["--pss", "pss4b"], "needs --model detailed"),
    (["--controller", "pss"], "needs --model detailed"),
    (["--Ts", "1e-6"], "samples is over the limit"),
])
def test_bad_option_is_one_usage_error(argv, msg):
    with pytest.raises(UsageError, match=None) as e:
        scenario_from_args(parse(*argv))
    assert msg in str(e.value) and "\n" not in str(e.value)


@pytest.mark.parametrize("d,msg", [
    ({"wibble": 2}, "unknown scenario key(s): wibble"),
    ({"control": {"k_p": "x"}}, "k_p must be a number"),
    ({"k_p": float("inf")}, "k_p must be finite"),
    ({"governor": 1}, "governor must be true or false"),
    ({"trip": [[16]]}, "a tripped line is a pair of buses"),
    ({"trip": [["a", 1]]}, "a tripped line is a pair of buses"),
    ({"fault_bus": "x"}, "fault bus must be a bus number"),
    ({"seed": "x"}, "seed must be an integer"),
    ({"drop": "x"}, "drop must be a number"),
    ({"topology": 3}, "topology must be text"),
    ({"max_angle_deg": 0}, "max_angle_deg must be in (0, 360]"),
    ({"freq_band_hz": 0}, "freq_band_hz must be positive"),
    ({"dt_max_s": 0}, "step dt_max_s must be positive"),
])
def test_bad_file_value_is_one_usage_error(d, msg):
    with pytest.raises(UsageError) as e:
        Scenario.from_dict(d)
    assert msg in str(e.value)


def test_file_values_are_coerced():
    sc = Scenario.from_dict({"event": {"tf_s": 3, "fault_bus": 16.0, "trip": [["16", 17]]}, "seed": "5"})
    assert sc.tf_s == 3.0 and isinstance(sc.tf_s, float) and sc.fault_bus == 16 and sc.trip == [[16, 17]]
    assert sc.seed == 5


def test_check_detailed_options_without_validate():
    with pytest.raises(UsageError, match="unknown exciter 'x'"):
        check_detailed_options(Scenario(exciter="x"))


def test_number_is_the_one_validator():
    assert number("x", "2.5") == 2.5
    with pytest.raises(UsageError, match="x must not be negative, got -1"):
        number("x", -1, ok=NONNEG[0], must=NONNEG[1])
    with pytest.raises(UsageError, match="must not be negative"):
        number("x", "inf", ok=NONNEG[0], must=NONNEG[1])
    with pytest.raises(ValueError):
        integer(2.5)
    with pytest.raises(ValueError):
        integer(True)
    assert integer("7") == 7 and integer(7.0) == 7
