"""The timeline of a scenario (dess.config.events): [[events]], --event, the [event] shorthand,
and the bad input of issue 22 (one line, exit 2, nothing written)."""
from __future__ import annotations

import argparse

import pytest

from dess.cli import main
from dess.config.errors import UsageError
from dess.config.events import describe, shorthand, timeline, with_first_fault_duration
from dess.config.scenario import Scenario, add_scenario_arguments, load_scenario, scenario_from_args

TOML = """
[event]
tf_s = 3.0
[[events]]
kind = "fault"
t_s = 0.5
bus = 16
[[events]]
kind = "clear"
t_s = 0.6
bus = 16
[[events]]
kind = "open"
t_s = 0.6
branch = "16-17"
[[events]]
kind = "close"
after_clear_s = 0.5
branch = "16-17"
[[events]]
kind = "gen_trip"
t_s = 1.0
gen = 4
[[events]]
kind = "load"
t_s = 1.0
bus = 16
p_mw = 300.0
q_mvar = 100.0
[[events]]
kind = "set"
t_s = 2.0
field = "limit_frac"
value = 0.05
"""
FLAGS = ["fault t_s=0.5 bus=16", "clear t_s=0.6 bus=16", "open t_s=0.6 branch=16-17",
         "close after_clear_s=0.5 branch=16-17", "gen_trip t_s=1.0 gen=4",
         "load t_s=1.0 bus=16 p_mw=300.0 q_mvar=100.0", "set t_s=2.0 field=limit_frac value=0.05"]


def _args(argv):
    p = argparse.ArgumentParser()
    add_scenario_arguments(p)
    return p.parse_args(argv)


def test_toml_and_flags_give_the_same_scenario(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text(TOML)
    a = load_scenario(f)
    b = scenario_from_args(_args(["--tf", "3", *sum((["--event", x] for x in FLAGS), [])]))
    assert a == b
    assert a.fault_bus is None and a.trip == []          # the shorthand's defaults add no fault
    assert Scenario.from_dict(a.to_dict()) == a           # the JSON a run writes reads back
    assert describe(a) == [(0.5, "fault at bus 16"), (0.6, "fault at bus 16 cleared"), (0.6, "line 16-17 opened"),
                           (1.0, "generator 4 tripped"), (1.0, "load +300 MW +100 Mvar at bus 16"),
                           (1.1, "line 16-17 reclosed"), (2.0, "limit_frac = 0.05")]


def test_shorthand_is_one_fault_its_clearing_and_the_lines():
    sc = Scenario()
    assert [(e.kind, e.t) for e in shorthand(sc)] == [("fault", 0.5), ("clear", 0.6), ("open", 0.6)]
    assert "events" not in sc.to_dict()                   # a shorthand run's JSON as before


def test_first_fault_duration_moves_its_clear_the_lines_and_after_clear_events(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text(TOML)
    sc = with_first_fault_duration(load_scenario(f), 0.25)
    t = {e.text(): e.t for e in timeline(sc)}
    assert t["fault at bus 16 cleared"] == 0.75 and t["line 16-17 opened"] == 0.75
    assert t["line 16-17 reclosed"] == pytest.approx(1.25)
    assert t["generator 4 tripped"] == 1.0                # an absolute time stays


BAD = [
    (["--event", "bogus t_s=1"], "unknown kind 'bogus'"),
    (["--event", "open t_s=1 branch=16-17 foo=2"], "unknown key(s) foo"),
    (["--event", "open t_s=-1 branch=16-17"], "not inside the run"),
    (["--event", "gen_trip t_s=20 gen=1"], "not inside the run"),
    (["--event", "open t_s=1 branch=1-3"], "no line 1-3"),
    (["--event", "fault t_s=1 bus=99"], "unknown bus 99"),
    (["--event", "gen_trip t_s=1 gen=11"], "no generator 11"),
    (["--event", "close t_s=1 branch=16-17"], "already closed"),
    (["--event", "open t_s=1 branch=16-17", "--event", "open t_s=2 branch=16-17"], "already open"),
    (["--event", "clear t_s=1 bus=16"], "which has no fault"),
    ([*sum((["--event", f"gen_trip t_s=1 gen={g}"] for g in range(1, 11)), [])], "leaves no generator"),
    (["--event", "set t_s=1 field=tf_s value=3"], "cannot change during a run"),
    (["--event", "open t_s=1 branch=16-17", "--event", "close t_s=1 branch=16-17"], "contradict"),
    (["--event", "close after_clear_s=0.5 branch=16-17"], "after_clear_s needs a fault"),
    (["--event", "gen_trip t_s=1 gen=2", "--fault-bus", "16"], "not both"),
    (["--event", "open t_s=1"], "branch is missing"),
]


@pytest.mark.parametrize("argv,words", BAD)
def test_bad_timeline_is_one_line_exit_2_nothing_written(tmp_path, capsys, argv, words):
    out = tmp_path / "out"
    assert main(["simulate", "--tf", "3", "--out", str(out), *argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and words in err, err
    assert not out.exists()


def test_both_shorthand_and_events_in_a_file(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text("[event]\nfault_bus = 16\n" + TOML.replace("[event]\ntf_s = 3.0\n", ""))
    with pytest.raises(UsageError, match="not both"):
        load_scenario(f)


def test_a_case_file_has_no_default_disturbance(tmp_path, capsys):
    """Issue 21: the IEEE 39 defaults are not applied to another case: the message says what to give."""
    from helpers import REPO
    assert main(["simulate", "--case", str(REPO / "tests" / "data" / "kundur"), "--tf", "1"]) == 2
    err = capsys.readouterr().err
    assert "has no default disturbance" in err and "--fault-bus N" in err and "[[events]]" in err
    assert "--event \"open t_s=0.6 branch=16-17\"" in err     # what to write to mean bus 17 and 16-17 there


def test_eig_of_a_timeline_scenario_linearises_before_its_events(capsys):
    """dess eig (both models) linearises at the pre-event equilibrium: a timeline's events later
    than its one-step plant are no bad input there."""
    for model in ("classical", "detailed"):
        assert main(["eig", "--model", model, "--json", "--event", "gen_trip t_s=1 gen=4"]) == 0, model
    capsys.readouterr()


def test_set_takes_the_storage_name_p_max_frac():
    """[storage] calls the rating p_max_frac; a `set` by that name is the set of limit_frac (one name on the
    wire and in the log)."""
    a = scenario_from_args(_args(["--event", "set t_s=2.0 field=p_max_frac value=0.05"]))
    b = scenario_from_args(_args(["--event", "set t_s=2.0 field=limit_frac value=0.05"]))
    assert a == b and a.events[0]["field"] == "limit_frac"
