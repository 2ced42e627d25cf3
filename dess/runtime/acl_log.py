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

So :class:`AclDenials` (for the hub's process, before its session opens) adds itself to the
process's one reader of Zenoh's log (:mod:`dess.runtime.zenoh_log`, shared with
:class:`dess.runtime.hub_log.Refusals`), turns on TRACE for the interceptor target only, and
counts: a ``Msg intercepted!`` line is one dropped message, attributed to the last decision line
of the same Zenoh thread (identity from ``Username(...)``, or from its zid seen on an earlier
line) and its action and flow.

Refused sessions (a wrong password, an unknown user, no credentials) are logged at DEBUG by
``zenoh_transport::unicast::establishment::accept`` (``UsrPwd extension - Recv OpenSyn.
Invalid password.``, ``... Invalid user.``, ``Recv InitSyn. Expected extension.``): once per
attempt, so that target is on too and each such line counts one refused session, by reason.

The cost: Zenoh formats one trace line per message the hub routes (allowed ones too, in its
own threads); the allowed decisions - nearly every line - are thrown away by the reader's
``grep -v`` child process between the pipe and Python, so Python's reader (and the GIL the
plant's loop needs) only sees denials, drops and refusals. That makes it cheap enough to be on by default
in every hub with access control (``benchmarks/bench_rejects.py --acl`` measures it).
"""
from __future__ import annotations

import collections
import re

TARGET = "zenoh::net::routing::interceptor"
SESSIONS = "zenoh_transport::unicast::establishment::accept"
_TARGET, _SESSIONS = TARGET.encode(), SESSIONS.encode()
_REFUSED = re.compile(rb"UsrPwd extension - (.*?)(?: at /|$)")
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
        self.withheld: collections.Counter = collections.Counter()   # egress, by action
        self.refused = 0                              # sessions the hub refused
        self.refused_by: collections.Counter = collections.Counter()
        self._user_of: dict[bytes, str] = {}
        self._last: dict[bytes, tuple] = {}          # Zenoh thread -> its last denial

    def start(self) -> "AclDenials":
        """Before the hub's session opens (Zenoh's log is set up here, once per process)."""
        from dess.runtime.zenoh_log import reader
        reader().add(self, f"{TARGET}=trace,{SESSIONS}=debug", init_log=True)
        return self

    def feed(self, line: bytes) -> bool:
        """One line of Zenoh's log; whether it is of this reader's targets."""
        self.lines += 1
        if _SESSIONS in line:
            m = _REFUSED.search(_ANSI.sub(b"", line))
            if m:                                       # a session the hub refused
                self.refused += 1
                self.refused_by[m.group(1).decode(errors="replace").strip()] += 1
            return True                                 # (hub_log.Refusals reads it too)
        if _TARGET not in line:
            return False                                # someone else's log
        if b"unauthorized" not in line and b"intercepted" not in line:
            return True                                 # the common case: allowed
        line = _ANSI.sub(b"", line)
        th = _THREAD.search(line)
        th = th.group(1) if th else b""
        if b"Msg intercepted" in line:
            who, action = self._last.get(th, ("unknown", "unknown"))
            if action.endswith(" egress"):      # the hub withholding (e.g. another's
                self.withheld[action] += 1      # declaration): not an attempt of the client
                return True
            self.total += 1
            self.by_identity[who] += 1
            self.by_action[action] += 1
            return True
        m = _DECISION.search(line)
        if m is None:
            return True
        zid, subject, action, flow, _key = m.groups()
        if subject:
            u = _USER.search(subject)
            if u:
                self._user_of[zid] = u.group(1).decode(errors="replace")
        who = self._user_of.get(zid, "unknown")
        act = action.decode().strip().lower().replace(" ", "_").replace("/", "_")
        self._last[th] = (who, f"{act} {flow.decode()}")
        return True

    def summary(self) -> dict:
        return {"total": self.total, "by_identity": dict(sorted(self.by_identity.items())),
                "by_action": dict(sorted(self.by_action.items())),
                "withheld_egress": dict(sorted(self.withheld.items())),
                "refused_sessions": self.refused,
                "refused_by_reason": dict(sorted(self.refused_by.items()))}
