"""Rebuilding a complete, indexed MCAP file from a truncated or damaged one (``dess recover``).

:func:`recover` reads the file with the tolerant linear scan of :mod:`dess.log.reader` (every
complete chunk up to the first broken record), then writes every message it read, with its
channel, schema and log / publish times, and every metadata record, to a new file with a
summary, chunk and message indexes and a footer: any MCAP reader opens it. What could not be
read (the open chunk of a killed writer) is said in the result's ``lost``.
"""
from __future__ import annotations

import os
from pathlib import Path

from mcap.writer import CompressionType, Writer

from dess.config.errors import UsageError
from dess.config.files import atomic_write_bytes
from dess.log.reader import LogData, read_file

RECOVERED_RECORD = "dess.recovered"


def default_out(src: Path) -> Path:
    """``run-003.mcap`` -> ``run-003.recovered.mcap``."""
    return src.with_name(f"{src.stem}.recovered{src.suffix or '.mcap'}")


def rebuild(log: LogData, chunk_size: int = 64 * 1024) -> bytes:
    """The bytes of a complete indexed MCAP file holding ``log`` (messages in their order)."""
    import io
    from dess.log.fast_messages import FastMessages
    buf = io.BytesIO()
    w = Writer(buf, chunk_size=chunk_size, compression=CompressionType.ZSTD)
    w.start(profile="", library=log.library or "dess recover")
    for name, rec in log.metadata.items():      # first, as the recorder writes them
        w.add_metadata(name, dict(rec))
    fast = FastMessages(w, chunk_size)       # the library's bytes, one pack a message
    write_log(w, fast, log, {}, {}, {})
    fast.call(w.finish)                     # the noted messages into the last chunk first
    return buf.getvalue()


def write_log(w: Writer, fast, log: LogData, schema_ids: dict, channel_ids: dict, seq: dict) -> None:
    """``log``'s channels not yet in ``channel_ids`` (topic -> id) registered on ``w``, their
    schemas through ``schema_ids`` ((name, encoding, data) -> id), then its messages in order,
    each with its channel's next sequence number (``seq``: id -> the last one); through
    ``fast`` (:class:`dess.log.fast_messages.FastMessages`) when it works, else the library."""
    add = fast.add if fast.ok else (lambda c, t, d, p, s: w.add_message(c, t, d, p, s))
    for topic, ch in log.channels.items():
        if topic in channel_ids:
            continue
        skey = (ch.schema_name, ch.schema_encoding, ch.schema_data)
        sid = 0
        if ch.schema_name or ch.schema_encoding or ch.schema_data:
            sid = schema_ids.get(skey)
            if sid is None:
                sid = schema_ids[skey] = fast.call(w.register_schema, *skey)
        channel_ids[topic] = fast.call(w.register_channel, topic, ch.message_encoding, sid,
                                       dict(ch.metadata))
    for topic, log_ns, pub_ns, payload in log.messages:
        cid = channel_ids[topic]
        seq[cid] = (seq.get(cid, 0) + 1) & 0xFFFFFFFF
        add(cid, log_ns, payload, pub_ns, seq[cid])


def recover(src, out=None, *, in_place: bool = False, require_messages: bool = False) -> dict:
    """Rebuild ``src`` into ``out`` (default ``<stem>.recovered.mcap``; ``in_place``: replace
    ``src``, atomically). Returns {src, out, messages, complete (src was already whole), lost,
    t_first_s, t_last_s (simulated time of the first / last message kept)}. UsageError (one
    line) if ``src`` is not MCAP, holds no readable message (with ``require_messages``, as
    ``dess recover`` asks; a recorder's own repair rebuilds a segment that holds only its
    metadata) or ``out`` cannot be written; nothing is written then."""
    src = Path(src)
    if src.is_dir():
        raise UsageError(f"{src} is a directory: give one file of it (a segment run-NNN.mcap)")
    if not src.is_file():
        raise UsageError(f"{src}: no such file")
    log = read_file(src)
    dst = src if in_place else Path(out) if out is not None else default_out(src)
    if not in_place and dst.resolve() == src.resolve():
        raise UsageError(f"--out {dst} is the file being recovered (use --in-place)")
    if require_messages and not log.messages:    # nothing in it to rebuild: write nothing
        raise UsageError(f"{src}: no readable message" + (f" ({log.lost})" if log.lost else "")
                         + ": nothing to recover")
    if not log.complete:
        import json
        log.metadata[RECOVERED_RECORD] = {"from": src.name, "lost": log.lost,
                                          "messages": json.dumps(len(log.messages))}
    data = rebuild(log)
    try:
        if dst.parent and not dst.parent.exists():
            dst.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_bytes(dst, data)
    except OSError as e:
        raise UsageError(f"cannot write {dst}: {e.strerror or e}") from None
    pubs = [m[2] for m in log.messages]
    return {"src": str(src), "out": str(dst), "messages": len(log.messages),
            "complete": log.complete, "lost": log.lost,
            "t_first_s": min(pubs) / 1e9 if pubs else None,
            "t_last_s": max(pubs) / 1e9 if pubs else None}


def line(r: dict) -> str:
    """The one line ``dess recover`` prints."""
    span = (f" (t={r['t_first_s']:.3f}..{r['t_last_s']:.3f} s)" if r["messages"] else "")
    what = "nothing was lost" if r["complete"] else f"lost: {r['lost']}"
    return f"recovered {r['messages']} messages{span} from {r['src']} into {r['out']}; {what}"


def is_complete(path) -> bool:
    """True if ``path`` has a footer and a summary the default reader can use."""
    from dess.log.reader import MAGIC
    try:
        with open(path, "rb") as f:
            f.seek(0, os.SEEK_END)
            if f.tell() < 2 * len(MAGIC):
                return False
            f.seek(-len(MAGIC), os.SEEK_END)
            if f.read() != MAGIC:
                return False
    except OSError:
        return False
    return read_file(path).complete
