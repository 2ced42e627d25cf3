"""``dess sweep delay|drop``: parse, run :func:`dess.studies.sweep.sweep`, write its JSON, table
and figure, print."""
from __future__ import annotations

import math
import sys
from pathlib import Path

from dess.commands.physics import _check_out, _prepare
from dess.config.errors import UsageError
from dess.config.numbers import count_text, jobs as jobs_type, positive_float, whole
from dess.config.files import atomic_write_json, atomic_write_text

DEFAULTS = {"delay": "0:300:25", "drop": "0:0.5:0.05"}
# values in one sweep: each is a CCT search (10-20 runs) per controller, so 1000 values are
# hours; 0:1e9:1 built a list of 10^9 floats (32 GB) before any check
MAX_VALUES = 1000


def _values(spec: str, what: str) -> list[float]:
    import numpy as np
    try:
        if ":" in spec:
            a, b, s = (float(x) for x in spec.split(":"))
            if not (s > 0 and b >= a):          # NaN fails too
                raise ValueError
            n = math.floor((b - a) / s + 0.5) + 1    # OverflowError for inf
            if n > MAX_VALUES:
                raise UsageError(f"--values {spec} gives {count_text(n)} values, over the limit of {MAX_VALUES:,}: "
                                 f"take a larger STEP")
            return [round(v, 10) for v in np.arange(a, b + s / 2, s)]
        return [float(x) for x in spec.split(",")]
    except (ValueError, OverflowError):
        raise UsageError(f"--values for {what} is START:STOP:STEP or a comma list, got {spec!r}") from None


def cmd_sweep(args):
    import json
    from dess.runtime.progress import Progress
    from dess.studies.experiments import islanding_message, post_fault_islands
    from dess.studies.plots import fig_sweep
    from dess.studies.sweep import sweep, table
    out = _check_out(args, default=Path("logs") / f"sweep-{args.what}")
    ctrls = [c.strip() for c in args.controllers.split(",")]
    base = _prepare(args, controllers=ctrls)
    vals = _values(DEFAULTS[args.what] if args.values is None else args.values, args.what)
    if args.what == "drop" and any(not 0 <= v <= 1 for v in vals):
        raise UsageError("drop values must be probabilities in [0, 1]")
    if args.what == "delay" and any(v < 0 for v in vals):
        raise UsageError("delay values must not be negative")
    jobs, tol = args.jobs, args.tol
    from agents.plugins import check
    for c in ctrls:               # every controller loads and takes its parameters, before any work
        check(base.replace(controller=c, params=base.params if c == base.controller else {}))
    parts = post_fault_islands(base)
    if parts is not None:
        sys.stderr.write(f"dess sweep: {islanding_message(base, parts)}; no CCT in any cell\n")
    with Progress(f"sweep {args.what}", total=len(ctrls) * len(vals)) as prog:
        report, by_ctrl = sweep(base, args.what, vals, ctrls, tol, jobs=jobs, progress=prog.update)
    fig_sweep(report, by_ctrl, out / f"sweep_{args.what}.png", base)
    atomic_write_json(out / f"sweep_{args.what}.json", report)
    lines = table(report, by_ctrl)
    atomic_write_text(out / f"sweep_{args.what}.md", "\n".join(lines) + "\n")
    if args.json:
        print(json.dumps(report))
    else:
        print("\n".join(lines))
        from dess.studies.sweep import margin_text
        for c, info in report.get("linear_delay_margin", {}).items():
            print(margin_text(c, info))
        print(f"wrote {out}/sweep_{args.what}.{{md,json,png}}")
    return 0


def register(sub):
    from dess.config.scenario import add_scenario_arguments
    p = sub.add_parser("sweep", help="CCT against link delay or drop rate (coop, local, pfl, or plug-ins)")
    p.add_argument("what", choices=["delay", "drop"])
    add_scenario_arguments(p)
    p.add_argument("--values", help="START:STOP:STEP or a comma list (ms for delay, probability for drop)")
    p.add_argument("--controllers", default="coop,local,pfl",
                   help="comma list of controllers (built-ins, module:Class); --param applies to --controller's")
    p.add_argument("--jobs", type=jobs_type(), default=1, help="worker processes (2 uses both cores)")
    p.add_argument("--tol", type=positive_float("tol"), default=0.001, help="CCT resolution, s (default 0.001)")
    p.add_argument("--out", metavar="DIR", help="default logs/sweep-<what>")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_sweep)
