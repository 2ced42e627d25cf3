"""The scenario file is given the same way to every command that takes a scenario: positional
(SCENARIO) or --scenario FILE, and two different files are refused."""
import json

import pytest

from dess.cli import build_parser, main
from dess.config.scenario import scenario_from_args

SCEN = '[event]\nfault_bus = 17\nclear_s = 0.07\n[control]\ncontroller = "pfl"\n[run]\ntf_s = 1.0\n'
COMMANDS = (["simulate"], ["cct"], ["eig"], ["paper"], ["sweep", "delay"], ["screen"], ["run"], ["plant", "--run", "r"],
            ["agent", "--id", "3", "--run", "r"], ["agent-check", "--id", "3"])


@pytest.mark.parametrize("cmd", COMMANDS, ids=lambda c: c[0])
def test_both_forms_on_every_scenario_command(tmp_path, cmd):
    f = tmp_path / "s.toml"
    f.write_text(SCEN)
    ap = build_parser()
    for argv in ([*cmd, str(f)], [*cmd, "--scenario", str(f)], [*cmd, str(f), "--scenario", str(f)]):
        sc = scenario_from_args(ap.parse_args(argv))
        assert (sc.controller, sc.clear_s, sc.tf_s) == ("pfl", 0.07, 1.0), argv


def test_two_different_files_are_refused_and_simulate_runs_either_way(tmp_path, capsys):
    f, g = tmp_path / "s.toml", tmp_path / "t.toml"
    f.write_text(SCEN)
    g.write_text(SCEN)
    assert main(["simulate", str(f), "--scenario", str(g)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"two scenario files, {f} and --scenario {g}: give one" in err
    out = []
    for argv in (["simulate", str(f), "--json"], ["simulate", "--scenario", str(f), "--json"]):
        assert main(argv) == 0
        out.append(json.loads(capsys.readouterr().out))
    assert out[0] == out[1] and out[0]["controller"] == "pfl"
