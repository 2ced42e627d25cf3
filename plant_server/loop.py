"""The closed loop of a linearised plant, the neighbour links' delay and the agents' laws, composed
generically (``dess eig``, the delay margin of ``dess sweep delay``).

The plant (classical, plant_server.linear, or detailed, plant_server.detailed.linear) gives

    dx/dt = A x + B u      (u = the storage setpoints, storage pu)
    m = Cm x + Dm u        (m = [d_omega (n); P_e (n); P_m (n)], rad/s and storage pu: what is measured)
    Δδ = Cd x              (the machines' angles, eq. 16)

and each agent i its law's discrete-time form (agents.linear.LinearLaw, over its own and its
neighbours' rows of m) as the code that runs computes it (agents.plugins.linear_law). Nothing here
knows which law it is.

Sampled loop (period Ts, ZOH), as the simulator runs it: at t_k the plant is measured with the
previous setpoint u_{k-1} still applied (m_k = Cm x_k + Dm u_{k-1}), the agents compute u_k from
their own m_k and their neighbours' m_{k-d} (d periods of delay on every neighbour link), and u_k is
held over [t_k, t_{k+1}). State [x; xi; u_{k-1} (if Dm is read); m_{k-1} .. m_{k-d} (the rows read)].

Continuous loop (eqs. 17-20): the law as Ts -> 0 (its form taken at Ts/10^4, CONTINUOUS_TS_FACTOR,
so that a term such as the backward integral's Ts k_i e drops out as it does in eq. 15 before it is
discretised), its states read as integrals: xi' = (A_xi - I)/Ts xi + B_xi/Ts y. Where every law state
integrates speeds only, it is the integral of the machine's own Δω, i.e. its angle (eq. 16), and no
state is added (coop gives eq. 17 exactly, PFL its Δδ term); otherwise the law's states are kept.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from agents.plugins import linear_law


@dataclass
class PlantLinear:
    A: np.ndarray          # (nx, nx)
    B: np.ndarray          # (nx, n), storage pu
    Cm: np.ndarray         # (3n, nx)
    Dm: np.ndarray         # (3n, n)
    Cd: np.ndarray         # (n, nx)
    P_m0: np.ndarray       # (n,) storage pu: the laws' operating point

    @property
    def n(self) -> int:
        return self.B.shape[1]


def with_converter(pl: PlantLinear, T) -> PlantLinear:
    """The plant seen through the storage converters (plant_server.storage): a first-order lag per
    unit with T_i > 0 from setpoint u_i to delivered power p_i, dp_i/dt = (u_i - p_i)/T_i, one state
    each (the ramp limit and the state-of-charge bounds are not linear: not here). The grid's input
    and the measurement's direct term then act on p; units with T_i = 0 keep u_i directly. T None or
    all 0: ``pl`` itself (the paper's instant storage)."""
    if T is None:
        return pl
    T = np.asarray(T, float)
    lag = np.nonzero(T > 0)[0]
    if not len(lag):
        return pl
    n, nx, q = pl.n, pl.A.shape[0], len(lag)
    inst = np.setdiff1d(np.arange(n), lag)
    A = np.zeros((nx + q, nx + q))
    A[:nx, :nx] = pl.A
    A[:nx, nx:] = pl.B[:, lag]
    A[nx:, nx:] = np.diag(-1.0 / T[lag])
    B = np.zeros((nx + q, n))
    B[:nx, inst] = pl.B[:, inst]
    B[nx + np.arange(q), lag] = 1.0 / T[lag]
    Cm = np.hstack([pl.Cm, pl.Dm[:, lag]])
    Dm = pl.Dm.copy()
    Dm[:, lag] = 0.0
    Cd = np.hstack([pl.Cd, np.zeros((n, q))])
    return PlantLinear(A, B, Cm, Dm, Cd, pl.P_m0)


@dataclass
class Laws:
    """The agents' laws stacked: xi+ = A xi + B y, u = C xi + D y with y = Sown m_k + Snb m_{k-d}."""
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    Sown: np.ndarray       # (Σ m_i, 3n)
    Snb: np.ndarray        # (Σ m_i, 3n)
    Ts: float
    origin: str


def neighbours_of(L: np.ndarray) -> list[list[int]]:
    """Per agent index i, the agent ids (1-based) it receives (nonzero off-diagonal of L's row)."""
    n = len(L)
    return [[j + 1 for j in range(n) if j != i and abs(L[i, j]) > 0] for i in range(n)]


def laws_for(sc, L: np.ndarray, P_m0) -> Laws:
    """Every agent's LinearLaw (agent ids 1..n, neighbours from L's adjacency), stacked."""
    n = len(L)
    nbrs = neighbours_of(L)
    pm = {i + 1: float(P_m0[i]) for i in range(n)}
    laws = [linear_law(sc, i + 1, nbrs[i], pm) for i in range(n)]
    nxs = [l.n_states for l in laws]
    ms = [l.n_inputs for l in laws]
    NX, M = sum(nxs), sum(ms)
    A, B, C, D = np.zeros((NX, NX)), np.zeros((NX, M)), np.zeros((n, NX)), np.zeros((n, M))
    Sown, Snb = np.zeros((M, 3 * n)), np.zeros((M, 3 * n))
    r = c = 0
    for i, l in enumerate(laws):
        A[r:r + nxs[i], r:r + nxs[i]] = l.A
        B[r:r + nxs[i], c:c + ms[i]] = l.B
        C[i, r:r + nxs[i]] = l.C[0]
        D[i, c:c + ms[i]] = l.D[0]
        used = nbrs[i][: ms[i] // 3 - 1]            # [] for a law that uses no neighbours
        for s in range(3):
            Sown[c + s, s * n + i] = 1.0
            for q, j in enumerate(used):
                Snb[c + 3 * (q + 1) + s, s * n + j - 1] = 1.0
        r += nxs[i]
        c += ms[i]
    return Laws(A, B, C, D, Sown, Snb, sc.Ts_s, laws[0].origin if laws else "declared")


CONTINUOUS_TS_FACTOR = 1e-4


def continuous_laws_for(sc, L: np.ndarray, P_m0) -> Laws:
    """laws_for at Ts * CONTINUOUS_TS_FACTOR: the laws for the continuous loop."""
    return laws_for(dataclasses.replace(sc, Ts_s=sc.Ts_s * CONTINUOUS_TS_FACTOR), L, P_m0)


def _nonzero_cols(*Ms, tol=0.0) -> np.ndarray:
    return np.nonzero(np.any(np.abs(np.vstack(Ms)) > tol, axis=0))[0]


def zoh(A: np.ndarray, B: np.ndarray, Ts: float):
    """Zero-order-hold discretisation (A_d, B_d) over one period."""
    from scipy.linalg import expm
    nx, nu = B.shape
    Mx = np.zeros((nx + nu, nx + nu))
    Mx[:nx, :nx] = A * Ts
    Mx[:nx, nx:] = B * Ts
    E = expm(Mx)
    return E[:nx, :nx], E[:nx, nx:]


def sampled(pl: PlantLinear, laws: Laws, delay_steps: int = 0, discrete=None) -> np.ndarray:
    """The one-period map Φ of the sampled-data loop (module docstring); ``discrete``: (A_d, B_d)
    if already computed."""
    n, nx, d = pl.n, pl.A.shape[0], int(delay_steps)
    Ad, Bd = discrete if discrete is not None else zoh(pl.A, pl.B, laws.Ts)
    Bo, Do = laws.B @ laws.Sown, laws.D @ laws.Sown          # own m_k -> xi+, u
    Bn, Dn = laws.B @ laws.Snb, laws.D @ laws.Snb            # neighbours' m_{k-d} -> xi+, u
    idx = _nonzero_cols(Bn, Dn)                              # the rows of m a neighbour link carries
    read = np.union1d(_nonzero_cols(Bo, Do), idx)
    need_u = bool(np.any(pl.Dm[read] != 0))
    nxi, r = laws.A.shape[0], len(idx)
    ox, oxi, ou = 0, nx, nx + nxi
    oreg = ou + (n if need_u else 0)
    nz = oreg + d * r
    M = np.zeros((3 * n, nz))                                # m_k as a map of the loop state
    M[:, ox:nx] = pl.Cm
    if need_u:
        M[:, ou:ou + n] = pl.Dm
    if d == 0:
        Mn = M[idx]
    else:
        Mn = np.zeros((r, nz))
        Mn[:, oreg + (d - 1) * r:oreg + d * r] = np.eye(r)
    K = Do @ M + Dn[:, idx] @ Mn                             # u_k = K z
    K[:, oxi:ou] += laws.C
    Phi = np.zeros((nz, nz))
    Phi[:nx, :nx] = Ad
    Phi[:nx] += Bd @ K
    Phi[oxi:ou] = Bo @ M + Bn[:, idx] @ Mn
    Phi[oxi:ou, oxi:ou] += laws.A
    if need_u:
        Phi[ou:ou + n] = K
    if d > 0:                                                # shift register of what the links carry
        Phi[oreg:oreg + r] = M[idx]
        for q in range(1, d):
            Phi[oreg + q * r:oreg + (q + 1) * r, oreg + (q - 1) * r:oreg + q * r] = np.eye(r)
    return Phi


def continuous(pl: PlantLinear, laws: Laws, tol: float = 1e-9) -> np.ndarray:
    """A_c of the continuous-time loop (module docstring), no delay."""
    n, nx = pl.n, pl.A.shape[0]
    S = laws.Sown + laws.Snb
    Dy, By = laws.D @ S, laws.B @ S                          # on m
    Ac = (laws.A - np.eye(laws.A.shape[0])) / laws.Ts
    Bc = By / laws.Ts
    G = Dy @ pl.Dm                                           # u = F x + G u (+ C xi)
    inv = np.linalg.inv(np.eye(n) - G)
    speeds_only = np.all(np.abs(Bc[:, n:]) <= tol * (1 + np.abs(Bc).max(initial=0.0)))
    if np.all(np.abs(Ac) <= tol) and speeds_only:
        # xi = Bc_w ∫Δω = Bc_w Δδ (eq. 16): u = (Dy Cm + C Bc_w Cd) x + G u
        F = Dy @ pl.Cm + laws.C @ Bc[:, :n] @ pl.Cd
        return pl.A + pl.B @ inv @ F
    nxi = laws.A.shape[0]
    Fx, Fxi = inv @ Dy @ pl.Cm, inv @ laws.C                 # u = Fx x + Fxi xi
    top = np.hstack([pl.A + pl.B @ Fx, pl.B @ Fxi])
    mx = pl.Cm + pl.Dm @ Fx                                  # m = mx x + mxi xi
    mxi = pl.Dm @ Fxi
    bot = np.hstack([Bc @ mx, Ac + Bc @ mxi])
    return np.vstack([top, bot]) if nxi else top


def spectral_radius(Phi: np.ndarray) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(Phi)))) if Phi.size else 0.0


def delay_margin(pl: PlantLinear, laws: Laws, d_max: int = 30, tol: float = 1e-9) -> dict:
    """The sampled loop's spectral radius for d = 0..d_max periods of delay on every neighbour link,
    and the margin: the largest d of the first run of non-growing d from 0 (None: growing without
    delay); ``beyond``: no d tried makes it grow (the margin is beyond the largest delay tried)."""
    disc = zoh(pl.A, pl.B, laws.Ts)
    rhos = [spectral_radius(sampled(pl, laws, d, disc)) for d in range(d_max + 1)]
    m = None
    for d, r in enumerate(rhos):
        if r > 1 + tol:
            break
        m = d
    return {"periods": m, "beyond": m == d_max, "rhos": rhos,
            "ok": [d for d, r in enumerate(rhos) if r <= 1 + tol]}
