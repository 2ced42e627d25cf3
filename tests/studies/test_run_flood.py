"""One authorised agent flooding (issue 20), in a real ``dess run``: the hub's per-identity rate
and size limits (dess.runtime.access.limits) pass at most RATE_HZ puts/s on an agent's key and
no payload over SIZE_LIMIT, so neither the plant nor the log sees the flood's bulk (before:
every message reached the plant, lockstep ran 2.4x slower, and the log held six 10-MB
payloads)."""
from __future__ import annotations

import json
import subprocess
import sys
import threading
import time

import pytest

from dess.log.reader import read_log
from dess.runtime import access, wire
from helpers import DessProcess, subprocess_env

pytestmark = pytest.mark.xdist_group("faults")


def test_authorised_flood_is_rate_and_size_limited_at_the_hub(tmp_path):
    import zenoh
    run = "fl1"
    L = DessProcess(tmp_path, "run", "--run", run, "--tf", "4", "--no-fig", "--json",
                    "--external-agent", "10")
    L.wait_for(r"plant pid \d+, recorder pid \d+", 60)
    out = tmp_path / "logs" / run
    acc = out / "access"
    s = zenoh.open(zenoh.Config.from_file(str(acc / "agent-4.json5")))   # authorised: agent 4
    block = {"congestion_control": zenoh.CongestionControl.BLOCK}         # all reach the hub
    junk = wire.encode("setpoint", {"run": run, "k": 0, "t": 0.0, "i": 4, "P_s": 0.0,
                                    "saturated": False})
    big = b"\x00" * 10_000_000
    sent = {"small": 0, "big": 0}
    stop = threading.Event()

    def flood():
        while not stop.is_set():
            s.put(wire.setpoint_key(run, 4), junk, **block)
            sent["small"] += 1
            if sent["small"] % 5000 == 0 and sent["big"] < 3:
                s.put(wire.setpoint_key(run, 4), big, **block)
                sent["big"] += 1
    t = threading.Thread(target=flood, daemon=True)
    t0 = time.monotonic()
    t.start()
    time.sleep(1.0)                       # the flood is on before the run starts (agent 10)
    agent10 = subprocess.Popen([sys.executable, "-m", "dess.cli", "agent", "--id", "10",
                                "--run", run, "--access", str(acc / "agent-10.json5"),
                                "--quiet"], cwd=tmp_path, env=subprocess_env(),
                               stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        rc = L.finish(180)
    finally:
        stop.set()
        t.join(10)
        wall = time.monotonic() - t0
        s.close()
        agent10.communicate(timeout=30)
    summary = json.loads(L.stdout)
    assert rc == 0 and summary["complete"], "\n".join(L.lines)
    assert sent["big"] >= 1 and sent["small"] > 3 * access.RATE_HZ * 1.0, sent
    # the plant: none of the 10-MB payloads, and at most RATE_HZ junk setpoints a second
    assert "size" not in summary["rejected_by_reason"]
    seen = summary["late_setpoints"] + summary["duplicate_setpoints"] + \
        summary["rejected_by_reason"].get("ahead", 0)
    assert seen <= access.RATE_HZ * wall * 1.2 + 50, (seen, wall, sent)
    assert seen < sent["small"] / 3, (seen, sent)
    # the log: no oversized payload ever reached the recorder
    log = read_log(out / "run.mcap")
    assert max(len(m[3]) for m in log.messages) <= access.SIZE_LIMIT
    assert summary["recorder_oversized"]["messages"] == 0


@pytest.mark.parametrize("flags", [(), ("--count-acl-drops",)], ids=["drops", "identities"])
def test_oversized_payloads_dropped_at_the_hub_are_counted_in_summary_and_log(tmp_path, flags):
    """An authorised agent's 100-kB and 10-MB payloads (over SIZE_LIMIT: the hub's low-pass filter
    drops them, so neither the plant nor the recorder ever sees them) are counted in the plant's
    summary, in the log's end record and in ``dess report`` (before: dropped without a trace) -
    by default without their sender (the hub traces its drops, not every ACL decision), with
    ``--count-acl-drops`` per identity and key; the ACL drop of the same session is counted
    apart, as an ACL drop."""
    import zenoh
    run = "ov1"
    L = DessProcess(tmp_path, "run", "--run", run, "--tf", "1", "--no-fig", "--json",
                    "--external-agent", "10", *flags)
    L.wait_for(r"plant pid \d+, recorder pid \d+", 60)
    out = tmp_path / "logs" / run
    acc = out / "access"
    s = zenoh.open(zenoh.Config.from_file(str(acc / "agent-4.json5")))   # authorised: agent 4
    block = {"congestion_control": zenoh.CongestionControl.BLOCK}
    # before agent 10 joins nothing runs, so no setpoint of the real agent 4 is near these puts
    # (two puts on one key closer than 1/RATE_HZ: the rate limit, counted as rate_limited)
    s.put(wire.setpoint_key(run, 4), b"\x00" * 100_000, **block)
    time.sleep(0.05)
    s.put(wire.used_key(run, 4), b"\x00" * 10_000_000, **block)
    time.sleep(0.05)
    s.put(wire.setpoint_key(run, 3), b"\x00" * 10, **block)              # agent 3's key: the ACL
    time.sleep(0.5)
    agent10 = subprocess.Popen([sys.executable, "-m", "dess.cli", "agent", "--id", "10",
                                "--run", run, "--access", str(acc / "agent-10.json5"),
                                "--quiet"], cwd=tmp_path, env=subprocess_env(),
                               stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        rc = L.finish(180)
    finally:
        s.close()
        agent10.communicate(timeout=30)
    summary = json.loads(L.stdout)
    assert rc == 0 and summary["complete"], "\n".join(L.lines)
    told = bool(flags)
    want = {"total": 2, "by_identity": {"agent-4": {wire.setpoint_key(run, 4): 1,
                                                    wire.used_key(run, 4): 1}} if told else {}}
    drops = summary["acl_drops"]
    assert drops["detail"] == ("identities" if told else "drops"), drops
    assert drops["oversized"] == want, json.dumps(drops)
    assert drops["total"] == 1 and drops.get("by_identity") == ({"agent-4": 1} if told else None), drops
    assert drops["unattributed_drops"] == 0, drops
    # the log: never the payloads, their count in the end record, and dess report says it
    log = read_log(out / "run.mcap")
    assert max(len(m[3]) for m in log.messages) <= access.SIZE_LIMIT
    assert json.loads(log.metadata["dess.recording.end"]["access"])["oversized"] == want
    r = subprocess.run([sys.executable, "-m", "dess.cli", "report", str(out), "--no-fig"],
                       cwd=tmp_path, env=subprocess_env(), capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert ((f"2 payloads over the size limit (agent-4: {wire.setpoint_key(run, 4)} 1, "
             f"{wire.used_key(run, 4)} 1)") if told else
            "1 ACL drops (senders not traced: --count-acl-drops traces them); 2 payloads over the "
            "size limit (senders not traced: --count-acl-drops traces them)") in r.stdout, r.stdout
    assert json.loads((out / "run.report.json").read_text())["access"]["oversized"] == want
