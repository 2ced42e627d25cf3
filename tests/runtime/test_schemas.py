"""The JSON Schema files under schemas/: equal to what dess.runtime.wire produces, valid JSON
Schema, and in agreement with the decoder on valid and broken messages."""
from __future__ import annotations

import json
import subprocess
import sys

import jsonschema
import pytest

from dess.runtime import schemas, wire
from helpers import REPO, subprocess_env

SCHEMAS = REPO / "schemas"


def test_committed_files_equal_the_wire_module():
    assert schemas.differences(SCHEMAS) == [], "run: dess schemas --out schemas/"
    assert sorted(p.name for p in SCHEMAS.iterdir()) == \
        sorted(schemas.file_name(k) for k in wire.KINDS)
    for kind in wire.KINDS:
        doc = json.loads((SCHEMAS / schemas.file_name(kind)).read_text())
        assert doc == wire.SCHEMAS[kind]
        jsonschema.Draft202012Validator.check_schema(doc)


def test_dess_schemas_writes_and_checks(tmp_path):
    run = lambda *a: subprocess.run([sys.executable, "-m", "dess.cli", "schemas", *a],
                                    cwd=tmp_path, env=subprocess_env(), capture_output=True,
                                    text=True, timeout=30)
    r = run("--out", "s")
    assert r.returncode == 0, r.stderr
    for kind in wire.KINDS:
        name = schemas.file_name(kind)
        assert (tmp_path / "s" / name).read_bytes() == (SCHEMAS / name).read_bytes()
    assert run("--out", "s", "--check").returncode == 0
    (tmp_path / "s" / "meas.schema.json").write_text("{}\n")
    r = run("--out", "s", "--check")
    assert r.returncode == 1 and "meas.schema.json differs" in r.stderr


GOOD = {
    "meas": {"v": 1, "run": "r1", "k": 3, "t": 0.1, "i": 4, "d_omega": -0.01, "P_e": 6.5,
             "P_m": 6.5},
    "setpoint": {"v": 1, "run": "r1", "k": 3, "t": 0.1, "i": 4, "P_s": -0.02,
                 "saturated": False, "rejected": 0, "used": {"4": 3, "5": 2, "6": None}},
    "status": {"v": 1, "run": "r1", "k": 3, "t": 0.1, "misses": 0, "clips": 0, "done": False,
               "events": ["fault at bus 17"], "dead": [2], "delta": [0.1, 0.2]},
}
BROKEN = [   # (kind, field, value): each the decoder rejects
    ("meas", "d_omega", "0.1"), ("meas", "d_omega", 2e4), ("meas", "i", 10001), ("meas", "i", 0),
    ("meas", "k", -1), ("meas", "k", True), ("meas", "v", 2), ("meas", "run", "a b"),
    ("meas", "run", ""), ("setpoint", "P_s", None), ("setpoint", "saturated", 0),
    ("setpoint", "used", {"10001": 3}), ("setpoint", "used", {"4": -1}),
    ("setpoint", "used", {"4": "3"}), ("setpoint", "used", {"04": 3}),
    ("setpoint", "used", [3]), ("setpoint", "rejected", -2), ("status", "events", [1]),
    ("status", "dead", [0]), ("status", "delta", ["x"]), ("status", "done", "yes"),
]


def _schema_ok(kind, msg) -> bool:
    return jsonschema.Draft202012Validator(wire.SCHEMAS[kind]).is_valid(msg)


def _decoder_ok(kind, msg) -> bool:
    try:
        wire.check(kind, msg)
        return True
    except wire.WireError:
        return False


@pytest.mark.parametrize("kind", sorted(GOOD))
def test_valid_messages_pass_both(kind):
    msg = GOOD[kind]
    assert _decoder_ok(kind, msg) and _schema_ok(kind, msg)
    for name, _t, req, *_r in wire.FIELDS[kind]:         # a required field left out
        if req:
            short = {k: v for k, v in msg.items() if k != name}
            assert not _decoder_ok(kind, short) and not _schema_ok(kind, short), name


@pytest.mark.parametrize("kind,name,value", BROKEN)
def test_broken_messages_fail_both(kind, name, value):
    msg = {**GOOD[kind], name: value}
    if value is None:
        msg.pop(name)
    assert not _decoder_ok(kind, msg)
    assert not _schema_ok(kind, msg)
