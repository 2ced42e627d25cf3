"""Communication graphs: adjacency, degree, Laplacian, checks, derivation from the Kron reduction.

Agents are the case's generators, numbered 1..N in the case's generator order (IEEE 39: MATPOWER
case39's, agent i at bus 29 + i, N = 10). A graph file (TOML) lists two-way ``edges = [[i, j],
...]`` and/or one-way ``links = [[j, i], ...]`` (j -> i: agent i receives generator j's speed);
``agents = N`` (optional) says how many agents it is for. With ``two_way = true`` (the paper's
assumption, the default) every link must also exist in the other direction. ``ring``,
``complete`` and ``none`` are generated for any N (:data:`GENERATED`; the files of those names are
their N = 10 instances); which graph a scenario gets for its case: :mod:`topology.for_case`.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from dess.config.errors import UsageError
from dess.config.files import read_toml

if TYPE_CHECKING:                 # numpy is imported where it is used: agents never need it
    import numpy as np

GRAPH_DIR = Path(__file__).parent


@dataclass(frozen=True)
class Graph:
    name: str
    links: frozenset          # {(j, i)}: j -> i
    ids: tuple = ()           # the agents 1..N (empty: 1..the largest id a link names)
    description: str = ""
    source: str = ""

    def __post_init__(self):
        if not self.ids:
            n = max((max(l) for l in self.links), default=0)
            object.__setattr__(self, "ids", tuple(range(1, n + 1)))

    def neighbours(self, i: int) -> list[int]:
        """Agents whose speed agent i receives (N_i in eq. 14)."""
        return sorted(j for (j, r) in self.links if r == i)

    @property
    def n(self) -> int:
        return len(self.ids)

    def adjacency(self) -> np.ndarray:
        """A_d with a[i, j] = 1 when agent i receives j (symmetric for two-way graphs)."""
        import numpy as np        # here, not at import: agent processes load graphs, never numpy
        A = np.zeros((self.n, self.n))
        for j, i in self.links:
            A[i - 1, j - 1] = 1.0
        return A

    def degree(self) -> np.ndarray:
        import numpy as np
        return np.diag(self.adjacency().sum(axis=1))

    def laplacian(self) -> np.ndarray:
        """L = D_g - A_d."""
        return self.degree() - self.adjacency()

    def edges(self) -> list[tuple[int, int]]:
        return sorted({tuple(sorted(l)) for l in self.links})

    def components(self) -> list[list[int]]:
        seen, comps = set(), []
        nb = {i: set() for i in self.ids}
        for j, i in self.links:
            nb[i].add(j); nb[j].add(i)
        for s in self.ids:
            if s in seen:
                continue
            stack, comp = [s], []
            seen.add(s)
            while stack:
                u = stack.pop(); comp.append(u)
                for v in nb[u] - seen:
                    seen.add(v); stack.append(v)
            comps.append(sorted(comp))
        return comps

    def is_connected(self) -> bool:
        return len(self.components()) == 1


def _pairs(raw, what, src, n):
    if not isinstance(raw, list):
        raise UsageError(f"{src}: '{what}' must be a list of [i, j] pairs")
    out = []
    for p in raw:
        if not (isinstance(p, list) and len(p) == 2
                and all(isinstance(x, int) and not isinstance(x, bool) for x in p)):
            raise UsageError(f"{src}: bad {what[:-1]} {p!r} (a pair of agent ids)")
        for x in p:
            if not 1 <= x <= (n or MAX_AGENTS):
                raise UsageError(f"{src}: agent {x} is not in the case (agents are 1..{n})" if n
                                 else f"{src}: bad agent id {x}")
        if p[0] == p[1]:
            raise UsageError(f"{src}: self loop on agent {p[0]}")
        out.append((p[0], p[1]))
    return out


MAX_AGENTS = 10000                # as the wire's sanity bound


def graph_from_dict(d: dict, src: str = "graph", n: int | None = None) -> Graph:
    """The graph a TOML table describes, for ``n`` agents (the case's generators: an id above n
    is a UsageError); n None: the file's ``agents``, else the largest id it names."""
    unknown = set(d) - {"name", "description", "edges", "links", "two_way", "source", "agents"}
    if unknown:
        raise UsageError(f"{src}: unknown key(s) {', '.join(sorted(unknown))}")
    size = d.get("agents")
    if size is not None and (isinstance(size, bool) or not isinstance(size, int)
                             or not 1 <= size <= MAX_AGENTS):
        raise UsageError(f"{src}: 'agents' must be a number of agents 1..{MAX_AGENTS}")
    if n is None:
        n = size
    links = set()
    for a, b in _pairs(d.get("edges", []), "edges", src, n):
        links.add((a, b)); links.add((b, a))
    one_way = _pairs(d.get("links", []), "links", src, n)
    links.update(one_way)
    if n is None and not links:
        # no case and no agents = N: a graph of no agent, which the agent was then "not in"
        # ("graph 'empty.toml' has agents 1..0")
        raise UsageError(f"{src}: names no agent: give agents = N (or edges / links)")
    if d.get("two_way", True):
        for j, i in one_way:
            if (i, j) not in links:
                raise UsageError(f"{src}: asymmetric two-way link {j}->{i} has no {i}->{j}")
    return Graph(name=str(d.get("name", src)), links=frozenset(links),
                 ids=tuple(range(1, n + 1)) if n else (),
                 description=str(d.get("description", "")), source=str(d.get("source", "")))


def ring(n: int) -> Graph:
    """Agents 1-2-...-n-1 in a ring, two-way (n = 2: one link; n = 1: none)."""
    links = set()
    for i in range(1, n + 1):
        j = i % n + 1
        if j != i:
            links.add((i, j)); links.add((j, i))
    return Graph("ring", frozenset(links), tuple(range(1, n + 1)),
                 f"Agents 1-2-...-{n}-1 in a ring, two-way.")


def complete(n: int) -> Graph:
    return Graph("complete", frozenset((j, i) for i in range(1, n + 1) for j in range(1, n + 1)
                                       if i != j), tuple(range(1, n + 1)),
                 "Every agent linked to every other, two-way.")


def no_links(n: int) -> Graph:
    return Graph("none", frozenset(), tuple(range(1, n + 1)),
                 "No communication links: coop then degenerates to the local PI.")


GENERATED = {"ring": ring, "complete": complete, "none": no_links}


def available() -> list[str]:
    return sorted(p.stem for p in GRAPH_DIR.glob("*.toml"))


def load_graph(name_or_path: str, n: int | None = None) -> Graph:
    """A named graph (a file of this folder; with ``n``, ``ring`` / ``complete`` / ``none`` are
    generated for n agents) or a TOML file, for ``n`` agents (None: as the file says). No numpy:
    agent processes call this."""
    if n is not None and name_or_path in GENERATED:
        return GENERATED[name_or_path](n)
    p = Path(name_or_path)
    if p.suffix != ".toml":
        p = GRAPH_DIR / f"{name_or_path}.toml"
        if not p.exists():
            raise UsageError(f"unknown topology {name_or_path!r} (available: {', '.join(available())}, or a .toml path)")
    d = read_toml(p, "topology file")
    return graph_from_dict(d, src=str(p.name), n=n)


def graph_toml(g: Graph) -> str:
    """The TOML text of ``g`` that :func:`load_graph` reads back as ``g`` (agents = N, one-way
    links where a link has no reverse)."""
    def q(s):
        return '"' + s.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'
    two = sorted(e for e in g.edges() if (e[0], e[1]) in g.links and (e[1], e[0]) in g.links)
    one = sorted(l for l in g.links if (l[1], l[0]) not in g.links)
    lines = [f"name = {q(g.name)}", f"description = {q(g.description)}"]
    if g.source:
        lines.append(f"source = {q(g.source)}")
    lines += [f"agents = {g.n}", f"two_way = {'false' if one else 'true'}",
              "edges = [" + ", ".join(f"[{a}, {b}]" for a, b in two) + "]"]
    if one:
        lines.append("links = [" + ", ".join(f"[{a}, {b}]" for a, b in one) + "]")
    return "\n".join(lines) + "\n"


def derive_strongest(absB: np.ndarray, k: int = 2) -> Graph:
    """The paper's rule (Sec. IV, Fig. 3): link each agent to the k generators with the largest
    |B_ij| of the Kron-reduced susceptance, links two-way."""
    import numpy as np
    n = absB.shape[0]
    links = set()
    for i in range(n):
        row = absB[i].astype(float).copy()
        row[i] = -np.inf
        for j in [j for j in np.argsort(-row, kind="stable") if j != i][:k]:   # n <= k: all
            links.add((i + 1, int(j) + 1)); links.add((int(j) + 1, i + 1))
    return Graph(name=f"strongest-{k}", links=frozenset(links), ids=tuple(range(1, n + 1)))


def connect_components(g: Graph, absB: np.ndarray) -> tuple[Graph, list[tuple[int, int]]]:
    """Join the components of g by adding, each time, the strongest |B_ij| link between two of them."""
    links = set(g.links)
    added = []
    while True:
        comps = Graph(g.name, frozenset(links), g.ids).components()
        if len(comps) == 1:
            return Graph(g.name + "-connected", frozenset(links), g.ids), added
        best = None
        for a in comps[0]:
            for other in comps[1:]:
                for b in other:
                    w = absB[a - 1, b - 1]
                    if best is None or w > best[0]:
                        best = (w, a, b)
        _, a, b = best
        links.add((a, b)); links.add((b, a))
        added.append((a, b))
