"""``dess study FILE`` (parameter studies) and ``dess screen`` (N-1 screening): parse, check
everything before any work, run the points on an executor, write rows / CSV / JSON / figure, print."""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from dess.commands.physics import _check_out, _prepare, scheduler_timeout_arg
from dess.config.errors import UsageError
from dess.config.numbers import jobs as jobs_type, whole


def _run(pts, compute, out, args, label, name, meta):
    from dess.runtime.progress import Progress
    from dess.studies.executors import make_executor
    from dess.studies.study import run_points, write_outputs
    ex = make_executor(args.jobs, args.scheduler, args.scheduler_timeout)   # unreachable: one line, exit 2
    t0 = time.monotonic()
    prog = Progress(label, total=None)
    try:
        with prog:
            def progress(done, total, text):
                prog.total = total
                prog.update(done, text)
            lead = list(pts[0][0]) if pts else []
            rows, computed = run_points(pts, compute, out, ex, progress=progress,
                                        on_row=lambda rs: write_outputs(out, name, rs, meta, lead))
    finally:
        ex.close()
    wall = time.monotonic() - t0
    sys.stderr.write(f"dess {label}: {len(rows)} points ({computed} computed, {len(rows) - computed} cached) "
                     f"in {wall:.1f} s on {ex.name}\n")
    return rows, wall


def _finish(args, rows, lines, out, name: str, wall: float) -> int:
    """The table as NAME.md beside the other outputs, then the rows as JSON (--json) or the table
    and what was written."""
    from dess.config.files import atomic_write_text
    atomic_write_text(out / f"{name}.md", "\n".join(lines) + "\n")
    if args.json:
        print(json.dumps({"rows": rows}))
    else:
        print("\n".join(lines))
        print(f"wrote {out}/{name}.{{csv,json,md,png}} ({wall:.1f} s)")
    return 0


def cmd_study(args):
    from dess.studies.study import code_version, load_study, points, table
    from dess.studies.study_plots import fig_study
    from agents.plugins import check
    study = load_study(args.file)
    out = _check_out(args, default=Path("logs") / f"study-{study.name}")
    pts = points(study)
    for c in dict.fromkeys(sc.controller for _, sc in pts):
        check(next(sc for _, sc in pts if sc.controller == c))
    meta = {"study": study.name, "base": study.base.to_dict(), "axes": study.axes,
            "compute": study.compute.to_dict(), "code_version": code_version()}
    rows, wall = _run(pts, study.compute, out, args, f"study {study.name}", "study", meta)
    fig_study(rows, study.axes, out / "study.png", title=f"study {study.name}", sc=study.base)
    cols = list(study.axes) + [c for c in ("cct_s", "status", "stable", "stabilization_time_s",
                                           "max_angle_spread_deg", "sampled_spectral_radius", "closed_max_real")
                               if any(c in r for r in rows)]
    return _finish(args, rows, table(rows, cols), out, "study", wall)


def cmd_screen(args):
    from dess.studies.screen import parse_branches, ranked, screen_points
    from dess.studies.study import Compute, code_version, table
    from dess.studies.study_plots import fig_screen
    from agents.plugins import check
    out = _check_out(args, default=Path("logs") / "screen")
    ctrls = list(dict.fromkeys(args.controller or []))
    args.controller = ctrls[0] if ctrls else None
    base = _prepare(args)
    ctrls = ctrls or [base.controller]
    for c in ctrls:
        check(base.replace(controller=c, params=base.params if c == base.controller else {}))
    if args.generators:
        return _screen_generators(args, base, ctrls, out)
    if args.with_fault:
        raise UsageError("--with-fault goes with --generators")
    if args.rank is not None:            # was ignored: the branch screen ranks by CCT
        raise UsageError("--rank goes with --generators (the branch screen ranks by CCT)")
    pts = screen_points(base, ctrls, parse_branches(args.branches), args.reclose)
    compute = Compute(("cct",), args.tol, args.t_max)
    meta = {"screen": "N-1", "base": base.to_dict(), "controllers": ctrls, "compute": compute.to_dict(),
            "code_version": code_version()}
    rows, wall = _run(pts, compute, out, args, "screen", "screen", meta)
    rows = ranked(rows)
    from dess.studies.study import write_outputs
    write_outputs(out, "screen", rows, meta, ["fault_bus", "trip", "controller"])
    fig_screen(rows, out / "screen.png", title="N-1 screen: CCT per contingency", sc=base)
    return _finish(args, rows, table(rows, ["fault_bus", "trip", "controller", "cct_s", "status", "islands"]),
                   out, "screen", wall)


def _screen_generators(args, base, ctrls, out):
    """``dess screen --generators``: every generator tripped, ranked by the largest angle spread
    (or frequency deviation), with the CCT where the base's fault is part of it (--with-fault)."""
    from dess.studies.screen import generator_points, ranked_generators
    from dess.studies.study import Compute, code_version, table, write_outputs
    if args.branches is not None or args.reclose is not None:
        raise UsageError("--generators screens the generators: --branches and --reclose are for branches")
    args.rank = args.rank or "spread"
    pts = generator_points(base, ctrls, args.with_fault)
    compute = Compute(("cct", "simulate") if args.with_fault else ("simulate",), args.tol, args.t_max)
    meta = {"screen": "N-1 generators", "base": base.to_dict(), "controllers": ctrls, "compute": compute.to_dict(),
            "rank": args.rank, "code_version": code_version()}
    rows, wall = _run(pts, compute, out, args, "screen", "screen", meta)
    rows = ranked_generators(rows, args.rank)
    write_outputs(out, "screen", rows, meta)
    cols = ["gen", "controller", "stable", "max_angle_spread_deg", "max_freq_dev_hz", "final_freq_dev_hz"] + (
        ["cct_s", "status"] if args.with_fault else [])
    from dess.studies.study_plots import fig_screen_generators
    fig_screen_generators(rows, out / "screen.png", args.rank, sc=base)
    return _finish(args, rows, table(rows, cols), out, "screen", wall)


def _executor_args(p):
    p.add_argument("--jobs", type=jobs_type(), default=1, help="local worker processes (default 1)")
    p.add_argument("--scheduler", metavar="ADDR", help="a Dask scheduler, tcp://HOST:8786 (instead of --jobs)")
    scheduler_timeout_arg(p)
    p.add_argument("--out", metavar="DIR")
    p.add_argument("--json", action="store_true", help='print {"rows": [...]}')


def register(sub):
    from dess.config.numbers import positive_float
    from dess.config.scenario import add_scenario_arguments
    p = sub.add_parser("study", help="a parameter study from a TOML file ([base], [axes], [compute]); resumable")
    p.add_argument("file", metavar="FILE")
    _executor_args(p)
    p.set_defaults(func=cmd_study)
    s = sub.add_parser("screen", help="N-1 screening: every branch faulted at both ends and opened; CCT per controller")
    add_scenario_arguments(s)
    for a in s._actions:          # --controller X [X ...]: every controller to screen
        if a.dest == "controller":
            a.nargs, a.help = "+", "controllers to screen (default: coop)"
    s.add_argument("--branches", metavar="A-B,...", help="only these branches (default: all in service)")
    s.add_argument("--reclose", type=positive_float("reclose"), metavar="S",
                   help="each contingency's branch recloses S s after the clearing (the CCT moves it with the clearing)")
    s.add_argument("--generators", action="store_true",
                   help="N-1 of generators instead: each tripped at --t-fault, ranked by --rank")
    s.add_argument("--with-fault", dest="with_fault", action="store_true",
                   help="--generators: with the scenario's fault, the generator tripped at its clearing; CCT too")
    s.add_argument("--rank", choices=("spread", "freq"), default=None,
                   help="--generators: rank by the largest angle spread or frequency deviation (default spread)")
    s.add_argument("--tol", type=positive_float("tol"), default=1e-3, help="CCT resolution, s (default 0.001)")
    s.add_argument("--t-max", dest="t_max", type=positive_float("t-max"), default=1.0,
                   help="top of the CCT search, s (default 1.0)")
    _executor_args(s)
    s.set_defaults(func=cmd_screen)
