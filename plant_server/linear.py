"""Linear model at the operating point (eqs. 5-13) and closed loops (eqs. 17-20).

Two forms are offered:

* ``form="exact"`` (default): the Jacobians of *our* nonlinear model (the same network algebra the
  simulator integrates, with |V^b| free to move), by implicit differentiation of
  V^b = Zr (y_g E + I_s). This is what the finite-difference test checks.
* ``form="paper"``: eqs. (9)-(11) exactly as written, with |V^b| and |V| held constant and the
  network Kron-reduced to the terminal buses (loads as admittances): K_dd and K_Ps from the
  gradients of eqs. (2)-(3).

State x = [Δδ (rad), Δω (rad/s)], input u = ΔP_s in pu on the scenario's storage base.
Note on eq. (20): the paper prints ``k_pi L``; from eq. (17) it is k_cp L.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from plant_server.model import MachineParams
from plant_server.plant import Plant


@dataclass
class LinearModel:
    A_o: np.ndarray        # (2n, 2n)  eq. (13)
    B_o: np.ndarray        # (2n, n)   eq. (13), input ΔP_s in storage pu
    K_dd: np.ndarray       # K_Δδ  (n, n) eq. (11)
    K_Ps: np.ndarray       # K_Ps  (n, n) eq. (11), system pu
    M: np.ndarray
    D: np.ndarray
    scale: float           # storage pu -> system pu
    form: str
    dPe_dPs: np.ndarray    # ∂P_e/∂P_s (system pu): -K_Ps with storage at the bus, 0 in the swing model


def _exact_gradients(p: MachineParams, Zr: np.ndarray, V: np.ndarray):
    """dP_e/dδ and dP_e/dP_s (system pu) at P_s = 0 for the network state Zr."""
    n = len(p.M)
    E = p.Emag * np.exp(1j * p.delta0)
    yg = 1.0 / (1j * p.xdp)
    Ig = yg * (E - V)
    dPe_dd = np.zeros((n, n))
    dPe_dPs = np.zeros((n, n))
    for k in range(n):
        dE = np.zeros(n, complex)
        dE[k] = 1j * E[k]
        dV = Zr @ (yg * dE)
        dPe_dd[:, k] = (dE * np.conj(Ig) + E * np.conj(yg * (dE - dV))).real
        if p.inject:
            dI = np.zeros(n, complex)
            dI[k] = V[k] / abs(V[k]) ** 2
            dV = Zr @ dI
            dPe_dPs[:, k] = (E * np.conj(yg * (-dV))).real
    return dPe_dd, dPe_dPs


def _paper_gradients(p: MachineParams, Yred: np.ndarray, V: np.ndarray):
    """Eqs. (2), (3), (9)-(11) with constant voltage magnitudes."""
    n = len(p.M)
    Vm, th = np.abs(V), np.angle(V)
    G, B = Yred.real, Yred.imag
    c = p.Emag * Vm * np.cos(p.delta0 - th) / p.xdp
    gd_Pe = np.diag(c)                      # ∇_δ P_e
    gb_Pe = -np.diag(c)                     # ∇_δb P_e
    gb_P = np.zeros((n, n))                 # ∇_δb P, from eq. (2)
    for i in range(n):
        for j in range(n):
            if i != j:
                tij = th[i] - th[j]
                gb_P[i, j] = Vm[i] * Vm[j] * (G[i, j] * np.sin(tij) - B[i, j] * np.cos(tij))
        gb_P[i, i] = -gb_P[i].sum()
    X = np.linalg.inv(gb_Pe - gb_P)
    K_dd = gd_Pe - gb_Pe @ X @ gd_Pe        # eq. (11)
    K_Ps = gb_Pe @ X
    return K_dd, K_Ps


def linearize(plant: Plant, form: str = "exact") -> LinearModel:
    """A_o, B_o at the pre-fault operating point of ``plant`` (P_s = 0)."""
    p = plant.params
    n = len(p.M)
    Zr = plant._zr[0][0]
    V = Zr @ ((1.0 / (1j * p.xdp)) * p.Emag * np.exp(1j * p.delta0))
    if form == "exact":
        dPe_dd, dPe_dPs = _exact_gradients(p, Zr, V)
        K_dd = dPe_dd
        K_Ps = np.eye(n) if not p.inject else -dPe_dPs
    elif form == "paper":
        K_dd, K_Ps = _paper_gradients(p, plant.net.kron_terminal(), V)
        if not p.inject:
            K_Ps = np.eye(n)
    else:
        raise ValueError("form is 'exact' or 'paper'")
    Minv = np.diag(1.0 / p.M)
    A_o = np.block([[np.zeros((n, n)), np.eye(n)], [-Minv @ K_dd, -Minv @ np.diag(p.D)]])   # eq. (13)
    B_o = np.vstack([np.zeros((n, n)), Minv @ K_Ps * plant.scale])
    dPe_dPs = -K_Ps if p.inject else np.zeros((n, n))
    return LinearModel(A_o, B_o, K_dd, K_Ps, p.M.copy(), p.D.copy(), plant.scale, form, dPe_dPs)


def feedback_gain(lm: LinearModel, sc, L: np.ndarray) -> np.ndarray:
    """F with ΔP_s = F x for the scenario's controller (continuous time, no saturation)."""
    n = len(lm.M)
    I = np.eye(n)
    if sc.controller == "none":
        return np.zeros((n, 2 * n))
    if sc.controller in ("coop", "local"):
        kcp, kci = (sc.k_cp, sc.k_ci) if sc.controller == "coop" else (0.0, 0.0)
        return -np.hstack([sc.k_i * I + kci * L, sc.k_p * I + kcp * L])          # eq. (17)
    if sc.controller == "pfl":
        # ΔP_s = ΔP_e/s - α Δω - β Δδ (storage pu), ΔP_e = K_dd Δδ + (∂P_e/∂P_s) s ΔP_s
        s = lm.scale
        lhs = I - lm.dPe_dPs
        rhs = np.hstack([lm.K_dd / s - sc.beta * I, -sc.alpha * I])
        return np.linalg.solve(lhs, rhs)
    return plugin_feedback_gain(lm, plugin_gains(sc, L), L)


def closed_loop(lm: LinearModel, sc, L: np.ndarray) -> np.ndarray:
    """A_c = A_o + B_o F (eqs. 18-20 for coop)."""
    return lm.A_o + lm.B_o @ feedback_gain(lm, sc, L)


def eigenvalues(A: np.ndarray) -> np.ndarray:
    ev = np.linalg.eigvals(A)
    return ev[np.lexsort((ev.imag, ev.real))]


def discretize(lm: LinearModel, Ts: float):
    """Zero-order-hold discretisation (A_d, B_d) of the open loop over one sample period."""
    from scipy.linalg import expm
    nx, nu = lm.B_o.shape
    Mx = np.zeros((nx + nu, nx + nu))
    Mx[:nx, :nx] = lm.A_o * Ts
    Mx[:nx, nx:] = lm.B_o * Ts
    E = expm(Mx)
    return E[:nx, :nx], E[:nx, nx:]


def sampled_closed_loop(lm: LinearModel, sc, L: np.ndarray, delay_steps: int = 0) -> np.ndarray:
    """The sampled-data closed loop as one discrete-time map Φ (period sc.Ts_s, ZOH, no saturation),
    with the controller exactly as agents/controllers.py implements it.

    coop/local: state [x; z; w_{k-1}; ...; w_{k-d}] (z the PI integrals, w the speeds remembered
    for ``delay_steps`` = d periods of delay on every neighbour link); pfl: [x; u_{k-1}] (P_e is
    measured with the previous setpoint still applied); none: x."""
    n = len(lm.M)
    I = np.eye(n)
    Ad, Bd = discretize(lm, sc.Ts_s)
    Cw = np.hstack([np.zeros((n, n)), I])
    Cd = np.hstack([I, np.zeros((n, n))])
    if sc.controller == "none":
        return Ad
    if sc.controller in ("coop", "local"):
        kcp, kci = (sc.k_cp, sc.k_ci) if sc.controller == "coop" else (0.0, 0.0)
        d = int(delay_steps)
        A_adj = np.diag(np.diag(L)) - L
        Dg = np.diag(np.diag(L))
        # e_d = Dg w_k - A w_{k-d}: own speed now, neighbours' d periods old
        own = sc.k_p * I + kcp * Dg
        own_z = sc.Ts_s * (sc.k_i * I + kci * Dg)
        nb = -kcp * A_adj
        nb_z = -sc.Ts_s * kci * A_adj
        nx = 2 * n + n + d * n
        Phi = np.zeros((nx, nx))
        back = sc.integrator == "backward"
        # u = -(P_own w_k + P_nb w_{k-d} + z [+ dz]),  dz = Z_own w_k + Z_nb w_{k-d}
        U = np.zeros((n, nx))
        Zr = np.zeros((n, nx))
        U[:, :2 * n] = -(own + (own_z if back else 0)) @ Cw
        Zr[:, :2 * n] = own_z @ Cw
        U[:, 2 * n:3 * n] = -I
        Zr[:, 2 * n:3 * n] = I
        col = slice(0, 2 * n) if d == 0 else slice(3 * n + (d - 1) * n, 3 * n + d * n)
        if d == 0:
            U[:, col] += -(nb + (nb_z if back else 0)) @ Cw
            Zr[:, col] += nb_z @ Cw
        else:
            U[:, col] += -(nb + (nb_z if back else 0))
            Zr[:, col] += nb_z
        Phi[:2 * n, :2 * n] = Ad
        Phi[:2 * n] += Bd @ U
        Phi[2 * n:3 * n] = Zr
        if d > 0:                     # shift register of past speeds
            Phi[3 * n:4 * n, :2 * n] = Cw
            for m in range(1, d):
                Phi[3 * n + m * n:3 * n + (m + 1) * n, 3 * n + (m - 1) * n:3 * n + m * n] = I
        return Phi
    if sc.controller == "pfl":
        s = lm.scale
        Fx = (lm.K_dd / s - sc.beta * I) @ Cd - sc.alpha * Cw     # β Δδ: the agent's own integral of Δω
        Fu = lm.dPe_dPs
        top = np.hstack([Ad + Bd @ Fx, Bd @ Fu])
        bot = np.hstack([Fx, Fu])
        return np.vstack([top, bot])
    return plugin_sampled_closed_loop(lm, sc.Ts_s, plugin_gains(sc, L), L, delay_steps)


# ------------------------------------------------------------------ plug-in controllers
# A plug-in's ``linear(n_neighbours)`` gives per agent i the gains of its linearised law
#   u_i = g_w Δω_i + g_d Δδ_i + g_e ΔP_e,i + Σ_{j in N_i} (h_w Δω_j + h_d Δδ_j + h_e ΔP_e,j)
# (keys d_omega, d_delta, P_e, nb_d_omega, nb_d_delta, nb_P_e; docs/controllers.md). Δδ_i is the
# agent's own integral of Δω_i (forward Euler, Ts Σ_{m<k} Δω_m, in the sampled loop).
def _adjacency(L: np.ndarray) -> np.ndarray:
    A = np.diag(np.diag(L)) - L
    return (np.abs(A) > 0).astype(float)


def plugin_gains(sc, L: np.ndarray) -> dict:
    """{key: (own gains (n,), neighbour gains (n,))} of every agent; UsageError (one line) if the
    law has no linear form."""
    from agents.plugins import LINEAR_KEYS, linear_gains
    A = _adjacency(L)
    rows = [linear_gains(sc, i + 1, int(A[i].sum())) for i in range(len(L))]
    return {k: np.array([r[k] for r in rows]) for k in LINEAR_KEYS}


def _gain_mats(g: dict, L: np.ndarray):
    A = _adjacency(L)
    own = [np.diag(g[k]) for k in ("d_omega", "d_delta", "P_e")]
    nb = [np.diag(g["nb_" + k]) @ A for k in ("d_omega", "d_delta", "P_e")]
    return own, nb


def plugin_feedback_gain(lm: LinearModel, g: dict, L: np.ndarray) -> np.ndarray:
    """F (ΔP_s = F x) of a plug-in's linear form; ΔP_e = K_dd/s Δδ + (∂P_e/∂P_s) ΔP_s."""
    (ow, od, oe), (nw, nd, ne) = _gain_mats(g, L)
    Ge = oe + ne
    n = len(lm.M)
    lhs = np.eye(n) - Ge @ lm.dPe_dPs
    rhs = np.hstack([od + nd + Ge @ lm.K_dd / lm.scale, ow + nw])
    return np.linalg.solve(lhs, rhs)


def plugin_sampled_closed_loop(lm: LinearModel, Ts: float, g: dict, L: np.ndarray,
                               delay_steps: int = 0) -> np.ndarray:
    """One-period map of a plug-in's linear form. State [x; z; u_{k-1}; y_{k-1}; ...; y_{k-d}]
    with z the agents' integrals of Δω (forward Euler), y = [Δω; z; ΔP_e] the measurement a
    neighbour sends (ΔP_e at t_k with u_{k-1} still applied), d periods old on every neighbour link."""
    n = len(lm.M)
    I, Z = np.eye(n), np.zeros((n, n))
    d = int(delay_steps)
    Ad, Bd = discretize(lm, Ts)
    (ow, od, oe), (nw, nd, ne) = _gain_mats(g, L)
    nx = 4 * n + 3 * n * d
    Cy = np.zeros((3 * n, nx))
    Cy[:n, n:2 * n] = I                                   # Δω
    Cy[n:2 * n, 2 * n:3 * n] = I                          # z
    Cy[2 * n:, :n] = lm.K_dd / lm.scale                   # ΔP_e = K_dd/s Δδ + ∂P_e/∂P_s u_{k-1}
    Cy[2 * n:, 3 * n:4 * n] = lm.dPe_dPs
    Own, Nb = np.hstack([ow, od, oe]), np.hstack([nw, nd, ne])
    K = Own @ Cy
    if d == 0:
        K = K + Nb @ Cy
    else:
        K[:, 4 * n + 3 * n * (d - 1):] += Nb
    Phi = np.zeros((nx, nx))
    Phi[:2 * n, :2 * n] = Ad
    Phi[:2 * n] += Bd @ K
    Phi[2 * n:3 * n, 2 * n:3 * n] = I
    Phi[2 * n:3 * n, n:2 * n] = Ts * I
    Phi[3 * n:4 * n] = K
    if d > 0:
        Phi[4 * n:7 * n] = Cy
        for m in range(1, d):
            a = 4 * n + 3 * n * m
            Phi[a:a + 3 * n, a - 3 * n:a] = np.eye(3 * n)
    return Phi


def delay_margin(lm: LinearModel, sc, L: np.ndarray, d_max: int = 30, tol: float = 1e-9):
    """Largest d (periods of delay on every neighbour link) for which the sampled-data loop does not
    grow (spectral radius <= 1 + tol), scanning d = 0..d_max; returns (d or None, [rho(d)])."""
    rhos = [spectral_radius(sampled_closed_loop(lm, sc, L, d)) for d in range(d_max + 1)]
    ok = [d for d, r in enumerate(rhos) if r <= 1 + tol]
    # the margin is the end of the first run of stable d starting at 0
    m = None
    for d, r in enumerate(rhos):
        if r <= 1 + tol:
            m = d
        else:
            break
    return m, rhos, ok


def spectral_radius(Phi: np.ndarray) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(Phi))))
