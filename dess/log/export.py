"""Export a recorded run (``dess export``) for other tools: a JSON-encoded MCAP copy (message
encoding ``json``, schema encoding ``jsonschema`` with the recorded JSON schemas) that Foxglove
shows as is, and one CSV per topic. Messages are exported as the live receivers' decoder
accepts them (known fields, validated); a rejected one as a marker with its reason and raw bytes.
"""
from __future__ import annotations

import base64
import csv
import io
import json
import math
import os
import shutil
from collections import Counter, defaultdict
from pathlib import Path

import msgpack

from dess.config.errors import UsageError
from dess.config.files import atomic_write_bytes
from dess.log.index import runs_in
from dess.log.reader import LogData


def _jsonable(obj):
    """msgpack value -> JSON value: bytes as base64, non-finite floats as null, keys as str."""
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, (bytes, bytearray, memoryview)):
        return base64.b64encode(bytes(obj)).decode()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, msgpack.ExtType):
        return {"ext_type": obj.code, "data_base64": base64.b64encode(obj.data).decode()}
    return obj


def message_json(payload: bytes, topic: str | None = None):
    """The JSON value of a recorded payload on ``topic``: the message as the live receivers'
    decoder (:func:`dess.runtime.wire.decode_key`, same size limit) accepts it; one it rejects
    (or on a key of no known kind) becomes a marker map with the reason and the raw bytes."""
    from dess.runtime import wire
    try:
        if topic is None:
            raise wire.WireError("no topic", "key")
        _kind, _i, msg = wire.decode_key(topic, payload, run=wire.parse_key(topic)[0])
    except wire.WireError as e:
        return {"_undecodable": True, "_rejected": e.reason, "_error": str(e)[:200],
                "_raw_base64": base64.b64encode(bytes(payload)).decode()}
    return _jsonable(msg)


def _check_out(out: Path, log: LogData) -> None:
    try:
        same = out.exists() and out.resolve() == Path(log.path).resolve()
    except OSError:
        same = False
    if same:
        raise UsageError(f"output {out} is the input log")
    if out.is_dir():
        raise UsageError(f"output {out} is a directory")


def export_json(log: LogData, out_path) -> dict:
    """JSON-encoded MCAP copy of ``log`` (same topics, times, metadata, schemas), built in memory
    and written whole."""
    from mcap.writer import CompressionType, Writer
    out = Path(out_path)
    _check_out(out, log)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UsageError(f"cannot create {out.parent}: {e.strerror or e}") from None
    buf = io.BytesIO()
    n = 0
    w = Writer(buf, compression=CompressionType.ZSTD)
    from dess import __version__
    w.start(profile="", library=f"dess {__version__} export")
    schema_ids: dict[tuple, int] = {}
    chan_ids: dict[str, int] = {}
    seq: Counter = Counter()
    for name, rec in log.metadata.items():
        w.add_metadata(name, dict(rec))
    w.add_metadata("dess.export", {"source": str(log.path), "complete": json.dumps(log.complete),
                                   "lost": log.lost, "encoding": "json"})
    for topic, log_ns, pub_ns, payload in log.messages:
        cid = chan_ids.get(topic)
        if cid is None:
            info = log.channels.get(topic)
            sname = info.schema_name if info and info.schema_name else "dess.unknown"
            sdata = info.schema_data if info and info.schema_encoding == "jsonschema" else b"{}"
            skey = (sname, sdata)
            sid = schema_ids.get(skey)
            if sid is None:
                sid = w.register_schema(name=sname, encoding="jsonschema", data=sdata or b"{}")
                schema_ids[skey] = sid
            cid = w.register_channel(topic=topic, message_encoding="json", schema_id=sid,
                                     metadata=dict(info.metadata) if info else {})
            chan_ids[topic] = cid
        seq[cid] += 1
        data = json.dumps(message_json(payload, topic), allow_nan=False,
                          separators=(",", ":")).encode()
        w.add_message(channel_id=cid, log_time=log_ns, publish_time=pub_ns, data=data,
                      sequence=seq[cid] & 0xFFFFFFFF)
        n += 1
    w.finish()
    try:
        atomic_write_bytes(out, buf.getvalue())
    except OSError as e:
        raise UsageError(f"cannot write {out}: {e.strerror or e}") from None
    return {"out": str(out), "messages": n, "topics": len(chan_ids)}


def _flatten(prefix: str, v, row: dict) -> None:
    if isinstance(v, dict):
        for k, x in v.items():
            _flatten(f"{prefix}.{k}" if prefix else str(k), x, row)
    elif isinstance(v, list):
        row[prefix] = json.dumps(v, separators=(",", ":"))
    else:
        row[prefix] = v


def _cell(v) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)
    return str(v)


def csv_name(topic: str, strip_run: str | None) -> str:
    t = topic
    if strip_run is not None and t.startswith(f"dess/{strip_run}/"):
        t = t[len(f"dess/{strip_run}/"):]
    safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in t.replace("/", "_"))
    return (safe or "topic") + ".csv"


def export_csv(log: LogData, out_dir) -> dict:
    """One CSV per topic in ``out_dir``: log_time_ns, publish_time_ns, then the message's fields
    (nested maps flattened with '.', lists as JSON text). Written to a temporary directory and
    moved into place."""
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise UsageError(f"--csv {out} exists and is not a directory")
    runs = runs_in(log)
    strip = runs[0] if len(runs) == 1 else None
    rows: dict[str, list[dict]] = defaultdict(list)
    for topic, log_ns, pub_ns, payload in log.messages:
        row = {"log_time_ns": log_ns, "publish_time_ns": pub_ns}
        _flatten("", message_json(payload, topic), row)
        rows[topic].append(row)
    names: dict[str, str] = {}
    used_names: set[str] = set()
    for topic in sorted(rows):
        name = csv_name(topic, strip)
        base, i = name[:-4], 2
        while name in used_names:
            name = f"{base}_{i}.csv"
            i += 1
        used_names.add(name)
        names[topic] = name
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        tmpd = out.parent / f".{out.name}.tmp{os.getpid()}"
        if tmpd.exists():
            shutil.rmtree(tmpd)
        tmpd.mkdir()
    except OSError as e:
        raise UsageError(f"cannot write {out}: {e.strerror or e}") from None
    try:
        for topic, rs in rows.items():
            cols: dict[str, None] = {}
            for r in rs:
                for c in r:
                    cols.setdefault(c, None)
            with open(tmpd / names[topic], "w", newline="") as f:
                wr = csv.writer(f)
                wr.writerow(list(cols))
                for r in rs:
                    wr.writerow([_cell(r.get(c)) for c in cols])
        if not out.exists():
            os.replace(tmpd, out)
        else:
            for name in names.values():
                os.replace(tmpd / name, out / name)
            shutil.rmtree(tmpd, ignore_errors=True)
    except OSError as e:
        shutil.rmtree(tmpd, ignore_errors=True)
        raise UsageError(f"cannot write {out}: {e.strerror or e}") from None
    except BaseException:
        shutil.rmtree(tmpd, ignore_errors=True)
        raise
    return {"out": str(out), "files": len(names), "messages": len(log.messages),
            "topics": {t: names[t] for t in sorted(names)}}

