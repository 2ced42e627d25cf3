"""Writing a run to an MCAP file: :class:`McapRecorder` (the file writer) and the metadata
records it holds (:func:`versions_metadata`, :func:`normalize_metadata`, :func:`config_metadata`).
The Zenoh process that feeds it is :mod:`dess.log.recorder`.

File layout (read back with :mod:`dess.log.reader`):

* one MCAP channel per Zenoh key, topic = key, message encoding ``msgpack``, schema encoding
  ``jsonschema`` holding the JSON schema of the key's kind (``dess.runtime.wire.SCHEMAS``); a key of no
  known kind gets the permissive schema ``{}`` (schema name ``dess.unknown``);
* log_time = wall-clock receive time (ns since the Unix epoch), publish_time = simulated time
  ``t`` of the message (ns), or the log time when the payload has no usable ``t``
  (:func:`publish_time_ns`);
* payloads are the raw bytes seen on the wire, bad ones included;
* metadata records: whatever the caller passes (the resolved run configuration as JSON),
  ``dess.versions`` (dess, zenoh, python, mcap, git revision) and, written at a clean close,
  ``dess.recording.end``;
* zstd chunks, closed and flushed to the OS every ``flush_interval_s`` (default 0.5 s) so a
  SIGKILLed writer loses at most the open chunk (≈ the last flush interval) for dess's own
  (linear) reader.

:class:`SegmentedRecorder` (what the recorder process uses) writes a run as segment files
``run-000.mcap``, ``run-001.mcap``, ... (for ``--out run.mcap``), each a complete indexed MCAP
file closed every ``segment_s`` (default 1 s): after a SIGKILL every closed segment is readable by
any MCAP reader (``mcap.reader.make_reader``), and only the open one is truncated (read by
:mod:`dess.log.reader` to its last flushed chunk, rebuilt by ``dess recover``). Every segment
holds all metadata records known when it opens, plus ``dess.segment`` (its index), and first the
channels of the segments before it, in their order (the same ids; sequence numbers go on); a
restarted recorder continues after the highest index on disk. :func:`segment_files` lists a run's files.
At a clean close the segments (every recorder's, after a restart) are joined into the one
standard MCAP file ``run.mcap`` (:func:`dess.log.segments.join_segments`: one recorder's chunks
copied as they are, written atomically,
then the segments are removed), so after a clean run the log is that one file, which the mcap CLI and Foxglove
open; segments stay only after a crash (``dess recover`` joins them).
"""
from __future__ import annotations

import json
import math
import os
import re
import time
from collections import Counter
from pathlib import Path
from typing import Any, Mapping

import msgpack
from mcap.writer import CompressionType, Writer

from dess.config.errors import UsageError
from dess.log.fast_messages import FastMessages

MESSAGE_ENCODING = "msgpack"
SCHEMA_ENCODING = "jsonschema"
UNKNOWN_SCHEMA_NAME = "dess.unknown"
SCENARIO_RECORD = "dess.scenario"
RUN_RECORD = "dess.run"
PLANT_VERSIONS_RECORD = "dess.plant.versions"
_MAX_PUBLISH_T_S = 1.8e10          # keeps t * 1e9 inside uint64


# --------------------------------------------------------------------------------------------
# metadata helpers


from dess.runtime.versions import versions_metadata  # noqa: E402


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
                 fsync: bool = False, add_versions: bool = True,
                 channels: Mapping[str, int] | None = None):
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
            from dess.runtime.process import is_disk_full
            if is_disk_full(e):
                raise                   # the recorder stops on it (dess.log.recorder)
            raise UsageError(f"cannot write {self.path}: {e.strerror or e}") from None
        self._writer = Writer(self._file, chunk_size=int(chunk_size),
                              compression=CompressionType.ZSTD)
        from dess import __version__ as dess_version
        self._writer.start(profile="", library=f"dess {dess_version}")
        fast = FastMessages(self._writer, int(chunk_size))
        self._fast = fast if fast.ok else None
        self._add = fast.add if fast.ok else self._library_add
        for name, rec in meta.items():
            self._writer.add_metadata(name, rec)
        self.flush_interval_s = float(flush_interval_s)
        self._fsync = bool(fsync)
        self._channels: dict[str, list] = {}     # key -> [channel id, messages written, sequence base]
        self._schemas: dict[str, int] = {}
        # the channels of the segments before this one, in their order, with their message counts:
        # the same ids (and schema ids), and the sequence numbers go on (dess.log.segments copies
        # the segments' chunks as they are)
        for key, n in (channels or {}).items():
            self._channel_id(key)[2] = int(n)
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
            sid = self._call(self._writer.register_schema, name=name, encoding=SCHEMA_ENCODING,
                             data=data)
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
        cid = self._call(self._writer.register_channel, topic=key,
                         message_encoding=MESSAGE_ENCODING, schema_id=sid,
                         metadata={"kind": kind or ""})
        ch = self._channels[key] = [cid, 0, 0]
        return ch

    def _call(self, fn, *args, **kw):
        """A call on the mcap writer, after the messages noted by the fast path."""
        return self._fast.call(fn, *args, **kw) if self._fast is not None else fn(*args, **kw)

    @property
    def counts(self) -> Counter:
        """Messages written per key."""
        return Counter({key: ch[1] for key, ch in self._channels.items() if ch[1]})

    def keys(self) -> list[str]:
        """The keys of the file's channels, in channel-id order."""
        return list(self._channels)

    # -- messages ------------------------------------------------------------------------------
    def write(self, key: str, payload: bytes, log_time_ns: int, publish_time_ns: int) -> None:
        if self.closed:
            raise ValueError("recorder is closed")
        ch = self._channels.get(key) or self._channel_id(key)
        ch[1] = n = ch[1] + 1
        self._add(ch[0], int(log_time_ns), bytes(payload), int(publish_time_ns),
                  (ch[2] + n) & 0xFFFFFFFF)
        self.n_messages += 1

    def _library_add(self, channel_id: int, log_time: int, data: bytes, publish_time: int,
                     sequence: int) -> None:
        self._writer.add_message(channel_id=channel_id, log_time=log_time, data=data,
                                 publish_time=publish_time, sequence=sequence)

    def add_metadata(self, name: str, data: Mapping[str, Any]) -> None:
        """One more metadata record (values that are not str are JSON-encoded)."""
        rec = {str(k): v if isinstance(v, str) else json.dumps(v, sort_keys=True)
               for k, v in data.items()}
        self._call(self._writer.add_metadata, name, rec)

    # -- flushing ------------------------------------------------------------------------------
    def flush(self) -> None:
        """Close the open chunk (if it holds a message) and push all bytes to the OS."""
        w = self._writer
        if hasattr(w, "flush"):                     # mcap >= 1.6: public Writer.flush()
            self._call(w.flush)
        else:                                       # older mcap: the name-mangled privates
            self._call(w._Writer__finalize_chunk)   # type: ignore[attr-defined]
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
            self._call(self._writer.finish)
            self._file.flush()
            try:
                os.fsync(self._file.fileno())
            except OSError:
                pass
        finally:
            self._file.close()

    def abandon(self) -> None:
        """Close the file without finishing it (no space left to write its summary): what was
        flushed stays readable by dess's reader and ``dess recover``."""
        self.closed = True
        try:
            self._file.close()
        except OSError:
            pass

    def __enter__(self) -> "McapRecorder":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# --------------------------------------------------------------------------------------------
# segment files

SEGMENT_S = 1.0                     # a segment is closed (complete, indexed) every second
SEGMENT_RECORD = "dess.segment"


def segment_path(base: str | os.PathLike, index: int) -> Path:
    """``run.mcap`` -> ``run-007.mcap`` (segment 7)."""
    b = Path(base)
    return b.with_name(f"{b.stem}-{index:03d}{b.suffix or '.mcap'}")


def _segment_re(base: Path):
    return re.compile(re.escape(base.stem) + r"-(\d{3,})" + re.escape(base.suffix or ".mcap") + "$")


def segment_files(base: str | os.PathLike) -> list[Path]:
    """The files of the log ``base`` in order: ``base`` itself if it is a file, then its
    segments ``<stem>-NNN.mcap`` by index (a missing base with no segments: [])."""
    b = Path(base)
    out = [b] if b.is_file() else []
    try:
        names = list(b.parent.iterdir()) if b.parent.is_dir() else []
    except OSError:
        names = []
    rx = _segment_re(b)
    segs = sorted((int(m.group(1)), p) for p in names if (m := rx.match(p.name)) and p.is_file())
    return out + [p for _i, p in segs]


def next_segment_index(base: str | os.PathLike) -> int:
    """One past the highest segment index on disk (0 if none): where a restarted recorder
    goes on."""
    b = Path(base)
    rx = _segment_re(b)
    try:
        idx = [int(m.group(1)) for p in b.parent.iterdir() if (m := rx.match(p.name))]
    except OSError:
        idx = []
    return max(idx, default=-1) + 1


class SegmentedRecorder:
    """The :class:`McapRecorder` interface over segment files (see the module docstring):
    ``write``, ``add_metadata``, ``maybe_flush``, ``flush``, ``close(end_metadata)``,
    ``counts``, ``n_messages``; ``files`` lists the segments written. The first segment is
    opened at once (header and metadata on disk); after a segment is closed the next one is
    opened by the next message, so a quiet recorder leaves no empty truncated file."""

    def __init__(self, base: str | os.PathLike,
                 metadata: Mapping[str, Mapping[str, str]] | None = None,
                 chunk_size: int = 64 * 1024, flush_interval_s: float = 0.5,
                 segment_s: float = SEGMENT_S, *, fsync: bool = False,
                 first_index: int | None = None):
        if not (segment_s > 0 and math.isfinite(segment_s)):
            raise UsageError(f"segment length must be a positive number of seconds, got {segment_s!r}")
        self.path = Path(base)
        meta = normalize_metadata(metadata)
        if "dess.versions" not in meta:
            meta["dess.versions"] = versions_metadata()      # once (it may ask git)
        self._meta = meta
        self._kw = dict(chunk_size=chunk_size, flush_interval_s=flush_interval_s, fsync=fsync,
                        add_versions=False)
        self.segment_s = float(segment_s)
        self.index = next_segment_index(self.path) if first_index is None else int(first_index)
        self.files: list[Path] = []
        self._closed_counts: Counter[str] = Counter()     # messages per key, closed segments
        self._closed_n = 0
        self._keys: dict[str, int] = {}                  # key -> its messages, closed segments
        self.closed = False
        self._seg: McapRecorder | None = None
        self._seg_t0 = 0.0
        self.joined: Path | None = None
        self.join_error = ""
        self._open()

    def _open(self) -> McapRecorder:
        p = segment_path(self.path, self.index)
        meta = {**self._meta, SEGMENT_RECORD: {"index": str(self.index), "base": self.path.name}}
        self._seg = McapRecorder(p, meta, **self._kw, channels=self._keys)
        self.files.append(p)
        self.index += 1
        self._seg_t0 = time.monotonic()
        return self._seg

    def _close_segment(self, end_metadata=None) -> None:
        seg = self._seg
        seg.close(end_metadata=end_metadata)        # (an OSError: still open, for abandon)
        self._seg = None
        self._closed_counts.update(seg.counts)
        self._closed_n += seg.n_messages
        for key in seg.keys():              # every key so far, in its channel order
            self._keys[key] = self._closed_counts[key]

    @property
    def current(self) -> Path | None:
        """The open segment (None between segments)."""
        return self._seg.path if self._seg is not None else None

    def write(self, key: str, payload: bytes, log_time_ns: int, publish_time_ns: int) -> None:
        if self.closed:
            raise ValueError("recorder is closed")
        (self._seg or self._open()).write(key, payload, log_time_ns, publish_time_ns)

    @property
    def counts(self) -> Counter:
        """Messages written per key, in all segments."""
        return self._closed_counts + self._seg.counts if self._seg is not None \
            else Counter(self._closed_counts)

    @property
    def n_messages(self) -> int:
        return self._closed_n + (self._seg.n_messages if self._seg is not None else 0)

    def add_metadata(self, name: str, data: Mapping[str, Any]) -> None:
        rec = {str(k): v if isinstance(v, str) else json.dumps(v, sort_keys=True)
               for k, v in data.items()}
        self._meta[name] = rec                  # and in every later segment
        if self._seg is not None:
            self._seg.add_metadata(name, rec)

    def flush(self) -> None:
        if self._seg is not None:
            self._seg.flush()

    def rotate(self) -> None:
        """Close the open segment (complete, indexed); the next message opens another."""
        if self._seg is not None:
            self._close_segment()

    def maybe_flush(self, now: float | None = None) -> bool:
        """Every ``segment_s``: close the open segment if it holds a message; else flush the
        open chunk every ``flush_interval_s``."""
        if self.closed or self._seg is None:
            return False
        now = time.monotonic() if now is None else now
        if now - self._seg_t0 >= self.segment_s and self._seg.n_messages:
            self.rotate()
            return True
        return self._seg.maybe_flush(now)

    def close(self, end_metadata: Mapping[str, Any] | None = None, join=None) -> None:
        """Close the open segment with ``dess.recording.end`` (a last segment is opened for
        it if none is open), then join every segment on disk into the base file with
        ``join(base)`` (:func:`dess.log.segments.join_segments`; ``joined`` is its path, None
        if the join failed: the segments stay, ``join_error`` says why)."""
        if self.closed:
            return
        if self._seg is None and end_metadata is not None:
            self._open()
        self.closed = True
        if self._seg is not None:
            self._close_segment(end_metadata)
        if join is not None:
            try:
                self.joined = join(self.path)
                self.files = [self.joined]
            except (OSError, UsageError) as e:
                self.join_error = getattr(e, "strerror", None) or str(e)

    def abandon(self) -> None:
        """Close the open segment without finishing it (:meth:`McapRecorder.abandon`)."""
        self.closed = True
        if self._seg is not None:
            self._closed_counts.update(self._seg.counts)
            self._closed_n += self._seg.n_messages
            self._seg.abandon()
            self._seg = None

    def __enter__(self) -> "SegmentedRecorder":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

