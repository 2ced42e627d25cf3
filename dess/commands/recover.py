"""``dess recover FILE``: rebuild a complete, indexed MCAP file from a truncated one."""
from __future__ import annotations

import argparse
import json
import sys


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "recover", help="rebuild a complete MCAP file from a truncated one",
        description="Read FILE up to its truncation or first broken record (every complete "
                    "chunk), and write every message read, with its channels, schemas and "
                    "metadata, to a new file with a summary and indexes that any MCAP reader "
                    "opens. Prints one line: how many messages were recovered, what was lost.")
    p.add_argument("file", metavar="FILE.mcap", help="the damaged file (one segment of a run)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--out", metavar="OUT.mcap", default=None,
                   help="where to write it (default <stem>.recovered.mcap beside FILE)")
    g.add_argument("--in-place", action="store_true",
                   help="replace FILE (atomically) with the recovered file")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(func=_handler)


def _handler(args: argparse.Namespace) -> int:
    from dess.log.recover import line, recover
    r = recover(args.file, args.out, in_place=args.in_place, require_messages=True)
    sys.stdout.write((json.dumps(r, sort_keys=True) if args.json else line(r)) + "\n")
    return 0
