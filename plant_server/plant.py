"""The plant: the grid integrated one control period at a time, storage held (ZOH).

One object serves the in-process simulator (``dess.studies.simulate``) and the plant process
(``plant_server.server``), so a lockstep distributed run reproduces the in-process run.

Events (fault inception, clearing with line trips) are collected up front; each period is split
at the event times inside it and integrated with RK4 steps of at most ``dt_max_s``, so the
integrator lands exactly on every event and every sample instant. An event at time t takes effect
at t, before the sample taken at t.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dess.config.scenario import Scenario
from plant_server.case import Case, load_case
from plant_server.model import MachineParams, _solve, clip_setpoints, initialise, integrate_segment, spread
from plant_server.network import Network, Topology
from plant_server.powerflow import solve_power_flow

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

    def summary(self) -> dict:
        from plant_server.metrics import summarize
        return summarize(self)


_CASE_CACHE: dict = {}


def _shared_network(case: Case | None):
    """Power flow and network factorisations are shared by all plants of one case (CCT loops)."""
    key = id(case) if case is not None else "default"
    hit = _CASE_CACHE.get(key)
    if hit is None:
        case = case or load_case()
        pf = solve_power_flow(case)
        hit = (case, pf, Network(case, pf))
        _CASE_CACHE[key] = hit
    return hit


def make_plant(sc: Scenario, case: Case | None = None, stop_when_unstable: bool = False):
    """The plant for ``sc.model``: classical (this module) or detailed (plant_server.detailed)."""
    if sc.model == "detailed":
        from plant_server.detailed import DetailedPlant
        return DetailedPlant(sc, case=case, stop_when_unstable=stop_when_unstable)
    return Plant(sc, case=case, stop_when_unstable=stop_when_unstable)


class EventClock:
    """Events collected up front, network states factorised once, and the loop clock: shared by
    :class:`Plant` and the detailed plant (``plant_server.detailed``). Subclasses give the machine
    reactance that enters the network matrix (``_machine_reactance``)."""

    # ------------------------------------------------------------------ events
    def _validate_events(self):
        sc, c = self.sc, self.case
        if sc.fault_bus is not None:
            c.bus_index(sc.fault_bus)
        for a, b in sc.trip:
            c.branch_index(a, b)

    def _event_topologies(self):
        """[(t_start, Topology)] in time order."""
        sc = self.sc
        trips = tuple(tuple(l) for l in sc.trip)
        out = [(0.0, Topology())]
        if sc.fault_bus is not None:
            out.append((sc.t_fault_s, Topology(fault_bus=sc.fault_bus, fault_z=complex(sc.fault_r_pu, sc.fault_x_pu))))
            out.append((sc.t_clear_s, Topology(open_lines=trips)))
        elif trips:
            out.append((sc.t_fault_s, Topology(open_lines=trips)))
        self._zr = []                          # factorise every network state up front
        for _, topo in out:
            Z = self.net.zr(topo, self._machine_reactance())
            self._zr.append((Z, np.ascontiguousarray(Z.real), np.ascontiguousarray(Z.imag)))
        return out

    def _apply_events_at(self, t):
        while self._topo_i + 1 < len(self.topos) and self.topos[self._topo_i + 1][0] <= t + _EPS_T:
            self._topo_i += 1
        self.Zr, self.Zre, self.Zim = self._zr[self._topo_i]

    # ------------------------------------------------------------------ loop API
    @property
    def t(self) -> float:
        return self.k * self.sc.Ts_s

    @property
    def done(self) -> bool:
        return self.k >= self.n_steps or (self.stop_when_unstable and self.unstable_time is not None)

    def clip(self, P_s) -> tuple[np.ndarray, int]:
        """Defence in depth: non-finite setpoints become 0, the rest is clipped to the limit."""
        P = np.array(P_s, float)
        if P.shape != (self.n_gen,):
            raise ValueError(f"P_s must have {self.n_gen} entries")
        return P, clip_setpoints(P, self.limit)

    def _accept(self, P_s) -> tuple[np.ndarray, int]:
        """Start of ``advance``: clip, count, hold and record the setpoints of step k."""
        if self.done:
            raise RuntimeError("plant already at the end of the horizon")
        P, n_clip = self.clip(P_s)
        self.clipped += n_clip
        self.P_s = P
        self._Ps_hist[self.k] = P
        return P, n_clip


class Plant(EventClock):
    def __init__(self, sc: Scenario, case: Case | None = None, stop_when_unstable: bool = False):
        self.sc = sc
        self.case, self.pf, self.net = _shared_network(case)
        c = self.case
        self._validate_events()
        ng = c.n_gen
        self.n_gen = ng
        gi = self.net.gen_idx
        m = c.mach
        self.params: MachineParams = initialise(self.pf.V[gi], self.pf.S_gen, m["xdp_pu"], m["H_s"],
                                                np.full(ng, sc.D_pu), sc.storage_model, sc.v_floor_pu)
        # P_m = P_e of our network at the initial state (differs from the power flow's P_g only by
        # its convergence mismatch, < 1e-9 pu), so a no-fault run is an exact equilibrium
        Z0 = self.net.zr(Topology(), self.params.xdp)
        V0 = self.pf.V[gi].astype(complex).copy()
        from plant_server.model import network_solve
        Pe0 = network_solve(self.params.delta0, np.zeros(ng), self.params.Emag, self.params.xdp, Z0,
                            True, sc.v_floor_pu, V0)
        self.init_mismatch_pu = float(np.max(np.abs(Pe0 - self.params.Pm)))
        self.params.Pm = Pe0
        self.scale = sc.base_mva / c.base_mva          # storage pu -> system pu
        self.P_m_store = self.params.Pm / self.scale    # P_m in storage pu
        self.limit = sc.limit_frac * np.abs(self.P_m_store)
        self.stop_when_unstable = stop_when_unstable
        self.max_spread = math.radians(sc.max_angle_deg)
        # network states, factorised once (cached per topology)
        self.topos = self._event_topologies()
        self._topo_i = 0
        self._apply_events_at(0.0)
        # state
        self.delta = self.params.delta0.copy()
        self.d_omega = np.zeros(ng)
        self.Vre = np.ascontiguousarray(self.pf.V[gi].real)
        self.Vim = np.ascontiguousarray(self.pf.V[gi].imag)
        self._ws = np.empty((5, ng))
        self.P_s = np.zeros(ng)          # currently applied, storage pu
        self.k = 0
        self.n_steps = sc.n_steps
        self.clipped = 0
        self.unstable_time = None
        sub = max(1, math.ceil(sc.Ts_s / sc.dt_max_s - 1e-9))
        rows = self.n_steps * (sub + 2 * len(self.topos)) + 1
        self._t = np.zeros(rows); self._d = np.zeros((rows, ng)); self._w = np.zeros((rows, ng))
        self._pe = np.zeros((rows, ng))
        self._t[0] = 0.0; self._d[0] = self.delta; self._pe[0] = self._pe_now()
        self._row = 1
        self._Ps_hist = np.zeros((self.n_steps, ng))
        self._pe_fresh = True                     # _pe[_row - 1] is P_e at the current state
        self._P_m_list = self.P_m_store.tolist()
        self._event_times = [te for te, _ in self.topos[1:]]

    def _machine_reactance(self) -> np.ndarray:
        return self.params.xdp

    def _pe_now(self):
        p, w = self.params, self._ws
        _solve(self.delta, self.P_s * self.scale, p.Emag, p.xdp, self.Zre, self.Zim, p.inject,
               p.v_floor_pu, self.Vre.copy(), self.Vim.copy(), w[4], w[0], w[1], w[2], w[3])
        return w[4].copy()

    def measure(self) -> list[dict]:
        """What each generator's sensors report at t_k (P in storage pu). P_e is the integrator's
        last solution unless an event at t_k changed the network since."""
        pe = self._pe[self._row - 1] if self._pe_fresh else self._pe_now()
        k, t = self.k, self.t
        pe = (pe / self.scale).tolist()
        w = self.d_omega.tolist()
        pm = self._P_m_list
        return [{"i": i + 1, "k": k, "t": t, "d_omega": w[i], "P_e": pe[i], "P_m": pm[i]}
                for i in range(self.n_gen)]

    def advance(self, P_s) -> dict:
        """Apply P_s (storage pu) over [t_k, t_k + Ts) and integrate to t_{k+1}."""
        P, n_clip = self._accept(P_s)
        sc, p = self.sc, self.params
        t0 = self.k * sc.Ts_s
        t1 = (self.k + 1) * sc.Ts_s
        inner = [te for te in self._event_times if t0 + _EPS_T < te < t1 - _EPS_T]
        cuts = [t0, *inner, t1]
        Ps_sys = P * self.scale
        for a, b in zip(cuts[:-1], cuts[1:]):
            if inner:
                self._apply_events_at(a)
            n = max(1, math.ceil((b - a) / sc.dt_max_s - 1e-9))
            h = (b - a) / n
            self._row = integrate_segment(self.delta, self.d_omega, Ps_sys, p.Emag, p.xdp, self.Zre, self.Zim,
                                          p.M, p.D, p.Pm, p.inject, p.v_floor_pu, self.Vre, self.Vim, a, h, n,
                                          self._t, self._d, self._w, self._pe, self._row)
            self._t[self._row - 1] = b          # exact landing (no accumulated rounding)
        self.k += 1
        before = self._topo_i
        self._apply_events_at(self.t)
        self._pe_fresh = self._topo_i == before
        if self.unstable_time is None and spread(self.delta) > self.max_spread:
            self.unstable_time = self.t
        return {"clipped": n_clip}

    def result(self) -> SimResult:
        r = self._row
        return SimResult(scenario=self.sc, t=self._t[:r].copy(), delta=self._d[:r].copy(),
                         d_omega=self._w[:r].copy(), P_e=self._pe[:r].copy(),
                         t_k=np.arange(self.k) * self.sc.Ts_s, P_s=self._Ps_hist[: self.k].copy(),
                         limit_pu=self.limit.copy(), inertia_s=self.case.mach["H_s"].copy(),
                         gen_buses=self.case.gen_buses.copy(), clipped=self.clipped,
                         unstable_time_s=self.unstable_time)
