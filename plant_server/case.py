"""Case data: the built-in IEEE 39-bus network (MATPOWER case39) and machine table (Athay/Pai),
and ``case_for(sc)``, the one place a scenario's case is loaded (ieee39, or a PSS/E .raw + .dyr
or MATPOWER .m file through ``plant_server.cases``); the checks of a scenario against its case.

Every built-in number comes from a CSV file in ``plant_server/data`` whose header names its source.
"""
from __future__ import annotations

import csv
import io
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from dess.config.errors import UsageError
from dess.config.files import read_input_text
from plant_server.cases.base import Case  # noqa: F401  (the case structure; re-exported here)

DATA_DIR = Path(__file__).parent / "data"


def read_table(path: Path) -> dict[str, np.ndarray]:
    """Read a CSV whose lines starting with '#' are provenance comments; numeric columns."""
    text = read_input_text(path, "case table", errors="strict")
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    rows = list(csv.reader(io.StringIO("\n".join(lines))))
    if not rows:
        raise UsageError(f"case table {path} is empty")
    head, body = rows[0], rows[1:]
    try:
        cols = {h.strip(): np.array([float(r[j]) for r in body]) for j, h in enumerate(head)}
    except (ValueError, IndexError):
        raise UsageError(f"case table {path} has a malformed row") from None
    return cols


def line_text(item) -> str:
    """A trip item as written on the command line: A-B or A-B:CKT."""
    return f"{int(item[0])}-{int(item[1])}" + (f":{item[2]}" if len(item) > 2 else "")


# the [event] shorthand's defaults: the paper's disturbance on IEEE 39, no other case's
IEEE39_DISTURBANCE = (17, [[16, 17]])


def check_event(case: Case, sc) -> None:
    """UsageError unless the scenario's timeline fits ``case``: every bus, branch and generator
    it names exists and every event is possible in the state before it (the one check of a
    scenario against case data; dess.config.events owns the kinds)."""
    if (not getattr(sc, "events", None) and case.name != "ieee39"
            and (sc.fault_bus, [list(l) for l in sc.trip]) == IEEE39_DISTURBANCE):
        raise UsageError(f"case {case.name} has no default disturbance (fault at bus 17, trip 16-17 are the IEEE "
                         f"39 defaults): give --fault-bus N and --trip A-B (or --fault-bus none --trip none), or "
                         f"--event / [[events]]; to mean bus 17 and line 16-17 of this case, write the timeline: "
                         f"--event \"fault t_s={sc.t_fault_s:g} bus=17\" --event \"clear t_s={sc.t_clear_s:g} bus=17\" "
                         f"--event \"open t_s={sc.t_clear_s:g} branch=16-17\"")
    event_states(case, sc)
    if not ({"xdp_pu", "H_s"} <= set(case.mach)):
        raise UsageError(f"case {case.name} has no machine dynamics (x'd, H): give them in PSS/E dynamic data, "
                         f"--dyr FILE (a .raw or MATPOWER .m case gives the network and power flow only)")
    _announce(case, getattr(sc, "model", "classical"))


def event_states(case: Case, sc) -> list:
    """[(t, dess.config.events.GridState)] of the scenario's timeline on ``case`` (checked)."""
    from dess.config.events import states
    return states(sc, case, controller_params=_controller_params(sc), check_param=_param_check(sc))


def _controller_params(sc) -> tuple:
    """The names of the scenario's controller's parameters (what a `set` may change besides
    limit_frac); none when the controller cannot be resolved here (its own check says why)."""
    try:
        from agents.plugins import resolve
        return tuple(p.name for p in resolve(sc.controller).parameters)
    except UsageError:
        return ()


def _param_check(sc):
    """check(name, value): UsageError unless the scenario's controller takes ``value`` for its
    parameter ``name`` as it takes --param name=value (agents.plugins.effective_params)."""
    def check(name, value):
        from agents.plugins import effective_params
        try:
            effective_params(replace(sc, params={**(sc.params or {}), name: value}))
        except UsageError as e:
            raise UsageError(f"set of {name!r}: {e}") from None
    return check


_SAID: set = set()


def _announce(case: Case, model: str = "classical") -> None:
    """The readers' notes on stderr, once per case and process, once the scenario fits the case
    (so bad input stays one line); a note (model, text) only when that model runs."""
    if id(case) in _SAID:
        return
    _SAID.add(id(case))
    for note in case.notes:
        if isinstance(note, tuple):
            if note[0] != model:
                continue
            note = note[1]
        sys.stderr.write(f"dess: warning: {note}\n" if "ignored" in note else f"dess: {note}\n")


def load_case(directory: Path | str = DATA_DIR, prefix: str = "case39", machines: str = "machines_athay.csv") -> Case:
    d = Path(directory)
    bus = read_table(d / f"{prefix}_bus.csv")
    gen = read_table(d / f"{prefix}_gen.csv")
    branch = read_table(d / f"{prefix}_branch.csv")
    mach_raw = read_table(d / machines)
    order = []
    for b in gen["bus"].astype(int):
        hit = np.nonzero(mach_raw["bus"].astype(int) == b)[0]
        if len(hit) == 0:
            raise UsageError(f"no machine data for generator at bus {b}")
        order.append(int(hit[0]))
    mach = {k: v[order] for k, v in mach_raw.items()}
    return Case(base_mva=100.0, bus=bus, gen=gen, branch=branch, mach=mach,
                name="ieee39" if prefix == "case39" else prefix)


_CASES: dict = {}


def case_for(sc) -> Case:
    """The case a scenario names (``sc.case``: ieee39 or a .raw / .m file; ``sc.dyr``;
    ``sc.strict``), loaded once per process; the readers' notes go to stderr once."""
    strict = bool(getattr(sc, "strict", False))
    key = (sc.case, getattr(sc, "dyr", None), strict)
    hit = _CASES.get(key)
    if hit is None:
        if sc.case == "ieee39":
            if getattr(sc, "dyr", None):
                raise UsageError("--dyr goes with a PSS/E .raw case (--case FILE.raw); ieee39 has its own data")
            hit = load_case()
        elif Path(sc.case).is_dir():        # CSV tables D/<D>_bus.csv, _gen, _branch, machines.csv
            d = Path(sc.case)
            hit = replace(load_case(d, d.name, "machines.csv"), name=d.name)
        else:
            from plant_server.cases.registry import load_case_file
            from plant_server.powerflow import solve_power_flow
            hit = load_case_file(sc.case, getattr(sc, "dyr", None), strict=strict)
            pf = solve_power_flow(hit)          # UsageError here, before any output, if it diverges
            hit = replace(hit, notes=hit.notes + (f"case {hit.name}: {hit.n_bus} buses, {hit.n_gen} generators; power "
                                                  f"flow (Newton-Raphson) converged in {pf.iterations} iterations, "
                                                  f"mismatch {pf.mismatch:.1e} pu",))
        _CASES[key] = hit
    return hit


def case_name(case: str) -> str:
    """The name of a scenario's case in summaries: ieee39, or the file's stem (npcc for npcc.raw)."""
    return case if case == "ieee39" else Path(case).stem


def islands(case: Case, open_lines=()) -> list[list[int]]:
    """Bus sets connected through in-service branches once ``open_lines`` (trip items (A, B) or
    (A, B, CKT): one circuit each) are opened:
    a sorted list of sorted bus-number lists (one entry when the network stays connected)."""
    ids = case.bus_ids
    parent = list(range(case.n_bus))

    def root(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    on = case.branch["status"] > 0
    for item in open_lines:
        on = on.copy()
        on[case.line_index(item)] = False
    pos = {int(b): i for i, b in enumerate(ids)}
    for f, t, ok in zip(case.branch["fbus"].astype(int), case.branch["tbus"].astype(int), on):
        if ok:
            parent[root(pos[f])] = root(pos[t])
    groups: dict[int, list[int]] = {}
    for i, b in enumerate(ids):
        groups.setdefault(root(i), []).append(int(b))
    return sorted(sorted(g) for g in groups.values())


def island_generators(case: Case, bus_sets) -> list[list[int]]:
    """Generator numbers (1-based, the case's generator order) in each bus set."""
    gens = [int(b) for b in case.gen_buses]
    return [[k + 1 for k, b in enumerate(gens) if b in set(s)] for s in bus_sets]
