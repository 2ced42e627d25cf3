"""The recorder's acknowledgements to a lockstep plant: at most one per pass of its loop. Two in
one pass (after the statuses of ``flush_every_steps`` steps, then again after its flush timer)
left the hub a fraction of a millisecond apart, and its rate limit on ``recorder/ack`` dropped
the second: a legitimate message counted as a rate-limit drop in a clean run's summary (seen in
one of four lockstep runs with ``--live``)."""
from __future__ import annotations

import fuzz
from dess.log.recorder import RecorderOptions, _Recorder
from dess.runtime import wire

RUN = "ack1"


class _Pub:
    def __init__(self, puts):
        self.puts = puts

    def put(self, payload):
        self.puts.append(wire.decode("ack", payload, run=RUN))

    def undeclare(self):
        pass


class _Session:
    """What the recorder's role uses of a Zenoh session; the acks it puts are kept."""

    def __init__(self):
        self.puts = []

    def declare_publisher(self, key):
        return _Pub(self.puts)

    def declare_subscriber(self, *a, **k):
        return _Pub(self.puts)

    def get(self, *a, **k):
        pass


class _Sample:
    def __init__(self, key, payload):
        self.key_expr, self._p = key, payload

    @property
    def payload(self):
        return self

    def to_bytes(self):
        return self._p


class _OnePass:
    """A stop flag that lets the loop run once."""

    def __init__(self):
        self.n, self.name = 0, ""

    def __bool__(self):
        self.n += 1
        return self.n > 1


def test_one_ack_per_pass(tmp_path, monkeypatch):
    s = _Session()
    stop = _OnePass()
    rec = _Recorder(RecorderOptions(run=RUN, out=tmp_path / "run.mcap", flush_every_steps=10,
                                    stop_after_done=False), {}, s, stop)
    for k in range(12):                  # 12 statuses in one pass: the 10th flushes
        m = {**fuzz.GOOD["status"], "run": RUN, "k": k, "t": k / 30}
        rec.q.put(_Sample(wire.status_key(RUN), wire.encode("status", m)))
    monkeypatch.setattr(rec.rec, "maybe_flush", lambda *a: True)    # and the flush timer is due
    rec._serve()
    assert [a["k"] for a in s.puts] == [11], s.puts       # before: [9, 11], 0.1 ms apart
    rec.rec.close()
