"""Linear model at the operating point (eqs. 5-13) and closed loops (eqs. 17-20).

Two forms are offered:

* ``form="exact"`` (default): the Jacobians of *our* nonlinear model (the same network algebra the
  simulator integrates, with |V^b| free to move), by implicit differentiation of
  V^b = Zr (y_g E + I_s). This is what the finite-difference test checks.
* ``form="paper"``: eqs. (9)-(11) exactly as written, with |V^b| and |V| held constant and the
  network Kron-reduced to the terminal buses (loads as admittances): K_dd and K_Ps from the
  gradients of eqs. (2)-(3).

State x = [Δδ (rad), Δω (rad/s)], input u = ΔP_s in pu on the scenario's storage base.
The closed loops compose this plant with each agent's law in the linear form of its own code
(plant_server.loop; agents.linear): nothing here knows which law runs.
Note on eq. (20): the paper prints ``k_pi L``; from eq. (17) it is k_cp L.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from plant_server import loop
from plant_server.loop import PlantLinear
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
    P_m0: np.ndarray       # mechanical power at the operating point, storage pu (the laws' operating point)
    t_conv: np.ndarray | None = None   # storage converter lag per unit, s (plant_server.storage; 0: instant)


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
    return LinearModel(A_o, B_o, K_dd, K_Ps, p.M.copy(), p.D.copy(), plant.scale, form, dPe_dPs,
                       p.Pm / plant.scale, plant.storage.T.copy())


def plant_form(lm: LinearModel) -> PlantLinear:
    """The plant as plant_server.loop composes it: measured d_omega, P_e (storage pu: K_dd Δδ/s +
    ∂P_e/∂P_s ΔP_s) and P_m (constant in the classical model); Δδ the angle states; through the
    storage converters' lags when t_conv_s > 0 (loop.with_converter)."""
    n = len(lm.M)
    I, Z = np.eye(n), np.zeros((n, n))
    Cm = np.vstack([np.hstack([Z, I]), np.hstack([lm.K_dd / lm.scale, Z]), np.zeros((n, 2 * n))])
    Dm = np.vstack([Z, lm.dPe_dPs, Z])
    return loop.with_converter(PlantLinear(lm.A_o, lm.B_o, Cm, Dm, np.hstack([I, Z]), lm.P_m0), lm.t_conv)


def closed_loop(lm: LinearModel, sc, L: np.ndarray) -> np.ndarray:
    """A_c, the continuous-time loop with the scenario's law (eqs. 18-20 for coop;
    plant_server.loop.continuous)."""
    return loop.continuous(plant_form(lm), loop.continuous_laws_for(sc, L, lm.P_m0))


def eigenvalues(A: np.ndarray) -> np.ndarray:
    ev = np.linalg.eigvals(A)
    return ev[np.lexsort((ev.imag, ev.real))]


def discretize(lm: LinearModel, Ts: float):
    """Zero-order-hold discretisation (A_d, B_d) of the open loop over one sample period."""
    return loop.zoh(lm.A_o, lm.B_o, Ts)


def sampled_closed_loop(lm: LinearModel, sc, L: np.ndarray, delay_steps: int = 0) -> np.ndarray:
    """The sampled-data closed loop as one discrete-time map Φ (period sc.Ts_s, ZOH, no saturation),
    with ``delay_steps`` periods of delay on every neighbour link and each agent's law in the
    linear form of the code that runs (plant_server.loop.sampled)."""
    return loop.sampled(plant_form(lm), loop.laws_for(sc, L, lm.P_m0), delay_steps)


def delay_margin(lm: LinearModel, sc, L: np.ndarray, d_max: int = 30, tol: float = 1e-9):
    """Largest d (periods of delay on every neighbour link) for which the sampled-data loop does not
    grow (spectral radius <= 1 + tol), scanning d = 0..d_max; returns (d or None, [rho(d)], [d ok]).
    d == d_max: no crossing in the range (the margin is beyond the largest delay tried)."""
    r = loop.delay_margin(plant_form(lm), loop.laws_for(sc, L, lm.P_m0), d_max, tol)
    return r["periods"], r["rhos"], r["ok"]


spectral_radius = loop.spectral_radius
