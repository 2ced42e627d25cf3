"""The wire: Zenoh key expressions, message schemas and msgpack encode/decode.

Everything that crosses a process boundary goes through this module. Keys (``<run>`` is a
short run id, ``<i>`` a generator / agent id 1..N, the case's generators in its order)::

    dess/<run>/gen/<i>/meas         plant -> agent i and its neighbours
    dess/<run>/agent/<i>/setpoint   agent i -> plant: P_s(k), and in ``used`` which step's
                                    measurement of each neighbour and of its own generator
                                    went into it (for replay)
    dess/<run>/agent/<i>/used       the same ``used`` map as a message of its own, found in
                                    older logs; decoded so that replay can still read them
                                    (agents send it inside the setpoint)
    dess/<run>/plant/status         plant: step, misses, clips, events, done, rotor angles
    dess/<run>/plant/event          plant: one event of the scenario's timeline as it happens
    dess/<run>/plant/config         plant: the run's resolved scenario, runtime options and
                                    versions; put once before step 0 and answered as a
                                    queryable for the whole run (a late recorder asks for it)
    dess/<run>/ctl/links            runtime impairment changes: requests (dess links set)
    dess/<run>/ctl/links/confirmed  the plant's confirmations (every change, its step)
    dess/<run>/ctl/links/<i>        the plant's confirmations for agent i: the changes of
                                    its links only (the one key agent i reads; only the
                                    plant may put on ctl/links/*)
    dess/<run>/recorder/ack         recorder -> plant: the newest plant step whose messages are
                                    written and flushed to the log (a lockstep plant with
                                    --wait-recorder does not run more than RECORDER_WINDOW
                                    steps ahead of it)
    dess/<run>/alive/<who>          liveliness tokens (who: plant, agent/<i>, recorder)

Payloads are msgpack maps. Every map carries ``v`` (wire version), ``run``, ``k`` (control
step) and ``t`` (simulated time, s). Units: ``d_omega`` rad/s (electrical speed deviation),
``P_e``, ``P_m``, ``P_s`` pu on the scenario's storage base. :func:`decode` rejects (raises
:class:`WireError`) anything malformed: not msgpack, not a map, wrong version or run id,
missing or ill-typed field, NaN / inf, out-of-range value. Unknown fields are dropped, so a
newer sender can add fields without breaking an older receiver.

:func:`decode` is the one decoder of every receiver (plant, agents, recorder, the launcher,
and the log tools: replay/verify, report, export), with one size limit (:data:`MAX_PAYLOAD`).
Nothing a peer sends makes it raise anything but :class:`WireError`, whose ``reason`` (one of
:data:`REASONS`) the receivers count per sender (:mod:`dess.runtime.intake`).

Agent ids: a receiver passes the run's number of agents ``n`` (the case's generators: the plant
knows it from its case, an agent from its graph, the recorder from the config message) to
:func:`parse_key`, :func:`decode`, :func:`decode_key` and :func:`check`, which then accept ids
1..n only; without it, ids up to the sanity bound :data:`MAX_AGENTS`.
"""
from __future__ import annotations

import functools
import math
import re

import msgpack

from dess.runtime.wire_fast import fast_checker, id_strs as _id_strs
from dess.runtime.wire_schema import json_schema
from dess.runtime.wire_fields import (  # noqa: F401 (re-exported: the table and its bounds)
    FIELDS, KINDS, MAX_AGENTS, MAX_ANGLE, MAX_D_OMEGA, MAX_P, MAX_STEP, MAX_T_S, VERSION)

MAX_LIST = 1000                 # events / changes / ids per message
MAX_DEPTH = 8                   # nesting of the config message's maps
MAX_PAYLOAD = 1 << 16           # bytes
MAX_KEY = 256                   # characters of a key expression
MAX_AHEAD = 8                   # steps a measurement may be ahead of the receiver's newest own

# why a message was rejected (WireError.reason)
REASONS = ("size", "msgpack", "map", "version", "run", "missing", "type", "range", "key", "id",
           "ahead", "time", "sequence", "kind", "internal")

_RUN_RE = re.compile(r"^[A-Za-z0-9_-]{1,64}\Z")


def _n(n) -> int:
    """The number of agents a receiver checks ids against (None: the sanity bound)."""
    if n is None:
        return MAX_AGENTS
    if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= MAX_AGENTS:
        raise ValueError(f"number of agents must be 1..{MAX_AGENTS}, got {n!r}")
    return n


class WireError(ValueError):
    """A message or key that does not follow the wire format; ``reason``: one of
    :data:`REASONS` (what the receivers count)."""

    def __init__(self, msg: str, reason: str = "range"):
        super().__init__(msg)
        self.reason = reason


# --------------------------------------------------------------------------- keys

def check_run_id(run: str) -> str:
    """Return ``run`` if it is a valid run id (1-64 of ``[A-Za-z0-9_-]``), else WireError."""
    if not isinstance(run, str) or not _RUN_RE.match(run):
        raise WireError(f"bad run id {run!r}: use 1-64 characters of A-Z a-z 0-9 _ -", "run")
    return run


def run_id_arg(run: str) -> str:
    """check_run_id for a value the user gave (a flag, a file): a bad one is a UsageError."""
    try:
        return check_run_id(run)
    except WireError as e:
        from dess.config.errors import UsageError
        raise UsageError(str(e)) from None


def meas_key(run: str, i: int) -> str:
    return f"dess/{run}/gen/{i}/meas"


def setpoint_key(run: str, i: int) -> str:
    return f"dess/{run}/agent/{i}/setpoint"


def used_key(run: str, i: int) -> str:
    return f"dess/{run}/agent/{i}/used"


def status_key(run: str) -> str:
    return f"dess/{run}/plant/status"


def config_key(run: str) -> str:
    return f"dess/{run}/plant/config"


def event_key(run: str) -> str:
    return f"dess/{run}/plant/event"


def ack_key(run: str) -> str:
    return f"dess/{run}/recorder/ack"


def links_key(run: str, to: int | str | None = None) -> str:
    """Requests (``to`` None); the plant's confirmations: ``to="confirmed"`` (every change)
    or ``to=i`` (the changes of agent i's links)."""
    return f"dess/{run}/ctl/links" if to is None else f"dess/{run}/ctl/links/{to}"


def alive_key(run: str, who: str) -> str:
    """Liveliness token key; ``who`` is ``"plant"``, ``"agent/<i>"`` or ``"recorder"``."""
    return f"dess/{run}/alive/{who}"


def all_keys(run: str) -> str:
    return f"dess/{run}/**"


def parse_key(key, n: int | None = None) -> tuple[str, str, int | None]:
    """``(run, kind, i)`` of a data key (``i`` is None for status, config and links; else
    1..``n``, the run's number of agents); WireError else."""
    key = str(key)
    if len(key) > MAX_KEY:
        raise WireError(f"key of {len(key)} characters", "key")
    out = _parse_key(key)
    if n is not None and out[2] is not None and out[2] > n:
        raise WireError(f"not a dess data key: {key!r} (agents are 1..{n})", "key")
    return out


@functools.lru_cache(maxsize=4096)       # a run has a few dozen keys, parsed once each
def _parse_key(key: str) -> tuple[str, str, int | None]:
    parts = key.split("/")
    if len(parts) < 4 or parts[0] != "dess" or not _RUN_RE.match(parts[1]):
        raise WireError(f"not a dess data key: {key!r}", "key")
    run, rest = parts[1], parts[2:]
    if len(rest) == 2 and rest == ["plant", "status"]:
        return run, "status", None
    if len(rest) == 2 and rest == ["plant", "config"]:
        return run, "config", None
    if len(rest) == 2 and rest == ["plant", "event"]:
        return run, "event", None
    if len(rest) == 2 and rest == ["ctl", "links"]:
        return run, "links", None
    if len(rest) == 2 and rest == ["recorder", "ack"]:
        return run, "ack", None
    if len(rest) == 3 and rest[:2] == ["ctl", "links"] and (
            rest[2] == "confirmed" or rest[2] in _id_strs(MAX_AGENTS)):   # the plant's confirmations
        return run, "links", None            # (the messages carry no id: none to match)
    if len(rest) == 3:
        head, idx, tail = rest
        kind = {("gen", "meas"): "meas", ("agent", "setpoint"): "setpoint",
                ("agent", "used"): "used"}.get((head, tail))
        if kind is not None and idx in _id_strs(MAX_AGENTS):    # "1".."N" only ("²" is a digit too)
            return run, kind, int(idx)
    raise WireError(f"not a dess data key: {key!r}", "key")


def kind_of(key) -> str:
    """One of :data:`KINDS` for a data key, WireError else."""
    return parse_key(key)[1]


# --------------------------------------------------------------------------- schemas
# One table (dess.runtime.wire_fields.FIELDS) drives the JSON schemas (for the MCAP recorder) and
# the decoder.

SCHEMAS: dict[str, dict] = {
    # JSON Schema patterns are ECMA-262, where $ (no multiline flag) ends the string like \Z
    kind: json_schema(kind, FIELDS[kind], version=VERSION, run_pattern=_RUN_RE.pattern.replace("\\Z", "$"),
                      max_list=MAX_LIST, n_gen=MAX_AGENTS, max_step=MAX_STEP) for kind in KINDS}


# --------------------------------------------------------------------------- encode

def _coerce(typ: str, value):
    """Convert numpy scalars and friends into the plain types msgpack writes."""
    if typ == "float":
        return float(value)
    if typ in ("int", "id"):
        return int(value)
    if typ == "bool":
        return bool(value)
    if typ == "used":
        return {str(int(j)): (None if s is None else int(s)) for j, s in value.items()}
    if typ == "intlist":
        return [int(x) for x in value]
    if typ == "strlist":
        return [str(x) for x in value]
    if typ == "floatlist":
        return [float(x) for x in value]
    return value


_PLAIN = {"float": float, "int": int, "id": int, "bool": bool, "str": str, "run": str}
# per kind: (name, the plain type a value already has if it needs no conversion, or None)
_ENCODE = {kind: tuple((name, typ, _PLAIN.get(typ)) for name, typ, *_r in spec)
           for kind, spec in FIELDS.items()}


def encode(kind: str, msg: dict) -> bytes:
    """msgpack bytes of ``msg`` for ``kind``; adds ``"v"``; coerces known fields to plain types.

    Does not range-check (the receiver does): a diverging plant still publishes what it has.
    """
    spec = _ENCODE.get(kind)
    if spec is None:
        raise WireError(f"unknown message kind {kind!r}", "kind")
    out = dict(msg)
    out["v"] = VERSION
    for name, typ, plain in spec:
        x = out.get(name)
        if x is not None and type(x) is not plain:      # numpy scalars, int ids, tuples ...
            try:
                out[name] = _coerce(typ, x)
            except (TypeError, ValueError, AttributeError) as e:
                raise WireError(f"{kind}.{name}: cannot encode {x!r}: {e}") from None
    try:
        return msgpack.packb(out, use_bin_type=True)
    except (TypeError, ValueError, OverflowError) as e:
        raise WireError(f"{kind}: cannot encode: {e}") from None


# --------------------------------------------------------------------------- decode

def _check(kind: str, name: str, typ: str, lo, hi, value, n: int = MAX_AGENTS):
    where = f"{kind}.{name}"
    if typ == "float":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise WireError(f"{where}: expected a number, got {type(value).__name__}", "type")
        value = float(value)
        if not math.isfinite(value):
            raise WireError(f"{where}: not finite ({value})")
    elif typ == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise WireError(f"{where}: expected an integer, got {type(value).__name__}", "type")
    elif typ == "id":
        if isinstance(value, bool) or not isinstance(value, int):
            raise WireError(f"{where}: expected an integer, got {type(value).__name__}", "type")
        if not 1 <= value <= n:
            raise WireError(f"{where}: agent {value} outside 1..{n}", "id")
        return value
    elif typ == "bool":
        if not isinstance(value, bool):
            raise WireError(f"{where}: expected a boolean, got {type(value).__name__}", "type")
        return value
    elif typ in ("str", "run"):
        if not isinstance(value, str):
            raise WireError(f"{where}: expected a string, got {type(value).__name__}", "type")
        if typ == "run" and not _RUN_RE.match(value):
            raise WireError(f"{where}: bad run id {value!r}", "run")
        if len(value) > 256:
            raise WireError(f"{where}: string too long")
        return value
    elif typ == "used":
        if not isinstance(value, dict):
            raise WireError(f"{where}: expected a map, got {type(value).__name__}", "type")
        if len(value) > n:
            raise WireError(f"{where}: too many entries")
        ids = _id_strs(n)
        out = {}
        for j, s in value.items():
            if j not in ids:                      # exactly "1".."n" (not "²", "01", 3)
                raise WireError(f"{where}: bad neighbour id {j!r}", "id")
            if s is not None and (isinstance(s, bool) or not isinstance(s, int)
                                  or not 0 <= s <= MAX_STEP):
                raise WireError(f"{where}[{j}]: expected a step number or nil, got {s!r}")
            out[j] = s
        return out
    elif typ == "floatlist":
        if type(value) is not list:
            raise WireError(f"{where}: expected a list, got {type(value).__name__}", "type")
        if len(value) > MAX_LIST:
            raise WireError(f"{where}: too many items")
        out = []
        for x in value:
            if isinstance(x, bool) or not isinstance(x, (int, float)):
                raise WireError(f"{where}: expected numbers, got {type(x).__name__}", "type")
            x = float(x)
            if not (lo <= x <= hi):                  # NaN fails too
                raise WireError(f"{where}: {x} outside [{lo}, {hi}]")
            out.append(x)
        return out
    elif typ == "map":
        _check_json_like(where, value, 0)
        if not isinstance(value, dict):
            raise WireError(f"{where}: expected a map, got {type(value).__name__}", "type")
        return value
    elif typ in ("strlist", "intlist", "maplist"):
        if not isinstance(value, list):
            raise WireError(f"{where}: expected a list, got {type(value).__name__}", "type")
        if len(value) > MAX_LIST:
            raise WireError(f"{where}: too many items")
        for x in value:
            if typ == "strlist" and not isinstance(x, str):
                raise WireError(f"{where}: expected strings, got {type(x).__name__}", "type")
            if typ == "intlist" and (isinstance(x, bool) or not isinstance(x, int)
                                     or not 1 <= x <= n):
                raise WireError(f"{where}: expected ids 1..{n}, got {x!r}", "id")
            if typ == "maplist" and not isinstance(x, dict):
                raise WireError(f"{where}: expected maps, got {type(x).__name__}", "type")
        return value
    else:  # pragma: no cover
        raise AssertionError(typ)
    if lo is not None and value < lo:
        raise WireError(f"{where}: {value} below {lo}")
    if hi is not None and value > hi:
        raise WireError(f"{where}: {value} above {hi}")
    return value


def _check_json_like(where: str, value, depth: int) -> None:
    """A value JSON can hold as it is: maps with string keys, lists, strings, finite numbers,
    booleans, nil; at most :data:`MAX_DEPTH` levels deep."""
    if depth > MAX_DEPTH:
        raise WireError(f"{where}: nested too deeply")
    if value is None or isinstance(value, (bool, int, str)):
        return
    if isinstance(value, float):
        if not math.isfinite(value):
            raise WireError(f"{where}: not finite ({value})")
        return
    if isinstance(value, list):
        for x in value:
            _check_json_like(where, x, depth + 1)
        return
    if isinstance(value, dict):
        for k, x in value.items():
            if not isinstance(k, str):
                raise WireError(f"{where}: map key {k!r} is not a string", "type")
            _check_json_like(f"{where}.{k}", x, depth + 1)
        return
    raise WireError(f"{where}: {type(value).__name__} is not a JSON value", "type")


def decode(kind: str, payload, run: str | None = None, n: int | None = None) -> dict:
    """Validated message map (known fields only) from msgpack ``payload``; WireError if bad.

    ``payload`` may be ``bytes``/``bytearray``/``memoryview`` or a ``zenoh.ZBytes``. With
    ``run`` given, a message from another run is rejected; with ``n`` (the run's number of
    agents), an agent id outside 1..n.
    """
    spec = FIELDS.get(kind)
    if spec is None:
        raise WireError(f"unknown message kind {kind!r}", "kind")
    if not isinstance(payload, (bytes, bytearray, memoryview)):
        try:
            payload = payload.to_bytes()
        except AttributeError:
            raise WireError(f"{kind}: payload is {type(payload).__name__}, not bytes", "type") from None
    if len(payload) > MAX_PAYLOAD:
        raise WireError(f"{kind}: payload of {len(payload)} bytes is too large", "size")
    try:
        obj = msgpack.unpackb(payload, raw=False, strict_map_key=False)
    except Exception as e:  # msgpack raises several unrelated types
        raise WireError(f"{kind}: not msgpack ({type(e).__name__})", "msgpack") from None
    return check(kind, obj, run=run, n=n)


def decode_key(key, payload, run: str | None = None,
               n: int | None = None) -> tuple[str, int | None, dict]:
    """``(kind, i, msg)`` of a sample on a data key: :func:`parse_key` + :func:`decode`, and
    the id in the message must be the key's. WireError (only) else."""
    key = str(key)
    kind, i = _KEYS.get((key, run, n)) or _key_of(key, run, n)
    msg = decode(kind, payload, run=run, n=n)
    if i is not None and msg["i"] != i:
        raise WireError(f"{kind}: id {msg['i']} on the key of {i}", "id")
    return kind, i, msg


def decoder(kind: str, run: str | None = None, n: int | None = None, i: int | None = None):
    """:func:`decode` of one kind prepared once for one receiver (``run``, ``n``) and, with
    ``i``, for one key (the message's id must be ``i``, as :func:`decode_key` checks):
    ``decoder(kind, run, n, i)(payload)`` returns what ``decode`` returns for every payload
    (bytes), the same map or the same WireError. The hot path of every receiver: the generated
    fast check is bound here, so a well-formed message costs one msgpack unpack and that
    check, without ``decode``'s per-call dispatch; anything the fast check does not accept
    (or a payload that is not bytes) goes through ``decode`` itself for the precise answer."""
    fast = _FAST.get(kind)
    nn = _n(n)
    unpack, limit = msgpack.unpackb, MAX_PAYLOAD

    def dec(payload):
        if fast is not None and type(payload) is bytes and len(payload) <= limit:
            try:
                out = fast(unpack(payload, raw=False, strict_map_key=False), run, nn)
            except Exception:          # noqa: BLE001 - not msgpack: decode says why
                out = None
            if out is not None and (i is None or out["i"] == i):
                return out
        msg = decode(kind, payload, run=run, n=n)
        if i is not None and msg["i"] != i:
            raise WireError(f"{kind}: id {msg['i']} on the key of {i}", "id")
        return msg
    return dec


def key_decoder(key, run: str | None = None, n: int | None = None):
    """``(kind, i, decode)`` for the samples of one data key: ``decode(payload)`` is
    ``decode_key(key, payload, run, n)[2]`` (:func:`decoder` with the key's id). WireError if
    the key itself is not one of ``run``'s (as :func:`decode_key` raises it)."""
    kind, i = _key_of(str(key), run, n)
    return kind, i, decoder(kind, run, n, i)


def _key_of(key: str, run, n) -> tuple[str, int | None]:
    """(kind, i) of a data key of ``run``, kept in _KEYS once accepted (a run has a few dozen
    keys; a forged one is parsed each time it comes, never kept)."""
    r, kind, i = parse_key(key, n)
    if run is not None and r != run:
        raise WireError(f"key {key!r} of another run", "run")
    if len(_KEYS) < 4096:
        _KEYS[(key, run, n)] = (kind, i)
    return kind, i


_KEYS: dict = {}


def check(kind: str, obj, run: str | None = None, n: int | None = None) -> dict:
    """The checks of :func:`decode` applied to an already-unpacked message map (agent ids
    1..``n``; None: up to :data:`MAX_AGENTS`)."""
    n = MAX_AGENTS if n is None else n
    fast = _FAST.get(kind)
    if fast is not None:
        out = fast(obj, run, n)
        if out is not None:
            return out
    try:
        return _check_full(kind, obj, run, _n(n))
    except WireError:
        raise
    except Exception as e:         # noqa: BLE001 - a bug here must not stop a receiver
        raise WireError(f"{kind}: unexpected {type(e).__name__} in the check", "internal") \
            from None


def _check_full(kind: str, obj, run: str | None, n: int) -> dict:
    spec = FIELDS.get(kind)
    if spec is None:
        raise WireError(f"unknown message kind {kind!r}", "kind")
    if not isinstance(obj, dict):
        raise WireError(f"{kind}: not a map ({type(obj).__name__})", "map")
    v = obj.get("v")
    if isinstance(v, bool) or not isinstance(v, int) or v != VERSION:
        raise WireError(f"{kind}: wire version {v!r}, expected {VERSION}", "version")
    out = {}
    for name, typ, req, lo, hi, _desc in spec:
        if name not in obj or (obj[name] is None and not req):
            if req:
                raise WireError(f"{kind}: missing field {name!r}", "missing")
            continue
        out[name] = _check(kind, name, typ, lo, hi, obj[name], n)
    if run is not None and out["run"] != run:
        raise WireError(f"{kind}: run {out['run']!r}, expected {run!r}", "run")
    return out


_FAST = {kind: f for kind in KINDS
         if (f := fast_checker(kind, FIELDS[kind], _PLAIN, _RUN_RE.match, MAX_AGENTS, MAX_STEP,
                               MAX_LIST)) is not None}

