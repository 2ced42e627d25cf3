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

The hub's per-identity limits (dess.runtime.access.limits) drop messages too, and each such drop
is also a ``Msg intercepted!`` line, but after an *allowed* decision: the rate limit
(downsampling) first logs ``Message dropped by the downsampling interceptor: Push(<key>)
from:<face>``; the size limit (low-pass filter) logs nothing of its own (measured: 100-kB and
10-MB puts of an authorised agent give ``... Username(agent-2) ... is authorized to Put
(ingress) on <key>`` then ``Msg intercepted!`` in the same thread). So a drop is attributed by
the line of its thread just before it: an ``unauthorized`` decision (the ACL), a downsampling
line (``rate_limited``), an allowed ingress decision (``oversized``: over SIZE_LIMIT), each
per identity and key; with none of these (or one older than :data:`_NEAR_S`), ``unattributed``.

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

The cost: Zenoh formats one trace line per message the hub routes and per client it goes to
(allowed ones too, in its own threads): measured in a default lockstep ``dess run`` (IEEE 39, ten
agents and the recorder), 73 lines per step of about 240 bytes each (ANSI colours off: 265 with them).
The process's one reader (:mod:`dess.runtime.zenoh_log`) takes them in batches every 20 ms (so
Zenoh's writes never wake it) and drops a batch of allowed decisions whole, keeping only the few
allowed lines just before another line (the decision before a size or rate drop), so the readers
here only see denials, drops and refusals. Measured with ``benchmarks/bench_rejects.py --acl``
(docs/performance.md): what is left is Zenoh's formatting and writing of those lines, about
+0.5 ms of the hub's CPU per lockstep step and 17-23 % of lockstep steps/s in a quiet window - more
than the 5 % asked for;
zenoh 1.10.2 has no counter for its ACL and logs the allowed decisions at the level of the
denials. On by default in every hub with access control (``--no-acl-count`` turns it off).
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
_DECISION = re.compile(rb"(?:Using cached result: )?([0-9a-f]+)(?: on (\S+))? is (un)?authorized "
                       rb"to ([A-Za-z/ ]+?) \((ingress|egress)\) on (\S+)")
_RATE = re.compile(rb"Message dropped by the downsampling interceptor: \w+\((\S+?)\) from:\S*?/([0-9a-f]+):")
_TIME = re.compile(rb"T(\d\d):(\d\d):(\d\d(?:\.\d+)?)Z")
_NEAR_S = 0.5       # a drop's decision line is this close to it (measured: 57 us to 1.4 ms; a loaded host)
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
        # the hub's per-identity limits: identity -> key -> messages dropped
        self.oversized: dict[str, collections.Counter] = collections.defaultdict(collections.Counter)
        self.rate_limited: dict[str, collections.Counter] = collections.defaultdict(collections.Counter)
        self.unattributed = 0                         # a drop with no line to tell why
        self._user_of: dict[bytes, str] = {}
        self._last: dict[bytes, tuple] = {}          # Zenoh thread -> its last decision or drop line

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
        if b"authorized" not in line and b"intercepted" not in line and b"downsampling" not in line:
            return True                                 # other interceptor lines
        line = _ANSI.sub(b"", line)
        th = _THREAD.search(line)
        th = th.group(1) if th else b""
        if b"Msg intercepted" in line:
            self._drop(self._last.pop(th, None), _seconds(line))
            return True
        m = _RATE.search(line)
        if m is not None:                               # the rate limit: its message's key
            key, zid8 = m.groups()
            who = next((u for z, u in self._user_of.items() if z.startswith(zid8)), None)
            last = self._last.get(th)
            if who is None and last is not None and last[0] == "allowed":
                who = last[1]
            self._last[th] = ("rate", who or "unknown", "", key.decode(errors="replace"), _seconds(line))
            return True
        m = _DECISION.search(line)
        if m is None:
            return True
        zid, subject, un, action, flow, key = m.groups()
        if subject:
            u = _USER.search(subject)
            if u:
                self._user_of[zid] = u.group(1).decode(errors="replace")
        who = self._user_of.get(zid, "unknown")
        act = action.decode().strip().lower().replace(" ", "_").replace("/", "_")
        self._last[th] = ("denied" if un else "allowed", who, f"{act} {flow.decode()}",
                          key.decode(errors="replace"), _seconds(line))
        return True

    def _drop(self, last, t) -> None:
        """One ``Msg intercepted!``: ``last`` is its thread's line before it (None: none)."""
        if last is not None and last[4] is not None and t is not None and abs(t - last[4]) > _NEAR_S:
            last = None                          # a line of an earlier message: not this one's
        why, who, action, key = last[:4] if last is not None else ("", "unknown", "unknown", "")
        if why == "denied":
            if action.endswith(" egress"):      # the hub withholding (e.g. another's
                self.withheld[action] += 1      # declaration): not an attempt of the client
                return
            self.total += 1
            self.by_identity[who] += 1
            self.by_action[action] += 1
        elif why == "rate":
            self.rate_limited[who][key] += 1
        elif why == "allowed" and action.endswith(" ingress"):
            self.oversized[who][key] += 1        # allowed, then dropped: the size limit
        else:
            self.unattributed += 1

    def summary(self) -> dict:
        return {"total": self.total, "by_identity": dict(sorted(self.by_identity.items())),
                "by_action": dict(sorted(self.by_action.items())),
                "withheld_egress": dict(sorted(self.withheld.items())),
                "refused_sessions": self.refused,
                "refused_by_reason": dict(sorted(self.refused_by.items())),
                "oversized": _per_key(self.oversized), "rate_limited": _per_key(self.rate_limited),
                "unattributed_drops": self.unattributed}


def _per_key(d: dict) -> dict:
    """{total, by_identity: {identity: {key: n}}} of the hub's limit drops."""
    by = {w: dict(sorted(c.items())) for w, c in sorted(d.items()) if c}
    return {"total": sum(sum(c.values()) for c in by.values()), "by_identity": by}


def _seconds(line: bytes):
    """The seconds of the day of a Zenoh log line's timestamp (None: none)."""
    m = _TIME.search(line)
    return None if m is None else int(m.group(1)) * 3600 + int(m.group(2)) * 60 + float(m.group(3))
