"""Turbine-governors of PSS/E dyr records beyond TGOV1 and IEEEG1: IEESGO, HYGOV, GAST (governor.py dispatches).

Input: the machine's speed deviation d_omega in pu (positive when fast); output P_m on the system base. The state
rows GOV1..GOV6 and the parameter rows are layout.py's (its comments name what each holds per model).

IEESGO (PSS/E IEESGO, IEEE standard steam governor; as ANDES 2.0 andes/models/governor/ieesgo.py), system base:
    T_1 dx_1/dt = K_1 d_omega - x_1                                 speed lag (T = 0: passes its input)
    T_3 dx_2/dt = x_1 - x_2,   y_2 = x_2 + (T_2/T_3)(x_1 - x_2)     lead-lag (1 + s T_2)/(1 + s T_3)
    p = clip(P_ref - y_2, P_MIN, P_MAX)                              (an output limit: no state held)
    T_4 dx_3/dt = p - x_3,  T_5 dx_4/dt = K_2 x_3 - x_4,  T_6 dx_5/dt = K_3 x_4 - x_5
    P_m = (1 - K_2) x_3 + (1 - K_3) x_4 + x_5
  K_1 x M_B/S_b, P_MAX, P_MIN x M_B/S_b (PSS/E: on MBASE; ANDES 2.0 scales P_MAX, P_MIN but not K_1: the same
  only where MBASE = S_b).
HYGOV (PSS/E HYGOV, hydro turbine with a non-elastic water column and no-load flow), on the machine base:
    u = P_ref - d_omega - R c,   T_f de/dt = u - e                   filter
    dc/dt = clip((1/r)(de/dt + e/T_r), -VELM, VELM),  c in [G_MIN, G_MAX] (non-windup)
                                                                     PI (1 + s T_r)/(r T_r s), velocity limit
    T_g dg/dt = c - g                                                gate servo
    h = (q/g)^2,   T_w dq/dt = 1 - h                                 water column
    P_m = (M_B/S_b) (A_t h (q - q_NL) - D_turb d_omega g)
  ANDES 2.0 (andes/models/governor/hygov.py) departs from this where M_B != S_b or r T_r != 1: its PI integrates
  e with gain 1 (its T_r is unused), on a gate scaled to the system base, so it equals PSS/E's only where
  r T_r = M_B/S_b; its flow integrator T_w dq/dt = 1 - h is not rescaled with its system-base flow (an effective
  T_w x M_B/S_b) and D_turb is scaled to the system base twice; its position limit holds the integral part, not
  c, and its velocity limit bounds the integral's rate by +-VELM - e/r. validation/andes_models.py (hygov)
  compares on data where the two agree.
GAST (PSS/E GAST, gas turbine; as ANDES 2.0 andes/models/governor/gast.py), system base:
    u = P_ref - (M_B/(S_b R)) d_omega,   v_9 = A_T + K_T (A_T - x_3)  load limit
    T_1 dx_1/dt = min(u, v_9) - x_1,   x_1 in [V_MIN, V_MAX] (non-windup)                valve
    T_2 dx_2/dt = x_1 - x_2,   T_3 dx_3/dt = x_2 - x_3,   P_m = x_2 - D_turb d_omega
  A_T, V_MAX, V_MIN, D_turb x M_B/S_b.
P_ref of each: the value that makes the power-flow P_m an equilibrium (init_psse_governors).
"""
from __future__ import annotations

import numpy as np

from plant_server.model import njit
from plant_server.detailed.layout import (GOV1, GOV2, GOV3, GOV4, GOV5, GOV6, GOV_GAST, GOV_HYGOV, GOV_IEESGO,
                                         P_GAT, P_GDT, P_GKT, P_GOV, P_GLIM, P_GQNL, P_GR, P_GREF, P_GRT, P_GSK2, P_GSK3,
                                         P_GT1, P_GT2, P_GT3, P_GT4, P_GT5, P_GT6, P_GVELM, P_GVMAX, P_GVMIN, P_GZI,
                                         P_KGOV)


@njit()
def _lag(x, u, t):
    """(output, derivative) of the lag 1/(1 + s t) with state x; t = 0: pass-through."""
    if t > 0.0:
        return x, (u - x) / t
    return u, 0.0


@njit()
def _clip(v, lo, hi):
    return lo if v < lo else (hi if v > hi else v)


@njit()
def ieesgo_pm(X, P, i, dw_pu, DX):
    """P_m of an IEESGO (module docstring); writes its rows of DX."""
    x1, DX[GOV1, i] = _lag(X[GOV1, i], P[P_KGOV, i] * dw_pu, P[P_GT1, i])
    t3 = P[P_GT3, i]
    x2 = X[GOV2, i]
    DX[GOV2, i] = (x1 - x2) / t3
    y2 = x2 + P[P_GT2, i] / t3 * (x1 - x2)
    p = _clip(P[P_GREF, i] - y2, P[P_GVMIN, i], P[P_GVMAX, i])
    y3, DX[GOV3, i] = _lag(X[GOV3, i], p, P[P_GT4, i])
    y4, DX[GOV4, i] = _lag(X[GOV4, i], P[P_GSK2, i] * y3, P[P_GT5, i])
    y5, DX[GOV5, i] = _lag(X[GOV5, i], P[P_GSK3, i] * y4, P[P_GT6, i])
    DX[GOV6, i] = 0.0
    return (1.0 - P[P_GSK2, i]) * y3 + (1.0 - P[P_GSK3, i]) * y4 + y5


@njit()
def hygov_pm(X, P, i, dw_pu, DX):
    """P_m of a HYGOV (module docstring); writes its rows of DX."""
    e = X[GOV1, i]
    c = X[GOV2, i]
    g = X[GOV3, i]
    q = X[GOV4, i]
    u = P[P_GREF, i] - dw_pu - P[P_GR, i] * c
    de = (u - e) / P[P_GT1, i]
    DX[GOV1, i] = de
    velm = P[P_GVELM, i]
    dc = _clip((de + e / P[P_GT2, i]) / P[P_GRT, i], -velm, velm)
    lo = P[P_GVMIN, i]
    hi = P[P_GVMAX, i]
    if (c >= hi and dc > 0.0) or (c <= lo and dc < 0.0):
        dc = 0.0
    DX[GOV2, i] = dc
    DX[GOV3, i] = (_clip(c, lo, hi) - g) / P[P_GT3, i]
    gg = g if g > 1e-6 else 1e-6                 # a closed gate: no flow term blows up
    h = (q / gg) ** 2
    DX[GOV4, i] = (1.0 - h) / P[P_GT4, i]
    DX[GOV5, i] = 0.0
    DX[GOV6, i] = 0.0
    return P[P_GZI, i] * (P[P_GAT, i] * h * (q - P[P_GQNL, i]) - P[P_GDT, i] * dw_pu * g)


@njit()
def gast_pm(X, P, i, dw_pu, DX):
    """P_m of a GAST (module docstring); writes its rows of DX."""
    x1 = X[GOV1, i]
    x2 = X[GOV2, i]
    x3 = X[GOV3, i]
    u = P[P_GREF, i] - P[P_KGOV, i] * dw_pu
    v9 = P[P_GLIM, i] + P[P_GKT, i] * (P[P_GLIM, i] - x3)
    lo = P[P_GVMIN, i]
    hi = P[P_GVMAX, i]
    f = ((u if u < v9 else v9) - x1) / P[P_GT1, i]
    if (x1 >= hi and f > 0.0) or (x1 <= lo and f < 0.0):
        f = 0.0
    DX[GOV1, i] = f
    DX[GOV2, i] = (_clip(x1, lo, hi) - x2) / P[P_GT2, i]
    DX[GOV3, i] = (x2 - x3) / P[P_GT3, i]
    DX[GOV4, i] = 0.0
    DX[GOV5, i] = 0.0
    DX[GOV6, i] = 0.0
    return x2 - P[P_GDT, i] * dw_pu


def init_psse_governors(X, P, Pm0) -> list[str]:
    """States and P_ref of the IEESGO, HYGOV and GAST columns at P_m = Pm0 (system pu), d_omega = 0. Returns
    warnings (an initial valve or gate outside its limits: the limits are widened to include it, as for TGOV1)."""
    warn = []
    for i in range(X.shape[1]):
        typ = P[P_GOV, i]
        pm = Pm0[i]
        if typ == GOV_IEESGO:
            X[GOV1, i] = X[GOV2, i] = 0.0
            X[GOV3, i] = pm
            X[GOV4, i] = P[P_GSK2, i] * pm
            X[GOV5, i] = P[P_GSK3, i] * P[P_GSK2, i] * pm
            P[P_GREF, i] = pm
            warn += _widen(P, i, pm, "P_ref")
        elif typ == GOV_HYGOV:
            q0 = pm / (P[P_GZI, i] * P[P_GAT, i]) + P[P_GQNL, i]
            X[GOV1, i] = 0.0
            X[GOV2, i] = X[GOV3, i] = X[GOV4, i] = q0
            P[P_GREF, i] = P[P_GR, i] * q0
            warn += _widen(P, i, q0, "HYGOV gate")
        elif typ == GOV_GAST:
            X[GOV1, i] = X[GOV2, i] = X[GOV3, i] = pm
            P[P_GREF, i] = pm
            warn += _widen(P, i, pm, "GAST valve")
            if P[P_GLIM, i] < pm:                  # v_9 = A_T + K_T (A_T - P_m) < P_m: the load limit acts at t = 0
                warn.append(f"machine {i + 1}: GAST load limit AT {P[P_GLIM, i]:.3f} pu is below the initial P_m "
                            f"{pm:.3f} pu: the start is not an equilibrium")
    return warn


def _widen(P, i, v, what) -> list[str]:
    lo, hi = P[P_GVMIN, i], P[P_GVMAX, i]
    if lo <= v <= hi:
        return []
    P[P_GVMIN, i], P[P_GVMAX, i] = min(lo, v), max(hi, v)
    return [f"machine {i + 1}: initial {what} {v:.3f} pu is outside the limits [{lo:g}, {hi:g}]; limits widened "
            f"to include it"]
