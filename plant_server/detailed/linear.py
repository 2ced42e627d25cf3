"""Linearisation of the detailed model at its pre-fault equilibrium, and the closed loops of ``dess eig``.

    d x/dt = A x + B u,     u = Delta P_s (storage pu),   x = the active states (layout.py rows in use)
    Delta d_omega = C_w x,  Delta delta = C_d x,  Delta P_e (system pu) = C_pe x + D_pe u * scale,
    Delta P_m (system pu) = C_pm x + D_pm u * scale   (the governors move P_m; the laws may read it)

A, B, C_pe, D_pe, C_pm, D_pm by central finite differences of the compiled right-hand side (the same code the
simulator integrates). A state that sits exactly on its non-windup limit at the equilibrium (the simulator's
projection clamps it back on one side: ieee14's bus-6 TGOV1 has P_m0 = 0.3 pu = V_MIN) is linearised on the free
side of the limit (the limiter inactive, as ANDES's EIG takes it): its row and column take the one-sided
difference the limit does not clip. The central difference across the kink would be the mean of the two sides'
slopes, neither side's dynamics (ieee14: the 1-Hz mode 0.2 1/s off ANDES's). The controllers
enter through plant_server.loop, as for the classical model: each law in the linear form of its own code
(eqs. 17-20 for the continuous closed loop; the sampled-data loop with ZOH). The MB-PSS / PSS1A, exciters and
governors are part of A.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from plant_server import loop
from plant_server.detailed.exciters import project_exciter
from plant_server.detailed.governor import project_governor
from plant_server.detailed.kernel import evaluate
from plant_server.detailed.renewables import project_ibr
from plant_server.detailed.layout import A_PE, A_PM, DELTA, DW, ED1, EQ1, NV, P_MODEL, PSIKD, PSIKQ
from plant_server.loop import PlantLinear


@dataclass
class DetailedLinearModel:
    A: np.ndarray
    B: np.ndarray          # input: storage setpoint, storage pu
    C_w: np.ndarray        # d_omega (rad/s)
    C_d: np.ndarray        # delta (rad)
    C_pe: np.ndarray       # P_e, system pu
    D_pe: np.ndarray       # dP_e/dP_s, system pu per system pu
    states: list           # (row, machine) of each state in x
    scale: float           # storage pu -> system pu
    C_pm: np.ndarray = None  # P_m, system pu
    D_pm: np.ndarray = None  # dP_m/dP_s, system pu per system pu
    P_m0: np.ndarray = None  # P_m at the equilibrium, storage pu (the laws' operating point)
    t_conv: np.ndarray = None  # storage converter lag per unit, s (plant_server.storage; 0: instant)


def linearize(plant, eps: float = 1e-6) -> DetailedLinearModel:
    p = plant
    n = p.n_gen
    Z = p._zr[0][0]
    X0 = p.X.copy()
    zero = np.zeros(n)

    def f(X, u):
        DX, aux, _ = evaluate(X, p.P, Z, u, p.inject, p.v_floor, p.V)
        return DX.ravel(), aux[[A_PE, A_PM]].copy()

    full = [(r, i) for r in range(NV) for i in range(n)]
    aux0 = evaluate(X0, p.P, Z, zero, p.inject, p.v_floor, p.V)[1]     # the equilibrium's V_t (scaled limits)
    # states on a non-windup limit at the equilibrium: their rows and columns take the free side's slope
    held = np.array([_on_limit(p.P, X0, aux0, r, i, eps * max(1.0, abs(X0[r, i]))) for r, i in full])
    f0, p0 = f(X0, zero)

    def slope(fp, fm, f_0, h, free):
        """Central difference; where ``free``, the one-sided difference of larger magnitude (the side the limit
        does not clip: the clipped side's is zero)."""
        d = (fp - fm) / (2 * h)
        if np.any(free):
            a, b = (fp - f_0) / h, (f_0 - fm) / h
            d = np.where(free, np.where(np.abs(a) >= np.abs(b), a, b), d)
        return d

    J = np.zeros((len(full), len(full)))
    Jpe = np.zeros((2 * n, len(full)))
    for c, (r, i) in enumerate(full):
        h = eps * max(1.0, abs(X0[r, i]))
        Xp = X0.copy(); Xp[r, i] += h
        Xm = X0.copy(); Xm[r, i] -= h
        (fp, pp), (fm, pm) = f(Xp, zero), f(Xm, zero)
        J[:, c] = slope(fp, fm, f0, h, held | held[c])
        Jpe[:, c] = slope(pp.ravel(), pm.ravel(), p0.ravel(), h, np.full(2 * n, held[c]))
    Bs = np.zeros((len(full), n))
    Dpe = np.zeros((2 * n, n))
    for i in range(n):
        h = 1e-6
        up = zero.copy(); up[i] = h
        um = zero.copy(); um[i] = -h
        (fp, pp), (fm, pm) = f(X0, up), f(X0, um)
        Bs[:, i] = slope(fp, fm, f0, h, held)
        Dpe[:, i] = (pp - pm).ravel() / (2 * h)
    keep = np.nonzero(np.any(J != 0, axis=0) | np.any(J != 0, axis=1) | np.any(Bs != 0, axis=1))[0]
    keep = np.union1d(keep, [k for k, (r, _) in enumerate(full) if r in (DELTA, DW)])
    # a classical (GENCLS) machine's frozen emf is a constant, not a state (it would add a zero eigenvalue)
    frozen = {k for k, (r, i) in enumerate(full) if p.P[P_MODEL, i] == 2.0 and r in (EQ1, ED1, PSIKD, PSIKQ)}
    keep = np.array([k for k in keep if k not in frozen], dtype=int)
    states = [full[k] for k in keep]
    A = J[np.ix_(keep, keep)]
    B = Bs[keep] * p.scale
    Cw = np.zeros((n, len(keep)))
    Cd = np.zeros((n, len(keep)))
    for c, (r, i) in enumerate(states):
        if r == DW:
            Cw[i, c] = 1.0
        elif r == DELTA:
            Cd[i, c] = 1.0
    return DetailedLinearModel(A, B, Cw, Cd, Jpe[:n, keep], Dpe[:n], states, p.scale, Jpe[n:, keep], Dpe[n:],
                               p.P_m0 / p.scale, p.storage.T.copy())


def _on_limit(P, X0, aux0, r, i, h) -> bool:
    """True if state (r, i) perturbed by +-h is clamped back by the simulator's projections (a non-windup limit
    at the equilibrium value; ``aux0``: the equilibrium's algebraic outputs, V_t for V_t-scaled limits)."""
    for sign in (1.0, -1.0):
        X = X0.copy()
        X[r, i] += sign * h
        v = X[r, i]
        project_exciter(X, P, i, aux0)
        project_governor(X, P, i)
        project_ibr(X, P, i)
        if X[r, i] != v:
            return True
    return False


def plant_form(lm: DetailedLinearModel) -> PlantLinear:
    """The plant as plant_server.loop composes it (measured d_omega, P_e and P_m in storage pu)."""
    Cm = np.vstack([lm.C_w, lm.C_pe / lm.scale, lm.C_pm / lm.scale])
    Dm = np.vstack([np.zeros_like(lm.D_pe), lm.D_pe, lm.D_pm])
    return loop.with_converter(PlantLinear(lm.A, lm.B, Cm, Dm, lm.C_d, lm.P_m0), lm.t_conv)


def closed_loop(lm: DetailedLinearModel, sc, L: np.ndarray) -> np.ndarray:
    """The continuous-time loop with the scenario's law (plant_server.loop.continuous)."""
    return loop.continuous(plant_form(lm), loop.continuous_laws_for(sc, L, lm.P_m0))


def sampled_closed_loop(lm: DetailedLinearModel, sc, L: np.ndarray, delay_steps: int = 0) -> np.ndarray:
    """One-period map of the sampled-data loop (ZOH, each law as its code runs; plant_server.loop)."""
    return loop.sampled(plant_form(lm), loop.laws_for(sc, L, lm.P_m0), delay_steps)


def eig_detailed(sc) -> dict:
    """``dess eig`` on the detailed model: the same keys as dess.studies.experiments.eig."""
    from agents.plugins import effective_params
    from plant_server.metrics import controller_fields
    from plant_server.detailed import DetailedPlant
    from topology.for_case import graph_for
    plant = DetailedPlant(sc.replace(fault_bus=None, trip=[], events=[], tf_s=sc.Ts_s))
    lm = linearize(plant)
    L = graph_for(sc, plant.case).laplacian()

    def srt(ev):
        return ev[np.lexsort((ev.imag, ev.real))]
    ev_o = srt(np.linalg.eigvals(lm.A))
    ev_c = srt(np.linalg.eigvals(closed_loop(lm, sc, L)))
    Phi = sampled_closed_loop(lm, sc, L)
    ev_d = np.linalg.eigvals(Phi)
    rho = float(np.max(np.abs(ev_d)))
    tol = 1e-7
    osc = ev_c[(ev_c.imag > 2 * np.pi * 0.1) & (ev_c.imag < 2 * np.pi * 3.0)]
    zeta = (-osc.real / np.abs(osc)) if len(osc) else np.array([np.nan])
    return {"sampled_spectral_radius": rho,
            "sampled_stable": bool(rho < 1 + 1e-9 and sc.controller != "none"),
            "sampled_eigs": [[float(e.real), float(e.imag)] for e in ev_d],
            "Ts_s": sc.Ts_s, "integrator": effective_params(sc).get("integrator", sc.integrator),
            "open": [[float(e.real), float(e.imag)] for e in ev_o],
            "closed": [[float(e.real), float(e.imag)] for e in ev_c],
            "controller": sc.controller, **controller_fields(sc), "topology": sc.topology, "form": "detailed (finite-difference Jacobian)",
            "storage_model": sc.storage_model, "model": "detailed", "machine": sc.machine, "exciter": sc.exciter,
            "pss": plant.pss_type, "n_states": int(lm.A.shape[0]),
            "open_max_real": float(ev_o.real.max()), "closed_max_real": float(ev_c.real.max()),
            "closed_min_damping_0.1_3Hz": float(np.nanmin(zeta)),
            "closed_asymptotically_stable": bool(ev_c.real.max() < -tol),
            "note": "detailed model: open = the plant with its exciters/PSS/governors and no storage control; "
                    "closed = with the storage controller (continuous time, no saturation); a double eigenvalue "
                    "at 0 (common angle, D = 0) keeps max Re at 0 unless the controller removes it"}
