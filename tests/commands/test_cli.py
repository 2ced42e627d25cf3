"""The ``dess`` entry point: each command is parsed by a parser holding only its own module, and
the processes of ``dess run`` start without numpy."""
import importlib
import subprocess
import sys

from dess.cli import COMMANDS, SUBCOMMAND_MODULES, _Parser


def test_command_map_matches_what_the_modules_register():
    seen = {}
    for name in SUBCOMMAND_MODULES:
        p = _Parser(prog="dess")
        sub = p.add_subparsers(dest="command", parser_class=_Parser)
        importlib.import_module(name).register(sub)
        for cmd in sub.choices:
            seen[cmd] = name
    assert seen == COMMANDS


def test_agent_recorder_and_router_commands_import_no_numpy():
    """Parsing their command lines and importing their code leaves numpy out (10-12 processes
    per run each save its import)."""
    code = """
import sys
from dess.cli import build_parser, COMMANDS
argv = {"agent": ["agent", "--id", "1", "--run", "r1"], "record": ["record", "--run", "r1"],
        "router": ["router"]}
for cmd, a in argv.items():
    build_parser([COMMANDS[cmd]]).parse_args(a)
import agents.agent, agents.core, dess.runtime.links, topology.graph, dess.log.recorder, dess.runtime.wire, dess.runtime.transport
from topology.graph import load_graph
load_graph("paper").neighbours(1)
print("numpy" in sys.modules)
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"


def test_help_and_unknown_command_use_the_whole_parser():
    p = subprocess.run([sys.executable, "-m", "dess.cli", "nosuch"], capture_output=True, text=True,
                       timeout=60)
    assert p.returncode == 2 and p.stderr.count("\n") == 1
    for cmd in COMMANDS:
        assert repr(cmd) in p.stderr
