"""Example controller plug-ins for dess (docs/controllers.md). Imports nothing of dess.

    dess simulate --controller mylaws:PConsensus              # examples/controllers on PYTHONPATH
    dess simulate --controller mylaws:PowerSharing --param k_e=0.5
    dess eig --controller mylaws:FilteredDroop --param T_f=0.2    # linear form derived from step()
"""


class PConsensus:
    """u_i = -(k_p dω_i + k_cp Σ_j (dω_i - dω_j))"""
    uses_neighbours = True                      # subscribe to the graph's neighbours

    def __init__(self, agent_id, Ts, k_p=0.2653, k_cp=0.0796):   # defaults = parameters
        self.k_p, self.k_cp = k_p, k_cp

    def step(self, own, neighbours):            # called once per control period
        w = own["d_omega"]
        e_d = sum(w - m["d_omega"] for m in neighbours.values())
        return -(self.k_p * w + self.k_cp * e_d)  # unsaturated command, pu; dess saturates it

    def linear(self, n_neighbours):             # optional (else derived from step()): gains
        return {"d_omega": -(self.k_p + self.k_cp * n_neighbours), "nb_d_omega": self.k_cp}


class PowerSharing:
    """Local droop plus sharing of the electrical-power imbalance with the neighbours:

        u_i = -k_p dω_i + k_e Σ_j ((P_e,i - P_m,i) - (P_e,j - P_m,j))

    A generator that is braked harder than its neighbours (P_e - P_m larger) injects more, as
    PFL's P_e - P_m term does but relative to the neighbours only (u > 0: the storage injects,
    relieving the machine); the neighbours' P_e and P_m come with their measurements."""
    uses_neighbours = True

    def __init__(self, agent_id, Ts, k_p=0.2653, k_e=0.05):
        self.k_p, self.k_e = k_p, k_e

    def step(self, own, neighbours):
        imb = own["P_e"] - own["P_m"]
        e = sum(imb - (m["P_e"] - m["P_m"]) for m in neighbours.values())
        return -self.k_p * own["d_omega"] + self.k_e * e

    def linear(self, n_neighbours):             # P_m moves with a governor (--model detailed)
        n, k = n_neighbours, self.k_e
        return {"d_omega": -self.k_p, "P_e": k * n, "P_m": -k * n, "nb_P_e": -k, "nb_P_m": k}


class FilteredDroop:
    """A droop on the speed seen through a first-order low-pass filter (time constant T_f, the
    filter discretised by forward Euler), with no linear form declared: dess derives it from step()
    (docs/controllers.md).

        w_f,k+1 = w_f,k + Ts / T_f (dω_k - w_f,k),    u_k = -k_p w_f,k
    """

    def __init__(self, agent_id, Ts, k_p=0.2653, T_f=0.1):
        self.k_p, self.a, self.w_f = k_p, Ts / T_f, 0.0

    def step(self, own, neighbours):
        u = -self.k_p * self.w_f
        self.w_f += self.a * (own["d_omega"] - self.w_f)
        return u


class FilteredDroopDeclared(FilteredDroop):
    """FilteredDroop with its state-space form declared (A, B, C, D over the inputs
    [dω, P_e, P_m] of its own, then per neighbour): xi = w_f."""

    def linear_form(self, n_neighbours):
        return [[1 - self.a]], [[self.a, 0.0, 0.0]], [[-self.k_p]], [[0.0, 0.0, 0.0]]
