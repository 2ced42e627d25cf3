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


def screen_points(base: Scenario, ctrls: list[str], branches=None,
                  reclose_s: float | None = None) -> list[tuple[dict, Scenario]]:
    """One point per contingency and controller; ``reclose_s``: the opened branch recloses that
    long after the clearing (a timeline: fault, clear, open, close after_clear_s; the CCT moves
    the reclosing with the clearing)."""
    from plant_server.case import case_for, line_text
    pts = []
    for bus, item in contingencies(branches, case_for(base)):
        for ctl in ctrls:
            params = base.params if ctl == base.controller else {}
            if reclose_s is None:
                sc = base.replace(fault_bus=bus, trip=[item], controller=ctl, params=params)
            else:
                sc = base.replace(fault_bus=None, trip=[], controller=ctl, params=params,
                                  events=_reclosing(base, bus, item, reclose_s))
            pts.append(({"fault_bus": bus, "trip": line_text(item), "controller": ctl}, sc))
    return pts


def _reclosing(base: Scenario, bus: int, item, after_s: float) -> list[dict]:
    t0, t1 = base.t_fault_s, base.t_clear_s
    return [{"kind": "fault", "t_s": t0, "bus": bus, "r_pu": base.fault_r_pu, "x_pu": base.fault_x_pu},
            {"kind": "clear", "t_s": t1, "bus": bus}, {"kind": "open", "t_s": t1, "branch": list(item)},
            {"kind": "close", "after_clear_s": after_s, "branch": list(item)}]


def generator_points(base: Scenario, ctrls: list[str], with_fault: bool = False) -> list[tuple[dict, Scenario]]:
    """N-1 of generators: every generator tripped at the base's t_fault_s (``with_fault``: with the
    base's fault, cleared as the shorthand says with its lines opened, the generator tripped at
    the clearing: the CCT is then computed too)."""
    from dess.config.events import shorthand
    from plant_server.case import case_for
    n = case_for(base).n_gen
    if with_fault and base.fault_bus is None:
        raise UsageError("--with-fault needs the base scenario's fault (--fault-bus)")
    pts = []
    for g in range(1, n + 1):
        for ctl in ctrls:
            if with_fault:
                evs = [e.as_dict() for e in shorthand(base)] + [{"kind": "gen_trip", "t_s": base.t_clear_s, "gen": g}]
            else:
                evs = [{"kind": "gen_trip", "t_s": base.t_fault_s, "gen": g}]
            sc = base.replace(fault_bus=None, trip=[], controller=ctl, events=evs,
                              params=base.params if ctl == base.controller else {})
            pts.append(({"gen": g, "controller": ctl}, sc))
    return pts


def ranked_generators(rows: list[dict], by: str = "spread") -> list[dict]:
    """Worst first: lost synchronism, then the largest angle spread (or frequency deviation)."""
    key = "max_angle_spread_deg" if by == "spread" else "max_freq_dev_hz"
    return sorted(rows, key=lambda r: (bool(r.get("stable")), -(r.get(key) or 0.0), r["gen"], r["controller"]))


_ORDER = {"unstable_everywhere": 0, "found": 1, "stable_to_limit": 2, "islanded": 3}


def ranked(rows: list[dict]) -> list[dict]:
    """Weakest first: unstable at every clearing time, then by CCT, then stable to t_max, then islanded."""
    return sorted(rows, key=lambda r: (_ORDER.get(r.get("status"), 4),
                                       r["cct_s"] if r.get("cct_s") is not None else math.inf,
                                       r["fault_bus"], r["trip"], r["controller"]))


def parse_branches(spec: str | None) -> list[tuple[int, int]] | None:
    if spec is None:                     # not given: every branch ("" is refused: it ran them all)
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
