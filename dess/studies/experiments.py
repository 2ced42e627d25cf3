"""The paper's experiments: critical clearing time, clearing-time sweeps, eigenvalues.

Every CCT names its horizon and criterion. The search assumes stability is monotone in the
clearing time near the boundary: it brackets upward from the scenario's clearing time (or
downward when that is already unstable), then bisects to ``tol``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dess.config.errors import UsageError
from dess.config.events import first_fault, timeline, with_first_fault_duration
from dess.config.scenario import Scenario
from dess.studies.simulate import simulate
from plant_server.metrics import controller_fields
from agents.plugins import effective_params


def is_stable(sc: Scenario, case=None) -> bool:
    return bool(simulate(sc, stop_when_unstable=True, case=case).summary()["stable"])


# what a CCT search found; only "found" carries a critical clearing time
CCT_STATUS = ("found", "stable_to_limit", "unstable_everywhere", "islanded")
# The least time after the clearing over which a stable verdict means something: one swing of
# the slowest electromechanical mode of IEEE 39 (0.62 Hz, `dess eig --controller none`) takes
# 1.6 s, and a machine still swinging away is not yet out of step. A CCT judged over less is
# reported with a warning (``CCTResult.warnings``).
JUDGE_MIN_S = 2.0


@dataclass
class CCTResult:
    cct_s: float | None        # the critical clearing time; None unless status == "found"
    lo_s: float | None         # largest stable clearing time tried (None: none was stable)
    hi_s: float | None         # smallest unstable clearing time tried (None: stable up to t_max)
    runs: int
    horizon_s: float
    criterion: str
    tol_s: float
    t_max_s: float = 1.0       # top of the search range (clearing time)
    status: str = "found"      # one of CCT_STATUS
    islands: list | None = None   # bus sets of the post-fault network when the trip islands it
    t_max_asked_s: float | None = None   # the search limit asked for, when the horizon cut it to t_max_s
    t_fault_s: float = 0.0

    @property
    def judged_s(self) -> float | None:
        """How long after the clearing the verdict at the CCT (or at t_max) was judged, s."""
        c = self.cct_s if self.status == "found" else self.t_max_s if self.status == "stable_to_limit" else None
        return None if c is None else self.horizon_s - self.t_fault_s - c

    @property
    def warnings(self) -> list[str]:
        """One line each: the search limit cut by the horizon; a verdict judged too soon after the clearing."""
        out = []
        if self.t_max_asked_s is not None:
            out.append(f"the search limit is cut from {self.t_max_asked_s:g} s to {self.t_max_s:g} s: the horizon "
                       f"tf = {self.horizon_s:g} s ends {self.t_max_s:g} s after the fault")
        j = self.judged_s
        if j is not None and j < JUDGE_MIN_S - 1e-9:
            what = f"the CCT {self.cct_s:.3f} s" if self.status == "found" else f"stable up to {self.t_max_s:g} s"
            out.append(f"{what} is judged only {j:.2f} s after the clearing (tf = {self.horizon_s:g} s; one swing "
                       f"of IEEE 39's slowest mode takes 1.6 s): give --tf of at least "
                       f"{self.t_fault_s + (self.t_max_asked_s or self.t_max_s) + JUDGE_MIN_S:g} s")
        return out

    def describe(self) -> str:
        """One line: the CCT, or what the search found instead."""
        if self.status == "found":
            return f"{self.cct_s:.3f} s"
        if self.status == "stable_to_limit":
            return f"stable up to t_max = {self.t_max_s:.3f} s (no CCT in the search range)"
        if self.status == "islanded":
            return (f"none: the trip islands the network into {len(self.islands or [])} parts "
                    f"({'; '.join(' '.join(map(str, b)) for b in self.islands or [])})")
        down_to = f", down to {self.hi_s:.3f} s" if self.hi_s is not None else ""
        return f"none found (unstable at every clearing time tried{down_to})"

    def to_dict(self) -> dict:
        d = {"cct_s": self.cct_s, "status": self.status, "bracket_s": [self.lo_s, self.hi_s],
             "runs": self.runs, "tol_s": self.tol_s, "t_max_s": self.t_max_s,
             "horizon_s": self.horizon_s, "criterion": self.criterion}
        if self.status == "stable_to_limit":
            d["stable_up_to_s"] = self.t_max_s
        if self.islands is not None:
            d["islands"] = self.islands
        d["judged_after_clearing_s"] = self.judged_s
        if self.warnings:
            d["warnings"] = self.warnings
        return d


def post_fault_islands(sc: Scenario, case=None) -> list[list[int]] | None:
    """The bus sets of the network after sc's trip when it splits the generators into more than
    one island (sorted lists of sorted buses, all islands), else None. An island of loads only
    (no generator) does not count: the machines stay in one synchronous system."""
    from plant_server.case import case_for, event_states, island_generators, islands
    if sc.events:                 # a timeline: the network after any of its events
        c = case if case is not None else case_for(sc)
        for _t, st in event_states(c, sc):
            parts = islands(c, list(st.open.values()))
            alive = [[g for g in gs if g - 1 not in st.gens_out] for gs in island_generators(c, parts)]
            if sum(1 for g in alive if g) > 1:
                return parts
        return None
    if not sc.trip:
        return None
    c = case if case is not None else case_for(sc)
    parts = islands(c, sc.trip)
    with_gens = sum(1 for g in island_generators(c, parts) if g)
    return parts if with_gens > 1 else None


def islanding_message(sc: Scenario, parts, case=None) -> str:
    """One line: which trip islands the network and what each island holds."""
    from plant_server.case import case_for, island_generators, line_text
    c = case if case is not None else case_for(sc)
    gens = island_generators(c, parts)
    main = max(range(len(parts)), key=lambda i: (len(gens[i]), len(parts[i])))
    cut = [f"buses {' '.join(map(str, b))} (" + (f"generator{'s' if len(g) > 1 else ''} "
           f"{', '.join(map(str, g))}" if g else "no generator") + ")"
           for i, (b, g) in enumerate(zip(parts, gens)) if i != main]
    trip = ", ".join(line_text(l) for l in sc.trip) if not sc.events else \
        ", ".join(line_text(e.branch) for e in timeline(sc) if e.kind == "open")
    return (f"the trip of {trip} islands the network: {'; '.join(cut)} cut off from the rest "
            f"(generators {', '.join(map(str, gens[main]))})")


def _criterion(sc: Scenario) -> str:
    return f"max rotor-angle spread < {sc.max_angle_deg:g} deg over {sc.tf_s:g} s"


def bisect(stable, lo: float, hi: float, tol: float, moved=None) -> tuple[float, float]:
    """Narrow a bracket (``lo`` stable, ``hi`` unstable) to ``tol``: the CCT lies in [lo, hi).
    ``moved(lo, hi)``, if given, hears each new bracket."""
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        if stable(mid):
            lo = mid
        else:
            hi = mid
        if moved:
            moved(lo, hi)
    return lo, hi


def cct_result(sc: Scenario, lo, hi, runs: int, tol: float, t_max: float) -> CCTResult:
    """The CCTResult of a search that ended with the bracket [lo, hi] (None: no such end)."""
    if lo is None:
        status, val = "unstable_everywhere", None
    elif hi is None:
        status, val = "stable_to_limit", None
    else:
        status, val = "found", round(lo, max(0, int(-math.floor(math.log10(tol)))))
    return CCTResult(val, lo, hi, runs, sc.tf_s, _criterion(sc), tol, t_max_s=t_max, status=status,
                     t_fault_s=sc.t_fault_s)


def cct(sc: Scenario, tol: float = 1e-3, t_max: float = 1.0, progress=None, case=None) -> CCTResult:
    """Critical clearing time of sc's fault (sc.clear_s is only the starting guess)."""
    if not (tol > 0 and math.isfinite(tol)):
        raise UsageError(f"--tol must be a positive number, got {tol}")
    fault, duration = first_fault(sc)       # the shorthand's or the timeline's first fault
    if fault is None:
        raise UsageError("a CCT needs a fault (--fault-bus, or a fault event)")
    if duration is None:
        raise UsageError("a CCT moves the clearing of the first fault: give it a clear event at an absolute time t_s")
    later = max([float(d["after_clear_s"]) for d in sc.events if "after_clear_s" in d] + [0.0])
    asked = t_max
    t_max = min(t_max, sc.tf_s - fault.values["t_s"] - later - (1e-6 if later else 0.0))   # all inside tf
    asked = asked if t_max < asked else None
    if tol >= t_max:
        # the search halves down only while above tol: with --tol 10 it tried 1 s alone and said
        # "none found (unstable at every clearing time tried)" of a fault coop clears in 0.2 s
        raise UsageError(f"--tol {tol:g} s is not below the search limit {t_max:g} s"
                         f"{' (cut by the horizon tf)' if asked is not None else ''}: give a finer --tol")
    parts = post_fault_islands(sc, case)
    if parts is not None:
        # generators in different islands have no common frequency: the angle-spread criterion
        # (and so a CCT) means nothing there, whatever the clearing time
        return CCTResult(None, None, None, 0, sc.tf_s, _criterion(sc), tol, t_max_s=t_max,
                         status="islanded", islands=parts, t_max_asked_s=asked, t_fault_s=sc.t_fault_s)
    runs = 0

    def stable(c):
        nonlocal runs
        runs += 1
        ok = is_stable(with_first_fault_duration(sc, c), case=case)
        if progress:
            progress(runs, c, ok, lo, hi)
        return ok

    lo, hi = None, None
    c = min(max(duration, tol), t_max)
    step = 0.05
    if stable(c):
        lo = c
        while hi is None:
            c2 = min(lo + step, t_max)
            if c2 <= lo + 1e-12:
                break
            if stable(c2):
                lo = c2
                step *= 2
            else:
                hi = c2
    else:
        hi = c
        while lo is None:
            c2 = hi / 2
            if c2 < tol:
                break
            if stable(c2):
                lo = c2
            else:
                hi = c2
    def moved(a, b):                  # the progress callback sees the current bracket
        nonlocal lo, hi
        lo, hi = a, b
    if lo is not None and hi is not None:
        bisect(stable, lo, hi, tol, moved)
    r = cct_result(sc, lo, hi, runs, tol, t_max)
    r.t_max_asked_s = asked
    return r


class _RunProgress:
    """The CCT / clearing-sweep progress callback cb(n, c, ok, lo, hi) on a dess.runtime.progress line."""

    def __init__(self, label: str, stream=None):
        from dess.runtime.progress import Progress
        self.p = Progress(label, stream=stream)

    def __call__(self, n, c, ok, lo, hi):
        self.p.update(None, f"run {n:2d}  clear={c * 1e3:7.2f} ms  {'stable  ' if ok else 'unstable'}")

    def close(self):
        self.p.close()


def stderr_progress(label: str, stream=None) -> _RunProgress:
    """Progress callback cb(n, c, ok, lo, hi) for cct / clearing_sweep; call cb.close() at the end
    (in place on a terminal, throttled whole lines in a log)."""
    return _RunProgress(label, stream)


def clearing_sweep(sc: Scenario, clear_times, progress=None) -> list[dict]:
    """Summary per clearing time (for Fig. 5)."""
    out = []
    for n, c in enumerate(clear_times):
        s = simulate(sc.replace(clear_s=float(c))).summary()
        s["clear_s"] = float(c)
        out.append(s)
        if progress:
            progress(n + 1, c, s["stable"], None, None)
    return out


def eig(sc: Scenario, form: str = "exact") -> dict:
    if sc.model == "detailed":
        from plant_server.detailed.linear import eig_detailed
        return eig_detailed(sc)
    from plant_server.linear import closed_loop, eigenvalues, linearize, sampled_closed_loop, spectral_radius
    from plant_server.plant import Plant
    from topology.for_case import graph_for
    plant = Plant(sc)
    lm = linearize(plant, form)
    L = graph_for(sc, plant.case).laplacian()
    ev_o = eigenvalues(lm.A_o)
    ev_c = eigenvalues(closed_loop(lm, sc, L))
    tol = 1e-7
    Phi = sampled_closed_loop(lm, sc, L)
    ev_d = np.linalg.eigvals(Phi)
    rho = spectral_radius(Phi)
    return {"sampled_spectral_radius": rho,
            "sampled_stable": bool(rho < 1 + 1e-9 and sc.controller != "none"),
            "sampled_eigs": [[float(e.real), float(e.imag)] for e in ev_d],
            "Ts_s": sc.Ts_s, "integrator": effective_params(sc).get("integrator", sc.integrator),"open": [[float(e.real), float(e.imag)] for e in ev_o],
            "closed": [[float(e.real), float(e.imag)] for e in ev_c],
            "controller": sc.controller, **controller_fields(sc), "topology": sc.topology, "form": form,
            "storage_model": sc.storage_model,
            "open_max_real": float(ev_o.real.max()), "closed_max_real": float(ev_c.real.max()),
            "closed_asymptotically_stable": bool(ev_c.real.max() < -tol),
            "note": "open/closed: continuous time (eqs. 12-20), no saturation, at the pre-fault operating point; "
                    "sampled_*: the same loop sampled every Ts with ZOH and the controller as implemented "
                    "(spectral radius > 1: small-signal unstable; = 1: a neutral mode such as the common angle)"}

