"""The hub's one reader of Zenoh's own log (the process's file descriptor 1).

zenoh-python 1.x sends Zenoh's log (``zenoh.init_log_from_env_or``, set up once per process)
through Rust's ``tracing`` formatter to file descriptor 1, not to Python's ``logging``. What a
hub learns only from that log has two readers: :class:`dess.runtime.hub_log.Refusals` (a line
per refused client) and :class:`dess.runtime.acl_log.AclDenials` (the ACL's drops, counted).
:func:`reader` is the process's one :class:`ZenohLog` they both :meth:`ZenohLog.add`
themselves to, before the hub's session opens: fd 1 goes into a pipe (Python's own
``sys.stdout`` keeps the real one) and one thread reads it in batches: it waits until the pipe
has something (idle: a run without drops writes nothing for the default counts), then sleeps
:data:`BATCH_S` and reads what came, so Zenoh's writes (one per routed message when the ACL's
trace is on, ``--count-acl-drops``) do not wake it each - a reader blocked on the pipe is woken
by every write, a context switch per routed message (the ``grep`` child of earlier versions was; measured, the batches save about
0.1 ms of the hub's CPU per lockstep step, the rest of the counting's cost being Zenoh's own
formatting and writing of the lines: docs/performance.md). A batch made only of the ACL's allowed decisions (nearly always)
is dropped whole (two byte counts); otherwise each line goes to every reader's ``feed`` (True:
the line was its target's), the allowed decisions only as the few just before another line
(the decision before a size or rate drop). A line no reader takes (a user's own ``RUST_LOG``)
goes on to the real stdout.

:func:`stop` (once the session is closed; also at exit, before the interpreter finalises)
points fd 1 at /dev/null, so the pipe ends, and joins the thread: no reader thread is left to
take the GIL of a finalising interpreter.
"""
from __future__ import annotations

import collections
import os
import sys
import threading
import time

ALLOWED = b" is authorized to "       # an ACL decision that allows: dropped unless just before another
CONTEXT = 8         # allowed lines kept before each other line (the decision before a size or rate
                    # drop, dess.runtime.acl_log; other threads' lines interleave)
BATCH_S = 0.02      # the reader's sleep between reads: a lockstep run's trace is ~8 MB/s, so the
                    # 1-MB pipe holds ~0.1 s of it; Zenoh blocks only if the reader sleeps longer


class ZenohLog:
    """fd 1 into a pipe read by one thread, each line handed to the readers (module docstring)."""

    def __init__(self, fd: int = 1):
        self.fd = fd                             # where Zenoh writes its log
        self.readers: list = []
        self._out: int | None = None            # the real stdout
        self._thread: threading.Thread | None = None
        self._targets: list[str] = []
        self.lines_read = 0                     # every line Zenoh wrote, taken or not

    def add(self, reader, targets: str, init_log: bool = True) -> None:
        """``reader.feed(line: bytes) -> bool`` gets every line from now on; ``targets``
        (``RUST_LOG`` directives) are turned on; ``init_log``: set up Zenoh's log now (once
        per process, after the last reader is added)."""
        if self._thread is None:
            self._open()
        self.readers.append(reader)
        self._targets.append(targets)
        user = os.environ.get("RUST_LOG")
        os.environ["RUST_LOG"] = f"{user},{targets}" if user else targets
        os.environ.setdefault("NO_COLOR", "1")   # no ANSI codes into the pipe: 11 % fewer bytes
        if init_log:
            import zenoh
            zenoh.init_log_from_env_or("error")

    def _open(self) -> None:
        import atexit
        r, w = os.pipe()
        _roomy(w)
        real = os.dup(self.fd)
        if self.fd == 1:
            sys.stdout.flush()
        os.dup2(w, self.fd)
        os.close(w)
        self._out = real
        if self.fd == 1:
            sys.stdout = os.fdopen(os.dup(real), "w", buffering=1)   # print() as before
        self._thread = threading.Thread(target=self._read, args=(r,), name="zenoh-log",
                                        daemon=True)
        self._thread.start()
        atexit.register(self.stop)      # before the interpreter finalises, on every exit path

    def _read(self, fd: int) -> None:
        import select
        os.set_blocking(fd, False)
        buf, before = b"", collections.deque(maxlen=CONTEXT)
        poll = select.poll()                    # (not select: any fd number)
        poll.register(fd, select.POLLIN)
        try:
            while True:
                # idle until Zenoh writes (a run without drops: its counts write nothing), then
                # BATCH_S for what follows to gather (the trace of every ACL decision: a line per
                # routed message), read in one go
                poll.poll()
                time.sleep(BATCH_S)
                chunks, eof = [], False
                while True:
                    try:
                        c = os.read(fd, 1 << 20)
                    except BlockingIOError:
                        break
                    except OSError:
                        eof = True
                        break
                    if not c:
                        eof = True
                        break
                    chunks.append(c)
                if chunks:
                    buf = self._batch(buf + b"".join(chunks), before)
                if eof:
                    if buf:
                        self._batch(buf + b"\n", before)
                    return
        finally:
            os.close(fd)

    def _batch(self, data: bytes, before: collections.deque) -> bytes:
        """The complete lines of ``data`` to the readers (the allowed decisions only as the
        CONTEXT lines before another line); returns the unfinished last line."""
        end = data.rfind(b"\n") + 1
        lines, rest = data[:end], data[end:]
        n = lines.count(b"\n")
        self.lines_read += n
        if lines.count(ALLOWED) == n:                       # only allowed decisions: the usual batch
            before.extend(lines.rsplit(b"\n", CONTEXT + 1)[-CONTEXT - 1:-1])
            return rest
        for line in lines.split(b"\n")[:-1]:
            if ALLOWED in line:
                before.append(line)
                continue
            while before:
                self.dispatch(before.popleft())
            self.dispatch(line)
        return rest

    def dispatch(self, line: bytes) -> None:
        """One line of Zenoh's log to every reader; on to the real stdout if none takes it."""
        taken = False
        for r in self.readers:
            taken = bool(r.feed(line)) or taken
        if not taken and self._out is not None and ALLOWED not in line:
            try:
                os.write(self._out, line + b"\n")
            except OSError:
                pass

    def stop(self, timeout_s: float = 1.0) -> None:
        """The pipe ends (fd 1 to /dev/null: Zenoh's later lines go nowhere) and the thread
        with it, its last lines handed on first. Idempotent."""
        th, self._thread = self._thread, None
        if th is None:
            return
        null = os.open(os.devnull, os.O_WRONLY)
        os.dup2(null, self.fd)
        os.close(null)
        th.join(timeout_s)
        if self._out is not None and not th.is_alive():    # (else its fd is still in use)
            os.close(self._out)
            self._out = None


def _roomy(fd: int) -> None:
    """A pipe as large as the host allows (Linux F_SETPIPE_SZ, up to 1 MB; default 64 kB, a few
    steps of trace lines): Zenoh writes its log from the threads that route the run's messages,
    so a full pipe - the reader asleep or descheduled on a loaded host - stalls the routing."""
    try:
        import fcntl
        with open("/proc/sys/fs/pipe-max-size") as f:
            size = min(int(f.read()), 1 << 20)
        fcntl.fcntl(fd, getattr(fcntl, "F_SETPIPE_SZ", 1031), size)
    except (OSError, ValueError):
        pass



_LOG: ZenohLog | None = None


def reader() -> ZenohLog:
    """The process's one reader of Zenoh's log."""
    global _LOG
    if _LOG is None:
        _LOG = ZenohLog()
    return _LOG


def stop(timeout_s: float = 1.0) -> None:
    """Stop the reader, if one was started (once the hub's session is closed)."""
    if _LOG is not None:
        _LOG.stop(timeout_s)


def lines_read() -> int:
    """The lines of Zenoh's log this process's reader has read (0: none started)."""
    return _LOG.lines_read if _LOG is not None else 0
