"""docs/protocol.md "The built-in laws, bit for bit", written out here as the page says, equals the
built-in controllers' step() bit for bit over random inputs (saturation and clamping often active)."""
import random
import struct

import pytest

from agents.controllers import Coop, Local, Pfl

TS = 2 / 60


def _bits(x: float) -> bytes:
    return struct.pack("<d", x)


class DocCoop:                      # the page's pseudo-code, line for line
    def __init__(self, k_p, k_i, k_cp, k_ci, anti_windup, integrator):
        self.k_p, self.k_i, self.k_cp, self.k_ci = k_p, k_i, k_cp, k_ci
        self.anti_windup, self.integrator, self.z = anti_windup, integrator, 0.0

    def step(self, w, nb, L):
        e_l = w
        S = 0
        for x in nb:
            S = S + x
        e_d = len(nb) * w - S
        dz = TS * (self.k_i * e_l + self.k_ci * e_d)
        pd = self.k_p * e_l + self.k_cp * e_d
        u = -(pd + self.z) if self.integrator == "forward" else -((pd + self.z) + dz)
        if self.anti_windup == "clamp" and ((u >= L and dz < 0) or (u <= -L and dz > 0)):
            if self.integrator == "backward":
                u = u + dz
            dz = 0.0
        self.z = self.z + dz
        return u


@pytest.mark.parametrize("anti_windup", ["none", "clamp"])
@pytest.mark.parametrize("integrator", ["forward", "backward"])
@pytest.mark.parametrize("law", ["coop", "local", "pfl"])
def test_doc_equations_equal_the_builtin_laws(law, integrator, anti_windup):
    rng = random.Random(f"{law}{integrator}{anti_windup}")
    g = dict(k_p=0.2653, k_i=3.1, k_cp=0.0796, k_ci=1.7)
    if law == "coop":
        ours = Coop(1, TS, anti_windup=anti_windup, integrator=integrator, **g)
        doc = DocCoop(anti_windup=anti_windup, integrator=integrator, **g)
    elif law == "local":
        ours = Local(1, TS, g["k_p"], g["k_i"], anti_windup=anti_windup, integrator=integrator)
        doc = DocCoop(g["k_p"], g["k_i"], 0.0, 0.0, anti_windup, integrator)
    else:
        ours, alpha, beta, ddelta = Pfl(1, TS, alpha=0.9, beta=0.3), 0.9, 0.3, 0.0
    clips = 0
    for k in range(400):
        w = rng.uniform(-2, 2) * (1 if k % 50 < 25 else 0.01)
        P_e, P_m = rng.uniform(0, 9), rng.uniform(0, 9)
        L = 0.1 * abs(P_m)
        nb = {j: {"d_omega": rng.uniform(-2, 2)} for j in sorted(rng.sample(range(1, 11), rng.randint(0, 3)))}
        u = ours.step({"d_omega": w, "P_e": P_e, "P_m": P_m, "limit": L}, nb if law == "coop" else {})
        if law == "pfl":
            ref = ((P_e - P_m) - alpha * w) - beta * ddelta
            ddelta = ddelta + TS * w
        else:
            ref = doc.step(w, [m["d_omega"] for m in nb.values()] if law == "coop" else [], L)
        assert _bits(u) == _bits(ref), k
        clips += abs(u) > L
    assert clips > 50                       # the limit (and with it the clamp) is exercised
