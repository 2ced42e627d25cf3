"""The communication graph of a scenario for its case: the one place ``sc.topology`` is resolved.

* a ``.toml`` file: as written, for the case's N agents (an agent the case lacks: UsageError);
* ``ring``, ``complete``, ``none``: generated for N;
* ``paper``, ``paper-connected``: on IEEE 39 the published files (``topology/paper*.toml``); on
  any other case derived by the same rule from that case's Kron reduction (the paper's Fig. 3:
  each agent linked two-way to the two generators with the largest |B_ij| of the network reduced
  to the generator terminal buses, loads as admittances; ``-connected``: components joined by
  their strongest coupling, :func:`topology.graph.connect_components`). Two machines at one bus
  share its row, so they are each other's strongest coupling.

Needs the case (numpy): an agent process started by ``dess run`` is given the resolved graph as
a file instead (``dess agent --graph``), so it never imports numpy.
"""
from __future__ import annotations

from pathlib import Path

from topology.graph import GENERATED, Graph, connect_components, derive_strongest, load_graph

DERIVED = ("paper", "paper-connected")
PUBLISHED_CASE = "ieee39"           # the case the files paper*.toml were derived for


def kron_abs_b(case):
    """|B| of the case's network Kron-reduced to its generator terminal buses (pre-fault, the
    case's power flow), machine order: the data :func:`derived_graph` takes."""
    import numpy as np
    from plant_server.network import Network
    from plant_server.powerflow import solve_power_flow
    net = Network(case, solve_power_flow(case))
    return np.abs(net.kron_terminal().imag)


def derived_graph(name: str, B, case_name: str = "") -> Graph:
    """``paper`` / ``paper-connected`` derived from ``B``, the |B_ij| of a case's Kron-reduced
    susceptance (:func:`kron_abs_b`)."""
    g = derive_strongest(B, k=2)
    what = f" for case {case_name}" if case_name else ""
    if name == "paper":
        return Graph("paper", g.links, g.ids,
                     f"The paper's rule (Sec. IV, Fig. 3) derived{what}: each agent linked two-way "
                     f"to the two generators with the largest |B_ij| of the Kron-reduced "
                     f"susceptance; components {g.components()}.",
                     "derived: topology.graph.derive_strongest(|B_kron|, k=2)")
    gc, added = connect_components(g, B)
    return Graph("paper-connected", gc.links, gc.ids,
                 f"The paper's rule derived{what}, components joined by their strongest "
                 f"coupling (added {[list(e) for e in added]}).",
                 "derived: topology.graph.connect_components(paper, |B_kron|)")


def origin(sc) -> str:
    """Where the scenario's graph comes from, for summaries: a file, generated for N, derived
    from the case's Kron reduction, or IEEE 39's published file."""
    topo = str(sc.topology)
    if topo.endswith(".toml"):
        return f"file {topo}"
    if topo in GENERATED:
        return "generated for the case's agents"
    if topo in DERIVED and getattr(sc, "case", PUBLISHED_CASE) != PUBLISHED_CASE:
        return f"derived from the Kron reduction of case {Path(str(sc.case)).name}"
    return f"published file topology/{topo}.toml"


def graph_for(sc, case=None) -> Graph:
    """The graph of scenario ``sc`` (``sc.topology``) for its case (``case``: the loaded
    ``plant_server.case.case_for(sc)``, loaded here if not given); UsageError if the graph names
    an agent the case lacks or does not exist."""
    if case is None:
        from plant_server.case import case_for
        case = case_for(sc)
    n = case.n_gen
    topo = str(sc.topology)
    if topo in DERIVED and getattr(sc, "case", PUBLISHED_CASE) != PUBLISHED_CASE:
        return derived_graph(topo, kron_abs_b(case), Path(str(sc.case)).name)
    return load_graph(topo, n)      # a file, a generated one, IEEE 39's published paper*.toml
