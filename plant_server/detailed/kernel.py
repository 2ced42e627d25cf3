"""The detailed model's right-hand side and its RK4 integrator (numba, same pattern as plant_server.model).

    dX/dt = f(X, P_s; Zr)     X: state rows of layout.py for every machine; Zr: the network state (topology)

Evaluation order of f: network solve (machines as Norton sources, saliency correction and storage current
iterated, machines.network_solve) -> stator currents and P_e -> stabiliser V_s (from d_omega) -> exciter E_fd and
its derivatives -> governor P_m -> rotor/flux derivatives -> inverter-based unit (its REPCA1's P_ext, Q_ext, then
REECA1 + REGCA1). The RK4 update skips the unit's and the plant controller's rows (the last ones) where no column has
them (nv_use).
"""
from __future__ import annotations

import numpy as np

from plant_server.model import OMEGA_S, njit
from plant_server.detailed.exciters import exciter_derivs, exciter_output, project_exciter
from plant_server.detailed.governor import governor_pm, project_governor
from plant_server.detailed.layout import A_EFD, A_ID, A_IQ, A_PE, A_PM, A_VS, DW, NA, P_PSSIN, P_PSSZ
from plant_server.detailed.machines import machine_derivs, network_solve
from plant_server.detailed.renewables import ibr_derivs, ibr_out, project_ibr      # ibr branch
from plant_server.detailed.plant_control import plant_control                         # REPCA1
from plant_server.detailed.layout import A_PI, A_QI, A_VT, IBR_NONE, P_IBR         # ibr branch
from plant_server.detailed.pss import pss_output_and_derivs
from plant_server.detailed.layout import PC_NONE, P_PC, STATE_NAMES, STATES

IBR_FROM = STATE_NAMES.index(STATES["ibr"][0])       # first row of the inverter-based unit's states
PC_FROM = STATE_NAMES.index(STATES["plant"][0])      # first row of its plant controller's
assert STATE_NAMES[IBR_FROM:] == STATES["ibr"] + STATES["plant"]     # the two families are the last rows


@njit()
def rhs(X, P, Zre, Zim, Ps, inject, v_floor, Vre, Vim, DX, aux, ws):
    """DX = f(X); aux: per-machine outputs (layout A_*); Vre/Vim: network voltages (guess in, solution out)."""
    n = X.shape[1]
    network_solve(X, P, Zre, Zim, Ps, inject, v_floor, Vre, Vim, ws[0], ws[1], ws[2], ws[3], aux)
    has_ibr = False
    for i in range(n):
        if P[P_IBR, i] != IBR_NONE:
            has_ibr = True
    for i in range(n):
        dw_pu = X[DW, i] / OMEGA_S
        u_pss = dw_pu if P[P_PSSIN, i] == 0.0 else aux[A_PE, i] * P[P_PSSZ, i]
        vs = pss_output_and_derivs(X, P, i, u_pss, DX)
        efd = exciter_output(X, P, i, aux)
        exciter_derivs(X, P, i, aux, vs, DX)
        pm = governor_pm(X, P, i, dw_pu, DX)
        ps_swing = 0.0 if inject else Ps[i]
        machine_derivs(X, P, i, aux[A_ID, i], aux[A_IQ, i], efd, pm, aux[A_PE, i], ps_swing, DX)
        aux[A_VS, i] = vs
        aux[A_EFD, i] = efd
        aux[A_PM, i] = pm
        if P[P_IBR, i] != IBR_NONE:
            pext, qext = plant_control(X, P, i, Vre, Vim, DX)       # its REPCA1 (plant_control.py), or 0, 0
            ibr_derivs(X, P, i, aux[A_VT, i], pext, qext, DX)    # inverter-based unit at the bus (renewables.py)
            v = aux[A_VT, i]
            ip, iq = ibr_out(X, P, i, v)
            aux[A_PI, i] = ip * v
            aux[A_QI, i] = iq * v
        else:
            if has_ibr:                          # else those rows are not integrated (integrate_segment's nv_use)
                plant_control(X, P, i, Vre, Vim, DX)
                ibr_derivs(X, P, i, aux[A_VT, i], 0.0, 0.0, DX)
            aux[A_PI, i] = 0.0
            aux[A_QI, i] = 0.0


@njit()
def integrate_segment(X, P, Zre, Zim, Ps, inject, v_floor, Vre, Vim, t0, h, nsteps,
                      out_t, out_x, out_aux, row):
    """Classical RK4, ``nsteps`` steps of ``h`` from t0, X in place. Records t, the delta/d_omega rows and the
    auxiliary outputs after every step from ``row`` (the aux of a recorded state come from the next step's
    first stage, or from a final network solve). Returns the next row."""
    nv, n = X.shape
    # the inverter-based unit's and its plant controller's rows (the last ones) only where some column has them:
    # without, their derivatives are 0 and the default run does not pay for them
    nv_use = IBR_FROM
    for i in range(n):
        if P[P_PC, i] != PC_NONE:
            nv_use = nv
            break
        if P[P_IBR, i] != IBR_NONE:
            nv_use = PC_FROM
    ws = np.empty((4, n))
    aux = np.empty((NA, n))
    k1 = np.empty((nv, n)); k2 = np.empty((nv, n)); k3 = np.empty((nv, n)); k4 = np.empty((nv, n))
    Xs = np.empty((nv, n))
    for s in range(nsteps):
        rhs(X, P, Zre, Zim, Ps, inject, v_floor, Vre, Vim, k1, aux, ws)
        if s > 0 and row - 1 < out_t.shape[0]:
            out_aux[row - 1] = aux
        for r in range(nv_use):
            for i in range(n):
                Xs[r, i] = X[r, i] + 0.5 * h * k1[r, i]
        rhs(Xs, P, Zre, Zim, Ps, inject, v_floor, Vre, Vim, k2, aux, ws)
        for r in range(nv_use):
            for i in range(n):
                Xs[r, i] = X[r, i] + 0.5 * h * k2[r, i]
        rhs(Xs, P, Zre, Zim, Ps, inject, v_floor, Vre, Vim, k3, aux, ws)
        for r in range(nv_use):
            for i in range(n):
                Xs[r, i] = X[r, i] + h * k3[r, i]
        rhs(Xs, P, Zre, Zim, Ps, inject, v_floor, Vre, Vim, k4, aux, ws)
        for r in range(nv_use):
            for i in range(n):
                X[r, i] += h / 6.0 * (k1[r, i] + 2.0 * k2[r, i] + 2.0 * k3[r, i] + k4[r, i])
        for i in range(n):
            project_exciter(X, P, i, aux)
            project_governor(X, P, i)
            project_ibr(X, P, i)
        if row < out_t.shape[0]:
            out_t[row] = t0 + (s + 1) * h
            out_x[row, 0] = X[0]
            out_x[row, 1] = X[1]
            row += 1
    if nsteps > 0 and row - 1 < out_t.shape[0]:
        rhs(X, P, Zre, Zim, Ps, inject, v_floor, Vre, Vim, k1, aux, ws)
        out_aux[row - 1] = aux
    return row


def evaluate(X, P, Zr, Ps, inject, v_floor, V0):
    """(DX, aux, V) at state X (python convenience wrapper; V0: complex initial guess)."""
    n = X.shape[1]
    Vre = np.ascontiguousarray(np.real(V0), float).copy()
    Vim = np.ascontiguousarray(np.imag(V0), float).copy()
    DX = np.zeros_like(X)
    aux = np.zeros((NA, n))
    ws = np.empty((4, n))
    rhs(np.ascontiguousarray(X), P, np.ascontiguousarray(Zr.real), np.ascontiguousarray(Zr.imag),
        np.ascontiguousarray(Ps, float), inject, v_floor, Vre, Vim, DX, aux, ws)
    return DX, aux, Vre + 1j * Vim
