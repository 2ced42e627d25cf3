"""Lockstep's children under SCHED_BATCH (dess.runtime.realtime.batch, issue 27): what is
started inside the block inherits it, the caller gets its own scheduling back."""
from __future__ import annotations

import os
import subprocess
import sys

import pytest

from dess.runtime.realtime import batch, current

pytestmark = pytest.mark.skipif(not hasattr(os, "SCHED_BATCH"), reason="no SCHED_BATCH here")

_POLICY = [sys.executable, "-c", "import os; print(os.sched_getscheduler(0))"]


def test_children_started_inside_run_under_batch_and_the_caller_is_restored():
    before = os.sched_getscheduler(0), os.sched_getparam(0).sched_priority
    with batch():
        assert current()["policy"] == "batch"
        inside = int(subprocess.run(_POLICY, capture_output=True, text=True, check=True).stdout)
    after = int(subprocess.run(_POLICY, capture_output=True, text=True, check=True).stdout)
    assert inside == os.SCHED_BATCH
    assert (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority) == before
    assert after == before[0]


def test_off_changes_nothing():
    before = os.sched_getscheduler(0)
    with batch(False):
        out = int(subprocess.run(_POLICY, capture_output=True, text=True, check=True).stdout)
    assert out == before == os.sched_getscheduler(0)
