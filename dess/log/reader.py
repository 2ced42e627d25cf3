"""Reading dess MCAP logs, tolerant of truncation (a recorder killed mid-run).

:func:`read_log` returns every message in file order (= receive order). A file with a valid
footer and summary is read with mcap's normal (seeking) reader; anything else - no footer,
a record cut short, a chunk failing its CRC - is read by a linear scan that keeps every
complete chunk and stops at the first broken record. ``LogData.complete`` says which case it
was and ``LogData.lost`` describes what could not be read.

A clean run's log is one file, ``run.mcap`` (the recorder joins its segments at its close).
A run whose recorder crashed leaves segments (``run-000.mcap``, ``run-001.mcap``, ... by
:class:`dess.log.writer.SegmentedRecorder`); they are read as one log: :func:`read_log` takes the
base name (``run.mcap``: the file itself when it exists, else its segments), a run folder, one
file or a list of files, and joins the segments in order (messages, channels, metadata; ``lost`` names every
damaged segment).
"""
from __future__ import annotations

import io
import struct
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Header, Message, Metadata, Schema
from mcap.stream_reader import breakup_chunk

from dess.config.errors import UsageError
from dess.config.files import read_input

MAGIC = bytes([137, 77, 67, 65, 80, 48, 13, 10])


@dataclass(frozen=True)
class ChannelInfo:
    topic: str
    message_encoding: str
    schema_name: str
    schema_encoding: str
    schema_data: bytes = b""
    metadata: dict = field(default_factory=dict)


@dataclass
class LogData:
    path: str
    messages: list[tuple[str, int, int, bytes]]     # (topic, log_time_ns, publish_time_ns, payload)
    metadata: dict[str, dict[str, str]]             # name -> record (a repeated name: last wins)
    channels: dict[str, ChannelInfo]                # topic -> channel / schema description
    complete: bool                                  # valid footer + summary, everything read
    lost: str = ""                                  # "" if complete, else what could not be read
    library: str = ""                               # MCAP header library string
    files: list[str] = field(default_factory=list)  # the files read (one, or the segments)

    def topics(self) -> list[str]:
        return sorted(self.channels)

    def count(self, topic: str | None = None) -> int:
        if topic is None:
            return len(self.messages)
        return sum(1 for m in self.messages if m[0] == topic)


def _fmt_ns(log_ns: int) -> str:
    s = log_ns / 1e9
    return time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(s)) + f".{int(log_ns % 1_000_000_000) // 1_000_000:03d}Z"


def _opname(op: int) -> str:
    try:
        return Opcode(op).name
    except ValueError:
        return f"opcode 0x{op:02x}"


def log_files(path) -> list[Path]:
    """The files of a log: ``path`` a list of files, a run folder (its ``run.mcap`` and
    segments), or a file / base name (itself if it exists, then its segments ``<stem>-NNN``).
    UsageError if there is none."""
    from dess.log.writer import segment_files
    if isinstance(path, (list, tuple)):
        files = [Path(x) for x in path]
        if not files:
            raise UsageError("no log file given")
        return files
    p = Path(path)
    if p.is_dir():
        p = p / "run.mcap"
        if not segment_files(p):
            raise UsageError(f"{p.parent} is a directory without run.mcap (or run-NNN.mcap "
                             f"segments)")
    if p.is_file():                 # a joined log (a clean run): the one file, nothing else
        return [p]
    files = segment_files(p)        # a crashed run: its segments
    return files or [p]


def read_log(path) -> LogData:
    """Read a dess log (one MCAP file, or the segments of one run: see :func:`log_files`).
    Raises UsageError if a file cannot be opened or is not MCAP."""
    files = log_files(path)
    if len(files) == 1:
        return read_file(files[0])
    parts = [read_file(f) for f in files]
    msgs, meta, chans, lost = [], {}, {}, []
    for f, part in zip(files, parts):
        msgs.extend(part.messages)
        meta.update(part.metadata)
        for t, c in part.channels.items():
            chans.setdefault(t, c)
        if not part.complete:
            lost.append(f"segment {f.name}: {part.lost}")
    meta.pop("dess.segment", None)
    base = Path(path) if not isinstance(path, (list, tuple)) else files[0]
    return LogData(str(base), msgs, meta, chans, not lost, "; ".join(lost), parts[0].library,
                   [str(f) for f in files])


def read_file(path: str | Path) -> LogData:
    """Read one dess MCAP file. Raises UsageError if it cannot be opened or is not MCAP."""
    p = Path(path)
    data = read_input(p)
    if len(data) < len(MAGIC) or data[:len(MAGIC)] != MAGIC:
        raise UsageError(f"{p} is not an MCAP file")
    if data.endswith(MAGIC) and len(data) >= 2 * len(MAGIC) + 9:
        log = _read_indexed(p, data)
        if log is not None:
            return log
    return _read_linear(p, data)


def _read_indexed(p: Path, data: bytes) -> LogData | None:
    """The normal reader; None if the summary is missing or anything is inconsistent."""
    try:
        reader = make_reader(io.BytesIO(data), validate_crcs=True)
        summary = reader.get_summary()
        if summary is None or not summary.chunk_indexes:
            return None
        header = reader.get_header()
        msgs = _chunk_messages(data, summary)
        if msgs is None:                     # a chunk this parser does not take: the library's
            msgs = [(ch.topic, m.log_time, m.publish_time, m.data)
                    for _s, ch, m in reader.iter_messages(log_time_order=False)]
        if summary.statistics is not None and summary.statistics.message_count != len(msgs):
            return None
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        chans = {}
        for ch in summary.channels.values():
            sc = summary.schemas.get(ch.schema_id)
            chans[ch.topic] = ChannelInfo(ch.topic, ch.message_encoding,
                                          sc.name if sc else "", sc.encoding if sc else "",
                                          bytes(sc.data) if sc else b"", dict(ch.metadata))
    except Exception:
        return None
    return LogData(str(p), msgs, meta, chans, True, "", header.library, [str(p)])


_CHUNK_HEAD = struct.Struct("<QQQII")    # Chunk: start, end, uncompressed size and CRC, len(compression)
_RECORD_HEAD = struct.Struct("<BQ")      # every record: opcode, length
_MESSAGE_FIELDS = struct.Struct("<HIQQ")  # Message: channel_id, sequence, log_time, publish_time


def chunk_records(data: bytes, pos: int) -> bytes | None:
    """The records of the chunk at byte ``pos`` of ``data``, decompressed, its size and CRC
    checked as the mcap library checks them (ValueError if wrong); None for a compression other
    than zstd or none."""
    import zlib
    opcode, _length = _RECORD_HEAD.unpack_from(data, pos)
    if opcode != Opcode.CHUNK:
        raise ValueError(f"no chunk at byte {pos}")
    start = pos
    _t0, _t1, size, crc, n_comp = _CHUNK_HEAD.unpack_from(data, pos + 9)
    pos += 9 + _CHUNK_HEAD.size
    compression = data[pos:pos + n_comp].decode()
    pos += n_comp
    (n_rec,) = struct.unpack_from("<Q", data, pos)
    raw = data[pos + 8:pos + 8 + n_rec]
    if compression == "zstd":
        import zstandard
        buf = zstandard.decompress(raw, size)
    elif compression == "":
        buf = bytes(raw)
    else:
        return None
    if len(buf) != size or (crc != 0 and zlib.crc32(buf) != crc):
        raise ValueError(f"chunk at byte {start}: bad size or CRC")
    return buf


def _chunk_messages(data: bytes, summary) -> list[tuple[str, int, int, bytes]] | None:
    """Every message of the chunks ``summary`` indexes, in file order (what the mcap reader's
    ``iter_messages(log_time_order=False)`` yields), read with one ``struct`` unpack per
    message (the library builds a record object and reads each field with a call of its
    own: about half of the recorder's join of its segments at the close). The chunk's CRC is
    checked as the library checks it; anything unexpected raises (the caller falls back to
    the tolerant linear reader); None for a compression other than zstd or none."""
    topics = {cid: ch.topic for cid, ch in summary.channels.items()}
    out: list[tuple[str, int, int, bytes]] = []
    unpack_rec, unpack_msg = _RECORD_HEAD.unpack_from, _MESSAGE_FIELDS.unpack_from
    for ci in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
        buf = chunk_records(data, ci.chunk_start_offset)
        if buf is None:
            return None
        at, end = 0, len(buf)
        while at < end:
            opcode, length = unpack_rec(buf, at)
            if opcode == Opcode.MESSAGE:
                if length < 22:
                    raise ValueError(f"chunk at byte {ci.chunk_start_offset}: short message")
                cid, _seq, log_ns, pub_ns = unpack_msg(buf, at + 9)
                out.append((topics[cid], log_ns, pub_ns, buf[at + 31:at + 9 + length]))
            at += 9 + length
        if at != end:
            raise ValueError(f"chunk at byte {ci.chunk_start_offset}: a record overruns it")
    return out


def _read_linear(p: Path, data: bytes) -> LogData:
    n = len(data)
    pos = len(MAGIC)
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    msgs: list[tuple[str, int, int, bytes]] = []
    meta: dict[str, dict[str, str]] = {}
    library = ""
    lost = ""
    footer_seen = False
    data_end_at = None             # byte offset of the DataEnd record (end of all messages)
    last_chunk_end = None          # byte offset after the last complete chunk
    last_log_ns = None

    def take(records) -> list[tuple[str, int, int, bytes]]:
        """Apply schema/channel records, return the messages (all-or-nothing per chunk)."""
        new_s: dict[int, Schema] = {}
        new_c: dict[int, Channel] = {}
        out = []
        for r in records:
            if isinstance(r, Schema):
                new_s[r.id] = r
            elif isinstance(r, Channel):
                if r.schema_id and r.schema_id not in schemas and r.schema_id not in new_s:
                    raise ValueError(f"channel {r.topic!r} refers to unknown schema {r.schema_id}")
                new_c[r.id] = r
            elif isinstance(r, Message):
                ch = new_c.get(r.channel_id) or channels.get(r.channel_id)
                if ch is None:
                    raise ValueError(f"message on unknown channel {r.channel_id}")
                out.append((ch.topic, r.log_time, r.publish_time, bytes(r.data)))
        schemas.update(new_s)
        channels.update(new_c)
        return out

    while True:
        if pos == n:
            lost = f"file ends at byte {n} without a footer"
            break
        if pos + 9 > n:
            lost = f"file truncated at byte {n} inside a record header at byte {pos}"
            break
        op, length = struct.unpack_from("<BQ", data, pos)
        end = pos + 9 + length
        if end > n:
            lost = (f"file truncated at byte {n}: {_opname(op)} record at byte {pos} "
                    f"needs {end - n} more bytes")
            break
        body = ReadDataStream(io.BytesIO(data[pos + 9:end]))
        try:
            if op == Opcode.CHUNK:
                chunk = Chunk.read(body)
                msgs.extend(take(breakup_chunk(chunk, validate_crc=True)))
                last_chunk_end = end
                if msgs:
                    last_log_ns = msgs[-1][1]
            elif op == Opcode.METADATA:
                md = Metadata.read(body)
                meta[md.name] = dict(md.metadata)
            elif op == Opcode.HEADER:
                library = Header.read(body).library
            elif op == Opcode.SCHEMA:
                take([Schema.read(body)])
            elif op == Opcode.CHANNEL:
                take([Channel.read(body)])
            elif op == Opcode.MESSAGE:
                msgs.extend(take([Message.read(body, length)]))
            elif op == Opcode.FOOTER:
                footer_seen = True
                if data[end:] != MAGIC:
                    lost = f"footer at byte {pos} is not followed by the closing magic"
                break
            elif op == Opcode.DATA_END:
                # the data section ended cleanly: every message has been read; the summary
                # after it is only an index, so a damaged summary loses nothing.
                data_end_at = pos
            # other records (indexes, statistics, summary offsets, attachments): skipped
        except Exception as e:      # noqa: BLE001 - any parse failure means "broken record"
            lost = f"broken {_opname(op)} record at byte {pos}: {e}"
            break
        pos = end

    complete = footer_seen and not lost
    if not complete and data_end_at is not None:
        lost = (f"{lost}; the damage is in the summary section after byte {data_end_at}: "
                f"all {len(msgs)} messages were read")
    elif not complete:
        where = []
        if last_chunk_end is not None:
            t_sim = msgs[-1][2] / 1e9 if msgs else 0.0
            where.append(f"last complete chunk ends at byte {last_chunk_end}, "
                         f"t={t_sim:.3f} s (log time {_fmt_ns(last_log_ns)})"
                         if last_log_ns is not None else
                         f"last complete chunk ends at byte {last_chunk_end}")
        else:
            where.append("no complete chunk")
        where.append(f"{len(msgs)} messages read, {n - pos} bytes from byte {pos} unread")
        lost = "; ".join([lost] + where)
    chans = {}
    for ch in channels.values():
        sc = schemas.get(ch.schema_id)
        chans[ch.topic] = ChannelInfo(ch.topic, ch.message_encoding, sc.name if sc else "",
                                      sc.encoding if sc else "", bytes(sc.data) if sc else b"",
                                      dict(ch.metadata))
    return LogData(str(p), msgs, meta, chans, complete, "" if complete else lost, library,
                   [str(p)])


def decoded(log: LogData, run: str | None = None, on_error: str = "skip"
            ) -> Iterator[tuple[str, str | None, dict | None]]:
    """Iterate (topic, kind, msg) over the log's messages, decoded with ``dess.runtime.wire.decode``.

    on_error: ``"skip"`` drops messages that do not decode (unknown key, bad payload),
    ``"none"`` yields them as (topic, kind or None, None), ``"raise"`` raises the WireError.
    """
    if on_error not in ("skip", "none", "raise"):
        raise ValueError(f"on_error must be 'skip', 'none' or 'raise', got {on_error!r}")
    from dess.runtime import wire
    for topic, _log_ns, _pub_ns, payload in log.messages:
        kind = None
        try:
            kind = wire.kind_of(topic)
            _k, _i, msg = wire.decode_key(topic, payload, run=run)
        except wire.WireError:
            if on_error == "raise":
                raise
            if on_error == "none":
                yield topic, kind, None
            continue
        yield topic, kind, msg
