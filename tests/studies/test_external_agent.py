"""Agents written against docs/protocol.md only (examples/agents/minimal_agent.py: zenoh and
msgpack, nothing of dess): one of the ten agents of a real ``dess run`` (``--external-agent``),
bit for bit the in-process run, every message valid under schemas/; and ``dess agent-check``
against it (conforms) and against a deliberately broken agent (the report names the fault)."""
from __future__ import annotations

import ast
import json
import os
import subprocess
import sys
import time

import jsonschema
import msgpack
import numpy as np
import pytest

from dess.config.scenario import Scenario
from dess.log.reader import read_log
from dess.runtime import wire
from dess.runtime.transport import free_port
from dess.studies.simulate import simulate
from helpers import REPO, subprocess_env

MINIMAL = REPO / "examples" / "agents" / "minimal_agent.py"
BROKEN = REPO / "tests" / "data" / "broken_agent.py"


def _outside_env() -> dict:
    """An environment without this checkout on PYTHONPATH: the scripts need only zenoh and
    msgpack."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["PYTHONUNBUFFERED"] = "1"
    return env


def _agent(script, cwd, *args):
    return subprocess.Popen([sys.executable, str(script), *map(str, args)], cwd=cwd,
                            env=_outside_env(), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def _dess(cwd, *args, timeout=90):
    return subprocess.Popen([sys.executable, "-m", "dess.cli", *map(str, args)], cwd=cwd,
                            env=subprocess_env(), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def test_the_example_agents_import_nothing_of_dess():
    for script in (MINIMAL, BROKEN):
        tops = set()
        for node in ast.walk(ast.parse(script.read_text())):
            if isinstance(node, ast.Import):
                tops |= {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom):
                tops.add((node.module or "").split(".")[0])
        third = {m for m in tops if m not in sys.stdlib_module_names and m != "__future__"}
        assert third == {"zenoh", "msgpack"}, (script, third)


def test_external_agent_in_a_real_run_equals_in_process(tmp_path):
    port = free_port()
    run = _dess(tmp_path, "run", "--tf", "3", "--run", "ext1", "--port", port,
                "--external-agent", "3", "--json", "--no-fig", "--quiet")
    # the run gives agent 3 an identity of its own: the access file it writes for it
    access = tmp_path / "logs" / "ext1" / "access" / "agent-3.json5"
    t_end = time.monotonic() + 60
    while not access.exists() and run.poll() is None and time.monotonic() < t_end:
        time.sleep(0.05)
    agent = _agent(MINIMAL, tmp_path, "--id", 3, "--neighbours", "2,10", "--run", "ext1",
                   "--zenoh-config", access, "--wait", 60)
    out, err = run.communicate(timeout=120)
    a_out, a_err = agent.communicate(timeout=30)
    assert run.returncode == 0, err
    assert agent.returncode == 0, a_err
    s = json.loads(out)
    assert s["complete"] and s["steps"] == 90 and s["deadline_misses"] == 0
    assert s["external_agents"] == [3] and "3" not in s["agents"] and len(s["agents"]) == 9
    assert s["rejected_messages"] == 0
    logs = tmp_path / "logs" / "ext1"
    sc = Scenario.from_dict(json.loads((logs / "scenario.json").read_text()))
    ref = simulate(sc)
    tr = np.load(logs / "trajectory.npz")
    assert np.array_equal(tr["P_s"], ref.P_s)                # bit for bit
    assert np.array_equal(tr["delta"], ref.delta)
    assert np.abs(ref.P_s[:, 2]).max() > 0                   # agent 3 did act
    # every message of the run, the external agent's setpoints too, valid under schemas/
    validators = {kind: jsonschema.Draft202012Validator(json.loads(
        (REPO / "schemas" / f"{kind}.schema.json").read_text())) for kind in wire.KINDS}
    log = read_log(logs / "run.mcap")
    by_kind = {}
    for topic, _log_ns, _pub_ns, payload in log.messages:
        kind = wire.kind_of(topic)
        validators[kind].validate(msgpack.unpackb(payload, raw=False))
        by_kind[kind] = by_kind.get(kind, 0) + 1
    assert by_kind == {"meas": 900, "setpoint": 900, "status": 90, "config": 1, "event": 3}   # fault, clear, open
    sp3 = [msgpack.unpackb(p) for t, _a, _b, p in log.messages if t == wire.setpoint_key("ext1", 3)]
    assert [m["k"] for m in sp3] == list(range(90))
    assert all(m["used"] == {"2": m["k"], "10": m["k"], "3": m["k"]} for m in sp3)


def test_external_agent_follows_a_timeline(tmp_path):
    """Issue 22 on the wire alone: the example agent (docs/protocol.md only) hears its generator
    trip (meas.out: it stops sending) and a set of limit_frac (meas.set); the run still equals
    simulate bit for bit."""
    port = free_port()
    run = _dess(tmp_path, "run", "--tf", "2", "--run", "ext2", "--port", port, "--external-agent", "3",
                "--json", "--no-fig", "--quiet", "--event", "fault t_s=0.5 bus=17", "--event", "clear t_s=0.6 bus=17",
                "--event", "open t_s=0.6 branch=16-17", "--event", "set t_s=0.8 field=limit_frac value=0.05",
                "--event", "gen_trip t_s=1.2 gen=3")
    access = tmp_path / "logs" / "ext2" / "access" / "agent-3.json5"
    t_end = time.monotonic() + 60
    while not access.exists() and run.poll() is None and time.monotonic() < t_end:
        time.sleep(0.05)
    agent = _agent(MINIMAL, tmp_path, "--id", 3, "--neighbours", "2,10", "--run", "ext2",
                   "--zenoh-config", access, "--wait", 60)
    out, err = run.communicate(timeout=120)
    _a_out, a_err = agent.communicate(timeout=30)
    assert run.returncode == 0, err
    assert agent.returncode == 0, a_err
    s = json.loads(out)
    assert s["complete"] and s["deadline_misses"] == 0 and s["rejected_messages"] == 0
    assert s["clipped"] == 0          # the agent saturated at the new limit itself (meas.set)
    logs = tmp_path / "logs" / "ext2"
    ref = simulate(Scenario.from_dict(json.loads((logs / "scenario.json").read_text())))
    tr = np.load(logs / "trajectory.npz")
    assert np.array_equal(tr["P_s"], ref.P_s) and np.array_equal(tr["delta"], ref.delta)
    log = read_log(logs / "run.mcap")
    sp3 = [msgpack.unpackb(p)["k"] for t, _a, _b, p in log.messages if t == wire.setpoint_key("ext2", 3)]
    assert max(sp3) == 35                                   # tripped at 1.2 s = step 36: silent from there


def _check(tmp_path, script, *agent_args, steps=6, deadline_ms=200):
    port = free_port()
    chk = _dess(tmp_path, "agent-check", "--id", 3, "--listen", f"tcp/127.0.0.1:{port}",
                "--steps", steps, "--deadline-ms", deadline_ms, "--wait", 30)
    agent = _agent(script, tmp_path, "--id", 3, "--run", "check",
                   "--connect", f"tcp/127.0.0.1:{port}", *agent_args)
    out, err = chk.communicate(timeout=90)
    agent.communicate(timeout=30)
    return chk.returncode, out, err


def test_agent_check_minimal_agent_conforms(tmp_path):
    rc, out, err = _check(tmp_path, MINIMAL, "--neighbours", "2,10", steps=30, deadline_ms=1000)
    assert rc == 0, out + err
    assert "agent 3 conforms to the dess protocol" in out
    assert "setpoints on time 30/30" in out
    assert "'coop' controller's on the same inputs at 30/30 steps" in out
    assert "faults" not in out and "the agent left after the plant's token went away" in out


@pytest.mark.parametrize("fault,named,detail", [
    ("type", "malformed", "setpoint.P_s: expected a number, got str"),
    ("no-used", "missing-used", "without the 'used' map"),
    ("step", "wrong-step", "tagged k = 1 while the plant is at step 0"),
    ("key", "wrong-key", "dess/check/agent/3/setpoints"),
    ("late", "late", "after its deadline"),
    ("token", "no-token", "dess/check/alive/agent/3"),
])
def test_agent_check_names_the_fault(tmp_path, fault, named, detail):
    extra = {"late": dict(deadline_ms=100, steps=4)}.get(fault, {})     # it answers in 300 ms
    if fault == "token":                            # nothing to wait for
        port = free_port()
        chk = _dess(tmp_path, "agent-check", "--id", 3, "--listen", f"tcp/127.0.0.1:{port}",
                    "--wait", 1.5)
        agent = _agent(BROKEN, tmp_path, "--id", 3, "--run", "check",
                       "--connect", f"tcp/127.0.0.1:{port}", "--fault", fault)
        out, err = chk.communicate(timeout=60)
        agent.kill()
        agent.communicate(timeout=10)
        rc = chk.returncode
    else:
        rc, out, err = _check(tmp_path, BROKEN, "--fault", fault, **extra)
    assert rc == 1, out + err
    assert f"agent 3 does NOT conform: " in out and named in out.splitlines()[-1]
    line = next(l for l in out.splitlines() if l.strip().startswith(named + " "))
    assert detail in line, out


def test_agent_check_bad_input(tmp_path):
    for args, msg in ((["--id", "11"], "agent 11 is not in the case"),
                      (["--id", "3", "--run", "a b"], "bad run id"),
                      (["--id", "3", "--steps", "0"], "steps")):
        p = _dess(tmp_path, "agent-check", *args)
        out, err = p.communicate(timeout=30)
        assert p.returncode == 2 and msg in err and len(err.strip().splitlines()) == 1, err
