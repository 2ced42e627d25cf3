"""The MCAP writer's one-pack message path writes the files the mcap library writes."""
from __future__ import annotations

import random

from mcap.reader import make_reader

from dess.log import writer as w
from dess.log.fast_messages import FastMessages
from dess.runtime import wire


def _write(path, fast: bool, n: int = 3000):
    rec = w.McapRecorder(path, {"dess.scenario": {"json": "{}"}}, chunk_size=4096,
                         add_versions=False)
    if not fast:
        rec._add = rec._library_add
    rng = random.Random(7)
    keys = [wire.meas_key("r", i) for i in range(1, 4)] + [wire.status_key("r"), "other/key"]
    for k in range(n):
        key = keys[rng.randrange(len(keys))]
        payload = wire.encode("meas", {"run": "r", "k": k, "t": k / 30, "i": 1,
                                       "d_omega": rng.uniform(-1, 1), "P_e": 1.0, "P_m": 1.0})
        payload += bytes(rng.randrange(40))              # sizes vary across chunk ends
        log_ns = 1_700_000_000_000_000_000 + rng.randrange(-10**6, 10**9)   # out of order too
        rec.write(key, payload, log_ns, k * 33_333_333)
        if k % 700 == 0:
            rec.flush()
    rec.close()


def test_fast_path_is_used_and_writes_the_library_s_bytes(tmp_path, monkeypatch):
    a, b = tmp_path / "fast.mcap", tmp_path / "lib.mcap"
    probe = w.McapRecorder(tmp_path / "p.mcap", {}, add_versions=False)
    assert probe._add.__func__ is FastMessages.add      # this mcap has what it needs
    probe.close()
    _write(a, fast=True)
    _write(b, fast=False)
    assert a.read_bytes() == b.read_bytes()
    with open(a, "rb") as f:
        msgs = list(make_reader(f).iter_messages())
    assert len(msgs) == 3000
    seqs = sorted(m.sequence for _s, c, m in msgs if c.topic == "other/key")
    assert seqs == list(range(1, len(seqs) + 1)) and len(seqs) > 100


def test_reader_takes_the_messages_the_library_reads(tmp_path, monkeypatch):
    """The reader's one-unpack chunk parser yields what mcap's iter_messages yields, in the same
    order (several chunks, payload sizes across chunk ends, out-of-order log times); a chunk
    with a bad CRC is not taken (the tolerant linear reader reads up to it)."""
    import io

    from mcap.reader import make_reader as mk

    from dess.log import reader
    path = tmp_path / "x.mcap"
    _write(path, fast=True)
    data = path.read_bytes()
    lib = [(c.topic, m.log_time, m.publish_time, m.data)
           for _s, c, m in mk(io.BytesIO(data)).iter_messages(log_time_order=False)]
    summary = mk(io.BytesIO(data)).get_summary()
    assert len(summary.chunk_indexes) > 5
    ours = reader._chunk_messages(data, summary)
    assert ours == lib and len(ours) == 3000
    assert reader.read_file(path).messages == lib
    ci = summary.chunk_indexes[2]                # flip a byte inside the third chunk's records
    bad = bytearray(data)
    bad[ci.chunk_start_offset + ci.chunk_length - 3] ^= 0xFF
    monkeypatch.setattr(reader, "_read_linear", lambda p, d: "linear")
    assert reader._read_indexed(path, bytes(bad)) is None
