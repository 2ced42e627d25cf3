"""Faults of a real ``dess run``: SIGKILL and SIGSTOP (with or without SIGCONT) of the plant,
the recorder, an agent and the launcher. Each run ends with a summary naming the cause and a
clear exit code; a dead recorder is restarted and the gap recorded; every MCAP file the run
leaves opens with the mcap library's default reader; no process outlives the launcher."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

from dess.log.reader import read_log
from helpers import DessProcess, subprocess_env

pytestmark = pytest.mark.xdist_group("faults")      # real-time runs: one at a time


class Launch(DessProcess):
    """``dess run`` in the background (stderr collected line by line)."""

    def __init__(self, cwd, run, *args):
        self.cwd, self.run = Path(cwd), run
        self.out = self.cwd / "logs" / run
        super().__init__(cwd, "run", "--run", run, "--no-fig", "--json", *args)

    def wait_for(self, pattern, timeout=60.0):
        return super().wait_for(pattern, timeout)

    def pids(self) -> dict:
        m = self.wait_for(r"hub (\S+); plant pid (\d+), recorder pid (\d+), agents (.*)$")
        agents = {f"agent{a}": int(b) for a, b in (x.split(":") for x in m[4].split())}
        return {"plant": int(m[2]), "recorder": int(m[3]), **agents}

    def going(self, after_s: float):
        """Once the run goes (its first step line), ``after_s`` more (real time: 30 steps/s)."""
        self.wait_for(r"step \d+/\d+")
        time.sleep(after_s)

    def finish(self, timeout=90) -> int:
        return super().finish(timeout)

    def summary(self) -> dict:
        return json.loads((self.out / "summary.json").read_text())


def _alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rpartition(")")[2].split()[0] != "Z"
    except OSError:
        return False


def _state(pid, log: Path) -> str:
    """What a process left alive is doing (its state, its threads' wait channels, its output)."""
    try:
        st = Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()[0]
        th = [Path(f"/proc/{pid}/task/{t}/comm").read_text().strip() + ":" +
              Path(f"/proc/{pid}/task/{t}/wchan").read_text() for t in os.listdir(f"/proc/{pid}/task")]
    except OSError as e:
        return str(e)
    tail = log.read_text(errors="replace")[-400:] if log.is_file() else ""
    return f"state {st}, threads {th[:8]}, output ...{tail}"


def _default_reader_counts(files) -> int:
    """Every file opened with the mcap library's default reader (summary and messages)."""
    n = 0
    for f in files:
        with open(f, "rb") as fh:
            r = make_reader(fh)
            assert r.get_summary() is not None, f
            n += sum(1 for _ in r.iter_messages())
    return n


def _no_tmp(out: Path):
    assert not [p.name for p in out.rglob("*") if ".tmp" in p.name]


def _replay_verifies(L: Launch):
    """``dess replay --verify`` passes on the run's log (steps after a recorder gap left unchecked)."""
    v = subprocess.run([sys.executable, "-m", "dess.cli", "replay", L.out / "run.mcap", "--verify", "--json"],
                       cwd=L.cwd, env=subprocess_env(), capture_output=True, text=True, timeout=60)
    assert v.returncode == 0 and json.loads(v.stdout)["ok"], v.stdout + v.stderr


def test_recorder_sigkill_is_restarted_and_the_gap_recorded(tmp_path):
    # 6 s of real time: the new recorder's start took longer than the 2.3 s a 3-s run had left
    # on a loaded host (suite, -n 2: "not_restarted: the run ended first", its session found
    # no hub)
    L = Launch(tmp_path, "rk1", "--tf", "6", "--realtime")
    pid = L.pids()
    L.going(0.67)
    os.kill(pid["recorder"], signal.SIGKILL)
    L.wait_for(r"recorder killed by SIGKILL .*restarted \(pid \d+\)")
    rc = L.finish()
    s = json.loads(L.stdout)
    (gap,) = s["recorder_restarts"]
    if "the run ended first" in gap.get("not_restarted", ""):   # said in the summary, and
        pytest.skip(f"the new recorder came after the run's end: {gap['not_restarted']}")
    assert gap["cause"].startswith("killed by SIGKILL")
    assert gap["last_step"] is not None and gap["first_step_after"] > gap["last_step"]
    assert gap["missing_steps"] == gap["first_step_after"] - gap["last_step"] - 1 >= 0
    assert gap["gap_s"] == pytest.approx((gap["missing_steps"] + 1) / 30, abs=1e-6)
    # the log lacks steps: the run is not complete and exits 1 (issue 20), naming them
    assert s["steps"] == 180 and not s["log_complete"] and not s["complete"]
    assert rc == (1 if s["log_steps"]["missing"] else 0), "\n".join(L.lines)
    assert s["log_steps"]["missing"] >= gap["missing_steps"]
    if gap["missing_steps"]:
        # inside one missing range: the new recorder's first step (its first status) can lack
        # the meas that went out just before its subscription was up (measured: [20, 36], gap
        # 20-35)
        a, b = gap["last_step"] + 1, gap["first_step_after"] - 1
        assert any(lo <= a and b <= hi for lo, hi in s["log_steps"]["missing_ranges"]), s
    files = [tmp_path / f for f in s["mcap"]]
    assert files == [L.out / "run.mcap"]                # every recorder's segments, joined
    assert _default_reader_counts(files) == s["messages"] == read_log(files).count()
    log = read_log(L.out / "run.mcap")
    assert log.complete
    restart = log.metadata["dess.recording.restart"]
    assert restart["cause"].startswith("killed by SIGKILL") and restart["restart"] == "1"
    assert json.loads(log.metadata["dess.recording.end"]["first_step"]) == gap["first_step_after"]
    assert (L.out / "recorder.1.log").is_file() and (L.out / "recorder.log").is_file()
    _replay_verifies(L)
    _no_tmp(L.out)


def test_lockstep_waits_for_the_restarted_recorder(tmp_path):
    """Lockstep: after the recorder's SIGKILL the plant holds its next step until the new recorder is
    there, so the log misses only what was in flight (real time cannot wait: the test above)."""
    L = Launch(tmp_path, "lk1", "--tf", "30")
    pid = L.pids()
    L.going(0.5)
    assert os.sched_getscheduler(pid["recorder"]) == os.SCHED_BATCH      # lockstep's children
    os.kill(pid["recorder"], signal.SIGKILL)
    m = L.wait_for(r"recorder killed by SIGKILL .*restarted \(pid (\d+)\)")
    # the new one as the first (before: normal scheduling for the rest of the run)
    assert os.sched_getscheduler(int(m[1])) == os.SCHED_BATCH
    rc = L.finish()
    s = json.loads(L.stdout)
    assert s["steps"] == 900 and s["mode"] == "lockstep"
    missing = s["log_steps"]["missing"]            # what was in flight: said, exit 1
    assert rc == (1 if missing else 0) and s["complete"] == (missing == 0), "\n".join(L.lines)
    (pause,) = s["recorder_pauses"]
    assert pause["resumed"] and 0 < pause["k"] < 900 and pause["wall_s"] > 0
    (gap,) = s["recorder_restarts"]
    # the new recorder logs from the step that waited for it: nothing is lost to the restart itself
    assert gap["first_step_after"] == pause["k"], (gap, pause)
    # lost: what the dead recorder held (its unflushed chunk, at most flush_every_steps = 10 steps, and its
    # receive queue) and what was in flight before the plant saw it go. Measured: 9 steps quiet, 30 with
    # both cores busy; before the plant waited, the restart's 5.5-13 s (165-390 steps) were lost too.
    assert gap["missing_steps"] < 150, gap
    files = [tmp_path / f for f in s["mcap"]]
    assert _default_reader_counts(files) == s["messages"] == read_log(files).count()
    _replay_verifies(L)
    _no_tmp(L.out)


def test_stopped_recorder_and_agents(tmp_path):
    """The recorder SIGSTOPped for good is killed and replaced; agent 3 SIGSTOPped for good is
    the gate's (misses, failsafe); agent 5 stopped 0.5 s then SIGCONTed goes on."""
    L = Launch(tmp_path, "st1", "--tf", "6", "--realtime", "--failsafe-after", "2")
    pid = L.pids()
    L.going(0.50)
    for who in ("recorder", "agent3", "agent5"):
        os.kill(pid[who], signal.SIGSTOP)
    time.sleep(0.5)
    os.kill(pid["agent5"], signal.SIGCONT)
    L.wait_for(r"recorder stopped \(SIGSTOP\) for more than 2 s, then killed .*restarted")
    rc = L.finish()
    s = json.loads(L.stdout)
    assert s["steps"] == 180                     # real time cannot wait: the lost steps counted
    assert rc == 1 and not s["complete"] and s["log_steps"]["missing"] > 0, "\n".join(L.lines)
    (gap,) = s["recorder_restarts"]
    assert gap["cause"].startswith("stopped (SIGSTOP)") and gap["first_step_after"] > 0
    assert s["misses_by_agent"]["3"] >= 2
    assert any(e["event"].startswith("failsafe") and e["i"] == 3 for e in s["presence_events"])
    assert s["agent_exit_codes"]["3"] == -signal.SIGKILL       # never woke: killed at the end
    assert s["process_failures"]["agent3"].startswith("killed by SIGKILL")
    assert s["agent_exit_codes"]["5"] == 0
    assert _default_reader_counts([tmp_path / f for f in s["mcap"]]) == s["messages"]
    assert not _alive(pid["agent3"]) and not _alive(pid["recorder"])


def test_plant_sigkill_summary_names_the_cause(tmp_path):
    L = Launch(tmp_path, "pk1", "--tf", "6", "--realtime")
    pid = L.pids()
    L.going(0.33)
    os.kill(pid["plant"], signal.SIGKILL)
    rc = L.finish()
    assert rc == 1
    err = [l for l in L.lines if l.startswith("dess: error:")]
    assert len(err) == 1 and "plant killed by SIGKILL" in err[0], L.lines
    s = L.summary()
    assert not s["complete"] and s["error"].startswith("plant killed by SIGKILL")
    assert s["processes"]["plant"].startswith("killed by SIGKILL")
    assert s["messages"] > 0 and _default_reader_counts([tmp_path / f for f in s["mcap"]]) \
        == s["messages"]
    for p in pid.values():
        assert not _alive(p), p
    _no_tmp(L.out)


def test_plant_sigstop_ends_the_run_with_the_cause(tmp_path):
    L = Launch(tmp_path, "ps1", "--tf", "20", "--realtime")
    pid = L.pids()
    L.going(0.33)
    os.kill(pid["plant"], signal.SIGSTOP)
    rc = L.finish()
    assert rc == 1
    s = L.summary()
    assert s["error"].startswith("plant stopped (SIGSTOP) for more than 5 s") and \
        not s["complete"]
    for p in pid.values():
        assert not _alive(p), p


def test_launcher_and_plant_sigstop_then_sigcont_the_run_finishes(tmp_path):
    L = Launch(tmp_path, "lc1", "--tf", "3", "--realtime")
    pid = L.pids()
    L.going(0.33)
    os.kill(L.proc.pid, signal.SIGSTOP)
    os.kill(pid["plant"], signal.SIGSTOP)
    time.sleep(1.0)
    os.kill(pid["plant"], signal.SIGCONT)
    os.kill(L.proc.pid, signal.SIGCONT)
    rc = L.finish()
    assert rc == 0, "\n".join(L.lines)
    s = json.loads(L.stdout)
    assert s["complete"] and s["steps"] == 90 and s["recorder_restarts"] == []
    assert _default_reader_counts([tmp_path / f for f in s["mcap"]]) == s["messages"]


def test_launcher_sigkill_leaves_no_process_and_no_tmp_file(tmp_path):
    L = Launch(tmp_path, "lk1", "--tf", "20", "--realtime")
    pid = L.pids()
    L.going(0.33)
    os.kill(L.proc.pid, signal.SIGKILL)
    L.proc.wait(10)
    t_end = time.monotonic() + 20
    while any(_alive(p) for p in pid.values()) and time.monotonic() < t_end:
        time.sleep(0.1)
    left = {n: _state(p, L.out / f"{n}.log") for n, p in pid.items() if _alive(p)}
    assert not left, left
    _no_tmp(L.out)
    # the agents wrote their statistics in full, under their own handlers
    for i in range(1, 11):
        json.loads((L.out / f"agent{i}.links.json").read_text())
    # what the recorder left: closed segments open with the default reader, the open one is
    # read to its last flush and rebuilt by dess recover
    from dess.log.writer import segment_files
    files = segment_files(L.out / "run.mcap")
    r = subprocess.run([sys.executable, "-m", "dess.cli", "recover", files[-1], "--in-place"],
                       cwd=tmp_path, env=subprocess_env(), capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0 and r.stdout.startswith("recovered "), r.stderr
    assert _default_reader_counts(files) == read_log(L.out).count() > 0
