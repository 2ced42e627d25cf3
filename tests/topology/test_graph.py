import numpy as np
import pytest

from dess.config.errors import UsageError
from topology.graph import available, connect_components, derive_strongest, graph_from_dict, load_graph


def _kron_absB():
    from dess.commands.physics import kron_data
    return kron_data()[1]


def test_shipped_graphs():
    assert {"paper", "paper-connected", "ring", "complete", "none"} <= set(available())
    for name in available():
        g = load_graph(name)
        L = g.laplacian()
        assert np.allclose(L, L.T) and np.allclose(L.sum(axis=1), 0)
    assert load_graph("complete").neighbours(3) == [1, 2, 4, 5, 6, 7, 8, 9, 10]
    assert load_graph("ring").neighbours(1) == [2, 10]


def test_paper_graph_is_the_literal_rule_and_splits_in_two():
    B = _kron_absB()
    g = derive_strongest(B, k=2)
    assert set(g.links) == set(load_graph("paper").links)
    assert g.components() == [[1, 2, 3, 8, 9, 10], [4, 5, 6, 7]]
    gc, added = connect_components(g, B)
    assert added == [(3, 6)]
    assert set(gc.links) == set(load_graph("paper-connected").links)
    assert load_graph("paper-connected").is_connected()


@pytest.mark.parametrize("d,msg", [
    ({"edges": [[1, 11]]}, "agent 11 is not in the case \\(agents are 1..10\\)"),
    ({"edges": [[2, 2]]}, "self loop"),
    ({"links": [[3, 4]]}, "asymmetric two-way link 3->4"),
    ({"edges": "x"}, "list"),
    ({"edges": [[1, 2]], "colour": 1}, "unknown key"),
])
def test_bad_graph_files(d, msg):
    with pytest.raises(UsageError, match=msg):
        graph_from_dict(d, n=10)


def test_one_way_links_allowed_when_declared():
    g = graph_from_dict({"links": [[3, 4]], "two_way": False})
    assert g.neighbours(4) == [3] and g.neighbours(3) == []


def test_unknown_topology_name_and_bad_file(tmp_path):
    with pytest.raises(UsageError, match="unknown topology"):
        load_graph("nope")
    p = tmp_path / "bad.toml"
    p.write_text("edges = [[1, 2]")
    with pytest.raises(UsageError, match="not valid TOML"):
        load_graph(str(p))
