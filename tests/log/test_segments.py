"""Segment files (dess.log.writer.SegmentedRecorder) and ``dess recover`` (dess.log.recover): a
SIGKILLed writer leaves files the mcap library's default reader opens, with at most about one
second lost; any truncated file is rebuilt into a complete indexed one."""
from __future__ import annotations

import json
import subprocess
import sys
import textwrap
import time

import pytest
from mcap.reader import make_reader

from dess.config.errors import UsageError
from dess.log.reader import read_log
from dess.log.recover import recover
from dess.log.segments import join_segments
from dess.log.writer import McapRecorder, SegmentedRecorder, segment_files
from helpers import cli, sigkill_after, subprocess_env


def _default_read(path) -> list[int]:
    """The sequence numbers of every message, with the mcap library's default reader (its
    summary first: the chunk indexes must be there)."""
    with open(path, "rb") as f:
        r = make_reader(f)
        assert r.get_summary() is not None and r.get_summary().chunk_indexes is not None
        return [int.from_bytes(m.data, "little") for _s, _c, m in r.iter_messages()]


def _seq_log(path, n, seg=None, chunk_size=1024):
    rec = (SegmentedRecorder(path, {"x": {"y": "z"}}, chunk_size=chunk_size, segment_s=seg)
           if seg else McapRecorder(path, {"x": {"y": "z"}}, chunk_size=chunk_size))
    for i in range(n):
        rec.write(f"dess/s1/gen/{i % 3 + 1}/meas", i.to_bytes(8, "little"),
                  1_700_000_000_000_000_000 + i, i)
    return rec


def test_segments_are_one_log_and_one_file_after_a_clean_close(tmp_path):
    rec = _seq_log(tmp_path / "run.mcap", 0, seg=0.05)
    n = 0
    for _ in range(6):
        for _ in range(50):
            rec.write("dess/s1/plant/status", n.to_bytes(8, "little"), n, n)
            n += 1
        time.sleep(0.06)
        rec.maybe_flush()
    files = segment_files(tmp_path / "run.mcap")                  # while it writes: segments
    assert [f.name for f in files] == [f"run-{i:03d}.mcap" for i in range(len(files))]
    assert len(files) >= 6 and files == rec.files
    seen = [s for f in files[:-1] for s in _default_read(f)]      # every closed one on its own
    assert seen == list(range(len(seen))) and seen
    log = read_log(tmp_path / "run.mcap")                         # the segments as one log
    assert log.count() == n and len(log.files) == len(files)
    rec.add_metadata("late", {"a": 1})
    rec.close(end_metadata={"messages": str(n)}, join=join_segments)
    # a clean close: ONE standard MCAP file, run.mcap, and no segment left
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.mcap"]
    assert rec.joined == tmp_path / "run.mcap" and rec.files == [rec.joined]
    assert _default_read(tmp_path / "run.mcap") == list(range(n))  # the mcap library's reader
    for via in (tmp_path / "run.mcap", tmp_path, [tmp_path / "run.mcap"]):
        log = read_log(via)
        assert log.complete and log.count() == n and log.files == [str(tmp_path / "run.mcap")]
        assert log.metadata["x"] == {"y": "z"} and log.metadata["dess.recording.end"]
        assert log.metadata["late"] == {"a": "1"} and "dess.segment" not in log.metadata
        joined = json.loads(log.metadata["dess.joined"]["segments"])     # (+ the end's own)
        assert joined[:len(files)] == [f.name for f in files]
    with open(tmp_path / "run.mcap", "rb") as f:
        meta = {m.name for m in make_reader(f).iter_metadata()}
    assert {"x", "late", "dess.versions", "dess.recording.end", "dess.joined"} <= meta


def test_join_keeps_the_segments_when_it_cannot_write(tmp_path):
    """The join is atomic: the file cannot be written (here a folder in its place), the
    segments stay, the error is said."""
    rec = _seq_log(tmp_path / "run.mcap", 10, seg=0.05)
    (tmp_path / "run.mcap").mkdir()
    rec.close(end_metadata={}, join=join_segments)
    assert rec.joined is None and rec.join_error
    assert [f.name for f in segment_files(tmp_path / "run.mcap")] == ["run-000.mcap"]
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]   # no temporary file


_KILLED = textwrap.dedent('''
    import sys, time
    from dess.log.writer import SegmentedRecorder
    rec = SegmentedRecorder(sys.argv[1], {"x": {"y": "z"}}, chunk_size=4096)
    print("started", flush=True)
    seq = 0
    while True:
        rec.write("dess/s1/gen/1/meas", seq.to_bytes(8, "little"), time.time_ns(), seq)
        seq += 1
        rec.maybe_flush()
        time.sleep(0.001)
''')


def test_sigkilled_segmented_writer_default_reader_loses_about_one_second(tmp_path):
    base = tmp_path / "run.mcap"
    kill_ns = sigkill_after(_KILLED, base, 3.3)
    files = segment_files(base)
    closed, last = files[:-1], files[-1]
    assert len(closed) >= 2
    seen = [s for f in closed for s in _default_read(f)]          # the default reader
    assert seen == list(range(len(seen))) and len(seen) > 1000
    with pytest.raises(Exception):
        _default_read(last)                                       # the open one: truncated
    log = read_log(base)                                          # dess: up to the last flush
    n = log.count()
    assert [int.from_bytes(m[3], "little") for m in log.messages] == list(range(n))
    assert not log.complete and last.name in log.lost
    lost_default = (kill_ns - read_log(closed).messages[-1][1]) / 1e9
    lost_dess = (kill_ns - log.messages[-1][1]) / 1e9
    assert 0 <= lost_dess <= lost_default <= 1.3, (lost_dess, lost_default)
    r = recover(last, in_place=True)                              # and the open one rebuilt
    assert not r["complete"] and r["messages"] == n - len(seen)
    assert [s for f in files for s in _default_read(f)] == list(range(n))


def test_recover_any_truncation(tmp_path):
    src = tmp_path / "whole.mcap"
    _seq_log(src, 1000, chunk_size=512).close()
    data = src.read_bytes()
    whole = read_log(src)
    cut = tmp_path / "cut.mcap"
    counts = []
    for off in list(range(8, len(data), len(data) // 25)) + [len(data) - 1, len(data)]:
        cut.write_bytes(data[:off])
        try:
            part = read_log(cut)
        except UsageError:
            assert off < 8                                       # not even the magic
            continue
        r = recover(cut, tmp_path / "rec.mcap")
        assert r["messages"] == part.count() and r["complete"] == part.complete
        got = _default_read(tmp_path / "rec.mcap")                # complete and indexed
        assert got == list(range(len(got)))                       # a prefix, nothing reordered
        back = read_log(tmp_path / "rec.mcap")
        assert back.complete and back.metadata.get("x") == part.metadata.get("x")
        assert set(back.channels) <= set(whole.channels)
        counts.append(r["messages"])
    assert counts == sorted(counts) and counts[-1] == 1000 and counts[0] == 0
    assert len(set(counts)) > 15                                  # cuts in many chunks


def test_cli_recover_one_line(tmp_path, capsys, monkeypatch):
    src = tmp_path / "run-004.mcap"
    _seq_log(src, 2000).close()
    data = src.read_bytes()
    src.write_bytes(data[:len(data) * 2 // 3])
    n = read_log(src).count()
    r = subprocess.run([sys.executable, "-m", "dess.cli", "recover", str(src)], cwd=tmp_path,
                       env=subprocess_env(), capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"recovered {n} messages")
    assert "lost: file truncated at byte" in lines[0]
    out = tmp_path / "run-004.recovered.mcap"
    assert len(_default_read(out)) == n
    assert json.loads(read_log(out).metadata["dess.recovered"]["messages"]) == n
    junk = tmp_path / "junk.mcap"
    junk.write_text("not mcap\n")
    monkeypatch.chdir(tmp_path)
    for argv in ([str(junk)], [str(tmp_path / "missing.mcap")], [str(src), "--out", str(src)],
                 [str(tmp_path)], [str(src), "--out", "/proc/x/a.mcap"]):
        rc, out, err = cli(capsys, "recover", *argv)          # in process: 12x faster
        assert rc == 2 and len(err.splitlines()) == 1, err
        assert err.startswith("dess: error:") and out == ""
    assert sorted(p.name for p in tmp_path.iterdir()) == ["junk.mcap", "run-004.mcap",
                                                          "run-004.recovered.mcap"]


def test_recover_and_export_refuse_a_log_with_no_readable_message(tmp_path, capsys, monkeypatch):
    """A segment cut right after its metadata (a recorder killed as it opened it), and a whole
    MCAP file without messages: ``dess recover`` and ``dess export`` say so in one line, exit 2
    and write nothing."""
    whole = tmp_path / "empty.mcap"
    McapRecorder(whole, {"x": {"a": "1"}}, add_versions=False).close()
    seg = tmp_path / "run-002.mcap"
    rec = McapRecorder(seg, {"x": {"a": "1"}}, add_versions=False)
    rec.flush()
    seg_bytes = seg.read_bytes()
    rec.close()
    seg.write_bytes(seg_bytes)                 # header and metadata only, no footer
    assert read_log(seg).count() == 0 and not read_log(seg).complete
    assert read_log(whole).count() == 0 and read_log(whole).complete
    monkeypatch.chdir(tmp_path)
    for f in (seg, whole):
        before = sorted(p.name for p in tmp_path.iterdir())
        for argv in (["recover", f], ["export", f, "--out", tmp_path / "ex"]):
            rc, out, err = cli(capsys, *argv)
            assert rc == 2 and out == "", out + err
            errs = [ln for ln in err.splitlines() if not ln.startswith("dess export: warning")]
            assert errs == [f"dess: error: {f}: no readable message"
                            + (f" ({read_log(f).lost})" if f == seg else "")
                            + (": nothing to recover" if argv[0] == "recover" else
                               ": nothing to export")], err
        assert sorted(p.name for p in tmp_path.iterdir()) == before


@pytest.mark.parametrize("where", ["drain", "idle wait"])
def test_a_full_disk_stops_the_recorder_on_either_path(tmp_path, where):
    """A write that fails for a full disk stops the recorder (DiskFull: "disk full" in the run's
    summary), whether the sample came in a batch or woke it from its idle wait (before: the idle
    wait counted it as an "internal" rejection and went on); any other failure is counted."""
    import errno
    import queue as queue_
    from collections import Counter
    from dess.log import recorder as R
    from dess.runtime.process import DiskFull

    class Rejections:
        def __init__(self):
            self.n = Counter()

        def add(self, reason, *_a):
            self.n[reason] += 1
    r = R._Recorder.__new__(R._Recorder)
    r.q, r.wire, r.out, r.rejections = queue_.Queue(), None, tmp_path / "run.mcap", Rejections()

    def full(*_a):
        raise OSError(errno.ENOSPC, "No space left on device")
    r._one = full
    r.q.put("a sample")
    with pytest.raises(DiskFull):
        r._drain() if where == "drain" else r._wait(0.0)

    def other(*_a):
        raise OSError(errno.EIO, "I/O error")
    r._one = other
    r.q.put("a sample")
    r._drain() if where == "drain" else r._wait(0.0)
    assert r.rejections.n == {"internal": 1}


def _chunks(path) -> list[bytes]:
    """Each chunk record of an MCAP file with its message indexes, as bytes."""
    data = path.read_bytes()
    with open(path, "rb") as f:
        s = make_reader(f).get_summary()
    return [data[c.chunk_start_offset:c.chunk_start_offset + c.chunk_length + c.message_index_length]
            for c in sorted(s.chunk_indexes, key=lambda c: c.chunk_start_offset)]


def _sequences(path) -> dict[str, list[int]]:
    with open(path, "rb") as f:
        out: dict[str, list[int]] = {}
        for _s, ch, m in make_reader(f).iter_messages(log_time_order=False):
            out.setdefault(ch.topic, []).append(m.sequence)
    return out


def test_join_copies_the_chunks_of_one_recorders_segments(tmp_path):
    """One recorder's segments give each key the same channel id and go on with its sequence
    numbers, so the join copies their chunks byte for byte (before: every message read back and
    written again, 3-6 us a message); the joined file reads as the segments did."""
    rec = _seq_log(tmp_path / "run.mcap", 0, seg=0.05)
    n = 0
    for k in range(5):
        for _ in range(40):                 # a new key in the third segment
            key = "dess/s1/plant/status" if k != 2 or n % 2 else "dess/s1/agent/1/setpoint"
            rec.write(key, n.to_bytes(8, "little"), 1_700_000_000_000_000_000 + n, n)
            n += 1
        time.sleep(0.06)
        rec.maybe_flush()
    segs = segment_files(tmp_path / "run.mcap")
    assert len(segs) >= 5
    before = read_log(tmp_path / "run.mcap")
    seg_chunks = [c for f in segs for c in _chunks(f)]
    rec.close(end_metadata={"messages": str(n)}, join=join_segments)
    joined = tmp_path / "run.mcap"
    assert _chunks(joined) == seg_chunks              # copied as they are
    assert _default_read(joined) == list(range(n))
    after = read_log(joined)
    assert after.complete and after.messages == before.messages
    assert {t: s == list(range(1, len(s) + 1)) for t, s in _sequences(joined).items()} == \
        {t: True for t in after.topics()}              # each key's sequence goes on


def test_join_reads_what_it_cannot_copy(tmp_path):
    """A truncated segment (a killed writer) and the segments of a restarted recorder (its own
    channel ids) are read message by message and written anew: every message kept, in order."""
    a = SegmentedRecorder(tmp_path / "run.mcap", {"x": {"y": "z"}}, chunk_size=1024, segment_s=60)
    for i in range(30):
        a.write(f"dess/s1/gen/{i % 3 + 1}/meas", i.to_bytes(8, "little"), i, i)
    a.rotate()
    for i in range(30, 60):
        a.write("dess/s1/plant/status", i.to_bytes(8, "little"), i, i)
    a.flush()
    a.abandon()                                 # killed: its second segment is truncated
    data = (tmp_path / "run-001.mcap").read_bytes()
    (tmp_path / "run-001.mcap").write_bytes(data[:len(data) - 5])
    b = SegmentedRecorder(tmp_path / "run.mcap", {"x": {"y": "z"}}, chunk_size=1024, segment_s=60)
    for i in range(60, 90):                     # a restarted recorder: other keys first
        b.write("dess/s1/plant/status" if i % 2 else "dess/s1/gen/2/meas", i.to_bytes(8, "little"), i, i)
    b.close(end_metadata={}, join=join_segments)
    joined = read_log(tmp_path / "run.mcap")
    assert joined.complete and sorted(p.name for p in tmp_path.iterdir()) == ["run.mcap"]
    assert [int.from_bytes(m[3], "little") for m in joined.messages] == list(range(90))
    assert _default_read(tmp_path / "run.mcap") == list(range(90))
    assert json.loads(joined.metadata["dess.joined"]["segments"]) == [
        "run-000.mcap", "run-001.mcap", "run-002.mcap"]
