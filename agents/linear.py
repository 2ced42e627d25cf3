"""A controller's discrete-time linear form: one agent's law as a state-space map over its inputs.

    xi_{k+1} = A xi_k + B y_k,    u_k = C xi_k + D y_k,    period dt = Ts

y_k holds the measurements the law is given by AgentCore, in this order: the agent's own
(d_omega rad/s, P_e, P_m in storage pu), then each neighbour's in id order (d_omega, P_e, P_m);
u_k is the unsaturated command (storage pu); xi the law's integrator and memory states. This is
python-control's ``ss(A, B, C, D, dt)`` (``LinearLaw.ss()`` builds one if that package is installed);
a small dataclass here, so that the analysis needs no extra dependency.

The form is found from the code that runs (docs/controllers.md): a law may declare it
(``linear_form(n_neighbours) -> (A, B, C, D)``, or the older gain dict ``linear(n_neighbours)``);
either way it is checked against a finite-difference linearisation of the law's own ``step()``
(the Markov parameters D, CB, CAB, ...: the response of fresh instances to one perturbed sample).
A law that declares nothing gets the minimal realisation of those Markov parameters (Ho-Kalman).
Pure numerics: no plant, no transport, no dess imports beyond this package.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SIGNALS = ("d_omega", "P_e", "P_m")            # the measured signals of one generator, in y's order
GAIN_KEYS = ("d_omega", "d_delta", "P_e", "P_m", "nb_d_omega", "nb_d_delta", "nb_P_e", "nb_P_m")


@dataclass(frozen=True)
class LinearLaw:
    A: np.ndarray            # (nx, nx)
    B: np.ndarray            # (nx, m), m = 3 (1 + n_neighbours)
    C: np.ndarray            # (1, nx)
    D: np.ndarray            # (1, m)
    dt: float                # the sample period Ts, s
    origin: str = "declared"     # "declared" | "gains" (linear()) | "step()" (derived)

    @property
    def n_states(self) -> int:
        return self.A.shape[0]

    @property
    def n_inputs(self) -> int:
        return self.D.shape[1]

    def markov(self, N: int) -> np.ndarray:
        """(N + 1, m): D, CB, CAB, ..., CA^(N-1)B."""
        out = [self.D[0]]
        x = self.B
        for _ in range(N):
            out.append((self.C @ x)[0])
            x = self.A @ x
        return np.array(out)

    def ss(self):
        """The same system as python-control's StateSpace (needs the control package)."""
        import control
        return control.ss(self.A, self.B, self.C, self.D, self.dt)


def input_names(n_neighbours: int) -> list[str]:
    return list(SIGNALS) + [f"neighbour {j + 1} {s}" for j in range(n_neighbours) for s in SIGNALS]


def from_matrices(A, B, C, D, n_inputs: int, dt: float, origin: str = "declared") -> LinearLaw:
    """A LinearLaw from what a law declares (nested lists or arrays); ValueError naming the shape."""
    D = np.atleast_2d(np.asarray(D, dtype=float))
    if D.shape != (1, n_inputs):
        raise ValueError(f"D must be 1 x {n_inputs} (one row over the inputs), got {D.shape[0]} x {D.shape[1]}")
    A = np.asarray(A, dtype=float).reshape(-1)
    nx = int(round(np.sqrt(A.size)))
    if nx * nx != A.size:
        raise ValueError(f"A must be square, got {A.size} numbers")
    A = A.reshape(nx, nx)
    B = np.asarray(B, dtype=float).reshape(nx, n_inputs) if nx else np.zeros((0, n_inputs))
    C = np.asarray(C, dtype=float).reshape(1, nx) if nx else np.zeros((1, 0))
    for name, M in (("A", A), ("B", B), ("C", C), ("D", D)):
        if not np.all(np.isfinite(M)):
            raise ValueError(f"{name} has a value that is not finite")
    return LinearLaw(A, B, C, D, dt, origin)


def from_gains(g: dict, n_neighbours: int, dt: float) -> LinearLaw:
    """The older gain form ``linear(n_neighbours)`` (keys GAIN_KEYS, missing = 0):

        u_i = g_w Δω_i + g_d Δδ_i + g_e ΔP_e,i + g_m ΔP_m,i + Σ_j (h_w Δω_j + h_d Δδ_j + h_e ΔP_e,j + h_m ΔP_m,j)

    with Δδ the forward-Euler integral of the speed the law sees (eq. 16): Δδ_{k+1} = Δδ_k + Ts Δω_k,
    one state for the agent's own and, if h_d != 0, one per neighbour."""
    m = 3 * (1 + n_neighbours)
    D = np.zeros((1, m))
    for s, name in enumerate(SIGNALS):
        D[0, s] = g.get(name, 0.0)
        for j in range(n_neighbours):
            D[0, 3 * (j + 1) + s] = g.get("nb_" + name, 0.0)
    integ = [0] if g.get("d_delta", 0.0) else []
    cgain = [g.get("d_delta", 0.0)] if integ else []
    if g.get("nb_d_delta", 0.0):
        integ += [3 * (j + 1) for j in range(n_neighbours)]
        cgain += [g["nb_d_delta"]] * n_neighbours
    nx = len(integ)
    B = np.zeros((nx, m))
    for r, col in enumerate(integ):
        B[r, col] = dt
    return LinearLaw(np.eye(nx), B, np.array([cgain], dtype=float).reshape(1, nx), D, dt, "gains")


# ------------------------------------------------------------------ from step() itself
def step_markov(fresh, y0: list[float], n_neighbours: int, dt: float, N: int, limit_frac: float,
                agent_id: int = 1, ids: tuple[int, ...] = (), rel_h: float = 1e-6) -> np.ndarray:
    """(N + 1, m) Markov parameters of the law by central finite differences of its ``step()``:
    column c is the response of two fresh instances (``fresh()``) to y0 +- h e_c at sample 0 and
    y0 after, at samples 0..N. The limit a law sees is ``limit_frac |P_m|`` as AgentCore gives it,
    at least 1 pu, so that the derivative is taken below saturation."""
    m = 3 * (1 + n_neighbours)
    ids = tuple(ids) or tuple(j for j in range(1, n_neighbours + 2) if j != agent_id)[:n_neighbours]
    H = np.zeros((N + 1, m))
    for c in range(m):
        h = rel_h * max(1.0, abs(y0[c]))
        runs = []
        for sgn in (1.0, -1.0):
            law = fresh()
            out = []
            for k in range(N + 1):
                y = list(y0)
                if k == 0:
                    y[c] += sgn * h
                own = {"i": agent_id, "k": k, "t": k * dt, "d_omega": y[0], "P_e": y[1], "P_m": y[2],
                       "limit": max(limit_frac * abs(y[2]), 1.0)}
                nb = {j: {"i": j, "k": k, "t": k * dt, "d_omega": y[3 * (n + 1)], "P_e": y[3 * (n + 1) + 1],
                          "P_m": y[3 * (n + 1) + 2]} for n, j in enumerate(ids)}
                u = law.step(own, nb)
                if isinstance(u, bool) or not isinstance(u, (int, float)):
                    raise TypeError(f"step returned {type(u).__name__} {u!r}, not a number")
                out.append(float(u))
            runs.append(out)
        H[:, c] = (np.array(runs[0]) - np.array(runs[1])) / (2 * h)
    return H


def realise(H: np.ndarray, dt: float, rtol: float = 1e-7) -> LinearLaw:
    """The minimal realisation of Markov parameters H = [D, CB, CAB, ...] (Ho-Kalman: SVD of the
    block Hankel matrix). ValueError if the law's memory does not fit in len(H) samples."""
    D = H[:1].copy()
    h = H[1:]
    r = len(h) // 2
    m = H.shape[1]
    if r < 1:
        raise ValueError("too few Markov parameters")
    Hk = np.vstack([np.hstack([h[i + j][None, :] for j in range(r)]) for i in range(r)])
    Hs = np.vstack([np.hstack([h[i + j + 1][None, :] for j in range(r)]) for i in range(r)])
    U, S, Vt = np.linalg.svd(Hk)
    scale = max(float(np.abs(H).max()), 1e-300)
    n = int(np.sum(S > rtol * scale))
    if n == 0:
        return LinearLaw(np.zeros((0, 0)), np.zeros((0, m)), np.zeros((1, 0)), D, dt, "step()")
    if n >= r:
        raise ValueError(f"its memory is longer than {r - 1} samples")
    sq = np.sqrt(S[:n])
    O = U[:, :n] * sq                    # observability matrix
    Q = sq[:, None] * Vt[:n]             # controllability matrix
    A = np.linalg.pinv(O) @ Hs @ np.linalg.pinv(Q)
    return LinearLaw(A, Q[:, :m].copy(), O[:1].copy(), D, dt, "step()")


def disagreement(law: LinearLaw, H: np.ndarray) -> tuple[float, int, int]:
    """(largest relative difference, sample, input) between the law's Markov parameters and H."""
    diff = np.abs(law.markov(len(H) - 1) - H)
    tol = 1.0 + float(np.abs(H).max())
    k, c = np.unravel_index(int(np.argmax(diff)), diff.shape)
    return float(diff[k, c]) / tol, int(k), int(c)
