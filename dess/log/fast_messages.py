"""The MCAP writer's message path in fewer Python operations than the mcap library's, the same
bytes: :class:`FastMessages` (used by :class:`dess.log.writer.McapRecorder` and
:func:`dess.log.recover.rebuild`) and the one-pack message index it writes."""
from __future__ import annotations

import struct

from mcap.opcode import Opcode
from mcap.records import MessageIndex
from mcap.writer import Writer

# An MCAP Message record (opcode 0x05): opcode, record length, channel_id (u16), sequence (u32),
# log_time, publish_time (u64), then the data (MCAP spec, "Message"); little-endian, packed.
_MESSAGE_HEAD = struct.Struct("<BQHIQQ")
_MESSAGE_OPCODE = 0x05
_MESSAGE_FIXED = 22                 # bytes of the record after opcode + length, before the data


class _FastIndex(MessageIndex):
    """A chunk's message index for one channel, written as one ``struct.pack`` (the library
    writes each (log time, offset) entry with two calls: a tenth of the recorder's loop).
    Same bytes: opcode, length, channel_id (u16), entries' byte length (u32), the entries."""

    def write(self, stream) -> None:
        recs = self.records
        n = len(recs)
        stream.write(struct.pack(f"<BQHI{2 * n}Q", Opcode.MESSAGE_INDEX, 6 + 16 * n,
                                 self.channel_id, 16 * n, *[v for r in recs for v in r]))


class FastMessages:
    """The mcap Writer's ``add_message`` for a chunked writer, the same bytes with less Python
    per message: the library builds a Message object and packs its five fields one call
    each, then updates the file statistics and the chunk's time range and index (measured:
    5.5-10 us a message in all, over half the recorder's main thread). Here ``add`` only
    notes the message (one tuple) and its size; :meth:`sync` writes the noted messages into
    the open chunk in one loop - one ``struct.pack`` and one index entry each, and the
    writer's own state exactly as ``Writer.add_message`` keeps it: file statistics, the
    chunk's time range, message index and size - when the chunk reaches ``chunk_size`` (the
    message at which the library would close it) and before anything else touches the
    writer (:meth:`call`: a channel registered, a flush, the finish). So the chunks, indexes
    and summary are those the library writes (tests/log/test_writer_fast.py compares the files
    byte for byte). Uses the writer's private attributes: ``ok`` is False on an mcap whose
    Writer does not have them, and then the library's method is used."""

    def __init__(self, writer: Writer, chunk_size: int):
        self.writer = writer
        self.chunk_size = chunk_size
        self.stats = getattr(writer, "_Writer__statistics", None)
        self.chunk = getattr(writer, "_Writer__chunk_builder", None)
        self.finalize = getattr(writer, "_Writer__finalize_chunk", None)
        self.ok = (self.stats is not None and self.chunk is not None and self.finalize is not None
                   and hasattr(self.chunk, "record_writer")
                   and hasattr(self.chunk.record_writer, "_buffer")
                   and hasattr(self.chunk, "message_indices"))
        self.pending: list[tuple] = []      # (channel_id, sequence, log_time, publish_time, data)
        self.size = 0                       # the open chunk's bytes with the pending messages

    def add(self, channel_id: int, log_time: int, data: bytes, publish_time: int,
            sequence: int) -> None:
        self.pending.append((channel_id, sequence, log_time, publish_time, data))
        self.size += 9 + _MESSAGE_FIXED + len(data)
        if self.size > self.chunk_size:         # Writer.__maybe_finalize_chunk, at this message
            self.sync()
            if self.size > self.chunk_size:
                self.finalize()
                self.size = self.chunk.record_writer._buffer.tell()

    def sync(self) -> None:
        """Write the pending messages into the open chunk, as ``Writer.add_message`` would
        have one by one."""
        pend = self.pending
        if not pend:
            return
        st, cb = self.stats, self.chunk
        buf = cb.record_writer._buffer                    # replaced at each chunk's end
        at = buf.tell()
        indices, counts = cb.message_indices, st.channel_message_counts
        n_file, s_lo, s_hi = st.message_count, st.message_start_time, st.message_end_time
        n_chunk, c_lo, c_hi = cb.num_messages, cb.message_start_time, cb.message_end_time
        pack, parts = _MESSAGE_HEAD.pack, []
        for cid, seq, log_time, pub_time, data in pend:
            if n_file == 0 or log_time < s_lo:            # Writer.add_message
                s_lo = log_time
            if log_time > s_hi:
                s_hi = log_time
            counts[cid] += 1
            n_file += 1
            if n_chunk == 0 or log_time < c_lo:           # ChunkBuilder.add_message
                c_lo = log_time
            if log_time > c_hi:
                c_hi = log_time
            idx = indices.get(cid)
            if idx is None:
                idx = indices[cid] = _FastIndex(channel_id=cid, records=[])
            idx.records.append((log_time, at))
            n_chunk += 1
            parts.append(pack(_MESSAGE_OPCODE, _MESSAGE_FIXED + len(data), cid, seq, log_time,
                              pub_time))
            parts.append(data)
            at += 9 + _MESSAGE_FIXED + len(data)
        buf.write(b"".join(parts))
        st.message_count, st.message_start_time, st.message_end_time = n_file, s_lo, s_hi
        cb.num_messages, cb.message_start_time, cb.message_end_time = n_chunk, c_lo, c_hi
        pend.clear()
        self.size = at

    def call(self, fn, *args, **kw):
        """``fn(*args, **kw)`` on the writer with the pending messages in the chunk first (a
        channel record, a flush or the summary after them, as in the library's order); just
        ``fn`` on an mcap without the private state (``ok`` False)."""
        if not self.ok:
            return fn(*args, **kw)
        self.sync()
        try:
            return fn(*args, **kw)
        finally:
            self.size = self.chunk.record_writer._buffer.tell()
