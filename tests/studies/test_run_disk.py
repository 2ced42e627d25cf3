"""Disk full (issue 20), with real processes under a file-size limit (``ulimit -f``): the run
stops cleanly with one line saying "disk full", no recorder restart loop, the summary written,
no temporary file left. (Before: the recorder was restarted three times, the plant crashed
writing its outputs with a traceback and left a temporary file.)"""
from __future__ import annotations

import json
import resource
import subprocess
import sys

import pytest

from helpers import subprocess_env


# the run's access files / the log's segments / the plant's outputs and the log's join first
@pytest.mark.parametrize("limit_kb", [20, 60, 400])
def test_disk_full_stops_cleanly(tmp_path, limit_kb):
    def limit():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit_kb * 1024, limit_kb * 1024))
    r = subprocess.run([sys.executable, "-m", "dess.cli", "run", "--run", "df", "--tf", "20",
                        "--no-fig", "--quiet"], cwd=tmp_path, env=subprocess_env(),
                       capture_output=True, text=True, timeout=240, preexec_fn=limit)
    assert r.returncode == 1, r.stderr
    errs = [l for l in r.stderr.splitlines() if l.startswith("dess: error:")]
    assert len(errs) == 1 and "disk full" in errs[0], r.stderr
    assert "Traceback" not in r.stderr and "restarted" not in r.stderr
    out = tmp_path / "logs" / "df"
    if limit_kb == 20:              # before anything started: nowhere to write a summary either
        assert "cannot write" in errs[0] and not [p for p in out.rglob(".*")]
        return
    s = json.loads((out / "summary.json").read_text())
    assert s["complete"] is False and "disk full" in s["error"]
    assert not s.get("recorder_restarts")
    assert not [p.name for p in out.iterdir() if p.name.startswith(".")]   # nothing half-written
    for log in out.glob("*.log"):
        assert "Traceback" not in log.read_text(errors="replace"), log.name
