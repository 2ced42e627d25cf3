"""Classical-machine grid model with storage at the terminal buses: the pure f(t, x, u, params).

State x = [delta (rad), d_omega (rad/s)] for the ten machines; input u = P_s (pu, system base).

    d delta_i / dt   = d_omega_i                                          (eq. 1 / 4)
    M_i d d_omega_i/dt = P_m,i - P_e,i - D_i d_omega_i  [+ P_s,i]           (eq. 1 / 4)
    P_e,i = |E_i||V_i^b| sin(delta_i - delta_i^b) / x'_d,i                 (eq. 3)
    P_i   = P_e,i + P_s,i  at terminal bus i (Kirchhoff), network eq. (2) kept in full

With ``storage="terminal"`` (the paper's model) the storage is a unity-power-factor current
injection I_s,i = P_s,i V_i^b / |V_i^b|^2 at the terminal bus, and the network is solved for V^b;
the bracketed term is absent. With ``storage="swing"`` (the older approximation of refs [5]-[8])
the storage power is added into the swing equation and the network carries no storage current.

Below ``v_floor_pu`` terminal voltage the storage inverter is current-limited
(I_s = P_s V/ v_floor^2): it cannot push rated power into a collapsed voltage.

The kernels are compiled with numba when available (same code runs as plain Python otherwise).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

try:  # a compiled kernel pays here: ~10^4 right-hand sides per 10-s run
    import numba as _nb

    # fast-math without the no-NaN/no-inf assumptions (a diverging run must stay visible)
    _FASTMATH = {"reassoc", "contract", "arcp", "nsz", "afn"}

    def njit(**kw):
        return _nb.njit(cache=True, fastmath=_FASTMATH, **kw)
except ImportError:  # pragma: no cover - pure-Python fallback
    def njit(**kw):
        return lambda f: f

OMEGA_S = 2 * np.pi * 60.0          # rad/s, synchronous speed (60 Hz system)
FP_TOL = 1e-12                      # fixed-point tolerance on V^b (pu): P_e error < 2e-10 pu
FP_MAXIT = 200


@njit()
def zr_apply(Zre, Zim, Ire, Iim, Vre, Vim):
    """V = Zr I in real arithmetic, in place on (Vre, Vim); returns max |ΔV| (1-norm per bus),
    the fixed-point residual. Shared by the classical and the detailed network solves."""
    n = Ire.shape[0]
    err = 0.0
    for r in range(n):
        ar = 0.0
        ai = 0.0
        for c in range(n):
            ar += Zre[r, c] * Ire[c] - Zim[r, c] * Iim[c]
            ai += Zre[r, c] * Iim[c] + Zim[r, c] * Ire[c]
        d = abs(ar - Vre[r]) + abs(ai - Vim[r])
        if d > err:
            err = d
        Vre[r] = ar
        Vim[r] = ai
    return err


@njit()
def clip_setpoints(P, limit):
    """Defence in depth on received setpoints, in place: a non-finite one becomes 0; if any
    |P_i| exceeds its limit (beyond 1e-12 relative), all are clipped to [-limit, limit].
    Returns how many exceeded. (``EventClock.clip``; one loop instead of six numpy calls.)"""
    n = 0
    for i in range(P.shape[0]):
        if not np.isfinite(P[i]):
            P[i] = 0.0
        elif abs(P[i]) > limit[i] * (1 + 1e-12):
            n += 1
    if n:
        for i in range(P.shape[0]):
            if P[i] > limit[i]:
                P[i] = limit[i]
            elif P[i] < -limit[i]:
                P[i] = -limit[i]
    return n


@njit()
def spread(x):
    """max(x) - min(x), the rotor-angle spread of the instability criterion; inf if any entry
    is not finite (a diverged state counts as unstable)."""
    lo = np.inf
    hi = -np.inf
    for v in x:
        if not np.isfinite(v):
            return np.inf
        if v < lo:
            lo = v
        if v > hi:
            hi = v
    return hi - lo


@njit()
def _solve(delta, P_s, Emag, xdp, Zre, Zim, inject, v_floor, Vre, Vim, Pe, Ere, Eim, I0re, I0im):
    """Terminal voltages (Vre, Vim: in/out, initial guess -> solution) and P_e (out), in real
    arithmetic: E = |E| e^{j delta}; I0 = E / (j x'_d); V = Zr (I0 + I_s(V)) by fixed point."""
    n = delta.shape[0]
    for i in range(n):
        Ere[i] = Emag[i] * np.cos(delta[i])
        Eim[i] = Emag[i] * np.sin(delta[i])
        I0re[i] = Eim[i] / xdp[i]              # E/(j x) = (Eim - j Ere)/x
        I0im[i] = -Ere[i] / xdp[i]
    active = False
    if inject:
        for i in range(n):
            if P_s[i] != 0.0:
                active = True
    vf2 = v_floor * v_floor
    Ire = I0re.copy()
    Iim = I0im.copy()
    for it in range(FP_MAXIT):
        if active:                              # I_s = P_s V / |V|^2 (unity power factor)
            for c in range(n):
                m2 = Vre[c] * Vre[c] + Vim[c] * Vim[c]
                if m2 < vf2:
                    m2 = vf2
                Ire[c] = I0re[c] + P_s[c] * Vre[c] / m2
                Iim[c] = I0im[c] + P_s[c] * Vim[c] / m2
        err = zr_apply(Zre, Zim, Ire, Iim, Vre, Vim)
        if not active or err < FP_TOL:
            break
    for i in range(n):
        Pe[i] = (Eim[i] * Vre[i] - Ere[i] * Vim[i]) / xdp[i]      # eq. (3): Im(E conj V)/x'_d


@njit()
def _rhs(delta, dw, P_s, Emag, xdp, Zre, Zim, M, D, Pm, inject, v_floor, Vre, Vim, Pe, ws, ddelta, ddw):
    _solve(delta, P_s, Emag, xdp, Zre, Zim, inject, v_floor, Vre, Vim, Pe, ws[0], ws[1], ws[2], ws[3])
    n = delta.shape[0]
    for i in range(n):
        ddelta[i] = dw[i]                                   # eq. (4)
        acc = Pm[i] - Pe[i] - D[i] * dw[i]
        if not inject:
            acc += P_s[i]                                   # older model: storage in the swing eq.
        ddw[i] = acc / M[i]


@njit()
def integrate_segment(delta, dw, P_s, Emag, xdp, Zre, Zim, M, D, Pm, inject, v_floor, Vre, Vim,
                      t0, h, nsteps, out_t, out_delta, out_dw, out_pe, row):
    """Classical RK4, ``nsteps`` steps of ``h`` from t0, in place; records each step from ``row``
    (P_e of a recorded state is taken from the next step's first stage). Returns the next row."""
    n = delta.shape[0]
    ws = np.empty((4, n))
    Pe = np.empty(n)
    k1d = np.empty(n); k1w = np.empty(n); k2d = np.empty(n); k2w = np.empty(n)
    k3d = np.empty(n); k3w = np.empty(n); k4d = np.empty(n); k4w = np.empty(n)
    xd = np.empty(n); xw = np.empty(n)
    for s in range(nsteps):
        _rhs(delta, dw, P_s, Emag, xdp, Zre, Zim, M, D, Pm, inject, v_floor, Vre, Vim, Pe, ws, k1d, k1w)
        if s > 0 and row - 1 < out_t.shape[0]:
            for i in range(n):
                out_pe[row - 1, i] = Pe[i]
        for i in range(n):
            xd[i] = delta[i] + 0.5 * h * k1d[i]; xw[i] = dw[i] + 0.5 * h * k1w[i]
        _rhs(xd, xw, P_s, Emag, xdp, Zre, Zim, M, D, Pm, inject, v_floor, Vre, Vim, Pe, ws, k2d, k2w)
        for i in range(n):
            xd[i] = delta[i] + 0.5 * h * k2d[i]; xw[i] = dw[i] + 0.5 * h * k2w[i]
        _rhs(xd, xw, P_s, Emag, xdp, Zre, Zim, M, D, Pm, inject, v_floor, Vre, Vim, Pe, ws, k3d, k3w)
        for i in range(n):
            xd[i] = delta[i] + h * k3d[i]; xw[i] = dw[i] + h * k3w[i]
        _rhs(xd, xw, P_s, Emag, xdp, Zre, Zim, M, D, Pm, inject, v_floor, Vre, Vim, Pe, ws, k4d, k4w)
        for i in range(n):
            delta[i] += h / 6.0 * (k1d[i] + 2.0 * k2d[i] + 2.0 * k3d[i] + k4d[i])
            dw[i] += h / 6.0 * (k1w[i] + 2.0 * k2w[i] + 2.0 * k3w[i] + k4w[i])
        if row < out_t.shape[0]:
            out_t[row] = t0 + (s + 1) * h
            for i in range(n):
                out_delta[row, i] = delta[i]
                out_dw[row, i] = dw[i]
            row += 1
    if nsteps > 0 and row - 1 < out_t.shape[0]:
        _solve(delta, P_s, Emag, xdp, Zre, Zim, inject, v_floor, Vre, Vim, Pe, ws[0], ws[1], ws[2], ws[3])
        for i in range(n):
            out_pe[row - 1, i] = Pe[i]
    return row


def network_solve(delta, P_s, Emag, xdp, Zr, inject, v_floor, V):
    """Complex-valued convenience wrapper of the kernel: returns P_e; V (complex) in/out."""
    n = len(delta)
    Vre = np.ascontiguousarray(V.real, float); Vim = np.ascontiguousarray(V.imag, float)
    Pe = np.empty(n)
    w = np.empty((4, n))
    _solve(np.ascontiguousarray(delta, float), np.ascontiguousarray(P_s, float), Emag, xdp,
           np.ascontiguousarray(Zr.real), np.ascontiguousarray(Zr.imag), inject, v_floor,
           Vre, Vim, Pe, w[0], w[1], w[2], w[3])
    V[:] = Vre + 1j * Vim
    return Pe


@dataclass
class MachineParams:
    """Classical machines, pu on the system base. Units in the names where they are not pu."""
    Emag: np.ndarray        # |E'| internal voltage (pu)
    xdp: np.ndarray         # x'_d (pu)
    M: np.ndarray           # 2H/omega_s (pu s^2/rad)
    D: np.ndarray           # damping (pu power per rad/s)
    Pm: np.ndarray          # mechanical power (pu), = P_e at the operating point
    delta0: np.ndarray      # operating-point rotor angles (rad)
    storage: str = "terminal"   # "terminal" (paper) or "swing" (older approximation)
    v_floor_pu: float = 0.1

    @property
    def yg(self) -> np.ndarray:
        return 1.0 / (1j * self.xdp)

    @property
    def inject(self) -> bool:
        return self.storage == "terminal"


def f(t: float, x: np.ndarray, u: np.ndarray, params: MachineParams, Zr: np.ndarray) -> np.ndarray:
    """Pure right-hand side dx/dt = f(t, x, u) for the network state ``Zr`` (time-invariant
    within a topology, so t is unused; kept for the python-control/solve_ivp signature)."""
    n = len(params.M)
    x = np.asarray(x, float)
    Pe, _ = electrical(x, u, params, Zr)
    dw = x[n:]
    acc = params.Pm - Pe - params.D * dw
    if not params.inject:
        acc = acc + np.asarray(u, float)
    return np.r_[dw, acc / params.M]


def electrical(x: np.ndarray, u: np.ndarray, params: MachineParams, Zr: np.ndarray, V0=None):
    """(P_e, V^b) at state x with storage u (pu, system base)."""
    n = len(params.M)
    V = np.zeros(n, complex) if V0 is None else np.array(V0, complex)
    Pe = network_solve(np.asarray(x[:n], float), np.asarray(u, float), params.Emag, params.xdp, Zr,
                       params.inject, params.v_floor_pu, V)
    return Pe, V


def initialise(pf_V_gen: np.ndarray, S_gen: np.ndarray, xdp: np.ndarray, H_s: np.ndarray,
               D_pu: np.ndarray, storage: str = "terminal", v_floor_pu: float = 0.1) -> MachineParams:
    """Machine internal voltages from the power flow: E' = V + j x'_d I, I = conj(S/V)."""
    I = np.conj(S_gen / pf_V_gen)
    E = pf_V_gen + 1j * xdp * I
    return MachineParams(Emag=np.abs(E), xdp=np.asarray(xdp, float), M=2 * np.asarray(H_s) / OMEGA_S,
                         D=np.asarray(D_pu, float) / OMEGA_S, Pm=S_gen.real.copy(),
                         delta0=np.angle(E), storage=storage, v_floor_pu=v_floor_pu)
