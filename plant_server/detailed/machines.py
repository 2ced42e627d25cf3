"""Synchronous machines of the detailed model and their interface to the network.

Frames and signs (those of PSS/E and ANDES, so that the ANDES comparison is term by term):
a network phasor X = X_re + j X_im is seen in the rotor frame as x_d + j x_q = X e^{-j(delta - pi/2)}, i.e.
    v_d = V_re sin(delta) - V_im cos(delta),   v_q = V_re cos(delta) + V_im sin(delta)
(ANDES: v_d = |V| sin(delta - theta), v_q = |V| cos(delta - theta)); the q axis points along delta, so for a
classical machine delta is the angle of E'. Generator convention for the stator currents I_d, I_q; R_a = 0.

GENROU (round rotor, sub-transient, 6th order: delta, omega, e'_q, e'_d, psi_kd, psi_kq; PSS/E GENROU in the form
of ANDES 2.0 andes/models/synchronous/genrou.py, itself after OpenIPSL GENROU.mo):
    gamma_d1 = (x''_d - x_l)/(x'_d - x_l),  gamma_d2 = (x'_d - x''_d)/(x'_d - x_l)^2   (same for q with x'_q, x''_q)
    psi''_d = gamma_d1 e'_q + (1 - gamma_d1) psi_kd        (= E''_q, the q-axis sub-transient emf)
    psi''_q = gamma_q1 e'_d + (1 - gamma_q1) psi_kq        (= E''_d in the sign convention above)
    stator:  v_q = psi''_d - x''_d I_d,   v_d = psi''_q + x''_q I_q
    T'_d0  de'_q/dt   = E_fd - X_ad I_fd,
           X_ad I_fd = e'_q + (x_d - x'_d)(gamma_d1 I_d - gamma_d2 psi_kd + gamma_d2 e'_q) + S_e psi''_d
    T''_d0 dpsi_kd/dt = -psi_kd + e'_q - (x'_d - x_l) I_d
    T'_q0  de'_d/dt   = -X_aq I_1q,
           X_aq I_1q = e'_d + (x_q - x'_q)(gamma_q2 e'_d - gamma_q2 psi_kq - gamma_q1 I_q) + S_e gamma_qd psi''_q
    T''_q0 dpsi_kq/dt = -psi_kq + e'_d + (x'_q - x_l) I_q
    saturation (PSS/E GENROU, quadratic, ANDES ExcQuadSat(1.0, S10, 1.2, S12)): S_e = B (psi - A)^2 / psi for
    psi = |psi''| = sqrt(psi''_d^2 + psi''_q^2) > A, else 0, with S_e(1.0) = S10, S_e(1.2) = S12 (exciters.py's
    quad_saturation), gamma_qd = (x_q - x_l)/(x_d - x_l).
GENSAL (PSS/E; as GENROU with x'_q = x_q, plant_server/detailed/dyr.py): saturation on the d axis only, S_e of
    |psi''_d| (gamma_qd = 0). ANDES 2.0 has no GENSAL: checked against nothing.
Two-axis (4th order: delta, omega, e'_q, e'_d; Sauer & Pai, "Power System Dynamics and Stability", 1998, sec. 7.1,
in the signs above):
    v_q = e'_q - x'_d I_d,  v_d = e'_d + x'_q I_q
    T'_d0 de'_q/dt = E_fd - e'_q - (x_d - x'_d) I_d,    T'_q0 de'_d/dt = -e'_d + (x_q - x'_q) I_q
    (no saturation: --machine twoaxis drops it, as it drops the sub-transient circuits)
Classical (GENCLS of a dyr case, MODEL_GENCLS): the two-axis equations with x_d = x_q = x'_d = x'_q = the raw's
ZSORCE X and e'_q, e'_d frozen at their initial values (e'_d = 0): a constant emf behind x'_d, no exciter.
Swing (all; as the classical model, eq. 1 of the paper, P_e = air-gap power as in ANDES):
    d delta/dt = d_omega,   M d d_omega/dt = P_m - P_e - D d_omega,   P_e = v_d I_d + v_q I_q

Network interface (both models; x_di, x_qi = x''_d, x''_q for GENROU, x'_d, x'_q for two-axis):
the machine is a Norton source E/(j x_N) with the fixed admittance 1/(j x_N) inside the cached network matrix,
x_N = 2/(1/x_di + 1/x_qi), plus a saliency correction current, exact for x_di != x_qi:
    I = (E - V)/(j x_N) + dI,   dI = -j kappa e^{j 2 delta} conj(E - V),   kappa = (1/x_di - 1/x_qi)/2,
with E = e^{j delta}(E_q - j E_d) the interface emf in the network frame. dI depends on V, so it is iterated with
the network solve V = Zr (E/(j x_N) + I_s(V) + dI(V)) (fixed point, converged to FP_TOL); with x_di = x_qi
(the default GENROU data) dI = 0 and, without storage current, no iteration is needed.
"""
from __future__ import annotations

import math

import numpy as np

from plant_server.model import njit, zr_apply
from plant_server.detailed.renewables import ibr_current
from plant_server.detailed.layout import (MODEL_GENROU, MODEL_TWOAXIS, code, A_ID, A_IQ, A_PE, A_VD, A_VQ, A_VT, DELTA, ED1, EQ1, P_D,
                     P_GD1, P_GD2, P_GQ1, P_GQ2, P_GQD, P_KAPPA, P_XD2, P_XQ2, P_M, P_MSA, P_MSB, P_SATD,
                     P_MODEL, P_TD10, P_TD20, P_TQ10, P_TQ20, P_XD, P_XD1, P_XDI, P_XL, P_XN, P_XQ, P_XQ1, P_XQI,
                     PSIKD, PSIKQ, IBR_NONE, P_IBR)

FP_TOL = 1e-13        # fixed-point tolerance on the terminal voltages (pu)
FP_MAXIT = 500


@njit()
def interface_emf(X, P, i):
    """(E_d, E_q) behind the interface reactances: sub-transient (GENROU) or transient (two-axis)."""
    if P[P_MODEL, i] == MODEL_GENROU:
        gd1 = P[P_GD1, i]
        gq1 = P[P_GQ1, i]
        return (gq1 * X[ED1, i] + (1.0 - gq1) * X[PSIKQ, i],
                gd1 * X[EQ1, i] + (1.0 - gd1) * X[PSIKD, i])
    return X[ED1, i], X[EQ1, i]


@njit()
def network_solve(X, P, Zre, Zim, Ps, inject, v_floor, Vre, Vim, Ere, Eim, Ire, Iim, aux):
    """Terminal voltages (Vre, Vim: initial guess in, solution out) and the machine quantities of ``aux``
    (P_e, |V|, I_d, I_q). Returns the number of fixed-point iterations (0: direct solve)."""
    n = X.shape[1]
    c2 = np.empty(n)
    s2 = np.empty(n)
    saliency = False
    for i in range(n):
        d = X[DELTA, i]
        cd = math.cos(d)
        sd = math.sin(d)
        Ed, Eq = interface_emf(X, P, i)
        Ere[i] = Eq * cd + Ed * sd                 # E = e^{j delta} (E_q - j E_d)
        Eim[i] = Eq * sd - Ed * cd
        c2[i] = cd * cd - sd * sd
        s2[i] = 2.0 * sd * cd
        if P[P_KAPPA, i] != 0.0:
            saliency = True
    active = False
    if inject:
        for i in range(n):
            if Ps[i] != 0.0:
                active = True
    ibr = False                                     # inverter-based units: current sources at their bus (ibr)
    for i in range(n):
        if P[P_IBR, i] != IBR_NONE:
            ibr = True
    iterate = active or saliency or ibr
    vf2 = v_floor * v_floor
    it = 0
    for it in range(FP_MAXIT):
        for i in range(n):
            xn = P[P_XN, i]
            ir = Eim[i] / xn                        # E/(j x_N)
            ii = -Ere[i] / xn
            if saliency:
                k = P[P_KAPPA, i]
                wr = Ere[i] - Vre[i]
                wi = Eim[i] - Vim[i]
                ir += k * (s2[i] * wr - c2[i] * wi)           # -j kappa e^{j2delta} conj(E - V)
                ii -= k * (c2[i] * wr + s2[i] * wi)
            if active:
                m2 = Vre[i] * Vre[i] + Vim[i] * Vim[i]
                if m2 < vf2:
                    m2 = vf2
                ir += Ps[i] * Vre[i] / m2                    # unity-power-factor storage current
                ii += Ps[i] * Vim[i] / m2
            if ibr and P[P_IBR, i] != IBR_NONE:
                cr, ci = ibr_current(X, P, i, Vre[i], Vim[i])
                ir += cr
                ii += ci
            Ire[i] = ir
            Iim[i] = ii
        err = zr_apply(Zre, Zim, Ire, Iim, Vre, Vim)
        if not iterate or err < FP_TOL:
            break
    for i in range(n):
        d = X[DELTA, i]
        cd = math.cos(d)
        sd = math.sin(d)
        vd = Vre[i] * sd - Vim[i] * cd
        vq = Vre[i] * cd + Vim[i] * sd
        Ed, Eq = interface_emf(X, P, i)
        Id = (Eq - vq) / P[P_XDI, i]
        Iq = (vd - Ed) / P[P_XQI, i]
        aux[A_ID, i] = Id
        aux[A_IQ, i] = Iq
        aux[A_VD, i] = vd
        aux[A_VQ, i] = vq
        aux[A_PE, i] = vd * Id + vq * Iq
        aux[A_VT, i] = math.sqrt(Vre[i] * Vre[i] + Vim[i] * Vim[i])
    return it


@njit()
def field_current(X, P, i, Id):
    """X_ad I_fd of machine i (the d-axis field current on the reciprocal base, as PSS/E and ANDES; E_fd in steady
    state): GENROU with its saturation, two-axis e'_q + (x_d - x'_d) I_d; 0 for a classical machine."""
    xd = P[P_XD, i]
    xd1 = P[P_XD1, i]
    eq1 = X[EQ1, i]
    if P[P_MODEL, i] == MODEL_GENROU:
        gd1 = P[P_GD1, i]
        gd2 = P[P_GD2, i]
        pkd = X[PSIKD, i]
        x = eq1 + (xd - xd1) * (gd1 * Id - gd2 * pkd + gd2 * eq1)
        se = saturation(X, P, i)
        if se != 0.0:
            x += se * (gd1 * eq1 + (1.0 - gd1) * pkd)
        return x
    if P[P_MODEL, i] == MODEL_TWOAXIS:
        return eq1 + (xd - xd1) * Id
    return 0.0


@njit()
def saturation(X, P, i):
    """S_e of a GENROU/GENSAL machine (module docstring); 0 without saturation."""
    b = P[P_MSB, i]
    if b == 0.0:
        return 0.0
    gd1 = P[P_GD1, i]
    gq1 = P[P_GQ1, i]
    psd = gd1 * X[EQ1, i] + (1.0 - gd1) * X[PSIKD, i]
    psq = gq1 * X[ED1, i] + (1.0 - gq1) * X[PSIKQ, i]
    psi = abs(psd) if P[P_SATD, i] != 0.0 else math.sqrt(psd * psd + psq * psq)
    a = P[P_MSA, i]
    return b * (psi - a) ** 2 / psi if psi > a else 0.0


@njit()
def machine_derivs(X, P, i, Id, Iq, Efd, Pm, Pe, Ps_swing, DX):
    """Rotor and flux derivatives of machine i (rows DELTA..PSIKQ of DX)."""
    dw = X[1, i]
    DX[DELTA, i] = dw
    DX[1, i] = (Pm - Pe - P[P_D, i] * dw + Ps_swing) / P[P_M, i]
    xd = P[P_XD, i]
    xq = P[P_XQ, i]
    xd1 = P[P_XD1, i]
    xq1 = P[P_XQ1, i]
    eq1 = X[EQ1, i]
    ed1 = X[ED1, i]
    if P[P_MODEL, i] == MODEL_GENROU:
        xl = P[P_XL, i]
        gq1 = P[P_GQ1, i]
        gq2 = P[P_GQ2, i]
        pkd = X[PSIKD, i]
        pkq = X[PSIKQ, i]
        xadifd = field_current(X, P, i, Id)
        xaqi1q = ed1 + (xq - xq1) * (gq2 * ed1 - gq2 * pkq - gq1 * Iq)
        se = saturation(X, P, i)
        if se != 0.0:                            # q-axis share of the saturation (module docstring)
            xaqi1q += se * P[P_GQD, i] * (gq1 * ed1 + (1.0 - gq1) * pkq)
        DX[EQ1, i] = (Efd - xadifd) / P[P_TD10, i]
        DX[ED1, i] = -xaqi1q / P[P_TQ10, i]
        DX[PSIKD, i] = (-pkd + eq1 - (xd1 - xl) * Id) / P[P_TD20, i]
        DX[PSIKQ, i] = (-pkq + ed1 + (xq1 - xl) * Iq) / P[P_TQ20, i]
    elif P[P_MODEL, i] == MODEL_TWOAXIS:
        DX[EQ1, i] = (Efd - eq1 - (xd - xd1) * Id) / P[P_TD10, i]
        DX[ED1, i] = (-ed1 + (xq - xq1) * Iq) / P[P_TQ10, i]
        DX[PSIKD, i] = 0.0
        DX[PSIKQ, i] = 0.0
    else:                                        # classical (GENCLS): |E'| constant behind x'_d
        DX[EQ1, i] = 0.0
        DX[ED1, i] = 0.0
        DX[PSIKD, i] = 0.0
        DX[PSIKQ, i] = 0.0


def equilibrium_states(P: np.ndarray, V: np.ndarray, I: np.ndarray):
    """Machine states at the operating point with terminal voltage V and current I (complex, network frame),
    every derivative zero. Returns (X_rows dict, E_fd, P_e). The rotor angle is the q axis: without saturation the
    angle of V + j x_q I (exact in steady state for any sub-transient data); with it, de'_d/dt = 0 reads
    v_d - x_q I_q + k psi''_q = 0, k = S_e gamma_qd, psi''_q = v_d - x''_q I_q, so the q axis is the angle of
    (1 + k) V + j (x_q + k x''_q) I, iterated on S_e(psi'') (as ANDES's GENROU delta0; k = 0 for GENSAL)."""
    xd, xq, xd1, xq1, xl, xd2, xq2 = P[P_XD], P[P_XQ], P[P_XD1], P[P_XQ1], P[P_XL], P[P_XD2], P[P_XQ2]
    genrou = P[P_MODEL] == MODEL_GENROU
    sat = genrou & (P[P_MSB] != 0.0)
    k = np.zeros(len(V))
    se = np.zeros(len(V))
    prev = np.inf
    for _ in range(100):
        delta = np.angle((1.0 + k) * V + 1j * (xq + k * xq2) * I)
        rot = np.exp(-1j * (delta - np.pi / 2))
        Vdq, Idq = V * rot, I * rot
        vd, vq, Id, Iq = Vdq.real, Vdq.imag, Idq.real, Idq.imag
        if not np.any(sat):
            break
        psd = vq + xd2 * Id                      # psi''_d, psi''_q in steady state (machine_derivs)
        psq = vd - xq2 * Iq
        psi = np.where(P[P_SATD] != 0.0, np.abs(psd), np.hypot(psd, psq))
        a, b = P[P_MSA], P[P_MSB]
        se = np.where(sat & (psi > a), b * (psi - a) ** 2 / np.where(psi > 0, psi, 1.0), 0.0)
        k_new = se * P[P_GQD]
        step = np.max(np.abs(k_new - k))
        if step < 1e-15 or (step < 1e-12 and step >= prev):    # converged, or stalled at round-off
            k = k_new
            break
        k = k_new
        prev = step
    ed1 = (xq - xq1) * Iq - k * (vd - xq2 * Iq)
    eq1 = vq + xd1 * Id
    pkd = np.where(genrou, eq1 - (xd1 - xl) * Id, 0.0)
    pkq = np.where(genrou, ed1 + (xq1 - xl) * Iq, 0.0)
    efd = eq1 + (xd - xd1) * Id
    if np.any(sat):
        efd = efd + se * (vq + xd2 * Id)
    return {DELTA: delta, EQ1: eq1, ED1: ed1, PSIKD: pkd, PSIKQ: pkq}, efd, vd * Id + vq * Iq


def fill_machine_params(P: np.ndarray, m: dict, model: str, D_pu: float, omega_s: float):
    """Machine rows of P from a data table ``m`` (columns of machines_detailed.csv, in generator order)."""
    xd, xq, xd1, xq1 = m["xd_pu"], m["xq_pu"], m["xdp_pu"], m["xqp_pu"]
    xd2, xq2, xl = m["xdpp_pu"], m["xqpp_pu"], m["xl_pu"]
    if np.any(m["Ra_pu"] != 0):
        raise ValueError("the detailed model assumes R_a = 0 (as the Athay/Pai data)")
    P[P_MODEL] = code("MODEL", model)
    P[P_XD], P[P_XQ], P[P_XD1], P[P_XQ1] = xd, xq, xd1, xq1
    P[P_XL] = xl
    P[P_TD10], P[P_TQ10] = m["Td0p_s"], m["Tq0p_s"]
    P[P_TD20], P[P_TQ20] = m["Td0pp_s"], m["Tq0pp_s"]
    P[P_XD2], P[P_XQ2] = xd2, xq2
    if model == "genrou":
        bad = ~((xl < xd2) & (xd2 < xd1) & (xl < xq2) & (xq2 < xq1) & (xd1 <= xd) & (xq1 <= xq))
        if np.any(bad):
            raise ValueError(f"GENROU data must satisfy x_l < x'' < x' <= x (machines {np.nonzero(bad)[0] + 1})")
        P[P_GD1] = (xd2 - xl) / (xd1 - xl)
        P[P_GQ1] = (xq2 - xl) / (xq1 - xl)
        P[P_GD2] = (xd1 - xd2) / (xd1 - xl) ** 2
        P[P_GQ2] = (xq1 - xq2) / (xq1 - xl) ** 2
        xdi, xqi = xd2, xq2
    else:
        xdi, xqi = xd1, xq1
    P[P_XDI], P[P_XQI] = xdi, xqi
    P[P_XN] = 2.0 / (1.0 / xdi + 1.0 / xqi)
    P[P_KAPPA] = 0.5 * (1.0 / xdi - 1.0 / xqi)
    P[P_M] = 2.0 * m["H_s"] / omega_s
    P[P_D] = D_pu / omega_s
