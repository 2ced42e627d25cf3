"""Communication graphs: adjacency, degree, Laplacian, checks, derivation from the Kron reduction.

Agents are numbered 1..10 in MATPOWER case39 generator order (agent i at bus 29 + i).
A graph file (TOML) lists two-way ``edges = [[i, j], ...]`` and/or one-way ``links = [[j, i], ...]``
(j -> i: agent i receives generator j's speed). With ``two_way = true`` (the paper's assumption,
the default) every link must also exist in the other direction.
"""
from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from dess.config.errors import UsageError

if TYPE_CHECKING:                 # numpy is imported where it is used: agents never need it
    import numpy as np

GRAPH_DIR = Path(__file__).parent
N_AGENTS = 10


@dataclass(frozen=True)
class Graph:
    name: str
    links: frozenset          # {(j, i)}: j -> i
    ids: tuple = tuple(range(1, N_AGENTS + 1))
    description: str = ""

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


def _pairs(raw, what, src):
    if not isinstance(raw, list):
        raise UsageError(f"{src}: '{what}' must be a list of [i, j] pairs")
    out = []
    for p in raw:
        if not (isinstance(p, list) and len(p) == 2 and all(isinstance(x, int) for x in p)):
            raise UsageError(f"{src}: bad {what[:-1]} {p!r} (a pair of agent ids)")
        for x in p:
            if not 1 <= x <= N_AGENTS:
                raise UsageError(f"{src}: unknown generator {x} (agents are 1..{N_AGENTS})")
        if p[0] == p[1]:
            raise UsageError(f"{src}: self loop on agent {p[0]}")
        out.append((p[0], p[1]))
    return out


def graph_from_dict(d: dict, src: str = "graph") -> Graph:
    unknown = set(d) - {"name", "description", "edges", "links", "two_way", "source"}
    if unknown:
        raise UsageError(f"{src}: unknown key(s) {', '.join(sorted(unknown))}")
    links = set()
    for a, b in _pairs(d.get("edges", []), "edges", src):
        links.add((a, b)); links.add((b, a))
    one_way = _pairs(d.get("links", []), "links", src)
    links.update(one_way)
    if d.get("two_way", True):
        for j, i in one_way:
            if (i, j) not in links:
                raise UsageError(f"{src}: asymmetric two-way link {j}->{i} has no {i}->{j}")
    return Graph(name=str(d.get("name", src)), links=frozenset(links), description=str(d.get("description", "")))


def available() -> list[str]:
    return sorted(p.stem for p in GRAPH_DIR.glob("*.toml"))


def load_graph(name_or_path: str) -> Graph:
    p = Path(name_or_path)
    if p.suffix != ".toml":
        p = GRAPH_DIR / f"{name_or_path}.toml"
        if not p.exists():
            raise UsageError(f"unknown topology {name_or_path!r} (available: {', '.join(available())}, or a .toml path)")
    try:
        d = tomllib.loads(p.read_text())
    except OSError as e:
        raise UsageError(f"cannot read topology file {p}: {e.strerror or e}") from None
    except tomllib.TOMLDecodeError as e:
        raise UsageError(f"topology file {p} is not valid TOML: {e}") from None
    return graph_from_dict(d, src=str(p.name))


def derive_strongest(absB: np.ndarray, k: int = 2) -> Graph:
    """The paper's rule (Sec. IV, Fig. 3): link each agent to the k generators with the largest
    |B_ij| of the Kron-reduced susceptance, links two-way."""
    import numpy as np
    n = absB.shape[0]
    links = set()
    for i in range(n):
        row = absB[i].astype(float).copy()
        row[i] = -np.inf
        for j in np.argsort(-row, kind="stable")[:k]:
            links.add((i + 1, int(j) + 1)); links.add((int(j) + 1, i + 1))
    return Graph(name=f"strongest-{k}", links=frozenset(links))


def connect_components(g: Graph, absB: np.ndarray) -> tuple[Graph, list[tuple[int, int]]]:
    """Join the components of g by adding, each time, the strongest |B_ij| link between two of them."""
    links = set(g.links)
    added = []
    while True:
        comps = Graph(g.name, frozenset(links)).components()
        if len(comps) == 1:
            return Graph(g.name + "-connected", frozenset(links)), added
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
