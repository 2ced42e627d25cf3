"""The hub's one reader of Zenoh's own log (the process's file descriptor 1).

zenoh-python 1.x sends Zenoh's log (``zenoh.init_log_from_env_or``, set up once per process)
through Rust's ``tracing`` formatter to file descriptor 1, not to Python's ``logging``. What a
hub learns only from that log has two readers: :class:`dess.runtime.hub_log.Refusals` (a line
per refused client) and :class:`dess.runtime.acl_log.AclDenials` (the ACL's drops, counted).
:func:`reader` is the process's one :class:`ZenohLog` they both :meth:`ZenohLog.add`
themselves to, before the hub's session opens: fd 1 goes into a pipe (Python's own
``sys.stdout`` keeps the real one) through a ``grep -v`` child that drops the ACL's allowed
decisions (nearly every line, when the ACL's trace is on; it keeps the few just before another
line) before Python sees them; one thread
reads the pipe and hands each line to every reader's ``feed`` (True: the line was its
target's); a line no reader takes (a user's own ``RUST_LOG``) goes on to the real stdout.

:func:`stop` (once the session is closed; also at exit, before the interpreter finalises)
points fd 1 at /dev/null, so the pipe ends, and joins the thread: no reader thread is left to
take the GIL of a finalising interpreter.
"""
from __future__ import annotations

import os
import sys
import threading

ALLOWED = b" is authorized to "       # an ACL decision that allows: dropped before Python
_CONTEXT = "8"      # allowed lines kept before each other line (the decision before a size or rate
                    # drop, dess.runtime.acl_log; other threads' lines interleave)


class ZenohLog:
    """fd 1 into a pipe read by one thread, each line handed to the readers (module docstring)."""

    def __init__(self, fd: int = 1):
        self.fd = fd                             # where Zenoh writes its log
        self.readers: list = []
        self._out: int | None = None            # the real stdout
        self._filter = None                      # the grep child
        self._thread: threading.Thread | None = None
        self._targets: list[str] = []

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
        if init_log:
            import zenoh
            zenoh.init_log_from_env_or("error")

    def _open(self) -> None:
        import atexit
        import shutil
        import subprocess
        r, w = os.pipe()
        _roomy(w)
        real = os.dup(self.fd)
        if self.fd == 1:
            sys.stdout.flush()
        grep = shutil.which("grep")
        if grep:                        # the allowed decisions never reach Python
            self._filter = subprocess.Popen(
                [grep, "--line-buffered", "-avF", "-B", _CONTEXT, "--no-group-separator", ALLOWED.decode()],
                stdin=subprocess.PIPE, stdout=w, stderr=subprocess.DEVNULL, close_fds=True,
                start_new_session=True)
            os.close(w)
            _roomy(self._filter.stdin.fileno())
            w = os.dup(self._filter.stdin.fileno())
            self._filter.stdin.close()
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
        buf = b""
        try:
            while True:
                try:
                    chunk = os.read(fd, 1 << 16)
                except OSError:
                    return
                if not chunk:
                    if buf:
                        self.dispatch(buf)
                    return
                buf += chunk
                *lines, buf = buf.split(b"\n")
                for line in lines:
                    self.dispatch(line)
        finally:
            os.close(fd)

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
        if self._filter is not None:
            try:
                self._filter.wait(timeout_s)
            except Exception:
                pass
        if self._out is not None and not th.is_alive():    # (else its fd is still in use)
            os.close(self._out)
            self._out = None


def _roomy(fd: int) -> None:
    """A pipe as large as the host allows (Linux F_SETPIPE_SZ, up to 1 MB; default 64 kB, a few
    steps of trace lines): Zenoh writes its log from the threads that route the run's messages,
    so a full pipe - grep or the reader descheduled on a loaded host - stalls the routing."""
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
