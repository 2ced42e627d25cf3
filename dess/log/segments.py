"""Joining a run's segment files into one standard MCAP file (the recorder's clean close)."""
from __future__ import annotations

import json
import os
from pathlib import Path

from dess.config.files import atomic_write_bytes
from dess.log.reader import read_log
from dess.log.recover import rebuild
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
    log = read_log(([b] if b.is_file() else []) + segs)
    log.metadata[JOINED_RECORD] = {"segments": json.dumps([f.name for f in segs]),
                                   "lost": log.lost}
    atomic_write_bytes(b, rebuild(log))
    for f in segs:
        f.unlink(missing_ok=True)
    return b
