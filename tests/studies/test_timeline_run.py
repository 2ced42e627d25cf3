"""A timeline (reclose, generator trip, load step, set) in a lockstep distributed run: equal to
``simulate`` bit for bit, the events on the wire and in the log, the tripped generator's agent
silent and not waited for, replay --verify and report on the log."""
from __future__ import annotations

import json

import numpy as np
import pytest

from dess.config.scenario import Scenario
from dess.log.reader import decoded, read_log
from dess.studies.simulate import simulate
from helpers import run_dess as dess

TIMELINE = """
[event]
tf_s = 2.0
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
after_clear_s = 0.3
branch = "16-17"
[[events]]
kind = "gen_trip"
t_s = 1.0
gen = 4
[[events]]
kind = "load"
t_s = 1.2
bus = 16
p_mw = 100.0
[[events]]
kind = "set"
t_s = 1.5
field = "limit_frac"
value = 0.05
"""


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    cwd = tmp_path_factory.mktemp("tl")
    (cwd / "tl.toml").write_text(TIMELINE)
    r = dess("run", "tl.toml", "--run", "tl1", "--json", "--no-fig", "--quiet", cwd=cwd)
    assert r.returncode == 0, r.stderr
    return cwd, json.loads(r.stdout)


def test_timeline_lockstep_equals_in_process(run):
    cwd, s = run
    out = cwd / "logs" / "tl1"
    assert s["complete"] and s["deadline_misses"] == 0 and s["rejected_messages"] == 0
    sc = Scenario.from_dict(json.loads((out / "scenario.json").read_text()))
    assert len(sc.events) == 7 and sc.fault_bus is None
    ref = simulate(sc)
    tr = np.load(out / "trajectory.npz")
    assert np.array_equal(tr["delta"], ref.delta) and np.array_equal(tr["P_s"], ref.P_s)
    # agent 4's generator tripped at 1.0 s (step 30): told, not waited for, no miss counted
    assert [e for e in s["presence_events"] if e["event"] == "out"] == [
        {"event": "out", "i": 4, "k": 30, "t": 1.0, "wall_s": pytest.approx(0, abs=1e9)}]


def test_timeline_on_the_wire_and_in_the_log(run):
    cwd, _s = run
    log = read_log(cwd / "logs" / "tl1" / "run.mcap")
    msgs = list(decoded(log))
    ev = [m for _t, kind, m in msgs if kind == "event"]
    assert [(m["kind"], m["k"]) for m in ev] == [("fault", 15), ("clear", 18), ("open", 18), ("close", 27),
                                                 ("gen_trip", 30), ("load", 36), ("set", 45)]
    assert ev[-1]["entry"] == {"kind": "set", "t_s": 1.5, "field": "limit_frac", "value": 0.05}
    meas4 = {m["k"]: m for _t, kind, m in msgs if kind == "meas" and m["i"] == 4}
    assert meas4[30]["out"] and "out" not in meas4[29]
    sp4 = {m["k"] for _t, kind, m in msgs if kind == "setpoint" and m["i"] == 4}
    assert max(sp4) == 29                                 # its agent stopped publishing
    sets = [m["k"] for _t, kind, m in msgs if kind == "meas" and "set" in m]
    assert sorted(set(sets)) == [45] and len(sets) == 10   # to every agent at the first sample at 1.5 s


def test_timeline_replay_verify_and_report(run):
    cwd, _s = run
    log = cwd / "logs" / "tl1" / "run.mcap"
    v = dess("replay", log, "--verify", "--json", cwd=cwd)
    assert v.returncode == 0 and json.loads(v.stdout)["ok"], v.stdout + v.stderr
    r = dess("report", log, "--json", "--out", cwd / "rep", cwd=cwd)
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout)
    assert [e["event"] for e in rep["source"]["timeline"]][-3:] == [
        "generator 4 tripped", "load +100 MW +0 Mvar at bus 16", "limit_frac = 0.05"]
    assert rep["saturated_time_s_per_agent"][3] <= 1.0 + 1e-9   # no storage at a machine out of service
    e = dess("export", log, "--out", cwd / "exp", cwd=cwd)
    assert e.returncode == 0, e.stderr


def test_timeline_detailed_model_lockstep_equals_in_process(tmp_path):
    """The detailed plant (GENROU, exciters) applies every kind too: fault with reclosing, a
    generator trip (no current, P_e 0, rotor frozen), a load step, a set; lockstep = simulate."""
    r = dess("run", "--model", "detailed", "--tf", "1.2", "--run", "tld", "--json", "--no-fig", "--quiet",
             "--event", "fault t_s=0.2 bus=16", "--event", "clear t_s=0.3 bus=16",
             "--event", "open t_s=0.3 branch=16-17", "--event", "close after_clear_s=0.2 branch=16-17",
             "--event", "gen_trip t_s=0.6 gen=4", "--event", "load t_s=0.7 bus=16 p_mw=100",
             "--event", "set t_s=0.9 field=limit_frac value=0.05", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert s["complete"] and s["deadline_misses"] == 0
    out = tmp_path / "logs" / "tld"
    sc = Scenario.from_dict(json.loads((out / "scenario.json").read_text()))
    assert sc.model == "detailed" and len(sc.events) == 7
    ref = simulate(sc)
    tr = np.load(out / "trajectory.npz")
    assert np.array_equal(tr["delta"], ref.delta) and np.array_equal(tr["P_s"], ref.P_s)
    after = ref.t > 0.6
    assert np.all(ref.P_e[after, 3] == 0.0) and np.ptp(ref.delta[after, 3]) == 0.0
    assert np.all(ref.P_s[ref.t_k >= 0.6, 3] == 0.0)
    from plant_server.plant import make_plant
    lim = 0.05 * np.abs(make_plant(sc).P_m_store)      # after the set the agents hold the new limit themselves
    late = ref.t_k >= 0.9 - 1e-9
    assert np.all(np.abs(ref.P_s[late]) <= lim * (1 + 1e-12)) and np.any(np.abs(ref.P_s[~late]) > lim * 1.2)
    assert ref.clipped == 0 and s["clipped"] == 0
