"""Mutated wire messages for the fuzz tests (tests/runtime/test_fuzz.py in process,
tests/studies/test_fuzz_run.py against a live run): a recipe (drawn by hypothesis) says how
to mutate a good message of one kind; :func:`expand` turns one recipe into many payloads with
a plain seeded loop (hypothesis for the variety, a loop for the volume)."""
from __future__ import annotations

import random

import msgpack

from dess.runtime import wire

N_STEPS = 120

GOOD = {
    "meas": {"k": 3, "t": 0.1, "i": 4, "d_omega": -0.25, "P_e": 6.32, "P_m": 6.5},
    "setpoint": {"k": 3, "t": 0.1, "i": 4, "P_s": 0.0123, "saturated": False, "rejected": 0,
                 "used": {"3": 3, "4": 3, "5": None}},
    "used": {"k": 3, "t": 0.1, "i": 4, "used": {"3": 3, "5": None}},
    "status": {"k": 3, "t": 0.1, "misses": 0, "clips": 2, "done": False, "events": ["x"],
               "dead": [7], "failsafe": [], "mode": "lockstep", "delta": [0.1] * 10,
               "d_omega": [0.0] * 10, "spread_max": 0.5, "d_omega_max": 0.01},
    "links": {"k": 0, "t": 0.0, "origin": "plant", "id": "a",
              "changes": [{"link": "5->4", "drop": 0.5}]},
    "config": {"k": 0, "t": 0.0, "scenario": {"controller": "coop", "Ts_s": 1 / 30},
               "options": {"mode": "lockstep"}, "versions": {"dess": "0"}},
    "event": {"k": 30, "t": 1.0, "kind": "gen_trip", "at_s": 1.0, "text": "generator 4 tripped",
              "entry": {"kind": "gen_trip", "t_s": 1.0, "gen": 4}},
    "ack": {"k": 29, "t": 29 / 30, "messages": 612},
}

_NEST = [1]
for _ in range(12):
    _NEST = [_NEST]
N_AGENTS = 10          # the fuzzed runs are IEEE 39's: the receivers check ids 1..10
WEIRD = [None, True, False, 0, -1, 1, 10, 11, 10000, 10001, 2**31 - 1, 2**31, 2**63 - 1, -2**63, 2**64 - 1,
         1e308, -1e308, float("nan"), float("inf"), -float("inf"), -0.0, 5e-324, 0.5,
         "", "²", "٣", "01", "3", "1" * 300, "plant", "a\n", b"", b"\x00\xff", [], [1] * 1001,
         [None], ["²"], [{}], {}, {"²": 1}, {"3": "x"}, {"01": 1}, {1: 2}, {b"k": 1},
         {"3": 2**40}, {"3": -1}, {str(j): 1 for j in range(1, 12)}, _NEST,
         {"a": _NEST}, msgpack.ExtType(1, b"x"), msgpack.Timestamp(1, 0)]
OPS = ("drop", "set", "newkey", "used", "wrap", "version", "run")
_PAD = b"\x00" * (wire.MAX_PAYLOAD + 70_000)
BYTE_OPS = ("none", "flip", "truncate", "insert", "append", "random", "oversize", "dup")
CRAFTED_KEYS = ["dess/{run}/agent/²/setpoint", "dess/{run}/gen/٣/meas", "dess/{run}/gen/03/meas",
                "dess/{run}/agent/11/setpoint", "dess/{run}/agent/0/setpoint",
                "dess/{run}/plant/status/x", "dess/{run}/foo", "dess/{run}/alive/agent/3"]


def _pack(obj) -> bytes:
    try:
        return msgpack.packb(obj, use_bin_type=True)
    except (TypeError, ValueError, OverflowError):
        return b"\xc1"


def structural(kind: str, run: str, ops, rng: random.Random) -> bytes:
    """A good ``kind`` message of ``run`` with the structural mutations ``ops`` applied."""
    d = {"v": wire.VERSION, "run": run, **GOOD[kind]}
    names = list(d)
    for op in ops:
        name = rng.choice(names)
        if op == "drop":
            d.pop(name, None)
        elif op == "set":
            d[name] = rng.choice(WEIRD)
        elif op == "newkey":
            d[rng.choice([name + "x", 7, b"k", "²", ""])] = rng.choice(WEIRD)
        elif op == "used":
            d["used"] = {rng.choice(["²", "٣", "01", "0", "11", "3", 3, ""]): rng.choice(WEIRD)}
        elif op == "wrap":
            return _pack(rng.choice([[d], rng.choice(WEIRD), (d, d)]))
        elif op == "version":
            d["v"] = rng.choice([0, 2, -1, "1", 1.0, True, None])
        elif op == "run":
            d["run"] = rng.choice(["other", "", "a/b", "x" * 65, run + "\n", 1, None])
    return _pack(d)


def bytes_op(b: bytes, op: str, rng: random.Random) -> bytes:
    if op == "none" or not b:
        return b
    p = rng.randrange(len(b))
    if op == "flip":
        return b[:p] + bytes([b[p] ^ (1 << rng.randrange(8))]) + b[p + 1:]
    if op == "truncate":
        return b[:p]
    if op == "insert":
        return b[:p] + rng.randbytes(rng.randrange(1, 9)) + b[p:]
    if op == "append":
        return b + rng.randbytes(rng.randrange(1, 9))
    if op == "random":
        return rng.randbytes(rng.randrange(0, 64))
    if op == "oversize":
        return b + _PAD[:wire.MAX_PAYLOAD - len(b) + 1 + p]
    return b[:p] + b[p:] * 2                       # dup


def expand(kind: str, run: str, recipe, n: int):
    """``n`` payloads of ``kind`` from ``recipe`` = (ops, byte_ops, seed): structural
    mutants (a few per recipe, packed once), then a cheap byte mutation of one of them."""
    ops, bops, seed = recipe
    rng = random.Random(seed)
    base = [structural(kind, run, ops, rng) for _ in range(16)]
    base.append(wire.encode(kind, {"run": run, **GOOD[kind]}))
    choice, bop = rng.choice, bytes_op
    for _ in range(n):
        yield bop(choice(base), choice(bops), rng)


def check_decoded(kind: str, payload: bytes, run: str) -> bool:
    """The decoder's contract: a WireError with a known reason, or a message whose fields all
    have their types and ranges. True if accepted."""
    try:
        out = wire.decode(kind, payload, run=run, n=N_AGENTS)
    except wire.WireError as e:
        assert e.reason in wire.REASONS, e.reason
        return False
    assert type(out) is dict and out["run"] == run and out["v"] == wire.VERSION
    for name, typ, req, lo, hi, _d in wire.FIELDS[kind]:
        if name not in out:
            assert not req, name
            continue
        x = out[name]
        if typ == "id":
            assert type(x) is int and 1 <= x <= N_AGENTS, (name, x)
        elif typ in ("int", "float"):
            assert type(x) is (int if typ == "int" else float), (name, x)
            assert (lo is None or lo <= x) and (hi is None or x <= hi), (name, x)
        elif typ == "bool":
            assert type(x) is bool
        elif typ == "used":
            assert all(j in {str(i) for i in range(1, N_AGENTS + 1)} for j in x), x
            assert all(s is None or (type(s) is int and 0 <= s <= wire.MAX_STEP)
                       for s in x.values()), x
        elif typ == "floatlist":
            assert all(type(v) is float and lo <= v <= hi for v in x)
    return True


def hostile_burst(run: str, rng: random.Random, n: int):
    """(key, payload) pairs that every receiver must reject: decoder rejects on the run's keys
    and crafted keys, plus the messages of the issue (a setpoint with a '²' neighbour, a bare
    {"done": true}, a valid-looking measurement at step 2^31-1, a 70-KB setpoint, a status
    with done in mid-run)."""
    keys = {"meas": [wire.meas_key(run, 3), wire.meas_key(run, 4)],
            "setpoint": [wire.setpoint_key(run, 3), wire.setpoint_key(run, 5)],
            "used": [wire.used_key(run, 3)], "status": [wire.status_key(run)],
            "links": [wire.links_key(run), wire.links_key(run, 3)],    # request; to agent 3
            "config": [wire.config_key(run)], "event": [wire.event_key(run)],
            "ack": [wire.ack_key(run)]}
    out = [
        (wire.setpoint_key(run, 3), _pack({"v": 1, "run": run, "k": 5, "t": 5 / 30, "i": 3,
                                           "P_s": 0.0, "saturated": False, "used": {"²": 1}})),
        (wire.status_key(run), _pack({"done": True})),
        (wire.status_key(run), wire.encode("status", {"run": run, **GOOD["status"],
                                                      "k": 30, "t": 1.0, "done": True})),
        (wire.meas_key(run, 3), wire.encode("meas", {"run": run, **GOOD["meas"], "i": 3,
                                                     "k": wire.MAX_STEP, "t": 1.0})),
        (wire.setpoint_key(run, 3), wire.encode("setpoint", {
            "run": run, **GOOD["setpoint"], "i": 3, "k": 10, "t": 10 / 30,
            "pad": "x" * 70_000})),
    ]
    out += [(k.format(run=run), _pack({"v": 1, "run": run})) for k in CRAFTED_KEYS]
    kinds = list(keys)
    while len(out) < n:
        kind = rng.choice(kinds)
        ops = [rng.choice(OPS) for _ in range(rng.randrange(1, 3))]
        for p in expand(kind, run, (ops, BYTE_OPS, rng.randrange(1 << 30)), 20):
            try:
                wire.decode(kind, p, run=run, n=N_AGENTS)
            except wire.WireError:
                out.append((rng.choice(keys[kind]), p))
    return out[:n]
