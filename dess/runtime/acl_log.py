"""What the hub's access control dropped, counted from Zenoh's own log.

zenoh-python 1.x exposes no ACL counter (1.10.2: no ``stats`` feature in the wheel). What there
is: Zenoh's interceptors (in the order rate limit, ACL, qos, size limit) trace under the target
``zenoh::net::routing::interceptor`` - ``Msg intercepted!`` for each message one of them drops;
the rate limit (downsampling) first ``Message dropped by the downsampling interceptor:
Push(<key>) from:<face>``; the ACL (``...::access_control``) every decision, allowed ones too -
``<zid> on Interface(lo)+Username(agent-4)+Transport(Tcp)+<zid> is unauthorized to Put
(ingress) on <key>`` or ``is authorized to`` (``Using cached result: <zid> is ...`` later, and a
table "caching permissions for ..." the first time a key is seen, which are not attempts); the
size limit (low-pass filter) nothing of its own, so dess's hub config adds a qos rule that
changes nothing and matches a put whose payload is over the limit: ``Overwriting QoS for Put``
just before its drop (:func:`dess.runtime.access.limits`). ``zenoh.init_log_from_env_or``
sends these lines to the process's stdout (file descriptor 1), not to Python's ``logging``.

:class:`AclDenials` (for the hub's process, before its session opens) adds itself to the
process's one reader of Zenoh's log (:mod:`dess.runtime.zenoh_log`, shared with
:class:`dess.runtime.hub_log.Refusals`) and counts: a ``Msg intercepted!`` line is one dropped
message, told by the line of its Zenoh thread just before it (within :data:`_NEAR_S`): a rate
line (``rate_limited``, per key and identity: the sender's zid seen on an ACL decision, or
``unknown``; the rate limit acts before the ACL, so the key's owner is not necessarily the
sender), the size mark or an allowed ingress decision (``oversized``), an ``unauthorized``
decision (``total``: the ACL). Two levels of detail (:data:`DETAILS`):

* ``"drops"``, the default: the ACL's decisions are not traced, so a drop with no rate line or
  size mark before it is an ACL drop of unknown sender (``total``; a put whose payload and
  attachment, not its payload alone, exceed the size limit is counted there too, and the hub
  withholding a declaration from a client, and every oversized put at a hub whose config has no
  size mark: one written before dess 2026-12-22); oversized payloads are counted without their
  sender, the rate limit's drops by key with the sender ``unknown``. A run without drops makes
  Zenoh write no line for the counts (only a few DEBUG lines per session): the counting costs
  nothing the host's noise lets one measure (``benchmarks/bench_rejects.py --acl``, four sets of
  lockstep pairs: the hub's CPU per step -4.4 to +4.4 % counted against not; docs/performance.md).
* ``"identities"`` (``--count-acl-drops``): every decision is traced too, so each ACL drop is
  told by identity (``Username(...)``, or its zid seen on an earlier line), action and flow
  (``by_identity``, ``by_action``; egress ones apart: ``withheld_egress``) and each oversized
  payload by identity and key. Zenoh then formats one line per message it routes and per
  client it goes to (allowed ones too, in its own threads): 73 lines of about 240 bytes per
  default lockstep step; the reader takes them in 20-ms batches and drops a batch of allowed
  decisions whole, keeping only those just before another line, and what is left - Zenoh's
  formatting - costs 17-23 % of lockstep steps/s in a quiet window (docs/performance.md).

Refused sessions (a wrong password, an unknown user, no credentials) are logged at DEBUG by
``zenoh_transport::unicast::establishment::accept`` (``UsrPwd extension - Recv OpenSyn.
Invalid password.``, ``... Invalid user.``, ``Recv InitSyn. Expected extension.``): once per
attempt, at both levels; each such line counts one refused session, by reason. On by default in
every hub with access control (``--no-acl-count`` turns it off).
"""
from __future__ import annotations

import collections
import re

TARGET = "zenoh::net::routing::interceptor"
DECISIONS = TARGET + "::access_control"
SESSIONS = "zenoh_transport::unicast::establishment::accept"
_TARGET, _SESSIONS = TARGET.encode(), SESSIONS.encode()
_SIZE_MARK = b"Overwriting QoS for"     # dess.runtime.access.limits' mark of a put over the size limit

# the levels of detail (the RUST_LOG directives each turns on): "drops" (the default) every
# message the hub drops and why (ACL, size, rate; the rate limit's by key), not the ACL's
# decisions; "identities" (--count-acl-drops) also every ACL decision, so each drop is told by
# identity, action and key, at the cost of one line per routed message
DETAILS = {"drops": f"{TARGET}=trace,{DECISIONS}=off,{SESSIONS}=debug",
           "identities": f"{TARGET}=trace,{SESSIONS}=debug"}
DEFAULT_DETAIL = "drops"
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

    def __init__(self, detail: str = DEFAULT_DETAIL):
        if detail not in DETAILS:
            raise ValueError(f"unknown detail {detail!r} (one of {', '.join(DETAILS)})")
        self.detail = detail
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
        self.oversized_unknown = 0                    # size drops of no known identity ("drops")
        self._user_of: dict[bytes, str] = {}
        self._last: dict[bytes, tuple] = {}          # Zenoh thread -> its last decision or drop line

    def start(self) -> "AclDenials":
        """Before the hub's session opens (Zenoh's log is set up here, once per process)."""
        from dess.runtime.zenoh_log import reader
        reader().add(self, DETAILS[self.detail], init_log=True)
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
        if (b"authorized" not in line and b"intercepted" not in line and b"downsampling" not in line
                and _SIZE_MARK not in line):
            return True                                 # other interceptor lines
        line = _ANSI.sub(b"", line)
        th = _THREAD.search(line)
        th = th.group(1) if th else b""
        if b"Msg intercepted" in line:
            self._drop(self._last.pop(th, None), _seconds(line))
            return True
        if _SIZE_MARK in line:                          # a put over the size limit, passed by the
            last = self._last.get(th)                   # ACL (whose decision says who and where)
            if last is None or last[0] != "allowed":
                self._last[th] = ("size", "", "put ingress", "", _seconds(line))
            return True
        m = _RATE.search(line)
        if m is not None:                               # the rate limit: its message's key
            key, zid8 = m.groups()
            key = key.decode(errors="replace")
            who = next((u for z, u in self._user_of.items() if z.startswith(zid8)), None)
            last = self._last.get(th)
            if who is None and last is not None and last[0] == "allowed":
                who = last[1]
            self._last[th] = ("rate", who or "unknown", "", key, _seconds(line))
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
        elif why == "size":
            self.oversized_unknown += 1          # marked over the size limit, no decision line
        elif self.detail == "drops":
            self.total += 1                      # neither rate nor size: the ACL (no decision
        else:                                    # lines at this detail to say whose)
            self.unattributed += 1

    def summary(self) -> dict:
        """The counts (the ``access`` map of the final status, ``acl_drops`` in the summary).
        At detail "drops" ``total`` is every ACL drop - the hub withholding a declaration from
        a client included, and a put whose payload and attachment together, not its payload,
        are over the size limit - and who sent them is not known (no by_identity, by_action,
        withheld_egress)."""
        from dess.runtime import zenoh_log
        oversized = _per_key(self.oversized)
        oversized["total"] += self.oversized_unknown
        out = {"detail": self.detail, "total": self.total,
               "refused_sessions": self.refused,
               "refused_by_reason": dict(sorted(self.refused_by.items())),
               "oversized": oversized, "rate_limited": _per_key(self.rate_limited),
               "unattributed_drops": self.unattributed,
               # its cost: a line per routed message and client at "identities", none in a
               # run without drops at "drops"
               "log_lines": zenoh_log.lines_read()}
        if self.detail == "identities":
            out.update(by_identity=dict(sorted(self.by_identity.items())),
                       by_action=dict(sorted(self.by_action.items())),
                       withheld_egress=dict(sorted(self.withheld.items())))
        return out


def _per_key(d: dict) -> dict:
    """{total, by_identity: {identity: {key: n}}} of the hub's limit drops."""
    by = {w: dict(sorted(c.items())) for w, c in sorted(d.items()) if c}
    return {"total": sum(sum(c.values()) for c in by.values()), "by_identity": by}


def _seconds(line: bytes):
    """The seconds of the day of a Zenoh log line's timestamp (None: none)."""
    m = _TIME.search(line)
    return None if m is None else int(m.group(1)) * 3600 + int(m.group(2)) * 60 + float(m.group(3))
