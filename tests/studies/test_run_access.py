"""Attacks on a real ``dess run`` from a separate Zenoh session: without credentials (refused),
with a wrong password (refused), and with another agent's credentials (agent 4's: its forged
setpoints for agent 3, forged ``done`` statuses, forged link changes and a forged liveliness
token for agent 3 are dropped by the hub's access control; it cannot read what agent 4 may not
read). The run finishes, its trajectory equals ``dess simulate``, ``replay --verify`` passes,
nothing forged is in the log, and the hub counted (by default) what its ACL dropped, per
identity, and the sessions it refused - in the summary and in the log's end record."""
from __future__ import annotations

import json
import os
import stat
import subprocess
import sys
import time

import msgpack
import numpy as np
import pytest

from dess.config.errors import UsageError
from dess.config.scenario import Scenario
from dess.log.reader import decoded, read_log
from dess.runtime import wire
from dess.runtime.transport import close_session, open_session
from dess.studies.simulate import simulate
from helpers import subprocess_env

sys.path.insert(0, os.path.dirname(__file__))
from test_run import Launch, dess  # noqa: E402

FORGED_P = 0.0123456789          # no real setpoint has this value


def _forged(run):
    sp = wire.encode("setpoint", {"run": run, "k": 0, "t": 0.0, "i": 3, "P_s": FORGED_P,
                                  "saturated": False, "used": {"3": 0}})
    done = wire.encode("status", {"run": run, "k": 1, "t": 1 / 30, "misses": 0, "clips": 0,
                                  "done": True, "events": [], "dead": []})
    bare = msgpack.packb({"done": True})
    links = wire.encode("links", {"run": run, "k": 0, "t": 0.0, "origin": "plant",
                                  "id": "forged", "changes": [{"link": "all", "drop": 1.0}]})
    return sp, done, bare, links


def test_attacks_on_a_real_run(tmp_path):
    import zenoh
    run = "atk1"
    # agent 10 is started by this test (with its own access file) once the attacker is in:
    # the plant waits for it, so the attacks cannot miss the run however fast lockstep goes
    L = Launch(tmp_path, "--tf", "4", "--run", run, "--json", "--no-fig", "--external-agent", "10",
               "--count-acl-drops")
    hub, _plant, _rec, _agents = L.pids()
    acc = tmp_path / "logs" / run / "access"
    roles = {"plant", "recorder", "links", *(f"agent-{i}" for i in range(1, 11))}
    assert roles <= {p.stem for p in acc.glob("*.json5")}
    for p in acc.iterdir():
        assert stat.S_IMODE(p.stat().st_mode) == 0o600, p
    assert stat.S_IMODE(acc.stat().st_mode) == 0o700

    # no credentials, a wrong password: the hub refuses the session
    with pytest.raises(UsageError, match="cannot reach"):
        open_session("client", [hub], [], timeout_s=1.0)
    wrong = json.loads((acc / "agent-3.json5").read_text())
    wrong["transport"]["auth"]["usrpwd"]["password"] = "guess"
    with pytest.raises(zenoh.ZError):
        zenoh.open(zenoh.Config.from_json5(json.dumps(
            {**wrong, "connect": {**wrong["connect"], "timeout_ms": 1000}})))

    # agent 4's credentials: the session opens, only agent 4's rights
    s = zenoh.open(zenoh.Config.from_file(str(acc / "agent-4.json5")))
    from topology.graph import load_graph
    may_read = {wire.meas_key(run, j) for j in [4, *load_graph("paper").neighbours(4)]}
    may_read.add(wire.links_key(run))
    seen = {"own": 0, "status": 0, "meas3": 0, "keys": set()}

    def count(what):
        def cb(smp):
            seen[what] += 1
        return cb
    remote = {"allowed_origin": zenoh.Locality.REMOTE}     # not its own puts
    subs = [s.declare_subscriber(wire.meas_key(run, 4), count("own"), **remote),
            s.declare_subscriber(wire.status_key(run), count("status"), **remote),
            s.declare_subscriber(wire.all_keys(run),
                                 lambda smp: seen["keys"].add(str(smp.key_expr)), **remote)]
    if 3 not in load_graph("paper").neighbours(4):      # not a neighbour: may not read it
        subs.append(s.declare_subscriber(wire.meas_key(run, 3), count("meas3"), **remote))
    tokens = [s.liveliness().declare_token(wire.alive_key(run, "agent/3")),
              s.liveliness().declare_token(wire.alive_key(run, "plant"))]
    sp, done, bare, links = _forged(run)
    sent = 0
    out_dir = tmp_path / "logs" / run
    agent10 = subprocess.Popen([sys.executable, "-m", "dess.cli", "agent", "--id", "10",
                                str(out_dir / "scenario.json"), "--run", run, "--access",
                                str(acc / "agent-10.json5"), "--stats-out",
                                str(out_dir / "agent10.links.json"), "--quiet"],
                               cwd=tmp_path, env=subprocess_env(), stdout=subprocess.DEVNULL,
                               stderr=subprocess.PIPE, text=True)
    try:
        while L.proc.poll() is None:
            s.put(wire.setpoint_key(run, 3), sp)
            s.put(wire.status_key(run), done)
            s.put(wire.status_key(run), bare)
            s.put(wire.links_key(run), links)
            sent += 4
            time.sleep(0.002)
    finally:
        for t in tokens:
            t.undeclare()
        close_session(s)
    rc = L.finish()
    assert rc == 0, "\n".join(L.lines)
    assert agent10.wait(timeout=30) == 0, agent10.stderr.read()
    summary = json.loads(L.stdout)
    assert sent > 100
    assert summary["complete"] and summary["deadline_misses"] == 0
    assert summary["security"]["auth"] and summary["security"]["acl"]
    assert summary["insecure"] is False
    assert summary["link_changes"] in ([], None, 0)
    # the hub counted its ACL drops (--count-acl-drops): all agent 4's, its two tokens, its
    # three forbidden subscribers, and the puts it made while the plant ran (it went on
    # putting until the launcher exited, after the plant's summary)
    drops = summary["acl_drops"]
    assert drops["detail"] == "identities"
    assert drops["by_identity"] == {"agent-4": drops["total"]}
    assert drops["by_action"]["liveliness_token ingress"] == 2
    assert drops["by_action"]["declare_subscriber ingress"] == 3
    assert sent // 4 <= drops["by_action"]["put ingress"] <= sent
    # counted by default (issue 20): the two sessions the hub refused, by reason
    assert drops["refused_sessions"] == 2, drops
    assert set(drops["refused_by_reason"]) == {"Recv InitSyn. Expected extension.",
                                               "Recv OpenSyn. Invalid password."}
    assert seen["own"] > 0                   # the session worked: its own measurements came
    assert seen["status"] == seen["meas3"] == 0      # nothing it may not read ...
    assert seen["keys"] <= may_read, seen["keys"] - may_read

    out = tmp_path / "logs" / run
    sc = Scenario.from_dict(json.loads((out / "scenario.json").read_text()))
    ref = simulate(sc)
    tr = np.load(out / "trajectory.npz")
    assert np.max(np.abs(tr["delta"] - ref.delta)) < 1e-9
    assert np.array_equal(tr["P_s"], ref.P_s)

    log = read_log(out / "run.mcap")
    assert log.complete and len(log.messages) == summary["messages"]
    # the log says it was attacked: what the hub had refused by the plant's final status
    acc = json.loads(log.metadata["dess.recording.end"]["access"])
    assert acc["refused_sessions"] == 2 and 0 < acc["total"] <= drops["total"]
    assert set(acc["by_identity"]) == {"agent-4"}
    msgs = list(decoded(log, run=run, on_error="none"))
    assert all(m is not None for _t, _k, m in msgs)         # nothing but well-formed messages
    kinds = [k for _t, k, _m in msgs]
    assert kinds.count("links") == 0                        # no forged link change
    assert sum(1 for _t, k, m in msgs if k == "status" and m["done"]) == 1   # the real one
    sp3 = [m for _t, k, m in msgs if k == "setpoint" and m["i"] == 3]
    assert len(sp3) == summary["steps"] and all(m["P_s"] != FORGED_P for m in sp3)
    r = dess("replay", "--verify", out / "run.mcap", cwd=tmp_path, timeout=60)
    assert r.returncode == 0 and "verify OK" in r.stdout, r.stdout + r.stderr


def test_insecure_run_says_so(tmp_path):
    r = dess("run", "--tf", "1", "--run", "ins1", "--insecure", "--no-fig", cwd=tmp_path,
             timeout=90)
    assert r.returncode == 0, r.stderr
    assert "INSECURE" in r.stdout
    s = json.loads((tmp_path / "logs/ins1/summary.json").read_text())
    assert s["insecure"] is True and s["security"]["insecure"] is True
    assert not (tmp_path / "logs/ins1/access").exists()


def test_dead_agent_hidden_by_a_forged_token(tmp_path):
    """Agent 3 is SIGKILLed mid-run while another session holds a forged ``alive/agent/3``
    token: without credentials that session is refused; with agent 4's credentials its token
    is dropped by the hub's ACL. The plant sees agent 3 die at once, counts its misses and puts
    it in failsafe; the run finishes and ``replay --verify`` passes."""
    import signal
    import zenoh
    run = "atk2"
    L = Launch(tmp_path, "--tf", "3", "--realtime", "--run", run, "--json", "--no-fig",
               "--external-agent", "3")
    hub, _plant, _rec, _agents = L.pids()
    acc = tmp_path / "logs" / run / "access"
    out = tmp_path / "logs" / run
    with pytest.raises(UsageError, match="cannot reach"):     # no credentials: no token at all
        open_session("client", [hub], [], timeout_s=1.0)
    forger = zenoh.open(zenoh.Config.from_file(str(acc / "agent-4.json5")))
    forged = forger.liveliness().declare_token(wire.alive_key(run, "agent/3"))
    watch = zenoh.open(zenoh.Config.from_file(str(acc / "launcher.json5")))
    status = watch.declare_subscriber(wire.status_key(run), zenoh.handlers.FifoChannel(4096))
    agent3 = subprocess.Popen([sys.executable, "-m", "dess.cli", "agent", "--id", "3",
                               str(out / "scenario.json"), "--run", run, "--realtime",
                               "--access", str(acc / "agent-3.json5"), "--quiet"],
                              cwd=tmp_path, env=subprocess_env(), stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)
    try:
        k = -1
        t_end = time.monotonic() + 60
        while k < 20 and L.proc.poll() is None and time.monotonic() < t_end:
            smp = status.try_recv()
            if smp is None:
                time.sleep(0.005)
                continue
            k = wire.decode("status", smp.payload.to_bytes(), run=run)["k"]
        assert k >= 20, "\n".join(L.lines)
        agent3.send_signal(signal.SIGKILL)                  # dead, the forged token still up
        agent3.wait(timeout=10)
        rc = L.finish()
    finally:
        if agent3.poll() is None:
            agent3.kill()
        forged.undeclare()
        close_session(forger)
        close_session(watch)
    assert rc == 0, "\n".join(L.lines)
    s = json.loads(L.stdout)
    n = s["n_steps"]
    assert s["complete"] and s["steps"] == n
    died = [e for e in s["presence_events"] if e["event"] == "died"]
    assert [e["i"] for e in died] == [3], s["presence_events"]
    k_died = died[0]["k"]
    assert 20 <= k_died < n
    # agent 3 in failsafe at the end; another agent may be too on a loaded host (measured: a
    # real-time plant ~20 ms late per tick, 776 of 900 setpoints missed, agents 5, 7, 10 in
    # failsafe after the last steps' misses: the gate's rule, not a fault)
    assert s["dead_at_end"] == [3] and 3 in s["failsafe_at_end"], s["failsafe_at_end"]
    # a miss of agent 3 in every step from its death on (other agents' misses, if any, are
    # the real-time loop on a loaded host)
    assert s["misses_by_agent"]["3"] >= n - k_died - 1   # (it may have answered step k_died)
    log = read_log(out / "run.mcap")
    msgs = list(decoded(log, run=run, on_error="none"))
    sp3 = [m["k"] for _t, kind, m in msgs if kind == "setpoint" and m["i"] == 3]
    assert sp3 and max(sp3) <= k_died
    r = dess("replay", "--verify", out / "run.mcap", cwd=tmp_path, timeout=60)
    assert r.returncode == 0 and "verify OK" in r.stdout, r.stdout + r.stderr


def test_run_over_tls(tmp_path):
    """``dess run --tls``: the hub on tls/, every process a mutual-TLS client with its own
    certificate; the run equals ``dess simulate`` (the refusals: tests/runtime/
    test_access_tls.py); --tls with --insecure is bad input."""
    r = dess("run", "--tf", "1", "--run", "tls1", "--tls", "--json", "--no-fig", "--quiet",
             cwd=tmp_path, timeout=90)
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert s["complete"] and s["deadline_misses"] == 0
    assert s["security"]["tls"] and s["security"]["mtls"] and s["security"]["acl"]
    out = tmp_path / "logs" / "tls1"
    assert (out / "access" / "tls" / "ca.pem").is_file()
    sc = Scenario.from_dict(json.loads((out / "scenario.json").read_text()))
    assert np.array_equal(np.load(out / "trajectory.npz")["P_s"], simulate(sc).P_s)
    r = dess("run", "--tf", "1", "--tls", "--insecure", cwd=tmp_path, timeout=30)
    assert r.returncode == 2 and "--tls" in r.stderr and "Traceback" not in r.stderr
