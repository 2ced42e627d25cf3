"""The controller states ``dess replay --verify`` (:mod:`dess.log.verify`) keeps for an agent
when the log cannot tell which one the agent had: steps it computed whose setpoints never reached
the log (the hub's rate limit), and states that clipped (saturated) setpoints cannot tell apart."""
from __future__ import annotations

import copy
import itertools


# the search for steps an agent computed whose setpoints are not in the log: at most this many
# such steps between two recorded ones, each neighbour's value from one of its last
# UNLOGGED_AGE steps (what a real-time agent had heard), at most UNLOGGED_TRIES replays per
# step; at most MAX_STATES controller states kept while clipped setpoints cannot tell them apart
# (one lost step of an agent with three neighbours: up to 1 + 3^3 = 28)
UNLOGGED_RUN = 2
UNLOGGED_AGE = 3
UNLOGGED_TRIES = 2048
MAX_STATES = 64


def neighbour_steps(rm, j: int, m: int, lo, hi) -> list:
    """The steps of neighbour j's value agent i may have used at step m, the newest first: an
    agent takes each neighbour's newest value from a step <= m, and that newest only grows, so
    it lies between the step used at the agent's previous recorded step (``lo``) and the one
    used at the next (``hi``); at most UNLOGGED_AGE of them, those in the log. Without both
    bounds (or none in the log between them): the last UNLOGGED_AGE recorded steps <= m."""
    if lo is not None and hi is not None and lo <= min(m, hi):
        c = [s for s in range(min(m, hi), lo - 1, -1) if (j, s) in rm.meas][:UNLOGGED_AGE]
        if c:
            return c
    return [s for s in range(m, max(-1, m - UNLOGGED_AGE), -1) if (j, s) in rm.meas]


def unlogged(core, i: int, skipped: list, k: int, own, vals, u, rm, heard, u_before=None,
             budget=None):
    """The hypotheses that agent ``i`` computed some of the steps ``skipped`` (its controller
    stepped) though their setpoints are not in the log: for each subset of at most UNLOGGED_RUN
    of them (the most steps first) and each choice of every neighbour's value among the steps
    it may have been from (:func:`neighbour_steps`, between the ``used`` records ``u_before``
    of the previous recorded step and ``u`` of step ``k``; the newest first), a copy of
    ``core`` replayed through them with their own recorded meas, then through step ``k``.
    Yields (core, P_s, sat, steps computed). ``budget``: [replays left, whether a subset was
    left out for want of them] (default: UNLOGGED_TRIES), shared by the caller's searches."""
    used = u["used"] if u is not None else {}
    before = u_before["used"] if u_before is not None else {}
    nbrs = sorted(int(x) for x in used if int(x) != i)
    budget = budget if budget is not None else [UNLOGGED_TRIES, False]
    for r in range(min(len(skipped), UNLOGGED_RUN), 0, -1):
        for steps in itertools.combinations(reversed(skipped), r):
            steps = sorted(steps)
            owns = [rm.meas.get((i, m)) for m in steps]
            if any(o is None for o in owns):
                continue
            owns = [heard(i, o) for o in owns]
            choices = []
            for m in steps:
                for j in nbrs:
                    c = [heard(j, rm.meas[(j, s)])
                         for s in neighbour_steps(rm, j, m, before.get(str(j)), used.get(str(j)))]
                    choices.append(c or [None])
            n = 1
            for c in choices:
                n *= len(c)
            if n > budget[0]:
                budget[1] = True
                continue
            budget[0] -= n
            for combo in itertools.product(*choices):
                trial = copy.deepcopy(core)
                it = iter(combo)
                for m, o in zip(steps, owns):
                    v = {j: x for j in nbrs if (x := next(it)) is not None}
                    trial.compute(o, v, m)
                P_s, sat = trial.compute(own, vals, k)
                yield trial, P_s, sat, len(steps)


def step_states(states: list, i: int, k: int, own, vals, ref, skipped: list, u, rm, heard, same,
                 u_before=None):
    """Every candidate controller state of agent ``i`` - ``states``: [(core, steps computed
    unlogged so far)], the reported one first - stepped at ``k``: as it is (the ``skipped``
    steps not computed) and, when that does not reproduce the recorded setpoint ``ref`` or
    reproduces it only clipped, with some of them computed (:func:`unlogged`). Returns
    (kept, first, overflow): the stepped states that reproduce ``ref`` (all of them without a
    ``ref``), in that order, at most MAX_STATES, as (core, P_s, sat, unlogged); the first
    state's own result, for the mismatch when none does; and whether a hypothesis may have been
    left out (MAX_STATES reached, or UNLOGGED_TRIES spent), so that none reproducing a later
    setpoint would not show a mismatch."""
    search = bool(skipped) and ref is not None
    kept, first = [], None
    budget = [UNLOGGED_TRIES, False]
    full = False
    for c, n_c in states:
        t = copy.deepcopy(c) if search else c
        P_s, sat = t.compute(own, vals, k)
        if first is None:
            first = (t, P_s, sat, n_c)
        ok = ref is None or same(ref, P_s, sat)
        if ok:
            kept.append((t, P_s, sat, n_c))
        if search and (not ok or sat) and not full:   # a clipped output hides the state behind it
            for t2, P2, sat2, n2 in unlogged(c, i, skipped, k, own, vals, u, rm, heard,
                                             u_before, budget):
                if same(ref, P2, sat2):
                    if not sat2:                 # unclipped: it is the state
                        kept.append((t2, P2, sat2, n_c + n2))
                        break
                    if len(kept) >= MAX_STATES:
                        full = True
                        break
                    kept.append((t2, P2, sat2, n_c + n2))
    overflow = full or budget[1] or len(kept) > MAX_STATES
    return kept[:MAX_STATES], first, overflow
