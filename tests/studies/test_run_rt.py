"""``--rt-priority N``: the plant and the agents under SCHED_FIFO (the recorder not), said in
the summary; bad values are one line, exit 2, nothing written. (Timing figures: benchmarks/
bench_runtime.py.)"""
from __future__ import annotations

import json
import os

import pytest

from test_run import dess


def _fifo_allowed() -> bool:
    try:
        before = os.sched_getscheduler(0), os.sched_getparam(0)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
        os.sched_setscheduler(0, *before)
        return True
    except OSError:
        return False


@pytest.mark.parametrize("value", ["0", "100", "x"])
def test_bad_rt_priority(tmp_path, value):
    r = dess("run", "--tf", "1", "--realtime", "--rt-priority", value, "--run", "rtb",
             cwd=tmp_path, timeout=30)
    assert r.returncode == 2 and "rt-priority" in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "logs" / "rtb").exists()


@pytest.mark.skipif(not _fifo_allowed(), reason="no real-time scheduling allowed here")
def test_run_with_rt_priority(tmp_path):
    r = dess("run", "--tf", "1", "--realtime", "--rt-priority", "5", "--run", "rt1", "--json",
             "--no-fig", "--quiet", cwd=tmp_path, timeout=90)
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert s["complete"] and s["realtime"]["scheduling"] == {"policy": "fifo", "priority": 5}
    ph = s["realtime"]["phase_ms"]
    assert set(ph) == {"publish", "wait", "advance", "status", "slowest_1pct_mean_ms"}
    assert ph["wait"]["n"] == s["steps"]
