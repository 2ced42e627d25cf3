"""Joining a run's segment files into one standard MCAP file (the recorder's clean close).

A segment written by :class:`dess.log.writer.SegmentedRecorder` registers, before anything
else, every channel of the segments before it in the same order, so one recorder's segments
give each key the same channel (and schema) id, and continue its sequence numbers. Their chunks
- compressed bytes and message indexes - are then copied into the joined file as they are
(after a check of each chunk's CRC), not read back and written again message by message: the
join of a clean run costs a fraction of a microsecond a message instead of about 3-6. A segment
that cannot be copied so - truncated (a killed writer), no summary, a damaged chunk, or ids that
disagree with the segments before it (another recorder's, after a restart) - is read message by
message (:func:`dess.log.reader.read_file`, to its last complete chunk) and written anew.
"""
from __future__ import annotations

import io
import json
import os
from pathlib import Path

from dess.config.files import atomic_write_bytes
from dess.log.reader import chunk_records, read_file
from dess.log.writer import segment_files

JOINED_RECORD = "dess.joined"


def join_segments(base: str | os.PathLike) -> Path:
    """Join the segments ``<stem>-NNN.mcap`` of ``base`` (in order; a truncated one up to its
    last complete chunk) into ``base``, one complete indexed MCAP file (metadata first,
    ``dess.segment`` left out, ``dess.joined`` naming the segments and what a damaged one lost),
    written atomically; then remove the segments. A ``base`` that already exists is joined in
    first. OSError / UsageError if the file cannot be written: then nothing is removed."""
    b = Path(base)
    segs = [f for f in segment_files(b) if f != b]
    if not segs:
        return b
    files = ([b] if b.is_file() else []) + segs
    atomic_write_bytes(b, joined_bytes(files, [f.name for f in segs]))
    for f in segs:
        f.unlink(missing_ok=True)
    return b


class _Copied:
    """A complete segment whose chunks can be copied: its bytes, summary, metadata, library."""

    def __init__(self, path: Path, data: bytes, summary, metadata: dict, library: str):
        self.path, self.data, self.summary = path, data, summary
        self.metadata, self.library = metadata, library


def _copyable(path: Path) -> _Copied | None:
    """``path`` as a segment to copy chunk by chunk, or None (then it is read message by
    message): a summary with chunk indexes, every chunk's CRC right, its message indexes right
    after it."""
    from mcap.reader import make_reader
    try:
        data = path.read_bytes()
        reader = make_reader(io.BytesIO(data))
        summary = reader.get_summary()
        if summary is None or not summary.chunk_indexes or summary.statistics is None:
            return None
        for ci in summary.chunk_indexes:
            offs = ci.message_index_offsets.values()
            if offs and min(offs) != ci.chunk_start_offset + ci.chunk_length:
                return None
            if chunk_records(data, ci.chunk_start_offset) is None:
                return None
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        return _Copied(path, data, summary, meta, reader.get_header().library)
    except Exception:       # anything unexpected: the message-by-message path decides
        return None


def _tables_known(w) -> bool:
    return hasattr(w, "_Writer__schemas") and hasattr(w, "_Writer__channels")


def _tables(w) -> tuple[dict, dict]:
    """The writer's schemas and channels so far, id -> what it is (the mcap Writer's private
    tables; ``{}`` on an mcap without them: then nothing is copied)."""
    if not _tables_known(w):
        return {}, {}
    return ({i: (x.name, x.encoding, bytes(x.data)) for i, x in w._Writer__schemas.items()},
            {i: (c.topic, c.message_encoding, c.schema_id, dict(c.metadata))
             for i, c in w._Writer__channels.items()})


def _ids_agree(part: _Copied, schemas: dict, channels: dict) -> bool:
    """The segment's schema and channel ids mean what they mean in the file so far (``schemas``,
    ``channels``: :func:`_tables`), and its new ones come next in order (the writer numbers them
    1, 2, ...), none of them a schema or topic already there under another id."""
    s = part.summary
    mine_s = {i: (x.name, x.encoding, bytes(x.data)) for i, x in s.schemas.items()}
    mine_c = {i: (c.topic, c.message_encoding, c.schema_id, dict(c.metadata)) for i, c in s.channels.items()}
    for table, mine, what in ((schemas, mine_s, lambda v: v), (channels, mine_c, lambda v: v[0])):
        new = sorted(i for i in mine if i not in table)
        if new != list(range(len(table) + 1, len(table) + 1 + len(new))):
            return False
        if any(table[i] != v for i, v in mine.items() if i in table):
            return False
        have = {what(v) for v in table.values()}
        if any(what(mine[i]) in have for i in new):
            return False
    return True


def joined_bytes(files: list[Path], segment_names: list[str]) -> bytes:
    """The bytes of one indexed MCAP file holding ``files`` in order (see the module
    docstring); its metadata merged (a later record of a name wins), ``dess.segment`` left out,
    ``dess.joined`` naming ``segment_names`` and what a damaged one lost."""
    from mcap.writer import CompressionType, Writer
    from dess.log.fast_messages import FastMessages
    from dess.log.recover import write_log
    parts, lost = [], []
    for f in files:
        part = _copyable(f)
        if part is None:
            part = read_file(f)
            if not part.complete:
                lost.append(f"segment {f.name}: {part.lost}")
        parts.append(part)
    meta: dict = {}
    for part in parts:
        meta.update(part.metadata)
    meta.pop("dess.segment", None)
    meta[JOINED_RECORD] = {"segments": json.dumps(segment_names), "lost": "; ".join(lost)}

    buf = io.BytesIO()
    chunk_size = 64 * 1024
    w = Writer(buf, chunk_size=chunk_size, compression=CompressionType.ZSTD)
    w.start(profile="", library=parts[0].library or "dess join")
    for name, rec in meta.items():          # first, as the recorder writes them
        w.add_metadata(name, dict(rec))
    fast = FastMessages(w, chunk_size)
    call = fast.call
    copy_ok = fast.ok and _tables_known(w)              # the writer's state _copy keeps
    schema_ids: dict = {}                               # (name, encoding, data) -> id
    channel_ids: dict = {}                              # topic -> id
    seq: dict = {}                                      # channel id -> its last sequence number
    for part in parts:
        schemas, channels = _tables(w)
        if isinstance(part, _Copied) and copy_ok and _ids_agree(part, schemas, channels):
            s = part.summary
            for i in sorted(set(s.schemas) - set(schemas)):
                x = s.schemas[i]
                _same_id(call(w.register_schema, x.name, x.encoding, bytes(x.data)), i, part)
            for i in sorted(set(s.channels) - set(channels)):
                c = s.channels[i]
                _same_id(call(w.register_channel, c.topic, c.message_encoding, c.schema_id,
                              dict(c.metadata)), i, part)
            call(w.flush)                   # the open chunk out: the copies go after it
            _copy(w, buf, part, w._Writer__statistics, seq)   # noqa: SLF001 - see _copy
            schemas, channels = _tables(w)
            schema_ids.update((v, i) for i, v in schemas.items())
            channel_ids.update((v[0], i) for i, v in channels.items())
            continue
        log = read_file(part.path) if isinstance(part, _Copied) else part
        write_log(w, fast, log, schema_ids, channel_ids, seq)
    call(w.finish)                          # the noted messages into the last chunk first
    return buf.getvalue()


def _same_id(got: int, want: int, part: _Copied) -> None:
    """The writer gave a schema or channel the id its segment's chunks use (_ids_agree made sure
    it would); else the join fails as a write does (the segments stay, the recorder says why)."""
    if got != want:
        from dess.config.errors import UsageError
        raise UsageError(f"joining {part.path.name}: id {got} where its chunks use {want}")


def _copy(w, buf: io.BytesIO, part: _Copied, stats, seq: dict) -> None:
    """``part``'s chunks and their message indexes, byte for byte, at the end of ``buf``; the
    writer's chunk indexes and statistics as if it had written them (the mcap Writer's private
    state, as :class:`dess.log.fast_messages.FastMessages` uses it: ``fast.ok`` said it is there)."""
    from mcap.records import ChunkIndex
    indexes = w._Writer__chunk_indices                  # noqa: SLF001
    for ci in sorted(part.summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
        start = buf.tell()
        end = ci.chunk_start_offset + ci.chunk_length + ci.message_index_length
        buf.write(part.data[ci.chunk_start_offset:end])
        shift = start - ci.chunk_start_offset
        indexes.append(ChunkIndex(
            message_start_time=ci.message_start_time, message_end_time=ci.message_end_time,
            chunk_start_offset=start, chunk_length=ci.chunk_length,
            message_index_offsets={c: o + shift for c, o in ci.message_index_offsets.items()},
            message_index_length=ci.message_index_length, compression=ci.compression,
            compressed_size=ci.compressed_size, uncompressed_size=ci.uncompressed_size))
        stats.chunk_count += 1
    st = part.summary.statistics
    if st.message_count:
        if stats.message_count == 0:
            stats.message_start_time = st.message_start_time
        else:
            stats.message_start_time = min(stats.message_start_time, st.message_start_time)
        stats.message_end_time = max(stats.message_end_time, st.message_end_time)
    stats.message_count += st.message_count
    for c, n in st.channel_message_counts.items():
        stats.channel_message_counts[c] += n
        seq[c] = (seq.get(c, 0) + n) & 0xFFFFFFFF
