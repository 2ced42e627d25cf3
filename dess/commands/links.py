"""``dess links set``: change a link's impairments while a run goes.

    dess links set 5-4 --drop 0.3 --delay-ms 50 --run RUN --connect tcp/HOST:PORT
    dess links set --all --drop 1.0 --at 2.0 --run RUN --connect tcp/HOST:PORT
    dess links set 4<->5 --reset --run RUN --connect tcp/HOST:PORT

A link is one direction of a graph edge: ``5-4`` (or ``5->4``) is agent 4 receiving generator
5's speed; ``5<->4`` both directions; ``5->plant`` agent 5's setpoint link; ``--all`` every
neighbour link. Settings not given keep their current value (``--reset`` starts from an ideal
link). The change applies from simulated time ``--at S`` on (the first step with t >= S);
without ``--at``, in a lockstep run two steps after the plant's current step (read from its
status), in a real-time run at the plant's next step.

The request goes to the plant on ``dess/<run>/ctl/links`` (the one key the ``links`` identity
may put on); the plant validates it, fixes the step and sends each agent whose links it changes
its part on ``ctl/links/<i>`` just before that step's measurements (see
``plant_server.server``), so every agent concerned applies it at the same step. The command
waits for the confirmation on ``ctl/links/confirmed`` and prints the step; a run that does not answer is an error (exit 1). Bad
input (a link not in the graph, a negative delay, a probability outside [0, 1], an unknown
distribution, an unreachable endpoint): one line, exit 2.
"""
from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

from dess.config.errors import UsageError
from dess.config.numbers import NONNEG, number, positive_float


def _graph(args):
    """--topology, else the run's graph.toml (the resolved graph dess run gives its agents)
    or scenario.json under --logs (if this machine has them), else the paper's graph."""
    from topology.graph import load_graph
    if args.topology:
        return load_graph(args.topology)
    g = Path(args.logs) / args.run / "graph.toml"
    if g.is_file():
        return load_graph(str(g))
    p = Path(args.logs) / args.run / "scenario.json"
    if p.is_file():
        try:
            topo = json.loads(p.read_text()).get("topology")
        except (OSError, json.JSONDecodeError, AttributeError):
            topo = None
        if topo:
            return load_graph(topo)
    return load_graph("paper")


def _number(name, v):
    return None if v is None else number(f"--{name}", v)


def build_changes(args, graph) -> list:
    """The LinkChange(s) the options describe (validated; UsageError otherwise)."""
    from dess.runtime.links_config import change_from_dict
    if args.all and args.link:
        raise UsageError("give a LINK or --all, not both")
    if not args.all and not args.link:
        raise UsageError("give a LINK (e.g. 3-4: agent 4 receiving 3's speed) or --all")
    d = {"link": "all" if args.all else args.link}
    for opt, key in (("drop", "drop"), ("delay-ms", "delay_ms"), ("jitter-ms", "jitter_ms")):
        v = _number(opt, getattr(args, key))
        if v is not None:
            d[key] = v
    if args.jitter_dist is not None:
        d["jitter_dist"] = args.jitter_dist
    if args.ge is not None:
        p, r, h = (_number("ge", x) for x in args.ge)
        d["ge"] = {"p": p, "r": r, "loss_bad": h}
    if args.down:
        d["down"] = [[_number("down", a), _number("down", b)] for a, b in args.down]
    if args.reset:
        d["reset"] = True
    if args.at is not None:
        d["at_s"] = number("--at", args.at, ok=NONNEG[0], must="be a simulated time >= 0 s")
    return [change_from_dict(d, graph, src="dess links set")]


def cmd_links_set(args) -> int:
    from dess.runtime import wire
    from dess.config.files import to_json
    from dess.runtime.transport import TransportOptions

    wire.run_id_arg(args.run)
    if not (math.isfinite(args.timeout) and args.timeout > 0):
        raise UsageError(f"--timeout must be > 0 s, got {args.timeout!r}")
    graph = _graph(args)
    changes = build_changes(args, graph)
    access = args.access
    if access is None and not args.insecure:
        # a `dess run` on this machine: its links identity (written just before its plant
        # starts: wait for it as for an endpoint, then go on without)
        mine = Path(args.logs) / args.run / "access" / "links.json5"
        t_end = time.monotonic() + args.connect_timeout
        while not mine.is_file() and time.monotonic() < t_end:
            time.sleep(0.05)
        if mine.is_file():
            access = str(mine)
    from dess.runtime.transport import endpoints_from_args
    transport = TransportOptions(connect=endpoints_from_args(args)[0], mode="client",
                                 timeout_s=args.connect_timeout, access=access)
    if not transport.connect:
        raise UsageError("give --connect ENDPOINT (e.g. tcp/127.0.0.1:7447) or --access FILE "
                         "(the run's access/links.json5): the run's hub")
    from dess.apps.links import request
    from dess.runtime.process import RuntimeFailure
    try:
        conf, changes = request(args.run, changes, transport, args.timeout, shift=args.at is None)
    except RuntimeFailure as e:
        return _fail(str(e))
    run = args.run
    if args.json:
        sys.stdout.write(to_json(conf, indent=2, sort_keys=True) + "\n")
    else:
        asked = [c.at_s for c in changes]
        for n, c in enumerate(conf["changes"]):
            sets = ", ".join(f"{k} {v}" for k, v in c.items()
                             if k not in ("link", "at_s", "at_k", "reset"))
            sys.stdout.write(f"dess links: run {run}: {c['link']}"
                             + (" reset" if c.get("reset") else "") + (f": {sets}" if sets else "")
                             + f" from step {c.get('at_k')} (t = {c.get('at_s', 0.0):.4f} s)"
                             + (f" (asked for t = {asked[n]:.4f} s: the plant was past it)"
                                if n < len(asked) and asked[n] is not None
                                and c.get("at_s", 0.0) > asked[n] + 1e-9 else "") + "\n")
    return 0


def _fail(msg: str) -> int:
    sys.stderr.write(f"dess: error: {msg}\n")
    return 1


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "links", help="change link impairments while a run goes",
        description=__doc__.split("\n\n")[0].strip())
    sub = p.add_subparsers(dest="links_action", metavar="ACTION", parser_class=type(p))
    sub.required = True
    s = sub.add_parser(
        "set", help="change one link (or every neighbour link) from a given step on",
        description="Change a link's impairments while the run goes. LINK: J-I or J->I (agent "
                    "I receiving generator J's speed), J<->I (both directions), J->plant "
                    "(agent J's setpoint link). Settings not given keep their value.")
    s.add_argument("link", nargs="?", metavar="LINK", help="e.g. 3-4 (= 3->4), 3<->4, 3->plant")
    s.add_argument("--all", action="store_true", help="every neighbour link j -> i")
    g = s.add_argument_group("settings (as in a [[link]] entry of the links file)")
    g.add_argument("--drop", metavar="P", help="Bernoulli drop probability")
    g.add_argument("--delay-ms", dest="delay_ms", metavar="D", help="constant delay, ms")
    g.add_argument("--jitter-ms", dest="jitter_ms", metavar="J", help="jitter scale, ms")
    g.add_argument("--jitter-dist", dest="jitter_dist", metavar="DIST",
                   help="uniform | normal | exponential")
    g.add_argument("--ge", nargs=3, metavar=("P", "R", "LOSS"),
                   help="Gilbert-Elliott bursts: p good->bad, r bad->good, loss in bad")
    g.add_argument("--down", nargs=2, action="append", metavar=("T0", "T1"),
                   help="link down from T0 to T1 s (simulated time; repeatable)")
    g.add_argument("--reset", action="store_true",
                   help="start from an ideal link, then apply the settings given")
    s.add_argument("--at", metavar="S", default=None,
                   help="simulated time from which it applies (default: lockstep two steps "
                        "after the plant's current one; real time the next step)")
    s.add_argument("--run", required=True, metavar="RUN_ID", help="the run's id")
    from dess.runtime.transport import add_zenoh_arguments
    # the run's hub; --access default: <logs>/<run>/access/links.json5 if it exists
    add_zenoh_arguments(s, default_connect=None, listen=False)
    s.add_argument("--topology", default=None, metavar="NAME|FILE",
                   help="graph to check LINK against (default: the run's scenario.json under "
                        "--logs, else paper)")
    s.add_argument("--logs", default="logs", metavar="DIR", help="where runs are (default logs)")
    s.add_argument("--timeout", type=positive_float("timeout"), default=5.0, metavar="S",
                   help="wait at most S s for the plant's status / confirmation (default 5)")
    s.add_argument("--json", action="store_true", help="print the plant's confirmation as JSON")
    s.set_defaults(func=cmd_links_set)
