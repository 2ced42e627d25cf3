"""One run, one scenario (issue 20): agent processes take the scenario from the plant's
``plant/config``; one given a scenario option that differs from the plant's refuses with one
line. Real processes: a plant (the hub) and ten agents started by hand."""
from __future__ import annotations

import json
import subprocess

import numpy as np

from dess.config.scenario import Scenario
from dess.runtime.transport import free_port
from dess.studies.simulate import simulate
from helpers import popen_dess as _dess


def _finish(procs, timeout=120):
    out = []
    for p in procs:
        try:
            out.append(p.communicate(timeout=timeout))
        except subprocess.TimeoutExpired:
            p.kill()
            out.append(p.communicate())
    return out


def test_agents_left_at_their_defaults_run_the_plants_law(tmp_path):
    """The plant runs local PI; the agents are started with no scenario at all (their default
    is coop): they run local, so the trajectory is the in-process local run's, bit for bit."""
    ep = f"tcp/127.0.0.1:{free_port()}"
    scen = ("--controller", "local", "--tf", "1")
    plant = _dess("plant", *scen, "--run", "one1", "--listen", ep, "--insecure", "--out",
                  tmp_path / "out", "--no-fig", "--json", cwd=tmp_path)
    agents = [_dess("agent", "--id", i, "--run", "one1", "--connect", ep, "--quiet",
                    cwd=tmp_path) for i in range(1, 11)]
    (p_out, p_err), *rest = _finish([plant, *agents])
    assert plant.returncode == 0, p_err
    assert all(a.returncode == 0 for a in agents), [e for _o, e in rest]
    s = json.loads(p_out)
    assert s["complete"] and s["scenario"]["controller"] == "local"
    ref = simulate(Scenario(controller="local", tf_s=1.0))
    tr = np.load(tmp_path / "out" / "trajectory.npz")
    assert np.max(np.abs(tr["P_s"] - ref.P_s)) < 1e-12          # the local law ran, not coop
    coop = simulate(Scenario(tf_s=1.0))
    assert np.max(np.abs(tr["P_s"] - coop.P_s)) > 1e-3


def test_agent_given_another_law_refuses_in_one_line(tmp_path):
    ep = f"tcp/127.0.0.1:{free_port()}"
    plant = _dess("plant", "--tf", "1", "--run", "one2", "--listen", ep, "--insecure",
                  "--out", tmp_path / "out", "--no-fig", "--wait-agents", "20", cwd=tmp_path)
    bad = _dess("agent", "--id", "3", "--controller", "local", "--run", "one2", "--connect", ep,
                cwd=tmp_path)
    k_cp = _dess("agent", "--id", "4", "--param", "k_cp=5", "--run", "one2", "--connect", ep,
                 cwd=tmp_path)
    (_o, err), (_o2, err2) = _finish([bad, k_cp], timeout=60)
    plant.kill()
    _finish([plant])
    for p, e, what in ((bad, err, "--controller 'local' given"),
                       (k_cp, err2, "param k_cp")):
        assert p.returncode == 2, e
        lines = [l for l in e.splitlines() if l.strip()]
        assert len(lines) == 1 and lines[0].startswith("dess: error:"), e
        assert what in lines[0] and "the plant of run" in lines[0] and "Traceback" not in e


def test_agents_take_the_plants_pacing(tmp_path):
    """A real-time plant started by hand, its agents without ``--realtime``: they act as
    real-time agents (their statistics and exit line say so; before, they waited for their
    neighbours as in lockstep). ``--realtime`` given for a lockstep plant: one line, exit 2."""
    ep = f"tcp/127.0.0.1:{free_port()}"
    plant = _dess("plant", "--tf", "1", "--realtime", "--run", "pace1", "--listen", ep,
                  "--insecure", "--out", tmp_path / "out", "--no-fig", "--json", "--wait-agents", "90",
                  cwd=tmp_path)          # (eleven processes starting at once on a loaded host)
    agents = [_dess("agent", "--id", i, "--run", "pace1", "--connect", ep, "--stats-out",
                    tmp_path / f"a{i}.json", cwd=tmp_path) for i in range(1, 11)]
    (p_out, p_err), *rest = _finish([plant, *agents], timeout=180)
    assert plant.returncode == 0, p_err + "\n".join(e for _o, e in rest)
    assert all(a.returncode == 0 for a in agents), [e for _o, e in rest]
    assert json.loads(p_out)["mode"] == "realtime"
    for i in range(1, 11):
        assert json.loads((tmp_path / f"a{i}.json").read_text())["mode"] == "realtime"
    assert all("real-time steps" in e for _o, e in rest), [e for _o, e in rest]
    ep = f"tcp/127.0.0.1:{free_port()}"
    plant = _dess("plant", "--tf", "1", "--run", "pace2", "--listen", ep, "--insecure",
                  "--out", tmp_path / "out2", "--no-fig", "--wait-agents", "20", cwd=tmp_path)
    bad = _dess("agent", "--id", "3", "--realtime", "--run", "pace2", "--connect", ep,
                cwd=tmp_path)
    ((_o, err),) = _finish([bad], timeout=60)
    plant.kill()
    _finish([plant])
    lines = [l for l in err.splitlines() if l.strip()]
    assert bad.returncode == 2 and len(lines) == 1 and lines[0].startswith("dess: error:"), err
    assert "--realtime given" in lines[0] and "runs lockstep" in lines[0], err
