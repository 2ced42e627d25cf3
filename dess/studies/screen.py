"""N-1 screening (``dess screen``): every in-service branch of the case faulted at each of its two
end buses and opened at clearing, the CCT of each contingency for each controller. A trip that
islands the generators gets status "islanded" and the bus sets (no CCT: no common frequency)."""
from __future__ import annotations

import math

from dess.config.errors import UsageError
from dess.config.scenario import Scenario


def contingencies(branches: list[tuple[int, int]] | None = None, case=None) -> list[tuple[int, list]]:
    """(fault bus, trip item) for every in-service branch (or those of ``branches``), at A then B;
    the item is [A, B], or [A, B, CKT] where A-B has parallel circuits."""
    c = case
    on_ = c.branch["status"] > 0
    f, t, cks = c.branch["fbus"].astype(int), c.branch["tbus"].astype(int), c.branch_ckts
    pairs = [frozenset((int(a), int(b))) for a, b in zip(f, t)]
    items = []
    for k in range(len(f)):
        if on_[k]:
            parallel = pairs.count(pairs[k]) > 1
            items.append([int(f[k]), int(t[k])] + ([cks[k]] if parallel else []))
    if branches is not None:
        for item in branches:
            c.line_index(item)           # UsageError: no such line (or an ambiguous A-B)
        want = {(frozenset(x[:2]), str(x[2]) if len(x) > 2 else None) for x in branches}
        items = [x for x in items if (frozenset(x[:2]), None) in want
                 or (frozenset(x[:2]), x[2] if len(x) > 2 else None) in want]
    return [(bus, item) for item in items for bus in item[:2]]


def screen_points(base: Scenario, ctrls: list[str], branches=None) -> list[tuple[dict, Scenario]]:
    from plant_server.case import case_for, line_text
    pts = []
    for bus, item in contingencies(branches, case_for(base)):
        for ctl in ctrls:
            sc = base.replace(fault_bus=bus, trip=[item], controller=ctl,
                              params=base.params if ctl == base.controller else {})
            pts.append(({"fault_bus": bus, "trip": line_text(item), "controller": ctl}, sc))
    return pts


_ORDER = {"unstable_everywhere": 0, "found": 1, "stable_to_limit": 2, "islanded": 3}


def ranked(rows: list[dict]) -> list[dict]:
    """Weakest first: unstable at every clearing time, then by CCT, then stable to t_max, then islanded."""
    return sorted(rows, key=lambda r: (_ORDER.get(r.get("status"), 4),
                                       r["cct_s"] if r.get("cct_s") is not None else math.inf,
                                       r["fault_bus"], r["trip"], r["controller"]))


def parse_branches(spec: str | None) -> list[tuple[int, int]] | None:
    if not spec:
        return None
    out = []
    for s in spec.split(","):
        try:
            a, _, ckt = s.strip().partition(":")
            a, b = a.split("-")
            out.append((int(a), int(b), ckt) if ckt else (int(a), int(b)))
        except ValueError:
            raise UsageError(f"--branches is a comma list of A-B or A-B:CKT (e.g. 16-17,4-5), got {spec!r}") from None
    return out
