"""Distributed runtime subcommands: ``run``, ``plant``, ``agent``, ``router``.

``dess run`` is the one-command form (plant - also the run's Zenoh hub -, one agent per
generator and the recorder as OS processes; :mod:`dess.apps.run`); ``plant`` / ``agent`` / ``router`` start one process by hand, e.g.
on other machines (``--connect tcp/HOST:PORT``, or ``dess plant --listen ...`` as the hub).
"""
from __future__ import annotations

import re
import sys
from pathlib import Path

from dess.config.errors import UsageError
from dess.config.numbers import positive_float, whole

# ---------------------------------------------------------------------------- option groups
def _add_scenario(p):
    from dess.config.scenario import add_scenario_arguments      # SCENARIO or --scenario FILE
    add_scenario_arguments(p)


def _add_timing(p, plant: bool = True):
    g = p.add_argument_group("time and failure")
    g.add_argument("--realtime", action="store_true",
                   help="pace the plant to the wall clock; agents act asynchronously"
                        + ("" if plant else " (an agent takes the plant's mode from its "
                                            "plant/config without it; refused for a lockstep "
                                            "plant)"))
    g.add_argument("--rt-priority", type=int, default=None, metavar="N",
                   help="real-time scheduling (SCHED_FIFO, priority 1..99) for the plant and "
                        "the agents: their wake-ups no longer wait behind other processes on "
                        "a loaded host (needs root or an rtprio limit)")
    if plant:
        g.add_argument("--speed", type=positive_float("speed"), default=1.0, metavar="X",
                       help="real-time speed factor (2 = twice as fast as real time)")
        g.add_argument("--deadline-ms", type=positive_float("deadline-ms"), default=None,
                       metavar="MS", help="wall-clock wait for setpoints per step (lockstep "
                                          "default 1000; real time default 75%% of the period)")
        g.add_argument("--failsafe", choices=("hold", "zero"), default="hold",
                       help="after --failsafe-after missed periods: hold the last setpoint "
                            "(default) or apply zero")
        g.add_argument("--failsafe-after", type=whole("failsafe-after"), default=3,
                       metavar="N", help="consecutive missed periods before the failsafe "
                                         "(default 3)")
        g.add_argument("--wait-agents", type=positive_float("wait-agents"), default=30.0,
                       metavar="S", help="how long the plant waits for all agents (default 30)")


def _add_run_id(p, required=True):
    p.add_argument("--run", required=required, metavar="RUN_ID",
                   help="run id: the key space dess/<run>/... (A-Z a-z 0-9 _ -)")


def _add_zenoh(p, default_listen=None):
    from dess.runtime.transport import add_zenoh_arguments
    add_zenoh_arguments(p, default_connect=None, default_listen=default_listen, mode=True)


def _transport(args, need=True, what="this process"):
    """The TransportOptions of ``--connect`` / ``--listen`` / ``--mode`` / ``--connect-timeout``
    / ``--access`` / ``--insecure``; a listening process without --access needs --insecure."""
    from dess.runtime.transport import TransportOptions, endpoints_from_args
    connect, listen = endpoints_from_args(args)
    if not args.listen:
        listen = []                     # dess router applies its loopback default itself
    t = TransportOptions(connect=connect, listen=listen,
                         mode=args.mode, timeout_s=args.connect_timeout,
                         access=args.access, insecure=args.insecure)
    if need and not t.connect and not t.listen:
        raise UsageError("give --connect ENDPOINT (e.g. tcp/127.0.0.1:7447), --listen or "
                         "--access FILE")
    t.require_security(what)
    return t


def scenario_from_cli(args):
    """The scenario: positional file (TOML, or JSON written by ``dess run``) or --scenario,
    with the scenario options on top."""
    from agents.plugins import check, check_gain_flags
    from dess.config.scenario import flags_given, scenario_from_args
    sc = scenario_from_args(args)
    check(sc)         # every process loads the controller before anything starts (one line if not)
    check_gain_flags(sc, flags_given(args))     # --k-cp for a law without k_cp: as --param k_cp is
    return sc


def _check_topology(sc):
    from topology.for_case import graph_for
    return graph_for(sc)


ACL_DROPS_HELP = ("tell who sent each message the hub drops (its access control, size and rate "
                  "limits), by identity, action and key (acl_drops in the summary and the log); "
                  "by default the drops are counted (the rate limit's per key) and the refused "
                  "sessions per reason, not their senders: for those Zenoh traces every ACL "
                  "decision, 17-23 %% fewer lockstep steps/s")
NO_ACL_COUNT_HELP = "do not count the hub's drops and refused sessions"


def _acl_detail(args) -> str:
    return "identities" if getattr(args, "count_acl_drops", False) else "drops"


# ---------------------------------------------------------------------------- handlers
def _run_handler(args) -> int:
    from dess.apps.run import LaunchOptions, launch
    return launch(LaunchOptions(
        scenario=scenario_from_cli(args), run=args.run, logs=args.logs, port=args.port,
        realtime=args.realtime, speed=args.speed, deadline_ms=args.deadline_ms,
        failsafe=args.failsafe, failsafe_after=args.failsafe_after,
        wait_agents_s=args.wait_agents, json=args.json, quiet=args.quiet, fig=not args.no_fig,
        external=tuple(sorted(set(_agent_ids(args.external_agent)))),
        insecure=args.insecure, tls=args.tls, count_acl_drops=not args.no_acl_count,
        acl_detail=_acl_detail(args), rt_priority=args.rt_priority, batch=not args.no_batch, **_live_options(args)))


def _live_options(args) -> dict:
    """``--live [PORT]`` / ``--live-host`` / ``--live-allow-remote``, checked before anything
    starts (a non-loopback bind without the flag is one line, exit 2)."""
    if args.live is None:
        if args.live_host != "127.0.0.1" or args.live_allow_remote:
            raise UsageError("--live-host / --live-allow-remote go with --live [PORT]")
        return {}
    from dess.log.live import check_bind, check_port
    return {"live_port": check_port(args.live),
            "live_host": check_bind(args.live_host, args.live_allow_remote),
            "live_allow_remote": bool(args.live_allow_remote)}


def agent_id_text(value) -> int:
    """An agent id as given (--id, --external-agent): a whole number; the caller checks it against
    the case's agents and names them (not the wire's sanity bound of 1..10000)."""
    text = str(value).strip()
    if not re.fullmatch(r"-?[0-9]+", text):
        raise UsageError(f"unknown agent id {text!r}: agent ids are whole numbers, 1..N of the case")
    return int(text)


def _agent_ids(values) -> list[int]:
    return [agent_id_text(x) for v in values or () for x in str(v).split(",")]


def _figure(fig: bool):
    """Fig. 4 of the plant's result (``dess.studies.plots.fig4``), None if not drawn. The
    plots (matplotlib, 0.75 s) are imported when the figure is drawn, at the run's end: not
    before the plant's session opens, which every other process of ``dess run`` waits for."""
    if not fig:
        return None

    def fig4(res, path):
        from dess.studies import plots
        return plots.fig4(res, path)
    return fig4


def _plant_handler(args) -> int:
    from plant_server.options import PlantOptions
    from plant_server.report import one_line
    from plant_server.server import main
    from dess.config.files import to_json
    from dess.runtime.process import RuntimeFailure, check_ready_file
    sc = scenario_from_cli(args)
    check_ready_file(args.ready_file)
    # --out (default logs/<run>) writable before the session: the plant wrote its summary there
    # only after the whole run, and an unwritable one failed then
    from dess.config.files import check_out_dir
    check_out_dir(args.out or Path("logs") / args.run)
    _check_topology(sc)
    opts = PlantOptions(run=args.run, transport=_transport(args, what="dess plant"),
                        deadline_ms=args.deadline_ms,
                        failsafe=args.failsafe, failsafe_after=args.failsafe_after,
                        realtime=args.realtime, speed=args.speed,
                        wait_agents_s=args.wait_agents, wait_recorder=args.wait_recorder,
                        out_dir=args.out, progress=args.progress, ready_file=args.ready_file,
                        count_acl_drops=not args.no_acl_count, acl_detail=_acl_detail(args))
    if opts.transport.access and opts.transport.listen:     # the hub: a line per refused client
        from dess.runtime.hub_log import Refusals
        Refusals("dess plant").start(init_log=args.no_acl_count)
    from dess.runtime.realtime import set_priority
    set_priority(args.rt_priority)            # before the session: Zenoh's threads inherit it
    try:
        summary = main(sc, opts, figure=_figure(not args.no_fig))
    except RuntimeFailure as e:
        sys.stderr.write(f"dess: error: {e}\n")
        return 1
    if args.json:
        sys.stdout.write(to_json(summary, indent=2, sort_keys=True) + "\n")
    else:
        sys.stderr.write("dess plant: " + one_line(summary) + "\n")
    return 0 if summary.get("complete") else 1


def _agent_handler(args) -> int:
    from agents.agent import AgentOptions, main
    from dess.runtime.process import RuntimeFailure
    from agents.agent import agent_graph
    sc = scenario_from_cli(args)
    from dess.config.scenario import PARAMS
    explicit = tuple(n for n, p in PARAMS.items()
                     if p.flag and getattr(args, n, None) not in (None, []))
    i = agent_id_text(args.id)              # the id against the case first (no session needed)
    g = agent_graph(sc, AgentOptions(run=args.run, graph=args.graph))
    if i not in g.ids:
        raise UsageError(f"agent {i} is not in the case: graph {g.name!r} has agents 1..{g.n}")
    if args.stats_out:               # written at exit: an unwritable one was a warning after the whole run
        from dess.config.files import check_out_file
        check_out_file(args.stats_out, "--stats-out")
    opts = AgentOptions(run=args.run, transport=_transport(args), realtime=args.realtime,
                        neighbour_wait_ms=args.neighbour_wait_ms, wait_plant_s=args.wait_plant,
                        quiet=args.quiet, stats_out=args.stats_out, graph=args.graph,
                        explicit=explicit,
                        scenario_file=args.scenario_file or getattr(args, "scenario", None))
    from dess.runtime.realtime import set_priority
    set_priority(args.rt_priority)
    try:
        return main(i, sc, opts)
    except RuntimeFailure as e:
        sys.stderr.write(f"dess: error: {e}\n")
        return 1


def _router_handler(args) -> int:
    from dess.apps.router import serve
    from dess.runtime.process import check_ready_file
    from dess.runtime.transport import DEFAULT_PORT, TransportOptions
    check_ready_file(args.ready_file)
    t = _transport(args, need=False, what="dess router")
    if not t.listen:            # loopback only unless told otherwise
        t = TransportOptions(connect=t.connect, listen=[f"tcp/127.0.0.1:{DEFAULT_PORT}"],
                             mode=t.mode, timeout_s=t.timeout_s, access=t.access,
                             insecure=t.insecure)
    t.require_security("dess router")
    return serve(t, ready_file=args.ready_file, count_acl=not args.no_acl_count,
                 duration_s=args.duration, acl_detail=_acl_detail(args))


def register(subparsers) -> None:
    # ---- run
    p = subparsers.add_parser(
        "run", help="run plant, one agent per generator and recorder as processes over an embedded Zenoh",
        description="Start the plant process as the run's embedded Zenoh hub on a free "
                    "localhost port, then one agent process per generator and the MCAP "
                    "recorder as its clients; run the scenario (lockstep by default); write "
                    "logs/<run>/{run.mcap, summary.json, fig4.png}.")
    _add_scenario(p)
    _add_timing(p)
    p.add_argument("--run", metavar="RUN_ID", default=None,
                   help="run id (default: timestamp + random suffix)")
    p.add_argument("--logs", metavar="DIR", default="logs",
                   help="parent directory of the run's output directory (default logs)")
    p.add_argument("--port", type=int, default=None,
                   help="the hub's (the plant's) port on 127.0.0.1 (default: a free one)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON on stdout")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.add_argument("--no-fig", action="store_true", help="do not draw fig4.png")
    p.add_argument("--external-agent", action="append", metavar="N", default=None,
                   help="do not start agent N (1..N of the case): an agent you start yourself (any language, "
                        "docs/protocol.md) connects to the hub (give --port) and takes its "
                        "place; the plant waits --wait-agents s for it (repeatable)")
    p.add_argument("--no-batch", action="store_true",
                   help="lockstep: the plant, agents and recorder under normal scheduling "
                        "(default: SCHED_BATCH, whose wake-ups do not preempt the running "
                        "process: less CPU per step; real time never uses it)")
    p.add_argument("--insecure", action="store_true",
                   help="no authentication and no access control (by default every process "
                        "gets fresh credentials in logs/<run>/access/ and the hub admits only "
                        "them, each to its own keys); the summary says so")
    p.add_argument("--count-acl-drops", action="store_true", help=ACL_DROPS_HELP)
    p.add_argument("--live", nargs="?", type=int, const=8765, default=None, metavar="PORT",
                   help="serve the run live to Foxglove (WebSocket, default port 8765; 0: any "
                        "free port): a read-only observer process, `dess view`")
    from dess.commands.view import add_live_arguments
    add_live_arguments(p)
    p.add_argument("--no-acl-count", action="store_true", help=NO_ACL_COUNT_HELP)
    p.add_argument("--tls", action="store_true",
                   help="the hub on tls/127.0.0.1:PORT with per-run certificates (a CA, the "
                        "hub's, one per identity: mutual TLS) in logs/<run>/access/tls/")
    p.set_defaults(func=_run_handler)

    # ---- plant
    p = subparsers.add_parser(
        "plant", help="the plant process (grid + setpoint collection) of a distributed run",
        description="Integrate the grid, publish every generator's measurement each control "
                    "period, apply the agents' setpoints (ZOH, clipped again to the limit).")
    _add_scenario(p)
    _add_run_id(p)
    _add_zenoh(p)
    _add_timing(p)
    p.add_argument("--count-acl-drops", action="store_true", help=ACL_DROPS_HELP)
    p.add_argument("--no-acl-count", action="store_true", help=NO_ACL_COUNT_HELP)
    p.add_argument("--wait-recorder", action="store_true",
                   help="also wait for the recorder's liveliness token before starting; in lockstep "
                        "also before a step while it is gone (a restarted recorder; at most 30 s)")
    p.add_argument("--ready-file", metavar="FILE", default=None,
                   help="write FILE (JSON: pid, listen) once the Zenoh session is open, i.e. "
                        "once this plant listens on its --listen endpoints")
    p.add_argument("--out", metavar="DIR", default=None,
                   help="where summary.json / trajectory.npz / fig4.png go (default logs/<run>)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON on stdout")
    p.add_argument("--progress", action="store_true", help="show progress on stderr")
    p.add_argument("--no-fig", action="store_true", help="do not draw fig4.png")
    p.set_defaults(func=_plant_handler)

    # ---- agent
    p = subparsers.add_parser(
        "agent", help="one agent process (storage controller of generator N)",
        description="Subscribe to generator N's measurement and its neighbours' (per the "
                    "topology), compute the controller, publish the setpoint. The scenario "
                    "is the plant's (plant/config): a scenario option or file given here must "
                    "match it, or the agent refuses (exit 2).")
    p.add_argument("--id", required=True, metavar="I",
                   help="agent / generator id: 1..N of the case (its N generators in the case's "
                        "order; ieee39: 1..10)")
    p.add_argument("--graph", metavar="FILE", default=None,
                   help="the run's communication graph as a TOML file (dess run writes "
                        "logs/<run>/graph.toml for its agents; dess graph writes one); default: "
                        "the scenario's topology for its case")
    _add_scenario(p)
    _add_run_id(p)
    _add_zenoh(p)
    _add_timing(p, plant=False)
    p.add_argument("--neighbour-wait-ms", type=positive_float("neighbour-wait-ms"),
                   default=200.0, metavar="MS",
                   help="lockstep: how long to wait for the neighbours' meas(k) (default 200)")
    p.add_argument("--wait-plant", type=positive_float("wait-plant"), default=120.0,
                   metavar="S", help="exit with an error if no plant shows up (default 120 s)")
    p.add_argument("--quiet", action="store_true", help="no exit report on stderr")
    p.add_argument("--stats-out", metavar="FILE", default=None,
                   help="write the agent's per-link statistics (JSON) to FILE at exit")
    p.set_defaults(func=_agent_handler)

    # ---- router
    p = subparsers.add_parser(
        "router", help="a Zenoh hub (Python session in router mode; no zenohd needed)",
        description="Route between dess processes on other machines or containers. Multicast "
                    "and gossip scouting are off: only explicit endpoints.")
    _add_zenoh(p, default_listen="tcp/127.0.0.1:7447")
    p.add_argument("--ready-file", metavar="FILE", default=None,
                   help="write this file once listening")
    p.add_argument("--count-acl-drops", action="store_true", help=ACL_DROPS_HELP + "; printed "
                   "on stderr at exit")
    p.add_argument("--no-acl-count", action="store_true", help=NO_ACL_COUNT_HELP)
    p.add_argument("--duration", type=positive_float("duration"), default=None, metavar="S",
                   help="exit after S seconds (default: run until SIGINT/SIGTERM)")
    p.set_defaults(func=_router_handler)
