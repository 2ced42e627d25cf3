"""MCAP writer (dess.log.writer), recorder process (dess.log.recorder) and tolerant log reader (dess.log.reader), on real files."""
from __future__ import annotations

import json
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import msgpack
import pytest

from dess.runtime import wire
from dess.config.errors import UsageError
from dess.log.reader import decoded, read_log
from dess.log.writer import McapRecorder, publish_time_ns
from dess.runtime.transport import free_port
from helpers import REPO, popen_dess as _dess, sigkill_after, subprocess_env

RUN = "rec1"


def _meas(k, i, t=None):
    return wire.encode("meas", {"run": RUN, "k": k, "t": k / 30 if t is None else t, "i": i,
                                "d_omega": 0.01 * i - 0.001 * k, "P_e": 7.0, "P_m": 6.5})


def _setpoint(k, i):
    return wire.encode("setpoint", {"run": RUN, "k": k, "t": k / 30, "i": i, "P_s": -0.02 * i,
                                    "saturated": i == 3})


def _used(k, i):
    return wire.encode("used", {"run": RUN, "k": k, "t": k / 30, "i": i,
                                "used": {str(i % 10 + 1): k, str((i + 1) % 10 + 1): None}})


def _status(k, done=False):
    return wire.encode("status", {"run": RUN, "k": k, "t": k / 30, "misses": 0, "clips": 0,
                                  "done": done, "events": []})


def _stream(n_steps):
    """(key, payload) in the order a run produces them."""
    out = []
    for k in range(n_steps):
        for i in range(1, 11):
            out.append((wire.meas_key(RUN, i), _meas(k, i)))
        for i in range(1, 11):
            out.append((wire.setpoint_key(RUN, i), _setpoint(k, i)))
            out.append((wire.used_key(RUN, i), _used(k, i)))
        out.append((wire.status_key(RUN), _status(k, done=k == n_steps - 1)))
    return out


def _write(path, items, **kw):
    rec = McapRecorder(path, {"dess.config": {"json": json.dumps({"tf_s": 10.0})}}, **kw)
    log_ns = 1_700_000_000_000_000_000
    expect = []
    for key, payload in items:
        log_ns += 1000
        pub, _m, _ok = publish_time_ns(payload, log_ns)
        rec.write(key, payload, log_ns, pub)
        expect.append((key, log_ns, pub, payload))
    return rec, expect


# ------------------------------------------------------------------------------- round trip

def test_round_trip_channels_payloads_metadata_schemas(tmp_path):
    items = _stream(20)
    bad_key = f"dess/{RUN}/something/else"
    items += [(wire.meas_key(RUN, 4), b"\xc1 not msgpack"), (bad_key, msgpack.packb({"t": 1.5}))]
    rec, expect = _write(tmp_path / "a" / "run.mcap", items)
    rec.close()
    rec.close()                                     # idempotent

    log = read_log(tmp_path / "a" / "run.mcap")
    assert log.complete and log.lost == ""
    assert log.messages == expect                   # order, times and raw bytes preserved
    keys = {k for k, _ in items}
    assert set(log.channels) == keys                # one channel per key
    assert len(log.channels) == 10 * 3 + 1 + 1
    for key in keys:
        assert log.count(key) == sum(1 for k, _ in items if k == key)
        ch = log.channels[key]
        assert ch.message_encoding == "msgpack" and ch.schema_encoding == "jsonschema"
        if key == bad_key:
            assert ch.schema_name == "dess.unknown" and json.loads(ch.schema_data) == {}
        else:
            kind = wire.kind_of(key)
            assert ch.schema_name == f"dess.{kind}"
            assert json.loads(ch.schema_data) == wire.SCHEMAS[kind]
    # publish time = simulated t; a payload without t falls back to the log time
    topic, log_ns, pub_ns, payload = log.messages[15]
    assert pub_ns == round(msgpack.unpackb(payload)["t"] * 1e9)
    assert log.messages[-2][2] == log.messages[-2][1]       # the non-msgpack payload
    assert log.messages[-1][2] == 1_500_000_000
    assert json.loads(log.metadata["dess.config"]["json"]) == {"tf_s": 10.0}
    v = log.metadata["dess.versions"]
    assert v["dess"] and v["python"] and v["zenoh"] and "git_revision" in v

    # decoded(): wire.decode where possible; the bad payload and the unknown key are skipped
    dec = list(decoded(log, run=RUN))
    assert len(dec) == len(items) - 2
    assert dec[0] == (wire.meas_key(RUN, 1), "meas", wire.decode("meas", _meas(0, 1)))
    assert sum(1 for _t, kind, m in dec if kind == "status" and m["done"]) == 1
    with_none = list(decoded(log, on_error="none"))
    assert with_none[-2] == (wire.meas_key(RUN, 4), "meas", None)
    assert with_none[-1] == (bad_key, None, None)


def test_linear_reader_agrees_with_indexed_reader(tmp_path):
    """A complete file read by the linear scan (footer cut off) gives the same messages."""
    rec, expect = _write(tmp_path / "r.mcap", _stream(10), chunk_size=4096)
    rec.close()
    data = (tmp_path / "r.mcap").read_bytes()
    (tmp_path / "nofooter.mcap").write_bytes(data[:-8])      # drop the closing magic only
    full = read_log(tmp_path / "r.mcap")
    lin = read_log(tmp_path / "nofooter.mcap")
    assert full.complete and not lin.complete
    assert lin.messages == full.messages == expect
    assert lin.metadata == full.metadata
    assert lin.channels == full.channels


# ------------------------------------------------------------------------------- damage

def test_truncated_file_reads_up_to_last_complete_chunk(tmp_path):
    rec, expect = _write(tmp_path / "t.mcap", _stream(60), chunk_size=8 * 1024)
    rec.close()
    data = (tmp_path / "t.mcap").read_bytes()
    full = read_log(tmp_path / "t.mcap")
    assert full.complete and len(full.messages) == len(expect)
    prev = 0
    for frac in (0.1, 0.3, 0.5, 0.77, 0.95):
        cut = int(len(data) * frac)
        p = tmp_path / f"cut{frac}.mcap"
        p.write_bytes(data[:cut])
        log = read_log(p)
        assert not log.complete
        n = len(log.messages)
        assert "truncated" in log.lost or "without a footer" in log.lost
        assert ("last complete chunk ends" in log.lost) or (
            n == len(expect) and f"all {n} messages were read" in log.lost)
        assert 0 < n <= len(expect) and n >= prev
        assert log.messages == expect[:n]           # a prefix, nothing invented
        assert "dess.config" in log.metadata
        prev = n
    # cut inside the very first chunk: nothing but the metadata
    p = tmp_path / "tiny.mcap"
    p.write_bytes(data[:400])
    log = read_log(p)
    assert not log.complete and log.messages == [] and "no complete chunk" in log.lost


def test_corrupted_chunk_stops_at_first_broken_record(tmp_path):
    rec, expect = _write(tmp_path / "c.mcap", _stream(60), chunk_size=8 * 1024)
    rec.close()
    from mcap.reader import make_reader
    with open(tmp_path / "c.mcap", "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    assert len(chunks) > 4
    mid = chunks[len(chunks) // 2]
    data = bytearray((tmp_path / "c.mcap").read_bytes())
    data[mid.chunk_start_offset + mid.chunk_length - 100] ^= 0xFF   # inside its zstd data
    (tmp_path / "bad.mcap").write_bytes(bytes(data))
    log = read_log(tmp_path / "bad.mcap")
    assert not log.complete
    assert f"broken CHUNK record at byte {mid.chunk_start_offset}" in log.lost
    assert 0 < len(log.messages) < len(expect)
    assert log.messages == expect[:len(log.messages)]


def test_not_an_mcap_file(tmp_path):
    for name, content in (("x.txt", b"hello, this is not mcap\n" * 10), ("empty.mcap", b"")):
        p = tmp_path / name
        p.write_bytes(content)
        with pytest.raises(UsageError, match=r"is not an MCAP file"):
            read_log(p)
    with pytest.raises(UsageError, match="cannot read"):
        read_log(tmp_path / "missing.mcap")


_KILL_WRITER = textwrap.dedent('''
    import sys, time
    from dess.log.writer import McapRecorder
    rec = McapRecorder(sys.argv[1], {"x": {"y": "z"}}, flush_interval_s=0.5)
    print("started", flush=True)
    seq = 0
    while True:
        now = time.time_ns()
        rec.write("dess/rec1/gen/1/meas", seq.to_bytes(8, "little"), now, seq)
        seq += 1
        rec.maybe_flush()
        time.sleep(0.001)
''')


def test_sigkilled_writer_loses_at_most_about_one_second(tmp_path):
    path = tmp_path / "killed.mcap"
    kill_ns = sigkill_after(_KILL_WRITER, path, 2.0)
    log = read_log(path)
    assert not log.complete and log.lost
    assert log.metadata["x"] == {"y": "z"}
    n = len(log.messages)
    assert n > 500                                  # ~1.5 s of messages at ~1 kHz
    # contiguous prefix: sequence numbers 0..n-1, nothing missing in between
    assert [int.from_bytes(m[3], "little") for m in log.messages] == list(range(n))
    assert [m[2] for m in log.messages] == list(range(n))
    lost_s = (kill_ns - log.messages[-1][1]) / 1e9
    assert 0 <= lost_s <= 1.0, lost_s


# ------------------------------------------------------------------------------- over Zenoh

_RECORDER = textwrap.dedent('''
    import json, sys
    from dess.log.recorder import RecorderOptions, record_main
    from dess.runtime.transport import TransportOptions
    a = json.loads(sys.argv[1])
    sys.exit(record_main(RecorderOptions(
        a["run"], TransportOptions(mode="router", listen=[a["listen"]]), out=a["out"],
        metadata={"config": {"tf_s": 10.0, "controller": "coop"}},
        ready_file=a["ready"], print_counts=True, max_duration_s=a.get("max_s", 20.0))))
''')


def _start_recorder(tmp_path, **extra):
    port = free_port()
    out = tmp_path / "logs" / RUN / "run.mcap"
    ready = tmp_path / "ready.json"
    args = {"run": RUN, "out": str(out), "listen": f"tcp/127.0.0.1:{port}",
            "ready": str(ready), **extra}
    proc = subprocess.Popen([sys.executable, "-c", _RECORDER, json.dumps(args)], env=subprocess_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 8
    while not ready.exists():
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            raise AssertionError(f"recorder did not get ready: {proc.communicate()}")
        time.sleep(0.02)
    return proc, port, out


def _client(port):
    from dess.runtime.transport import open_session
    s = open_session("client", [f"tcp/127.0.0.1:{port}"])
    replies = list(s.liveliness().get(wire.alive_key(RUN, "recorder"), timeout=3.0))
    assert any(r.ok is not None for r in replies), "recorder liveliness token not seen"
    return s


def test_record_main_over_zenoh_stops_after_done(tmp_path):
    proc, port, out = _start_recorder(tmp_path)
    try:
        s = _client(port)
        try:
            sent = []
            for k in range(5):
                for i in range(1, 11):
                    sent.append((wire.meas_key(RUN, i), _meas(k, i)))
                sent.append((wire.status_key(RUN), _status(k)))
            sent.append((wire.setpoint_key(RUN, 2), b"\x93garbage"))   # bad: recorded as is
            sent.append((wire.status_key(RUN), _status(5, done=True)))
            for key, payload in sent:
                s.put(key, payload)
            time.sleep(0.1)
            late = (wire.used_key(RUN, 1), _used(5, 1))              # inside the grace period
            s.put(*late)
            sent.append(late)
            stdout, stderr = proc.communicate(timeout=8)
        finally:
            s.close()
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, stderr
    summary = json.loads(stdout.strip().splitlines()[-1])
    assert len(stdout.strip().splitlines()) == 1
    assert summary["messages"] == len(sent) and summary["stopped"] == "done"
    assert summary["by_kind"] == {"meas": 50, "status": 6, "setpoint": 1, "used": 1}

    log = read_log(out)
    assert log.complete
    assert [(m[0], m[3]) for m in log.messages] == sent      # raw bytes, in order
    for topic, log_ns, pub_ns, payload in log.messages:
        assert abs(log_ns - time.time_ns()) < 60e9                # wall clock
        if payload.startswith(b"\x93"):
            assert pub_ns == log_ns
        else:
            assert pub_ns == round(msgpack.unpackb(payload)["t"] * 1e9)
    assert json.loads(log.metadata["config"]["json"]) == {"tf_s": 10.0, "controller": "coop"}
    assert log.metadata["dess.recording"]["run"] == RUN
    assert log.metadata["dess.recording.end"]["stopped"] == "done"
    assert log.metadata["dess.versions"]["zenoh"]
    assert log.channels[wire.status_key(RUN)].schema_name == "dess.status"


def test_oversized_payload_is_recorded_as_a_stub(tmp_path):
    """A 10-MB payload (what the plant rejects: over wire.MAX_PAYLOAD) is not written: a stub
    on its channel says what was dropped (size, limit, SHA-256); the log stays small."""
    import hashlib
    from dess.log.recorder import STUB_FIELD
    big = b"\x00" * 10_000_000
    proc, port, out = _start_recorder(tmp_path)
    try:
        s = _client(port)
        try:
            import zenoh
            block = {"congestion_control": zenoh.CongestionControl.BLOCK}   # none dropped here
            for k in range(5):
                s.put(wire.meas_key(RUN, 1), _meas(k, 1), **block)
                if k == 2:
                    s.put(wire.setpoint_key(RUN, 3), big, **block)
                s.put(wire.status_key(RUN), _status(k, done=k == 4), **block)
            stdout, stderr = proc.communicate(timeout=20)
        finally:
            s.close()
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, stderr
    counts = json.loads(stdout.strip().splitlines()[-1])
    assert counts["oversized"] == {"messages": 1, "bytes": len(big)}
    assert out.stat().st_size < 100_000
    log = read_log(out)
    (sp,) = [m[3] for m in log.messages if m[0] == wire.setpoint_key(RUN, 3)]
    stub = msgpack.unpackb(sp)[STUB_FIELD]
    assert stub == {"reason": "size", "bytes": len(big), "limit": wire.MAX_PAYLOAD,
                    "sha256": hashlib.sha256(big).hexdigest()}
    assert json.loads(log.metadata["dess.recording.end"]["oversized"])["messages"] == 1


def test_record_main_sigterm_finishes_file(tmp_path):
    proc, port, out = _start_recorder(tmp_path)
    try:
        s = _client(port)
        try:
            for i in range(1, 11):
                s.put(wire.meas_key(RUN, i), _meas(0, i))
            time.sleep(0.3)
        finally:
            s.close()
        proc.send_signal(signal.SIGTERM)
        stdout, stderr = proc.communicate(timeout=8)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, stderr
    assert json.loads(stdout)["stopped"] == "SIGTERM"
    log = read_log(out)
    assert log.complete and len(log.messages) == 10


def test_cli_record_rejects_bad_input(tmp_path, capsys):
    from dess.cli import main
    assert main(["record", "--run", "bad/run", "--listen", "tcp/127.0.0.1:1"]) == 2
    assert "bad run id" in capsys.readouterr().err
    bad = tmp_path / "m.json"
    bad.write_text("[1, 2")
    assert main(["record", "--run", "ok", "--connect", "tcp/127.0.0.1:1",
                 "--metadata-json", str(bad)]) == 2
    assert "not valid JSON" in capsys.readouterr().err
    assert not (tmp_path / "logs").exists()


# ------------------------------------------------------------------------------- started by hand

def _wait_file(path, proc, timeout=20.0):
    deadline = time.monotonic() + timeout
    while not Path(path).exists():
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            raise AssertionError(f"{proc.args[3]} did not get ready: {proc.communicate()}")
        time.sleep(0.02)


def _hand_run(tmp_path, run, scen, recorder_first=True):
    """router, recorder, plant and ten agents started one by one, as on several machines:
    no --metadata-json anywhere. Returns (log path, plant summary)."""
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    procs = []
    try:
        router = _dess("router", "--listen", ep, "--insecure", "--ready-file",
                       tmp_path / "router.ready",
                       cwd=tmp_path)
        procs.append(router)
        _wait_file(tmp_path / "router.ready", router)
        log = tmp_path / "logs" / run / "run.mcap"

        def recorder():
            r = _dess("record", "--run", run, "--connect", ep, "--out", log, "--print-counts",
                      "--ready-file", tmp_path / "rec.ready", cwd=tmp_path)
            procs.append(r)
            _wait_file(tmp_path / "rec.ready", r)
            return r

        rec = recorder() if recorder_first else None
        plant = _dess("plant", *scen, "--run", run, "--connect", ep, "--out",
                      tmp_path / "logs" / run, "--no-fig", "--json",
                      *(["--wait-recorder"] if recorder_first else []), cwd=tmp_path)
        procs.append(plant)
        agents = [_dess("agent", "--id", i, *scen, "--run", run, "--connect", ep, "--quiet",
                        cwd=tmp_path) for i in range(1, 11)]
        procs += agents
        if not recorder_first:          # once the run goes (its config was put): ask for it
            import zenoh
            from dess.runtime.transport import open_session
            s = open_session("client", [ep])
            try:
                sub = s.declare_subscriber(wire.status_key(run), zenoh.handlers.FifoChannel(64))
                deadline = time.monotonic() + 60
                while sub.try_recv() is None:           # the first step is done
                    assert time.monotonic() < deadline and plant.poll() is None, "no status"
                    time.sleep(0.02)
            finally:
                s.close()
            rec = recorder()
        p_out, p_err = plant.communicate(timeout=120)
        assert plant.returncode == 0, p_err
        r_out, r_err = rec.communicate(timeout=30)
        assert rec.returncode == 0, r_err
        for a in agents:
            a.communicate(timeout=30)
        counts = json.loads(r_out.strip().splitlines()[-1])
        return log, json.loads(p_out), counts, r_err
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.communicate()


SCEN = ("--tf", "2", "--fault-bus", "17", "--trip", "16-17")


@pytest.fixture(scope="module")
def hand_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("hand")
    return tmp, *_hand_run(tmp, "hand1", SCEN)


def test_hand_started_log_holds_the_scenario(hand_run):
    from dess.config.scenario import Scenario
    tmp, log_path, summary, counts, r_err = hand_run
    assert summary["complete"] and summary["steps"] == 60
    log = read_log(log_path)
    assert log.complete
    sc = json.loads(log.metadata["dess.scenario"]["json"])
    assert sc == summary["scenario"]                       # the plant's resolved scenario
    assert Scenario.from_dict(sc).tf_s == 2.0
    run = json.loads(log.metadata["dess.run"]["json"])
    assert run["run"] == "hand1" and run["mode"] == "lockstep"
    assert run["agents"] == list(range(1, 11)) and run["hub"].startswith("tcp/127.0.0.1:")
    assert log.metadata["dess.plant.versions"]["dess"]
    # heard on the subscription or asked for (the plant's queryable is up long before its put,
    # which waits for the ten agents): either way the plant's own configuration
    assert log.metadata["dess.recording.end"]["config"] in ("message", "query")
    assert counts["config"] == log.metadata["dess.recording.end"]["config"]
    assert counts["by_kind"]["config"] == 1
    assert "warning" not in r_err
    # the config message itself is in the log, on its own channel, and decodes
    cfg = [m for t, _k, m in decoded(log) if t == wire.config_key("hand1")]
    assert len(cfg) == 1 and cfg[0]["scenario"] == sc


def test_hand_started_log_reports_and_verifies(hand_run):
    tmp, log_path, summary, _c, _e = hand_run
    r = subprocess.run([sys.executable, "-m", "dess.cli", "replay", "--verify", str(log_path)],
                       env=subprocess_env(), capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("verify OK: 600 of 600 setpoints")
    r = subprocess.run([sys.executable, "-m", "dess.cli", "report", str(log_path), "--json",
                        "--no-fig"], env=subprocess_env(), capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout)
    assert rep["source"]["angles_approximated"] is False
    assert "note" not in r.stderr
    sim = subprocess.run([sys.executable, "-m", "dess.cli", "simulate", *SCEN, "--json"],
                         env=subprocess_env(), capture_output=True, text=True, timeout=120)
    assert sim.returncode == 0, sim.stderr
    s = json.loads(sim.stdout)
    # the plant's own angle extremes travel in the status: the same as in process
    assert abs(rep["max_angle_spread_deg"] - s["max_angle_spread_deg"]) <= 1e-6
    assert abs(rep["max_angle_spread_deg"] - summary["max_angle_spread_deg"]) <= 1e-6
    assert abs(rep["max_freq_dev_hz"] - s["max_freq_dev_hz"]) <= 1e-9
    assert rep["stable"] == s["stable"]
    assert rep["t_end_s"] == pytest.approx(s["t_end_s"], abs=1e-12)
    assert rep["final_freq_dev_hz"] == pytest.approx(s["final_freq_dev_hz"], abs=1e-12)


def test_late_recorder_asks_the_plant(tmp_path):
    """A recorder started after the plant put its config gets it through the queryable."""
    log_path, summary, counts, r_err = _hand_run(tmp_path, "late1",
                                                 ("--tf", "6", "--realtime"),
                                                 recorder_first=False)
    assert summary["complete"]
    log = read_log(log_path)
    assert json.loads(log.metadata["dess.scenario"]["json"]) == summary["scenario"]
    assert counts["config"] == "query"
    assert summary["plant_messages"]["config_queries"] >= 1
    # it lost the first steps (at least step 0, whose status it waited for): the report of its
    # log is not "complete" and names them
    r = subprocess.run([sys.executable, "-m", "dess.cli", "report", str(log_path), "--json",
                        "--no-fig"], env=subprocess_env(), capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout)
    miss = rep["source"]["steps_missing"]
    assert rep["complete"] is False and rep["file_complete"] is True
    assert miss and miss[0][0] == 0 and rep["source"]["steps_recorded"] < 180
    assert f"lacks steps 0-{miss[0][1]}" in r.stderr


def test_recorder_without_a_plant_warns_and_says_so(tmp_path):
    proc, port, out = _start_recorder(tmp_path, max_s=1.5)
    stdout, stderr = proc.communicate(timeout=10)
    assert proc.returncode == 0, stderr
    assert json.loads(stdout)["config"] == "not received"
    assert "dess.scenario" not in read_log(out).metadata
    assert "no configuration from the plant" in stderr and len(stderr.splitlines()) == 1


def test_cli_record_non_utf8_metadata_json(tmp_path):
    bad = tmp_path / "m.json"
    bad.write_bytes(b'{"dess.scenario": "\xff\xfe"}')
    out = tmp_path / "x" / "run.mcap"
    r = subprocess.run([sys.executable, "-m", "dess.cli", "record", "--run", "ok", "--connect",
                        "tcp/127.0.0.1:1", "--metadata-json", str(bad), "--out", str(out)],
                       cwd=tmp_path, env=subprocess_env(), capture_output=True, text=True, timeout=30)
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1 and "not UTF-8" in r.stderr
    assert "Traceback" not in r.stderr and r.stdout == ""
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.json"]     # nothing written


def test_recorder_takes_the_runs_agents_from_the_run_record():
    """The recorder checks agent ids against the run's N (the dess.run record's agents, given
    by dess run or taken from the plant's config); None (the sanity bound) until it knows."""
    from dess.log.recorder import _n_agents
    from dess.log.writer import RUN_RECORD, normalize_metadata
    assert _n_agents(normalize_metadata({RUN_RECORD: {"agents": [1, 2, 3, 4]}})) == 4
    assert _n_agents(normalize_metadata({RUN_RECORD: {"agents": list(range(1, 49))}})) == 48
    assert _n_agents({}) is None and _n_agents(normalize_metadata({RUN_RECORD: {}})) is None
