"""What every plant shares: the loop contract, the event clock and the network of a case.

A plant is the grid integrated one control period at a time with the storage setpoints held
(zero-order hold). Its loop contract, used by the in-process simulator
(``dess.studies.simulate``) and the plant process (``plant_server.server``) alike:
``measure()`` at t_k, ``advance(P_s)`` over [t_k, t_k + Ts), ``done``, ``result()``.

Events (the scenario's timeline, dess.config.events: faults, clearings, branches opened and
closed, generator trips, load steps, parameter changes) are collected up front and every network
state is factorised once; each period is split at the event times inside it so the integrator
lands exactly on every event and every sample instant. An event at time t takes effect at t,
before the sample taken at t. The classical (``plant_server.classical``) and the detailed
(``plant_server.detailed``) plant give the machine equations; ``plant_server.plant`` picks one.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dess.config.scenario import Scenario
from plant_server.case import Case, case_for, check_event, event_states, load_case
from plant_server.model import clip_setpoints, spread
from plant_server.network import Network, Topology
from plant_server.powerflow import solve_power_flow
from plant_server.storage import Storage

_EPS_T = 1e-9


@dataclass
class SimResult:
    scenario: Scenario
    t: np.ndarray            # (n_rows,) s, every RK4 step
    delta: np.ndarray        # (n_rows, n_gen) rad
    d_omega: np.ndarray      # (n_rows, n_gen) rad/s
    P_e: np.ndarray          # (n_rows, n_gen) pu system base
    t_k: np.ndarray          # (n_steps,) sample instants at which P_s was applied
    P_s: np.ndarray          # (n_steps, n_gen) storage setpoint applied, pu on scenario base
    limit_pu: np.ndarray     # (n_gen,) storage limit, pu on scenario base
    inertia_s: np.ndarray    # H (s)
    gen_buses: np.ndarray
    clipped: int
    unstable_time_s: float | None
    gen_out_s: np.ndarray | None = None    # (n_gen,) time each machine left service (inf: never)
    limit_k: np.ndarray | None = None      # (n_steps, n_gen) the limit in force at each step, when a
                                           # timeline changed it (a set of limit_frac, a generator trip)
    # a storage device with states (plant_server.storage; None for the paper's ideal device):
    P_out: np.ndarray | None = None        # (n_rows, n_gen) delivered storage power, pu on scenario base
    soc: np.ndarray | None = None          # (n_rows, n_gen) state of charge (nan: unlimited energy)
    energy_used_mwh: np.ndarray | None = None   # (n_gen,) E(0) - E(end), MWh

    def summary(self) -> dict:
        from plant_server.metrics import summarize
        return summarize(self)


_CASE_CACHE: dict = {}


def shared_network(case: Case | None):
    """(case, power flow, network): the power flow and network factorisations shared by all plants
    of one case (CCT loops); ``case`` None: IEEE 39."""
    key = id(case) if case is not None else "default"
    hit = _CASE_CACHE.get(key)
    if hit is None:
        case = case or load_case()
        pf = solve_power_flow(case)
        hit = (case, pf, Network(case, pf))
        _CASE_CACHE[key] = hit
    return hit


_shared_network = shared_network     # the older private name (a helper's branch may still use it)


class PlantBase:
    """The loop contract and the event clock. A subclass calls :meth:`_setup` first, gives the
    machine reactance that enters the network matrix (``_machine_reactance``), calls
    :meth:`_storage_base` once P_m is known and implements ``measure``, ``advance`` and
    ``result``."""

    n_gen: int
    limit: np.ndarray

    def _setup(self, sc: Scenario, case: Case | None, stop_when_unstable: bool) -> None:
        """Case, power flow and network (shared per case); the event checked against the case;
        the loop counters."""
        self.sc = sc
        self.case, self.pf, self.net = shared_network(case if case is not None else case_for(sc))
        check_event(self.case, sc)
        self._event_states = event_states(self.case, sc)
        self.n_gen = self.case.n_gen
        self._frac = sc.limit_frac       # the storage limit fraction in force (a `set` changes it)
        self._out: set = set()           # machines out of service (0-based)
        self._gen_out_s = np.full(self.case.n_gen, np.inf)
        self._notes: dict = {}           # parameter values set since the last sample (to the agents)
        self.stop_when_unstable = stop_when_unstable
        self.max_spread = math.radians(sc.max_angle_deg)
        self.P_s = np.zeros(self.n_gen)          # currently applied, storage pu
        self.k = 0
        self.n_steps = sc.n_steps
        self.clipped = 0
        self.unstable_time = None

    def _storage_base(self, P_m_sys: np.ndarray) -> None:
        """Storage power base, the devices (plant_server.storage) and their limits from the
        machines' P_m (pu system base)."""
        sc = self.sc
        self.scale = sc.base_mva / self.case.base_mva          # storage pu -> system pu
        self.P_m_store = P_m_sys / self.scale                   # P_m in storage pu
        self.storage = Storage(sc, self.case.gen_buses, self.P_m_store)
        self.stateful = not self.storage.ideal                  # the ideal device: no states, no cost
        for k in self._out:
            self.storage.trip(k)
        self._limits_changed()
        self._limit_before = self.limit.copy()   # the limit of the steps before any change
        self._limit_changed = False

    def _limits_changed(self) -> None:
        """The rating in force (a `set` of limit_frac, a trip) and the present limits (low, high)
        every measurement carries."""
        self.storage.set_rating(self._frac)
        self.limit = self.storage.rating
        self._lims_now()

    def _lims_now(self) -> None:
        lo, hi = self.storage.limits()
        self.lim_lo, self.lim_hi = lo, hi
        self._lo_list, self._hi_list = lo.tolist(), hi.tolist()

    def _storage_rows(self, rows: int) -> None:
        """Trajectory buffers of a device with states: delivered power and state of charge."""
        if self.stateful:
            self._Pout = np.zeros((rows, self.n_gen))
            self._soc = np.zeros((rows, self.n_gen))
            self._soc[0] = self.storage.soc()

    def _storage_step(self, P: np.ndarray, h: float) -> np.ndarray:
        """The devices over one integrator step of h with setpoints P: their mean delivered
        power (storage pu), to be held by the grid over the step."""
        return self.storage.step(P, h)

    def _storage_record(self, row: int, P_out: np.ndarray) -> None:
        self._Pout[row] = P_out
        self._soc[row] = self.storage.soc()

    def _storage_result(self, res: SimResult) -> SimResult:
        if self.stateful:
            r = self._row
            res.P_out = self._Pout[:r].copy()
            res.soc = self._soc[:r].copy()
            res.energy_used_mwh = self.storage.energy_used_mwh()
        return res

    def _with_storage(self, meas: list[dict]) -> list[dict]:
        """Every measurement carries its unit's present limits (P_low, P_high); a device with states
        also its delivered power (P_s) and state of charge (soc; absent for unlimited energy)."""
        lo, hi = self._lo_list, self._hi_list
        if not self.stateful:
            for i, m in enumerate(meas):
                m["P_low"] = lo[i]
                m["P_high"] = hi[i]
            return meas
        P = self.storage.delivering().tolist()
        soc = self.storage.soc().tolist()
        for i, m in enumerate(meas):
            m["P_low"] = lo[i]
            m["P_high"] = hi[i]
            m["P_s"] = P[i]
            if soc[i] == soc[i]:               # not nan
                m["soc"] = soc[i]
        return meas

    def _history_rows(self, h_max: float) -> int:
        """Rows of the trajectory buffers: every RK4 step plus the landings on events."""
        sub = max(1, math.ceil(self.sc.Ts_s / h_max - 1e-9))
        return self.n_steps * (sub + 2 * len(self.topos)) + 1

    def _machine_reactance(self) -> np.ndarray:
        raise NotImplementedError

    # ------------------------------------------------------------------ events
    def _event_topologies(self):
        """[(t_start, Topology)] in time order, one per event instant (the timeline's states,
        checked against the case); every network state factorised up front."""
        self._states = self._event_states
        out = [(t, Topology.of(st)) for t, st in self._states]
        self._zr = []
        for _, topo in out:
            Z = self.net.zr(topo, self._machine_reactance())
            self._zr.append((Z, np.ascontiguousarray(Z.real), np.ascontiguousarray(Z.imag)))
        return out

    def _start_events(self) -> None:
        """Collect and factorise the events; the network of t = 0 in force."""
        self.topos = self._event_topologies()
        self._event_times = [te for te, _ in self.topos[1:]]
        self._topo_i = 0
        self._params_now: dict = {}
        self._enter(self._states[0][1], 0.0)
        self._apply_events_at(0.0)

    def _apply_events_at(self, t):
        while self._topo_i + 1 < len(self.topos) and self.topos[self._topo_i + 1][0] <= t + _EPS_T:
            self._topo_i += 1
            self._enter(self._states[self._topo_i][1], self.topos[self._topo_i][0])
        self.Zr, self.Zre, self.Zim = self._zr[self._topo_i]

    def _enter(self, st, t: float) -> None:
        """What an event instant changes besides the network: machines leaving service (the
        plant's ``_trip``), parameters set (the plant's limit; the agents at the next sample)."""
        for k in sorted(st.gens_out - self._out):
            self._out.add(k)
            self._gen_out_s[k] = t
            self._trip(k)
            if hasattr(self, "storage"):
                self.storage.trip(k)
        changed = {n: v for n, v in st.params.items() if self._params_now.get(n, None) != v}
        if changed:
            self._params_now.update(changed)
            self._notes.update(changed)
            if "limit_frac" in changed:
                self._frac = float(changed["limit_frac"])
        if hasattr(self, "storage") and (changed or st.gens_out):
            self._limits_changed()
            if not self._limit_changed:          # from here on each step's limit is kept
                self._limit_changed = True
                self._lim_hist = np.tile(self.limit, (self.n_steps, 1))
                self._lim_hist[: self.k] = self._limit_before

    def _trip(self, k: int) -> None:
        """Machine k leaves service (its EMF and dynamics); the network already lost its x'_d."""
        raise NotImplementedError

    def _annotate(self, meas: list[dict]) -> list[dict]:
        """meas(k) with what the agents must be told: ``out`` for a machine out of service,
        ``set`` ({name: value}) on every generator's at the first sample after a `set`."""
        for k in self._out:
            m = meas[k]
            m["d_omega"] = m["P_e"] = m["P_m"] = 0.0
            m["out"] = True
        if self._notes:
            for m in meas:
                m["set"] = dict(self._notes)
            self._notes = {}
        return meas

    def _period_cuts(self) -> tuple[list[float], bool]:
        """[t_k, event times inside the period..., t_{k+1}] and whether an event falls inside."""
        Ts = self.sc.Ts_s
        t0 = self.k * Ts
        t1 = (self.k + 1) * Ts
        inner = [te for te in self._event_times if t0 + _EPS_T < te < t1 - _EPS_T]
        return [t0, *inner, t1], bool(inner)

    # ------------------------------------------------------------------ loop API
    @property
    def t(self) -> float:
        return self.k * self.sc.Ts_s

    @property
    def done(self) -> bool:
        return self.k >= self.n_steps or (self.stop_when_unstable and self.unstable_time is not None)

    def clip(self, P_s) -> tuple[np.ndarray, int]:
        """Defence in depth: non-finite setpoints become 0, the rest is clipped to the limits
        (the rating; a device with states: the present [low, high])."""
        P = np.array(P_s, float)
        if P.shape != (self.n_gen,):
            raise ValueError(f"P_s must have {self.n_gen} entries")
        if not self.stateful:
            return P, clip_setpoints(P, self.limit)
        P[~np.isfinite(P)] = 0.0
        lo, hi = self.lim_lo, self.lim_hi
        tol = 1e-12 * self.limit
        n = int(np.sum((P > hi + tol) | (P < lo - tol)))
        if n:
            np.clip(P, lo, hi, out=P)
        return P, n

    def _accept(self, P_s) -> tuple[np.ndarray, int]:
        """Start of ``advance``: clip, count, hold and record the setpoints of step k."""
        if self.done:
            raise RuntimeError("plant already at the end of the horizon")
        if self._out:                      # a machine out of service has no storage
            P_s = np.array(P_s, float)
            for k in self._out:
                P_s[k] = 0.0
        P, n_clip = self.clip(P_s)
        self.clipped += n_clip
        self.P_s = P
        self._Ps_hist[self.k] = P
        if self._limit_changed:
            self._lim_hist[self.k] = self.limit
        return P, n_clip

    def _limits(self):
        """SimResult.limit_k: the limit of each step taken, when the timeline changed it."""
        return self._lim_hist[: self.k].copy() if self._limit_changed else None

    def _finish_period(self, delta: np.ndarray) -> None:
        """End of ``advance``: step k done, the events at t_{k+1} applied, instability noted."""
        self.k += 1
        self._apply_events_at(self.t)
        if self.stateful:
            self._lims_now()                   # a state-of-charge bound reached closes a side
        if self._out:                      # the criterion over the machines in service
            delta = np.delete(delta, sorted(self._out))
        if self.unstable_time is None and spread(delta) > self.max_spread:   # inf if not finite
            self.unstable_time = self.t

    def measure(self) -> list[dict]:
        raise NotImplementedError

    def advance(self, P_s) -> dict:
        raise NotImplementedError

    def result(self) -> SimResult:
        raise NotImplementedError
