"""What every runtime process (plant, agent, recorder, launcher) shares: the process skeleton
(:func:`run_process`: session, signals, liveliness, ready file, main loop, clean close), stop on
a signal, rate-limited warnings, latency statistics, ready files, a quiet garbage collector."""
from __future__ import annotations

import gc
import math
import os
import signal
import sys
import threading
from pathlib import Path
from typing import Any, Callable, Protocol

from dess.config.errors import UsageError
from dess.config.files import atomic_write_json


class RuntimeFailure(Exception):
    """The run could not go on (agents missing, plant gone...). One line; exit code 1."""


DISK_FULL = "disk full"          # the words a process's one-line error starts with


def is_disk_full(e: BaseException) -> bool:
    """An OSError of a full disk or of a file-size limit (``ulimit -f``: Python ignores
    SIGXFSZ, so the write fails with EFBIG) or a quota."""
    import errno
    return isinstance(e, OSError) and e.errno in (errno.ENOSPC, errno.EFBIG, errno.EDQUOT)


class DiskFull(RuntimeFailure):
    """Writing the run's files failed for lack of space: ``disk full: <what>``."""

    def __init__(self, what: str, e: OSError | None = None):
        why = f" ({e.strerror or e})" if e is not None else ""
        super().__init__(f"{DISK_FULL}: {what}{why}")


class Warner:
    """Rate-limited one-line warnings on stderr: the first ``first`` of each kind, then
    every ``every``-th."""

    def __init__(self, who: str, first: int = 5, every: int = 100):
        self.who, self.first, self.every = who, first, every
        self.counts: dict[str, int] = {}

    def __call__(self, kind: str, msg: str) -> None:
        n = self.counts.get(kind, 0) + 1
        self.counts[kind] = n
        if n <= self.first or n % self.every == 0:
            more = f" ({n} so far)" if n > self.first else ""
            sys.stderr.write(f"dess {self.who}: warning: {msg}{more}\n")
            sys.stderr.flush()


def stats_ms(values_s) -> dict:
    """p50 / p99 / max / mean of a list of durations in seconds, in ms (None if empty)."""
    v = sorted(x for x in values_s if x is not None and math.isfinite(x))
    if not v:
        return {"n": 0, "p50": None, "p99": None, "max": None, "mean": None}

    def pct(p):
        # nearest-rank percentile
        idx = min(len(v) - 1, max(0, math.ceil(p / 100 * len(v)) - 1))
        return round(v[idx] * 1e3, 4)

    return {"n": len(v), "p50": pct(50), "p99": pct(99), "max": round(v[-1] * 1e3, 4),
            "mean": round(sum(v) / len(v) * 1e3, 4)}


def check_ready_file(path) -> Path | None:
    """A ``--ready-file`` checked before anything starts (its folder created): the path, None
    if not asked for, UsageError (one line) if it cannot be written."""
    if not path:
        return None
    p = Path(path)
    why = None
    if p.is_dir():
        why = "it is a folder"
    else:
        try:
            p.parent.mkdir(parents=True, exist_ok=True)
            # a probe file, removed at once: os.access says yes to root in /proc, and the ready
            # file then failed only once the process was up (a recorder's log already written)
            import tempfile
            fd, probe = tempfile.mkstemp(prefix=".dess-probe-", dir=p.parent)
            os.close(fd)
            os.unlink(probe)
        except FileExistsError:
            why = "a part of its path is a file, not a folder"
        except OSError as e:
            why = e.strerror or str(e)
    if why:
        raise UsageError(f"cannot write ready file {p}: {why}")
    return p


def write_ready_file(path, info: dict) -> None:
    """Write a ready file (JSON, atomically): the signal that a process is up."""
    try:
        atomic_write_json(path, info)
    except OSError as e:
        raise UsageError(f"cannot write ready file {path}: {e.strerror or e}") from None


class SignalSafeEvent(threading.Event):
    """A ``threading.Event`` a signal handler may set: its condition's lock is reentrant. A
    Python signal handler runs in the main thread between two bytecodes, possibly inside that
    event's own ``wait`` while it holds the lock; with ``threading.Event``'s plain lock,
    ``set()`` there waits for itself forever (seen: ``dess replay`` hung on Ctrl-C in
    ``Event.wait``, 2 of 80 tries four at a time). The handler may still come just before the
    waiter sleeps: that wait then lasts its timeout (every wait on a stop flag here has one)."""

    def __init__(self):
        super().__init__()
        self._cond = threading.Condition(threading.RLock())


class StopFlag:
    """Set by SIGINT / SIGTERM (handlers installed only in the main thread)."""

    def __init__(self, wake=None, event: threading.Event | None = None):
        self.event = event if event is not None else SignalSafeEvent()
        self.signum: int | None = None
        self._wake = wake
        self._old = {}
        if threading.current_thread() is threading.main_thread():
            for s in (signal.SIGINT, signal.SIGTERM):
                self._old[s] = signal.signal(s, self._handler)

    def _handler(self, signum, _frame):
        self.trip(signum)

    def trip(self, signum) -> None:
        """Stop as signal ``signum`` would (also from another thread)."""
        self.signum = self.signum or signum
        self.event.set()
        if self._wake is not None:
            try:
                self._wake()
            except Exception:
                pass

    def __bool__(self) -> bool:
        return self.event.is_set()

    @property
    def name(self) -> str:
        """SIGINT / SIGTERM, or "" (not stopped by a signal)."""
        return signal.Signals(self.signum).name if self.signum else ""

    def restore(self) -> None:
        for s, h in self._old.items():
            signal.signal(s, h)
        self._old = {}


CLEANUP_GRACE_S = 10.0     # after its parent died, a process has this long to finish cleanly


def watch_parent(stop: "StopFlag", grace_s: float = CLEANUP_GRACE_S,
                 every_s: float = 0.2) -> threading.Thread | None:
    """For a child of ``dess run`` (``DESS_PARENT_PID`` in its environment): a daemon thread
    that, once the parent is gone (its parent pid changed: the launcher was SIGKILLed), stops
    the process as SIGTERM would and, if its cleanup has not ended ``grace_s`` later, ends it
    with ``os._exit(1)``. The second line behind ``PR_SET_PDEATHSIG``, which a child can miss
    (the parent died before the prctl) and which cannot end a cleanup that hangs (a session
    closing towards a hub that is gone)."""
    want = os.environ.get("DESS_PARENT_PID", "")
    if not want.isdecimal() or not want.isascii():
        return None
    parent = int(want)

    def watch():
        while os.getppid() == parent:
            threading.Event().wait(every_s)
        sys.stderr.write(f"dess: parent {parent} is gone: stopping\n")
        stop.trip(signal.SIGTERM)
        threading.Event().wait(grace_s)
        sys.stderr.write(f"dess: still not done {grace_s:g} s after the parent died: exit\n")
        sys.stderr.flush()
        os._exit(1)

    t = threading.Thread(target=watch, name="dess-watch-parent", daemon=True)
    t.start()
    return t


CLOSE_GRACE_S = 2.0     # at its end, a process waits this long for a session close still under way


def end_process(rc: int) -> int:
    """The end of a dess process (``dess ...``, ``python -m dess.cli``): ``rc``, for a normal
    exit, unless a Zenoh session's close is still under way :data:`CLOSE_GRACE_S` later (its
    peer does not answer): then the interpreter must not finalise
    (:func:`dess.runtime.transport.closes_pending`), so, as a normal exit would, its other
    (non-daemon) threads are waited for and the exit handlers run, stdio is flushed, and the
    process ends here with ``os._exit(rc)``. Everything the process writes is
    closed before its session is."""
    transport = sys.modules.get("dess.runtime.transport")     # not imported: nothing to close
    if transport is None or not transport.closes_pending(CLOSE_GRACE_S):
        return rc
    import atexit
    for th in threading.enumerate():        # what a normal exit waits for, then its handlers
        if th is not threading.current_thread() and not th.daemon:
            th.join()
    atexit._run_exitfuncs()
    for f in (sys.stdout, sys.stderr):
        try:
            f.flush()
        except Exception:
            pass
    os._exit(rc)


def quiet_gc():
    """Imports and setup are permanent: freeze them out of the collector, and collect the young
    generation less often (the loop allocates small short-lived dicts; measured: the collector
    was ~15 % of the plant's and the agents' CPU)."""
    gc.collect()
    gc.freeze()
    gc.set_threshold(20000, 50, 1000)


class Role(Protocol):
    """What a process does on its open session (the plant server, an agent, the recorder)."""

    def wake(self) -> None:
        """Wake the main loop (called from the signal handler)."""

    def serve(self) -> Any:
        """The main loop, until the run is over or the stop flag is set."""

    def close(self) -> None:
        """Undeclare what it declared and finish its outputs (also after an error)."""


def run_process(transport, build: Callable[[Any, StopFlag], Role], *, alive: str | None = None,
                ready_file=None, ready_info: dict | None = None, ready_when: str = "built",
                stop_event: threading.Event | None = None) -> Any:
    """The skeleton every dess process sits on: open the session (``transport``, a
    :class:`dess.runtime.transport.TransportOptions`; UsageError if it cannot), stop on
    SIGINT / SIGTERM, build the role (``build(session, stop)``), declare the liveliness token
    ``alive``, freeze the setup out of the collector, write the ready file (``ready_when``:
    "open" as soon as the session listens, "built" once the role is declared), run the role's
    main loop and return what it returns; the role is closed and the session closed (without
    hanging) whatever happens. The signal handlers stay in place until the very end, so a
    second SIGTERM during the cleanup (the statistics being written) does not kill the process
    half-way; a supervisor's SIGKILL still ends a cleanup that hangs."""
    from dess.runtime.transport import close_session
    stop = StopFlag(event=stop_event)
    watch_parent(stop)
    session = role = token = None
    try:
        session = transport.open()
        info = {"pid": os.getpid(), **(ready_info or {})}
        if ready_file and ready_when == "open":
            write_ready_file(ready_file, info)
        role = build(session, stop)
        stop._wake = role.wake
        if alive is not None:
            token = session.liveliness().declare_token(alive)
        quiet_gc()
        if ready_file and ready_when == "built":
            write_ready_file(ready_file, info)
        return role.serve()
    finally:
        try:
            if token is not None:
                try:
                    token.undeclare()
                except Exception:
                    pass
            if role is not None:
                role.close()
            if session is not None:
                close_session(session)
        finally:
            stop.restore()
