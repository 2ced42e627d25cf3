"""One agent's control step, shared by the in-process simulator and the agent process.

The agent holds its controller and, for each neighbour, the latest value heard from it.
Missing neighbour data: the last value is held; once it is older than the scenario's
``stale_limit_s`` the neighbour leaves the consensus terms (proportional and integral) until a
fresh value arrives; a neighbour never heard from contributes nothing.
"""
from __future__ import annotations

import math

from agents.controllers import make_controller, uses_neighbours


class AgentCore:
    def __init__(self, i: int, sc, neighbours: list[int]):
        self.i = int(i)
        self.sc = sc
        self.neighbours = sorted(int(j) for j in neighbours) if uses_neighbours(sc.controller) else []
        self.ctrl = make_controller(sc)
        self.last: dict[int, tuple[int, float]] = {}     # j -> (k_j, d_omega_j) latest heard
        self.stale_steps = sc.stale_limit_s / sc.Ts_s
        self._limit_frac = sc.limit_frac
        self._ctrl_step = self.ctrl.step

    def step(self, own: dict, neigh: dict, k: int):
        """own: this generator's meas(k); neigh: {j: meas dict or None} delivered by step k.
        Returns (P_s, saturated, used) with used = {j: step of the value used, or None}."""
        last, lim = self.last, self.stale_steps + 1e-9
        used, vals = {}, []
        for j in self.neighbours:
            m = neigh.get(j)
            h = last.get(j)
            if m is not None and (h is None or m["k"] >= h[0]):   # stale/out-of-order by step number
                h = last[j] = (int(m["k"]), float(m["d_omega"]))
            if h is not None and k - h[0] <= lim:
                used[j] = h[0]
                vals.append(h[1])
            else:
                used[j] = None
        P_s, sat = self.compute(own, vals)
        return P_s, sat, used

    def compute(self, own: dict, vals: list[float]):
        """The control law on exactly these inputs: own meas and the neighbour speeds used (in
        neighbour-id order). ``dess replay --verify`` calls this on recorded inputs."""
        P_m = own["P_m"]
        limit = self._limit_frac * abs(P_m)
        u = self._ctrl_step(own["d_omega"], vals, own["P_e"], P_m, limit)
        if not math.isfinite(u):
            u = 0.0
        P_s = limit if u > limit else (-limit if u < -limit else u)
        return P_s, P_s != u
