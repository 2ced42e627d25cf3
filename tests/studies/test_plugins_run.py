"""Controller plug-ins over the real runtime: every agent process loads examples/controllers'
laws; a lockstep ``dess run --tf 1`` equals the in-process loop bit for bit; the log names the
plug-in (spec, parameters, source hash) and ``dess replay --verify`` reproduces it, or names the
agent and step where a non-deterministic law differs; a plug-in that fails to import stops the
run before step 0 with one line."""
from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from dess.config.scenario import Scenario
from dess.log.reader import read_log
from helpers import REPO, subprocess_env

PLUGIN_PATH = os.pathsep.join([str(REPO / "examples" / "controllers"), str(REPO / "tests" / "data" / "plugins")])


def env():
    e = subprocess_env()
    e["PYTHONPATH"] = e["PYTHONPATH"] + os.pathsep + PLUGIN_PATH
    return e


def dess(*args, cwd, timeout=90):
    return subprocess.run([sys.executable, "-m", "dess.cli", *map(str, args)], cwd=cwd, env=env(),
                          capture_output=True, text=True, timeout=timeout)


@pytest.fixture(autouse=True)
def plugin_path(monkeypatch):
    for p in PLUGIN_PATH.split(os.pathsep):
        monkeypatch.syspath_prepend(p)


@pytest.mark.parametrize("law, params", [("mylaws:PConsensus", ["--param", "k_cp=0.1"]),
                                         ("mylaws:PowerSharing", [])])
def test_distributed_run_of_an_example_law_equals_in_process(tmp_path, law, params):
    from dess.studies.simulate import simulate
    run = law.split(":")[1].lower()
    r = dess("run", "--tf", "1", "--controller", law, *params, "--run", run, "--json", "--quiet",
             "--no-fig", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert s["complete"] and s["deadline_misses"] == 0 and "controller_faults" not in s
    cp = s["controller_plugin"]
    src = REPO / "examples" / "controllers" / "mylaws.py"
    import hashlib
    assert cp["spec"] == law and cp["source_sha256"] == hashlib.sha256(src.read_bytes()).hexdigest()
    out = tmp_path / "logs" / run
    sc = Scenario.from_dict(json.loads((out / "scenario.json").read_text()))
    assert sc.controller == law and (sc.params == {"k_cp": 0.1} if params else sc.params == {})
    ref = simulate(sc)
    tr = np.load(out / "trajectory.npz")
    assert np.array_equal(tr["P_s"], ref.P_s) and np.max(np.abs(tr["delta"] - ref.delta)) < 1e-9
    assert np.any(tr["P_s"] != 0)
    log = read_log(out / "run.mcap")
    assert json.loads(log.metadata["dess.controller"]["json"])["spec"] == law
    v = dess("replay", out / "run.mcap", "--verify", "--json", cwd=tmp_path)
    assert v.returncode == 0, v.stderr
    d = json.loads(v.stdout)
    assert d["ok"] and d["checked"] == 300 and d["controller_plugin"]["source_changed"] is False


def test_verify_names_the_agent_and_step_of_a_non_deterministic_law(tmp_path):
    r = dess("run", "--tf", "1", "--controller", "badlaws:Shared", "--run", "shared", "--quiet",
             "--no-fig", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    v = dess("replay", tmp_path / "logs" / "shared" / "run.mcap", "--verify", "--json", cwd=tmp_path)
    assert v.returncode == 1
    d = json.loads(v.stdout)
    # agent 1 replays first, as its process ran; agent 2 then sees a counter already at 30
    assert d["per_agent"]["1"]["mismatches"] == 0
    assert (d["first_mismatch"]["agent"], d["first_mismatch"]["step"]) == (2, 0)
    assert "agent 2, step 0" in v.stderr


def test_a_plugin_that_fails_to_import_stops_the_run_before_anything(tmp_path):
    r = dess("run", "--tf", "1", "--controller", "broken_import:Law", "--run", "bad1", cwd=tmp_path)
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [
        "dess: error: controller 'broken_import:Law': importing broken_import failed: ImportError: "
        "this plug-in needs a library that is not installed"]
    assert not (tmp_path / "logs").exists()
    a = dess("agent", "--id", "1", "--run", "bad2", "--connect", "tcp/127.0.0.1:9", "--controller",
             "mylaws:PConsensus", "--param", "k_q=1", cwd=tmp_path)
    assert a.returncode == 2 and a.stderr.count("\n") == 1 and "takes no parameter 'k_q'" in a.stderr


def test_controller_faults_reach_the_plant_on_the_wire(tmp_path):
    """A law that raises every third step: each agent's setpoints carry its fault count, so the plant's
    summary has it for agents on any host or in any language (the launcher's ``controller_faults`` comes
    from the local agents' statistics files, and agrees)."""
    from dess.log.reader import decoded
    r = dess("run", "--tf", "0.3", "--controller", "badlaws:Raises", "--fault-bus", "none", "--trip", "none",
             "--run", "flt1", "--json", "--quiet", "--no-fig", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert s["complete"]
    assert s["agent_controller_faults"] == {str(i): 3 for i in range(1, 11)}
    assert {i: f["count"] for i, f in s["controller_faults"].items()} == s["agent_controller_faults"]
    log = read_log(tmp_path / "logs" / "flt1" / "run.mcap")
    last = {m["i"]: m["faults"] for _, kind, m in decoded(log) if kind == "setpoint"}
    assert last == {i: 3 for i in range(1, 11)}
