"""N-1 screening (``dess screen``): every in-service branch of the case faulted at each of its two
end buses and opened at clearing, the CCT of each contingency for each controller. A trip that
islands the generators gets status "islanded" and the bus sets (no CCT: no common frequency)."""
from __future__ import annotations

import math

from dess.config.errors import UsageError
from dess.config.scenario import Scenario


def contingencies(branches: list[tuple[int, int]] | None = None, case=None) -> list[tuple[int, tuple[int, int]]]:
    """(fault bus, (A, B)) for every in-service branch (or those of ``branches``), at A then B."""
    from plant_server.plant import _shared_network
    c = _shared_network(case)[0]
    on = [(int(a), int(b)) for a, b, s in zip(c.branch["fbus"], c.branch["tbus"], c.branch["status"]) if s > 0]
    if branches is not None:
        for a, b in branches:
            c.branch_index(a, b)          # UsageError: no such line
        want = {frozenset(x) for x in branches}
        on = [x for x in on if frozenset(x) in want]
    return [(bus, br) for br in on for bus in br]


def screen_points(base: Scenario, ctrls: list[str], branches=None) -> list[tuple[dict, Scenario]]:
    pts = []
    for bus, (a, b) in contingencies(branches):
        for ctl in ctrls:
            sc = base.replace(fault_bus=bus, trip=[[a, b]], controller=ctl,
                              params=base.params if ctl == base.controller else {})
            pts.append(({"fault_bus": bus, "trip": f"{a}-{b}", "controller": ctl}, sc))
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
            a, b = s.strip().split("-")
            out.append((int(a), int(b)))
        except ValueError:
            raise UsageError(f"--branches is a comma list of A-B (e.g. 16-17,4-5), got {spec!r}") from None
    return out
