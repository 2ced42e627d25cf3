"""The live view (``dess view``, ``dess run --live``): a Foxglove WebSocket server of a run.

Live, the view is an observer of the run: a Zenoh client with the read-only ``observer``
identity (:mod:`dess.runtime.access`) that subscribes to ``dess/<run>/**``, asks the plant for
its configuration, and serves what it hears through :class:`dess.log.foxglove.View` on a
foxglove-sdk WebSocket server. It can never slow the plant: its Zenoh callback only appends
the sample to a bounded queue (the oldest dropped, and counted, if the view falls behind), and
the server keeps a bounded backlog per viewer (the oldest data dropped for a slow viewer; a
viewer that stops reading is disconnected by the server, never waited for).

From a log (``dess view LOG``) the recorded messages are served in simulated-time order at a
chosen rate (simulated seconds per wall second).

The server binds to loopback unless told otherwise: another address needs ``allow_remote``.
"""
from __future__ import annotations

import collections
import ipaddress
import socket
import sys
import threading
import time
from dataclasses import dataclass

from dess.config.errors import UsageError
from dess.runtime.process import SignalSafeEvent

DEFAULT_PORT = 8765
QUEUE_MAX = 50_000                  # samples the view may fall behind before it drops the oldest
BACKLOG = 1024                      # per viewer: messages buffered before the oldest is dropped
DONE_GRACE_S = 1.0                  # after the plant's done: serve the last messages, then exit
CONFIG_EVERY_S = 0.5


def check_bind(host: str, allow_remote: bool, flag: str = "--live-allow-remote") -> str:
    """``host`` if the server may bind there: loopback always, anything else only with
    ``allow_remote``; UsageError (one line) otherwise."""
    try:
        addrs = {ai[4][0] for ai in socket.getaddrinfo(host, None)}
    except (socket.gaierror, UnicodeError) as e:
        raise UsageError(f"--live-host {host!r}: not an address or host name here ({e})") from None
    loop = all(ipaddress.ip_address(a.split("%")[0]).is_loopback for a in addrs)
    if not loop and not allow_remote:
        raise UsageError(f"the live view binds to loopback only; {host} is reachable from other "
                         f"machines: give {flag} to serve it there")
    return host


def check_port(port) -> int:
    try:
        p = int(port)
    except (TypeError, ValueError):
        raise UsageError(f"live view port must be an integer 0..65535, got {port!r}") from None
    if not 0 <= p <= 65535:
        raise UsageError(f"live view port must be 0..65535, got {p}")
    return p


@dataclass(frozen=True)
class ServeOptions:
    host: str = "127.0.0.1"
    port: int = DEFAULT_PORT
    allow_remote: bool = False
    ready_file: str | None = None       # written once the server listens: {"port": ...}


def start_server(ctx, opts: ServeOptions, name: str, listener=None):
    """The foxglove-sdk WebSocket server on ``ctx``; UsageError if the port is taken."""
    import foxglove
    check_bind(opts.host, opts.allow_remote)
    try:
        return foxglove.start_server(name=name, host=opts.host, port=opts.port, context=ctx,
                                     message_backlog_size=BACKLOG, server_listener=listener)
    except Exception as e:              # noqa: BLE001 - the SDK raises its own error types
        raise UsageError(f"cannot serve the live view on {opts.host}:{opts.port}: {e}") from None


def _announce(opts: ServeOptions, server, what: str) -> None:
    url = f"ws://{opts.host}:{server.port}"
    sys.stderr.write(f"dess view: {what} at {url} (Foxglove: Open connection -> Foxglove "
                     f"WebSocket -> {url}; layout docs/foxglove_layout.json)\n")
    sys.stderr.flush()
    if opts.ready_file:
        from dess.runtime.process import write_ready_file
        write_ready_file(opts.ready_file, {"port": server.port, "host": opts.host, "url": url})


# --------------------------------------------------------------------------- a live run

class LiveView:
    """The observer role on an open session (:func:`dess.runtime.process.run_process`)."""

    def __init__(self, session, stop, run: str, opts: ServeOptions, exit_after_done: bool = True):
        import foxglove
        from dess.log.foxglove import View
        from dess.runtime import wire
        self.session, self.stop, self.run, self.opts = session, stop, run, opts
        self.exit_after_done = exit_after_done
        self.q: collections.deque = collections.deque(maxlen=QUEUE_MAX)
        self.dropped = 0
        self.wakeup = SignalSafeEvent()         # set by the stop flag's signal handler
        self.ctx = foxglove.Context()
        self.view = View(self.ctx, run)
        self.config_key = wire.config_key(run)
        self.status_key = wire.status_key(run)
        self.have_config = False
        self.replies: collections.deque = collections.deque()
        self.asked = 0.0
        self.done_at: float | None = None
        self.server = start_server(self.ctx, opts, f"dess {run}")
        self.sub = session.declare_subscriber(wire.all_keys(run), self._on_sample)
        _announce(opts, self.server, f"serving run {run} live")

    def _on_sample(self, sample) -> None:
        # Zenoh's thread: append and return (never block the session)
        if len(self.q) == QUEUE_MAX:
            self.dropped += 1
        self.q.append((str(sample.key_expr), sample.payload.to_bytes()))
        self.wakeup.set()

    def wake(self) -> None:
        self.wakeup.set()

    def _ask_config(self, now: float) -> None:
        while self.replies:
            r = self.replies.popleft()
            if not self.have_config and r.ok is not None:
                self._take(self.config_key, r.ok.payload.to_bytes())
        if not self.have_config and now - self.asked >= CONFIG_EVERY_S:
            self.asked = now
            try:
                self.session.get(self.config_key, self.replies.append, timeout=CONFIG_EVERY_S)
            except Exception:           # noqa: BLE001 - a closing session: next time
                pass

    def _take(self, key: str, payload: bytes) -> None:
        if key == self.config_key:
            if self.have_config:
                return
            self.have_config = True
            self._prepare(payload)
        self.view.offer(key, payload)
        if key == self.status_key and self.done_at is None:
            try:
                from dess.runtime import wire
                if wire.decode_key(key, payload, run=self.run)[2].get("done"):
                    self.done_at = time.monotonic()
            except Exception:           # noqa: BLE001 - rejected: the view said so
                pass

    def _prepare(self, payload: bytes) -> None:
        """Declare every channel of the run once its configuration is known (before step 0),
        so a viewer already connected subscribes before the first measurement."""
        from dess.runtime import wire
        try:
            msg = wire.decode_key(self.config_key, payload, run=self.run)[2]
            ids = [int(i) for i in (msg.get("options") or {}).get("agents") or ()]
            if not ids:
                ids = list(range(1, int((msg.get("graph") or {}).get("agents") or 0) + 1))
        except Exception:               # noqa: BLE001 - rejected: offer() says so
            return
        self.view.n = max(ids) if ids else None
        keys = [wire.status_key(self.run), *(wire.meas_key(self.run, i) for i in ids),
                *(wire.setpoint_key(self.run, i) for i in ids)]
        self.view.prepare(keys, ids)

    def serve(self) -> dict:
        while not self.stop:
            now = time.monotonic()
            self._ask_config(now)
            n = 0
            while self.q and n < 2000:
                key, payload = self.q.popleft()
                self._take(key, payload)
                n += 1
            if self.exit_after_done and self.done_at is not None and now - self.done_at > DONE_GRACE_S:
                break
            if not self.q:
                self.wakeup.wait(0.05)
                self.wakeup.clear()
        return {"run": self.run, "dropped": self.dropped, **self.view.counts}

    def close(self) -> None:
        try:
            self.sub.undeclare()
        except Exception:               # noqa: BLE001
            pass
        try:
            self.server.stop()
        except Exception:               # noqa: BLE001
            pass


def view_run(transport, run: str, opts: ServeOptions, exit_after_done: bool = True) -> dict:
    """Serve run ``run`` live until it is done (or SIGINT / SIGTERM)."""
    from dess.runtime.process import run_process
    return run_process(transport, lambda s, stop: LiveView(s, stop, run, opts, exit_after_done))


# --------------------------------------------------------------------------- a recorded log

def _first_subscriber():
    """A foxglove ServerListener that notes the first subscription (``.event``)."""
    from foxglove.websocket import ServerListener

    class FirstSubscriber(ServerListener):
        def __init__(self):
            self.event = threading.Event()

        def on_subscribe(self, client, channel) -> None:
            self.event.set()
    return FirstSubscriber()


SETTLE_S = 0.3              # after the first subscription: the viewer's others arrive
FLUSH_S = 1.0               # before a non-lingering view stops: its last messages go out


def view_log(log, opts: ServeOptions, rate: float = 1.0, run: str | None = None,
             linger: bool = True, stop=None, wait_viewer_s: float = 0.0) -> dict:
    """Serve a recorded run: its messages in simulated-time order, ``rate`` simulated seconds
    per wall second (0: as fast as possible), once a viewer has subscribed (at most
    ``wait_viewer_s`` of waiting); then keep serving (``linger``) until stopped."""
    import foxglove
    from dess.log.foxglove import sim_order, view_for_log
    from dess.runtime.process import StopFlag
    if not (rate >= 0 and rate < float("inf")):
        raise UsageError(f"--rate must be >= 0 (simulated s per wall s; 0: as fast as possible), got {rate}")
    stop = stop if stop is not None else StopFlag()
    ctx = foxglove.Context()
    view, run = view_for_log(ctx, log, run)
    msgs = sim_order(log, run)
    first_sub = _first_subscriber()
    server = start_server(ctx, opts, f"dess {run} (log)", listener=first_sub)
    try:
        pace = f"at {rate:g}x" if rate > 0 else "as fast as possible (--rate 0)"    # not "at 0x"
        _announce(opts, server, f"serving {log.path} (run {run}) {pace}")
        if wait_viewer_s > 0:
            t_end = time.monotonic() + wait_viewer_s
            while not first_sub.event.wait(0.1) and not stop and time.monotonic() < t_end:
                pass
            if first_sub.event.is_set():
                stop.event.wait(SETTLE_S)
        t0 = time.monotonic()
        first = msgs[0][0] if msgs else 0
        for pub_ns, _n, topic, payload in msgs:
            if stop:
                break
            if rate > 0:
                due = t0 + (pub_ns - first) / 1e9 / rate
                wait = due - time.monotonic()
                if wait > 0 and stop.event.wait(wait):
                    break
            view.offer(topic, payload)
        if not linger and not stop:
            stop.event.wait(FLUSH_S)            # the server's queues reach the viewers first
        sys.stderr.write(f"dess view: {len(msgs)} messages served"
                         + ("; serving until interrupted (Ctrl-C)\n" if linger and not stop else "\n"))
        sys.stderr.flush()
        while linger and not stop:
            stop.event.wait(0.5)
    finally:
        server.stop()
        if hasattr(stop, "restore"):
            stop.restore()
    return {"run": run, "messages": len(msgs), **view.counts}
