"""The layers are one-way: every import of the project's modules (at module level and inside
functions, found by an AST scan) goes to the same layer or one below, and no modules import each
other in a cycle. docs/architecture.md describes the layers."""
from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("dess", "plant_server", "agents", "topology")

# bottom up; a module belongs to the layer of the longest prefix that names it
LAYERS = [
    ("config", ("dess", "dess.config")),            # "dess": the package itself (its version)
    ("runtime", ("dess.runtime",)),
    ("domain", ("plant_server", "agents", "topology")),
    ("log", ("dess.log",)),
    ("studies", ("dess.studies",)),
    ("apps", ("dess.apps",)),                        # process applications: launcher, hubs, clients
    ("commands", ("dess.commands", "dess.cli")),
]
RANK = {name: n for n, (name, _) in enumerate(LAYERS)}


def layer_of(mod: str) -> str:
    best, best_len = None, -1
    for name, prefixes in LAYERS:
        for p in prefixes:
            if (mod == p or mod.startswith(p + ".")) and len(p) > best_len:
                best, best_len = name, len(p)
    assert best is not None, mod
    return best


def modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for f in (ROOT / pkg).rglob("*.py"):
            parts = f.relative_to(ROOT).with_suffix("").parts
            out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = f
    return out


def imports(mod: str, path: Path, known: set[str]) -> set[str]:
    """The project modules ``mod`` imports (relative imports resolved; ``from p import m`` is
    the module p.m when that is a module, else p)."""
    pkg = mod if path.name == "__init__.py" else mod.rpartition(".")[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg.split(".")
                base = base[: len(base) - (node.level - 1)]
                src = ".".join(base + ([node.module] if node.module else []))
            else:
                src = node.module or ""
            names = [f"{src}.{a.name}" if f"{src}.{a.name}" in known else src for a in node.names]
        else:
            continue
        for n in names:
            while n and n not in known:          # import a.b.c of a module a.b: the module a.b
                n = n.rpartition(".")[0]
            if n and n != mod:
                out.add(n)
    return out


def _graph():
    mods = modules()
    known = set(mods)
    return {m: imports(m, p, known) for m, p in mods.items()}


def test_every_import_goes_to_the_same_layer_or_below():
    bad = []
    for m, deps in sorted(_graph().items()):
        for d in sorted(deps):
            if RANK[layer_of(d)] > RANK[layer_of(m)]:
                bad.append(f"{m} ({layer_of(m)}) imports {d} ({layer_of(d)})")
    assert not bad, "\n".join(bad)


def test_no_import_cycles():
    g = _graph()
    index, low, on, stack, sccs = {}, {}, set(), [], []

    def visit(v):                              # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in g[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                sccs.append(sorted(comp))

    for v in sorted(g):
        if v not in index:
            visit(v)
    assert not sccs, f"import cycles: {sccs}"


def test_the_scan_sees_imports_inside_functions():
    g = _graph()
    # dess.cli imports its command modules lazily, inside functions, by name; the commands
    # import the studies inside their handlers
    assert any(d.startswith("dess.studies") for d in g["dess.commands.physics"])


def test_process_applications_are_their_own_layer():
    # the launcher, the conformance hub, the router and the links client are apps, not studies
    # or commands; the commands that start them only call them
    g = _graph()
    assert layer_of("dess.apps.run") == "apps" and RANK["studies"] < RANK["apps"] < RANK["commands"]
    assert {"dess.apps.run", "dess.apps.router"} <= g["dess.commands.runtime"]
    assert "dess.apps.links" in g["dess.commands.links"]
    assert "dess.apps.agent_check" in g["dess.commands.agent_check"]
    assert not any(m.startswith("dess.studies.") and m.rpartition(".")[2] in
                   ("run", "run_faults", "agent_check") for m in g)


def test_no_module_over_about_500_lines():
    big = {m: n for m, p in modules().items() if (n := len(p.read_text().splitlines())) > 550}
    assert not big, big


def test_topology_takes_data_not_the_plants_private_names():
    # topology.for_case derives its graphs from the Kron |B| it is given (or builds it with the
    # network's public classes): no `from plant_server... import _name`
    bad = []
    for m, p in modules().items():
        if not m.startswith("topology"):
            continue
        for node in ast.walk(ast.parse(p.read_text())):
            if isinstance(node, ast.ImportFrom) and not (node.module or "").startswith("topology"):
                bad += [f"{m}: {node.module}.{a.name}" for a in node.names if a.name.startswith("_")]
    assert not bad, bad
