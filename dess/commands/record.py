"""``dess record``: record every message of a run to an MCAP file."""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from dess.config.errors import UsageError


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "record", help="record a run's messages to MCAP",
        description="Subscribe to dess/<run>/** and write every sample (raw msgpack payload, "
                    "receive wall time, simulated time) to an MCAP file. Stops on SIGINT/"
                    "SIGTERM or after the plant reports done.")
    p.add_argument("--run", required=True, metavar="RUN_ID", help="run id (A-Z a-z 0-9 _ -)")
    p.add_argument("--out", metavar="PATH", default=None,
                   help="output (default logs/<run>/run.mcap; written as segments <stem>-NNN.mcap "
                        "unless --segment-s 0, joined into it at a clean close)")
    from dess.runtime.transport import add_zenoh_arguments
    add_zenoh_arguments(p)              # --connect / --listen (repeatable), --connect-timeout
    p.add_argument("--mode", choices=("client", "peer", "router"), default=None,
                   help="Zenoh session mode (default: client if it only connects, else peer)")
    p.add_argument("--metadata-json", metavar="FILE", default=None,
                   help="JSON object written into the MCAP metadata (name -> record; e.g. the "
                        "resolved run configuration). Without a dess.scenario record here the "
                        "recorder takes the scenario from the plant (plant/config)")
    p.add_argument("--ready-file", metavar="FILE", default=None,
                   help="write this file once subscribed (for process supervisors)")
    p.add_argument("--no-stop-after-done", dest="stop_after_done", action="store_false",
                   help="keep recording after the plant's done status")
    p.add_argument("--segment-s", type=float, default=1.0, metavar="S",
                   help="close a complete segment file (<stem>-NNN.mcap) every S seconds, so "
                        "a killed recorder loses at most about S s (default 1; 0: one file)")
    p.add_argument("--print-counts", action="store_true",
                   help="print a one-line JSON summary (message counts) on stdout at the end")
    p.set_defaults(func=_handler)


def load_metadata_json(path: str) -> dict:
    from dess.config.files import read_input
    raw = read_input(path)
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise UsageError(f"{path} is not UTF-8 text (byte {e.start}): metadata must be a "
                         f"JSON object") from None
    try:
        obj = json.loads(text)
    except json.JSONDecodeError as e:
        raise UsageError(f"{path} is not valid JSON: {e.msg} (line {e.lineno})") from None
    if not isinstance(obj, dict):
        raise UsageError(f"{path}: metadata must be a JSON object (name -> record)")
    return obj


def _handler(args: argparse.Namespace) -> int:
    from dess.log.recorder import RecorderOptions, record_main
    from dess.runtime.process import check_ready_file
    from dess.runtime.transport import TransportOptions, endpoints_from_args
    from dess.runtime.wire import run_id_arg
    run_id_arg(args.run)
    if args.out and Path(args.out).is_dir():
        # recorded into segments beside it, then "could not join the segments into DIR" at the end
        raise UsageError(f"--out {args.out} is a folder: give the log file (e.g. {Path(args.out) / 'run.mcap'})")
    _check_not_overwritten(args.out, _segment_s(args.segment_s))
    check_ready_file(args.ready_file)
    connect, listen = endpoints_from_args(args)
    if args.connect is None and args.listen:
        connect = []                    # listening only: no default --connect
    transport = TransportOptions(connect=connect, listen=listen, mode=args.mode,
                                 timeout_s=args.connect_timeout, listening_mode="peer",
                                 access=args.access, insecure=args.insecure)
    transport.require_security("dess record")
    metadata = load_metadata_json(args.metadata_json) if args.metadata_json else {}
    return record_main(RecorderOptions(
        run=args.run, transport=transport, out=args.out, metadata=metadata,
        ready_file=args.ready_file, stop_after_done=args.stop_after_done,
        print_counts=args.print_counts, segment_s=_segment_s(args.segment_s)))


def _check_not_overwritten(out, segment_s) -> None:
    """An existing --out that is not an MCAP log, or any existing --out with --segment-s 0 (one
    file, opened for writing), would be lost: refused (segments join an existing log in)."""
    if not out or not Path(out).is_file():
        return
    from dess.log.reader import MAGIC
    try:
        with open(out, "rb") as f:
            head = f.read(len(MAGIC))
    except OSError as e:
        raise UsageError(f"cannot read --out {out}: {e.strerror or e}") from None
    if head != MAGIC:
        raise UsageError(f"--out {out} exists and is not an MCAP log: not overwritten (give another file)")
    if segment_s is None:
        raise UsageError(f"--out {out} exists: --segment-s 0 would overwrite it (give another file, or "
                         f"record in segments, which join it in)")


def _segment_s(v: float) -> float | None:
    import math
    if v == 0:
        return None
    if not (math.isfinite(v) and 0.05 <= v <= 86400):
        raise UsageError(f"--segment-s must be 0 (one file) or 0.05..86400 s, got {v:g}")
    return v
