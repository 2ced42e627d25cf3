"""N != 10: ``dess run`` on Kundur's two-area system (4 machines, the CSV case in tests/data/kundur)
starts one agent per generator, reproduces ``dess simulate`` bit for bit, and the log tools
(replay --verify, report, export) read its log; agents and graphs the case lacks: one line, exit 2."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dess.config.scenario import Scenario
from dess.log.reader import decoded, read_log
from dess.runtime import wire
from dess.studies.simulate import simulate
from helpers import run_dess as dess, subprocess_env

KUNDUR = str(Path(__file__).resolve().parents[1] / "data" / "kundur")
ARGS = ["--case", KUNDUR, "--fault-bus", "8", "--trip", "none", "--tf", "2"]   # 60 steps


@pytest.fixture(scope="module")
def kundur_run(tmp_path_factory):
    cwd = tmp_path_factory.mktemp("kundur")
    r = dess("run", *ARGS, "--json", "--run", "k4", "--no-fig", cwd=cwd)
    assert r.returncode == 0, r.stderr
    return cwd, json.loads(r.stdout)


def test_one_agent_per_generator_and_lockstep_equals_in_process(kundur_run):
    cwd, s = kundur_run
    assert sorted(map(int, s["agents"])) == [1, 2, 3, 4] and len(set(s["agents"].values())) == 4
    assert s["steps"] == 60 and s["complete"] and s["deadline_misses"] == 0
    assert s["rejected_messages"] == 0
    out = cwd / "logs" / "k4"
    sc = Scenario.from_dict(json.loads((out / "scenario.json").read_text()))
    assert sc.case == KUNDUR and sc.trip == []
    ref = simulate(sc)
    tr = np.load(out / "trajectory.npz")
    assert tr["delta"].shape == ref.delta.shape and ref.delta.shape[1] == 4
    assert np.array_equal(tr["delta"], ref.delta)            # bit for bit
    assert np.array_equal(tr["P_s"], ref.P_s)
    assert np.abs(ref.P_s).max() > 0                          # the controllers did act
    # the agents were handed the derived graph as a file
    from topology.for_case import graph_for
    from topology.graph import load_graph
    g = load_graph(str(out / "graph.toml"))
    assert g.links == graph_for(sc).links and g.ids == (1, 2, 3, 4)
    assert s["graph"] == {"name": "paper", "agents": 4, "links": len(g.links),
                          "origin": "derived from the Kron reduction of case kundur"}


def test_log_of_four_agents_and_the_graph_in_the_config(kundur_run):
    cwd, s = kundur_run
    run, n = "k4", 60
    log = read_log([cwd / f for f in s["mcap"]])       # the run's segment files
    expected = ({wire.meas_key(run, i) for i in range(1, 5)}
                | {wire.setpoint_key(run, i) for i in range(1, 5)} | {wire.status_key(run)})
    assert set(log.topics()) == expected | {wire.config_key(run), wire.event_key(run)}
    assert s["messages"] == 9 * n + 1 + 2          # the config; the fault and its clearing as they happen
    config = [m for _t, kind, m in decoded(log, run=run, on_error="raise") if kind == "config"]
    assert len(config) == 1
    from topology.for_case import graph_for
    g = graph_for(Scenario(case=KUNDUR))
    assert config[0]["graph"] == {"name": "paper", "agents": 4,
                                  "links": [[j, i] for j, i in sorted(g.links)]}
    st = [m for _t, kind, m in decoded(log, run=run) if kind == "status"]
    assert all(len(m["delta"]) == 4 for m in st)


def test_replay_report_export_read_the_log(kundur_run, tmp_path):
    cwd, s = kundur_run
    mcap = cwd / "logs" / "k4"                 # the run folder: the log tools read its segments
    r = dess("replay", mcap, "--verify", cwd=cwd)
    assert r.returncode == 0, r.stderr
    assert "240 of 240 setpoints of 4 agents reproduced bit for bit" in r.stdout + r.stderr
    r = dess("report", mcap, "--json", cwd=cwd)
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout)
    assert rep["stable"] == s["stable"]
    r = dess("export", mcap, "--out", tmp_path / "exp", cwd=cwd)
    assert r.returncode == 0, r.stderr
    assert len(list((tmp_path / "exp").rglob("*.csv"))) == 9 + 1 + 1     # a CSV per topic (the plant/event one too)


def _one_line(r, contains):
    lines = [l for l in r.stderr.splitlines() if l.strip()]
    assert r.returncode == 2 and len(lines) == 1 and contains in lines[0], (r.returncode, r.stderr)


def test_agents_and_graphs_the_case_lacks(tmp_path):
    g = tmp_path / "g.toml"
    g.write_text("edges = [[1, 2], [4, 5]]\n")
    r = dess("run", *ARGS, "--topology", g, cwd=tmp_path)
    _one_line(r, "g.toml: agent 5 is not in the case (agents are 1..4)")
    assert not (tmp_path / "logs").exists() or not any((tmp_path / "logs").iterdir())
    r = dess("run", *ARGS, "--external-agent", "5", cwd=tmp_path)
    _one_line(r, "--external-agent 5: not an agent of the case (agents 1..4)")
    r = dess("agent", "--id", "5", "--case", KUNDUR, "--run", "x", "--connect",
             "tcp/127.0.0.1:9", cwd=tmp_path)
    _one_line(r, "agent 5 is not in the case")
    r = dess("agent", "--id", "11", "--run", "x", "--connect", "tcp/127.0.0.1:9", cwd=tmp_path)
    _one_line(r, "agent 11 is not in the case: graph 'paper' has agents 1..10")


def test_external_agent_takes_its_neighbours_from_the_config(tmp_path):
    """The minimal agent (docs/protocol.md only) without --neighbours: it reads the graph from
    the plant's config message; the Kundur run with it as agent 2 equals dess simulate."""
    import os
    import time
    from dess.runtime.transport import free_port
    repo = Path(__file__).resolve().parents[2]
    run = subprocess.Popen([sys.executable, "-m", "dess.cli", "run", *ARGS, "--run", "ext4",
                            "--port", str(free_port()), "--external-agent", "2", "--json",
                            "--no-fig", "--quiet"], cwd=tmp_path, env=subprocess_env(),
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    access = tmp_path / "logs" / "ext4" / "access" / "agent-2.json5"
    t_end = time.monotonic() + 60
    while not access.exists() and run.poll() is None and time.monotonic() < t_end:
        time.sleep(0.05)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    agent = subprocess.Popen([sys.executable, str(repo / "examples" / "agents" / "minimal_agent.py"),
                              "--id", "2", "--run", "ext4", "--zenoh-config", str(access),
                              "--wait", "60"], cwd=tmp_path, env=env, stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
    out, err = run.communicate(timeout=120)
    _a_out, a_err = agent.communicate(timeout=30)
    assert run.returncode == 0, err
    assert agent.returncode == 0, a_err
    s = json.loads(out)
    assert s["complete"] and s["external_agents"] == [2] and s["rejected_messages"] == 0
    logs = tmp_path / "logs" / "ext4"
    sc = Scenario.from_dict(json.loads((logs / "scenario.json").read_text()))
    ref = simulate(sc)
    tr = np.load(logs / "trajectory.npz")
    assert np.array_equal(tr["P_s"], ref.P_s) and np.array_equal(tr["delta"], ref.delta)
    from topology.for_case import graph_for
    nb = graph_for(sc).neighbours(2)
    log = read_log(logs / "run.mcap")
    sp2 = [m for t, kind, m in decoded(log, run="ext4") if t == wire.setpoint_key("ext4", 2)]
    assert len(sp2) == 60
    assert all(set(m["used"]) == {str(j) for j in nb} | {"2"} for m in sp2)
