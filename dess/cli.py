"""The ``dess`` command line.

Each subcommand lives in its own module exposing ``register(subparsers)``; the module's
handler returns an exit code. :class:`dess.config.errors.UsageError` becomes a one-line message on
stderr and exit code 2, with nothing written.

``dess COMMAND ...`` imports only the module that owns COMMAND (``COMMANDS``): the twelve
processes of ``dess run`` start without the physics commands' imports (numpy, scipy), and
``dess --help`` or an unknown command builds the whole parser.
"""
from __future__ import annotations

import argparse
import importlib
import re
import sys

from dess.config.errors import UsageError

# subcommand modules, in the order ``dess --help`` lists them
SUBCOMMAND_MODULES = [
    "dess.commands.physics",     # simulate, cct, eig, kron, paper
    "dess.commands.runtime",     # run, plant, agent, router  (distributed runtime)
    "dess.commands.record",      # record
    "dess.commands.recover",     # recover (a truncated MCAP into a complete one)
    "dess.commands.sweep",       # sweep delay / drop
    "dess.commands.replay",      # replay, report, export (MCAP logs)
    "dess.commands.links",       # links set (impairment changes while a run goes)
    "dess.commands.controllers", # controllers (built-ins and plug-ins, with their parameters)
    "dess.commands.agent_check", # agent-check, schemas (agents in other languages)
    "dess.commands.access",      # access init (identities and the hub's ACL)
    "dess.commands.compose",     # compose (docker-compose.yml for a scenario's case)
    "dess.commands.study",       # study, screen (parameter studies, N-1 screening; local or Dask)
    "dess.commands.view",        # view (a run in Foxglove: live, or from its log)
]


# which module registers each command (tests check this against what the modules register)
COMMANDS = {
    "simulate": "dess.commands.physics", "cct": "dess.commands.physics", "eig": "dess.commands.physics",
    "kron": "dess.commands.physics", "paper": "dess.commands.physics",
    "run": "dess.commands.runtime", "plant": "dess.commands.runtime", "agent": "dess.commands.runtime",
    "router": "dess.commands.runtime",
    "record": "dess.commands.record", "recover": "dess.commands.recover",
    "sweep": "dess.commands.sweep",
    "replay": "dess.commands.replay", "report": "dess.commands.replay", "export": "dess.commands.replay",
    "links": "dess.commands.links",
    "controllers": "dess.commands.controllers",
    "agent-check": "dess.commands.agent_check", "schemas": "dess.commands.agent_check",
    "access": "dess.commands.access", "compose": "dess.commands.compose",
    "study": "dess.commands.study", "screen": "dess.commands.study",
    "view": "dess.commands.view",
}


# a negative number as an option's value, exponent included: argparse's own pattern has none, so
# "--beta -1e-3" was "argument --beta: expected one argument" (-inf and -nan too: the value's
# check then says what is wrong with it)
_NEGATIVE_NUMBER = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$|^-(inf|nan)$", re.IGNORECASE)


class _Parser(argparse.ArgumentParser):
    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self._negative_number_matcher = _NEGATIVE_NUMBER

    def error(self, message):  # one line, exit 2 (argparse's default prints usage too)
        sys.stderr.write(f"dess: error: {message}\n")
        raise SystemExit(2)


def build_parser(modules: list[str] | None = None) -> argparse.ArgumentParser:
    """The parser with the commands of ``modules`` (default: all of them)."""
    p = _Parser(prog="dess", description="dess: distributed controllers of fast energy storage for "
                "transient stability (IEEE 39-bus), in process and over Eclipse Zenoh. Every option "
                "defaults to the paper's scenario; see README.md.")
    from dess import __version__
    p.add_argument("--version", action="version", version=f"dess {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for name in SUBCOMMAND_MODULES if modules is None else modules:
        try:
            mod = importlib.import_module(name)
        except ModuleNotFoundError as e:
            if e.name == name:      # module not written yet
                continue
            raise
        mod.register(sub)
    return p


def _command_module(argv: list[str]) -> str | None:
    """The module owning the command in ``argv`` (its first word, before any option), if known."""
    first = argv[0] if argv else None
    return COMMANDS.get(first) if first is not None else None


def main(argv: list[str] | None = None) -> int:
    if argv is None:                  # the process's own command line: its end, see end_process
        from dess.runtime.process import end_process
        return end_process(_main(sys.argv[1:]))
    return _main(list(argv))


def _main(argv: list[str]) -> int:
    mod = _command_module(argv)
    parser = build_parser([mod] if mod else None)
    args = parser.parse_args(argv)
    try:
        rc = args.func(args)
    except UsageError as e:
        sys.stderr.write(f"dess: error: {e}\n")
        return 2
    except KeyboardInterrupt:
        sys.stderr.write("dess: interrupted\n")
        return 130
    return int(rc or 0)


if __name__ == "__main__":
    raise SystemExit(main())
