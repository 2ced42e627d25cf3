"""Inverter-based units of the detailed model: the WECC generic renewable models REGCA1 (converter) with REECA1
(electrical control), as PSS/E defines them and in the form of ANDES 2.0 (andes/models/renewable/regca1.py,
reeca1.py; names as there). One unit may sit at each generator column's terminal bus (the displacement transform
``[model] ibr_share``, or a dyr REGCA1 record replacing a machine: plant_server/detailed/plant.py); it is a
current source in the frame of its bus voltage V = v e^{j theta} (no PLL, as ANDES's REGCA1):

    I = (I_p,out - j I_q,out) e^{j theta},   P = I_p,out v,   Q = I_q,out v        (ANDES REGCA1 Pe, Qe)

REGCA1 (converter, its current limits), states IB_IP (S0), IB_IQ (S1), IB_VL (S2):
    T_g dI_p/dt = I_pcmd - I_p, rate <= Rrpwr, I_p <= LVPL(V_L) (anti-windup)          S0
    T_g dI_q/dt = I_qcmd - I_q, rate <= Iqrmax if Q_0 > 0, >= Iqrmin if Q_0 < 0         S1 (ANDES: K = -1 on
                                                                                        its -I_qcmd convention)
    (rates on dI/dt in pu/s, as PSS/E; ANDES 2.0's LagAntiWindupRate limits T_g dI/dt instead, a limit T_g times
    looser: validation/andes_ibr.py gives ANDES rate x T_g so both run the same model)
    T_fltr dV_L/dt = v - V_L                                                             S2
    LVPL(V_L) = 0 below Zerox, (V_L - Zerox) Lvpl1/(Brkpt - Zerox) up to Brkpt, unlimited above (Lvplsw = 1)
    LVG(v)    = 0 below Lvpnt0, (v - Lvpnt0)/(Lvpnt1 - Lvpnt0) up to Lvpnt1, 1 above
    I_p,out = I_p LVG(v),   I_q,out = max(I_q - max(Khv (v - Volim), 0), Iolim)
REECA1 (electrical control), the flags PFFLAG = VFLAG = QFLAG = PFLAG = PQFLAG = 0 (constant Q, constant P
reference, Q priority; other flags are refused), states IB_VF (s0), IB_IQF (s4):
    T_rv dV_F/dt = v - V_F                                                               s0
    dip = v < Vdip or v > Vup       (REECA1 Volt_dip; freezes s4 and P_ord)
    T_iq dI_QF/dt = Q_ref/v_p - I_QF  (0 during a dip),  v_p = max(v, 0.01)              s4
    Q_ref = clip(Q_0 + Q_ext, QMin, QMax)   (PFFLAG = 0; Q_ext from the plant controller REPCA1, else 0)
    I_qinj = Kqv db(V_ref0 - V_F) during a dip, else 0  (db: deadband [dbd1, dbd2]; Thld = 0; ANDES 2.0 applies
             no Iqh1/Iql1 limit to it, nor does this)
    I_qmax = min(VDL1(V_F), Imax) (VDL1: the piecewise-linear Vq-Iq table),
    I_pmax = sqrt(max(Imax^2 - I_qcmd^2, 0))
    I_qcmd = clip(I_QF + I_qinj, -I_qmax, I_qmax),   I_pcmd = clip(P_ord/v_p, 0, I_pmax)
    P_ref = P_0 + P_ext   (PFLAG = 0; P_ext from REPCA1, else 0)
    T_pfilt dP_filt/dt = P_ref - P_filt, rate in [dPmin, dPmax]   (ANDES's pfilt, its config tpfilt = 0.02 s;
            PSS/E's REECA1 has no such lag: T_pfilt = 0 (dess's default) is P_filt = P_ref, the rate limit then acting
            on P_ord)                                                                    pfilt
    T_pord dP_ord/dt = P_filt - P_ord, held in [PMIN, PMAX] (anti-windup), 0 during a dip         s5
    Without a plant controller P_ref = P_0 and both start at rest (P_ord = clip(P_0, PMIN, PMAX)).
Powers and currents on the 100 MVA system base: a record's Sn-base values times Sn/S_b, as ANDES, and (as PSS/E,
where ANDES 2.0 leaves them unscaled) the LVPL gain Lvpl1 and the ramp Rrpwr too: the same where Sn = S_b.
"""
from __future__ import annotations

import math

import numpy as np

from plant_server.model import njit
from plant_server.detailed.layout import (IBR_NONE, IB_IP, IB_IQ, IB_IQF, IB_VF, IB_VL, P_IBR, P_IB_BRKPT,
                                         P_IB_DBD1, P_IB_DBD2, P_IB_IMAX, P_IB_IOLIM, P_IB_IQ1, P_IB_IQ2, P_IB_IQ3,
                                         P_IB_IQ4, P_IB_IQRMAX, P_IB_IQRMIN, P_IB_KHV, P_IB_KLVPL, P_IB_KQV,
                                         P_IB_LVPLSW, P_IB_LVPNT0, P_IB_LVPNT1, P_IB_P0, P_IB_PMAX, P_IB_PMIN, P_IB_Q0,
                                         IB_PFLT, IB_PORD, P_IB_TPFILT, P_IB_TPORD, P_IB_DPMAX, P_IB_DPMIN,
                                         P_IB_QMAX, P_IB_QMIN,
                                         P_IB_RRPWR, P_IB_TFLTR, P_IB_TG, P_IB_TIQ, P_IB_TRV, P_IB_VDIP, P_IB_VOLIM,
                                         P_IB_VQ1, P_IB_VQ2, P_IB_VQ3, P_IB_VQ4, P_IB_VREF0, P_IB_VUP, P_IB_ZDL,
                                         P_IB_ZEROX, code)

# Default REGCA1 + REECA1 data of an inverter-based unit made by ``[model] ibr_share``: ANDES 2.0's defaults of
# REGCA1Data and REECA1Data (andes/models/renewable/regca1.py, reeca1.py; WECC's generic-model defaults), per unit
# on the unit's own rating; Vref0 = 0 is PSS/E's "the initial bus voltage"; Imax = 1.1 pu (REECA1's default 999
# would be no current limit at all; 1.1 pu of the unit's rating is dess's choice) and Lvplsw = 0 (LVPL off: with
# ANDES's Brkpt = 1.0 pu it would cap I_p below its pre-fault value at every bus below 1.0 pu, e.g. bus 31 of
# IEEE 39 at 0.982 pu, so the default unit could not start at its dispatch).
REGCA1 = {"Tg": 0.1, "Rrpwr": 10.0, "Brkpt": 1.0, "Zerox": 0.5, "Lvplsw": 0.0, "Lvpl1": 1.0, "Volim": 1.2,
          "Lvpnt1": 0.8, "Lvpnt0": 0.4, "Iolim": -1.5, "Tfltr": 0.1, "Khv": 0.7, "Iqrmax": 1.0, "Iqrmin": -1.0,
          "Accel": 0.0}
REECA1 = {"PFFLAG": 0, "VFLAG": 0, "QFLAG": 0, "PFLAG": 0, "PQFLAG": 0, "Vdip": 0.8, "Vup": 1.2, "Trv": 0.02,
          "dbd1": -0.02, "dbd2": 0.02, "Kqv": 1.0, "Iqh1": 999.0, "Iql1": -999.0, "Vref0": 0.0, "Iqfrz": 0.0,
          "Thld": 0.0, "Thld2": 0.0, "Tp": 0.02, "QMax": 999.0, "QMin": -999.0, "VMAX": 999.0, "VMIN": -999.0,
          "Kqp": 1.0, "Kqi": 0.1, "Kvp": 1.0, "Kvi": 0.1, "Vref1": 1.0, "Tiq": 0.02, "dPmax": 999.0,
          "dPmin": -999.0, "PMAX": 999.0, "PMIN": 0.0, "Imax": 1.1, "Tpord": 0.02,
          "Vq1": 0.2, "Iq1": 2.0, "Vq2": 0.4, "Iq2": 4.0, "Vq3": 0.8, "Iq3": 8.0, "Vq4": 1.0, "Iq4": 10.0,
          "Vp1": 0.2, "Ip1": 2.0, "Vp2": 0.4, "Ip2": 4.0, "Vp3": 0.8, "Ip3": 8.0, "Vp4": 1.0, "Ip4": 12.0}
FLAGS = ("PFFLAG", "VFLAG", "QFLAG", "PFLAG", "PQFLAG")
V_MIN_DIR = 1e-9           # below this |V| the current's direction is taken as angle 0 (a solidly faulted bus)


class IbrDataError(ValueError):
    """A REGCA1/REECA1 parameter set dess cannot run (message names the parameter)."""


def check_data(gc: dict, ec: dict) -> None:
    """Refuse values the equations divide by or limits that are inverted (IbrDataError, one line)."""
    for name, d in (("Tg", gc), ("Tfltr", gc), ("Trv", ec), ("Tiq", ec), ("Tpord", ec)):
        if not d[name] > 0:
            raise IbrDataError(f"{name} = {d[name]:g}: the model divides by it (must be positive)")
    for lo, hi, d in (("Zerox", "Brkpt", gc), ("Lvpnt0", "Lvpnt1", gc), ("PMIN", "PMAX", ec),
                      ("dbd1", "dbd2", ec), ("Vdip", "Vup", ec), ("Iqrmin", "Iqrmax", gc), ("QMin", "QMax", ec),
                      ("dPmin", "dPmax", ec)):
        if not d[lo] < d[hi]:
            raise IbrDataError(f"{lo} = {d[lo]:g} is not below {hi} = {d[hi]:g} (limits inverted)")
    if not ec["Imax"] > 0:
        raise IbrDataError(f"Imax = {ec['Imax']:g}: must be positive")
    for f in FLAGS:
        if ec[f] != 0:
            raise IbrDataError(f"{f} = {ec[f]:g}: dess runs REECA1 with PFFLAG = VFLAG = QFLAG = PFLAG = PQFLAG = 0 "
                               f"only (constant Q, Q priority)")


def fill_ibr_params(P: np.ndarray, k: int, gc: dict, ec: dict, sn_over_sb: float) -> None:
    """Column k's IBR rows from REGCA1 data ``gc`` and REECA1 data ``ec`` (PSS/E names, the unit's Sn base);
    P_0, Q_0 are set by init_ibr from the power flow."""
    check_data(gc, ec)
    z = sn_over_sb                       # Sn-base current or power -> system base
    P[P_IBR, k] = code("IBR", "regca1")
    P[P_IB_TG, k], P[P_IB_RRPWR, k] = gc["Tg"], gc["Rrpwr"] * z
    P[P_IB_BRKPT, k], P[P_IB_ZEROX, k], P[P_IB_LVPLSW, k] = gc["Brkpt"], gc["Zerox"], gc["Lvplsw"]
    P[P_IB_KLVPL, k] = gc["Lvplsw"] * gc["Lvpl1"] * z / (gc["Brkpt"] - gc["Zerox"])
    P[P_IB_VOLIM, k], P[P_IB_LVPNT1, k], P[P_IB_LVPNT0, k] = gc["Volim"], gc["Lvpnt1"], gc["Lvpnt0"]
    P[P_IB_IOLIM, k] = gc["Iolim"] * z
    P[P_IB_TFLTR, k], P[P_IB_KHV, k] = gc["Tfltr"], gc["Khv"]
    P[P_IB_IQRMAX, k], P[P_IB_IQRMIN, k] = gc["Iqrmax"] * z, gc["Iqrmin"] * z
    P[P_IB_VDIP, k], P[P_IB_VUP, k], P[P_IB_TRV, k] = ec["Vdip"], ec["Vup"], ec["Trv"]
    P[P_IB_DBD1, k], P[P_IB_DBD2, k], P[P_IB_KQV, k] = ec["dbd1"], ec["dbd2"], ec["Kqv"]
    P[P_IB_VREF0, k], P[P_IB_TIQ, k] = ec["Vref0"], ec["Tiq"]
    P[P_IB_IMAX, k] = ec["Imax"] * z
    vq = [ec[f"Vq{j}"] for j in range(1, 5)]
    iq = [ec[f"Iq{j}"] for j in range(1, 5)]
    P[P_IB_ZDL, k] = float(all(a <= b for a, b in zip(vq, vq[1:])) and all(a <= b for a, b in zip(iq, iq[1:])))
    for row, v in zip((P_IB_VQ1, P_IB_VQ2, P_IB_VQ3, P_IB_VQ4), vq):
        P[row, k] = v
    for row, v in zip((P_IB_IQ1, P_IB_IQ2, P_IB_IQ3, P_IB_IQ4), iq):
        P[row, k] = v * z
    P[P_IB_PMIN, k], P[P_IB_PMAX, k] = ec["PMIN"] * z, ec["PMAX"] * z
    P[P_IB_QMIN, k], P[P_IB_QMAX, k] = ec["QMin"] * z, ec["QMax"] * z
    P[P_IB_DPMIN, k], P[P_IB_DPMAX, k] = ec["dPmin"] * z, ec["dPmax"] * z
    P[P_IB_TPORD, k], P[P_IB_TPFILT, k] = ec["Tpord"], 0.0       # T_pfilt: PSS/E has none (module docstring)


def init_ibr(X: np.ndarray, P: np.ndarray, S_ibr: np.ndarray, v0: np.ndarray) -> list[str]:
    """States of every unit at its power-flow injection S_ibr (complex, system base) and bus voltage v0; returns
    warnings. Requires LVG(v0) = 1 (v0 >= Lvpnt1) and v0 < Volim, else refused (IbrDataError)."""
    on = P[P_IBR] != IBR_NONE
    for k in np.nonzero(on)[0]:
        pmin, pmax = P[P_IB_PMIN, k], P[P_IB_PMAX, k]
        p0, q0, v = float(S_ibr[k].real), float(S_ibr[k].imag), float(v0[k])
        if not P[P_IB_LVPNT1, k] <= v < P[P_IB_VOLIM, k]:
            raise IbrDataError(f"unit at generator column {k + 1}: initial voltage {v:.4f} pu outside "
                               f"[Lvpnt1, Volim) = [{P[P_IB_LVPNT1, k]:g}, {P[P_IB_VOLIM, k]:g})")
        if p0 / v > _lvpl(P, k, v):
            raise IbrDataError(f"unit at generator column {k + 1}: initial active current {p0 / v:.4f} pu is above "
                               f"its LVPL limit at {v:.4f} pu")
        if not P[P_IB_QMIN, k] <= q0 <= P[P_IB_QMAX, k]:
            raise IbrDataError(f"unit at generator column {k + 1}: initial Q {q0:.4f} pu outside REECA1's "
                               f"[QMin, QMax] = [{P[P_IB_QMIN, k]:g}, {P[P_IB_QMAX, k]:g}]")
        P[P_IB_P0, k], P[P_IB_Q0, k] = p0, q0
        X[IB_PFLT, k] = p0
        X[IB_PORD, k] = min(max(p0, pmin), pmax)
        if P[P_IB_VREF0, k] == 0.0:
            P[P_IB_VREF0, k] = v                   # PSS/E: Vref0 = 0 is the initial bus voltage
        X[IB_VF, k] = X[IB_VL, k] = v
        X[IB_IQF, k] = q0 / v
        X[IB_IP, k] = p0 / v
        X[IB_IQ, k] = q0 / v
    return []


@njit()
def _lvg(P, i, v):
    lo = P[P_IB_LVPNT0, i]
    hi = P[P_IB_LVPNT1, i]
    if v <= lo:
        return 0.0
    if v >= hi:
        return 1.0
    return (v - lo) / (hi - lo)


@njit()
def _lvpl(P, i, vl):
    if P[P_IB_LVPLSW, i] == 0.0:
        return 1e30
    if vl < P[P_IB_ZEROX, i]:
        return 0.0
    if vl < P[P_IB_BRKPT, i]:
        return (vl - P[P_IB_ZEROX, i]) * P[P_IB_KLVPL, i]
    return 1e30


@njit()
def ibr_out(X, P, i, v):
    """(I_p,out, I_q,out) of unit i at bus voltage magnitude v (REGCA1 output stage)."""
    ip = X[IB_IP, i] * _lvg(P, i, v)
    hv = P[P_IB_KHV, i] * (v - P[P_IB_VOLIM, i])
    iq = X[IB_IQ, i] - (hv if hv > 0.0 else 0.0)
    lo = P[P_IB_IOLIM, i]
    return ip, (iq if iq > lo else lo)


@njit()
def ibr_current(X, P, i, vr, vi):
    """Network-frame current (re, im) the unit injects at bus voltage vr + j vi."""
    v = math.sqrt(vr * vr + vi * vi)
    ip, iq = ibr_out(X, P, i, v)
    if v < V_MIN_DIR:
        return ip, -iq
    cr = vr / v
    ci = vi / v
    return ip * cr + iq * ci, ip * ci - iq * cr            # (I_p - j I_q) e^{j theta}


@njit()
def _vdl1(P, i, vf):
    """REECA1 VDL1: the Vq-Iq piecewise-linear table (flat outside its first and last point)."""
    v1, v2, v3, v4 = P[P_IB_VQ1, i], P[P_IB_VQ2, i], P[P_IB_VQ3, i], P[P_IB_VQ4, i]
    i1, i2, i3, i4 = P[P_IB_IQ1, i], P[P_IB_IQ2, i], P[P_IB_IQ3, i], P[P_IB_IQ4, i]
    if vf <= v1:
        return i1
    if vf <= v2:
        return i1 + (vf - v1) * (i2 - i1) / (v2 - v1)
    if vf <= v3:
        return i2 + (vf - v2) * (i3 - i2) / (v3 - v2)
    if vf <= v4:
        return i3 + (vf - v3) * (i4 - i3) / (v4 - v3)
    return i4


@njit()
def ibr_derivs(X, P, i, v, pext, qext, DX):
    """REECA1 + REGCA1 state derivatives of unit i at bus voltage magnitude v with the plant controller's P_ext,
    Q_ext (0, 0 without one; module docstring); zero rows for a column without a unit."""
    if P[P_IBR, i] == IBR_NONE:
        DX[IB_VF, i] = 0.0
        DX[IB_IQF, i] = 0.0
        DX[IB_IP, i] = 0.0
        DX[IB_IQ, i] = 0.0
        DX[IB_VL, i] = 0.0
        DX[IB_PFLT, i] = 0.0
        DX[IB_PORD, i] = 0.0
        return
    dip = v < P[P_IB_VDIP, i] or v > P[P_IB_VUP, i]
    vp = v if v > 0.01 else 0.01
    vf = X[IB_VF, i]
    DX[IB_VF, i] = (v - vf) / P[P_IB_TRV, i]
    q0 = P[P_IB_Q0, i]
    qref = q0 + qext
    qref = P[P_IB_QMIN, i] if qref < P[P_IB_QMIN, i] else (P[P_IB_QMAX, i] if qref > P[P_IB_QMAX, i] else qref)
    DX[IB_IQF, i] = 0.0 if dip else (qref / vp - X[IB_IQF, i]) / P[P_IB_TIQ, i]
    _p_path(X, P, i, P[P_IB_P0, i] + pext, dip, DX)
    iqinj = 0.0
    if dip:
        e = P[P_IB_VREF0, i] - vf
        if e > P[P_IB_DBD2, i]:
            iqinj = P[P_IB_KQV, i] * (e - P[P_IB_DBD2, i])
        elif e < P[P_IB_DBD1, i]:
            iqinj = P[P_IB_KQV, i] * (e - P[P_IB_DBD1, i])
    imax = P[P_IB_IMAX, i]
    if P[P_IB_ZDL, i] != 0.0:
        iqmax = _vdl1(P, i, vf)
        if iqmax > imax:
            iqmax = imax
    else:
        iqmax = 1e8
    iqc = X[IB_IQF, i] + iqinj
    iqc = -iqmax if iqc < -iqmax else (iqmax if iqc > iqmax else iqc)
    r = imax * imax - iqc * iqc
    ipmax = math.sqrt(r) if r > 0.0 else 0.0
    ipc = X[IB_PORD, i] / vp
    ipc = 0.0 if ipc < 0.0 else (ipmax if ipc > ipmax else ipc)
    # REGCA1 S0: rate limit up, anti-windup upper limit LVPL(V_L)
    ip = X[IB_IP, i]
    f = (ipc - ip) / P[P_IB_TG, i]
    if f > P[P_IB_RRPWR, i]:
        f = P[P_IB_RRPWR, i]
    if ip >= _lvpl(P, i, X[IB_VL, i]) and f > 0.0:
        f = 0.0
    DX[IB_IP, i] = f
    # REGCA1 S1: rate limits by the sign of Q_0
    g = (iqc - X[IB_IQ, i]) / P[P_IB_TG, i]
    if q0 > 0.0 and g > P[P_IB_IQRMAX, i]:
        g = P[P_IB_IQRMAX, i]
    if q0 < 0.0 and g < P[P_IB_IQRMIN, i]:
        g = P[P_IB_IQRMIN, i]
    DX[IB_IQ, i] = g
    DX[IB_VL, i] = (v - X[IB_VL, i]) / P[P_IB_TFLTR, i]


@njit()
def _rate(P, i, f):
    """f held in REECA1's ramp limits [dPmin, dPmax] (pu/s)."""
    if f > P[P_IB_DPMAX, i]:
        return P[P_IB_DPMAX, i]
    if f < P[P_IB_DPMIN, i]:
        return P[P_IB_DPMIN, i]
    return f


@njit()
def _p_path(X, P, i, pref, dip, DX):
    """REECA1's active-power path pfilt -> s5 (P_ord) for the reference P_ref (module docstring)."""
    tpf = P[P_IB_TPFILT, i]
    if tpf > 0.0:                                    # ANDES's pfilt: a lag with its rate limits
        DX[IB_PFLT, i] = _rate(P, i, (pref - X[IB_PFLT, i]) / tpf)
        psel = X[IB_PFLT, i]
    else:                                            # PSS/E: no lag, the rate limit on P_ord
        DX[IB_PFLT, i] = 0.0
        psel = pref
    po = X[IB_PORD, i]
    f = 0.0 if dip else (psel - po) / P[P_IB_TPORD, i]
    if tpf <= 0.0:
        f = _rate(P, i, f)
    if (po >= P[P_IB_PMAX, i] and f > 0.0) or (po <= P[P_IB_PMIN, i] and f < 0.0):
        f = 0.0                                      # anti-windup at PMAX, PMIN
    DX[IB_PORD, i] = f


@njit()
def project_ibr(X, P, i):
    """REGCA1 S0's anti-windup: I_p held at or below LVPL(V_L) after an integration step; REECA1's P_ord held in
    [PMIN, PMAX]."""
    if P[P_IBR, i] != IBR_NONE:
        lim = _lvpl(P, i, X[IB_VL, i])
        if X[IB_IP, i] > lim:
            X[IB_IP, i] = lim
        if X[IB_PORD, i] > P[P_IB_PMAX, i]:
            X[IB_PORD, i] = P[P_IB_PMAX, i]
        elif X[IB_PORD, i] < P[P_IB_PMIN, i]:
            X[IB_PORD, i] = P[P_IB_PMIN, i]


def fill_from_records(P: np.ndarray, k: int, rec: dict, sn_over_sb: float, where: str) -> None:
    """Column k as an inverter-based unit alone (a dyr REGCA1 + REECA1 in place of a machine): the machine rows
    open (no current into the network, rotor frozen: as a tripped machine) and the IBR rows from the records. Bad
    values: UsageError naming the record and its line (``where``: the dyr file's name)."""
    from dess.config.errors import UsageError
    from plant_server.detailed import layout as L
    gc, ec = rec["converter"], rec.get("electrical")
    if ec is None:
        raise UsageError(f"{where}:{gc['line']}: REGCA1 without a REECA1 record (dess runs the pair)")
    # x_N = 1e12 pu, not inf: the network matrix takes 1/(j x_N) (1j * inf is nan in numpy); 1e-12 pu is nothing
    for r, v in ((L.P_MODEL, L.MODEL_GENCLS), (L.P_XN, 1e12), (L.P_XDI, np.inf), (L.P_XQI, np.inf),
                 (L.P_KAPPA, 0.0), (L.P_M, np.inf), (L.P_D, 0.0), (L.P_XD, 1.0), (L.P_XQ, 1.0), (L.P_XD1, 1.0),
                 (L.P_XQ1, 1.0), (L.P_TD10, 1.0), (L.P_TQ10, 1.0), (L.P_EXC, L.EXC_NONE), (L.P_PSS, L.PSS_NONE),
                 (L.P_GOV, L.GOV_NONE)):
        P[r, k] = v
    try:
        check_data(gc, ec)
    except IbrDataError as e:
        rec_of = "REGCA1" if str(e).split(" ")[0] in REGCA1 else "REECA1"
        line = gc["line"] if rec_of == "REGCA1" else ec["line"]
        raise UsageError(f"{where}:{line}: {rec_of} record of the generator at bus {rec.get('_bus', '?')}: {e}") \
            from None
    fill_ibr_params(P, k, gc, ec, sn_over_sb)
