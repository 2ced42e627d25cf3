"""Power system stabilisers of the detailed model. Input: the machine's speed deviation in pu
(d_omega / omega_s); output V_s (pu) added to the exciter's summing junction.

PSS4B (``pss4b``, the multi-band PSS of IEEE Std 421.5, "MB-PSS" of the paper's Simulink model) with the
*simplified settings* (Kamwa, Grondin, Trudel, "IEEE PSS2B versus PSS4B: the limits of performance of modern power
system stabilizers", IEEE Trans. PWRS 20(2) 2005; the Simulink MB-PSS block's simplified mode): three bands
B = L, I, H, each a differential band-pass filter
    H_B(s) = G K_B [ K (1 + s T_1)/(1 + s T_2) - K (1 + s T_2)/(1 + s T_8) ],  T_2 = R T_1, T_8 = R^2 T_1,
    K = (R^2 + R)/(R^2 - 2R + 1) = 66 for R = 1.2,
which simplifies exactly to H_B(s) = G K_B (R + 1) s a / ((1 + s a)(1 + s b)) with a = R T_1, b = R^2 T_1:
peak gain G K_B and zero phase at the centre frequency F_B = 1/(2 pi sqrt(a b)); we place the centre at F_B,
a = 1/(2 pi F_B sqrt(R)), b = sqrt(R)/(2 pi F_B). Settings of the SimPowerSystems benchmark: G = 1,
F_L = 0.2 Hz, K_L = 30; F_I = 1.25 Hz, K_I = 40; F_H = 12 Hz, K_H = 160.
Output limits (stated; the paper gives none): each band |V_L| <= 0.075, |V_I| <= 0.15, |V_H| <= 0.15 pu, total
|V_s| <= 0.15 pu (the Simulink MB-PSS block's default limits, the IEEE 421.5 sample-data pattern).
States per band: s1 (lag a of the input) and s2 (lag b of the washed-out input u - s1); V_B = G K_B (R+1) s2.
The two speed transducers of the full PSS4B are ideal here (the speed deviation is the state itself).

PSS1A (``pss1a``, IEEE Std 421.5 single-input PSS, speed input):
    V_s = K_s * s T_w/(1 + s T_w) * (1 + s T_1)/(1 + s T_2) * (1 + s T_3)/(1 + s T_4),  |V_s| <= 0.1 pu
(lower limit P_VSMIN = -0.1 here; a dyr's IEEEST sets its own, plant_server/detailed/dyr.py)
ST2CUT (``st2cut``, PSS/E ST2CUT, a dyr record only, speed (MODE 1) or electrical-power input (MODE 3, P_e on
MBASE), the second input off; as ANDES 2.0
andes/models/pss/st2cut.py):
    V_s = clip( (1 + s T_5)/(1 + s T_6) (1 + s T_7)/(1 + s T_8) (1 + s T_9)/(1 + s T_10) s T_3/(1 + s T_4)
                K_1/(1 + s T_1) u,  L_SMIN, L_SMAX)        (a lag or lead-lag with T = 0 passes its input)

PSS1A with the settings of Kundur, "Power System Stability and Control" (1994), Example 12.4 (thyristor exciter with
K_A = 200, like ours): K_s = 20, T_w = 1.4 s, T_1 = 0.154 s, T_2 = 0.033 s, one lead-lag (T_3 = T_4 = 0). Not tuned
for this system; a conventional-PSS reference point only.
"""
from __future__ import annotations

import math

import numpy as np

from plant_server.model import njit
from plant_server.detailed.layout import (PSS_PSS1A, PSS_PSS4B, PSS_ST2CUT, P_SK1, P_ST3, P_ST4, P_ST5, P_ST6, P_ST7,
                                         P_ST8, P_ST9, P_ST10, P_STL1, P_PSSIN, P_PSSZ, code, P_AH, P_AI, P_AL, P_BH, P_BI, P_BL, P_KH, P_KI, P_KL, P_KS, P_PSS, P_T1, P_T2, P_T3, P_T4,
                     P_TW, P_VBIMAX, P_VHMAX, P_VLMAX, P_VSMAX, P_VSMIN, PSS0)

PSS4B_R = 1.2
PSS4B = {"G": 1.0, "FL": 0.2, "KL": 30.0, "FI": 1.25, "KI": 40.0, "FH": 12.0, "KH": 160.0,
         "VLMAX": 0.075, "VIMAX": 0.15, "VHMAX": 0.15, "VSMAX": 0.15}
PSS1A = {"KS": 20.0, "TW": 1.4, "T1": 0.154, "T2": 0.033, "T3": 0.0, "T4": 0.0, "VSMAX": 0.1}


def band_time_constants(F: float, R: float = PSS4B_R) -> tuple[float, float]:
    """(a, b) of a band centred at F Hz."""
    w = 2 * math.pi * F
    return 1.0 / (w * math.sqrt(R)), math.sqrt(R) / w


def fill_pss_params(P, pss: str, settings4b: dict | None = None, settings1a: dict | None = None):
    P[P_PSS] = code("PSS", pss)
    s = {**PSS4B, **(settings4b or {})}
    k = s["G"] * (PSS4B_R + 1.0)
    P[P_KL], P[P_KI], P[P_KH] = k * s["KL"], k * s["KI"], k * s["KH"]
    (P[P_AL], P[P_BL]), (P[P_AI], P[P_BI]), (P[P_AH], P[P_BH]) = (
        band_time_constants(s["FL"]), band_time_constants(s["FI"]), band_time_constants(s["FH"]))
    P[P_VLMAX], P[P_VBIMAX], P[P_VHMAX] = s["VLMAX"], s["VIMAX"], s["VHMAX"]
    c = {**PSS1A, **(settings1a or {})}
    P[P_KS], P[P_TW], P[P_T1], P[P_T2], P[P_T3], P[P_T4] = c["KS"], c["TW"], c["T1"], c["T2"], c["T3"], c["T4"]
    P[P_VSMAX] = s["VSMAX"] if pss == "pss4b" else c["VSMAX"]
    P[P_VSMIN] = -P[P_VSMAX]


def init_pss(X, P, pe):
    """Stabiliser states at the equilibrium: zero for a speed input; for an electrical-power input (PSSIN = 1) the
    washout holds the initial input (PSS1A) or the input lag's output (ST2CUT), so that V_s = 0."""
    u0 = pe * P[P_PSSZ]
    on = (P[P_PSSIN] != 0.0) & (P[P_PSS] == PSS_PSS1A)
    X[PSS0] = np.where(on, u0, X[PSS0])
    st = (P[P_PSSIN] != 0.0) & (P[P_PSS] == PSS_ST2CUT)
    X[PSS0] = np.where(st, P[P_SK1] * u0, X[PSS0])
    X[PSS0 + 2] = np.where(st, P[P_SK1] * u0, X[PSS0 + 2])


@njit()
def _clip(v, m):
    return -m if v < -m else (m if v > m else v)


@njit()
def _leadlag(x, u, t_lead, t_lag):
    """(output, derivative) of (1 + s t_lead)/(1 + s t_lag) with state x; t_lag = 0: pass-through."""
    if t_lag <= 0.0:
        return u, 0.0
    return x + t_lead / t_lag * (u - x), (u - x) / t_lag


@njit()
def pss_output_and_derivs(X, P, i, u, DX):
    """V_s of machine i for speed input u (pu); writes the PSS rows of DX. Also returns the three band
    outputs before limiting (for the record)."""
    typ = P[P_PSS, i]
    for r in range(6):
        DX[PSS0 + r, i] = 0.0
    if typ == PSS_PSS4B:
        vs = 0.0
        for b in range(3):
            if b == 0:
                a, bb, k, lim = P[P_AL, i], P[P_BL, i], P[P_KL, i], P[P_VLMAX, i]
            elif b == 1:
                a, bb, k, lim = P[P_AI, i], P[P_BI, i], P[P_KI, i], P[P_VBIMAX, i]
            else:
                a, bb, k, lim = P[P_AH, i], P[P_BH, i], P[P_KH, i], P[P_VHMAX, i]
            s1 = X[PSS0 + 2 * b, i]
            s2 = X[PSS0 + 2 * b + 1, i]
            y1 = u - s1
            DX[PSS0 + 2 * b, i] = y1 / a
            DX[PSS0 + 2 * b + 1, i] = (y1 - s2) / bb
            vs += _clip(k * s2, lim)
        return _clip(vs, P[P_VSMAX, i])
    if typ == PSS_PSS1A:
        xw = X[PSS0, i]
        tw = P[P_TW, i]
        y = P[P_KS, i] * (u - xw)
        DX[PSS0, i] = (u - xw) / tw
        y, DX[PSS0 + 1, i] = _leadlag(X[PSS0 + 1, i], y, P[P_T1, i], P[P_T2, i])
        y, DX[PSS0 + 2, i] = _leadlag(X[PSS0 + 2, i], y, P[P_T3, i], P[P_T4, i])
        lo = P[P_VSMIN, i]
        hi = P[P_VSMAX, i]
        return lo if y < lo else (hi if y > hi else y)
    if typ == PSS_ST2CUT:
        k1 = P[P_SK1, i]
        t1 = P[P_STL1, i]
        if t1 > 0.0:
            y = X[PSS0, i]
            DX[PSS0, i] = (k1 * u - y) / t1
        else:
            y = k1 * u
        xw = X[PSS0 + 2, i]
        t4 = P[P_ST4, i]
        DX[PSS0 + 2, i] = (y - xw) / t4
        y = P[P_ST3, i] / t4 * (y - xw)
        y, DX[PSS0 + 3, i] = _leadlag(X[PSS0 + 3, i], y, P[P_ST5, i], P[P_ST6, i])
        y, DX[PSS0 + 4, i] = _leadlag(X[PSS0 + 4, i], y, P[P_ST7, i], P[P_ST8, i])
        y, DX[PSS0 + 5, i] = _leadlag(X[PSS0 + 5, i], y, P[P_ST9, i], P[P_ST10, i])
        lo = P[P_VSMIN, i]
        hi = P[P_VSMAX, i]
        return lo if y < lo else (hi if y > hi else y)
    return 0.0
