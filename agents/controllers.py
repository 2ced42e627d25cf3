"""Storage controllers, sampled every Ts with zero-order hold. Pure: no transport, no plant.

A controller sees only what agent i can know: its own measurement (d_omega_i in rad/s,
P_e,i and P_m,i in pu on the storage base), the neighbour measurements delivered to it, and its
own past (internal state). ``step`` returns the unsaturated command u_i (pu); saturation to the
storage limit is done by :class:`agents.core.AgentCore`. The built-in laws are plug-ins of the
same kind as a user's (``BUILTINS``; agents.plugins, docs/controllers.md).

Discretisation of the integral in eq. (15) (the paper does not say; ``integrator``):
* ``forward`` (default; Simulink's discrete-integrator default, and the exact integral of the
  sampled-and-held error): u_k = -(k_p e_l,k + k_cp e_d,k + z_k), z_{k+1} = z_k + Ts (k_i e_l,k + k_ci e_d,k)
* ``backward``: the integral includes the current sample, z_k = z_{k-1} + Ts (k_i e_l,k + k_ci e_d,k).
The choice matters: with the paper's gains and Ts = 2/60 s the forward form is small-signal
unstable on our linear model (see ``dess eig``: sampled-data spectral radius), the backward one is not.
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass
class ConsensusPI:
    """Eq. (14)-(15): e_l,i = d_omega_i, e_d,i = sum_j (d_omega_i - d_omega_j),
    u_i = -(k_p e_l + k_cp e_d + int(k_i e_l + k_ci e_d)).  ``local`` is k_cp = k_ci = 0.

    Gains: k_p, k_cp in pu/(rad/s); k_i, k_ci in pu/rad (the integral of d_omega is an angle)."""
    k_p: float
    k_i: float
    k_cp: float
    k_ci: float
    Ts: float
    anti_windup: str = "none"     # "clamp": hold the integral while the output is saturated outward
    integrator: str = "forward"   # "forward" | "backward" (see module docstring)
    z: float = 0.0                # integral state (pu)

    def step(self, d_omega: float, neigh: list[float], P_e: float, P_m: float, limit: float,
             low: float | None = None, high: float | None = None) -> float:
        """``low``, ``high``: the plant's present limits (meas P_low, P_high; default -+limit), the
        ones the clamp holds the integral against (a unit at soc_min has high = 0)."""
        lo = -limit if low is None else low
        hi = limit if high is None else high
        e_l = d_omega                                   # eq. (14)
        e_d = len(neigh) * d_omega - sum(neigh)         # eq. (14), neighbours heard from
        dz = self.Ts * (self.k_i * e_l + self.k_ci * e_d)
        pd = self.k_p * e_l + self.k_cp * e_d
        if self.integrator == "backward":
            u = -(pd + self.z + dz)                     # eq. (15), integral up to and with t_k
        else:
            u = -(pd + self.z)                          # eq. (15), integral of the held error
        if self.anti_windup == "clamp" and ((u >= hi and dz < 0) or (u <= lo and dz > 0)):
            if self.integrator == "backward":
                u += dz                                 # do not integrate further into the limit
            dz = 0.0                                    # u = -(...+z): a negative dz pushes u up
        self.z += dz
        return u


@dataclass
class PFL:
    """Parametric feedback linearisation (ref. [5]): P_s,i = P_e,i - P_m,i - alpha d_omega_i - beta Δδ_i.

    Cancels the local power imbalance so that, with the older swing-equation storage model, the
    closed loop is M Δω̇ = -(D + alpha) Δω - beta Δδ. alpha in pu/(rad/s), beta in pu/rad. Reading
    of beta: the linear angle (stiffness) term of that parametric closed loop; the agent forms Δδ
    by integrating its own d_omega (eq. 16) rather than from a PMU angle. With the paper's
    beta = 0 the term vanishes and the controller is the published alpha-only law."""
    alpha: float
    beta: float
    Ts: float
    ddelta: float = 0.0

    def step(self, d_omega: float, neigh: list[float], P_e: float, P_m: float, limit: float) -> float:
        u = P_e - P_m - self.alpha * d_omega - self.beta * self.ddelta
        self.ddelta += self.Ts * d_omega
        return u


@dataclass
class NoControl:
    def step(self, d_omega, neigh, P_e, P_m, limit) -> float:
        return 0.0


# ------------------------------------------------------------------------------ plug-ins
# The built-in laws as plug-ins of the same kind as a user's (agents.plugins, docs/controllers.md):
# __init__(agent_id, Ts, **parameters), step(own, neighbours) -> unsaturated command in pu.
# ``scenario_fields``: parameters whose default is the scenario field of the same name
# (--k-p, --alpha, ...), so the scenario's gain fields keep working; --param overrides them.
def _default(name):
    from dess.config.scenario import Scenario
    return Scenario.__dataclass_fields__[name].default


class Coop:
    """Cooperative consensus PI, eqs. (14)-(15) (ConsensusPI) on the graph's neighbours."""
    uses_neighbours = True
    reads_inputs_only = True      # never keeps or changes own / neighbours: given them uncopied
    scenario_fields = ("k_p", "k_i", "k_cp", "k_ci", "anti_windup", "integrator")

    def __init__(self, agent_id, Ts, k_p=_default("k_p"), k_i=_default("k_i"), k_cp=_default("k_cp"),
                 k_ci=_default("k_ci"), anti_windup=_default("anti_windup"), integrator=_default("integrator")):
        if anti_windup not in ("none", "clamp"):
            raise ValueError(f"anti_windup is none or clamp, got {anti_windup!r}")
        if integrator not in ("forward", "backward"):
            raise ValueError(f"integrator is forward or backward, got {integrator!r}")
        self.law = ConsensusPI(k_p, k_i, k_cp, k_ci, Ts, anti_windup, integrator)

    def step(self, own, neighbours):
        return self.law.step(own["d_omega"], [float(m["d_omega"]) for m in neighbours.values()],
                             own["P_e"], own["P_m"], own["limit"], own.get("P_low"), own.get("P_high"))

    def linear_form(self, n_neighbours):
        """(A, B, C, D) of eq. (14)-(15) as step() computes it, state z, inputs (agents.linear)
        [d_omega, P_e, P_m] own then per neighbour. Clamp inactive (below saturation)."""
        c, m = self.law, 3 * (1 + n_neighbours)
        a, b = [0.0] * m, [0.0] * m        # u = -(a y + z [+ b y]),  z_{k+1} = z_k + b y
        a[0] = c.k_p + c.k_cp * n_neighbours
        b[0] = c.Ts * (c.k_i + c.k_ci * n_neighbours)
        for j in range(n_neighbours):
            a[3 * (j + 1)] = -c.k_cp
            b[3 * (j + 1)] = -c.Ts * c.k_ci
        back = c.integrator == "backward"
        D = [-(x + (z if back else 0.0)) for x, z in zip(a, b)]
        return [[1.0]], [b], [[-1.0]], [D]


class Local(Coop):
    """The local PI: Coop with k_cp = k_ci = 0, no neighbours."""
    uses_neighbours = False
    scenario_fields = ("k_p", "k_i", "anti_windup", "integrator")

    def __init__(self, agent_id, Ts, k_p=_default("k_p"), k_i=_default("k_i"),
                 anti_windup=_default("anti_windup"), integrator=_default("integrator")):
        super().__init__(agent_id, Ts, k_p, k_i, 0.0, 0.0, anti_windup, integrator)


class Pfl:
    """Parametric feedback linearisation (PFL)."""
    uses_neighbours = False
    reads_inputs_only = True
    scenario_fields = ("alpha", "beta")

    def __init__(self, agent_id, Ts, alpha=_default("alpha"), beta=_default("beta")):
        self.law = PFL(alpha, beta, Ts)

    def step(self, own, neighbours):
        return self.law.step(own["d_omega"], [], own["P_e"], own["P_m"], own["limit"])

    def linear_form(self, n_neighbours):
        """u = P_e - P_m - alpha d_omega - beta Δδ, Δδ_{k+1} = Δδ_k + Ts d_omega: the state only
        where beta != 0 (with beta = 0 it is never read)."""
        c = self.law
        D = [[-c.alpha, 1.0, -1.0]]
        if c.beta == 0:
            return [], [], [], D
        return [[1.0]], [[c.Ts, 0.0, 0.0]], [[-c.beta]], D


class Off:
    """No storage control (P_s = 0)."""
    uses_neighbours = False
    reads_inputs_only = True

    def __init__(self, agent_id, Ts):
        pass

    def step(self, own, neighbours):
        return 0.0

    def linear_form(self, n_neighbours):
        return [], [], [], [[0.0] * 3 * (1 + n_neighbours)]


class Pss(Off):
    """No storage control; the MB-PSS in the plant's exciter acts (--model detailed)."""


# the built-in laws, by the names dess.config.scenario.CONTROLLERS declares for the scenario's
# checks (config cannot import the laws): tests/agents/test_plugins.py keeps the two the same
BUILTINS = {"none": Off, "local": Local, "coop": Coop, "pfl": Pfl, "pss": Pss}
