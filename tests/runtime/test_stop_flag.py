"""The stop flag's signal handler never deadlocks the process it stops."""
from __future__ import annotations

import subprocess
import sys

from helpers import REPO, subprocess_env

# the handler run at the moment the main thread holds the event's lock inside its own wait (a
# Python handler runs between two bytecodes there): threading.Event's plain lock waits for
# itself forever; the flag must be set and the wait end
CHECK = r"""
import signal, threading, time
from dess.runtime.process import StopFlag
stop = StopFlag()
with stop.event._cond:                      # as Event.wait holds it
    stop._handler(signal.SIGINT, None)
assert stop and stop.signum == signal.SIGINT
t0 = time.monotonic()
assert stop.event.wait(5.0) and time.monotonic() - t0 < 1.0
stop.restore()
print("ok")
"""


def test_handler_inside_the_events_own_wait_does_not_deadlock():
    """Seen as ``dess replay`` hanging on Ctrl-C (tests/log/test_replay.py::
    test_replay_ctrl_c_stops_cleanly, 2 of 80 tries four at a time: the main thread in
    ``Event.wait``, the handler's ``Event.set`` waiting for the lock the same thread held);
    ``dess router`` and ``dess view`` wait on the same flag."""
    r = subprocess.run([sys.executable, "-c", CHECK], cwd=REPO, env=subprocess_env(),
                       capture_output=True, text=True, timeout=30)
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr


def test_a_real_sigint_during_a_wait_loop_stops_it():
    """A process waiting on its stop flag in short slices (as ``dess router`` does) and
    SIGINTed many times in a row always ends, exit 0, within the test's time."""
    code = r"""
import os, signal, sys, threading, time
from dess.runtime.process import StopFlag
for n in range(200):
    stop = StopFlag()
    threading.Timer(0.0005 * (n % 7), os.kill, (os.getpid(), signal.SIGINT)).start()
    t0 = time.monotonic()
    while not stop and time.monotonic() - t0 < 5:
        stop.event.wait(0.0002)
    assert stop, n
    stop.restore()
print("ok")
"""
    r = subprocess.run([sys.executable, "-c", code], cwd=REPO, env=subprocess_env(),
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr
