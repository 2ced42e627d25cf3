"""Attack events in a lockstep distributed run (issue 25): every link mode, every sensor mode and
every agent mode at once; equal to ``simulate`` bit for bit, each attack window marked by the plant's
event message in the log, ``replay --verify`` passes on the attacked log, the report lists
the windows."""
from __future__ import annotations

import json

import numpy as np
import pytest

from dess.config.scenario import Scenario
from dess.log.reader import decoded, read_log
from dess.studies.attacks import without_attacks
from dess.studies.simulate import simulate
from helpers import run_dess as dess


def _ev(kind, t, until, **kw):
    return "\n".join(["[[events]]", f'kind = "{kind}"', f"t_s = {t}", f"until_s = {until}"]
                     + [f"{k} = {json.dumps(v)}" for k, v in kw.items()])


ATTACKS = [
    _ev("link_attack", 0.4, 1.2, link="5-4", mode="bias", value=0.05),
    _ev("link_attack", 0.4, 1.2, link="4-5", mode="noise", value=0.02, seed=3),
    _ev("link_attack", 0.4, 1.0, link="6-7", mode="replay", value=0.2),
    _ev("link_attack", 0.5, 1.0, link="*-1", mode="delay", value=0.1),
    _ev("link_attack", 0.5, 1.0, link="3-2", mode="jam"),
    _ev("link_attack", 0.5, 1.0, link="2-3", mode="freeze"),
    _ev("link_attack", 0.5, 1.0, link="8-9", mode="ramp", value=0.1),
    _ev("link_attack", 0.5, 1.0, link="9-8", mode="scale", value=-1.0),
    _ev("sensor_attack", 0.4, 1.0, agent=10, mode="bias", value=0.03),
    _ev("sensor_attack", 0.5, 1.0, agent=7, mode="delay", value=0.1),
    _ev("sensor_attack", 0.5, 1.0, agent=5, mode="noise", value=0.01, seed=1),
    _ev("sensor_attack", 0.5, 1.0, agent=8, mode="freeze"),
    _ev("sensor_attack", 0.5, 1.0, agent=9, mode="replay", value=0.2),
    _ev("sensor_attack", 0.5, 1.0, agent=3, mode="jam"),
    _ev("sensor_attack", 0.5, 1.0, agent=4, mode="ramp", value=0.1),
    _ev("sensor_attack", 0.5, 1.0, agent=2, mode="scale", value=0.5),
    _ev("agent_attack", 0.6, 1.1, agent=6, mode="max"),
    _ev("agent_attack", 0.6, 1.1, agent=7, mode="min"),
    _ev("agent_attack", 0.6, 1.1, agent=2, mode="negate"),
    _ev("agent_attack", 0.6, 1.1, agent=9, mode="constant", value=0.1),
    _ev("agent_attack", 0.6, 1.1, agent=1, mode="scale", value=2.0),
]
SCENARIO = """tf_s = 1.5
[[events]]
kind = "fault"
t_s = 0.2
bus = 16
[[events]]
kind = "clear"
t_s = 0.3
bus = 16
[[events]]
kind = "open"
t_s = 0.3
branch = "16-17"
""" + "\n".join(ATTACKS) + "\n"


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    cwd = tmp_path_factory.mktemp("att")
    (cwd / "att.toml").write_text(SCENARIO)
    r = dess("run", "att.toml", "--run", "att1", "--json", "--no-fig", "--quiet", cwd=cwd)
    assert r.returncode == 0, r.stderr
    return cwd, json.loads(r.stdout)


def test_attacked_lockstep_run_equals_in_process(run):
    cwd, s = run
    out = cwd / "logs" / "att1"
    assert s["complete"] and s["deadline_misses"] == 0 and s["rejected_messages"] == 0
    sc = Scenario.from_dict(json.loads((out / "scenario.json").read_text()))
    assert len(sc.events) == 3 + len(ATTACKS)
    ref = simulate(sc)
    tr = np.load(out / "trajectory.npz")
    assert np.array_equal(tr["delta"], ref.delta) and np.array_equal(tr["P_s"], ref.P_s)
    clean = simulate(without_attacks(sc))
    hit = np.any(ref.P_s != clean.P_s, axis=0)
    assert hit.all()                                 # every agent's setpoints changed by an attack
    assert np.array_equal(ref.P_s[:12], clean.P_s[:12])   # nothing before the first window (0.4 s)
    assert np.all(tr["P_s"][18:33, 5] == ref.limit_pu[5])  # agent 6 at its limit in [0.6, 1.1)


def test_the_log_marks_every_attack_window(run):
    cwd, _s = run
    log = read_log(str(cwd / "logs" / "att1" / "run.mcap"))
    evs = [m for _t, kind, m in decoded(log) if kind == "event" and m["kind"].endswith("_attack")]
    assert len(evs) == len(ATTACKS)
    first = evs[0]
    assert first["k"] == 12 and first["at_s"] == 0.4 and first["entry"]["until_s"] == 1.2
    assert first["text"] == "link 5->4 attacked (bias 0.05 rad/s) until 1.2 s"


def test_verify_and_report_on_the_attacked_log(run):
    cwd, _s = run
    mcap = cwd / "logs" / "att1" / "run.mcap"
    r = dess("replay", mcap, "--verify", "--json", cwd=cwd)
    v = json.loads(r.stdout)
    assert r.returncode == 0 and v["ok"] and v["mismatches"] == 0 and v["checked"] == 450, r.stderr
    r = dess("report", mcap, "--no-fig", "--json", cwd=cwd)
    rep = json.loads(r.stdout)
    att = rep["source"]["attacks"]
    assert len(att) == len(ATTACKS) and att[-5] == {
        "from_s": 0.6, "until_s": 1.1, "attack": "agent 6 compromised (setpoint max) until 1.1 s"}
