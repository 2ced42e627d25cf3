"""Excitation systems of the detailed model.

Static exciter (``sexs``; the SimPowerSystems 39-bus model's exciter on all ten machines: Simulink "Excitation
System" block with T_e = 0 and K_f = 0; data in plant_server/data/exciters_sexs.csv):
    T_r dV_m/dt = V_t - V_m
    u = V_ref - V_m + V_s
    T_b dx_ll/dt = u - x_ll,   y = x_ll + (T_c/T_b)(u - x_ll)            lead-lag (1 + s T_c)/(1 + s T_b)
    T_a dV_R/dt = K_a y - V_R,  V_R held inside [E_min, E_max]            non-windup limit
    E_fd = V_R
IEEE DC1A (``dc1a``; IEEE Std 421.5 type DC1A, Athay data in plant_server/data/exciters_dc1a.csv):
    V_m = V_t (T_r = 0) or T_r dV_m/dt = V_t - V_m
    V_F = (K_F/T_F)(E_fd - x_F),  T_F dx_F/dt = E_fd - x_F               rate feedback s K_F/(1 + s T_F) E_fd
    u = V_ref - V_m - V_F + V_s, lead-lag as above (bypassed when T_B = 0)
    T_A dV_R/dt = K_A y - V_R,  V_R in [V_RMIN, V_RMAX] (non-windup)
    T_E dE_fd/dt = V_R - (K_E + S_E(E_fd)) E_fd,  S_E = B (E_fd - A)^2 / E_fd for E_fd > A (else 0)
ESST3A (``esst3a``; PSS/E / IEEE Std 421.5 ST3A, a dyr record only; as ANDES 2.0 andes/models/exciter/esst3a.py):
    T_r dV_m/dt = V_t - V_m,   u = clip(V_ref - V_m + V_s, V_IMIN, V_IMAX),  lead-lag T_C/T_B as above
    T_A dV_R/dt = K_A y - V_R, V_R in [V_RMIN, V_RMAX] (non-windup; T_A = 0: V_R = clip(K_A y))
    V_E = |K_P e^{j theta_P} V_t + j (K_I + K_P e^{j theta_P} X_L) I_t|,  I_N = K_C X_ad I_fd / V_E
    F_EX = 1 (I_N <= 0), 1 - 0.577 I_N (<= 0.433), sqrt(0.75 - I_N^2) (<= 0.75), 1.732 (1 - I_N) (<= 1), 0
    V_B = min(V_E F_EX, V_BMAX),  V_G = min(K_G E_fd, V_GMAX)
    T_M dV_M/dt = K_M (V_R - V_G) - V_M, V_M in [V_MMIN, V_MMAX] (non-windup),   E_fd = V_B V_M
ESDC2A (``dc1a`` with VRSCALE = 1; PSS/E ESDC2A, IEEE 421.5 DC2A; ANDES 2.0 andes/models/exciter/esdc2a.py): DC1A
    with the regulator limits V_t V_RMIN, V_t V_RMAX (V_t the terminal voltage, not the transducer's output); the
    V_R state is held inside the moving limits (project_exciter), as IEEE 421.5's non-windup limit and ANDES.
``none``: E_fd constant at its initial value.
Options of both types for the PSS/E dyr models (plant_server/detailed/dyr.py maps the records; all off for ieee39):
    static type: E_fd = clip(V_R, s E_MIN, s E_MAX), s = V_t if ESCALE = 1 else 1 (ieee39 / SEXS: E = V_R limits);
    static type with K_F != 0: the rate feedback of DC1A on E_fd (EXST1);
    VILIM = 1: the error u (with V_s and the rate feedback) clipped to [V_IMIN, V_IMAX] before the lead-lag.
Non-windup limits: the state derivative is zeroed when the state is at a limit and would move outward; the
output is clipped so that a Runge-Kutta stage never applies a value beyond the limit.
"""
from __future__ import annotations

import math

import numpy as np

from plant_server.case import DATA_DIR, read_table
from dess.config.scenario import EXCITERS  # the names (dess.scenario owns them)
from plant_server.model import njit
from plant_server.detailed.machines import field_current
from plant_server.detailed.layout import (P_VRSCALE, A_ID, A_IQ, A_VD, A_VQ, A_VT, EXC_ESST3A, P_KC3, P_KG, P_KI3, P_KM, P_KP3I,
                                         P_KP3R, P_TM, P_VBMAX, P_VGMAX, P_VMMAX, P_VMMIN, P_XL3, XVM,
                                         EFD, EXC_DC1A, EXC_NONE, EXC_STATIC, P_EFD0, P_EMAX, P_EMIN, P_ESCALE, P_EXC, P_KA, P_KE, P_KF, P_SATA, P_SATB, P_TA,
                                         P_TB, P_TC, P_TE, P_TF, P_TR, P_VILIM, P_VIMAX, P_VIMIN, P_VREF, P_VRMAX,
                                         P_VRMIN, VM, VR, XLL, XVF)


@njit()
def _fex(i_n):
    """Rectifier regulation F_EX(I_N) (IEEE 421.5 / ANDES)."""
    if i_n <= 0.0:
        return 1.0
    if i_n <= 0.433:
        return 1.0 - 0.577 * i_n
    if i_n <= 0.75:
        return math.sqrt(0.75 - i_n * i_n)
    if i_n <= 1.0:
        return 1.732 * (1.0 - i_n)
    return 0.0


@njit()
def esst3a_vb(X, P, i, aux):
    """V_B of an ESST3A: the compound source V_E (terminal voltage and current) with its rectifier regulation."""
    vd = aux[A_VD, i]
    vq = aux[A_VQ, i]
    Id = aux[A_ID, i]
    Iq = aux[A_IQ, i]
    kr = P[P_KP3R, i]
    ki = P[P_KP3I, i]
    # K_P V + j (K_I + K_P X_L) I, K_P complex, V = vd + j vq, I = Id + j Iq (the rotor frame; |.| is frame-free)
    br = -ki * P[P_XL3, i]
    bi = P[P_KI3, i] + kr * P[P_XL3, i]
    re = kr * vd - ki * vq + br * Id - bi * Iq
    im = kr * vq + ki * vd + br * Iq + bi * Id
    ve = math.sqrt(re * re + im * im)
    i_n = P[P_KC3, i] * field_current(X, P, i, Id) / ve if ve > 0.0 else 1.0
    vb = ve * _fex(i_n)
    hi = P[P_VBMAX, i]
    return hi if vb > hi else vb


@njit()
def exciter_output(X, P, i, aux):
    """E_fd applied to machine i (aux: its network quantities, for limits and sources that move with them)."""
    typ = P[P_EXC, i]
    vt = aux[A_VT, i]
    if typ == EXC_ESST3A:
        return esst3a_vb(X, P, i, aux) * X[XVM, i]
    if typ == EXC_STATIC:
        v = X[VR, i]
        s = vt if P[P_ESCALE, i] != 0.0 else 1.0
        lo = s * P[P_EMIN, i]
        hi = s * P[P_EMAX, i]
        return lo if v < lo else (hi if v > hi else v)
    if typ == EXC_DC1A:
        return X[EFD, i]
    return P[P_EFD0, i]


@njit()
def _nonwindup(x, f, lo, hi):
    if (x >= hi and f > 0.0) or (x <= lo and f < 0.0):
        return 0.0
    return f


@njit()
def exciter_derivs(X, P, i, aux, Vs, DX):
    """Exciter rows of DX."""
    typ = P[P_EXC, i]
    Vt = aux[A_VT, i]
    DX[VM, i] = 0.0
    DX[XLL, i] = 0.0
    DX[VR, i] = 0.0
    DX[EFD, i] = 0.0
    DX[XVF, i] = 0.0
    DX[XVM, i] = 0.0
    if typ == EXC_NONE:
        return
    tr = P[P_TR, i]
    if tr > 0.0:
        vm = X[VM, i]
        DX[VM, i] = (Vt - vm) / tr
    else:
        vm = Vt
    u = P[P_VREF, i] - vm + Vs
    lo = P[P_VRMIN, i]
    hi = P[P_VRMAX, i]
    if P[P_VRSCALE, i] != 0.0:
        lo *= Vt
        hi *= Vt
    if typ == EXC_DC1A:
        efd = X[EFD, i]
        tf = P[P_TF, i]
        u -= P[P_KF, i] / tf * (efd - X[XVF, i])
        DX[XVF, i] = (efd - X[XVF, i]) / tf
    elif P[P_KF, i] != 0.0:                      # static exciter with rate feedback on E_fd (EXST1)
        efd = exciter_output(X, P, i, aux)
        tf = P[P_TF, i]
        u -= P[P_KF, i] / tf * (efd - X[XVF, i])
        DX[XVF, i] = (efd - X[XVF, i]) / tf
    if P[P_VILIM, i] != 0.0:
        u = P[P_VIMIN, i] if u < P[P_VIMIN, i] else (P[P_VIMAX, i] if u > P[P_VIMAX, i] else u)
    tb = P[P_TB, i]
    if tb > 0.0:
        xll = X[XLL, i]
        DX[XLL, i] = (u - xll) / tb
        y = xll + P[P_TC, i] / tb * (u - xll)
    else:
        y = u
    vr = X[VR, i]
    if typ == EXC_ESST3A:
        ta = P[P_TA, i]
        if ta > 0.0:
            DX[VR, i] = _nonwindup(vr, (P[P_KA, i] * y - vr) / ta, lo, hi)
        else:
            vr = P[P_KA, i] * y
        vr = lo if vr < lo else (hi if vr > hi else vr)
        efd = exciter_output(X, P, i, aux)
        vg = P[P_KG, i] * efd
        if vg > P[P_VGMAX, i]:
            vg = P[P_VGMAX, i]
        vm_ = X[XVM, i]
        DX[XVM, i] = _nonwindup(vm_, (P[P_KM, i] * (vr - vg) - vm_) / P[P_TM, i], P[P_VMMIN, i], P[P_VMMAX, i])
        return
    DX[VR, i] = _nonwindup(vr, (P[P_KA, i] * y - vr) / P[P_TA, i], lo, hi)
    if typ == EXC_DC1A:
        efd = X[EFD, i]
        vrc = lo if vr < lo else (hi if vr > hi else vr)
        a = P[P_SATA, i]
        se = P[P_SATB, i] * (efd - a) ** 2 / efd if (efd > a and efd > 0.0) else 0.0
        DX[EFD, i] = (vrc - (P[P_KE, i] + se) * efd) / P[P_TE, i]


@njit()
def project_exciter(X, P, i, aux):
    """Clamp the non-windup regulator state into its limits after an integration step (a Runge-Kutta step can
    end slightly beyond a limit; without this the state would sit outside and delay the output's return).
    V_t-scaled limits (ESDC2A) move with the terminal voltage: the state is clamped into the limits at the step's
    last V_t (aux, from its last stage), so it follows a limit that falls below it (a fault) instead of staying
    where it stood, as a non-windup limit of PSS/E and IEEE 421.5 requires (the output was already clipped)."""
    if P[P_EXC, i] != EXC_NONE:
        lo = P[P_VRMIN, i]
        hi = P[P_VRMAX, i]
        if P[P_VRSCALE, i] != 0.0:
            lo *= aux[A_VT, i]
            hi *= aux[A_VT, i]
        v = X[VR, i]
        X[VR, i] = lo if v < lo else (hi if v > hi else v)
        if P[P_EXC, i] == EXC_ESST3A:
            lo = P[P_VMMIN, i]
            hi = P[P_VMMAX, i]
            v = X[XVM, i]
            X[XVM, i] = lo if v < lo else (hi if v > hi else v)


def quad_saturation(E1, SE1, E2, SE2):
    """(A, B) of S_E(E) = B (E - A)^2 / E through (E1, SE1), (E2, SE2) (ANDES ExcQuadSat / PSS/E)."""
    E1, SE1, E2, SE2 = map(np.asarray, (E1, SE1, E2, SE2))
    r = np.sqrt(SE1 * E1 / (SE2 * E2))
    A = (E1 - r * E2) / (1.0 - r)
    B = SE1 * E1 / (E1 - A) ** 2
    return A, B


def _by_bus(table: dict, buses) -> dict:
    idx = []
    for b in buses:
        hit = np.nonzero(table["bus"].astype(int) == int(b))[0]
        idx.append(int(hit[0]) if len(hit) else -1)
    return idx


def fill_exciter_params(P: np.ndarray, exciter: str, buses, data_dir=DATA_DIR):
    """Exciter rows of P. ``exciter``: sexs | dc1a | none. Units missing from a table get no exciter."""
    if exciter not in EXCITERS:
        raise ValueError(f"unknown exciter {exciter!r} ({', '.join(EXCITERS)})")
    P[P_EXC] = EXC_NONE
    if exciter == "none":
        return
    t = read_table(data_dir / f"exciters_{exciter}.csv")
    idx = _by_bus(t, buses)
    for i, k in enumerate(idx):
        if k < 0:
            continue
        P[P_TR, i] = t["Tr_s"][k]
        P[P_KA, i] = t["Ka"][k]
        P[P_TA, i] = t["Ta_s"][k]
        P[P_TB, i] = t["Tb_s"][k]
        P[P_TC, i] = t["Tc_s"][k]
        if exciter == "sexs":
            P[P_EXC, i] = EXC_STATIC
            P[P_VRMIN, i] = P[P_EMIN, i] = t["Emin_pu"][k]
            P[P_VRMAX, i] = P[P_EMAX, i] = t["Emax_pu"][k]
        else:
            P[P_EXC, i] = EXC_DC1A
            P[P_VRMIN, i] = t["VRmin_pu"][k]
            P[P_VRMAX, i] = t["VRmax_pu"][k]
            P[P_KE, i] = t["Ke"][k]
            P[P_TE, i] = t["Te_s"][k]
            P[P_KF, i] = t["Kf"][k]
            P[P_TF, i] = t["Tf_s"][k]
            P[P_SATA, i], P[P_SATB, i] = quad_saturation(t["E1_pu"][k], t["SE1"][k], t["E2_pu"][k], t["SE2"][k])


def init_exciters(X: np.ndarray, P: np.ndarray, efd0: np.ndarray, Vt0: np.ndarray, aux=None) -> list[str]:
    """Exciter states and V_ref at equilibrium with E_fd = efd0, V_t = Vt0, V_s = 0 (aux: the network quantities
    at the equilibrium, for ESST3A's source). Returns warnings (a required E_fd or V_R outside its limits)."""
    warn = []
    P[P_EFD0] = efd0
    for i in range(X.shape[1]):
        typ = P[P_EXC, i]
        if typ == EXC_NONE:
            continue
        X[VM, i] = Vt0[i]
        ka = P[P_KA, i]
        if typ == EXC_STATIC:
            vr = efd0[i]
            s = Vt0[i] if P[P_ESCALE, i] else 1.0
            if not (s * P[P_EMIN, i] <= vr <= s * P[P_EMAX, i]):
                warn.append(f"machine {i + 1}: initial E_fd {vr:.3f} pu outside its output limits "
                            f"[{s * P[P_EMIN, i]:g}, {s * P[P_EMAX, i]:g}]")
            X[XVF, i] = efd0[i]
        elif typ == EXC_ESST3A:
            vb = esst3a_vb(X, P, i, aux)
            vm = efd0[i] / vb
            if not (P[P_VMMIN, i] <= vm <= P[P_VMMAX, i]):
                warn.append(f"machine {i + 1}: initial ESST3A V_M {vm:.3f} pu outside "
                            f"[{P[P_VMMIN, i]:g}, {P[P_VMMAX, i]:g}]")
            X[XVM, i] = vm
            vr = vm / P[P_KM, i] + min(P[P_KG, i] * efd0[i], P[P_VGMAX, i])
        else:
            a, b = P[P_SATA, i], P[P_SATB, i]
            se = b * (efd0[i] - a) ** 2 / efd0[i] if (efd0[i] > a and efd0[i] > 0) else 0.0
            vr = (P[P_KE, i] + se) * efd0[i]
            X[EFD, i] = efd0[i]
            X[XVF, i] = efd0[i]
        sv = Vt0[i] if P[P_VRSCALE, i] else 1.0
        if not (sv * P[P_VRMIN, i] <= vr <= sv * P[P_VRMAX, i]):
            warn.append(f"machine {i + 1}: initial regulator output {vr:.3f} pu outside "
                        f"[{sv * P[P_VRMIN, i]:g}, {sv * P[P_VRMAX, i]:g}]")
        if P[P_VILIM, i] and not (P[P_VIMIN, i] <= vr / ka <= P[P_VIMAX, i]):
            warn.append(f"machine {i + 1}: initial regulator input {vr / ka:.4f} pu outside "
                        f"[{P[P_VIMIN, i]:g}, {P[P_VIMAX, i]:g}]")
        X[VR, i] = vr
        X[XLL, i] = vr / ka                       # lead-lag in steady state: output = input = V_R / K_A
        P[P_VREF, i] = Vt0[i] + vr / ka
    return warn
