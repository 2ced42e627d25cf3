"""The plant controller of an inverter-based unit: the WECC generic model REPCA1, as PSS/E defines it and in the form
of ANDES 2.0 (andes/models/renewable/repca1.py, its blocks in andes/core/block.py; names as there). A dyr REPCA1
record attaches to the REGCA1 + REECA1 unit of the same generator record (dyr.py); its outputs are REECA1's
Q_ext and P_ext (renewables.py: Q_ref = Q_0 + Q_ext, P_ref = P_0 + P_ext).

Measured (the network is reduced to the generator buses, so every measured bus must carry a generator):
    V = the voltage of the regulated bus (BUSR, 0: the unit's own bus), v = |V|, theta = its angle
    (ANDES finds the branch only in the raw's orientation, BUS1 its from bus, and else runs without it; dess takes
    either orientation, V_1 at the record's BUS1)
    I_line = I_sign (V_1 - V_2)/(r + j x)          the branch BUS1-BUS2 (series r, x on the system base;
    S_line = I_sign V_1 conj((V_1 - V_2)/(r + j x))   I_sign = +1 with the unit at BUS1, -1 at BUS2; BUS1 = BUS2 = 0:
                                                      no branch, S_line = 0), as ANDES (V_1 at BUS1 in both cases:
                                                      with the unit at BUS2 this is minus the flow at the BUS1 end)
    V_comp = |V - (R_c + j X_c) I_line|
Reactive path (RefFlag 1: voltage, 0: the branch's Q):
    V_sel = V_comp (VCFlag 1) or Kc Q_line + v (VCFlag 0)
    T_fltr ds0/dt = V_sel - s0 (RefFlag 1) or Q_line - s0 (RefFlag 0; ANDES's s1)          s0 / s1
    e = V_ref0 - s0 (RefFlag 1) or Q_line0 - s0 (RefFlag 0);  e_db = db(e; dbd1, dbd2) held in [emin, emax]
    s2: PI with tracking anti-windup (ANDES PITrackAW, k_s = kqs = 2): y_s = Kp e_db + x_i, y = clip(y_s, Qmin, Qmax),
        dx_i/dt = Ki (e_db - k_s (y_s - y)), and dx_i/dt = 0 while v < Vfrz (PSS/E: the integrator frozen; ANDES 2.0
        instead holds the PI's input at its last value, VarHold: the two differ only below Vfrz)      s2
    s3: lead-lag (1 + s Tft)/(1 + s Tfv): Tfv dx/dt = y - x, Q_ext = Tft/Tfv (y - x) + x          s3
Active path (Fflag 1: P_ext = s6; 0: P_ext = 0, the states still run):
    T_p ds4/dt = P_line - s4                                                                     s4
    f: the regulated bus's frequency, ANDES BusFreq: T_f dL/dt = (theta - theta_0) - L, T_w dx_w/dt = L - x_w,
       f = 1 + (L - x_w)/(T_w 2 pi f_n)  (T_f = 0.02 s, T_w = 0.1 s: ANDES's defaults; PSS/E's own estimator is not
       documented here; theta - theta_0 - L taken modulo 2 pi so that L follows theta across +-pi)
    f_err = db(1 - f; fdbd1, fdbd2);  droop = Ddn f_err if f_err < 0 else Dup f_err
    P_err = droop + P_line0 - s4 (ANDES's PLflag is always 1 from a dyr), held in [femin, femax]
    s5: PI with tracking anti-windup (k_s = ksg = 2) in [Pmin, Pmax]                             s5
    T_g ds6/dt = s5_y - s6,  P_ext = s6                                                          s6
db(u; lo, hi) = u - hi above hi, u - lo below lo, 0 between (ANDES DeadBand1, no step).
At the power-flow equilibrium V_ref0 = V_sel, Q_line0, P_line0 and theta_0 are the initial values, every PI and
lag at 0: Q_ext = P_ext = 0 and nothing moves (the limits must hold 0 inside: checked).
Bases: the record's powers on MBASE (PSS/E): Qmax, Qmin, Pmax, Pmin, femax, femin, Ddn, Dup x M_B/S_b, Kc x S_b/M_B,
and with RefFlag 0 dbd1, dbd2, emax, emin x M_B/S_b too (the same where M_B = S_b, as in the ANDES check).
"""
from __future__ import annotations

import math

import numpy as np

from plant_server.model import njit
from plant_server.detailed.layout import (PC_FL, PC_FW, PC_S0, PC_S2, PC_S3, PC_S4, PC_S5, PC_S6, PC_NONE, P_PC,
                                         P_PC_A0, P_PC_C1, P_PC_C2, P_PC_CB, P_PC_DBD1, P_PC_DBD2, P_PC_DDN,
                                         P_PC_DUP, P_PC_EMAX, P_PC_EMIN, P_PC_FDBD1, P_PC_FDBD2, P_PC_FEMAX,
                                         P_PC_FEMIN, P_PC_FF, P_PC_ISIGN, P_PC_KC, P_PC_KI, P_PC_KIG, P_PC_KP,
                                         P_PC_KPG, P_PC_KQS, P_PC_KSG, P_PC_PMAX, P_PC_PMIN, P_PC_PREF0, P_PC_QMAX,
                                         P_PC_QMIN, P_PC_QREF0, P_PC_R, P_PC_RC, P_PC_REFF, P_PC_TFB, P_PC_TFLTR,
                                         P_PC_TFT, P_PC_TFV, P_PC_TG, P_PC_TP, P_PC_TWB, P_PC_VCF, P_PC_VFRZ,
                                         P_PC_VREF0, P_PC_X, P_PC_XC, code)

FN_HZ = 60.0                 # nominal frequency of the bus-frequency measurement (the cases here are 60 Hz)
BUSFREQ = {"Tf": 0.02, "Tw": 0.1}          # ANDES 2.0 BusFreq defaults (s)
TRACKING = {"kqs": 2.0, "ksg": 2.0}        # ANDES 2.0 REPCA1 config: PI tracking anti-windup gains
# The record's parameters (PSS/E names and order, plant_server/cases/psse_dyr.py), each once: unit (pu on MBASE
# unless said) and the rule check_data applies ("flag": 0 or 1, "T": a time constant the model divides by,
# "nonneg": not negative, "": none; and the limit pairs below)
PARAMS = {
    "BUSR": ("bus number, 0: the unit's bus", "nonneg"), "BUS1": ("bus number, 0: no branch", "nonneg"),
    "BUS2": ("bus number, 0: no branch", "nonneg"), "CKTID": ("the branch's circuit", ""),
    "VCFlag": ("1: line-drop compensation, 0: Q droop Kc", "flag"), "RefFlag": ("1: V control, 0: Q control", "flag"),
    "Fflag": ("1: frequency control, 0: P_ext = 0", "flag"),
    "Tfltr": ("s, V or Q filter", "T"), "Kp": ("pu/pu, V/Q PI", "nonneg"), "Ki": ("pu/pu/s, V/Q PI", "nonneg"),
    "Tft": ("s, lead", "nonneg"), "Tfv": ("s, lag", "T"), "Vfrz": ("pu V, PI frozen below", ""),
    "Rc": ("pu, compensation R", ""), "Xc": ("pu, compensation X", ""), "Kc": ("pu V / pu Q, droop", ""),
    "emax": ("pu, error upper limit", ""), "emin": ("pu, error lower limit", ""),
    "dbd1": ("pu, error deadband low (<= 0)", ""), "dbd2": ("pu, error deadband high (>= 0)", ""),
    "Qmax": ("pu, Q_ext upper limit", ""), "Qmin": ("pu, Q_ext lower limit", ""),
    "Kpg": ("pu/pu, P PI", "nonneg"), "Kig": ("pu/pu/s, P PI", "nonneg"), "Tp": ("s, P_line filter", "T"),
    "fdbd1": ("pu f, deadband low", ""), "fdbd2": ("pu f, deadband high", ""),
    "femax": ("pu, P error upper limit", ""), "femin": ("pu, P error lower limit", ""),
    "Pmax": ("pu, P PI upper limit", ""), "Pmin": ("pu, P PI lower limit", ""), "Tg": ("s, P_ext lag", "T"),
    "Ddn": ("pu P / pu f, over-frequency droop", "nonneg"), "Dup": ("pu P / pu f, under-frequency droop", "nonneg"),
}
ORDERED = (("emin", "emax"), ("dbd1", "dbd2"), ("Qmin", "Qmax"), ("fdbd1", "fdbd2"), ("femin", "femax"),
           ("Pmin", "Pmax"))
HOLD_ZERO = ("emin", "Qmin", "femin", "Pmin")     # limit pairs that must hold the resting output 0


class PlantControlError(ValueError):
    """A REPCA1 record dess cannot run (the message names the parameter)."""


def check_data(r: dict) -> None:
    """Refuse flags other than 0/1, zero time constants where divided, negative gains, inverted limits and limits
    that do not hold the resting output 0 (PlantControlError, one line)."""
    for nm, (_unit, rule) in PARAMS.items():
        v = r[nm]
        if rule == "flag" and v not in (0.0, 1.0):
            raise PlantControlError(f"{nm} = {v:g}: must be 0 or 1")
        if rule == "T" and not v > 0:
            raise PlantControlError(f"{nm} = {v:g}: the model divides by it (must be positive)")
        if rule == "nonneg" and v < 0:
            raise PlantControlError(f"{nm} = {v:g}: must not be negative")
    for lo, hi in ORDERED:
        if not r[lo] <= r[hi]:
            raise PlantControlError(f"{lo} = {r[lo]:g} is above {hi} = {r[hi]:g} (limits inverted)")
        if lo in HOLD_ZERO and not r[lo] <= 0.0 <= r[hi]:
            raise PlantControlError(f"[{lo}, {hi}] = [{r[lo]:g}, {r[hi]:g}] does not hold 0, the output at rest")


def fill_params(P: np.ndarray, k: int, r: dict, cols: dict, z: float) -> None:
    """Column k's REPCA1 rows from record ``r`` (PSS/E names, MBASE) and ``cols`` = {"bus": column of the regulated
    bus, "c1", "c2": columns of BUS1, BUS2 (-1: no branch), "sign": I_sign, "r", "x": the branch's series impedance};
    z = M_B/S_b. The equilibrium rows are set by init_plant_control."""
    check_data(r)
    P[P_PC, k] = code("PC", "repca1")
    P[P_PC_CB, k], P[P_PC_C1, k], P[P_PC_C2, k] = cols["bus"], cols["c1"], cols["c2"]
    P[P_PC_ISIGN, k], P[P_PC_R, k], P[P_PC_X, k] = cols["sign"], cols["r"], cols["x"]
    P[P_PC_VCF, k], P[P_PC_REFF, k], P[P_PC_FF, k] = r["VCFlag"], r["RefFlag"], r["Fflag"]
    P[P_PC_TFLTR, k], P[P_PC_KP, k], P[P_PC_KI, k] = r["Tfltr"], r["Kp"], r["Ki"]
    P[P_PC_TFT, k], P[P_PC_TFV, k], P[P_PC_VFRZ, k] = r["Tft"], r["Tfv"], r["Vfrz"]
    P[P_PC_RC, k], P[P_PC_XC, k], P[P_PC_KC, k] = r["Rc"], r["Xc"], r["Kc"] / z
    ze = z if r["RefFlag"] == 0.0 else 1.0          # the error is a Q (RefFlag 0) or a V (RefFlag 1)
    P[P_PC_EMAX, k], P[P_PC_EMIN, k] = r["emax"] * ze, r["emin"] * ze
    P[P_PC_DBD1, k], P[P_PC_DBD2, k] = r["dbd1"] * ze, r["dbd2"] * ze
    P[P_PC_QMAX, k], P[P_PC_QMIN, k] = r["Qmax"] * z, r["Qmin"] * z
    P[P_PC_KPG, k], P[P_PC_KIG, k], P[P_PC_TP, k] = r["Kpg"], r["Kig"], r["Tp"]
    P[P_PC_FDBD1, k], P[P_PC_FDBD2, k] = r["fdbd1"], r["fdbd2"]
    P[P_PC_FEMAX, k], P[P_PC_FEMIN, k] = r["femax"] * z, r["femin"] * z
    P[P_PC_PMAX, k], P[P_PC_PMIN, k] = r["Pmax"] * z, r["Pmin"] * z
    P[P_PC_TG, k], P[P_PC_DDN, k], P[P_PC_DUP, k] = r["Tg"], r["Ddn"] * z, r["Dup"] * z
    P[P_PC_KQS, k], P[P_PC_KSG, k] = TRACKING["kqs"], TRACKING["ksg"]
    P[P_PC_TFB, k], P[P_PC_TWB, k] = BUSFREQ["Tf"], BUSFREQ["Tw"]


def init_plant_control(X: np.ndarray, P: np.ndarray, V: np.ndarray) -> None:
    """Every REPCA1 at rest at the network solution V (complex, per column): its references are the measured
    values, its PI and lag outputs 0 (module docstring)."""
    for k in np.nonzero(P[P_PC] != PC_NONE)[0]:
        Vre, Vim = np.ascontiguousarray(V.real), np.ascontiguousarray(V.imag)
        pl, ql, vsel, a = measure(P, k, Vre, Vim)
        P[P_PC_PREF0, k], P[P_PC_QREF0, k], P[P_PC_VREF0, k], P[P_PC_A0, k] = pl, ql, vsel, a
        X[PC_S0, k] = vsel if P[P_PC_REFF, k] == 1.0 else ql
        X[PC_S4, k] = pl
        for r in (PC_S2, PC_S3, PC_S5, PC_S6, PC_FL, PC_FW):
            X[r, k] = 0.0


@njit()
def measure(P, i, Vre, Vim):
    """(P_line, Q_line, V_sel, theta) of unit i's plant controller at the network voltages (module docstring)."""
    c = int(P[P_PC_CB, i])
    vr, vi = Vre[c], Vim[c]
    pl = ql = ilr = ili = 0.0
    c1 = int(P[P_PC_C1, i])
    if c1 >= 0:
        c2 = int(P[P_PC_C2, i])
        dr, di = Vre[c1] - Vre[c2], Vim[c1] - Vim[c2]
        r, x = P[P_PC_R, i], P[P_PC_X, i]
        m = r * r + x * x
        s = P[P_PC_ISIGN, i]
        ilr = s * (dr * r + di * x) / m           # I_sign (V_1 - V_2)/(r + j x)
        ili = s * (di * r - dr * x) / m
        pl = Vre[c1] * ilr + Vim[c1] * ili        # V_1 conj(I_line)
        ql = Vim[c1] * ilr - Vre[c1] * ili
    if P[P_PC_VCF, i] == 1.0:                     # line-drop compensation
        rc, xc = P[P_PC_RC, i], P[P_PC_XC, i]
        wr = vr - (rc * ilr - xc * ili)
        wi = vi - (rc * ili + xc * ilr)
        vsel = math.sqrt(wr * wr + wi * wi)
    else:
        vsel = P[P_PC_KC, i] * ql + math.sqrt(vr * vr + vi * vi)
    return pl, ql, vsel, math.atan2(vi, vr)


@njit()
def _deadband(u, lo, hi):
    """ANDES DeadBand1 (no step): u - hi above hi, u - lo below lo, 0 between."""
    if u > hi:
        return u - hi
    if u < lo:
        return u - lo
    return 0.0


@njit()
def _clip(u, lo, hi):
    return lo if u < lo else (hi if u > hi else u)


@njit()
def _pi_track(xi, u, kp, ki, ks, lo, hi):
    """ANDES PITrackAW: (output, dx_i/dt) of a PI with tracking anti-windup, y = clip(kp u + x_i, lo, hi)."""
    ys = kp * u + xi
    y = _clip(ys, lo, hi)
    return y, ki * (u - ks * (ys - y))


@njit()
def _q_path(X, P, i, ql, vsel, v, DX):
    """s0/s1 -> deadband -> e limits -> s2 PI (frozen below Vfrz) -> s3 lead-lag; returns Q_ext."""
    s0 = X[PC_S0, i]
    if P[P_PC_REFF, i] == 1.0:
        DX[PC_S0, i] = (vsel - s0) / P[P_PC_TFLTR, i]
        e = P[P_PC_VREF0, i] - s0
    else:
        DX[PC_S0, i] = (ql - s0) / P[P_PC_TFLTR, i]
        e = P[P_PC_QREF0, i] - s0
    e = _clip(_deadband(e, P[P_PC_DBD1, i], P[P_PC_DBD2, i]), P[P_PC_EMIN, i], P[P_PC_EMAX, i])
    y, dxi = _pi_track(X[PC_S2, i], e, P[P_PC_KP, i], P[P_PC_KI, i], P[P_PC_KQS, i], P[P_PC_QMIN, i],
                       P[P_PC_QMAX, i])
    DX[PC_S2, i] = 0.0 if v < P[P_PC_VFRZ, i] else dxi
    x3 = X[PC_S3, i]
    tfv = P[P_PC_TFV, i]
    DX[PC_S3, i] = (y - x3) / tfv
    return P[P_PC_TFT, i] / tfv * (y - x3) + x3


@njit()
def _frequency(X, P, i, theta, DX):
    """The regulated bus's frequency (pu) from its angle (ANDES BusFreq: lag T_f, washout T_w)."""
    d = theta - P[P_PC_A0, i] - X[PC_FL, i]
    d = (d + math.pi) % (2.0 * math.pi) - math.pi        # L follows theta across +-pi
    DX[PC_FL, i] = d / P[P_PC_TFB, i]
    tw = P[P_PC_TWB, i]
    w = X[PC_FL, i] - X[PC_FW, i]
    DX[PC_FW, i] = w / tw
    return 1.0 + w / (tw * 2.0 * math.pi * FN_HZ)


@njit()
def _p_path(X, P, i, pl, f, DX):
    """s4 -> frequency droop with deadband -> P error limits -> s5 PI -> s6 lag; returns P_ext."""
    DX[PC_S4, i] = (pl - X[PC_S4, i]) / P[P_PC_TP, i]
    fe = _deadband(1.0 - f, P[P_PC_FDBD1, i], P[P_PC_FDBD2, i])
    droop = fe * (P[P_PC_DDN, i] if fe < 0.0 else P[P_PC_DUP, i])
    perr = _clip(droop + P[P_PC_PREF0, i] - X[PC_S4, i], P[P_PC_FEMIN, i], P[P_PC_FEMAX, i])
    y, dxi = _pi_track(X[PC_S5, i], perr, P[P_PC_KPG, i], P[P_PC_KIG, i], P[P_PC_KSG, i], P[P_PC_PMIN, i],
                       P[P_PC_PMAX, i])
    DX[PC_S5, i] = dxi
    DX[PC_S6, i] = (y - X[PC_S6, i]) / P[P_PC_TG, i]
    return X[PC_S6, i] if P[P_PC_FF, i] == 1.0 else 0.0


@njit()
def plant_control(X, P, i, Vre, Vim, DX):
    """(P_ext, Q_ext) of unit i's REPCA1 and its state derivatives; (0, 0) and zero rows without one."""
    if P[P_PC, i] == PC_NONE:
        DX[PC_S0, i] = 0.0
        DX[PC_S2, i] = 0.0
        DX[PC_S3, i] = 0.0
        DX[PC_S4, i] = 0.0
        DX[PC_S5, i] = 0.0
        DX[PC_S6, i] = 0.0
        DX[PC_FL, i] = 0.0
        DX[PC_FW, i] = 0.0
        return 0.0, 0.0
    pl, ql, vsel, theta = measure(P, i, Vre, Vim)
    c = int(P[P_PC_CB, i])
    v = math.sqrt(Vre[c] * Vre[c] + Vim[c] * Vim[c])
    qext = _q_path(X, P, i, ql, vsel, v, DX)
    f = _frequency(X, P, i, theta, DX)
    return _p_path(X, P, i, pl, f, DX), qext


def fill_from_record(P: np.ndarray, k: int, rec: dict, case, unit_bus: int, z: float, where: str) -> str:
    """Column k's REPCA1 from its dyr record (``where``: the dyr file's name); returns its summary text. Bad values
    and measurements dess's reduced network cannot make: UsageError naming the file, line and record."""
    from dess.config.errors import UsageError
    head = f"{where}:{rec['line']}: REPCA1 of the unit at bus {unit_bus}"
    gb = [int(b) for b in case.gen_buses]

    def column(bus: int, what: str) -> int:
        if bus not in gb:
            raise UsageError(f"{head}: {what} = {bus} carries no generator: dess's network is reduced to the "
                             f"generator buses and has no voltage there to measure")
        return gb.index(bus)

    busr = int(rec["BUSR"])
    cols = {"bus": column(busr if busr else unit_bus, "BUSR"), "c1": -1, "c2": -1, "sign": 1.0, "r": 0.0, "x": 1.0}
    b1, b2 = int(rec["BUS1"]), int(rec["BUS2"])
    text = f"REPCA1 ({'V' if rec['RefFlag'] else 'Q'} control at bus {busr or unit_bus}"
    if b1 or b2:
        if unit_bus not in (b1, b2):
            raise UsageError(f"{head}: branch {b1}-{b2} does not end at the unit's bus (I_sign undefined)")
        try:
            j = case.branch_index(b1, b2, str(int(rec["CKTID"])))
        except UsageError as e:
            raise UsageError(f"{head}: {e}") from None
        cols.update(c1=column(b1, "BUS1"), c2=column(b2, "BUS2"), sign=1.0 if unit_bus == b1 else -1.0,
                    r=float(case.branch["r_pu"][j]), x=float(case.branch["x_pu"][j]))
        if not cols["r"] ** 2 + cols["x"] ** 2 > 0:
            raise UsageError(f"{head}: branch {b1}-{b2} has zero impedance")
        text += f", branch {b1}-{b2}"
    try:
        fill_params(P, k, rec, cols, z)
    except PlantControlError as e:
        raise UsageError(f"{head}: {e}") from None
    return text + (", frequency droop)" if rec["Fflag"] else ")")
