"""A resilient consensus law for dess (docs/controllers.md, docs/threat_model.md). Imports nothing of dess.

    PYTHONPATH=examples/controllers dess simulate --controller resilient:WMSRConsensus --param f=1

``WMSRConsensus`` is the paper's consensus PI, eqs. (14)-(15) (dess's ``coop``: the same gains,
forward-Euler integral, clamp anti-windup), with the neighbour speeds first passed through the
W-MSR filter (weighted mean-subsequence-reduced; LeBlanc, Zhang, Koutsoukos, Sundaram, "Resilient
asymptotic consensus in robust networks", IEEE JSAC 31(4), 2013, Algorithm 1): of the neighbour
values *larger* than the agent's own speed it discards the f largest (all of them if fewer than
f), of those *smaller* the f smallest (likewise); values equal to its own are kept. The consensus
error is then taken over the values kept R_i:

    e_d,i = sum_{j in R_i} (dω_i - dω_j)                                      (eq. 14 on R_i)
    u_i = -(k_p dω_i + k_cp e_d,i + z_i),  z_{k+1} = z_k + Ts (k_i dω_i + k_ci e_d,i)   (eq. 15)

What it assumes: at most f of each agent's neighbours lie (an f-local adversary) and the graph is
(2f + 1)-robust (LeBlanc et al., Theorem 2): every agent keeps enough truthful neighbours that a
liar can pull it no further than the truthful values already span. The paper's 10-agent graph is
not 3-robust (agents 2, 3, 5, 7, 8, 9 have two neighbours; with f = 1 each can discard both):
there the guarantee does not hold and the filter only bounds what one liar can do per step.

What it gives up when nothing is attacked: the consensus term sees fewer neighbours (up to 2f
fewer), and at consensus a lone deviating neighbour is discarded whatever its sign, so the law's
linear form (one input perturbed alone, what dess's analysis and check measure) is the local PI
plus k_cp (n - f)^+ on the agent's own speed, with no neighbour term (f >= 1): the coupling the
cooperative law relies on around the operating point is gone (docs/threat_model.md measures the
CCT this costs).
"""

import math


def wmsr(own, values, f):
    """The neighbour values W-MSR keeps: drops the f largest of those above ``own`` and the f
    smallest of those below (all of them when there are fewer), keeps those equal to it."""
    above = sorted(v for v in values if v > own)
    below = sorted(v for v in values if v < own)
    same = [v for v in values if v == own]
    return below[min(f, len(below)):] + same + above[:max(0, len(above) - f)]


class WMSRConsensus:
    """The consensus PI of eqs. (14)-(15) on the W-MSR-filtered neighbour speeds."""
    uses_neighbours = True
    reads_inputs_only = True

    def __init__(self, agent_id, Ts, k_p=100.0 / (2 * math.pi * 60), k_i=3.0,
                 k_cp=30.0 / (2 * math.pi * 60), k_ci=15.0, f=1, anti_windup="clamp"):
        if anti_windup not in ("none", "clamp"):
            raise ValueError(f"anti_windup is none or clamp, got {anti_windup!r}")
        if int(f) != f or f < 0:
            raise ValueError(f"f is a whole number >= 0, got {f!r}")
        self.k_p, self.k_i, self.k_cp, self.k_ci, self.Ts = k_p, k_i, k_cp, k_ci, Ts
        self.f, self.anti_windup, self.z = int(f), anti_windup, 0.0

    def step(self, own, neighbours):
        w = own["d_omega"]
        kept = wmsr(w, [float(m["d_omega"]) for m in neighbours.values()], self.f)
        e_d = len(kept) * w - sum(kept)                                # eq. (14) on R_i
        dz = self.Ts * (self.k_i * w + self.k_ci * e_d)
        u = -(self.k_p * w + self.k_cp * e_d + self.z)                 # eq. (15), forward
        lim = own["limit"]
        if self.anti_windup == "clamp" and ((u >= lim and dz < 0) or (u <= -lim and dz > 0)):
            dz = 0.0
        self.z += dz
        return u

    def linear_form(self, n_neighbours):
        """(A, B, C, D) at consensus, one input perturbed alone: a neighbour's deviation is
        discarded when f >= 1 (it is the one value above or below), the own deviation leaves all
        n neighbours on one side, f of them discarded: e_d = (n - f)^+ dω_i. f = 0: coop's form.
        State z."""
        m = 3 * (1 + n_neighbours)
        kept = max(0, n_neighbours - self.f)
        B = [0.0] * m
        D = [0.0] * m
        B[0] = self.Ts * (self.k_i + self.k_ci * kept)
        D[0] = -(self.k_p + self.k_cp * kept)
        if self.f == 0:
            for j in range(n_neighbours):
                B[3 * (j + 1)] = -self.Ts * self.k_ci
                D[3 * (j + 1)] = self.k_cp
        return [[1.0]], [B], [[-1.0]], [D]
