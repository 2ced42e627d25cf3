"""One agent's control step, shared by the in-process simulator and the agent process.

The agent holds its controller and, for each neighbour, the latest value heard from it.
Missing neighbour data: the last value is held; once it is older than the scenario's
``stale_limit_s`` the neighbour leaves the consensus terms (proportional and integral) until a
fresh value arrives; a neighbour never heard from contributes nothing. The controller is a
plug-in (agents.plugins): it is given its own measurement and the fresh neighbours'
measurements as dicts (``controller_input``) and returns the unsaturated command; the agent
saturates it to the present limits the plant sends with the measurement, [P_low, P_high] (the plant
owns them: rating, state of charge; a plant that sends none: +-limit_frac * |P_m|).
"""
from __future__ import annotations

import math

from agents.plugins import build, resolve

# the fields of a measurement a controller is given (the wire's meas without v and run)
FIELDS = ("i", "k", "t", "d_omega", "P_e", "P_m", "P_low", "P_high", "P_s", "soc")


def controller_input(m: dict) -> dict:
    """A measurement as a controller sees it: a fresh dict (the law may keep or change it)."""
    return {f: m[f] for f in FIELDS if f in m}


class AgentCore:
    def __init__(self, i: int, sc, neighbours: list[int]):
        self.i = int(i)
        self.sc = sc
        plugin = resolve(sc.controller)
        self.neighbours = sorted(int(j) for j in neighbours) if plugin.uses_neighbours else []
        self.ctrl = build(sc, self.i)
        self.last: dict[int, tuple[int, dict]] = {}      # j -> (k_j, meas_j) latest heard
        self.stale_steps = sc.stale_limit_s / sc.Ts_s
        self._limit_frac = sc.limit_frac
        self._ctrl_step = self.ctrl.step
        # a law that only reads its inputs (the built-ins) is given them without copies: the
        # copies cost more than the law itself (in-process coop run +60 %, measured)
        self._copy_inputs = not getattr(type(self.ctrl), "reads_inputs_only", False)
        self.u_last = 0.0               # the last valid command: held when the law fails
        self.faults = 0                 # steps whose law raised or returned no finite number
        self.first_fault: str | None = None
        self.out = False                # its generator is out of service (a gen_trip event)
        # a compromised agent (agent_attack events): its setpoint replaced inside the windows
        self.attacks = []
        if getattr(sc, "events", None):
            from dess.runtime.attacks import from_scenario, of_agent
            self.attacks = of_agent(from_scenario(sc), self.i)
        self._Ts = sc.Ts_s

    def __deepcopy__(self, memo):
        """A copy with its own controller and history, sharing the scenario (read only here;
        copying it was most of a copy's cost: ``dess replay --verify`` copies cores to try
        hypotheses)."""
        import copy
        memo[id(self.sc)] = self.sc
        new = object.__new__(type(self))
        memo[id(self)] = new
        for name, value in self.__dict__.items():
            setattr(new, name, copy.deepcopy(value, memo))
        return new

    def apply_set(self, values: dict) -> None:
        """Parameters a `set` event changed (meas ``set``): limit_frac here; any other name is
        the controller's: its ``set_parameter(name, value)`` if it has one, else the attribute
        of that name (on the law object of a built-in)."""
        for name, value in values.items():
            if name == "limit_frac":
                self._limit_frac = float(value)
                continue
            ctrl = self.ctrl
            setter = getattr(ctrl, "set_parameter", None)
            if setter is not None:
                setter(name, value)
            elif hasattr(getattr(ctrl, "law", None), name):
                setattr(ctrl.law, name, value)
            else:
                setattr(ctrl, name, value)

    def step(self, own: dict, neigh: dict, k: int):
        """own: this generator's meas(k); neigh: {j: meas dict or None} delivered by step k.
        Returns (P_s, saturated, used) with used = {j: step of the value used, or None}.
        A meas with ``out`` (the generator tripped): the agent outputs 0 from then on; a
        neighbour's ``out`` meas is no value (the neighbour goes stale, then absent)."""
        if "set" in own:
            self.apply_set(own["set"])
        if self.out or "out" in own:
            self.out = True
            return 0.0, False, {j: None for j in self.neighbours}
        last, lim = self.last, self.stale_steps + 1e-9
        used, vals = {}, {}
        for j in self.neighbours:
            m = neigh.get(j)
            h = last.get(j)
            # stale/out-of-order by step number; an ``out`` measurement is no value
            if m is not None and (h is None or m["k"] >= h[0]) and "out" not in m:
                h = last[j] = (int(m["k"]), m)
            if h is not None and k - h[0] <= lim:
                used[j] = h[0]
                vals[j] = h[1]
            else:
                used[j] = None
        P_s, sat = self._compute(own, vals)          # vals is in neighbour-id order already
        if self.attacks:
            P_s, sat = self._attacked(P_s, sat, own, k)
        return P_s, sat, used

    def _attacked(self, P_s, sat, own, k):
        from dess.runtime.attacks import setpoint
        return setpoint(self.attacks, P_s, sat, self._limit_frac * abs(own["P_m"]), k * self._Ts)

    def compute(self, own: dict, neigh: dict, k: int | None = None):
        """The control law on exactly these inputs: own meas and the neighbour measurements used
        ({j: meas}, in neighbour-id order). ``dess replay --verify`` calls this on recorded inputs.

        A law that raises or returns anything but a finite number: the fault is counted and the
        last valid command is held (saturated to this period's limit). A ``set`` in ``own`` (a
        set event) is applied first, as :meth:`step` does. With ``k`` (the agent's step) an
        agent_attack active then replaces the output, as in :meth:`step`."""
        if "set" in own:
            self.apply_set(own["set"])
        P_s, sat = self._compute(own, {j: neigh[j] for j in sorted(neigh)})
        if self.attacks and k is not None:
            P_s, sat = self._attacked(P_s, sat, own, k)
        return P_s, sat

    def limits(self, own: dict) -> tuple[float, float]:
        """(low, high) of the setpoint: the plant's present limits, else +-limit_frac |P_m|."""
        hi = own.get("P_high")
        if hi is None:
            limit = self._limit_frac * abs(own["P_m"])
            return -limit, limit
        return own["P_low"], hi

    def _compute(self, own: dict, neigh: dict):
        P_m = own["P_m"]
        hi = own.get("P_high")                   # the plant's present limits (inline: the hot path)
        if hi is None:
            lo, hi = self.limits(own)
        else:
            lo = own["P_low"]
        limit = hi if hi >= -lo else -lo         # the rating (a law's symmetric bound)
        if self._copy_inputs:
            o = controller_input(own)
            o["limit"] = limit
            o.setdefault("P_low", lo)
            o.setdefault("P_high", hi)
            nb = {j: controller_input(m) for j, m in neigh.items()}
        else:
            o = {"d_omega": own["d_omega"], "P_e": own["P_e"], "P_m": P_m, "limit": limit, "P_low": lo, "P_high": hi}
            nb = neigh
        try:
            u = self._ctrl_step(o, nb)
            if type(u) is not float:
                if isinstance(u, bool) or not isinstance(u, (int, float)):
                    raise TypeError(f"step returned {type(u).__name__} {u!r}, not a number")
                u = float(u)
            if not math.isfinite(u):
                raise ValueError(f"step returned {u!r}")
        except Exception as e:
            self.faults += 1
            if self.first_fault is None:
                self.first_fault = f"step {own.get('k')}: {type(e).__name__}: {e}"
            u = self.u_last
        else:
            self.u_last = u
        P_s = hi if u > hi else (lo if u < lo else u)
        return P_s, P_s != u
