"""An agent started by dess run takes the run's graph from a file (--graph) and loads neither the
case nor numpy (the start-up of N agent processes); without it, the scenario's graph for its case."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from dess.config.scenario import Scenario
from helpers import subprocess_env
from topology.for_case import graph_for
from topology.graph import graph_toml

KUNDUR = str(Path(__file__).resolve().parents[1] / "data" / "kundur")

CODE = """
import sys
from dess.cli import build_parser
from dess.commands.runtime import scenario_from_cli
from agents.agent import AgentOptions, agent_graph
from agents.core import AgentCore
from dess.runtime.links_config import links_for_scenario
args = build_parser(["dess.commands.runtime"]).parse_args(sys.argv[1:])
sc = scenario_from_cli(args)
g = agent_graph(sc, AgentOptions(run=args.run, graph=args.graph))
AgentCore(int(args.id), sc, g.neighbours(int(args.id)))
links_for_scenario(sc, g)
print(g.n, g.neighbours(int(args.id)),
      sorted({m.split('.')[0] for m in sys.modules} & {"numpy", "scipy", "numba", "plant_server"}))
"""


def _agent(tmp_path, *extra):
    scen = tmp_path / "scenario.json"
    scen.write_text(json.dumps(Scenario(case=KUNDUR).to_dict()))
    r = subprocess.run([sys.executable, "-c", CODE, "agent", "--id", "2", str(scen), "--run", "x",
                        "--connect", "tcp/127.0.0.1:9", *extra], env=subprocess_env(),
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    return r.stdout.split("\n")[0]


def test_agent_with_the_runs_graph_file_imports_no_numpy(tmp_path):
    g = graph_for(Scenario(case=KUNDUR))
    (tmp_path / "graph.toml").write_text(graph_toml(g))
    assert _agent(tmp_path, "--graph", str(tmp_path / "graph.toml")) == f"4 {g.neighbours(2)} []"


def test_agent_without_a_graph_file_derives_it_for_the_case(tmp_path):
    g = graph_for(Scenario(case=KUNDUR))
    out = _agent(tmp_path)
    assert out.startswith(f"4 {g.neighbours(2)} ") and "numpy" in out
