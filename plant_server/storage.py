"""The storage device at each generator's terminal bus: rating, energy, state of charge, converter.

Parameters: the scenario's [storage] section (dess.config.storage declares them, with units).
Per unit i, with the setpoint u_i held over the control period (zero-order hold):

    converter (t_conv_s = T > 0):  dx_i/dt = clamp((u_i - x_i) / T, -r_i, r_i)     first-order lag, ramp r
    instant   (T = 0):             x_i -> u_i at the ramp rate r_i (at once when r_i = inf)
    rating:                        -P_r,i <= u_i <= P_r,i   (the plant clips the setpoint)
    delivered power:               P_s,i = s x_i, s in [0, 1] the state-of-charge limit below
    stored energy (MWh):           dE_i/dt = -P_s,i / eta   (discharge, P_s > 0)
                                   dE_i/dt = -eta P_s,i     (charge, P_s < 0)

With the setpoint held, x_i(t) is known in closed form (a ramp, then an exponential), so the device
is advanced exactly over each integrator step: its energy is the exact integral of x. The grid sees
each integrator step's mean delivered power (that integral over h): the energy the grid receives is
the energy the device gave, step by step, and the lag's shape is resolved at the integrator step
(dt_max_s; a lag shorter than it is refused). The efficiency applies to a step by the sign of its
mean power. State-of-charge limits: a step that would take E below E_min (above E_max) delivers the
fraction s of its power that lands E exactly on the bound; at the bound no more discharge (charge)
is delivered, and the plant's present limits (``limits``) say so: high = 0 at soc_min, low = 0 at
soc_max. Below the plant's v_floor_pu the network takes less than P_s (the inverter's current
limit): the device is charged for P_s.

The paper's device (the defaults: unlimited energy, instant, no ramp limit) has no state:
``ideal`` is True and the plants keep their constant-setpoint integration (today's numbers exactly).
"""
from __future__ import annotations

import math

import numpy as np

from dess.config.errors import UsageError
from dess.config.storage import ideal as _ideal_unit, merged

MWH_PER_PU_S = 1.0 / 3600.0           # 1 MW for 1 s is 1/3600 MWh (times base_mva for pu)


def response(x0: float, u: float, T: float, r: float, tau: float) -> tuple[float, float]:
    """(x(tau), integral of x over [0, tau]) of the converter from x0 with the setpoint u held:
    dx/dt = clamp((u - x)/T, -r, r) (T > 0), or x -> u at rate r (T = 0; r = inf: at once)."""
    e = u - x0
    if e == 0.0 or tau <= 0.0:
        return x0, x0 * tau
    sg = 1.0 if e > 0 else -1.0
    band = math.inf if math.isinf(r) else r * T    # |u - x| below which the lag is linear (not rate-limited)
    t1 = (abs(e) - band) / r if abs(e) > band else 0.0     # time on the ramp (0 if r = inf)
    if t1 >= tau:                                  # still ramping at tau
        return x0 + sg * r * tau, x0 * tau + 0.5 * sg * r * tau * tau
    x1 = x0 + sg * r * t1 if t1 > 0 else x0
    I1 = x0 * t1 + 0.5 * sg * r * t1 * t1 if t1 > 0 else 0.0
    rest = tau - t1
    if T == 0.0:                                   # reached u: constant from then on
        return u, I1 + u * rest
    a = math.exp(-rest / T)
    return u - (u - x1) * a, I1 + u * rest - (u - x1) * T * (1.0 - a)


class Storage:
    """The devices of one run: their parameters (storage pu on base_mva, MWh), states and limits."""

    def __init__(self, sc, gen_buses, P_m_store: np.ndarray):
        table = sc.storage or {}
        buses = [int(b) for b in gen_buses]
        unknown = sorted(set(int(b) for b in table.get("units", {})) - set(buses))
        if unknown:
            raise UsageError(f"[storage.units] names bus(es) {', '.join(map(str, unknown))} with no generator "
                             f"in the case (generator buses: {', '.join(map(str, buses))})")
        per = [merged(table, b, sc.limit_frac) for b in buses]
        self.base_mva = float(sc.base_mva)
        self.n = len(buses)
        self.P_m_store = P_m_store                 # the plant's array (a trip zeroes its entry)
        self.mw = np.array([np.nan if p["p_max_mw"] is None else p["p_max_mw"] for p in per])
        self.frac = np.array([p["p_max_frac"] for p in per])
        self.own_frac = np.array(["p_max_frac" in table.get("units", {}).get(str(b), {}) for b in buses])
        self.E_cap = np.array([p["energy_mwh"] for p in per])
        fin = np.isfinite(self.E_cap)              # unlimited energy: no bound ever reached
        self.E_min = np.where(fin, self.E_cap * np.array([p["soc_min"] for p in per]), -np.inf)
        self.E_max = np.where(fin, self.E_cap * np.array([p["soc_max"] for p in per]), np.inf)
        self.eta = np.array([p["efficiency"] for p in per])
        self.T = np.array([p["t_conv_s"] for p in per])
        self.r = np.array([p["ramp_mw_per_s"] for p in per]) / self.base_mva        # pu/s
        self.ideal = all(_ideal_unit(p) for p in per)
        self.finite = np.isfinite(self.E_cap)
        self.E = np.where(self.finite, self.E_cap * np.array([p["soc0"] for p in per]), 0.0)
        self.E0 = self.E.copy()
        self.x = np.zeros(self.n)                  # converter output (storage pu)
        self.delivered = np.zeros(self.n)          # mean delivered power of the last integrator step
        self.out = np.zeros(self.n, bool)
        self.rating = self.rating_now(sc.limit_frac)

    # ------------------------------------------------------------------ limits
    def rating_now(self, limit_frac: float) -> np.ndarray:
        """P_r,i (storage pu): p_max_mw / base_mva, else p_max_frac |P_m,i| (a `set` of limit_frac
        changes the fraction of every unit without its own); 0 for a machine out of service."""
        frac = np.where(self.own_frac, self.frac, limit_frac)
        lim = np.where(np.isnan(self.mw), frac * np.abs(self.P_m_store), self.mw / self.base_mva)
        lim[self.out] = 0.0
        return lim

    def set_rating(self, limit_frac: float) -> None:
        self.rating = self.rating_now(limit_frac)

    def trip(self, k: int) -> None:
        """Unit k's machine left service: no storage there from now on."""
        self.out[k] = True
        self.x[k] = 0.0
        self.rating[k] = 0.0

    def limits(self) -> tuple[np.ndarray, np.ndarray]:
        """(low, high) the setpoint may take now: the rating, closed on the side a state-of-charge
        bound blocks (high 0 at soc_min, low 0 at soc_max)."""
        hi = np.where(self.E > self.E_min, self.rating, 0.0)
        lo = np.where(self.E < self.E_max, -self.rating, 0.0)
        return lo, hi

    def soc(self) -> np.ndarray:
        """State of charge (fraction; nan for an unlimited unit)."""
        with np.errstate(invalid="ignore"):
            return np.where(self.finite, self.E / self.E_cap, np.nan)

    def delivering(self) -> np.ndarray:
        """The power the units deliver at this instant (storage pu): the converter output, 0 on
        the side a state-of-charge bound blocks."""
        x = self.x
        return np.where(((x > 0) & (self.E <= self.E_min)) | ((x < 0) & (self.E >= self.E_max)), 0.0, x)

    # ------------------------------------------------------------------ dynamics
    def step(self, u: np.ndarray, h: float) -> np.ndarray:
        """Advance every unit by h with setpoints u held; returns the mean delivered power over the
        step (storage pu), the energy updated exactly."""
        out = self.delivered
        to_mwh = self.base_mva * MWH_PER_PU_S
        for i in range(self.n):
            if self.out[i]:                      # its machine left service (mid-period too): no storage
                out[i] = 0.0
                continue
            x1, I = response(self.x[i], u[i], self.T[i], self.r[i], h)
            self.x[i] = x1
            if self.finite[i] and I != 0.0:
                dE = -I * to_mwh / self.eta[i] if I > 0 else -I * to_mwh * self.eta[i]
                E = self.E[i]
                if I > 0 and E + dE < self.E_min[i]:                   # runs empty in this step
                    s = max(0.0, (E - self.E_min[i]) / -dE)
                    I *= s
                    self.E[i] = self.E_min[i]
                elif I < 0 and E + dE > self.E_max[i]:                 # runs full in this step
                    s = max(0.0, (self.E_max[i] - E) / dE)
                    I *= s
                    self.E[i] = self.E_max[i]
                else:
                    self.E[i] = E + dE
            out[i] = I / h
        return out.copy()

    def energy_used_mwh(self) -> np.ndarray:
        """E(0) - E(now) per unit (MWh; nan for an unlimited unit)."""
        return np.where(self.finite, self.E0 - self.E, np.nan)
