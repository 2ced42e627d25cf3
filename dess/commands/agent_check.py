"""For people writing agents in other languages: ``dess agent-check`` (a plant for one external
agent, and a report of what it does wrong; :mod:`dess.apps.agent_check`) and ``dess schemas``
(the wire's JSON Schema files; :mod:`dess.runtime.schemas`). The protocol: docs/protocol.md."""
from __future__ import annotations

import sys

from dess.config.numbers import positive_float, whole


def _check_handler(args) -> int:
    from dess.commands.runtime import agent_id_text
    from dess.config.files import to_json
    from agents.plugins import check_gain_flags
    from dess.config.scenario import flags_given, scenario_from_args
    from dess.apps.agent_check import CheckOptions, check_agent, format_report
    i = agent_id_text(args.id)                # checked against the case's agents by check_agent
    sc = scenario_from_args(args)
    check_gain_flags(sc, flags_given(args))     # --k-cp for a law without k_cp: as --param k_cp is

    def say(line):
        if not args.quiet:
            sys.stderr.write(f"dess agent-check: {line}\n")
            sys.stderr.flush()

    rep = check_agent(CheckOptions(
        scenario=sc, agent=i, run=args.run, listen=tuple(args.listen or ("tcp/127.0.0.1:7447",)),
        steps=args.steps, deadline_ms=args.deadline_ms,
        wait_s=args.wait, progress=say))
    sys.stdout.write((to_json(rep, indent=2, sort_keys=True) if args.json
                      else format_report(rep)) + "\n")
    return 0 if rep["conforms"] else 1


def _schemas_handler(args) -> int:
    from dess.config.errors import UsageError
    from dess.runtime import schemas
    if args.check:
        from pathlib import Path
        if not Path(args.out).is_dir():      # said "differs" of every file of a folder that is not there
            raise UsageError(f"cannot check {args.out}: " + ("not a folder" if Path(args.out).exists() else "no such folder"))
        bad = schemas.differences(args.out)
        for name in bad:
            how = "differs from" if (Path(args.out) / name).exists() else "is missing; it is in"
            sys.stderr.write(f"dess schemas: {args.out}/{name} {how} the wire module\n")
        return 1 if bad else 0
    try:
        paths = schemas.export(args.out)
    except OSError as e:           # an unwritable --out (/proc/x, a file, no permission)
        raise UsageError(f"cannot write schemas into {args.out}: {e.strerror or e}") from None
    for path in paths:
        sys.stdout.write(f"{path}\n")
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "agent-check", help="check an agent you wrote (any language) against the protocol",
        description="Listen as the run's hub and play the plant for agent N, which you start "
                    "yourself (docs/protocol.md; e.g. --connect tcp/127.0.0.1:7447 --run "
                    "check); run the other agents in process; report what agent N does wrong "
                    "(late, malformed, wrong key, missing used map, wrong step tag, ...). "
                    "Exit 0: it conforms; 1: it does not; 2: bad input.")
    p.add_argument("--id", required=True, metavar="N", help="the agent under test: 1..N of the case (ieee39: 1..10)")
    from dess.config.scenario import add_scenario_arguments      # SCENARIO or --scenario FILE
    add_scenario_arguments(p)
    p.add_argument("--run", default="check", metavar="RUN_ID",
                   help="run id the agent must use (default check)")
    p.add_argument("--listen", action="append", default=None, metavar="ENDPOINT",
                   help="where the agent connects (default tcp/127.0.0.1:7447; repeatable)")
    p.add_argument("--steps", type=whole("steps"), default=60, metavar="N",
                   help="control steps to run (default 60 = 2 s; at most the scenario's)")
    p.add_argument("--deadline-ms", type=positive_float("deadline-ms"), default=1000.0,
                   metavar="MS", help="wall-clock wait for each setpoint (default 1000)")
    p.add_argument("--wait", type=positive_float("wait"), default=60.0, metavar="S",
                   help="how long to wait for the agent's liveliness token (default 60)")
    p.add_argument("--json", action="store_true", help="the report as JSON on stdout")
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    p.set_defaults(func=_check_handler)

    p = subparsers.add_parser(
        "schemas", help="write the wire's JSON Schema files (one per message kind)",
        description="Export the message schemas the wire module enforces as JSON Schema "
                    "(draft 2020-12) files <kind>.schema.json.")
    p.add_argument("--out", default="schemas", metavar="DIR", help="folder (default schemas)")
    p.add_argument("--check", action="store_true",
                   help="write nothing; exit 1 if a file in DIR differs")
    p.set_defaults(func=_schemas_handler)
