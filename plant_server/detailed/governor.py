"""Turbine-governors of the detailed model, optional (off by default). Input: the machine's speed deviation in pu.

TGOV1 (PSS/E TGOV1, steam turbine with reheat lead-lag):
    T_1 dx_1/dt = P_ref - (S_n/S_base)(d_omega/omega_s)/R - x_1,   x_1 in [V_MIN, V_MAX] (non-windup)
    T_3 dx_2/dt = x_1 - x_2,   P_m = x_2 + (T_2/T_3)(x_1 - x_2) - D_t d_omega/omega_s
Settings (the 39-bus data has no governor data): R = 0.05 on a 1000 MVA unit rating (the machine base of the
PSAT and SimPowerSystems copies of the case), T_1 = 0.5 s, T_2 = 3 s, T_3 = 10 s, D_t = 0 (PSS/E's TGOV1 example
values); V_MAX = P_max of case39_gen.csv, V_MIN = 0 (pu on 100 MVA), widened to include the initial P_m
(MATPOWER's P_max of the slack unit at bus 31, 646 MW, is below its power-flow output of 677.9 MW).

IEEEG1 (PSS/E IEEEG1, IEEE type 1 speed governor, one machine: the high-pressure outputs K1, K3, K5, K7; a dyr
record only, plant_server/detailed/dyr.py; as ANDES 2.0 andes/models/governor/ieeeg1.py):
    T_1 dx_1/dt = -d_omega/omega_s - x_1,   y = K (x_1 + (T_2/T_1)(-d_omega/omega_s - x_1))   (T_1 = 0: y = -K d_omega)
    u = (y + P_ref - x_2) / T_3, clipped to [U_C, U_O]                     valve rate limits (P_ref: initial x_2)
    dx_2/dt = u,   x_2 in [P_MIN, P_MAX] (non-windup)                          valve position
    T_4 dx_4/dt = x_2 - x_4,  T_5 dx_5/dt = x_4 - x_5,  T_6 dx_6/dt = x_5 - x_6,  T_7 dx_7/dt = x_6 - x_7
    (a stage with T = 0 passes its input), P_m = K_1 x_4 + K_3 x_5 + K_5 x_6 + K_7 x_7,
with K_1..K_8 normalised to sum 1 (as ANDES: ieee14.dyr's sum to 0.3). Powers on the system base: K, P_MAX, P_MIN,
U_O, U_C times M_B/S_b (PSS/E: all on MBASE; ANDES scales K, P_MAX, P_MIN but not U_O, U_C, the same only where
MBASE = S_b).

IEESGO, HYGOV, GAST (dyr records only): governor_psse.py.
"""
from __future__ import annotations

import numpy as np

from plant_server.model import njit
from plant_server.detailed.governor_psse import gast_pm, hygov_pm, ieesgo_pm, init_psse_governors
from plant_server.detailed.layout import (GOV1, GOV2, GOV3, GOV4, GOV5, GOV6, GOV_GAST, GOV_HYGOV, GOV_IEEEG1,
                                         GOV_IEESGO, GOV_NONE, GOV_TGOV1, P_GDT,
                                         P_GK1, P_GK3, P_GK5, P_GK7, P_GOV, P_GT1, P_GT2, P_GT3, P_GT4, P_GT5, P_GT6,
                                         P_GREF, P_GT7, P_GUC, P_GUO, P_GVMAX, P_GVMIN, P_KGOV, P_PM0)

TGOV1 = {"R": 0.05, "Sn_MVA": 1000.0, "T1": 0.5, "T2": 3.0, "T3": 10.0, "Dt": 0.0}


def fill_governor_params(P, on: bool, Pmax_pu: np.ndarray, base_mva: float = 100.0, settings: dict | None = None):
    s = {**TGOV1, **(settings or {})}
    P[P_GOV] = GOV_TGOV1 if on else GOV_NONE
    P[P_KGOV] = s["Sn_MVA"] / base_mva / s["R"]
    P[P_GT1], P[P_GT2], P[P_GT3], P[P_GDT] = s["T1"], s["T2"], s["T3"], s["Dt"]
    P[P_GVMAX] = Pmax_pu
    P[P_GVMIN] = 0.0


def init_governor(X, P, Pm0):
    """Governor states at P_m = Pm0 (the reference is P_ref = Pm0 for TGOV1, the valve position giving Pm0 for
    IEEEG1; IEESGO, HYGOV, GAST: governor_psse.py). Returns warnings."""
    P[P_PM0] = Pm0
    X[GOV1] = Pm0
    X[GOV2] = Pm0
    warn = []
    psse = np.isin(P[P_GOV], (GOV_IEESGO, GOV_HYGOV, GOV_GAST))
    warn += init_psse_governors(X, P, Pm0)
    on = (P[P_GOV] != GOV_NONE) & ~psse
    g1 = P[P_GOV] == GOV_IEEEG1
    if np.any(g1):
        share = P[P_GK1] + P[P_GK3] + P[P_GK5] + P[P_GK7]
        valve = np.where(g1, Pm0 / np.where(g1, share, 1.0), Pm0)
        X[GOV1] = np.where(g1, 0.0, X[GOV1])
        X[GOV2] = np.where(g1, valve, X[GOV2])
        P[P_GREF] = np.where(g1, valve, 0.0)
        for r in (GOV3, GOV4, GOV5, GOV6):
            X[r] = np.where(g1, valve, X[r])
    if np.any(on):
        valve = np.where(g1, X[GOV2], Pm0)
        for i in np.nonzero(on & ((valve > P[P_GVMAX]) | (valve < P[P_GVMIN])))[0]:
            what = f"valve position {valve[i]:.3f} pu" if g1[i] else f"P_m = {Pm0[i]:.3f} pu"
            warn.append(f"machine {i + 1}: {what} is outside the valve limits "
                        f"[{P[P_GVMIN, i]:g}, {P[P_GVMAX, i]:g}]; limits widened to include it")
        P[P_GVMAX] = np.where(on, np.maximum(P[P_GVMAX], valve), P[P_GVMAX])
        P[P_GVMIN] = np.where(on, np.minimum(P[P_GVMIN], valve), P[P_GVMIN])
    return warn


@njit()
def _stage(x, u, t):
    """(output, derivative) of the lag 1/(1 + s t) with state x; t = 0: pass-through."""
    if t > 0.0:
        return x, (u - x) / t
    return u, 0.0


@njit()
def _ieeeg1(X, P, i, dw_pu, DX):
    """P_m of an IEEEG1 (module docstring); writes its rows of DX."""
    w = -dw_pu
    t1 = P[P_GT1, i]
    if t1 > 0.0:
        x1 = X[GOV1, i]
        DX[GOV1, i] = (w - x1) / t1
        y = P[P_KGOV, i] * (x1 + P[P_GT2, i] / t1 * (w - x1))
    else:
        DX[GOV1, i] = 0.0
        y = P[P_KGOV, i] * w
    x2 = X[GOV2, i]
    u = (y + P[P_GREF, i] - x2) / P[P_GT3, i]
    lo = P[P_GUC, i]
    hi = P[P_GUO, i]
    u = lo if u < lo else (hi if u > hi else u)
    vlo = P[P_GVMIN, i]
    vhi = P[P_GVMAX, i]
    if (x2 >= vhi and u > 0.0) or (x2 <= vlo and u < 0.0):
        u = 0.0
    DX[GOV2, i] = u
    x2c = vlo if x2 < vlo else (vhi if x2 > vhi else x2)
    y4, DX[GOV3, i] = _stage(X[GOV3, i], x2c, P[P_GT4, i])
    y5, DX[GOV4, i] = _stage(X[GOV4, i], y4, P[P_GT5, i])
    y6, DX[GOV5, i] = _stage(X[GOV5, i], y5, P[P_GT6, i])
    y7, DX[GOV6, i] = _stage(X[GOV6, i], y6, P[P_GT7, i])
    return P[P_GK1, i] * y4 + P[P_GK3, i] * y5 + P[P_GK5, i] * y6 + P[P_GK7, i] * y7


@njit()
def governor_pm(X, P, i, dw_pu, DX):
    """P_m of machine i; writes the governor rows of DX."""
    typ = P[P_GOV, i]
    if typ == GOV_IEEEG1:
        return _ieeeg1(X, P, i, dw_pu, DX)
    if typ == GOV_IEESGO:
        return ieesgo_pm(X, P, i, dw_pu, DX)
    if typ == GOV_HYGOV:
        return hygov_pm(X, P, i, dw_pu, DX)
    if typ == GOV_GAST:
        return gast_pm(X, P, i, dw_pu, DX)
    DX[GOV3, i] = 0.0
    DX[GOV4, i] = 0.0
    DX[GOV5, i] = 0.0
    DX[GOV6, i] = 0.0
    if typ == GOV_NONE:
        DX[GOV1, i] = 0.0
        DX[GOV2, i] = 0.0
        return P[P_PM0, i]
    x1 = X[GOV1, i]
    x2 = X[GOV2, i]
    lo = P[P_GVMIN, i]
    hi = P[P_GVMAX, i]
    f = (P[P_PM0, i] - P[P_KGOV, i] * dw_pu - x1) / P[P_GT1, i]
    if (x1 >= hi and f > 0.0) or (x1 <= lo and f < 0.0):
        f = 0.0
    DX[GOV1, i] = f
    x1c = lo if x1 < lo else (hi if x1 > hi else x1)
    t3 = P[P_GT3, i]
    DX[GOV2, i] = (x1c - x2) / t3
    return x2 + P[P_GT2, i] / t3 * (x1c - x2) - P[P_GDT, i] * dw_pu


@njit()
def project_governor(X, P, i):
    """Clamp the valve state into its non-windup limits after an integration step (IEESGO: an output limit only)."""
    typ = P[P_GOV, i]
    if typ != GOV_NONE and typ != GOV_IEESGO:
        r = GOV2 if (typ == GOV_IEEEG1 or typ == GOV_HYGOV) else GOV1
        lo = P[P_GVMIN, i]
        hi = P[P_GVMAX, i]
        v = X[r, i]
        X[r, i] = lo if v < lo else (hi if v > hi else v)
