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
