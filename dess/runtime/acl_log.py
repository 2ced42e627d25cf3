"""What the hub's access control dropped, per identity, counted from Zenoh's own log.

zenoh-python 1.x exposes no ACL counter. What there is (measured with 1.10.2): the ACL
interceptor logs every decision at TRACE level under the target
``zenoh::net::routing::interceptor::access_control`` - ``<zid> on Interface(lo)+Username(agent-4)
+Transport(Tcp)+<zid> is unauthorized to Put (ingress) on <key>``, or ``is authorized to`` for
every allowed message - and ``zenoh::net::routing::interceptor`` logs ``Msg intercepted!`` for each
message it actually drops. The first time a key expression is seen it also logs a table of
every action's decision ("caching permissions for ..."), which are not attempts; a later
decision on that key is ``Using cached result: <zid> is unauthorized to ...`` (the zid only).
``zenoh.init_log_from_env_or`` sends these lines through Rust's ``tracing`` formatter to the
process's stdout (file descriptor 1), not to Python's ``logging``.

So :class:`AclDenials` (for the hub's process, before its session opens) points fd 1 at a pipe
(Python's own ``sys.stdout`` keeps the real one), turns on TRACE for the interceptor target
only, and a thread reads the pipe: a ``Msg intercepted!`` line is one dropped message,
attributed to the last decision line of the same Zenoh thread (identity from
``Username(...)``, or from its zid seen on an earlier line) and its action and flow. Lines of
other targets (a user's own ``RUST_LOG``) are passed on to the real stdout.

The cost: one formatted log line per message the hub routes (allowed ones too), so it is on
only where asked for (``--count-acl-drops``); ``benchmarks/bench_runtime.py`` measures it.
"""
from __future__ import annotations

import collections
import os
import re
import sys
import threading

TARGET = "zenoh::net::routing::interceptor"
_ANSI = re.compile(rb"\x1b\[[0-9;]*m")
_THREAD = re.compile(rb"ThreadId\((\d+)\)")
_DECISION = re.compile(rb"(?:Using cached result: )?([0-9a-f]+)(?: on (\S+))? is unauthorized "
                       rb"to ([A-Za-z/ ]+?) \((ingress|egress)\) on (\S+)")
_USER = re.compile(rb"Username\(([^)]*)\)")


class AclDenials:
    """Counts the hub's ACL drops (see the module docstring); :meth:`summary` any time."""

    def __init__(self):
        self.total = 0
        self.by_identity: collections.Counter = collections.Counter()
        self.by_action: collections.Counter = collections.Counter()
        self.lines = 0
        self._user_of: dict[bytes, str] = {}
        self._last: dict[bytes, tuple] = {}          # Zenoh thread -> its last denial
        self._thread = None
        self._out = None

    def start(self) -> "AclDenials":
        """Before the hub's session opens (Zenoh's log is set up once per process)."""
        import zenoh
        r, w = os.pipe()
        real = os.dup(1)
        sys.stdout.flush()
        os.dup2(w, 1)
        os.close(w)
        self._out = real
        sys.stdout = os.fdopen(os.dup(real), "w", buffering=1)   # print() as before
        user = os.environ.get("RUST_LOG")
        os.environ["RUST_LOG"] = f"{user},{TARGET}=trace" if user else f"{TARGET}=trace"
        zenoh.init_log_from_env_or("error")
        self._thread = threading.Thread(target=self._read, args=(r,), name="acl-log",
                                        daemon=True)
        self._thread.start()
        return self

    def _read(self, fd: int) -> None:
        buf = b""
        while True:
            try:
                chunk = os.read(fd, 1 << 16)
            except OSError:
                return
            if not chunk:
                return
            buf += chunk
            *lines, buf = buf.split(b"\n")
            for line in lines:
                self.feed(line)

    def feed(self, line: bytes) -> None:
        """One line of Zenoh's log."""
        self.lines += 1
        if TARGET.encode() not in line:
            if self._out is not None:                  # someone else's log: pass it on
                os.write(self._out, line + b"\n")
            return
        if b"unauthorized" not in line and b"intercepted" not in line:
            return                                      # the common case: allowed
        line = _ANSI.sub(b"", line)
        th = _THREAD.search(line)
        th = th.group(1) if th else b""
        if b"Msg intercepted" in line:
            who, action = self._last.get(th, ("unknown", "unknown"))
            self.total += 1
            self.by_identity[who] += 1
            self.by_action[action] += 1
            return
        m = _DECISION.search(line)
        if m is None:
            return
        zid, subject, action, flow, _key = m.groups()
        if subject:
            u = _USER.search(subject)
            if u:
                self._user_of[zid] = u.group(1).decode(errors="replace")
        who = self._user_of.get(zid, "unknown")
        act = action.decode().strip().lower().replace(" ", "_").replace("/", "_")
        self._last[th] = (who, f"{act} {flow.decode()}")

    def summary(self) -> dict:
        return {"total": self.total, "by_identity": dict(sorted(self.by_identity.items())),
                "by_action": dict(sorted(self.by_action.items()))}
