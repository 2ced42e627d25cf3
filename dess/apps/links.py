"""The request/confirm client of ``dess links set`` (:mod:`dess.commands.links` parses and
prints): it sends a link change to the plant of a running run on ``dess/<run>/ctl/links`` (the one
key the ``links`` identity may put on), again until the plant confirms it on
``ctl/links/confirmed`` (the plant takes a request id once), and returns the confirmation.
Without an explicit ``--at``, a lockstep change is moved to two steps after the plant's current
step (read from its status); a run that does not answer is a
:class:`~dess.runtime.process.RuntimeFailure` (one line, exit 1)."""
from __future__ import annotations

import collections
import secrets
import time

from dess.runtime.process import RuntimeFailure

RESEND_S = 0.25


class _Inbox:
    """Samples of one subscriber; the callback only queues (bounded: the oldest go first, so
    a flood on one key never blocks the session)."""

    def __init__(self, session, key):
        import zenoh
        self.q = collections.deque(maxlen=4096)
        self.sub = session.declare_subscriber(
            key, zenoh.handlers.Callback(self.q.append, indirect=False))

    def try_recv(self):
        try:
            return self.q.popleft()
        except IndexError:
            return None


def _recv(inbox, until: float, want):
    """The first queued sample for which want(sample) is not None, waiting until ``until``."""
    while time.monotonic() < until:
        smp = inbox.try_recv()
        if smp is None:
            time.sleep(0.002)
            continue
        r = want(smp)
        if r is not None:
            return r
    return None


def request(run: str, changes: list, transport, timeout_s: float, shift: bool):
    """Send ``changes`` (LinkChange) to the plant of ``run`` over ``transport``
    (TransportOptions) and return ``(confirmation, changes)``: the plant's confirmation and the
    changes as sent (``shift``: moved to two steps after the plant's current one in lockstep)."""
    from dess.runtime import wire
    session = transport.open()
    rid = secrets.token_hex(6)
    try:
        sub_links = _Inbox(session, wire.links_key(run, "confirmed"))
        sub_status = _Inbox(session, wire.status_key(run))
        pub = session.declare_publisher(wire.links_key(run))
        until = time.monotonic() + timeout_s
        k, t = 0, 0.0
        if shift:
            def status(smp):
                try:
                    return wire.decode("status", smp.payload.to_bytes(), run=run)
                except wire.WireError:
                    return None
            st = _recv(sub_status, until, status)
            if st is None:
                raise RuntimeFailure(f"no status from the plant of run {run} within "
                                     f"{timeout_s:g} s (is it running, with this --run and "
                                     f"--connect?)")
            while (nxt := sub_status.try_recv()) is not None:      # the newest one
                st = status(nxt) or st
            if st["done"]:
                raise RuntimeFailure(f"run {run} has finished (step {st['k']})")
            k, t = st["k"], st["t"]
            if st.get("mode", "lockstep") != "realtime":
                from dess.config.scenario import Scenario
                Ts = t / k if k > 0 else Scenario().Ts_s
                from dataclasses import replace
                changes = [replace(c, at_s=(k + 2) * Ts) for c in changes]
        msg = {"run": run, "k": int(k), "t": float(t), "origin": "cli", "id": rid,
               "changes": [c.to_dict() for c in changes]}
        payload = wire.encode("links", msg)

        def confirmation(smp):
            try:
                m = wire.decode("links", smp.payload.to_bytes(), run=run)
            except wire.WireError:
                return None
            return m if m.get("origin") == "plant" and m.get("id") == rid else None
        # sent again until the plant confirms (it takes a request id once): a request that
        # goes out before the plant subscribed is not lost
        conf = None
        while conf is None and time.monotonic() < until:
            if pub.matching_status.matching:
                pub.put(payload)
            conf = _recv(sub_links, min(until, time.monotonic() + RESEND_S), confirmation)
        if conf is None:
            raise RuntimeFailure(f"no plant of run {run} confirmed the change within "
                                 f"{timeout_s:g} s (run over, or not running?)")
    finally:
        try:
            session.close()
        except Exception:
            pass
    return conf, changes
