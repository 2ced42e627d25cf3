"""The classical plant: ten classical machines (eqs. 1-4) with storage at the terminal buses,
integrated by RK4 one control period at a time (``plant_server.base`` gives the loop)."""
from __future__ import annotations

import math

import numpy as np

from dess.config.errors import UsageError
from dess.config.scenario import Scenario
from plant_server.base import PlantBase, SimResult
from plant_server.case import Case
from plant_server.model import MachineParams, _solve, initialise, integrate_segment, network_solve
from plant_server.network import Topology


class Plant(PlantBase):
    def __init__(self, sc: Scenario, case: Case | None = None, stop_when_unstable: bool = False):
        self._setup(sc, case, stop_when_unstable)
        if np.any(self.case.mach.get("ibr_only", False)):       # a dyr REGCA1 + REECA1 unit (ibr branch)
            bus = int(self.case.gen_buses[int(np.argmax(self.case.mach["ibr_only"]))])
            raise UsageError(f"REGCA1 at bus {bus}: the classical model has no inverter-based units: "
                             f"use --model detailed")
        c = self.case
        ng = self.n_gen
        gi = self.net.gen_idx
        m = c.mach
        # damping: the case's own (a dyr's D, system base; ieee39 has none) plus --D on every machine
        D = np.asarray(m.get("D_pu", np.zeros(ng)), float) + sc.D_pu
        self.params: MachineParams = initialise(self.pf.V[gi], self.pf.S_gen, m["xdp_pu"], m["H_s"],
                                                D, sc.storage_model, sc.v_floor_pu)
        # P_m = P_e of our network at the initial state (differs from the power flow's P_g only by
        # its convergence mismatch, < 1e-9 pu), so a no-fault run is an exact equilibrium
        Z0 = self.net.zr(Topology(), self.params.xdp)
        V0 = self.pf.V[gi].astype(complex).copy()
        Pe0 = network_solve(self.params.delta0, np.zeros(ng), self.params.Emag, self.params.xdp, Z0,
                            True, sc.v_floor_pu, V0)
        self.init_mismatch_pu = float(np.max(np.abs(Pe0 - self.params.Pm)))
        self.params.Pm = Pe0
        self._storage_base(self.params.Pm)
        # state
        self.delta = self.params.delta0.copy()
        self.d_omega = np.zeros(ng)
        self._start_events()
        self.Vre = np.ascontiguousarray(self.pf.V[gi].real)
        self.Vim = np.ascontiguousarray(self.pf.V[gi].imag)
        self._ws = np.empty((5, ng))
        rows = self._history_rows(sc.dt_max_s)
        self._t = np.zeros(rows); self._d = np.zeros((rows, ng)); self._w = np.zeros((rows, ng))
        self._pe = np.zeros((rows, ng))
        self._t[0] = 0.0; self._d[0] = self.delta; self._pe[0] = self._pe_now()
        self._row = 1
        self._Ps_hist = np.zeros((self.n_steps, ng))
        self._storage_rows(rows)
        self._pe_fresh = True                     # _pe[_row - 1] is P_e at the current state
        self._P_m_list = self.P_m_store.tolist()

    def _machine_reactance(self) -> np.ndarray:
        return self.params.xdp

    def _trip(self, k: int) -> None:
        """Machine k out (ANDES's Toggle of a GENCLS): no EMF (no current into the network, whose
        x'_d it already left), no power, its rotor frozen (d_omega 0: delta stays)."""
        p = self.params
        p.Emag[k] = 0.0
        p.Pm[k] = 0.0
        p.D[k] = 0.0
        self.d_omega[k] = 0.0
        self.P_m_store[k] = 0.0
        self._P_m_list = self.P_m_store.tolist()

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
        if self.stateful:
            meas = self._with_storage([{"i": i + 1, "k": k, "t": t, "d_omega": w[i], "P_e": pe[i], "P_m": pm[i]}
                                       for i in range(self.n_gen)])
        else:                               # the ideal device: its limits only (inline: the hot path)
            lo, hi = self._lo_list, self._hi_list
            meas = [{"i": i + 1, "k": k, "t": t, "d_omega": w[i], "P_e": pe[i], "P_m": pm[i], "P_low": lo[i],
                     "P_high": hi[i]} for i in range(self.n_gen)]
        return self._annotate(meas) if self._out or self._notes else meas

    def advance(self, P_s) -> dict:
        """Apply P_s (storage pu) over [t_k, t_k + Ts) and integrate to t_{k+1}."""
        P, n_clip = self._accept(P_s)
        sc, p = self.sc, self.params
        cuts, inner = self._period_cuts()
        Ps_sys = P * self.scale
        for a, b in zip(cuts[:-1], cuts[1:]):
            if inner:
                self._apply_events_at(a)
            n = max(1, math.ceil((b - a) / sc.dt_max_s - 1e-9))
            h = (b - a) / n
            if self.stateful:                   # the device's mean power held over each step
                for s in range(n):
                    P_out = self._storage_step(P, h)
                    self._row = integrate_segment(self.delta, self.d_omega, P_out * self.scale, p.Emag, p.xdp,
                                                  self.Zre, self.Zim, p.M, p.D, p.Pm, p.inject, p.v_floor_pu,
                                                  self.Vre, self.Vim, a + s * h, h, 1, self._t, self._d, self._w,
                                                  self._pe, self._row)
                    self._storage_record(self._row - 1, P_out)
            else:
                self._row = integrate_segment(self.delta, self.d_omega, Ps_sys, p.Emag, p.xdp, self.Zre, self.Zim,
                                              p.M, p.D, p.Pm, p.inject, p.v_floor_pu, self.Vre, self.Vim, a, h, n,
                                              self._t, self._d, self._w, self._pe, self._row)
            self._t[self._row - 1] = b          # exact landing (no accumulated rounding)
        before = self._topo_i
        self._finish_period(self.delta)
        self._pe_fresh = self._topo_i == before
        return {"clipped": n_clip}

    def result(self) -> SimResult:
        r = self._row
        return self._storage_result(SimResult(scenario=self.sc, t=self._t[:r].copy(), delta=self._d[:r].copy(),
                         d_omega=self._w[:r].copy(), P_e=self._pe[:r].copy(),
                         t_k=np.arange(self.k) * self.sc.Ts_s, P_s=self._Ps_hist[: self.k].copy(),
                         limit_pu=self.limit.copy(), inertia_s=self.case.mach["H_s"].copy(),
                         gen_buses=self.case.gen_buses.copy(), clipped=self.clipped,
                         unstable_time_s=self.unstable_time, gen_out_s=self._gen_out_s.copy(),
                         limit_k=self._limits()))
