"""The log holds the whole run, or the run says it does not (issue 20), with real processes:
a lockstep plant waits for a stalled recorder (its acks on recorder/ack), so a SIGSTOP of the
recorder loses nothing; a run whose log lacks steps is not complete and exits 1."""
from __future__ import annotations

import json
import os
import signal
import time

import pytest

from dess.log.reader import decoded, read_log
from dess.runtime import wire
from helpers import DessProcess

pytestmark = pytest.mark.xdist_group("faults")      # runs with SIGSTOPs: one at a time


class Launch(DessProcess):
    def __init__(self, cwd, run, *args):
        self.out = cwd / "logs" / run
        super().__init__(cwd, "run", "--run", run, "--no-fig", "--json", *args)

    def pids(self) -> dict:
        m = self.wait_for(r"plant pid (\d+), recorder pid (\d+)", 60)
        return {"plant": int(m[1]), "recorder": int(m[2])}


def _status_steps(log, run):
    return sorted(m["k"] for t, _k, m in decoded(log, run=run) if t == wire.status_key(run))


def test_lockstep_waits_for_a_stopped_recorder(tmp_path):
    """Recorder SIGSTOPped 5 s mid-run: the plant stops within RECORDER_WINDOW steps of its
    last ack and goes on after SIGCONT; every step is in the one log file, exit 0 (before:
    the launcher killed it after 2 s and the plant ran on: 639 of 3000 steps missing, exit 0)."""
    run = "stall1"
    L = Launch(tmp_path, run, "--tf", "20")
    pid = L.pids()
    L.wait_for(r"step \d+/600", 60)
    time.sleep(0.3)
    os.kill(pid["recorder"], signal.SIGSTOP)
    time.sleep(5.0)
    os.kill(pid["recorder"], signal.SIGCONT)
    rc = L.finish(180)
    s = json.loads(L.stdout)
    assert rc == 0, "\n".join(L.lines)
    assert s["complete"] and s["log_complete"] and s["recorder_restarts"] == []
    assert s["log_steps"] == {"steps": 600, "missing": 0, "missing_ranges": []}
    waits = s["recorder_ack_waits"]                 # the plant waited for it, and says so
    assert waits and all(w["resumed"] for w in waits) and max(w["wall_s"] for w in waits) > 3
    log = read_log(L.out / "run.mcap")
    assert log.complete and _status_steps(log, run) == list(range(600))
    n = {}
    for t, *_ in log.messages:
        n[t] = n.get(t, 0) + 1
    assert all(n[wire.meas_key(run, i)] == 600 for i in range(1, 11))
    assert all(n[wire.setpoint_key(run, i)] == 600 for i in range(1, 11))


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rpartition(")")[2].split()[0] != "Z"
    except OSError:
        return False


def test_launcher_sigstop_adds_no_false_entries(tmp_path):
    """The launcher SIGSTOPped past its session's lease (it misses the plant's final status)
    and continued after the recorder's normal exit, while the plant still draws fig4.png:
    no recorder "restart" and no agent "failsafe" notes for agents that left at the end
    (before: a restart and ten such notes, the new recorder failing on the gone hub)."""
    L = Launch(tmp_path, "ls1", "--tf", "10")          # with fig4 (the plant exits last)
    pid = L.pids()
    L.wait_for(r"step \d+/300", 60)
    os.kill(L.proc.pid, signal.SIGSTOP)
    t0 = time.monotonic()
    held = False
    try:
        while not (L.out / "trajectory.npz").exists() and time.monotonic() - t0 < 120:
            time.sleep(0.002)
        try:                                        # the plant draws fig4 now: hold it there
            os.kill(pid["plant"], signal.SIGSTOP)
            held = True
        except ProcessLookupError:
            pass
        while _alive(pid["recorder"]) and time.monotonic() - t0 < 120:
            time.sleep(0.01)                        # the recorder's normal exit
        while time.monotonic() - t0 < 11.0:            # past the 10-s lease of its session
            time.sleep(0.01)
    finally:
        os.kill(L.proc.pid, signal.SIGCONT)
        time.sleep(1.0)                                # the launcher sees the plant alive
        if held:
            os.kill(pid["plant"], signal.SIGCONT)
    if not held:
        L.finish(120)
        pytest.skip("the plant ended before it could be held in its outputs")
    rc = L.finish(120)
    assert rc == 0, "\n".join(L.lines)
    s = json.loads(L.stdout)
    assert not [l for l in L.lines if "restarted" in l or "failsafe" in l], L.lines
    assert s["complete"] and s["recorder_restarts"] == [] and not s.get("process_failures")
