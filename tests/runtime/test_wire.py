"""dess.runtime.wire: keys, schemas, encode/decode round trips and rejection of bad messages."""
import math

import msgpack
import numpy as np
import pytest

from dess.runtime import wire
from dess.runtime.wire import WireError

RUN = "r1"

GOOD = {
    "meas": {"run": RUN, "k": 3, "t": 0.1, "i": 4, "d_omega": -0.25, "P_e": 6.32, "P_m": 6.5},
    "setpoint": {"run": RUN, "k": 3, "t": 0.1, "i": 4, "P_s": 0.0123, "saturated": False},
    "used": {"run": RUN, "k": 3, "t": 0.1, "i": 4, "used": {"3": 3, "5": None}},
    "status": {"run": RUN, "k": 3, "t": 0.1, "misses": 0, "clips": 2, "done": False,
               "events": ["fault bus 17"], "dead": [7], "failsafe": [], "mode": "lockstep"},
    "links": {"run": RUN, "k": 0, "t": 0.0, "changes": [{"src": 1, "dst": 2, "drop": 0.5}]},
    "config": {"run": RUN, "k": 0, "t": 0.0,
               "scenario": {"controller": "coop", "trip": [[16, 17]], "links_file": None,
                            "Ts_s": 2 / 60},
               "options": {"mode": "lockstep", "agents": list(range(1, 11))},
               "versions": {"dess": "0.1"}},
    "event": {"run": RUN, "k": 30, "t": 1.0, "kind": "gen_trip", "at_s": 1.0, "text": "generator 4 tripped",
              "entry": {"kind": "gen_trip", "t_s": 1.0, "gen": 4}},
    "ack": {"run": RUN, "k": 29, "t": 29 / 30, "messages": 612},
}
GOOD_STATUS_ANGLES = {**GOOD["status"], "delta": [0.1 * j for j in range(10)],
                      "d_omega": [-0.01] * 10, "spread_max": 0.95, "d_omega_max": 0.02}


def test_keys():
    assert wire.meas_key(RUN, 3) == "dess/r1/gen/3/meas"
    assert wire.setpoint_key(RUN, 3) == "dess/r1/agent/3/setpoint"
    assert wire.used_key(RUN, 3) == "dess/r1/agent/3/used"
    assert wire.status_key(RUN) == "dess/r1/plant/status"
    assert wire.links_key(RUN) == "dess/r1/ctl/links"
    assert wire.alive_key(RUN, "agent/3") == "dess/r1/alive/agent/3"
    assert wire.all_keys(RUN) == "dess/r1/**"
    assert wire.kind_of(wire.meas_key(RUN, 10)) == "meas"
    assert wire.kind_of(wire.setpoint_key(RUN, 1)) == "setpoint"
    assert wire.kind_of(wire.used_key(RUN, 1)) == "used"
    assert wire.kind_of(wire.status_key(RUN)) == "status"
    assert wire.kind_of(wire.links_key(RUN)) == "links"
    assert wire.config_key(RUN) == "dess/r1/plant/config"
    assert wire.kind_of(wire.config_key(RUN)) == "config"
    assert wire.parse_key("dess/r1/gen/7/meas") == ("r1", "meas", 7)
    for bad in ["dess/r1/alive/plant", "dess/r1/gen/10001/meas", "dess/r1/gen/0/meas",
                "dess/r1/gen/x/meas", "dess/r1/gen/07/meas", "foo/r1/plant/status",
                "dess/r1/plant/status/x", "dess/r1/gen/\u00b2/meas", "dess"]:
        with pytest.raises(WireError):
            wire.kind_of(bad)


def test_keys_of_the_runs_agents():
    """Ids 1..n of the run (the case's generators); without n up to the sanity bound."""
    assert wire.parse_key("dess/r1/gen/48/meas", 48) == ("r1", "meas", 48)
    assert wire.parse_key("dess/r1/agent/10000/setpoint") == ("r1", "setpoint", 10000)
    assert wire.parse_key("dess/r1/plant/status", 4) == ("r1", "status", None)
    for key, n in [("dess/r1/gen/11/meas", 10), ("dess/r1/gen/5/meas", 4),
                   ("dess/r1/agent/49/setpoint", 48)]:
        with pytest.raises(WireError) as e:
            wire.parse_key(key, n)
        assert e.value.reason == "key" and f"agents are 1..{n}" in str(e.value)
    with pytest.raises(WireError):
        wire.decode_key("dess/r1/gen/5/meas", wire.encode("meas", {**GOOD["meas"], "i": 5}),
                        run=RUN, n=4)


@pytest.mark.parametrize("n", [3, 4, 48, 10000])
def test_ids_checked_against_the_runs_agents(n):
    meas = {**GOOD["meas"], "i": n}
    assert wire.decode("meas", wire.encode("meas", meas), run=RUN, n=n)["i"] == n
    with pytest.raises(WireError) as e:
        wire.decode("meas", wire.encode("meas", {**meas, "i": n + 1}), run=RUN, n=n)
    assert e.value.reason == "id" and f"outside 1..{n}" in str(e.value)
    used = {str(j): 0 for j in range(1, n + 1)} if n < 100 else {str(n): 0, "1": None}
    sp = {**GOOD["setpoint"], "i": 1, "used": used}
    assert wire.decode("setpoint", wire.encode("setpoint", sp), run=RUN, n=n)["used"] == used
    for bad in [{str(n + 1): 0}, {"0": 0}, {f"0{n}": 0}]:      # packed as is (encode normalises)
        with pytest.raises(WireError) as e:
            wire.decode("setpoint", msgpack.packb({"v": 1, **sp, "used": bad}), run=RUN, n=n)
        assert e.value.reason == "id"
    st = {**GOOD["status"], "dead": [n]}
    assert wire.decode("status", wire.encode("status", st), run=RUN, n=n)["dead"] == [n]
    with pytest.raises(WireError):
        wire.decode("status", wire.encode("status", {**st, "dead": [n + 1]}), run=RUN, n=n)
    # without n: the sanity bound
    with pytest.raises(WireError):
        wire.decode("meas", wire.encode("meas", {**meas, "i": wire.MAX_AGENTS + 1}), run=RUN)


def test_run_id():
    assert wire.check_run_id("20261201-1200-ab12") == "20261201-1200-ab12"
    for bad in ["", "a/b", "a*", "x" * 65, None]:
        with pytest.raises(WireError):
            wire.check_run_id(bad)


@pytest.mark.parametrize("kind", wire.KINDS)
def test_round_trip(kind):
    msg = GOOD[kind]
    out = wire.decode(kind, wire.encode(kind, msg), run=RUN)
    assert out == {"v": wire.VERSION, **msg}


def test_floats_bit_exact_and_numpy_coerced():
    x = math.pi / 3 * 1e-7
    msg = dict(GOOD["setpoint"], P_s=np.float64(x), k=np.int64(5), saturated=np.bool_(True))
    out = wire.decode("setpoint", wire.encode("setpoint", msg))
    assert out["P_s"] == x and type(out["P_s"]) is float
    assert out["k"] == 5 and out["saturated"] is True
    # an int sent where a float is expected is accepted as a float
    out = wire.decode("meas", msgpack.packb({**GOOD["meas"], "v": 1, "d_omega": 0}))
    assert out["d_omega"] == 0.0 and type(out["d_omega"]) is float


def test_unknown_fields_dropped():
    payload = msgpack.packb({**GOOD["meas"], "v": 1, "extra": [1, 2], "note": "hi"})
    out = wire.decode("meas", payload)
    assert "extra" not in out and "note" not in out


def _packed(kind, **changes):
    m = {**GOOD[kind], "v": 1, **changes}
    m = {k: v for k, v in m.items() if v is not _DEL}
    return msgpack.packb(m)


_DEL = object()


@pytest.mark.parametrize("payload", [
    b"", b"\xc1", b"\x93\x01\x02\x03", b"not msgpack at all \xff\xfe",
    msgpack.packb([1, 2, 3]), msgpack.packb("meas"), msgpack.packb(None),
    msgpack.packb({1: 2}),
])
def test_reject_garbage(payload):
    with pytest.raises(WireError):
        wire.decode("meas", payload)


@pytest.mark.parametrize("changes", [
    {"v": 2}, {"v": _DEL}, {"v": "1"}, {"v": True}, {"v": 1.0},
    {"run": "other"}, {"run": 5}, {"run": _DEL},
    {"k": -1}, {"k": 1.5}, {"k": "3"}, {"k": True}, {"k": _DEL}, {"k": 2**40},
    {"t": float("nan")}, {"t": float("inf")}, {"t": -1.0}, {"t": "0"},
    {"i": 0}, {"i": 11}, {"i": 10001}, {"i": _DEL}, {"i": 2.0},
    {"d_omega": float("nan")}, {"d_omega": float("-inf")}, {"d_omega": 1e9},
    {"d_omega": None}, {"d_omega": True}, {"d_omega": [1.0]}, {"P_e": _DEL},
])
def test_reject_bad_meas(changes):
    with pytest.raises(WireError):
        wire.decode("meas", _packed("meas", **changes), run=RUN, n=10)


@pytest.mark.parametrize("kind,changes", [
    ("setpoint", {"P_s": float("nan")}), ("setpoint", {"P_s": 1e300}),
    ("setpoint", {"saturated": 1}), ("setpoint", {"saturated": _DEL}),
    ("used", {"used": {"x": 1}}), ("used", {"used": {"3": -1}}), ("used", {"used": [1]}),
    ("used", {"used": {"3": 1.5}}), ("used", {"used": {"12": 1}}),
    ("setpoint", {"used": {"x": 1}}), ("setpoint", {"used": {"3": -1}}),
    ("setpoint", {"used": {"3": True}}), ("setpoint", {"used": {"03": 1}}),
    ("setpoint", {"used": {3: 1}}), ("setpoint", {"used": {"3": 2**40}}),
    ("setpoint", {"used": {str(j): 1 for j in range(1, 12)}}),
    ("status", {"misses": -1}), ("status", {"done": "no"}), ("status", {"events": "x"}),
    ("status", {"events": [1]}), ("status", {"dead": [0]}), ("status", {"dead": "7"}),
    ("links", {"changes": [1]}), ("links", {"changes": {"a": 1}}),
    ("status", {"delta": [float("nan")] * 10}), ("status", {"delta": "x"}),
    ("status", {"delta": [True]}), ("status", {"delta": ["1.0"]}),
    ("status", {"d_omega": [1e9]}), ("status", {"spread_max": -1.0}),
    ("status", {"d_omega_max": float("inf")}),
    ("config", {"scenario": _DEL}), ("config", {"scenario": [1, 2]}),
    ("config", {"scenario": {1: "x"}}), ("config", {"scenario": {"x": b"\x00"}}),
    ("config", {"options": "lockstep"}), ("config", {"k": _DEL}),
    ("config", {"scenario": {"a": {"b": {"c": {"d": {"e": {"f": {"g": {"h": {"i": 1}}}}}}}}}}),
])
def test_reject_bad_other(kind, changes):
    with pytest.raises(WireError):
        wire.decode(kind, _packed(kind, **changes), run=RUN, n=10)


def test_setpoint_carries_used_map():
    """The used map rides in the setpoint (optional, so a v1 receiver without it still
    accepts the message); int ids and numpy steps are written as the schema's strings / ints."""
    m = dict(GOOD["setpoint"], used={3: np.int64(3), 5: None, 4: 3})
    out = wire.decode("setpoint", wire.encode("setpoint", m), run=RUN)
    assert out["used"] == {"3": 3, "5": None, "4": 3}
    assert "used" not in wire.decode("setpoint", wire.encode("setpoint", GOOD["setpoint"]))
    assert "used" in wire.SCHEMAS["setpoint"]["properties"]
    assert "used" not in wire.SCHEMAS["setpoint"]["required"]


def test_run_filter_optional():
    p = wire.encode("meas", GOOD["meas"])
    assert wire.decode("meas", p)["run"] == RUN
    with pytest.raises(WireError):
        wire.decode("meas", p, run="r2")


def test_unknown_kind():
    with pytest.raises(WireError):
        wire.encode("nope", {})
    with pytest.raises(WireError):
        wire.decode("nope", b"\x80")


def test_zbytes_payload():
    zenoh = pytest.importorskip("zenoh")
    p = wire.encode("meas", GOOD["meas"])
    assert wire.decode("meas", zenoh.ZBytes(p))["P_m"] == 6.5


def test_status_angles_round_trip_bit_exact():
    out = wire.decode("status", wire.encode("status", {
        **GOOD_STATUS_ANGLES, "delta": np.array(GOOD_STATUS_ANGLES["delta"])}), run=RUN)
    assert out == {"v": 1, **GOOD_STATUS_ANGLES}
    assert all(type(x) is float for x in out["delta"])
    # an old status without the angles is still a good status
    assert "delta" not in wire.decode("status", wire.encode("status", GOOD["status"]))


def test_config_schema_accepts_real_scenario():
    from dess.config.scenario import Scenario
    d = Scenario().to_dict()
    out = wire.decode("config", wire.encode("config", {**GOOD["config"], "scenario": d}))
    assert Scenario.from_dict(out["scenario"]).to_dict() == d


@pytest.mark.parametrize("kind", wire.KINDS)
def test_schemas_are_valid_and_accept_good(kind):
    jsonschema = pytest.importorskip("jsonschema")
    schema = wire.SCHEMAS[kind]
    jsonschema.Draft202012Validator.check_schema(schema)
    v = jsonschema.Draft202012Validator(schema)
    v.validate({"v": 1, **GOOD[kind]})
    if kind == "status":
        v.validate({"v": 1, **GOOD_STATUS_ANGLES})
    assert not v.is_valid({"v": 1})           # missing required fields
    assert set(schema["required"]) >= {"v", "run", "k", "t"}


@pytest.mark.parametrize("kind", wire.KINDS)
def test_fast_path_agrees_with_full_check(kind):
    msg = {"v": 1, **GOOD[kind]}
    fast = wire._FAST.get(kind)
    out = wire.check(kind, msg, run=RUN)
    if fast is not None and any(typ == "map" and not req and name in msg
                                for name, typ, req, *_r in wire.FIELDS[kind]):
        assert fast(msg, RUN) is None                   # an optional map: the full check's
    elif fast is not None:
        assert fast(msg, RUN) == out
        assert fast({**msg, "k": True}, RUN) is None          # bool is not an int
        assert fast({**msg, "t": float("nan")}, RUN) is None
        assert fast({**msg, "run": "zz"}, RUN) is None
        assert fast({**msg, "run": "a/b"}, None) is None
        assert fast(msg, None) == out


def test_fast_checks_agree_with_the_full_check(monkeypatch):
    """The generated fast checks only ever accept what the full check accepts, with the same
    result; everything else falls through to the full check (random field mutations)."""
    import random
    rnd = random.Random(7)
    odd = [None, True, False, 0, 1, -1, 2**40, 1.5, float("nan"), float("inf"), -1e9, "x", "r1",
           [], [1], {}, {"3": 1}, {"3": None, "12": 1}, {3: 1}, b"\x00", ["x", 1], [0.5],
           [3, 11], [3, True], ["ok"], "x" * 257, "lockstep"]
    cases = []
    for kind in ("meas", "setpoint", "used", "status"):
        base = wire.check(kind, msgpack.unpackb(_packed(kind)), run=RUN)
        names = [f[0] for f in wire.FIELDS[kind]]
        for _ in range(400):
            obj = dict(base)
            for name in rnd.sample(names, rnd.randint(1, 3)):
                if rnd.random() < 0.2:
                    obj.pop(name, None)
                else:
                    obj[name] = rnd.choice(odd)
            cases.append((kind, obj))
        cases.append((kind, base))
    fast_results = {}
    for n, (kind, obj) in enumerate(cases):
        out = wire._FAST[kind](obj, RUN)
        if out is not None:
            fast_results[n] = out
    assert len(fast_results) >= 3                      # the unmutated ones at least
    monkeypatch.setattr(wire, "_FAST", {})             # the full check alone
    for n, (kind, obj) in enumerate(cases):
        try:
            full = wire.check(kind, obj, run=RUN)
        except WireError:
            full = None
        if n in fast_results:
            assert full == fast_results[n], (kind, obj)


def test_meas_tells_an_agent_its_generator_is_out_and_the_parameters_set():
    """Issue 22: meas.out (a gen_trip) and meas.set (a set event) cross the wire; a meas with
    neither still takes the fast path (the hot path of every agent)."""
    m = {**GOOD["meas"], "out": True, "set": {"limit_frac": 0.05, "k_cp": 0}}
    assert wire.decode("meas", wire.encode("meas", m), run=RUN) == {"v": 1, **m}
    with pytest.raises(wire.WireError):
        wire.decode("meas", wire.encode("meas", {**GOOD["meas"], "set": {"x": float("nan")}}))
    fast = wire._FAST["meas"]
    assert fast({**GOOD["meas"], "v": 1}, RUN, 10) is not None
    assert fast({**GOOD["meas"], "v": 1, "set": {"a": 1}}, RUN, 10) is None      # to the full check
    assert wire.parse_key("dess/r1/plant/event") == ("r1", "event", None)


def test_status_takes_the_fast_check_and_agrees_with_the_full_one():
    """Issue 27: a status (lists, strings) is accepted by the generated fast check, with the
    full check's result (fields in the table's order); what it cannot accept goes to the full
    check, which says why."""
    fast = wire._FAST["status"]
    msg = {"v": 1, **GOOD_STATUS_ANGLES}
    out = fast(msg, RUN, 10)
    assert out is not None
    assert out == wire._check_full("status", msg, RUN, wire.MAX_AGENTS)
    assert list(out) == [f[0] for f in wire.FIELDS["status"] if f[0] in out]
    assert wire.decode("status", wire.encode("status", GOOD_STATUS_ANGLES), run=RUN) == out
    assert fast({**msg, "mode": "x" * 257}, RUN, 10) is None
    with pytest.raises(WireError):             # a 257-character mode: the full check's message
        wire.decode("status", wire.encode("status", {**GOOD["status"], "mode": "x" * 257}))
    with pytest.raises(WireError) as e:
        wire.decode("status", wire.encode("status", {**GOOD["status"], "dead": [11]}), n=10)
    assert e.value.reason == "id"


def test_decode_key_caches_accepted_keys_only():
    key = wire.meas_key(RUN, 3)
    p = wire.encode("meas", {**GOOD["meas"], "i": 3})
    assert wire.decode_key(key, p, run=RUN, n=10)[:2] == ("meas", 3)
    assert wire._KEYS[(key, RUN, 10)] == ("meas", 3)
    for bad in ("dess/other/gen/3/meas", wire.meas_key(RUN, 11)):
        with pytest.raises(WireError):
            wire.decode_key(bad, p, run=RUN, n=10)
        assert not any(k[0] == bad for k in wire._KEYS)
    with pytest.raises(WireError) as e:       # the id in the message must still be the key's
        wire.decode_key(key, wire.encode("meas", {**GOOD["meas"], "i": 4}), run=RUN, n=10)
    assert e.value.reason == "id"


def test_prepared_decoder_agrees_with_decode_on_good_and_bad_payloads():
    """Issue 27: ``wire.decoder`` / ``key_decoder`` (the receivers' prepared hot path) return
    what ``decode`` / ``decode_key`` return for every payload - the same map, or a WireError
    with the same reason (random field mutations, garbage, oversized, ids not the key's)."""
    import random
    rnd = random.Random(27)
    odd = [None, True, 0, -1, 2**40, 1.5, float("nan"), "x", [], [1], {}, {"3": 1}, {3: 1},
           "x" * 257, [0.5], ["ok"]]
    payloads = {kind: [b"", b"\xc1", msgpack.packb([1]), msgpack.packb({1: 2}),
                       b"\x80" + bytes(wire.MAX_PAYLOAD)] for kind in GOOD}
    for kind in GOOD:
        names = [f[0] for f in wire.FIELDS[kind]]
        payloads[kind].append(_packed(kind))
        for _ in range(150):
            obj = {**GOOD[kind], "v": 1}
            for name in rnd.sample(names, rnd.randint(1, 2)):
                if rnd.random() < 0.2:
                    obj.pop(name, None)
                else:
                    obj[name] = rnd.choice(odd)
            payloads[kind].append(msgpack.packb(obj))

    def outcome(f, *a):
        try:
            return f(*a)
        except WireError as e:
            return ("rejected", e.reason)
    accepted = 0
    for kind, ps in payloads.items():
        dec = wire.decoder(kind, RUN, 10)
        for p in ps:
            want = outcome(wire.decode, kind, p, RUN, 10)
            assert outcome(dec, p) == want, (kind, p)
            accepted += not isinstance(want, tuple)
    assert accepted > 100
    key = wire.meas_key(RUN, 4)
    kind, i, dec = wire.key_decoder(key, RUN, 10)
    assert (kind, i) == ("meas", 4)
    for p in payloads["meas"] + [_packed("meas", i=3)]:
        want = outcome(lambda q: wire.decode_key(key, q, run=RUN, n=10)[2], p)
        assert outcome(dec, p) == want
    assert outcome(dec, _packed("meas", i=3)) == ("rejected", "id")
    with pytest.raises(WireError):
        wire.key_decoder("dess/other/gen/4/meas", RUN, 10)
