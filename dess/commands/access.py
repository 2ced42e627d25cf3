"""``dess access init``: the identities of a run started by hand or with docker compose.

    dess access init --run R --out access/ [--case C [--dyr F] | --agents N] [--topology T]
                     [--connect tcp/router:7447] [--listen tcp/0.0.0.0:7447] [--hub-dir /app/access]
                     [--tls [--tls-host NAME ...]]

writes into ``--out`` (created 0700, every file 0600): ``plant.json5``, ``recorder.json5``,
``agent-<i>.json5``, ``links.json5``, ``launcher.json5`` - each a complete Zenoh client
configuration (``--connect``, that identity's fresh user/password) for ``--access FILE`` of
the process commands - and ``hub.json5`` (``dess router --access``: ``--listen``, the user
dictionary ``users.txt``, the access control rules of ``dess.runtime.access``). ``--hub-dir``
is the folder as the hub sees it (in a container: where it is mounted), for the dictionary's
path. The paths inside the files are relative to ``--out`` (without ``--hub-dir``): copy
the folder to any place on any host; dess resolves them against each file's folder. The
same files ``dess run`` writes into ``logs/<run>/access/`` for each run. The agents
are 1..N, N the case's generators (``--case``, default ieee39: 10) or ``--agents N``, any N;
each may read the measurements of its neighbours in ``--topology`` for them (ring, complete,
none and files for any N; paper / paper-connected: the case's).

``--tls`` (multi-host): also a per-run CA, the hub's certificate (for the hosts of
``--connect`` and ``--tls-host``, plus 127.0.0.1 and localhost) and a client certificate per
identity (common name = the role) in ``--out``/tls/; the endpoints default to
``tls/127.0.0.1:7447``, every client verifies the hub against the run's CA and shows its own
certificate (mutual TLS), and the hub's ACL matches username and certificate name together.
"""
from __future__ import annotations

import sys
from pathlib import Path

from dess.config.errors import UsageError


def _handler(args) -> int:
    from dess.runtime import access
    from dess.runtime.transport import DEFAULT_ENDPOINT, split_endpoints
    from dess.runtime.wire import MAX_AGENTS, run_id_arg
    from topology.graph import GENERATED, load_graph
    run = run_id_arg(args.run)
    if args.agents is not None and not 1 <= args.agents <= MAX_AGENTS:
        raise UsageError(f"--agents must be 1..{MAX_AGENTS}, got {args.agents}")
    if args.agents is not None and args.case is None and (
            args.topology in GENERATED or args.topology.endswith(".toml")):
        g = load_graph(args.topology, args.agents)          # N agents, no case needed
    else:
        from dess.config.scenario import Scenario
        from topology.for_case import graph_for
        g = graph_for(Scenario(case=args.case or "ieee39", dyr=args.dyr, topology=args.topology))
    ids = list(range(1, (args.agents or g.n) + 1))
    missing = [i for i in ids if i not in g.ids]
    if missing:
        raise UsageError(f"--agents {len(ids)}: the case has agents 1..{g.n} (graph {g.name!r}); "
                         f"give --case, or a --topology for any N (ring, complete, none, a file)")
    default = DEFAULT_ENDPOINT.replace("tcp/", "tls/") if args.tls else DEFAULT_ENDPOINT
    connect = split_endpoints(args.connect or [default], "connect")
    listen = split_endpoints(args.listen or [default], "listen")
    if args.tls_host and not args.tls:
        raise UsageError("--tls-host needs --tls")
    if not args.tls and any(e.startswith("tls/") for e in connect + listen):
        raise UsageError("tls/ endpoints need --tls (the certificates they use): give --tls, "
                         "or tcp/ endpoints")
    if args.tls_host:
        from dess.runtime.certs import check_host
        args.tls_host = [check_host(h) for h in args.tls_host]
    if args.tls and not all(e.startswith("tls/") for e in connect + listen):
        raise UsageError("with --tls every --connect / --listen endpoint must be tls/HOST:PORT")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out} is a file, not a folder")
    if out.is_dir() and any(out.glob("*.json5")) and not args.force:
        raise UsageError(f"{out} already holds access files: give --force to replace them "
                         f"(every identity gets new credentials)")
    neighbours = {i: [j for j in g.neighbours(i) if j in ids] for i in ids}
    try:
        paths = access.write_access_dir(out, run, ids, neighbours, connect, listen,
                                        hub_dir=args.hub_dir, tls=args.tls,
                                        tls_hosts=args.tls_host,
                                        relative=args.hub_dir is None)
    except OSError as e:
        raise UsageError(f"cannot write {out}: {e.strerror or e}") from None
    sys.stdout.write(f"access files for run {run} in {out}/: hub.json5 (dess router --access), "
                     + ", ".join(p.name for r, p in paths.items()
                                 if r not in ("hub", "users", "tls"))
                     + (f"; certificates in {paths['tls']}/" if "tls" in paths else "") + "\n")
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "access", help="identities and access control of a run (Zenoh user/password + ACL)",
        description="Write a run's credentials and the hub's access control configuration.")
    sub = p.add_subparsers(dest="access_command", metavar="ACTION")
    sub.required = True
    s = sub.add_parser("init", help="write the access files of a run",
                       description=__doc__.split("\n\n")[1] if __doc__ else None)
    s.add_argument("--run", required=True, metavar="RUN_ID", help="the run's id")
    s.add_argument("--agents", type=int, default=None, metavar="N",
                   help="agents 1..N (default: the case's N generators, ieee39: 10)")
    s.add_argument("--case", default=None, metavar="NAME|FILE",
                   help="the grid case whose generators are the agents (default ieee39)")
    s.add_argument("--dyr", default=None, metavar="FILE", help="PSS/E dynamic data of a .raw case")
    s.add_argument("--out", required=True, metavar="DIR", help="folder for the files")
    s.add_argument("--connect", action="append", default=None, metavar="ENDPOINT",
                   help="the hub as the clients reach it (default tcp/127.0.0.1:7447)")
    s.add_argument("--listen", action="append", default=None, metavar="ENDPOINT",
                   help="where the hub listens (default tcp/127.0.0.1:7447)")
    s.add_argument("--hub-dir", default=None, metavar="DIR",
                   help="the --out folder as the hub sees it (default: --out itself)")
    s.add_argument("--topology", default="paper", metavar="NAME|FILE",
                   help="whose measurements each agent may read (default paper)")
    s.add_argument("--force", action="store_true", help="replace existing access files")
    s.add_argument("--tls", action="store_true",
                   help="TLS with a per-run CA and certificates (multi-host; mutual TLS)")
    s.add_argument("--tls-host", action="append", default=None, metavar="NAME",
                   help="a host name or IP address (no port) the clients reach the hub at "
                        "(repeatable; besides the --connect hosts, 127.0.0.1 and localhost)")
    s.set_defaults(func=_handler)
