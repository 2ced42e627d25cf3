"""Case data: the IEEE 39-bus network (MATPOWER case39) and the machine table (Athay/Pai).

Every number comes from a CSV file in ``plant_server/data`` whose header names its source.
"""
from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dess.config.errors import UsageError

DATA_DIR = Path(__file__).parent / "data"


def read_table(path: Path) -> dict[str, np.ndarray]:
    """Read a CSV whose lines starting with '#' are provenance comments; numeric columns."""
    try:
        text = Path(path).read_text()
    except OSError as e:
        raise UsageError(f"cannot read case table {path}: {e.strerror}") from None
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


@dataclass(frozen=True)
class Case:
    """A power-flow case plus classical machine data, in pu on ``base_mva``."""
    base_mva: float
    bus: dict[str, np.ndarray]       # columns of case39_bus.csv
    gen: dict[str, np.ndarray]       # columns of case39_gen.csv
    branch: dict[str, np.ndarray]    # columns of case39_branch.csv
    mach: dict[str, np.ndarray]      # columns of machines_athay.csv, ordered as gen

    @property
    def bus_ids(self) -> np.ndarray:
        return self.bus["bus"].astype(int)

    @property
    def gen_buses(self) -> np.ndarray:
        return self.gen["bus"].astype(int)

    @property
    def n_bus(self) -> int:
        return len(self.bus["bus"])

    @property
    def n_gen(self) -> int:
        return len(self.gen["bus"])

    def bus_index(self, bus: int) -> int:
        idx = np.nonzero(self.bus_ids == int(bus))[0]
        if len(idx) == 0:
            raise UsageError(f"unknown bus {bus} (case has buses {self.bus_ids.min()}..{self.bus_ids.max()})")
        return int(idx[0])

    def branch_index(self, a: int, b: int) -> int:
        f, t = self.branch["fbus"].astype(int), self.branch["tbus"].astype(int)
        idx = np.nonzero(((f == a) & (t == b)) | ((f == b) & (t == a)))[0]
        if len(idx) == 0:
            raise UsageError(f"no line {a}-{b} in the case")
        return int(idx[0])


def check_event(case: Case, sc) -> None:
    """UsageError unless the scenario's fault bus and tripped lines exist in ``case`` (the one
    check of a scenario against case data; ``sc`` needs ``fault_bus`` and ``trip``)."""
    if sc.fault_bus is not None:
        case.bus_index(sc.fault_bus)
    for a, b in sc.trip:
        case.branch_index(a, b)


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
    return Case(base_mva=100.0, bus=bus, gen=gen, branch=branch, mach=mach)


_CASES: dict = {}


def case_for(sc) -> Case:
    """The case a scenario names (``sc.case``, ``sc.dyr``), loaded once per process."""
    key = (sc.case, getattr(sc, "dyr", None))
    hit = _CASES.get(key)
    if hit is None:
        if sc.case != "ieee39" and Path(sc.case).is_dir():     # CSV tables D/<D>_bus.csv ...
            d = Path(sc.case)
            hit = _CASES[key] = load_case(d, d.name, "machines.csv")
            return hit
        if sc.case != "ieee39":
            raise UsageError(f"unknown case {sc.case!r} (ieee39, or a .raw / .m file)")
        hit = _CASES[key] = load_case()
    return hit


def islands(case: Case, open_lines=()) -> list[list[int]]:
    """Bus sets connected through in-service branches once ``open_lines`` (pairs A-B) are opened:
    a sorted list of sorted bus-number lists (one entry when the network stays connected)."""
    ids = case.bus_ids
    parent = list(range(case.n_bus))

    def root(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    on = case.branch["status"] > 0
    for a, b in open_lines:
        on = on.copy()
        on[case.branch_index(a, b)] = False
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
