"""Real-time scheduling of a process (``--rt-priority N``): SCHED_FIFO at priority N for the
process and every thread it starts afterwards (Zenoh's threads inherit it when the session
opens after this call).

Why: on a loaded host the plant's and the agents' wake-ups wait behind every other runnable
process (measured, 2 cores at load average 16-19: loop p50 14 ms, p99 27 ms and 4 misses in
10 s; the same run under SCHED_FIFO: p50 5.5 ms, p99 9.3 ms, 0 misses). The kernel's RT
throttling (``/proc/sys/kernel/sched_rt_runtime_us``, 95 % by default) keeps a runaway RT
process from starving the machine. Needs CAP_SYS_NICE (root, or an ``rtprio`` limit).

Lockstep's children under SCHED_BATCH (:func:`batch`, ``dess run`` without ``--realtime``):
a batch thread that wakes up does not preempt the one running. In a lockstep step every put
wakes a Zenoh thread of the receiver and of the hub; under SCHED_OTHER each of those wake-ups
preempted the plant's main thread, an agent's or a Zenoh thread mid-step (measured,
``benchmarks/profile_runtime.py --no-profile``, 2 cores at load 6-7: the plant's main thread
19-21 involuntary context switches per step, the ten agents' 8-10; under SCHED_BATCH 0.1 and
0.1), each one a switch and caches refilled. Throughput, not latency: real time keeps
SCHED_OTHER (or SCHED_FIFO with ``--rt-priority``). Unprivileged; inherited by child
processes and by the threads a process starts.
"""
from __future__ import annotations

import contextlib
import os

from dess.config.errors import UsageError

MAX_PRIORITY = 99


def check_priority(prio) -> int | None:
    """``prio`` as an int 1..99 (None: none); UsageError otherwise."""
    if prio is None:
        return None
    try:
        p = int(prio)
    except (TypeError, ValueError):
        raise UsageError(f"--rt-priority must be 1..{MAX_PRIORITY}, got {prio!r}") from None
    if not 1 <= p <= MAX_PRIORITY:
        raise UsageError(f"--rt-priority must be 1..{MAX_PRIORITY}, got {p}")
    return p


def set_priority(prio) -> None:
    """This process (and the threads it starts from now on) under SCHED_FIFO at ``prio``;
    nothing for None; UsageError (one line) if not permitted."""
    p = check_priority(prio)
    if p is None:
        return
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(p))
    except (PermissionError, OSError) as e:
        raise UsageError(f"--rt-priority {p}: cannot use real-time scheduling here "
                         f"({e.strerror or e}; needs root or an rtprio limit)") from None


def probe_priority(prio) -> None:
    """UsageError now if ``set_priority(prio)`` would fail (this process is left as it was)."""
    p = check_priority(prio)
    if p is None:
        return
    before = os.sched_getscheduler(0), os.sched_getparam(0)
    set_priority(p)
    os.sched_setscheduler(0, before[0], before[1])


@contextlib.contextmanager
def batch(on: bool = True):
    """The processes (and threads) started inside this block run under SCHED_BATCH (they
    inherit it); the calling thread's own scheduling is restored after it. Nothing if ``on``
    is false or the platform has no SCHED_BATCH."""
    pol = getattr(os, "SCHED_BATCH", None)
    if not on or pol is None:
        yield
        return
    before = os.sched_getscheduler(0), os.sched_getparam(0)
    try:
        os.sched_setscheduler(0, pol, os.sched_param(0))
    except OSError:                               # e.g. a seccomp filter: run as it is
        yield
        return
    try:
        yield
    finally:
        os.sched_setscheduler(0, before[0], before[1])


def current() -> dict:
    """This process's scheduling, for the summary."""
    pol = os.sched_getscheduler(0)
    name = {os.SCHED_OTHER: "other", os.SCHED_FIFO: "fifo", os.SCHED_RR: "rr",
            getattr(os, "SCHED_BATCH", -1): "batch"}.get(pol, str(pol))
    return {"policy": name, "priority": os.sched_getparam(0).sched_priority}
