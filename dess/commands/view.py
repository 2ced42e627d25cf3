"""``dess view``: watch a run in Foxglove, live (an observer of the run) or from its log."""
from __future__ import annotations

import argparse
import json
import sys

from dess.config.errors import UsageError


def add_live_arguments(p, *, prefix: str = "--live") -> None:
    """The bind options of a live view (``dess view``, ``dess run --live``)."""
    p.add_argument(f"{prefix}-host", dest="live_host", metavar="HOST", default="127.0.0.1",
                   help="address the live view's WebSocket server binds to (default 127.0.0.1; "
                        f"any other needs {prefix}-allow-remote)")
    p.add_argument(f"{prefix}-allow-remote", dest="live_allow_remote", action="store_true",
                   help="let the live view bind to an address other machines reach (it has no "
                        "authentication of its own: anyone who reaches the port sees the run)")


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "view", help="serve a run to Foxglove (live, or from its log)",
        description="A Foxglove WebSocket server (foxglove-sdk) of a run: every channel decoded "
                    "to JSON with its schema, stamped with simulated time, plus /dess/angles "
                    "(spread, angles to the centre of inertia), /dess/frequency (centre-of-inertia "
                    "and each machine's, with the band), /dess/storage/<i> (power against its "
                    "limits) and /dess/events. Live: `dess view --run R --access observer.json5` "
                    "joins the run read-only. From a log: `dess view LOG [--rate X]`. In Foxglove: "
                    "Open connection -> Foxglove WebSocket -> ws://127.0.0.1:8765, and import the "
                    "layout docs/foxglove_layout.json.")
    p.add_argument("log", nargs="?", metavar="LOG.mcap", default=None,
                   help="a recorded run to serve (a log file or a run directory)")
    p.add_argument("--run", metavar="RUN_ID", default=None,
                   help="live: the run to join; with LOG: which run of the log")
    p.add_argument("--port", type=int, default=8765, metavar="PORT",
                   help="WebSocket port (default 8765; 0: any free port, printed)")
    p.add_argument("--host", dest="live_host", metavar="HOST", default="127.0.0.1",
                   help="address to bind (default 127.0.0.1; another needs --allow-remote)")
    p.add_argument("--allow-remote", dest="live_allow_remote", action="store_true",
                   help="bind to an address other machines reach (the view has no "
                        "authentication of its own)")
    p.add_argument("--rate", type=float, default=1.0, metavar="X",
                   help="with LOG: simulated seconds per wall second (default 1; 0: at once)")
    p.add_argument("--wait-viewer", type=float, default=0.0, metavar="S",
                   help="with LOG: start playing once a viewer subscribes (waiting at most S s)")
    p.add_argument("--no-linger", dest="linger", action="store_false",
                   help="with LOG: exit once served (default: keep serving until Ctrl-C)")
    p.add_argument("--keep-serving", action="store_true",
                   help="live: keep serving after the run is done (default: exit)")
    p.add_argument("--write-layout", metavar="FILE", default=None,
                   help="write a Foxglove layout for --agents N agents to FILE and exit "
                        "(docs/foxglove_layout.json is the one for 10)")
    p.add_argument("--agents", type=int, default=10, metavar="N",
                   help="with --write-layout: the number of agents (default 10)")
    p.add_argument("--ready-file", metavar="FILE", default=None,
                   help="write this JSON file ({port, url}) once the server listens")
    from dess.runtime.transport import add_zenoh_arguments
    add_zenoh_arguments(p)
    p.set_defaults(func=_handler)


def _handler(args: argparse.Namespace) -> int:
    from dess.log.live import ServeOptions, check_bind, check_port
    if args.write_layout is not None:
        if not 1 <= args.agents <= 10000:
            raise UsageError(f"--agents must be 1..10000, got {args.agents}")
        from dess.config.files import atomic_write_text
        from dess.log.foxglove import layout
        try:
            atomic_write_text(args.write_layout, layout(args.agents))
        except OSError as e:
            raise UsageError(f"cannot write {args.write_layout}: {e.strerror or e}") from None
        sys.stdout.write(f"view: layout for {args.agents} agents -> {args.write_layout}\n")
        return 0
    from dess.runtime.process import check_ready_file
    check_ready_file(args.ready_file)
    opts = ServeOptions(host=check_bind(args.live_host, args.live_allow_remote, "--allow-remote"),
                        port=check_port(args.port), allow_remote=args.live_allow_remote,
                        ready_file=args.ready_file)
    if args.log is not None:
        if args.access or args.insecure or args.connect:
            raise UsageError("dess view LOG serves a recorded log: --access / --connect / "
                             "--insecure are for a live run (--run R without LOG)")
        from dess.log.index import open_log
        from dess.log.live import view_log
        out = view_log(open_log(args.log), opts, rate=args.rate, run=args.run, linger=args.linger,
                       wait_viewer_s=args.wait_viewer)
    else:
        if args.run is None:
            raise UsageError("give a log to serve (dess view LOG) or a live run (dess view --run R "
                             "--access FILE)")
        from dess.log.live import view_run
        from dess.runtime.transport import TransportOptions, endpoints_from_args
        from dess.runtime.wire import run_id_arg
        run_id_arg(args.run)
        connect, listen = endpoints_from_args(args)
        transport = TransportOptions(connect=connect, listen=listen, mode="client",
                                     timeout_s=args.connect_timeout, access=args.access,
                                     insecure=args.insecure)
        if transport.access is None and not args.insecure:
            raise UsageError("dess view --run R joins the run's hub: give --access FILE (the "
                             "observer identity of `dess access init` / dess run) or --insecure")
        out = view_run(transport, args.run, opts, exit_after_done=not args.keep_serving)
    sys.stdout.write(json.dumps(out, sort_keys=True) + "\n")
    return 0


__all__ = ["register", "add_live_arguments"]
