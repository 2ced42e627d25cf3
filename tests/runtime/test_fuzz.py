"""Property-based fuzz of the one decoder: at least 10^5 mutated messages of every kind
(hypothesis draws the mutation recipes, a plain loop produces the volume); whatever the bytes,
decode either rejects with a WireError of a known reason or returns a fully valid message.
The receivers' helpers (intake) and the log tools' index on top of it never raise either."""
import random
import time

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import fuzz
from dess.runtime import intake, wire

RUN = "fz"
PER_KIND = 100_000
RECIPES = 25                                    # hypothesis examples per kind
PER_RECIPE = PER_KIND // RECIPES

recipe = st.tuples(st.lists(st.sampled_from(fuzz.OPS), min_size=0, max_size=3),
                   st.lists(st.sampled_from(fuzz.BYTE_OPS), min_size=1, max_size=4),
                   st.integers(0, 2**32))
totals: dict = {}


def _fuzz_kind(kind):
    @settings(max_examples=RECIPES, deadline=None, database=None,
              suppress_health_check=list(HealthCheck))
    @given(recipe)
    def run(r):
        n = acc = 0
        for p in fuzz.expand(kind, RUN, r, PER_RECIPE):
            acc += fuzz.check_decoded(kind, p, RUN)
            n += 1
        t = totals.setdefault(kind, [0, 0])
        t[0] += n
        t[1] += acc
    run()


def test_decoder_fuzz_every_kind():
    t0 = time.perf_counter()
    for kind in wire.KINDS:
        _fuzz_kind(kind)
    dt = time.perf_counter() - t0
    for kind in wire.KINDS:
        n, acc = totals[kind]
        assert n >= PER_KIND, (kind, n)
        assert 0 < acc < n, (kind, acc, n)           # both paths exercised
    print(f"fuzz: {sum(n for n, _a in totals.values())} messages in {dt:.2f} s")


def test_crafted_keys_and_issue_messages_rejected():
    """The messages of the issue: each one a WireError (counted), none a crash."""
    rej = intake.Rejections()
    burst = fuzz.hostile_burst(RUN, random.Random(1), 3000)
    for key, payload in burst:
        stream = intake.StatusStream(RUN, fuzz.N_STEPS, rej)
        stream.newest = 20
        try:
            kind, _i, msg = wire.decode_key(key, payload, run=RUN, n=fuzz.N_AGENTS)
        except wire.WireError as e:
            rej.add(e.reason, intake.sender_of(key, fuzz.N_AGENTS))
            continue
        if kind == "status":                     # a done in mid-run: not the plant's stream
            assert stream.offer(payload) is None
            continue
        try:
            intake.check_step(msg, 20, fuzz.N_STEPS, 1 / 30)     # k 2^31-1: ahead
        except wire.WireError as e:
            rej.add(e.reason, intake.sender_of(key))
            continue
        raise AssertionError((key, msg))
    d = rej.as_dict()
    assert d["total"] == len(burst)
    assert {"key", "size", "ahead", "id"} <= set(d["by_reason"])
    assert set(d["by_sender"]) <= {"plant", "agent/3", "agent/5", "links", "unknown"}


def test_status_stream_done_only_from_the_stream():
    s = intake.StatusStream(RUN, 5)

    def st_(k, done=False, events=()):
        return wire.encode("status", {**fuzz.GOOD["status"], "run": RUN, "k": k, "t": k / 30,
                                      "done": done, "events": list(events)})
    import msgpack
    assert s.offer(msgpack.packb({"done": True})) is None
    assert s.offer(st_(0))["k"] == 0
    assert s.offer(st_(2, done=True)) is None and not s.done        # done before the end
    assert s.offer(st_(0)) is None                                   # a repeated step
    for k in (1, 2, 3):
        assert s.offer(st_(k))
    assert s.offer(st_(5, done=True)) is None                        # beyond 5 steps
    assert s.offer(st_(4, done=True))["done"] and s.done
    a = intake.StatusStream(RUN, 100)
    assert a.offer(st_(0)) and a.offer(st_(1, done=True, events=["aborted"])) and a.done
    late = intake.StatusStream(RUN, 100)                             # started mid-run
    assert [late.offer(st_(k)) is not None for k in (40, 41, 42, 43)] == [False, False, True, True]
    assert late.rejections.as_dict()["by_reason"] == {"ahead": 2}


def test_check_step():
    m = {"k": 10, "t": 10 / 30}
    assert intake.check_step(m, 9, 100, 1 / 30) is m
    assert intake.check_step(m, -1, 100, 1 / 30) is m                # a first message
    for newest, n, t, why in [(1, 100, 10 / 30, "ahead"), (9, 10, 10 / 30, "ahead"),
                              (9, 100, 5.0, "time")]:
        try:
            intake.check_step({"k": 10, "t": t}, newest, n, 1 / 30)
        except wire.WireError as e:
            assert e.reason == why
        else:
            raise AssertionError((newest, n, t))
