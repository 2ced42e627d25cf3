"""Recorded runs: ``dess replay`` (re-publish or ``--verify``), ``dess report``, ``dess export``.

Exit codes: 0 done / all setpoints reproduced; 1 ``--verify`` found a mismatch; 2 bad input
(not MCAP, missing scenario / messages, bad option); 130 interrupted. A truncated log is read up
to its last complete chunk and what was lost is printed on stderr. The work is in
:mod:`dess.log` (:mod:`~dess.log.verify`, :mod:`~dess.log.report`, :mod:`~dess.log.play`,
:mod:`~dess.log.export`; their docstrings say how each works).
"""
from __future__ import annotations

import sys

from dess.config.errors import UsageError
from dess.config.numbers import nonneg_float, positive_float


def register(subparsers) -> None:
    from dess.runtime.transport import add_zenoh_arguments

    # ------------------------------------------------------------------ replay
    p = subparsers.add_parser(
        "replay", help="re-publish a recorded run on Zenoh, or --verify its setpoints",
        description="Re-publish an MCAP log onto Zenoh with its original timing (like ros2 bag "
                    "play): each recorded payload on its recorded key, spaced by the recorded "
                    "receive times divided by --rate. With --verify, publish nothing: re-run "
                    "each agent's controller offline on its recorded inputs and check that every "
                    "recorded setpoint is reproduced bit for bit (exit 1 and the first mismatch "
                    "otherwise).")
    p.add_argument("log", metavar="LOG.mcap", help="the log (or a run directory with run.mcap)")
    p.add_argument("--verify", action="store_true",
                   help="check the recorded setpoints instead of publishing")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--rate", type=positive_float("rate"), default=None, metavar="R",
                   help="speed factor (2 = twice as fast as recorded; default 1)")
    g.add_argument("--max", action="store_true", help="publish as fast as possible")
    p.add_argument("--clock", choices=("log", "sim"), default=None,
                   help="pace by the recorded receive time (log, default) or by the simulated "
                        "time (sim: a lockstep log replayed at the simulation's own pace)")
    p.add_argument("--topics", action="append", metavar="GLOB", default=None,
                   help="only topics matching GLOB (fnmatch, '*' also matches '/'; matched "
                        "against the full key and the part after dess/<run>/, e.g. "
                        "'gen/*/meas'); repeatable")
    p.add_argument("--start", type=nonneg_float("start"), default=None, metavar="S",
                   help="from simulated time S seconds (the messages' t)")
    p.add_argument("--end", type=nonneg_float("end"), default=None, metavar="E",
                   help="up to simulated time E seconds (inclusive)")
    p.add_argument("--as-run", metavar="RUN_ID", default=None,
                   help="publish under another run id (keys dess/<RUN_ID>/... and the run field)")
    p.add_argument("--wait-subscribers", type=nonneg_float("wait-subscribers"), default=2.0,
                   metavar="S", help="wait up to S s for a matching subscriber before starting "
                                     "(default 2; 0: do not wait)")
    p.add_argument("--run", metavar="RUN_ID", default=None,
                   help="the run to verify when the log holds several")
    p.add_argument("--json", action="store_true", help="print the result as JSON on stdout")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    add_zenoh_arguments(p)
    p.set_defaults(func=_replay)

    # ------------------------------------------------------------------ report
    p = subparsers.add_parser(
        "report", help="metrics and Fig. 4 recomputed from a recorded run",
        description="Recompute the run metrics (stability, stabilisation time, angle spread, "
                    "frequency deviation, storage use, link statistics) and a Fig. 4-style PNG "
                    "from an MCAP log alone. Writes <stem>.report.json and <stem>.fig4.png. "
                    "Rotor angles come from the plant status when recorded, else they are "
                    "approximated from the speeds (said in the output).")
    p.add_argument("log", metavar="LOG.mcap", help="the log (or a run directory with run.mcap)")
    p.add_argument("--out", metavar="DIR", default=None,
                   help="output directory (default: beside the log)")
    p.add_argument("--run", metavar="RUN_ID", default=None,
                   help="the run to report when the log holds several")
    p.add_argument("--no-fig", action="store_true", help="do not draw the figure")
    p.add_argument("--json", action="store_true", help="print the report as JSON on stdout")
    p.set_defaults(func=_report)

    # ------------------------------------------------------------------ export
    p = subparsers.add_parser(
        "export", help="JSON-encoded MCAP copy (for Foxglove) and CSV files of a log",
        description="Write a copy of an MCAP log with JSON-encoded messages (message encoding "
                    "json, schema encoding jsonschema: Foxglove shows it as is) as "
                    "<DIR>/<stem>.json.mcap and/or one CSV file per topic in <DIR>/<stem>-csv/.")
    p.add_argument("log", metavar="LOG.mcap", help="the log (or a run directory with run.mcap)")
    p.add_argument("--out", metavar="DIR", default=None,
                   help="output directory (default: beside the log)")
    what = p.add_mutually_exclusive_group()       # --foxglove --format csv wrote the CSV only, without a word
    what.add_argument("--format", choices=("all", "json", "foxglove", "csv"), default=None,
                   help="what to write: all (default), json (the MCAP copy, receive times), "
                        "foxglove (<stem>.foxglove.mcap: simulated time, derived channels, "
                        "events) or csv")
    what.add_argument("--foxglove", action="store_const", dest="format", const="foxglove",
                   help="only the Foxglove-ready MCAP (= --format foxglove)")
    p.add_argument("--json", dest="json_out", metavar="OUT.mcap", default=None,
                   help="deprecated: write the JSON-encoded MCAP copy to this file "
                        "(use --out DIR --format json)")
    p.add_argument("--csv", dest="csv_dir", metavar="DIR", default=None,
                   help="write one CSV per topic into DIR (instead of <DIR>/<stem>-csv/)")
    p.set_defaults(func=_export)


# ---------------------------------------------------------------------------- helpers

def _warn_lost(log, cmd: str) -> None:
    from dess.log.index import lost_line
    line = lost_line(log)
    if line:
        sys.stderr.write(f"dess {cmd}: warning: {line}\n")
        sys.stderr.flush()


def _dump(obj) -> str:
    from dess.config.files import to_json
    return to_json(obj, indent=2, sort_keys=True)


# ---------------------------------------------------------------------------- replay

def _replay(args) -> int:
    from dess.log.index import open_log
    from dess.log.play import publish, select
    from dess.log.verify import verify
    if args.verify:
        bad = [o for o, v in (("--rate", args.rate), ("--max", args.max or None),
                               ("--clock", args.clock), ("--topics", args.topics),
                               ("--start", args.start), ("--end", args.end),
                               ("--as-run", args.as_run), ("--connect", args.connect),
                               ("--listen", args.listen)) if v is not None]
        if bad:
            raise UsageError(f"--verify publishes nothing: {', '.join(bad)} "
                             f"{'does' if len(bad) == 1 else 'do'} not apply")
        from dess.log.verify import segment_of
        log = open_log(args.log)
        seg = segment_of(log)
        if seg is not None:
            raise UsageError(seg)
        _warn_lost(log, "replay")
        r = verify(log, args.run)
        ext = r["external_agents"]
        ext_s = (f"; agent{'s' if len(ext) > 1 else ''} {', '.join(map(str, ext))} external "
                 f"(not dess agents: no used map), {r['external_setpoints']} setpoints not "
                 f"checked" if ext else "")
        if r["checked"] == 0:
            why = "; ".join(r["unchecked_reasons"][:3]) or "no setpoint could be checked"
            raise UsageError(f"{log.path}: none of {r['setpoints']} setpoints could be checked: "
                             f"{why}{ext_s}")
        if args.json:
            sys.stdout.write(_dump(r) + "\n")
        for reason in r["unchecked_reasons"]:
            sys.stderr.write(f"dess replay: unchecked: {reason}\n")
        if ext:
            sys.stderr.write(f"dess replay: not fully verified: agent{'s' if len(ext) > 1 else ''} "
                             f"{', '.join(map(str, ext))} sent setpoints without a used map (not "
                             f"dess agents): their inputs are unknown, their "
                             f"{r['external_setpoints']} setpoints are not checked\n")
        for why, g in r["ignored"].items():
            sys.stderr.write(f"dess replay: ignored by the plant: {g['setpoints']} {why} "
                             f"setpoint{'s' if g['setpoints'] > 1 else ''} ({g['why']}; "
                             f"{g['not_reproduced']} not the law's output): not checked\n")
        if r.get("computed_unlogged"):
            lost = {a: v["computed_unlogged"] for a, v in r["per_agent"].items()
                    if v.get("computed_unlogged")}
            sys.stderr.write(f"dess replay: {r['computed_unlogged']} step"
                             f"{'s' if r['computed_unlogged'] > 1 else ''} computed by the agents "
                             f"whose setpoints are not in the log ("
                             + ", ".join(f"agent {a}: {n}" for a, n in lost.items())
                             + "; dropped before the recorder, e.g. by the hub's rate limit: the "
                               "log's access counts): replayed, as the next setpoint shows\n")
        n_ign = sum(g["setpoints"] for g in r["ignored"].values())
        ign_s = f"; {n_ign} ignored by the plant (not checked)" if n_ign else ""
        trunc = "" if log.complete else " (log truncated)"
        rate = r["messages_per_s"]
        rate_s = f", {rate:,.0f} msgs/s" if rate else ""
        unchecked = f"; {r['unchecked']} unchecked" if r["unchecked"] else ""
        if r["mismatches"]:
            sys.stderr.write(f"dess replay: verify FAILED: {r['mismatches']} of {r['checked']} "
                             f"setpoints not reproduced; first mismatch: "
                             f"{r['first_mismatch_line']}{trunc}\n")
            cp = r.get("controller_plugin") or {}
            if cp.get("source_changed"):
                sys.stderr.write(f"dess replay: note: the source of controller {cp['spec']} "
                                 f"({cp['source_file']}) changed since the recording (sha256 "
                                 f"{cp['source_sha256_recorded'][:12]} recorded, "
                                 f"{cp['source_sha256_current'][:12]} now)\n")
            rv = r.get("revisions") or {}
            if rv.get("recorded") != rv.get("current") or "+dirty" in (rv.get("current") or ""):
                sys.stderr.write(f"dess replay: note: recorded by git revision "
                                 f"{rv.get('recorded') or 'unknown'}, verified with "
                                 f"{rv.get('current') or 'unknown'}: a change of the controller "
                                 f"code since the recording also shows as a mismatch\n")
            if not args.json:
                sys.stdout.write(f"verify FAILED: first mismatch {r['first_mismatch_line']}; "
                                 f"{r['mismatches']} of {r['checked']} setpoints differ"
                                 f"{unchecked}{ign_s}{ext_s}\n")
            return 1
        if not args.json:
            s0, s1 = r["steps"]
            part = "verify OK (partly: external agents)" if ext else "verify OK"
            sys.stdout.write(f"{part}: {r['checked']} of {r['setpoints']} setpoints of "
                             f"{len(r['agents'])} agents reproduced bit for bit (run {r['run']}, "
                             f"controller {r['controller']}, steps {s0}-{s1}){unchecked}{ign_s}"
                             f"{ext_s}; {r['messages']} messages in {r['elapsed_s']:.3f} s"
                             f"{rate_s}{trunc}\n")
        return 0

    # ---- publish
    if args.start is not None and args.end is not None and args.start > args.end:
        raise UsageError(f"--start {args.start:g} is after --end {args.end:g}")
    if args.as_run is not None:
        from dess.runtime.wire import run_id_arg
        run_id_arg(args.as_run)
    log = open_log(args.log)
    _warn_lost(log, "replay")
    if not select(log, args.topics, args.start, args.end):
        sample = ", ".join(sorted(log.channels)[:3])
        raise UsageError(f"nothing to replay: no message matches the topics/time selection "
                         f"(the log has {len(log.channels)} topics, e.g. {sample or 'none'})")
    from dess.runtime.process import StopFlag
    from dess.runtime.transport import TransportOptions, default_mode, endpoints_from_args
    connect, listen = endpoints_from_args(args)
    if args.connect is None and args.listen:
        connect = []                    # listening only: no default --connect
    t = TransportOptions(connect=connect, listen=listen, timeout_s=args.connect_timeout,
                         mode=None if args.access else default_mode(connect, listen, "peer"),
                         access=args.access, insecure=args.insecure)
    t.require_security("dess replay")
    session = t.open()
    stop = StopFlag()
    try:
        r = publish(log, session, rate=args.rate or 1.0, as_fast=args.max,
                    clock=args.clock or "log", topics=args.topics, start_s=args.start,
                    end_s=args.end, as_run=args.as_run,
                    wait_subscribers_s=args.wait_subscribers, stop=stop,
                    progress=not args.quiet)
    finally:
        stop.restore()
        try:
            session.close()
        except Exception:
            pass
    if args.json:
        sys.stdout.write(_dump(r) + "\n")
    else:
        how = "as fast as possible" if r["max"] else f"at rate {r['rate']:g} ({r['clock']} clock)"
        sys.stdout.write(f"replay: published {r['published']} of {r['selected']} messages on "
                         f"{r['topics']} topics {how} in {r['wall_s']:.3f} s"
                         + ("" if log.complete else "; log truncated (see warning)") + "\n")
    if r["interrupted"]:
        sys.stderr.write(f"dess replay: interrupted after {r['published']} of {r['selected']} "
                         f"messages\n")
        return 130
    return 0


# ---------------------------------------------------------------------------- report

def _report(args) -> int:
    from plant_server.metrics import stabilisation_text
    from dess.log.index import open_log
    from dess.log.access_report import access_text
    from dess.log.report import events_text, ranges_text, report
    log = open_log(args.log)
    _warn_lost(log, "report")
    draw = None
    if not args.no_fig:
        from dess.studies.plots import fig4 as draw
    r = report(log, args.out, run=args.run, draw=draw)
    src = r["source"]
    if src.get("angles_approximated"):
        sys.stderr.write(f"dess report: note: rotor angles {src['angles']}\n")
    if src["steps_missing"]:
        sys.stderr.write(f"dess report: warning: {log.path} lacks steps "
                         f"{ranges_text(src['steps_missing'])} of run {src['run']} "
                         f"({src['n_steps'] - src['steps_recorded']} of {src['n_steps']}): "
                         f"not a complete record of the run\n")
    if args.json:
        sys.stdout.write(_dump(r) + "\n")
        return 0
    st = r["stabilization_time_s"]
    line = (f"report: run {src['run']}: {'stable' if r['stable'] else 'UNSTABLE'}, stabilisation "
            f"{stabilisation_text(st, r)}, max angle spread "
            f"{r['max_angle_spread_deg']:.1f} deg"
            f"{' (approximated)' if src.get('angles_approximated') else ''}, max freq dev "
            f"{r['max_freq_dev_hz']:.4f} Hz, {src['steps_recorded']}/{src['n_steps']} steps"
            + ("" if log.complete else " (log truncated)")
            + (f"; INCOMPLETE: the log lacks steps {ranges_text(src['steps_missing'])} (the "
               f"metrics cover the recorded steps only)" if src["steps_missing"] else "")
            + (f"; {ev}" if (ev := events_text(src["runtime_events"])) else "")
            + _links_text(src["link_impairments"]) + _values_text(src["neighbour_values"])
            + "".join(f"; attack {a['from_s']:g}-{a['until_s']:g} s: {a['attack']}" for a in src.get("attacks", ()))
            + access_text(r["access"])
            + "; wrote " + ", ".join(r["files"].values()))
    sys.stdout.write(line + "\n")
    return 0


def _values_text(nv: dict) -> str:
    """Neighbour values the agents used stale or not at all ('' if every one was fresh)."""
    ages = {int(a): c for a, c in nv["age_steps"].items()}
    old = {a: c for a, c in ages.items() if a > 0}
    if not old and not nv["not_used"]:
        return ""
    parts = [f"{nv['used'] - sum(old.values())} fresh"]
    if old:
        parts.append(f"{sum(old.values())} older (up to {max(old)} steps)")
    if nv["not_used"]:
        parts.append(f"{nv['not_used']} not used")
    return "; neighbour values: " + ", ".join(parts)


def _links_text(li: dict) -> str:
    if "unknown" in li:
        return f"; links: {li['unknown']}"
    parts = li["links"] + li["changes"]
    return f"; impaired links: {'; '.join(parts)}" if parts else ""


# ---------------------------------------------------------------------------- export

def export_paths(log_path, out_dir=None) -> tuple:
    """(JSON MCAP copy, CSV directory) that ``dess export --out DIR`` writes."""
    from pathlib import Path
    lp = Path(log_path)
    if lp.is_dir():
        lp = lp / "run.mcap"
    d = Path(out_dir) if out_dir is not None else lp.parent
    return d / f"{lp.stem}.json.mcap", d / f"{lp.stem}-csv"


def foxglove_path(log_path, out_dir=None):
    """The Foxglove-ready MCAP that ``dess export`` writes: <DIR>/<stem>.foxglove.mcap."""
    j, _c = export_paths(log_path, out_dir)
    return j.with_name(j.name.replace(".json.mcap", ".foxglove.mcap"))


def _export(args) -> int:
    from dess.log.export import export_csv, export_json
    from dess.log.index import open_log
    fmt = args.format
    if args.json_out is not None:
        if args.out is not None or fmt is not None:
            raise UsageError("--json FILE cannot be combined with --out or --format")
    if args.json_out is not None or args.csv_dir is not None:
        if args.out is not None and args.csv_dir is not None:
            raise UsageError("--csv DIR cannot be combined with --out (use --out DIR --format csv)")
        json_out = args.json_out if args.json_out is not None else (
            None if fmt in (None, "csv") else export_paths(args.log, args.out)[0])
        csv_dir = args.csv_dir
    else:
        j, c = export_paths(args.log, args.out)
        json_out = j if fmt in (None, "all", "json") else None
        csv_dir = c if fmt in (None, "all", "csv") else None
    fox_out = foxglove_path(args.log, args.out) if fmt in (None, "all", "foxglove") and \
        args.json_out is None and args.csv_dir is None else None
    log = open_log(args.log)
    if args.json_out is not None:
        sys.stderr.write("dess export: warning: --json FILE is deprecated; use --out DIR "
                         "--format json (writes DIR/<stem>.json.mcap)\n")
    _warn_lost(log, "export")
    if not log.messages:             # nothing to export: say so, write nothing
        raise UsageError(f"{log.path}: no readable message"
                         + (f" ({log.lost})" if log.lost else "") + ": nothing to export")
    out = {}
    if json_out:
        out["json"] = export_json(log, json_out)
        sys.stdout.write(f"export: {out['json']['messages']} messages on "
                         f"{out['json']['topics']} topics -> {out['json']['out']} (json)\n")
    if fox_out:
        from dess.log.foxglove import export_foxglove
        out["foxglove"] = export_foxglove(log, fox_out)
        sys.stdout.write(f"export: {out['foxglove']['logged'] + out['foxglove']['events']} messages on "
                         f"{out['foxglove']['channels']} channels -> {out['foxglove']['out']} "
                         f"(foxglove: simulated time, derived channels, events)\n")
    if csv_dir:
        out["csv"] = export_csv(log, csv_dir)
        sys.stdout.write(f"export: {out['csv']['messages']} messages -> {out['csv']['files']} "
                         f"CSV files in {out['csv']['out']}\n")
    return 0


__all__ = ["register"]
