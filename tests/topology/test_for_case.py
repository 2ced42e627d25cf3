"""Graphs for any case (topology.for_case.graph_for): generated ring/complete/none for N agents,
the paper's rule derived from the case's Kron reduction, files checked against the case's agents,
and the TOML a run hands its agents."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from dess.config.errors import UsageError
from dess.config.scenario import Scenario
from plant_server.case import case_for
from topology.for_case import derived_graph, graph_for, kron_abs_b
from topology.graph import GENERATED, graph_toml, load_graph

KUNDUR = str(Path(__file__).resolve().parents[1] / "data" / "kundur")


def test_generated_graphs_for_ten_are_the_shipped_files():
    for name, make in GENERATED.items():
        assert make(10).links == load_graph(name).links and load_graph(name).ids == tuple(range(1, 11))
    assert load_graph("ring", 4).neighbours(1) == [2, 4]
    assert load_graph("ring", 2).links == {(1, 2), (2, 1)} and load_graph("ring", 1).links == set()
    assert load_graph("complete", 48).neighbours(48) == list(range(1, 48))
    assert load_graph("none", 3).ids == (1, 2, 3) and not load_graph("none", 3).links


def test_ieee39_paper_derived_equals_the_published_file():
    """The general derivation, run on IEEE 39, gives exactly topology/paper*.toml."""
    case = case_for(Scenario())
    for name in ("paper", "paper-connected"):
        assert derived_graph(name, kron_abs_b(case)).links == load_graph(name).links, name
        assert graph_for(Scenario(topology=name)).links == load_graph(name).links


def test_kundur_paper_graph_derived_from_its_kron_reduction():
    sc = Scenario(case=KUNDUR, topology="paper")
    g = graph_for(sc)
    assert g.ids == (1, 2, 3, 4) and "derived for case kundur" in g.description
    B = kron_abs_b(case_for(sc))
    assert B.shape == (4, 4)
    for i in g.ids:          # each agent's two strongest couplings are among its neighbours
        row = B[i - 1].copy()
        row[i - 1] = -np.inf
        strongest = {int(j) + 1 for j in np.argsort(-row)[:2]}
        assert strongest <= set(g.neighbours(i)), (i, strongest)
    assert g.is_connected()
    assert graph_for(sc.replace(topology="paper-connected")).links >= g.links
    assert graph_for(sc.replace(topology="ring")).links == load_graph("ring", 4).links


def test_a_graph_naming_an_agent_the_case_lacks(tmp_path):
    p = tmp_path / "g.toml"
    p.write_text("edges = [[1, 2], [3, 5]]\n")
    with pytest.raises(UsageError, match=r"g.toml: agent 5 is not in the case \(agents are 1..4\)"):
        graph_for(Scenario(case=KUNDUR, topology=str(p)))
    g = graph_for(Scenario(topology=str(p)))              # ieee39: agents 1..10
    assert g.ids == tuple(range(1, 11)) and g.neighbours(5) == [3]


@pytest.mark.parametrize("g", [load_graph("paper"), load_graph("ring", 7), load_graph("none", 3),
                               load_graph("complete", 5)])
def test_graph_toml_round_trip(tmp_path, g):
    p = tmp_path / "g.toml"
    p.write_text(graph_toml(g))
    back = load_graph(str(p))
    assert (back.links, back.ids, back.name, back.description) == (g.links, g.ids, g.name, g.description)


def test_graph_toml_one_way_links(tmp_path):
    from topology.graph import graph_from_dict
    g = graph_from_dict({"links": [[3, 4]], "edges": [[1, 2]], "two_way": False}, n=5)
    p = tmp_path / "g.toml"
    p.write_text(graph_toml(g))
    back = load_graph(str(p))
    assert back.links == g.links and back.ids == (1, 2, 3, 4, 5)
