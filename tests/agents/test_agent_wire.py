"""The agent process's prepared wire paths (issue 27) write and read what ``dess.runtime.wire``
writes and reads."""
from __future__ import annotations

import numpy as np
import pytest

from dess.runtime import wire


class _Session:
    """Enough of a Zenoh session for Agent.__init__ (nothing is sent)."""

    def __getattr__(self, name):
        return lambda *a, **k: _Session()


def _agent(i=9):
    from agents.agent import Agent, AgentOptions
    from dess.config.scenario import Scenario
    return Agent(i, Scenario(), AgentOptions(run="r27"), session=_Session())


@pytest.mark.parametrize("P_s,saturated,own_k", [
    (0.0123, False, 7), (-0.25, True, None), (-0.0, False, 7),
    (np.float64(0.5), np.bool_(True), 7),            # numpy values: through wire.encode
    (1, False, 7),                                   # an int from a user's law: coerced
])
def test_setpoint_bytes_are_wire_encode_s(P_s, saturated, own_k):
    a = _agent()
    a.rejections.total, a.core.faults = 3, 1
    used = {j: (6 if j % 2 else None) for j in a.core.neighbours}
    got = a._setpoint_bytes(7, 7 / 30, P_s, saturated, used, own_k)
    want = wire.encode("setpoint", {"run": "r27", "k": 7, "t": 7 / 30, "i": 9, "P_s": P_s,
                                    "saturated": saturated, "rejected": 3, "faults": 1,
                                    "used": {**used, 9: own_k}})
    assert got == want
    assert wire.decode("setpoint", got, run="r27", n=10)["used"]["9"] == own_k


def test_meas_decoder_is_the_run_s():
    a = _agent()
    good = wire.encode("meas", {"run": "r27", "k": 1, "t": 1 / 30, "i": 9, "d_omega": 0.1,
                                "P_e": 1.0, "P_m": 1.0})
    assert a._decode_meas(good) == wire.decode("meas", good, run="r27", n=10)
    for bad in (wire.encode("meas", {"run": "other", "k": 1, "t": 0.0, "i": 9, "d_omega": 0.1,
                                     "P_e": 1.0, "P_m": 1.0}),
                wire.encode("meas", {"run": "r27", "k": 1, "t": 0.0, "i": 11, "d_omega": 0.1,
                                     "P_e": 1.0, "P_m": 1.0})):
        with pytest.raises(wire.WireError):
            a._decode_meas(bad)


class _Recording:
    """A Zenoh session that keeps each subscriber's handler by key and each put."""

    def __init__(self):
        self.handlers, self.puts = {}, []

    def declare_subscriber(self, key, handler, **_k):
        self.handlers[str(key)] = handler
        return _Session()

    def declare_publisher(self, key, **_k):
        rec = self

        class _Pub:
            def put(self, payload):
                rec.puts.append((str(key), payload))
        return _Pub()

    def __getattr__(self, name):
        return lambda *a, **k: _Session()


class _Sample:
    def __init__(self, key, payload):
        self.key_expr, self.payload = key, type("Z", (), {"to_bytes": lambda s: payload})()


def test_a_neighbours_sample_does_not_wake_the_loop_its_own_does(monkeypatch):
    """Issue 27: each neighbour's measurements go into a queue of their own (the loop waits on
    it only while its own meas(k) waits for that neighbour); the own ones into the loop's."""
    import zenoh

    from agents.agent import Agent, AgentOptions
    from dess.config.scenario import Scenario
    monkeypatch.setattr(zenoh.handlers, "Callback", lambda f, indirect=True: f)
    s = _Recording()
    a = Agent(9, Scenario(), AgentOptions(run="r27"), session=s)

    def meas(j, k=0):
        key = wire.meas_key("r27", j)
        return key, _Sample(key, wire.encode("meas", {"run": "r27", "k": k, "t": k / 30, "i": j,
                                                     "d_omega": 0.01 * j, "P_e": 1.0,
                                                     "P_m": 1.0}))
    nb = a.neighbours
    for j in nb:                                      # the neighbours' meas(0) first
        key, smp = meas(j)
        s.handlers[key](smp)
    assert a.q.empty() and all(a.nq[j].qsize() == 1 for j in nb)
    key, smp = meas(9)
    s.handlers[key](smp)
    assert a.q.qsize() == 1
    a._take_all(0.0)                                  # own first, then each neighbour's
    assert a.q.empty() and all(a.nq[j].empty() for j in nb) and a._ready()
    a._compute()
    (key, payload), = s.puts
    sp = wire.decode("setpoint", payload, run="r27", n=10)
    assert key == wire.setpoint_key("r27", 9) and sp["k"] == 0
    assert sp["used"] == {str(j): 0 for j in [*nb, 9]}    # every neighbour's meas(0) went in
    assert a.rejected == 0
