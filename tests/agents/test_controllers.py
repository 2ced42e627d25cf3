"""Controllers and the agent step: eq. (14)-(15) by hand, saturation, PFL, neighbour handling."""
import math

import pytest

from agents.controllers import PFL, ConsensusPI
from agents.core import AgentCore
from dess.config.scenario import Scenario


def _m(i, k, w, Pe=5.0, Pm=5.0):
    return {"i": i, "k": k, "t": k / 30, "d_omega": w, "P_e": Pe, "P_m": Pm}


def test_consensus_pi_by_hand():
    sc = Scenario()
    c = ConsensusPI(sc.k_p, sc.k_i, sc.k_cp, sc.k_ci, sc.Ts_s)
    w, nb = 0.2, [0.1, -0.05]
    e_l, e_d = w, (w - 0.1) + (w + 0.05)
    u0 = c.step(w, nb, 0, 0, 10)
    assert u0 == pytest.approx(-(sc.k_p * e_l + sc.k_cp * e_d))        # z_0 = 0 (forward Euler)
    u1 = c.step(w, nb, 0, 0, 10)
    z1 = sc.Ts_s * (sc.k_i * e_l + sc.k_ci * e_d)
    assert u1 == pytest.approx(-(sc.k_p * e_l + sc.k_cp * e_d + z1))


def test_agent_saturates_at_ten_percent_of_pm():
    sc = Scenario()
    a = AgentCore(1, sc, [8, 9, 10])
    P_s, sat, used = a.step(_m(1, 0, 50.0, Pm=2.5), {8: _m(8, 0, 0.0), 9: None, 10: None}, 0)
    assert sat and P_s == pytest.approx(-0.25)
    assert used == {8: 0, 9: None, 10: None}


def test_local_ignores_neighbours_and_none_is_zero():
    sc = Scenario(controller="local")
    a = AgentCore(1, sc, [8, 9])
    assert a.neighbours == []
    P, _, used = a.step(_m(1, 0, 0.1), {8: _m(8, 0, 5.0)}, 0)
    assert P == pytest.approx(-sc.k_p * 0.1) and used == {}
    n = AgentCore(1, Scenario(controller="none"), [8])
    assert n.step(_m(1, 0, 3.0), {}, 0)[0] == 0.0


def test_pfl_law():
    c = PFL(alpha=1.0, beta=0.5, Ts=0.1)
    assert c.step(0.2, [], P_e=6.0, P_m=5.0, limit=1) == pytest.approx(6.0 - 5.0 - 0.2)
    assert c.step(0.2, [], P_e=6.0, P_m=5.0, limit=1) == pytest.approx(6.0 - 5.0 - 0.2 - 0.5 * 0.02)


def test_held_and_stale_neighbour_values():
    sc = Scenario()
    a = AgentCore(1, sc, [8])
    a.step(_m(1, 0, 0.0), {8: _m(8, 0, 0.3)}, 0)
    _, _, used = a.step(_m(1, 1, 0.0), {8: None}, 1)          # nothing new: hold the last value
    assert used == {8: 0}
    a.step(_m(1, 2, 0.0), {8: _m(8, 2, 0.1)}, 2)
    _, _, used = a.step(_m(1, 3, 0.0), {8: _m(8, 1, 9.9)}, 3)  # out of order: older than held
    assert used == {8: 2} and a.last[8][0] == 2 and a.last[8][1]["d_omega"] == 0.1


def test_nonfinite_command_holds_the_last_output():
    sc = Scenario(controller="pfl")
    a = AgentCore(1, sc, [])
    P, _, _ = a.step(_m(1, 0, 0.0, Pe=math.inf), {}, 0)
    assert P == 0.0 and a.faults == 1                   # nothing valid yet: 0
    P1, _, _ = a.step(_m(1, 1, 0.1, Pe=5.1), {}, 1)
    P2, _, _ = a.step(_m(1, 2, 0.0, Pe=math.nan), {}, 2)
    assert P1 != 0.0 and P2 == P1 and a.faults == 2
