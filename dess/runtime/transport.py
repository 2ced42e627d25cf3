"""Embedded Zenoh configuration: explicit endpoints only, no scouting, fail fast.

Every dess process opens its session through :func:`open_session`. Multicast scouting and
gossip are off, so a process talks only to the endpoints it is given (``--connect``) and
accepts only on the ones it is told to (``--listen``): no stray discovery across runs or
machines. Errors become :class:`dess.config.errors.UsageError` with one clear line: a malformed
endpoint, an unreachable ``--connect`` (after ``timeout_s``, not a hang) or a ``--listen``
port already in use.

Default topology: one hub listens - ``dess router``, or in ``dess run`` the plant process itself
(a router-mode session, so every measurement and setpoint crosses one hop) - and the other
processes are clients of it.
"""
from __future__ import annotations

import json
import socket
from dataclasses import dataclass

from dess.config.errors import UsageError

from dess.runtime.endpoints import DEFAULT_ENDPOINT, DEFAULT_PORT, MODES, parse_endpoint  # noqa: F401 (re-exported)


def split_endpoints(eps, what: str) -> list[str]:
    """Endpoints given as a list, each possibly comma-separated, every one checked
    (:func:`parse_endpoint`: one UsageError line naming it); ``what``: connect or listen."""
    if isinstance(eps, str):
        eps = [eps]
    out = []
    for ep in eps or ():
        for part in str(ep).split(","):
            part = part.strip()
            if part:
                parse_endpoint(part)
                out.append(part)
    return out


def make_config(mode: str | None = "peer", connect=(), listen=(), *, timeout_s: float = 3.0,
                lease_ms: int | None = None, access=None):
    """A ``zenoh.Config``: ``mode``, explicit ``connect`` / ``listen`` endpoints only,
    multicast scouting and gossip off, connect / listen failures fatal after ``timeout_s``.

    ``access``: a Zenoh configuration file (``dess access init``, ``logs/<run>/access/``)
    taken as the base - its identity, ACL, endpoints and mode; ``mode`` / ``connect`` /
    ``listen`` given here replace the file's, and the settings above are applied on top."""
    import zenoh

    if mode is not None and mode not in MODES:
        raise UsageError(f"bad Zenoh mode {mode!r}: use one of {', '.join(MODES)}")
    connect = split_endpoints(connect, "connect")
    listen = split_endpoints(listen, "listen")
    if access is not None:
        from dess.runtime.access import load_access
        c = load_access(access)
    else:
        c = zenoh.Config()
    if mode is not None:
        c.insert_json5("mode", json.dumps(mode))
    c.insert_json5("scouting/multicast/enabled", "false")
    c.insert_json5("scouting/gossip/enabled", "false")
    if connect or access is None:
        c.insert_json5("connect/endpoints", json.dumps(connect))
    if listen or access is None:
        c.insert_json5("listen/endpoints", json.dumps(listen))
    ms = max(1, int(timeout_s * 1000))
    c.insert_json5("connect/timeout_ms", str(ms))
    c.insert_json5("connect/exit_on_failure", "true")
    c.insert_json5("listen/timeout_ms", str(ms))
    c.insert_json5("listen/exit_on_failure", "true")
    # loopback TCP only; the shared-memory transport costs CPU per message here (measured:
    # plant + 10 agents lockstep ~1.5x faster without it)
    c.insert_json5("transport/shared_memory/enabled", "false")
    if lease_ms is not None:  # how fast a frozen (not killed) peer is declared dead
        c.insert_json5("transport/link/tx/lease", str(int(lease_ms)))
        c.insert_json5("transport/link/tx/keep_alive", "4")
    return c


def stream_qos() -> dict:
    """Publisher options of the run's own streams (measurements, setpoints, status, link
    confirmations): never dropped on a congested link (``BLOCK``: a flood from elsewhere in
    the default ``DATA`` priority fills its own queue, not these), one priority above it."""
    import zenoh
    return {"congestion_control": zenoh.CongestionControl.BLOCK,
            "priority": zenoh.Priority.DATA_HIGH}


def port_in_use(host: str, port: int) -> bool:
    """True if a TCP listener could not bind ``host:port`` right now."""
    return bind_problem(host, port) is not None


def bind_problem(host: str, port: int) -> str | None:
    """Why a TCP listener could not bind ``host:port`` right now (None: it could): the port
    taken (:data:`PORT_IN_USE`), or the host not an address of this machine, unknown, or the
    port privileged. Every bind error used to read "already in use"."""
    import errno
    fam = socket.AF_INET6 if ":" in host else socket.AF_INET
    s = socket.socket(fam, socket.SOCK_STREAM)
    try:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind((host, port))
        return None
    except socket.gaierror:
        return f"unknown host {host!r}"
    except OSError as e:
        if e.errno == errno.EADDRNOTAVAIL:
            return f"{host} is not an address of this machine"
        if e.errno == errno.EACCES:
            return f"no permission to listen on port {port} (below 1024 needs root)"
        if e.errno == errno.EADDRINUSE:
            return f"port {port} {PORT_IN_USE}"
        return f"{e.strerror or e}"
    finally:
        s.close()


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port on ``host`` that is free right now (ephemeral range)."""
    s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    try:
        s.bind((host, 0))
        return s.getsockname()[1]
    finally:
        s.close()


PORT_IN_USE = "already in use"         # in every "port taken" message (dess run retries on it)


def check_listen_free(ep: str) -> None:
    """UsageError (one line) if ``ep`` is a TCP (or TLS) endpoint no listener could bind now
    (its port taken, its host not this machine's: :func:`bind_problem`)."""
    proto, host, port = parse_endpoint(ep)
    why = bind_problem(host, port) if proto in ("tcp", "tls") and port else None
    if why:
        raise UsageError(f"cannot listen on {ep}: {why}")


def default_mode(connect, listen, listening: str = "router") -> str:
    """The session mode when none is given: a client when the process only connects, else
    ``listening`` (router for the plant and the agents, peer for the recorder and replay)."""
    return "client" if connect and not listen else listening


def _file_endpoints(conf, key: str) -> list[str]:
    try:
        v = json.loads(conf.get_json(key))
    except Exception:
        return []
    if isinstance(v, dict):              # per-mode lists: not dess's own files
        return []
    return [str(x) for x in v or ()]


@dataclass(frozen=True)
class TransportOptions:
    """How a process opens its Zenoh session: endpoints, mode (None: :func:`default_mode`),
    the connect / listen timeout and the link lease; ``access`` a Zenoh configuration file
    with this process's identity (or the hub's ACL), ``insecure`` the explicit choice of
    running without one."""
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    mode: str | None = None
    timeout_s: float = 3.0
    lease_ms: int | None = None
    listening_mode: str = "router"
    access: str | None = None
    insecure: bool = False

    def __post_init__(self):
        if self.access is not None:           # the file's endpoints and mode, unless given
            from dess.runtime.access import load_access
            conf = load_access(self.access)
            if not self.connect and not self.listen:
                object.__setattr__(self, "connect", tuple(_file_endpoints(
                    conf, "connect/endpoints")))
                object.__setattr__(self, "listen", tuple(_file_endpoints(
                    conf, "listen/endpoints")))
            if self.mode is None:
                try:
                    m = json.loads(conf.get_json("mode"))
                except Exception:
                    m = None
                object.__setattr__(self, "mode", m if m in MODES else None)
        object.__setattr__(self, "connect", tuple(split_endpoints(self.connect, "connect")))
        object.__setattr__(self, "listen", tuple(split_endpoints(self.listen, "listen")))
        if not self.timeout_s > 0:
            raise UsageError("--connect-timeout must be > 0")
        if self.access is not None and self.insecure:
            raise UsageError("give --access FILE or --insecure, not both")

    @property
    def session_mode(self) -> str:
        return self.mode or default_mode(self.connect, self.listen, self.listening_mode)

    @property
    def security(self) -> dict:
        """What the summary says about it: {"auth", "acl", "user"} or {"insecure": True}."""
        if self.access is None:
            return {"insecure": True, "auth": False, "acl": False, "user": None}
        from dess.runtime.access import access_summary, load_access
        return {"insecure": False, **access_summary(load_access(self.access))}

    def require_security(self, what: str) -> None:
        """UsageError unless this listening process has --access or an explicit --insecure."""
        if self.listen and self.access is None and not self.insecure:
            raise UsageError(f"{what} listens on {', '.join(self.listen)} without "
                             f"authentication: give --access FILE (dess access init) or "
                             f"--insecure")

    @property
    def hub(self) -> str | None:
        """The endpoint this process is reached at or reaches the others through."""
        return (list(self.listen) or list(self.connect) or [None])[0]

    def open(self):
        return open_session(self.session_mode, self.connect, self.listen,
                            timeout_s=self.timeout_s, lease_ms=self.lease_ms,
                            access=self.access)


def open_session(mode: str = "client", connect=(), listen=(), *, timeout_s: float = 3.0,
                 lease_ms: int | None = None, access=None):
    """Open a Zenoh session per :func:`make_config`; UsageError (one line) on failure."""
    import zenoh

    connect = split_endpoints(connect, "connect")
    listen = split_endpoints(listen, "listen")
    if mode == "client" and not connect:
        raise UsageError("a Zenoh client needs --connect (e.g. tcp/127.0.0.1:7447)")
    for ep in listen:
        check_listen_free(ep)
    conf = make_config(mode, connect, listen, timeout_s=timeout_s, lease_ms=lease_ms,
                       access=access)
    try:
        return zenoh.open(conf)
    except zenoh.ZError as e:
        msg = str(e).split(" at /")[0].strip()
        if connect and ("connect" in msg.lower() or "timeout" in msg.lower()):
            from dess.runtime.diagnose import why_unreachable
            raise UsageError(f"cannot reach Zenoh endpoint {', '.join(connect)} within "
                             f"{timeout_s:g} s: {why_unreachable(connect, conf)}") from None
        if listen:
            if "in use" in msg.lower():        # taken between the check and the bind
                msg = f"port {PORT_IN_USE}"
            raise UsageError(f"cannot listen on {', '.join(listen)}: {msg}") from None
        raise UsageError(f"cannot open Zenoh session: {msg}") from None


def add_zenoh_arguments(parser, *, default_connect: str | None = DEFAULT_ENDPOINT,
                        default_listen: str | None = None, listen: bool = True,
                        mode: bool = False) -> None:
    """The transport options of every process command, declared once: ``--connect`` (and
    ``--listen`` unless ``listen`` is False; repeatable, comma-separated), ``--mode`` if
    ``mode``, ``--connect-timeout`` (> 0 s) and ``--access`` / ``--insecure``."""
    from dess.config.numbers import positive_float
    parser.add_argument("--connect", action="append", metavar="ENDPOINT", default=None,
                        help="Zenoh endpoint to connect to, e.g. tcp/HOST:PORT "
                             f"(repeatable; default {default_connect or 'none'})")
    if listen:
        parser.add_argument("--listen", action="append", metavar="ENDPOINT", default=None,
                            help="Zenoh endpoint to listen on, e.g. tcp/0.0.0.0:7447 "
                                 f"(repeatable; default {default_listen or 'none'})")
    if mode:
        parser.add_argument("--mode", choices=MODES, default=None,
                            help="Zenoh session mode (default: client when only connecting, "
                                 "else router)")
    parser.add_argument("--connect-timeout", type=positive_float("connect-timeout"), default=3.0,
                        metavar="S",
                        help="give up on an unreachable endpoint after S seconds (default 3)")
    add_access_arguments(parser)
    parser.set_defaults(_default_connect=default_connect, _default_listen=default_listen)


def add_access_arguments(parser) -> None:
    """``--access FILE`` (this process's identity: a Zenoh configuration written by ``dess
    access init`` or ``dess run``) and ``--insecure`` (no authentication, explicitly)."""
    g = parser.add_mutually_exclusive_group()
    g.add_argument("--access", metavar="FILE", default=None,
                   help="Zenoh configuration with this process's identity (user/password; a "
                        "hub's: the user dictionary and the ACL), e.g. from `dess access "
                        "init`; its endpoints unless --connect / --listen are given")
    g.add_argument("--insecure", action="store_true",
                   help="run without authentication and access control (a listening "
                        "process refuses to start without --access or this)")


def endpoints_from_args(args) -> tuple[list[str], list[str]]:
    """(connect, listen) from :func:`add_zenoh_arguments` options, defaults applied."""
    connect = args.connect if args.connect is not None else (
        [args._default_connect] if getattr(args, "_default_connect", None)
        and not getattr(args, "access", None) else [])
    listen = getattr(args, "listen", None)
    listen = listen if listen is not None else (
        [args._default_listen] if getattr(args, "_default_listen", None) else [])
    return split_endpoints(connect, "connect"), split_endpoints(listen, "listen")


_CLOSING: list = []      # close threads still inside Zenoh after close_session gave up waiting


def close_session(session, timeout_s: float = 1.0) -> None:
    """Close a session without hanging: zenoh-python 1.x's ``Session.close()`` blocks ~10 s (then
    raises) when the peer is unreachable (eclipse-zenoh/zenoh#2675) or does not answer (a
    SIGSTOPped client of the hub); everything worth keeping is written before this is called,
    so give it ``timeout_s`` in a daemon thread and move on. A close still under way then is
    kept in ``_CLOSING``: the interpreter must not finalise while it runs (see
    :func:`closes_pending`)."""
    import threading

    def _close():
        try:
            session.close()
        except Exception:
            pass

    th = threading.Thread(target=_close, name="zenoh-close", daemon=True)
    th.start()
    th.join(timeout_s)
    if th.is_alive():
        _CLOSING.append(th)


def closes_pending(wait_s: float) -> bool:
    """Whether a session's close is still under way after waiting up to ``wait_s`` more for it.

    Finalising the interpreter then aborts the process (measured: SIGABRT, "FATAL: exception not
    rethrown", the plant in 1 run of 8 of test_launcher_sigstop_adds_no_false_entries): the close's
    thread, or a Zenoh thread delivering a callback, takes the GIL back while CPython 3.11
    finalises; CPython ends such a thread with ``pthread_exit``, and the forced unwind meets
    pyo3's ``catch_unwind``, which does not rethrow it, so glibc aborts."""
    import time
    t_end = time.monotonic() + wait_s
    for th in _CLOSING:
        th.join(max(0.0, t_end - time.monotonic()))
    _CLOSING[:] = [th for th in _CLOSING if th.is_alive()]
    return bool(_CLOSING)
