"""A burst of hostile messages from a separate Zenoh session at a live ``dess run`` (plant,
agents, recorder): mutated messages of every kind that the decoder rejects, crafted keys
('²' ids), and the messages of the issue (a '²' key in a setpoint's used map, a bare
{"done": true}, a done status in mid-run, a measurement at step 2^31-1, a 70-KB setpoint).
The run finishes, its trajectory equals ``dess simulate``, ``replay --verify`` and ``report``
pass on its log, and every process counted the rejections."""
from __future__ import annotations

import json
import random
import subprocess
import sys
import time

import numpy as np
import pytest

import fuzz
from dess.config.scenario import Scenario
from dess.runtime import wire
from dess.runtime.transport import free_port, open_session
from dess.studies.simulate import simulate
from helpers import run_dess as _cli, subprocess_env

BURST = 3000


def _attack(tmp_path, run, attack, tf="6"):
    """``dess run`` in lockstep; once it steps, ``attack(session, running)`` from a separate
    session; (summary, run directory) after it finished, with the checks every attack shares:
    the run completes, equals ``dess simulate``, ``replay --verify`` and ``report`` pass on its
    log, and the recorder lost none of the plant's messages."""
    import zenoh
    port = free_port()
    hub = f"tcp/127.0.0.1:{port}"
    L = subprocess.Popen([sys.executable, "-m", "dess.cli", "run", "--tf", tf, "--run", run,
                          "--port", str(port), "--json", "--no-fig", "--quiet",
                          "--insecure"],   # what the decoder faces when access control lets a peer in
                         cwd=tmp_path,
                         env=subprocess_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True)
    s = None
    for _ in range(300):                   # the hub is the run's plant: wait until it listens
        try:
            s = open_session("client", [hub], [], timeout_s=0.5)
            break
        except Exception:
            if L.poll() is not None:
                break
            time.sleep(0.1)
    if s is None:
        L.kill()
        pytest.fail(f"hub {hub} not reachable: {L.communicate()[1]}")
    try:
        status = s.declare_subscriber(wire.status_key(run), zenoh.handlers.FifoChannel(1024))
        t_end = time.monotonic() + 60
        while status.try_recv() is None and L.poll() is None and time.monotonic() < t_end:
            time.sleep(0.005)              # the run is stepping: now the attack
        attack(s, lambda: L.poll() is None)
    finally:
        s.close()
    stdout, stderr = L.communicate(timeout=120)
    assert L.returncode == 0, stderr
    summ = json.loads(stdout)
    n = summ["n_steps"]
    assert summ["complete"] and summ["steps"] == n and summ["deadline_misses"] == 0
    assert summ["recorder_lost"]["total"] == 0 and summ["recorder_exit_code"] == 0
    assert summ["recorder_unread"] == 0
    assert summ["messages_by_kind"]["meas"] >= 10 * n and summ["messages_by_kind"]["status"] >= n
    out = tmp_path / "logs" / run
    sc = Scenario.from_dict(json.loads((out / "scenario.json").read_text()))
    tr = np.load(out / "trajectory.npz")
    assert np.max(np.abs(tr["delta"] - simulate(sc).delta)) < 1e-9
    v = _cli("replay", out / "run.mcap", "--verify", "--json", cwd=tmp_path)
    assert v.returncode == 0, v.stdout + v.stderr
    ver = json.loads(v.stdout)
    assert ver["ok"] and ver["mismatches"] == 0 and ver["checked"] == n * 10
    r = _cli("report", out / "run.mcap", "--json", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout)
    assert rep["source"]["done"] and rep["source"]["meas_missing"] == 0
    return summ, rep


def test_hostile_burst_at_a_live_run(tmp_path):
    run = "fz1"
    burst = fuzz.hostile_burst(run, random.Random(7), BURST)
    sent = []

    def attack(s, running):
        import zenoh
        pubs = {}
        for key, payload in burst:
            if not running():
                break
            # BLOCK: every message of the burst leaves this session (with the default DROP,
            # a loaded host's Zenoh drops what follows the 70-KB setpoint in this session's own
            # queue, and the receivers never see the crafted keys the checks below count)
            pub = pubs.get(key) or pubs.setdefault(key, s.declare_publisher(
                key, congestion_control=zenoh.CongestionControl.BLOCK))
            pub.put(payload)
            sent.append(key)

    summ, rep = _attack(tmp_path, run, attack)
    assert len(sent) >= BURST // 2
    assert summ["rejections"]["total"] > 0                            # the plant
    assert summ["rejections"]["by_sender"].get("unknown", 0) > 0      # agent/² keys
    assert summ["rejections"]["by_reason"].get("size", 0) > 0         # the 70-KB setpoint
    # every agent that receives what the burst hits (generator 3's and 4's measurements, the
    # link changes for agent 3) counted rejections; the others never saw any of it
    from topology.graph import load_graph
    g = load_graph("paper")
    hit = {i for i in g.ids if {3, 4} & {i, *g.neighbours(i)}} | {3}
    assert all(summ["agent_rejections"][str(i)]["total"] > 0 for i in hit), summ[
        "agent_rejections"]
    assert summ["agent_rejections"]["3"]["by_reason"].get("ahead", 0) >= 1   # k = 2^31-1
    assert summ["recorder_rejections"]["total"] > 0
    assert rep["source"]["rejected"]["total"] > 0
    assert sum(summ["recorder_not_written_by_kind"].values()) == summ["recorder_not_written"]


def test_flood_the_recorder_keeps_every_real_message(tmp_path):
    """A flood of rejected messages on a key only the recorder hears, for the whole run: the
    recorder keeps every message of the plant and the agents and counts what it rejected."""
    run = "fl1"
    junk = b"\x81\xa1v\x02" + b"\x00" * 200
    n = [0]

    def attack(s, running):
        import zenoh
        pub = s.declare_publisher(wire.used_key(run, 3))
        done = s.declare_subscriber(wire.status_key(run), zenoh.handlers.FifoChannel(4096))
        while running():                   # until the plant's last status
            for _ in range(500):
                pub.put(junk)
            n[0] += 500
            smp = done.try_recv()
            while smp is not None:
                if wire.decode("status", smp.payload)["done"]:
                    return
                smp = done.try_recv()

    summ, _rep = _attack(tmp_path, run, attack, tf="4")
    assert n[0] > 10_000
    rec = summ["recorder_rejections"]
    assert rec["by_reason"].get("msgpack", 0) > 0 and rec["by_sender"]["agent/3"] > 0
