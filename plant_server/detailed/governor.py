"""Turbine-governor TGOV1 (PSS/E TGOV1, steam turbine with reheat lead-lag), optional (off by default):
    T_1 dx_1/dt = P_ref - (S_n/S_base)(d_omega/omega_s)/R - x_1,   x_1 in [V_MIN, V_MAX] (non-windup)
    T_3 dx_2/dt = x_1 - x_2,   P_m = x_2 + (T_2/T_3)(x_1 - x_2) - D_t d_omega/omega_s
Settings (the 39-bus data has no governor data): R = 0.05 on a 1000 MVA unit rating (the machine base of the
PSAT and SimPowerSystems copies of the case), T_1 = 0.5 s, T_2 = 3 s, T_3 = 10 s, D_t = 0 (PSS/E's TGOV1 example
values); V_MAX = P_max of case39_gen.csv, V_MIN = 0 (pu on 100 MVA), widened to include the initial P_m
(MATPOWER's P_max of the slack unit at bus 31, 646 MW, is below its power-flow output of 677.9 MW).
"""
from __future__ import annotations

import numpy as np

from plant_server.model import njit
from plant_server.detailed.layout import GOV1, GOV2, GOV_NONE, GOV_TGOV1, P_GDT, P_GOV, P_GT1, P_GT2, P_GT3, P_GVMAX, P_GVMIN, P_KGOV, P_PM0

TGOV1 = {"R": 0.05, "Sn_MVA": 1000.0, "T1": 0.5, "T2": 3.0, "T3": 10.0, "Dt": 0.0}


def fill_governor_params(P, on: bool, Pmax_pu: np.ndarray, base_mva: float = 100.0, settings: dict | None = None):
    s = {**TGOV1, **(settings or {})}
    P[P_GOV] = GOV_TGOV1 if on else GOV_NONE
    P[P_KGOV] = s["Sn_MVA"] / base_mva / s["R"]
    P[P_GT1], P[P_GT2], P[P_GT3], P[P_GDT] = s["T1"], s["T2"], s["T3"], s["Dt"]
    P[P_GVMAX] = Pmax_pu
    P[P_GVMIN] = 0.0


def init_governor(X, P, Pm0):
    """Governor states at P_m = Pm0 (the reference is P_ref = Pm0). Returns warnings."""
    P[P_PM0] = Pm0
    X[GOV1] = Pm0
    X[GOV2] = Pm0
    warn = []
    on = P[P_GOV] != GOV_NONE
    if np.any(on):
        for i in np.nonzero(on & ((Pm0 > P[P_GVMAX]) | (Pm0 < P[P_GVMIN])))[0]:
            warn.append(f"machine {i + 1}: P_m = {Pm0[i]:.3f} pu is outside the valve limits "
                        f"[{P[P_GVMIN, i]:g}, {P[P_GVMAX, i]:g}]; limits widened to include it")
        P[P_GVMAX] = np.where(on, np.maximum(P[P_GVMAX], Pm0), P[P_GVMAX])
        P[P_GVMIN] = np.where(on, np.minimum(P[P_GVMIN], Pm0), P[P_GVMIN])
    return warn


@njit()
def governor_pm(X, P, i, dw_pu, DX):
    """P_m of machine i; writes the governor rows of DX."""
    if P[P_GOV, i] == GOV_NONE:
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
    """Clamp the valve state into its non-windup limits after an integration step."""
    if P[P_GOV, i] != GOV_NONE:
        lo = P[P_GVMIN, i]
        hi = P[P_GVMAX, i]
        v = X[GOV1, i]
        X[GOV1, i] = lo if v < lo else (hi if v > hi else v)
