"""docs/protocol.md "Running your agent" as written: its two command lines (dess run with an external
agent 3, the minimal agent with the credentials the run writes) complete a run; and a plant that gives
up waiting for the external agent is the error `dess run` prints (not an agent that left after it)."""
import json
import os
import shlex
import shutil
import subprocess
import sys
import time

from helpers import REPO, subprocess_env


def _doc_lines() -> tuple[str, str]:
    text = (REPO / "docs" / "protocol.md").read_text().split("## Running your agent", 1)[1]
    lines = [ln.strip() for ln in text.splitlines() if ln.startswith("      ") and ln.strip()]
    run = next(ln for ln in lines if ln.startswith("dess run "))
    agent = next(ln for ln in lines if ln.startswith("python examples/agents/minimal_agent.py "))
    return run, agent


def test_running_your_agent_verbatim(tmp_path):
    run_line, agent_line = _doc_lines()
    assert run_line == "dess run --run myrun --external-agent 3"
    (tmp_path / "examples" / "agents").mkdir(parents=True)
    shutil.copy(REPO / "examples" / "agents" / "minimal_agent.py", tmp_path / "examples" / "agents")
    run = subprocess.Popen([sys.executable, "-m", "dess.cli", *shlex.split(run_line)[1:]], cwd=tmp_path,
                           env=subprocess_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    access = tmp_path / "logs" / "myrun" / "access" / "agent-3.json5"
    t_end = time.monotonic() + 60
    while not access.exists() and run.poll() is None and time.monotonic() < t_end:
        time.sleep(0.05)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}        # zenoh and msgpack only
    agent = subprocess.Popen([sys.executable, *shlex.split(agent_line)[1:]], cwd=tmp_path, env=env,
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    out, err = run.communicate(timeout=240)
    a_out, a_err = agent.communicate(timeout=30)
    assert run.returncode == 0, err
    assert agent.returncode == 0, a_err
    s = json.loads((tmp_path / "logs" / "myrun" / "summary.json").read_text())
    assert s["complete"] and s["external_agents"] == [3] and s["deadline_misses"] == 0


def test_plant_giving_up_is_the_error_dess_run_prints(tmp_path):
    r = subprocess.run([sys.executable, "-m", "dess.cli", "run", "--run", "noagent", "--external-agent", "3",
                        "--wait-agents", "2", "--tf", "1", "--quiet", "--no-fig"], cwd=tmp_path,
                       env=subprocess_env(), capture_output=True, text=True, timeout=120)
    assert r.returncode == 1
    line = r.stderr.strip().splitlines()[-1]
    assert line.startswith("dess: error: run noagent: plant exited with code 1; last output: dess: error: "
                           "not present after 2 s: agent 3"), line
    assert "plant gone" not in r.stderr
