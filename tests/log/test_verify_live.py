"""``dess replay --verify`` on a real ``dess run`` attacked from a separate Zenoh session with an
authorised identity (agent 4's credentials): one late setpoint (of step 10, sent at step 20) and
a flood of late ones (five steps old, from step 30 on). The hub lets them through (agent 4 may
publish agent 4's setpoints), the plant ignores them (late), the trajectory is the clean one
(``dess simulate``), and verify passes, reporting them apart."""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np

from dess.config.scenario import Scenario
from dess.log.reader import decoded, read_log
from dess.runtime import wire
from dess.runtime.transport import close_session
from dess.studies.simulate import simulate
from helpers import DessProcess, subprocess_env

FORGED_P = 0.0123456789          # no real setpoint has this value


def test_verify_a_real_run_with_late_setpoints_from_an_authorised_identity(tmp_path):
    import zenoh
    run = "late1"
    # agent 10 is started here once the attacker is in: the plant waits for it
    L = DessProcess(tmp_path, "run", "--tf", "3", "--run", run, "--json", "--no-fig",
                    "--external-agent", "10")
    L.wait_for(r"hub (\S+); plant pid")
    out = tmp_path / "logs" / run
    acc = out / "access"
    s = zenoh.open(zenoh.Config.from_file(str(acc / "agent-4.json5")))
    own = s.declare_subscriber(wire.meas_key(run, 4), zenoh.handlers.FifoChannel(1024),
                               allowed_origin=zenoh.Locality.REMOTE)
    agent10 = subprocess.Popen([sys.executable, "-m", "dess.cli", "agent", "--id", "10",
                                str(out / "scenario.json"), "--run", run, "--access",
                                str(acc / "agent-10.json5"), "--quiet"],
                               cwd=tmp_path, env=subprocess_env(), stdout=subprocess.DEVNULL,
                               stderr=subprocess.PIPE, text=True)

    def forged(k):
        return wire.encode("setpoint", {"run": run, "k": k, "t": k * 2 / 60, "i": 4,
                                        "P_s": FORGED_P, "saturated": False,
                                        "used": {"4": k}})
    sent = {"one": 0, "flood": 0}
    try:
        while L.proc.poll() is None:
            smp = own.try_recv()
            if smp is None:
                try:
                    smp = own.recv()
                except Exception:                # the channel closed: the run is over
                    break
            k = wire.decode("meas", bytes(smp.payload))["k"]
            if k == 20 and not sent["one"]:
                s.put(wire.setpoint_key(run, 4), forged(10))
                sent["one"] = 1
            elif k >= 30:
                for _ in range(5):
                    s.put(wire.setpoint_key(run, 4), forged(k - 5))
                    sent["flood"] += 1
            if k >= 89:
                break
    finally:
        close_session(s)
    assert L.finish(timeout=120) == 0, "\n".join(L.lines)
    assert agent10.wait(timeout=30) == 0, agent10.stderr.read()
    summary = json.loads(L.stdout)
    assert sent["one"] == 1 and sent["flood"] >= 100
    log = read_log(out / "run.mcap")
    forged_in_log = [m for _t, k, m in decoded(log, run=run) if k == "setpoint"
                     and m["P_s"] == FORGED_P]
    # the hub's rate limit (dess.runtime.access.limits) drops the flood's puts that follow another
    # within 1/RATE_HZ: what reached the plant (and the recorder, after the hub) is what counts
    n = len(forged_in_log)
    assert 1 + 20 <= n <= sent["one"] + sent["flood"], (n, sent)
    assert summary["complete"] and summary["late_setpoints"] == n     # the plant ignored them
    # the clean run: the same as in process
    sc = Scenario.from_dict(json.loads((out / "scenario.json").read_text()))
    tr = np.load(out / "trajectory.npz")
    assert np.array_equal(tr["P_s"], simulate(sc).P_s)
    r = subprocess.run([sys.executable, "-m", "dess.cli", "replay", "--verify", str(out),
                        "--json"], env=subprocess_env(), capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr
    v = json.loads(r.stdout)
    assert v["ok"] and v["mismatches"] == 0 and v["checked"] == 900
    assert v["ignored"]["late"]["setpoints"] == n and v["ignored"]["late"]["not_reproduced"] == n
    assert f"ignored by the plant: {n} late setpoints" in r.stderr


def test_report_of_a_real_run_says_the_death_failsafe_and_misses_of_its_summary(tmp_path):
    """Agent 3 SIGKILLed mid-run (lockstep): the plant's summary has its death, its failsafe and
    the misses; the report of the log says the same, at the same steps."""
    import os
    import signal
    L = DessProcess(tmp_path, "run", "--tf", "3", "--run", "kill1", "--json", "--no-fig")
    m = L.wait_for(r"hub (\S+); plant pid (\d+), recorder pid (\d+), agents (.*)$")
    agents = {int(a): int(b) for a, b in (x.split(":") for x in m[4].split())}
    L.wait_for(r"step (2\d|[3-9]\d)/", timeout=60)
    os.kill(agents[3], signal.SIGKILL)
    assert L.finish(timeout=120) == 0, "\n".join(L.lines)
    s = json.loads(L.stdout)
    out = tmp_path / "logs" / "kill1"
    r = subprocess.run([sys.executable, "-m", "dess.cli", "report", str(out), "--json",
                        "--no-fig"], env=subprocess_env(), capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0, r.stderr
    ev = json.loads(r.stdout)["source"]["runtime_events"]
    died = [e["k"] for e in ev if e["event"] == "died" and e["agents"] == [3]]
    fs = [e["k"] for e in ev if e["event"] == "failsafe" and e["agents"] == [3]]
    pres = {e["event"]: e["k"] for e in s["presence_events"] if e["i"] == 3}
    assert died == [pres["died"]] and fs == [pres["failsafe-hold"]], (ev, s["presence_events"])
    assert sum(e["count"] for e in ev if e["event"] == "misses") == s["deadline_misses"] > 0
    r = subprocess.run([sys.executable, "-m", "dess.cli", "report", str(out), "--no-fig"],
                       env=subprocess_env(), capture_output=True, text=True, timeout=60)
    first_miss = min(e["k"] for e in ev if e["event"] == "misses")
    assert abs(first_miss - pres["died"]) <= 1
    assert f"{s['deadline_misses']} deadline misses in steps {first_miss}-89" in r.stdout
    assert "agent 3 died at t=" in r.stdout and "agent 3 in failsafe at t=" in r.stdout
