"""The plant's setpoint gate alone (no Zenoh, no clock): misses, late and duplicate setpoints,
failsafe after N misses (hold / zero), presence."""
import numpy as np

from plant_server.gate import SetpointGate


def _sp(k, P):
    return {"k": k, "P_s": P}


def _gate(**kw):
    g = SetpointGate([1, 2, 3], Ts_s=0.1, **kw)
    for i in (1, 2, 3):
        g.presence(i, True, 0.0)
    return g


def test_on_time_setpoints_are_applied():
    g = _gate()
    g.begin(0)
    assert g.pending() == [1, 2, 3]
    assert g.offer(1, _sp(0, 0.5), 0.0) == "ok"
    assert g.offer(2, _sp(0, -0.5), 0.0) == "ok"
    assert g.pending() == [3]
    assert g.offer(3, _sp(0, 1.0), 0.0) == "ok"
    assert g.complete()
    assert np.array_equal(g.apply(0.0), [0.5, -0.5, 1.0])
    assert (g.misses, g.used) == (0, 3)


def test_duplicate_late_future():
    g = _gate()
    g.begin(5)
    assert g.offer(1, _sp(5, 0.1), 0.0) == "ok"
    assert g.offer(1, _sp(5, 0.9), 0.0) == "duplicate"
    assert g.offer(2, _sp(4, 0.2), 0.0) == "late"
    assert g.offer(3, _sp(6, 0.3), 0.0) == "future"
    P = g.apply(0.0)
    assert P[0] == 0.1 and P[1] == 0.0 and P[2] == 0.0      # the missing ones hold (0 so far)
    assert (g.duplicates, g.late, g.late_by[2], g.misses, g.miss_by) == (
        1, 1, 1, 2, {1: 0, 2: 1, 3: 1})


def _miss(g, k, wall):
    g.begin(k)
    g.offer(1, _sp(k, 0.4), wall)
    return g.apply(wall)


def test_failsafe_hold_after_n_misses_and_recovery():
    warned = []
    g = _gate(failsafe="hold", failsafe_after=2, warn=lambda kind, msg: warned.append(kind))
    g.begin(0)
    for i in (1, 2, 3):
        g.offer(i, _sp(0, 0.7), 0.0)
    g.apply(0.0)
    _miss(g, 1, 1.0)
    assert g.failsafe_set == set()
    P = _miss(g, 2, 2.0)
    assert g.failsafe_set == {2, 3} and warned.count("failsafe") == 2
    assert P[1] == 0.7 and P[2] == 0.7                       # hold the last value
    assert g.pending() == []                                 # 2, 3: not waited for any more
    g.begin(3)
    assert g.pending() == [1]
    g.offer(2, _sp(3, 0.2), 3.0)                             # back on time
    P = g.apply(3.0)
    assert g.failsafe_set == {3} and P[1] == 0.2
    assert [e["event"] for e in g.events] == ["failsafe-hold", "failsafe-hold", "responding"]
    assert g.events[-1] == {"event": "responding", "i": 2, "k": 3, "t": 3 * 0.1, "wall_s": 3.0}


def test_failsafe_zero_and_late_setpoint_ends_it():
    g = _gate(failsafe="zero", failsafe_after=1)
    g.begin(0)
    for i in (1, 2, 3):
        g.offer(i, _sp(0, 0.7), 0.0)
    g.apply(0.0)
    P = _miss(g, 1, 1.0)
    assert g.failsafe_set == {2, 3} and P[1] == 0.0 and P[2] == 0.0
    g.begin(2)
    assert g.offer(3, _sp(1, 0.5), 2.0) == "late"            # late, but alive: waited again
    assert g.failsafe_set == {2} and g.pending() == [1, 3]


def test_presence_died_and_rejoined():
    g = _gate()
    g.begin(4)
    g.presence(2, False, 1.5)
    assert g.dead() == [2] and g.pending() == [1, 3]
    g.presence(2, True, 2.5)
    assert g.dead() == [] and g.pending() == [1, 2, 3]
    assert [(e["event"], e["i"], e["k"], e["wall_s"]) for e in g.events] == [
        ("died", 2, 4, 1.5), ("rejoined", 2, 4, 2.5)]


def test_a_retired_agent_is_not_waited_for_and_what_it_sends_is_not_used():
    """A generator out of service (gen_trip): its agent is not pending, a setpoint it still sends
    (an external agent that ignores meas.out) neither completes the step nor is applied."""
    from plant_server.gate import SetpointGate
    g = SetpointGate([1, 2, 3], 0.1)
    for i in (1, 2, 3):
        g.presence(i, True, 0.0)
    g.begin(0)
    g.retire(2, 0.0)
    assert g.pending() == [1, 3]
    assert g.offer(2, {"k": 0, "P_s": 0.5}, 0.0) == "out"
    g.offer(1, {"k": 0, "P_s": 0.1}, 0.0)
    assert not g.complete()
    g.offer(3, {"k": 0, "P_s": 0.3}, 0.0)
    assert g.complete()
    P = g.apply(0.0)
    assert list(P) == [0.1, 0.0, 0.3] and g.misses == 0
