"""The hub's line per refused client, from Zenoh's own log.

zenoh-python 1.x has no callback for a refused session; what there is (measured with 1.10.2),
all in the accepting (``acc-*``) thread of the hub:

- ``zenoh_link_tcp::unicast`` (DEBUG): ``Accepted TCP connection on <listen>: <peer addr>``;
  ``zenoh_link_tls::unicast`` (DEBUG): ``Accepted TLS connection on <listen>: <peer addr>.
  Common Name: <cn>.`` - who is connecting;
- ``zenoh_transport::unicast::establishment::accept`` (DEBUG): ``UsrPwd extension - Recv
  OpenSyn. Invalid password.`` (or ``Invalid user.``), the handshake refused after that
  connection; ``New transport link accepted ...`` when it is not;
- ``zenoh_link_tls::unicast`` (WARN): ``invalid peer certificate: BadSignature`` (another CA),
  a certificate refused during the TLS handshake - no peer address is logged with it.

:class:`Refusals` (for the hub's process, before its session opens) adds itself to the process's
one reader of Zenoh's log (:mod:`dess.runtime.zenoh_log`, shared with
:class:`dess.runtime.acl_log.AclDenials`), turns these targets on, and writes
``<prefix>: refused a client from <addr> (certificate <cn>): <why>`` on stderr for each.
A handful of lines per connection attempt: always on.
"""
from __future__ import annotations

import re
import sys

TARGETS = ("zenoh_link_tcp::unicast=debug", "zenoh_link_tls::unicast=debug",
           "zenoh_transport::unicast::establishment::accept=debug")
_ANSI = re.compile(r"\x1b\[[0-9;]*m")
_THREAD = re.compile(r"ThreadId\((\d+)\)")
_ACCEPTED = re.compile(r"Accepted (TCP|TLS) connection on \S+: (\S+?)\.?(?: Common Name: "
                       r"([^.\s]+)\.?)?$")
_ACCEPT_TARGET = "zenoh_transport::unicast::establishment::accept:"
_TLS_TARGET = "zenoh_link_tls::unicast:"


class Refusals:
    """Writes one line per refused client on stderr; ``lines``: those written."""

    def __init__(self, prefix: str = "dess router"):
        self.prefix = prefix
        self.lines: list[str] = []
        self._who: dict[str, str] = {}          # Zenoh thread -> its last accepted peer

    def start(self, init_log: bool = True) -> "Refusals":
        """Before the hub's session opens; ``init_log=False`` when another reader (AclDenials)
        starts after this one and initialises Zenoh's log (once per process)."""
        from dess.runtime.zenoh_log import reader
        reader().add(self, ",".join(TARGETS), init_log)
        return self

    def feed(self, raw: bytes) -> bool:
        """One line of Zenoh's log; whether it is of this reader's targets."""
        line = _ANSI.sub("", raw.decode("utf-8", "replace"))
        tls = _TLS_TARGET in line
        if not (tls or _ACCEPT_TARGET in line or "zenoh_link_tcp::unicast:" in line):
            return False                               # someone else's log
        th = _THREAD.search(line)
        th = th.group(1) if th else ""
        msg = line
        for target in (_ACCEPT_TARGET, _TLS_TARGET, "zenoh_link_tcp::unicast:"):
            if target in line:
                msg = line.split(target, 1)[1]
                msg = re.split(r" at /\S+", msg)[0].strip()
        m = _ACCEPTED.search(msg)
        if m:
            proto, addr, cn = m.groups()
            self._who[th] = f"{addr}" + (f" (certificate {cn})" if cn else "")
            return True
        if "New transport link accepted" in msg or (tls and " WARN " not in line):
            return True
        why = msg.replace("UsrPwd extension - Recv OpenSyn. ", "")
        why = why.split(" Hint:")[0].rstrip(".")       # Zenoh's hint is about file limits
        if "early eof" in why or "close_notify" in why:
            why = "closed the connection before the handshake (a port probe?)"
        who = self._who.pop(th, None) if not tls else None
        if tls and "received fatal alert" in why:      # the client refused the hub
            text = (f"{self.prefix}: a client refused the hub's certificate ({why[:120]}): "
                    f"it trusts another CA, or connected to a name the certificate lacks")
        else:
            text = (f"{self.prefix}: refused a client" + (f" from {who}" if who else
                                                             " (TLS handshake)" if tls else "")
                    + f": {why[:200]}")
        self.lines.append(text)
        sys.stderr.write(text + "\n")
        sys.stderr.flush()
        return True
