"""Recording a run to MCAP: :class:`McapRecorder` (the file writer) and :func:`record_main`
(the Zenoh recorder process behind ``dess record``).

File layout (read back with :mod:`dess.log.reader`):

* one MCAP channel per Zenoh key, topic = key, message encoding ``msgpack``, schema encoding
  ``jsonschema`` holding the JSON schema of the key's kind (``dess.runtime.wire.SCHEMAS``); a key of no
  known kind gets the permissive schema ``{}`` (schema name ``dess.unknown``);
* log_time = wall-clock receive time (ns since the Unix epoch), publish_time = simulated time
  ``t`` of the message (ns), or the log time when the payload has no usable ``t``;
* payloads are the raw bytes seen on the wire, bad ones included;
* metadata records: whatever the caller passes (the resolved run configuration as JSON),
  ``dess.versions`` (dess, zenoh, python, mcap, git revision) and, written at a clean close,
  ``dess.recording.end`` (message counts, stop reason). Without a ``dess.scenario`` record from
  the caller (processes started by hand), the recorder takes the run's configuration from the
  plant (:func:`config_metadata`: the ``plant/config`` message, heard or asked for) and writes
  the same ``dess.scenario`` and ``dess.run`` records ``dess run`` hands over, plus
  ``dess.plant.versions``;
* zstd chunks, closed and flushed to the OS every ``flush_interval_s`` (default 0.5 s) so a
  SIGKILLed recorder loses at most the open chunk (≈ the last flush interval).
"""
from __future__ import annotations

import json
import math
import os
import platform
import signal
import subprocess
import sys
import threading
import time
from collections import Counter
from pathlib import Path
from typing import Any, Mapping, Sequence

import msgpack
from mcap.writer import CompressionType, Writer

from dess.config.errors import UsageError

MESSAGE_ENCODING = "msgpack"
SCHEMA_ENCODING = "jsonschema"
UNKNOWN_SCHEMA_NAME = "dess.unknown"
DONE_GRACE_S = 0.3
CONFIG_QUERY_EVERY_S = 0.5         # ask the plant for its config until it answers
SCENARIO_RECORD = "dess.scenario"
RUN_RECORD = "dess.run"
PLANT_VERSIONS_RECORD = "dess.plant.versions"
_MAX_PUBLISH_T_S = 1.8e10          # keeps t * 1e9 inside uint64


# --------------------------------------------------------------------------------------------
# metadata helpers


from dess.runtime.versions import git_revision, versions_metadata  # noqa: E402,F401  (re-exported)


def normalize_metadata(metadata: Mapping[str, Any] | None) -> dict[str, dict[str, str]]:
    """MCAP metadata records are maps str -> str. A value that already is such a map is kept;
    anything else (a config dict with numbers, a list, ...) becomes ``{"json": <JSON text>}``.
    """
    out: dict[str, dict[str, str]] = {}
    for name, value in (metadata or {}).items():
        if isinstance(value, Mapping) and all(isinstance(k, str) and isinstance(v, str)
                                              for k, v in value.items()):
            out[str(name)] = dict(value)
        else:
            try:
                out[str(name)] = {"json": json.dumps(value, sort_keys=True, allow_nan=False)}
            except (TypeError, ValueError) as e:
                raise UsageError(f"metadata {name!r} is not JSON-able: {e}") from None
    return out


def config_metadata(msg: Mapping[str, Any]) -> dict[str, dict[str, str]]:
    """The metadata records of a decoded ``config`` message: ``dess.scenario`` and ``dess.run``
    as ``dess run`` writes them (``{"json": ...}``), ``dess.plant.versions`` as a str map."""
    meta: dict[str, Any] = {SCENARIO_RECORD: msg["scenario"]}
    if "options" in msg:
        meta[RUN_RECORD] = msg["options"]
    out = normalize_metadata(meta)
    v = msg.get("versions")
    if isinstance(v, Mapping):
        out[PLANT_VERSIONS_RECORD] = {str(k): x if isinstance(x, str) else json.dumps(x)
                                      for k, x in v.items()}
    return out


def _wire():
    from dess.runtime import wire
    return wire


def publish_time_ns(payload: bytes, log_time_ns: int) -> tuple[int, Any, bool]:
    """(publish time in ns, decoded map or None, whether the time came from the payload).
    The publish time is the payload's simulated ``t``; it falls back to ``log_time_ns`` when
    the payload is not a msgpack map with a finite ``t >= 0``."""
    try:
        m = msgpack.unpackb(payload, raw=False, strict_map_key=False)
    except Exception:
        return log_time_ns, None, False
    if not isinstance(m, dict):
        return log_time_ns, None, False
    t = m.get("t")
    if isinstance(t, (int, float)) and not isinstance(t, bool) and math.isfinite(t) \
            and 0.0 <= t < _MAX_PUBLISH_T_S:
        return int(round(t * 1e9)), m, True
    return log_time_ns, m, False


# --------------------------------------------------------------------------------------------
# the file writer


class McapRecorder:
    """Writes dess messages to an MCAP file at ``path`` (parent directories are created).

    ``write(key, payload, log_time_ns, publish_time_ns)`` adds one message (a channel is
    registered on first sight of a key); call ``maybe_flush()`` regularly (it is cheap): every
    ``flush_interval_s`` it closes the open chunk and flushes the file to the OS, so after a
    SIGKILL the file is readable up to the last flushed chunk. ``close()`` writes the summary
    and index (idempotent). ``fsync=True`` also fsyncs at each flush (power-loss safety; costs
    a disk sync per flush).
    """

    def __init__(self, path: str | os.PathLike, metadata: Mapping[str, Mapping[str, str]] | None = None,
                 chunk_size: int = 64 * 1024, flush_interval_s: float = 0.5, *,
                 fsync: bool = False, add_versions: bool = True):
        if not (flush_interval_s > 0 and math.isfinite(flush_interval_s)):
            raise UsageError(f"flush interval must be a positive number of seconds, got {flush_interval_s!r}")
        self.path = Path(path)
        meta = normalize_metadata(metadata)
        if add_versions and "dess.versions" not in meta:
            meta["dess.versions"] = versions_metadata()
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file = open(self.path, "wb")
        except OSError as e:
            raise UsageError(f"cannot write {self.path}: {e.strerror or e}") from None
        self._writer = Writer(self._file, chunk_size=int(chunk_size),
                              compression=CompressionType.ZSTD)
        from dess import __version__ as dess_version
        self._writer.start(profile="", library=f"dess {dess_version}")
        for name, rec in meta.items():
            self._writer.add_metadata(name, rec)
        self.flush_interval_s = float(flush_interval_s)
        self._fsync = bool(fsync)
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self._seq: dict[int, int] = {}
        self.counts: Counter[str] = Counter()     # messages per key
        self.n_messages = 0
        self.n_flushes = 0
        self.closed = False
        self._file.flush()                         # header + metadata are on disk at once
        self._last_flush = time.monotonic()

    # -- channels ------------------------------------------------------------------------------
    def _schema_id(self, kind: str | None) -> int:
        name = f"dess.{kind}" if kind else UNKNOWN_SCHEMA_NAME
        sid = self._schemas.get(name)
        if sid is None:
            schema: Any = {}
            if kind:
                schema = _wire().SCHEMAS.get(kind, {})
            data = json.dumps(schema, sort_keys=True).encode()
            sid = self._writer.register_schema(name=name, encoding=SCHEMA_ENCODING, data=data)
            self._schemas[name] = sid
        return sid

    def _channel_id(self, key: str) -> int:
        try:
            wire = _wire()
            try:
                kind = wire.kind_of(key)
            except wire.WireError:
                kind = None
        except ImportError:
            kind = None
        sid = self._schema_id(kind)
        cid = self._writer.register_channel(topic=key, message_encoding=MESSAGE_ENCODING,
                                            schema_id=sid, metadata={"kind": kind or ""})
        self._channels[key] = cid
        self._seq[cid] = 0
        return cid

    # -- messages ------------------------------------------------------------------------------
    def write(self, key: str, payload: bytes, log_time_ns: int, publish_time_ns: int) -> None:
        if self.closed:
            raise ValueError("recorder is closed")
        cid = self._channels.get(key)
        if cid is None:
            cid = self._channel_id(key)
        seq = self._seq[cid] = (self._seq[cid] + 1) & 0xFFFFFFFF
        self._writer.add_message(channel_id=cid, log_time=int(log_time_ns), data=bytes(payload),
                                 publish_time=int(publish_time_ns), sequence=seq)
        self.counts[key] += 1
        self.n_messages += 1

    def add_metadata(self, name: str, data: Mapping[str, Any]) -> None:
        """One more metadata record (values that are not str are JSON-encoded)."""
        rec = {str(k): v if isinstance(v, str) else json.dumps(v, sort_keys=True)
               for k, v in data.items()}
        self._writer.add_metadata(name, rec)

    # -- flushing ------------------------------------------------------------------------------
    def flush(self) -> None:
        """Close the open chunk (if it holds a message) and push all bytes to the OS."""
        w = self._writer
        if hasattr(w, "flush"):                     # mcap >= 1.6: public Writer.flush()
            w.flush()
        else:                                       # older mcap: the name-mangled privates
            w._Writer__finalize_chunk()             # type: ignore[attr-defined]
            w._Writer__flush()                      # type: ignore[attr-defined]
        self._file.flush()
        if self._fsync:
            os.fsync(self._file.fileno())
        self.n_flushes += 1
        self._last_flush = time.monotonic()

    def maybe_flush(self, now: float | None = None) -> bool:
        """Flush if ``flush_interval_s`` has passed since the last flush (monotonic clock)."""
        if self.closed:
            return False
        if (time.monotonic() if now is None else now) - self._last_flush >= self.flush_interval_s:
            self.flush()
            return True
        return False

    def close(self, end_metadata: Mapping[str, Any] | None = None) -> None:
        """Finish the file (last chunk, summary, indexes, footer), fsync and close it."""
        if self.closed:
            return
        self.closed = True
        try:
            if end_metadata is not None:
                self.add_metadata("dess.recording.end", end_metadata)
            self._writer.finish()
            self._file.flush()
            try:
                os.fsync(self._file.fileno())
            except OSError:
                pass
        finally:
            self._file.close()

    def __enter__(self) -> "McapRecorder":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# --------------------------------------------------------------------------------------------
# the recorder process

def default_out_path(run_id: str) -> Path:
    return Path("logs") / run_id / "run.mcap"


from dataclasses import dataclass  # noqa: E402  (the process part of this module)


@dataclass
class RecorderOptions:
    """What the recorder process (``dess record``) needs."""
    run: str
    transport: Any = None               # dess.runtime.transport.TransportOptions
    out: str | os.PathLike | None = None              # default logs/<run>/run.mcap
    metadata: Mapping[str, Any] | None = None
    ready_file: str | os.PathLike | None = None
    stop_after_done: bool = True
    print_counts: bool = False
    max_duration_s: float | None = None
    flush_interval_s: float = 0.5
    chunk_size: int = 64 * 1024
    poll_s: float = 0.002

    @property
    def out_path(self) -> Path:
        return Path(self.out) if self.out is not None else default_out_path(self.run)


class _Recorder:
    """The recorder's role on its session (see :func:`record_main`)."""

    def __init__(self, opts: RecorderOptions, meta: dict, session, stop):
        import queue

        import zenoh
        wire = _wire()
        self.wire, self.opts, self.meta, self.session, self.stop = wire, opts, meta, session, stop
        run = opts.run
        self.out = opts.out_path
        self.rec = McapRecorder(self.out, meta, chunk_size=opts.chunk_size,
                                flush_interval_s=opts.flush_interval_s)
        self.status_key = wire.status_key(run)
        self.config_key = wire.config_key(run)
        # no scenario from the caller: take the plant's configuration (heard on the
        # subscription, or asked for: a recorder started after the plant's put)
        self.want_config = SCENARIO_RECORD not in meta
        self.config_from = ""
        self.asked_at = -1e9
        self.replies: queue.SimpleQueue = queue.SimpleQueue()
        self.done_seen_at: float | None = None
        self.n_bad_t = 0
        self.why = ""
        self.counts: dict = {}
        self.sub = session.declare_subscriber(wire.all_keys(run), zenoh.handlers.FifoChannel(16384))

    def wake(self) -> None:
        pass                            # the loop polls the stop flag

    def _take_config(self, payload, how: str) -> None:
        wire = self.wire
        try:
            recs = config_metadata(wire.decode("config", payload, run=self.opts.run))
        except (wire.WireError, UsageError):
            return
        for name, r in recs.items():
            if name not in self.meta:
                self.rec.add_metadata(name, r)
        self.want_config = False
        self.config_from = how

    def _ask_config(self, now: float) -> None:
        while not self.replies.empty():
            r = self.replies.get_nowait()
            if self.want_config and r.ok is not None:
                self._take_config(r.ok.payload.to_bytes(), "query")
        if self.want_config and now - self.asked_at >= CONFIG_QUERY_EVERY_S:
            self.asked_at = now
            try:
                self.session.get(self.config_key, self.replies.put, timeout=CONFIG_QUERY_EVERY_S)
            except Exception:           # a closing session: try again next time
                pass

    def _drain(self, limit: int = 1000) -> int:
        """Record up to ``limit`` queued samples (bounded, so a flood cannot starve the flush
        timer and the stop checks)."""
        n = 0
        while n < limit:
            sample = self.sub.try_recv()
            if sample is None:
                return n
            log_ns = time.time_ns()
            key = str(sample.key_expr)
            payload = sample.payload.to_bytes()
            pub_ns, m, has_t = publish_time_ns(payload, log_ns)
            if not has_t:
                self.n_bad_t += 1
            self.rec.write(key, payload, log_ns, pub_ns)
            if key == self.config_key and self.want_config:
                self._take_config(payload, "message")
            if (key == self.status_key and self.done_seen_at is None and isinstance(m, dict)
                    and m.get("done") is True):
                self.done_seen_at = time.monotonic()
                self.why = self.why or self.stop.name or "done"
            n += 1
        return n

    def serve(self) -> None:
        o, stop = self.opts, self.stop
        t_start = time.monotonic()
        while not stop:
            got = self._drain()
            self.rec.maybe_flush()
            now = time.monotonic()
            if self.want_config:
                self._ask_config(now)
            if (o.stop_after_done and self.done_seen_at is not None
                    and now - self.done_seen_at >= DONE_GRACE_S):
                break
            if o.max_duration_s is not None and now - t_start >= o.max_duration_s:
                self.why = self.why or self.stop.name or "max_duration"
                break
            if not got:
                time.sleep(o.poll_s)
        self._drain(limit=100_000)               # whatever already arrived (bounded)
        if self.want_config:                     # a reply still on its way
            self._ask_config(time.monotonic())

    def close(self) -> None:
        """Undeclare, then finish the file with the counts (``dess.recording.end``)."""
        wire = self.wire
        try:
            self.sub.undeclare()
        except Exception:
            pass
        why = self.why or self.stop.name or "error"
        counts = {"messages": self.rec.n_messages, "keys": len(self.rec.counts),
                  "no_sim_time": self.n_bad_t, "stopped": why}
        by_kind: Counter[str] = Counter()
        for key, c in self.rec.counts.items():
            try:
                by_kind[wire.kind_of(key)] += c
            except wire.WireError:
                by_kind["unknown"] += c
        counts["by_kind"] = dict(sorted(by_kind.items()))
        counts["config"] = ("given" if SCENARIO_RECORD in self.meta
                            else self.config_from or "not received")
        if self.want_config:
            sys.stderr.write(f"dess record: warning: no configuration from the plant of "
                             f"run {self.opts.run}: {self.out} holds no scenario (give it with "
                             f"--metadata-json)\n")
        self.rec.close(end_metadata={k: v if isinstance(v, str) else json.dumps(v)
                                     for k, v in counts.items()})
        self.counts = counts


def record_main(opts: RecorderOptions, stop_event: threading.Event | None = None) -> int:
    """Record every sample under ``dess/<run>/**`` to ``opts.out`` until SIGINT/SIGTERM,
    ``stop_event``, ``max_duration_s`` or (``stop_after_done``) the plant's status with
    ``done=True`` plus a 0.3 s grace. Returns 0. The ready file (JSON: pid, out, key) is written
    once the subscriber and the liveliness token ``alive/recorder`` are declared.

    ``metadata``: name -> record; str->str maps are stored as they are, anything else (e.g.
    the resolved run configuration) as ``{"json": ...}``. Signal handlers are installed only
    when called from the main thread (and restored afterwards).
    """
    from dess.runtime.process import run_process
    from dess.runtime.transport import TransportOptions
    from dess.runtime.wire import run_id_arg
    run_id_arg(opts.run)
    t = opts.transport or TransportOptions(listening_mode="peer")
    meta = normalize_metadata(opts.metadata)
    meta.setdefault("dess.recording", {
        "run": opts.run, "mode": t.session_mode, "connect": json.dumps(list(t.connect)),
        "listen": json.dumps(list(t.listen)),
        "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    })
    wire = _wire()
    role = None

    def build(session, stop):
        nonlocal role
        role = _Recorder(opts, meta, session, stop)
        return role

    run_process(t, build, alive=wire.alive_key(opts.run, "recorder"),
                ready_file=opts.ready_file,
                ready_info={"out": str(opts.out_path), "key": wire.all_keys(opts.run)},
                stop_event=stop_event)
    if opts.print_counts:
        sys.stdout.write(json.dumps({"out": str(opts.out_path), **role.counts},
                                    sort_keys=True) + "\n")
        sys.stdout.flush()
    return 0
