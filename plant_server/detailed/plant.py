"""The detailed plant: sub-transient (GENROU) or two-axis machines with exciters, PSS and optional governors,
behind the loop contract of plant_server.base.PlantBase (measure / advance / done / k / t / n_gen / result).

* Network: the classical model's network (MATPOWER case39, loads as constant admittances at their power-flow
  voltage, per-topology factorisation cached by plant_server.network), machines as Norton sources behind the
  harmonic mean of x''_d, x''_q with the exact saliency correction (machines.py).
* Storage: at the terminal bus as a unity-power-factor current injection, exactly as the classical model
  (``storage_model = "terminal"``), or added into the swing equation (``"swing"``).
* Initialisation: machine, exciter, PSS and governor states from the power flow with every derivative zero; the
  network solution at the initial state is fed back until it reproduces itself, and P_m is the electrical power
  of that exact equilibrium (a no-fault run drifts only by rounding).
* Events and samples: each control period [t_k, t_k + Ts) is split at the event times inside it and integrated
  with RK4 steps of at most min(dt_max_s, DT_MAX) s, landing exactly on every event and every sample instant.
* ``controller = "pss"``: the MB-PSS (PSS4B) is switched on (if ``sc.pss`` is "none"); the agents return 0.
  Storage controllers combine with ``sc.pss`` = none | pss4b | pss1a.
"""
from __future__ import annotations

import math
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from dess.config.errors import UsageError
from dess.config.scenario import Scenario, check_detailed_options
from plant_server.case import DATA_DIR, Case, read_table
from plant_server.model import OMEGA_S
from plant_server.base import PlantBase, SimResult
from plant_server.network import Topology
from plant_server.detailed.exciters import fill_exciter_params, init_exciters
from plant_server.detailed.governor import fill_governor_params, init_governor
from plant_server.detailed.kernel import evaluate, integrate_segment
from plant_server.detailed.layout import (A_EFD, A_ID, A_IQ, A_PE, A_PI, A_PM, A_QI, A_VS, A_VT, DELTA, DW, NA,
                                          NP, NV, P_D, P_KAPPA, P_KGOV, P_M, P_XDI, P_XN, P_XQI)
from plant_server.detailed.dyr import fill_from_dyr, summary_lines
from plant_server.detailed.machines import equilibrium_states, fill_machine_params
from plant_server.detailed.renewables import init_ibr
from plant_server.detailed.plant_control import init_plant_control
from plant_server.detailed.pss import fill_pss_params, init_pss
from plant_server.detailed import displacement          # [model] ibr_share (ibr branch)

# Largest RK4 step of the detailed model (s). Measured on the paper's fault, PSS off, 5 s, against h = 1/7680 s:
# 1/120 s -> 0.26 deg, 1/240 -> 0.095, 1/480 -> 0.006, 1/960 -> 0.003 deg (the exciter limits make the error
# first order; with the limits removed it is 4th order: 1.5e-5 deg at 1/480). The fastest modes are about -100 1/s.
DT_MAX = 1.0 / 480.0
_MACH_COLS = ("H_s", "Ra_pu", "xd_pu", "xq_pu", "xdp_pu", "xqp_pu", "xdpp_pu", "xqpp_pu", "Td0p_s", "Tq0p_s",
              "Td0pp_s", "Tq0pp_s", "xl_pu")


def load_machine_data(case: Case, path=None) -> dict[str, np.ndarray]:
    """Detailed machine data in generator order: the case's own table when it has the sub-transient columns,
    else plant_server/data/machines_detailed.csv matched by bus."""
    if path is None and all(c in case.mach for c in _MACH_COLS):
        return {c: np.asarray(case.mach[c], float) for c in _MACH_COLS}
    t = read_table(path or DATA_DIR / "machines_detailed.csv")
    out = {c: [] for c in _MACH_COLS}
    for b in case.gen_buses:
        hit = np.nonzero(t["bus"].astype(int) == int(b))[0]
        if len(hit) == 0:
            raise UsageError(f"no detailed machine data for the generator at bus {b}")
        for c in _MACH_COLS:
            out[c].append(t[c][hit[0]])
    return {c: np.array(v, float) for c, v in out.items()}


_SAID: set = set()


def _say_once(key, lines) -> None:
    """A dyr case's mapping notes (warnings) and per-machine summary on stderr, once per process and choice of
    models (a CCT search builds the plant many times)."""
    if key in _SAID:
        return
    _SAID.add(key)
    for line in lines:
        sys.stderr.write(f"dess: {line}\n")


def effective_pss(sc: Scenario) -> str:
    """The stabiliser in service: sc.pss, or PSS4B when the controller is "pss" and sc.pss is none."""
    if sc.controller == "pss" and sc.pss == "none":
        return "pss4b"
    return sc.pss


class DetailedPlant(PlantBase):
    def __init__(self, sc: Scenario, case: Case | None = None, stop_when_unstable: bool = False,
                 machine_data: dict | None = None, pss_settings: dict | None = None,
                 param_overrides: dict | None = None):
        """machine_data: replaces machines_detailed.csv (columns as there, generator order); pss_settings:
        overrides of pss.PSS4B; param_overrides: {layout parameter name: value or per-machine array} applied
        after the data are read (e.g. {"VRMAX": 10, "VRMIN": -10} for a higher exciter ceiling) — for
        sensitivity studies; the defaults are the documented data."""
        check_detailed_options(sc)
        self._setup(sc, case, stop_when_unstable)
        c = self.case
        n = self.n_gen
        gi = self.net.gen_idx
        self.pss_type = effective_pss(sc)
        P = np.zeros((NP, n))
        self.notes: list[str] = []
        self.models = None
        self.ibr_share = displacement.shares(sc, c)          # per generator, 0: no inverter-based unit
        if c.dyn and machine_data is None:
            # a PSS/E case: every machine's models and data from its dyr records (dyr.py), none from ieee39's tables
            info, self.notes = fill_from_dyr(P, displacement.scaled_case(c, self.ibr_share), sc, self.pss_type,
                                             OMEGA_S, pss_settings)
            self.models = {r: dict(v) for r, v in info["models"].items()}
            self.summary = summary_lines(c.gen_ids, info["runs"], info["dropped"], Path(sc.dyr).name if sc.dyr else "dyr")
            _say_once((sc.case, sc.dyr, sc.machine, sc.exciter, self.pss_type, bool(sc.governor)),
                      [f"warning: {n}" for n in self.notes] + self.summary)
            self.mdata = {"H_s": info["H_s"]}
            self._ibr_only = info["ibr_only"]        # columns that are a dyr REGCA1 + REECA1 unit alone
        else:
            if machine_data is None and c.name != "ieee39":
                raise UsageError(f"the detailed model needs each machine's dynamic data: case {c.name} has none "
                                 f"(a PSS/E .raw with --dyr FILE); the ieee39 tables are not used for other cases")
            self.mdata = displacement.scaled_machines(machine_data or load_machine_data(c), self.ibr_share)
            fill_machine_params(P, self.mdata, sc.machine, sc.D_pu, OMEGA_S)
            P[P_D] *= 1.0 - self.ibr_share
            fill_exciter_params(P, sc.exciter, c.gen_buses)
            fill_pss_params(P, self.pss_type, settings4b=pss_settings)
            fill_governor_params(P, bool(sc.governor), c.gen["Pmax_MW"] / c.base_mva * (1.0 - self.ibr_share),
                                 c.base_mva)
            if sc.governor:
                P[P_KGOV] *= 1.0 - self.ibr_share
        from plant_server.detailed import layout as _lay
        for name, v in (param_overrides or {}).items():
            row = getattr(_lay, "P_" + name, None)
            if row is None:
                raise ValueError(f"unknown detailed-model parameter {name!r}")
            P[row] = v
        self.S_ibr = displacement.add_units(P, c, self.pf.S_gen.astype(complex), self.ibr_share,
                                            getattr(self, "_ibr_only", []))
        self.P = P
        self.inject = sc.storage_model == "terminal"
        self.v_floor = float(sc.v_floor_pu)
        # ---- equilibrium (on the network before any event)
        self.X = np.zeros((NV, n))
        self.warnings: list[str] = []
        self._initialise(self.pf.V[gi].astype(complex), self.pf.S_gen.astype(complex) - self.S_ibr)
        # ---- storage base; the network states, factorised once (cached per topology by the shared
        # Network), with the events at t = 0 applied; the trajectory buffers
        self.P_m0 = self.aux0[A_PM].copy()
        for k in getattr(self, "_ibr_only", []):     # a dyr unit alone: no machine in service in that column
            self._out.add(k)                          # (angle criterion, metrics, storage 0, agents told "out")
            self._gen_out_s[k] = 0.0
        # storage sized on the bus's whole P_m (machine + its inverter-based unit, displacement.py)
        self._storage_base(self.P_m0 / (1.0 - self.ibr_share))
        self._start_events()
        self.h_max = min(sc.dt_max_s, DT_MAX)
        rows = self._history_rows(self.h_max)
        self._t = np.zeros(rows)
        self._x = np.zeros((rows, 2, n))
        self._aux = np.zeros((rows, NA, n))
        self._x[0, 0], self._x[0, 1] = self.X[DELTA], self.X[DW]
        self._aux[0] = self._aux_now()
        self._row = 1
        self._Ps_hist = np.zeros((self.n_steps, n))
        self._storage_rows(rows)
        # the few MachineParams fields other code reads from a plant (e.g. dess.log.report: params.delta0)
        self.params = SimpleNamespace(delta0=self.X[DELTA].copy(), Pm=self.P_m0.copy(), M=self.P[P_M].copy(),
                                      D=self.P[P_D].copy(), storage=sc.storage_model, inject=self.inject,
                                      v_floor_pu=self.v_floor)

    @property
    def delta(self) -> np.ndarray:
        return self.X[DELTA]

    @property
    def d_omega(self) -> np.ndarray:
        return self.X[DW]

    # ------------------------------------------------------------------ initialisation
    def _initialise(self, V, S):
        P, X = self.P, self.X
        n = self.n_gen
        Z0 = self.net.zr(Topology(), self._machine_reactance())
        I = np.conj(S / V)
        zero = np.zeros(n)
        prev = np.inf
        for it in range(50):
            init_ibr(X, P, self.S_ibr, np.abs(V))
            rows, efd, pe = equilibrium_states(P, V, I)
            for r, v in rows.items():
                X[r] = v
            _, aux, Vn = evaluate(X, P, Z0, zero, True, self.v_floor, V)
            d = X[DELTA]
            In = (aux[A_ID] + 1j * aux[A_IQ]) * np.exp(1j * (d - np.pi / 2))
            change = max(np.max(np.abs(Vn - V)), np.max(np.abs(In - I)))
            V, I = Vn, In
            # converged, or stalled at round-off (WECC: ~2e-13 from the second pass on; without this test all 50
            # passes ran, a third of a 10-s WECC run's cost)
            if change < 1e-14 or (change < 1e-11 and change >= prev):
                break
            prev = change
        rows, efd, pe = equilibrium_states(P, V, I)
        for r, v in rows.items():
            X[r] = v
        self.init_iterations = it + 1
        self.init_mismatch_pu = float(np.max(np.abs(pe - S.real)))   # vs the power flow's P_g (machine's share)
        _, aux_eq, _ = evaluate(X, P, Z0, zero, True, self.v_floor, V)     # the network at the equilibrium
        self.warnings += init_exciters(X, P, efd, np.abs(V), aux_eq)
        self.warnings += init_governor(X, P, pe)
        init_pss(X, P, pe)
        init_plant_control(X, P, V)                     # REPCA1 at rest at this network solution
        DX, aux, Vn = evaluate(X, P, Z0, zero, True, self.v_floor, V)
        self.init_residual = float(np.max(np.abs(DX)))
        self.V = Vn
        self.Vre = np.ascontiguousarray(Vn.real)
        self.Vim = np.ascontiguousarray(Vn.imag)
        self.aux0 = aux
        self.efd0 = efd

    def _machine_reactance(self) -> np.ndarray:
        return self.P[P_XN]

    def _trip(self, k: int) -> None:
        """Machine k out (its Norton source left the network matrix): no current into the network
        (x_N -> inf, no saliency term), an open stator (x''_d, x''_q of the interface -> inf: I_d = I_q
        = 0, P_e = 0) and its rotor frozen (d_omega 0, M -> inf); its controls act on nothing."""
        P = self.P
        P[P_XN, k] = np.inf
        P[P_KAPPA, k] = 0.0
        P[P_XDI, k] = np.inf
        P[P_XQI, k] = np.inf
        P[P_M, k] = np.inf
        self.X[DW, k] = 0.0
        self.P_m_store[k] = 0.0

    def _aux_now(self):
        _, aux, _ = evaluate(self.X, self.P, self.Zr, self.P_s * self.scale, self.inject, self.v_floor,
                             self.Vre + 1j * self.Vim)
        return aux

    def measure(self) -> list[dict]:
        """What each generator's sensors report at t_k (P in storage pu)."""
        aux = self._aux_now()
        pe = aux[A_PE] / self.scale
        pm = aux[A_PM] / self.scale
        k, t = self.k, self.t
        meas = [{"i": i + 1, "k": k, "t": t, "d_omega": float(self.X[DW, i]),
                 "P_e": float(pe[i]), "P_m": float(pm[i])} for i in range(self.n_gen)]
        self._with_storage(meas)
        return self._annotate(meas) if self._out or self._notes else meas

    def advance(self, P_s) -> dict:
        """Apply P_s (storage pu) over [t_k, t_k + Ts) and integrate to t_{k+1}."""
        P, n_clip = self._accept(P_s)
        cuts, _ = self._period_cuts()
        Ps_sys = np.ascontiguousarray(P * self.scale)
        for a, b in zip(cuts[:-1], cuts[1:]):
            self._apply_events_at(a)
            m = max(1, math.ceil((b - a) / self.h_max - 1e-9))
            h = (b - a) / m
            if self.stateful:                   # the device's mean power held over each step
                for s in range(m):
                    P_out = self._storage_step(P, h)
                    self._row = integrate_segment(self.X, self.P, self.Zre, self.Zim,
                                                  np.ascontiguousarray(P_out * self.scale), self.inject,
                                                  self.v_floor, self.Vre, self.Vim, a + s * h, h, 1, self._t,
                                                  self._x, self._aux, self._row)
                    self._storage_record(self._row - 1, P_out)
            else:
                self._row = integrate_segment(self.X, self.P, self.Zre, self.Zim, Ps_sys, self.inject, self.v_floor,
                                              self.Vre, self.Vim, a, h, m, self._t, self._x, self._aux, self._row)
            self._t[self._row - 1] = b
        self._finish_period(self.X[DELTA])
        return {"clipped": n_clip}

    def result(self) -> SimResult:
        r = self._row
        res = SimResult(scenario=self.sc, t=self._t[:r].copy(), delta=self._x[:r, 0].copy(),
                        d_omega=self._x[:r, 1].copy(), P_e=self._aux[:r, A_PE].copy(),
                        t_k=np.arange(self.k) * self.sc.Ts_s, P_s=self._Ps_hist[: self.k].copy(),
                        limit_pu=self.limit.copy(), inertia_s=self.mdata["H_s"].copy(),
                        gen_buses=self.case.gen_buses.copy(), clipped=self.clipped,
                        unstable_time_s=self.unstable_time, gen_out_s=self._gen_out_s.copy(),
                        limit_k=self._limits())
        # extra traces of the detailed model (not part of SimResult's fields; absent on classical results)
        res.detail = {"E_fd": self._aux[:r, A_EFD].copy(), "V_t": self._aux[:r, A_VT].copy(),
                      "V_s": self._aux[:r, A_VS].copy(), "P_m": self._aux[:r, A_PM].copy(),
                      "machine": self.sc.machine, "exciter": self.sc.exciter, "pss": self.pss_type,
                      "governor": bool(self.sc.governor)}
        if np.any(self.S_ibr != 0):          # inverter-based units: their P and Q (pu, system base)
            res.detail.update({"P_ibr": self._aux[:r, A_PI].copy(), "Q_ibr": self._aux[:r, A_QI].copy(),
                               "ibr_share": self.ibr_share.copy()})
        if self.models is not None:          # a dyr case: the models in use, by role
            res.detail["dyr_models"] = self.models
        return self._storage_result(res)
