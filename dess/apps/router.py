"""The hub process of ``dess router`` (:mod:`dess.commands.runtime` parses its options): a Python
Zenoh session in router mode that holds the user dictionary and the access control rules of
its ``--access`` file, logs each refused client (who and why), answers what it enforces and
has refused on ``hub/security`` and, with access control, counts what its ACL drops (printed
at exit)."""
from __future__ import annotations

import json
import os
import sys
import time

from dess.runtime.process import StopFlag, write_ready_file


def serve(t, ready_file: str | None = None, count_acl: bool = True,
          duration_s: float | None = None, acl_detail: str = "drops") -> int:
    """Route over TransportOptions ``t`` (listen endpoints given) until SIGINT/SIGTERM or
    ``duration_s``; 0."""
    from dess.runtime.transport import open_session
    connect, listen = list(t.connect), list(t.listen)
    t0 = time.monotonic()
    stop = StopFlag()
    denials = None
    if t.access:                               # one line per refused client, who and why
        from dess.runtime.hub_log import Refusals
        Refusals().start(init_log=not count_acl)
    if count_acl and t.access:
        from dess.runtime.acl_log import AclDenials
        denials = AclDenials(acl_detail).start()         # before the session opens
    session = open_session("router", connect, listen, timeout_s=t.timeout_s, access=t.access)
    qbl = None
    try:
        sec = t.security
        from dess.runtime.access import hub_security_key, hub_security_reply
        qbl = session.declare_queryable(     # what it enforces and has refused, any run
            hub_security_key("*"), lambda q: hub_security_reply(
                q, {**sec, **({"denials": denials.summary()} if denials is not None else {})}))
        how = ("WITHOUT authentication (--insecure)" if sec["insecure"] else
               f"authentication {'on' if sec['dictionary'] else 'OFF'}, access control "
               f"{'on' if sec['acl'] else 'OFF'}")
        sys.stderr.write(f"dess router: listening on {', '.join(listen)}"
                         + (f", connected to {', '.join(connect)}" if connect else "")
                         + f"; {how}\n")
        sys.stderr.flush()
        if ready_file:
            write_ready_file(ready_file, {"pid": os.getpid(), "listen": listen,
                                          "security": sec})
        while not stop:
            stop.event.wait(0.5)
            if duration_s and time.monotonic() - t0 > duration_s:
                break
    finally:
        stop.restore()
        if qbl is not None:
            try:
                qbl.undeclare()
            except Exception:
                pass
        from dess.runtime import zenoh_log
        from dess.runtime.transport import close_session
        close_session(session)                  # bounded; the process's end waits for the rest
        zenoh_log.stop()                        # the reader's last lines counted, then it ends
        if denials is not None:                 # what the ACL dropped, per identity
            sys.stderr.write(f"dess router: ACL drops {json.dumps(denials.summary())}\n")
    return 0
