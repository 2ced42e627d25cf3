"""dess replay / report / export on real logs: one recorded by the distributed runtime
(``dess run``), the others synthesised in process from the same Plant + AgentCore objects and
written with McapRecorder (fast, and able to leave things out on purpose)."""
from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
import time
from pathlib import Path

import msgpack
import pytest

from dess.runtime import wire
from dess.cli import main
from dess.log.reader import read_log
from dess.log.writer import McapRecorder, publish_time_ns
from helpers import REPO, subprocess_env


def _cli(capsys, *argv):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


# ------------------------------------------------------------------------------- fixtures

@pytest.fixture(scope="module")
def runtime_log(tmp_path_factory):
    """A fresh log of the distributed runtime: dess run --tf 2 (plant, 10 agents, recorder)."""
    d = tmp_path_factory.mktemp("rt")
    p = subprocess.run([sys.executable, "-m", "dess.cli", "run", "--tf", "2", "--json", "--quiet",
                        "--no-fig", "--logs", str(d), "--run", "rt1"], cwd=REPO, env=subprocess_env(),
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    summary = json.loads(p.stdout)
    log = d / "rt1" / "run.mcap"          # the run's name: its files are run-000.mcap, ...
    from dess.log.writer import segment_files
    assert segment_files(log) and summary["mcap"] == [str(f) for f in segment_files(log)]
    return log, summary


def synth_log(path, *, tf_s=1.0, controller="coop", run="syn", with_delta=False,
              drop_used=False, legacy_used=False, no_scenario=False, restart=None,
              restart_dead=True, chunk_size=4096, inject=None, external=(), skip=None):
    """Lockstep run in process, published as the runtime publishes it, recorded with
    McapRecorder. ``restart={i: k}``: agent i restarts (fresh AgentCore) at step k, listed dead
    in the status of step k-1 if ``restart_dead``. ``used`` rides in the setpoint, or with
    ``legacy_used`` in a ``used`` message of its own (older logs); ``drop_used``: neither.
    ``inject(k, where, sent, put)``: called before the agents' setpoints of step k
    (``where="before"``) and after the plant's status of step k (``"after"``) with the setpoint
    maps sent so far (``sent[(i, k)]``) and ``put(key, payload)``: an authorised identity's
    extra messages. Agents in ``external`` send no used map and a P_s of their own law (an
    external agent: here the dess law plus 1e-9). ``skip={i: steps}``: agent i does not step
    at those steps (a real-time agent that skipped to a newer measurement; its last value is
    held). Returns the plant's SimResult."""
    from agents.core import AgentCore
    from dess.config.scenario import Scenario
    from plant_server.plant import Plant
    from topology.graph import load_graph

    sc = Scenario(tf_s=tf_s, controller=controller)
    g = load_graph(sc.topology)
    plant = Plant(sc)
    agents = {i: AgentCore(i, sc, g.neighbours(i)) for i in g.ids}
    meta = {} if no_scenario else {"dess.scenario": sc.to_dict(), "dess.run": {"run": run}}
    rec = McapRecorder(path, meta, chunk_size=chunk_size)
    log_ns = 1_800_000_000_000_000_000
    restart = restart or {}
    skip = skip or {}
    sent = {}
    held = {}

    def put(key, payload):
        nonlocal log_ns
        log_ns += 20_000
        rec.write(key, payload, log_ns, publish_time_ns(payload, log_ns)[0])

    while not plant.done:
        k = plant.k
        meas = plant.measure()
        for m in meas:
            put(wire.meas_key(run, m["i"]), wire.encode("meas", {**m, "run": run}))
        by_id = {m["i"]: m for m in meas}
        if inject is not None:
            inject(k, "before", sent, put)
        P = []
        for i in sorted(agents):
            if restart.get(i) == k:
                agents[i] = AgentCore(i, sc, g.neighbours(i))
            if k in skip.get(i, ()):
                P.append(held.get(i, 0.0))
                continue
            P_s, sat, used = agents[i].step(by_id[i], {j: by_id[j] for j in g.neighbours(i)}, k)
            held[i] = P_s
            if i in external:
                P_s = P_s + 1e-9
            P.append(P_s)
            t = by_id[i]["t"]
            sp = {"run": run, "k": k, "t": t, "i": i, "P_s": P_s, "saturated": sat,
                  "rejected": 0}
            if not (drop_used or legacy_used or i in external):
                sp["used"] = used
            sent[(i, k)] = sp
            put(wire.setpoint_key(run, i), wire.encode("setpoint", sp))
            if legacy_used and not drop_used:
                put(wire.used_key(run, i), wire.encode("used", {
                    "run": run, "k": k, "t": t, "i": i, "used": used}))
        plant.advance(P)
        st = {"run": run, "k": k, "t": k * sc.Ts_s, "misses": 0, "clips": plant.clipped,
              "done": plant.done, "events": [],
              "dead": [i for i, k0 in restart.items() if restart_dead and k0 - 1 == k]}
        if with_delta:
            st["delta"] = [float(x) for x in plant.delta]
        put(wire.status_key(run), wire.encode("status", st))
        if inject is not None:
            inject(k, "after", sent, put)
        log_ns += int(sc.Ts_s * 1e9)
    rec.close()
    return plant.result()


@pytest.fixture(scope="module")
def synth(tmp_path_factory):
    p = tmp_path_factory.mktemp("syn") / "run.mcap"
    res = synth_log(p)
    return p, res


def rewrite(src, dst, change):
    """Copy an MCAP log message by message; ``change(topic, payload) -> payload``."""
    log = read_log(src)
    rec = McapRecorder(dst, log.metadata, add_versions=False, chunk_size=8192)
    for topic, log_ns, pub_ns, payload in log.messages:
        rec.write(topic, change(topic, payload), log_ns, pub_ns)
    rec.close()


# ------------------------------------------------------------------------------- verify

def test_verify_passes_on_fresh_runtime_log(runtime_log, capsys):
    log, summary = runtime_log
    assert summary["complete"] and summary["messages"] == read_log(log).count()
    rc, out, err = _cli(capsys, "replay", log, "--verify")
    assert rc == 0, err
    assert out.startswith("verify OK: 600 of 600 setpoints of 10 agents reproduced bit for bit")
    assert "msgs/s" in out and out.count("\n") == 1
    rc, out, _ = _cli(capsys, "replay", log, "--verify", "--json")
    r = json.loads(out)
    assert rc == 0 and r["ok"] and r["mismatches"] == 0 and r["unchecked"] == 0
    assert r["checked"] == 600 and r["agents"] == list(range(1, 11)) and r["steps"] == [0, 59]


def test_verify_names_first_mismatch_one_ulp(runtime_log, tmp_path, capsys):
    log, _ = runtime_log
    msgs = [(t, wire.decode("setpoint", p)) for t, _l, _p, p in read_log(log).messages
            if t.endswith("/setpoint")]
    # a setpoint in the middle of the run that is not at the limit
    cands = [m for _t, m in msgs if 25 <= m["k"] <= 40 and not m["saturated"] and m["P_s"] != 0]
    victim = max(cands, key=lambda m: abs(m["P_s"]))
    new_val = math.nextafter(victim["P_s"], math.inf)
    assert new_val != victim["P_s"] and abs(new_val - victim["P_s"]) < 1e-15

    def change(topic, payload):
        if topic == wire.setpoint_key("rt1", victim["i"]):
            m = msgpack.unpackb(payload)
            if m["k"] == victim["k"]:
                m["P_s"] = new_val
                return msgpack.packb(m, use_bin_type=True)
        return payload

    bad = tmp_path / "altered.mcap"
    rewrite(log, bad, change)
    rc, out, err = _cli(capsys, "replay", bad, "--verify")
    assert rc == 1
    assert f"agent {victim['i']}, step {victim['k']}" in out
    assert f"expected P_s={new_val!r}" in out and f"got {victim['P_s']!r}" in out
    assert "1 of 600 setpoints differ" in out            # recorded inputs: no knock-on effect
    assert "verify FAILED" in err and "Traceback" not in err
    rc, out, _ = _cli(capsys, "replay", bad, "--verify", "--json")
    fm = json.loads(out)["first_mismatch"]
    assert (fm["agent"], fm["step"], fm["expected"], fm["got"]) == (
        victim["i"], victim["k"], new_val, victim["P_s"])


def test_verify_synthetic_controllers_and_restart(tmp_path, capsys):
    for ctl in ("local", "pfl"):
        p = tmp_path / f"{ctl}.mcap"
        synth_log(p, tf_s=0.8, controller=ctl, drop_used=True)   # no neighbours: used not needed
        rc, out, err = _cli(capsys, "replay", p, "--verify")
        assert rc == 0 and "verify OK" in out, err
    # agent 3 restarted at step 22 (a fresh controller, integral 0), the plant saw it dead
    p = tmp_path / "restart.mcap"
    synth_log(p, tf_s=1.0, restart={3: 22})
    rc, out, _ = _cli(capsys, "replay", p, "--verify", "--json")
    r = json.loads(out)
    assert rc == 0 and r["ok"] and r["restarts"] == 1 and r["per_agent"]["3"]["restarts"] == 1
    # no dead flag: the continuing hypothesis fails, the fresh one is tried and wins
    p = tmp_path / "restart2.mcap"
    synth_log(p, tf_s=1.0, restart={3: 22}, restart_dead=False)
    rc, out, _ = _cli(capsys, "replay", p, "--verify", "--json")
    r = json.loads(out)
    assert rc == 1 and r["first_mismatch"]["agent"] == 3 and r["first_mismatch"]["step"] == 22


def test_verify_reads_older_logs_with_used_messages(tmp_path, capsys):
    """Logs written before ``used`` moved into the setpoint: a ``used`` message per agent and
    step on ``agent/<i>/used``; verify reads those the same way."""
    p = tmp_path / "legacy.mcap"
    synth_log(p, tf_s=0.8, legacy_used=True)
    log = read_log(p)
    assert log.count(wire.used_key("syn", 4)) == 24
    assert all("used" not in wire.decode("setpoint", pl) for t, _l, _p, pl in log.messages
               if t.endswith("/setpoint"))
    rc, out, err = _cli(capsys, "replay", p, "--verify", "--json")
    r = json.loads(out)
    assert rc == 0 and r["ok"] and r["checked"] == 240 and r["unchecked"] == 0, err


def test_verify_needs_scenario_used_meas(tmp_path, capsys):
    p = tmp_path / "noused.mcap"
    synth_log(p, tf_s=0.7, drop_used=True)
    rc, out, err = _cli(capsys, "replay", p, "--verify")
    assert rc == 2 and out == "" and "no used records" in err and err.count("\n") == 1
    p = tmp_path / "noscen.mcap"
    synth_log(p, tf_s=0.7, no_scenario=True)
    rc, _, err = _cli(capsys, "replay", p, "--verify")
    assert rc == 2 and "dess.scenario" in err and err.count("\n") == 1
    src = tmp_path / "full.mcap"
    synth_log(src, tf_s=0.7)
    p = tmp_path / "nomeas.mcap"
    log = read_log(src)
    rec = McapRecorder(p, log.metadata, add_versions=False)
    for topic, l, pub, payload in log.messages:
        if not topic.endswith("/meas"):
            rec.write(topic, payload, l, pub)
    rec.close()
    rc, _, err = _cli(capsys, "replay", p, "--verify")
    assert rc == 2 and "no meas messages" in err
    rc, _, err = _cli(capsys, "replay", src, "--verify", "--max")
    assert rc == 2 and "--max" in err


# ------------------------------------------------------------------------------- truncation

def _cut(src: Path, dst: Path) -> tuple[int, int]:
    """Cut ``src`` in the middle of its third chunk; (bytes kept, messages before the cut)."""
    from mcap.reader import make_reader
    from dess.log.recover import rebuild
    one = dst.with_name("whole.mcap")       # the run's segments as one file of small chunks
    one.write_bytes(rebuild(read_log(src), chunk_size=4096))
    src = one
    with open(src, "rb") as f:
        chunks = sorted(make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
    assert len(chunks) >= 3, "need a log with at least three chunks"
    c = chunks[2]
    n_cut = c.chunk_start_offset + c.chunk_length // 2
    data = src.read_bytes()
    dst.write_bytes(data[:n_cut])
    t_end = chunks[1].message_end_time
    expect = sum(1 for m in read_log(src).messages if m[1] <= t_end)
    return n_cut, expect


def test_truncated_log_read_to_last_chunk(runtime_log, tmp_path, capsys):
    log, _ = runtime_log
    cut = tmp_path / "cut.mcap"
    n_cut, expect = _cut(log, cut)
    part = read_log(cut)
    assert not part.complete and part.count() == expect > 0
    rc, out, err = _cli(capsys, "replay", cut, "--verify")
    assert rc == 0, err
    assert "incomplete" in err and "last complete chunk" in err and f"truncated at byte {n_cut}" in err
    assert "verify OK" in out and "(log truncated)" in out
    rc, out, err = _cli(capsys, "report", cut, "--out", tmp_path / "rep", "--json")
    assert rc == 0 and "last complete chunk" in err
    r = json.loads(out)
    assert not r["complete"] and "last complete chunk" in r["lost"]
    assert 0 < r["source"]["steps_recorded"] < r["source"]["n_steps"] == 60
    assert (tmp_path / "rep" / "cut.report.json").is_file() and (tmp_path / "rep" / "cut.fig4.png").is_file()
    rc, out, err = _cli(capsys, "export", cut, "--json", tmp_path / "cut.json.mcap")
    assert rc == 0 and "last complete chunk" in err
    assert read_log(tmp_path / "cut.json.mcap").count() == expect


def test_not_mcap_is_a_clear_error(tmp_path, capsys):
    junk = tmp_path / "junk.mcap"
    junk.write_text("this is not an mcap file\n")
    for argv in (["replay", junk, "--verify"], ["replay", junk, "--max"], ["report", junk],
                 ["export", junk, "--out", tmp_path / "o"], ["export", junk, "--json",
                                                              tmp_path / "o.mcap"]):
        rc, out, err = _cli(capsys, *argv)
        assert rc == 2 and out == "" and err == f"dess: error: {junk} is not an MCAP file\n"
    assert not (tmp_path / "o.mcap").exists() and not (tmp_path / "o").exists()
    rc, _, err = _cli(capsys, "report", tmp_path / "missing.mcap")
    assert rc == 2 and "no such file" in err


# ------------------------------------------------------------------------------- report

def test_report_from_runtime_log_matches_plant_summary(runtime_log, tmp_path, capsys):
    log, summary = runtime_log
    rc, out, err = _cli(capsys, "report", log, "--out", tmp_path)
    assert rc == 0, err
    assert out.startswith("report: run rt1: stable") and "(approximated)" not in out
    assert "note" not in err                  # the runtime records the plant's angles
    r = json.loads((tmp_path / "run.report.json").read_text())
    assert (tmp_path / "run.fig4.png").stat().st_size > 10_000
    assert r["stable"] == summary["stable"]
    # the plant's extremes over its integration steps travel in the status
    assert abs(r["max_angle_spread_deg"] - summary["max_angle_spread_deg"]) <= 1e-6
    assert r["max_freq_dev_hz"] == pytest.approx(summary["max_freq_dev_hz"], abs=1e-12)
    assert r["final_freq_dev_hz"] == pytest.approx(summary["final_freq_dev_hz"], abs=1e-12)
    assert r["t_end_s"] == pytest.approx(summary["t_end_s"], abs=1e-12)
    assert r["storage_energy_MJ"] == pytest.approx(summary["storage_energy_MJ"], rel=1e-12)
    assert r["source"]["angles_approximated"] is False
    assert r["source"]["steps_recorded"] == 60
    assert r["source"]["neighbour_values"]["age_steps"] == {"0": 1440}   # lockstep, ideal links


def test_report_of_an_older_log_approximates_the_angles(runtime_log, tmp_path, capsys):
    """A log written before the status carried the angles: the report still works, from the
    speeds, and says so."""
    from mcap.writer import Writer
    log, summary = runtime_log
    orig = read_log(log)
    old = tmp_path / "old.mcap"
    with open(old, "wb") as f:
        w = Writer(f)
        w.start()
        for name, rec in orig.metadata.items():
            w.add_metadata(name, rec)
        chans = {}
        for topic, l, p, payload in orig.messages:
            if topic.endswith("/plant/config"):
                continue
            m = msgpack.unpackb(payload)
            if topic.endswith("/plant/status"):
                for f_ in ("delta", "d_omega", "spread_max", "d_omega_max"):
                    m.pop(f_)
            if topic not in chans:
                sid = w.register_schema("s", "jsonschema", b"{}")
                chans[topic] = w.register_channel(topic, "msgpack", sid)
            w.add_message(chans[topic], l, msgpack.packb(m), p)
        w.finish()
    rc, out, err = _cli(capsys, "report", old, "--out", tmp_path, "--json")
    assert rc == 0, err
    assert "APPROXIMATED" in err
    r = json.loads(out)
    assert r["source"]["angles_approximated"] is True
    assert r["max_freq_dev_hz"] <= summary["max_freq_dev_hz"] * (1 + 1e-12)
    assert r["max_freq_dev_hz"] == pytest.approx(summary["max_freq_dev_hz"], rel=0.02)
    assert r["max_angle_spread_deg"] == pytest.approx(summary["max_angle_spread_deg"], abs=1.0)
    assert r["stable"] == summary["stable"]
    rc, out, err = _cli(capsys, "replay", "--verify", old)
    assert rc == 0 and out.startswith("verify OK"), err


def test_report_uses_status_delta(tmp_path, capsys):
    p = tmp_path / "d.mcap"
    res = synth_log(p, tf_s=1.5, with_delta=True)
    rc, out, err = _cli(capsys, "report", p, "--json")
    assert rc == 0 and "APPROXIMATED" not in err
    r = json.loads(out)
    s = res.summary()
    assert r["source"]["angles_approximated"] is False and "status" in r["source"]["angles"]
    assert r["max_angle_spread_deg"] == pytest.approx(s["max_angle_spread_deg"], abs=0.2)
    assert r["stable"] == s["stable"]
    assert (tmp_path / "d.report.json").is_file() and (tmp_path / "d.fig4.png").is_file()


def test_report_says_not_settled_as_every_command_does(tmp_path, capsys):
    """dess report's line used "stabilisation -": it now has the one wording (metrics.stabilisation_text)."""
    p = tmp_path / "w.mcap"
    synth_log(p, tf_s=1.5, with_delta=True)
    rc, out, err = _cli(capsys, "report", p, "--no-fig")
    assert rc == 0 and "stabilisation not settled by tf = 1.5 s (±0.05 Hz, 2-s dwell)," in out


# ------------------------------------------------------------------------------- export

def test_export_json_and_csv(synth, tmp_path, capsys):
    from mcap.reader import make_reader
    src, _ = synth
    orig = read_log(src)
    out = tmp_path / "x.json.mcap"
    rc, o, err = _cli(capsys, "export", src, "--json", out, "--csv", tmp_path / "csv")
    assert rc == 0, err
    with open(out, "rb") as f:
        reader = make_reader(f)
        got = [(ch.topic, m.log_time, m.publish_time, json.loads(m.data), sc.encoding,
                ch.message_encoding, json.loads(sc.data))
               for sc, ch, m in reader.iter_messages(log_time_order=False)]
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    assert len(got) == orig.count()
    for (topic, l, pub, payload), (t2, l2, p2, obj, senc, menc, schema) in zip(orig.messages, got):
        assert (topic, l, pub) == (t2, l2, p2)
        assert obj == msgpack.unpackb(payload)
        assert senc == "jsonschema" and menc == "json"
        assert schema["$id"].endswith("/" + wire.kind_of(topic))
    assert meta["dess.scenario"] == orig.metadata["dess.scenario"] and "dess.export" in meta
    files = sorted(p.name for p in (tmp_path / "csv").iterdir())
    assert len(files) == len(orig.channels) == 21 and "plant_status.csv" in files
    lines = (tmp_path / "csv" / "agent_10_setpoint.csv").read_text().splitlines()
    assert lines[0].split(",") == ["log_time_ns", "publish_time_ns", "v", "run", "k", "t", "i",
                                   "P_s", "saturated", "rejected", "used.1", "used.2", "used.3"]
    assert len(lines) == 1 + orig.count(wire.setpoint_key("syn", 10))
    meas = (tmp_path / "csv" / "gen_4_meas.csv").read_text().splitlines()
    hdr = meas[0].split(",")
    row = dict(zip(hdr, meas[5].split(",")))
    m5 = wire.decode("meas", [p for t, _l, _p, p in orig.messages if t == wire.meas_key("syn", 4)][4])
    assert float(row["d_omega"]) == m5["d_omega"] and float(row["P_e"]) == m5["P_e"]
    assert not [p for p in tmp_path.iterdir() if ".tmp" in p.name]
    assert "deprecated" in err and len(err.splitlines()) == 1      # the old --json FILE form
    rc, _, err = _cli(capsys, "export", src, "--json", src)
    assert rc == 2 and "is the input log" in err


def test_export_out_dir_like_every_other_command(synth, tmp_path, capsys):
    src, _ = synth
    orig = read_log(src)
    stem = Path(src).stem
    rc, o, err = _cli(capsys, "export", src, "--out", tmp_path / "exp")
    assert rc == 0 and err == "", err
    copy = read_log(tmp_path / "exp" / f"{stem}.json.mcap")
    assert copy.count() == orig.count()
    assert copy.metadata["dess.scenario"] == orig.metadata["dess.scenario"]
    assert len(list((tmp_path / "exp" / f"{stem}-csv").iterdir())) == len(orig.channels)
    assert sorted(p.name for p in (tmp_path / "exp").iterdir()) == [f"{stem}-csv",
                                                                    f"{stem}.foxglove.mcap",
                                                                    f"{stem}.json.mcap"]
    rc, o, err = _cli(capsys, "export", src, "--out", tmp_path / "f", "--foxglove")
    assert rc == 0 and [p.name for p in (tmp_path / "f").iterdir()] == [f"{stem}.foxglove.mcap"]
    rc, o, err = _cli(capsys, "export", src, "--out", tmp_path / "j", "--format", "json")
    assert rc == 0 and [p.name for p in (tmp_path / "j").iterdir()] == [f"{stem}.json.mcap"]
    rc, o, err = _cli(capsys, "export", src, "--out", tmp_path / "c", "--format", "csv")
    assert rc == 0 and [p.name for p in (tmp_path / "c").iterdir()] == [f"{stem}-csv"]
    rc, _, err = _cli(capsys, "export", src, "--out", tmp_path / "z", "--json", tmp_path / "z.mcap")
    assert rc == 2 and len(err.splitlines()) == 1 and not (tmp_path / "z").exists()


# ------------------------------------------------------------------------------- replay on Zenoh

def _drain(sub):
    out = []
    while True:
        s = sub.try_recv()
        if s is None:
            return out
        out.append((str(s.key_expr), s.payload.to_bytes()))


def test_replay_publishes_on_zenoh(synth, capsys):
    import zenoh
    from dess.runtime.transport import free_port, open_session
    src, _ = synth
    orig = read_log(src)
    ep = f"tcp/127.0.0.1:{free_port()}"
    hub = open_session("router", [], [ep])
    try:
        sub = hub.declare_subscriber("dess/**", zenoh.handlers.FifoChannel(100_000))
        rc, out, err = _cli(capsys, "replay", src, "--max", "--connect", ep)
        assert rc == 0, err
        assert f"published {orig.count()} of {orig.count()} messages on 21 topics" in out
        # progress on the one dess.runtime.progress line: its last state, whole, at the end
        assert err.splitlines()[-1].startswith(f"dess replay: {orig.count()}/{orig.count()}  messages")
        got = []
        t_end = time.monotonic() + 3.0
        while len(got) < orig.count() and time.monotonic() < t_end:
            got += _drain(sub)
            time.sleep(0.02)
        assert got == [(t, p) for t, _l, _pub, p in orig.messages]     # all, in order, unchanged
        # selection by topic and simulated time, under another run id, paced (rate 50)
        rc, out, err = _cli(capsys, "replay", src, "--rate", "50", "--topics", "gen/*/meas",
                            "--start", "0.5", "--end", "0.6", "--as-run", "again",
                            "--connect", ep, "--json")
        assert rc == 0, err
        r = json.loads(out)
        assert r["published"] == 40 and r["rate"] == 50                 # steps 15..18 x 10
        time.sleep(0.2)
        got = _drain(sub)
        assert len(got) == 40 and all(k.startswith("dess/again/gen/") for k, _ in got)
        ms = [wire.decode("meas", p, run="again") for _k, p in got]
        assert sorted({m["k"] for m in ms}) == [15, 16, 17, 18]
        rc, _, err = _cli(capsys, "replay", src, "--max", "--topics", "nothing/*", "--connect", ep)
        assert rc == 2 and "nothing to replay" in err
    finally:
        hub.close()


def test_replay_ctrl_c_stops_cleanly(synth):
    from dess.runtime.transport import free_port, open_session
    src, _ = synth
    ep = f"tcp/127.0.0.1:{free_port()}"
    hub = open_session("router", [], [ep])
    try:
        # --clock sim: 1 s of simulated time at rate 0.5 -> 2 s; interrupt in the middle
        p = subprocess.Popen([sys.executable, "-m", "dess.cli", "replay", str(src), "--clock",
                              "sim", "--rate", "0.5", "--wait-subscribers", "0", "--connect", ep],
                             cwd=REPO, env=subprocess_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True)
        t_end = time.monotonic() + 20
        while time.monotonic() < t_end:          # wait until it is publishing
            time.sleep(0.1)
            if p.poll() is not None:
                break
            line = p.stderr.readline()
            if "dess replay:" in line:
                break
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=10)
    finally:
        hub.close()
    assert p.returncode == 130, err
    assert "interrupted after" in err and "Traceback" not in err
    assert "published" in out


# ------------------------------------------------------------------------------- verify: what the plant used

def _forged(sp, **change):
    return wire.encode("setpoint", {**sp, **change})


def test_verify_one_late_setpoint_is_ignored_not_failed(tmp_path, capsys):
    """Agent 4's identity sends, at step 30, a forged setpoint of step 10: the plant ignored it
    (late), the run is the clean one; verify checks the 600 used setpoints, reports the late
    one apart, and exits 0."""
    def late(k, where, sent, put):
        if k == 30 and where == "after":
            put(wire.setpoint_key("syn", 4), _forged(sent[(4, 10)], P_s=0.123))
    p = tmp_path / "late.mcap"
    synth_log(p, tf_s=2.0, inject=late)
    rc, out, err = _cli(capsys, "replay", p, "--verify")
    assert rc == 0, out + err
    assert out.startswith("verify OK: 600 of 601 setpoints of 10 agents reproduced bit for bit")
    assert "1 ignored by the plant (not checked)" in out
    assert "ignored by the plant: 1 late setpoint" in err and "1 not the law's output" in err
    rc, out, _ = _cli(capsys, "replay", p, "--verify", "--json")
    r = json.loads(out)
    assert r["ok"] and r["mismatches"] == 0 and r["checked"] == 600
    assert r["ignored"]["late"]["setpoints"] == 1 and r["ignored"]["late"]["not_reproduced"] == 1
    assert r["per_agent"]["4"]["ignored"] == 1


def test_verify_flood_gives_no_false_mismatch(tmp_path, capsys):
    """After every step, agent 4's identity repeats 20 forged setpoints of that step (the plant
    keeps the first: duplicates), 20 of five steps before (late) and 20 of five steps ahead
    (future: the plant refuses them)."""
    def flood(k, where, sent, put):
        if where == "after":
            for n in range(20):
                put(wire.setpoint_key("syn", 4), _forged(sent[(4, k)], P_s=0.001 * n))
                if k >= 5:
                    put(wire.setpoint_key("syn", 4), _forged(sent[(4, k - 5)], P_s=-0.001 * n))
                if k + 5 < 60:
                    put(wire.setpoint_key("syn", 4), _forged(sent[(4, k)], k=k + 5, P_s=0.002))
    p = tmp_path / "flood.mcap"
    synth_log(p, tf_s=2.0, inject=flood)
    rc, out, err = _cli(capsys, "replay", p, "--verify", "--json")
    r = json.loads(out)
    assert rc == 0 and r["ok"] and r["mismatches"] == 0 and r["checked"] == 600, err
    ig = r["ignored"]
    assert ig["duplicate"]["setpoints"] == 60 * 20 and ig["late"]["setpoints"] == 55 * 20
    assert ig["future"]["setpoints"] == 55 * 20 == ig["future"]["not_reproduced"]
    assert ig["duplicate"]["not_reproduced"] == 60 * 20      # none is the law's value
    assert ig["late"]["not_reproduced"] >= 55 * 19


def test_verify_fails_on_a_forged_setpoint_the_plant_used(tmp_path, capsys):
    """A forged setpoint of the open step that arrives before the agent's own is the one the
    plant used: a real mismatch, and verify says so (exit 1)."""
    def first(k, where, sent, put):
        if k == 20 and where == "before":
            put(wire.setpoint_key("syn", 4), wire.encode("setpoint", {
                "run": "syn", "k": 20, "t": 20 * 2 / 60, "i": 4, "P_s": 0.05, "saturated": False}))
    p = tmp_path / "first.mcap"
    synth_log(p, tf_s=1.0, inject=first)
    rc, out, err = _cli(capsys, "replay", p, "--verify")
    assert rc == 1 and "agent 4, step 20" in out and "expected P_s=0.05" in out
    assert "1 ignored by the plant" in out          # the agent's own, second: a duplicate


def test_verify_names_external_agents_and_checks_the_others(tmp_path, capsys):
    p = tmp_path / "ext.mcap"
    synth_log(p, tf_s=1.0, external=(3,))
    rc, out, err = _cli(capsys, "replay", p, "--verify")
    assert rc == 0, out + err
    assert out.startswith("verify OK (partly: external agents): 270 of 300 setpoints of 9 agents")
    assert "agent 3 external (not dess agents: no used map), 30 setpoints not checked" in out
    assert "not fully verified: agent 3 sent setpoints without a used map" in err
    rc, out, _ = _cli(capsys, "replay", p, "--verify", "--json")
    r = json.loads(out)
    assert r["external_agents"] == [3] and r["agents"] == [1, 2, 4, 5, 6, 7, 8, 9, 10]
    assert r["per_agent"]["3"] == {"external": True, "setpoints": 30}


def test_verify_refuses_one_segment_of_a_log(tmp_path, capsys):
    """Segment 1 of a two-segment log, given alone: exit 2 and one line saying what it is; the
    whole log verifies."""
    from dess.log.writer import SEGMENT_RECORD
    src = tmp_path / "src.mcap"
    synth_log(src, tf_s=1.0)
    log = read_log(src)
    d = tmp_path / "r"
    d.mkdir()
    half = len(log.messages) // 2
    for idx, part in enumerate((log.messages[:half], log.messages[half:])):
        rec = McapRecorder(d / f"run-{idx:03d}.mcap", {**log.metadata, SEGMENT_RECORD: {
            "index": str(idx), "base": "run.mcap"}}, add_versions=False)
        for topic, log_ns, pub_ns, payload in part:
            rec.write(topic, payload, log_ns, pub_ns)
        rec.close()
    rc, out, err = _cli(capsys, "replay", d / "run-001.mcap", "--verify")
    assert rc == 2 and out == "" and err.count("\n") == 1, err
    assert "run-001.mcap is segment 1 of the log run.mcap" in err and "verify the whole log" in err
    for whole in (d, d / "run.mcap"):
        rc, out, err = _cli(capsys, "replay", whole, "--verify")
        assert rc == 0 and out.startswith("verify OK: 300 of 300"), err


# ------------------------------------------------------------------------------- report: what happened

def test_report_says_misses_failsafe_deaths_rejoins_and_link_changes(tmp_path, capsys):
    """The plant's statuses say it (misses, failsafe, dead: the gate behind its summary), and
    its link confirmation: the report says it too, not only "stable"."""
    src = tmp_path / "src.mcap"
    synth_log(src, tf_s=2.0)

    def change(topic, payload):
        if topic != wire.status_key("syn"):
            return payload
        m = msgpack.unpackb(payload)
        k = m["k"]
        m["misses"] = min(max(k - 29, 0), 3)             # agent 4 misses steps 30-32
        m["failsafe"] = [4] if 32 <= k < 40 else []
        m["dead"] = [4] if 40 <= k < 50 else []
        return msgpack.packb(m, use_bin_type=True)

    p = tmp_path / "events.mcap"
    rewrite(src, p, change)
    log = read_log(p)
    rec = McapRecorder(tmp_path / "ev2.mcap", log.metadata, add_versions=False)
    for topic, l, pub, payload in log.messages:
        rec.write(topic, payload, l, pub)
        if topic == wire.status_key("syn") and msgpack.unpackb(payload)["k"] == 29:
            cut = wire.encode("links", {"run": "syn", "k": 30, "t": 1.0, "origin": "plant",
                                        "changes": [{"link": "4<->5", "down": True}]})
            rec.write(wire.links_key("syn"), cut, l + 1, pub)
    rec.close()
    rc, out, err = _cli(capsys, "report", tmp_path / "ev2.mcap", "--no-fig")
    assert rc == 0, err
    assert ("3 deadline misses in steps 30-32; links at t=1.00 s: 4<->5: down=True; agent 4 in "
            "failsafe at t=1.07 s; agent 4 died at t=1.33 s; agent 4 out of failsafe at "
            "t=1.33 s; agent 4 rejoined at t=1.67 s") in out
    rc, out, _ = _cli(capsys, "report", tmp_path / "ev2.mcap", "--no-fig", "--json")
    ev = json.loads(out)["source"]["runtime_events"]
    assert [(e["k"], e["event"]) for e in ev] == [
        (30, "links"), (30, "misses"), (31, "misses"), (32, "misses"), (32, "failsafe"),
        (40, "died"), (40, "responding"), (50, "rejoined")]


def test_report_of_a_log_missing_its_start_is_not_complete(tmp_path, capsys):
    """A recorder that joined late: steps 0-19 (the fault included) are not in the log. The
    report does not say 60/60 steps, complete: it names the steps it lacks."""
    src = tmp_path / "src.mcap"
    synth_log(src, tf_s=2.0, with_delta=True)
    log = read_log(src)
    p = tmp_path / "late.mcap"
    rec = McapRecorder(p, log.metadata, add_versions=False)
    for topic, l, pub, payload in log.messages:
        m = msgpack.unpackb(payload)
        if topic == wire.status_key("syn") and m["k"] >= 10:     # 2 misses at step 10
            m["misses"] = 2
            payload = msgpack.packb(m, use_bin_type=True)
        if m["k"] >= 20:
            rec.write(topic, payload, l, pub)
    rec.close()
    assert read_log(p).complete                          # the file itself is whole
    rc, out, err = _cli(capsys, "report", p, "--no-fig")
    assert rc == 0, err
    assert "40/60 steps; INCOMPLETE: the log lacks steps 0-19" in out and "60/60" not in out
    # the misses it never saw are not put at its first step (its first status: 22, as the
    # stream resynchronises after three consecutive statuses, dess.runtime.intake)
    assert "; before step 22 (the log's first status): 2 deadline misses; wrote" in out
    assert "deadline misses in steps" not in out
    assert f"dess report: warning: {p} lacks steps 0-19 of run syn (20 of 60)" in err
    rc, out, err = _cli(capsys, "report", p, "--no-fig", "--json")
    r = json.loads(out)
    assert r["complete"] is False and r["file_complete"] is True
    assert r["source"]["steps_missing"] == [[0, 19]] and r["source"]["steps_recorded"] == 40
    rc, out, _ = _cli(capsys, "report", src, "--no-fig", "--json")
    r = json.loads(out)
    assert r["complete"] is True and r["source"]["steps_missing"] == []


def test_report_says_the_runs_link_impairments(tmp_path, capsys):
    """A 3-s cut of agent 4's setpoint link and of 5->4 (a links file, applied by every process
    from the file: no message in the log): the report names them, from the scenario's links
    file; a file no longer there is said too."""
    links = tmp_path / "links.toml"
    links.write_text('[[link]]\nfrom = 4\nto = "plant"\ndown = [[1.0, 4.0]]\n'
                     '[[change]]\nat_s = 1.0\nlink = "5->4"\ndrop = 1.0\n')
    src = tmp_path / "src.mcap"
    synth_log(src, tf_s=1.0)
    log = read_log(src)
    sc = json.loads(log.metadata["dess.scenario"]["json"])
    p = tmp_path / "cut.mcap"
    rec = McapRecorder(p, {**log.metadata, "dess.scenario": {**sc, "links_file": str(links)}},
                       add_versions=False)
    for topic, l, pub, payload in log.messages:
        rec.write(topic, payload, l, pub)
    rec.close()
    rc, out, err = _cli(capsys, "report", p, "--no-fig")
    assert rc == 0, err
    assert ("; impaired links: 4->plant: down 1.00-4.00 s; at t=1.00 s 5->4: drop=1.0; wrote"
            in out)
    links.unlink()
    rc, out, err = _cli(capsys, "report", p, "--no-fig", "--json")
    li = json.loads(out)["source"]["link_impairments"]
    assert rc == 0 and "cannot be read now" in li["unknown"] and str(links) in li["unknown"]
    rc, out, err = _cli(capsys, "report", src, "--no-fig")
    assert rc == 0 and "impaired links" not in out and "neighbour values" not in out


def test_report_file_is_named_after_the_run_not_its_segment(tmp_path, capsys):
    """A run whose log is one segment ``run-000.mcap``: ``dess report DIR`` and ``dess report
    DIR/run.mcap`` write ``run.report.json`` in DIR, as for a log of several segments."""
    from dess.log.writer import SEGMENT_RECORD
    src = tmp_path / "src.mcap"
    synth_log(src, tf_s=0.7)
    log = read_log(src)
    d = tmp_path / "r1"
    d.mkdir()
    rec = McapRecorder(d / "run-000.mcap", {**log.metadata, SEGMENT_RECORD: {
        "index": "0", "base": "run.mcap"}}, add_versions=False)
    for topic, l, pub, payload in log.messages:
        rec.write(topic, payload, l, pub)
    rec.close()
    for arg in (d, d / "run.mcap"):
        rc, out, err = _cli(capsys, "report", arg, "--no-fig")
        assert rc == 0 and out.endswith(f"wrote {d / 'run.report.json'}\n"), out + err
    assert sorted(x.name for x in d.iterdir()) == ["run-000.mcap", "run.report.json"]


def test_verify_a_forged_setpoint_on_a_step_the_agent_skipped(tmp_path, capsys):
    """Agent 4 skipped step 25 (real time: it went on to a newer measurement); another session
    with its identity sent a late setpoint of step 25. Its controller did not step there, and the
    replay does not either: no false mismatch on the steps after."""
    def late(k, where, sent, put):
        if k == 30 and where == "after":
            put(wire.setpoint_key("syn", 4), _forged(sent[(4, 24)], k=25, P_s=0.0321))
    p = tmp_path / "skip.mcap"
    synth_log(p, tf_s=2.0, skip={4: {25}}, inject=late)
    rc, out, err = _cli(capsys, "replay", p, "--verify", "--json")
    r = json.loads(out)
    assert rc == 0 and r["ok"] and r["checked"] == 599, err
    assert r["per_agent"]["4"]["not_stepped"] == 1 and r["ignored"]["late"]["setpoints"] == 1


def _without_setpoint(log, dst, i: int, k: int):
    """``log`` written again to ``dst`` without agent i's setpoint of step k (one the hub's rate
    limit dropped before the recorder); returns ``dst``."""
    rec = McapRecorder(dst, log.metadata, add_versions=False, chunk_size=8192)
    key = wire.setpoint_key("syn", i)
    for topic, log_ns, pub_ns, payload in log.messages:
        if not (topic == key and wire.decode("setpoint", payload)["k"] == k):
            rec.write(topic, payload, log_ns, pub_ns)
    rec.close()
    return dst


def test_verify_a_setpoint_that_never_reached_the_log(tmp_path, capsys):
    """Agent 4 computed step 25 but its setpoint is not in the log (the hub's rate limit drops
    the second of two setpoints of one agent arriving back to back, after a stall): skipping
    step 25 does not reproduce step 26, replaying it does, so verify passes and says so (before:
    FAILED from step 26 on). A real-time skip of step 25 is still replayed as a skip."""
    src = tmp_path / "full.mcap"
    synth_log(src, tf_s=2.0)
    dst = _without_setpoint(read_log(src), tmp_path / "lost.mcap", 4, 25)
    rc, out, err = _cli(capsys, "replay", dst, "--verify", "--json")
    r = json.loads(out)
    assert rc == 0 and r["ok"] and r["mismatches"] == 0 and r["checked"] == 599, err
    assert r["computed_unlogged"] == 1 and r["per_agent"]["4"]["computed_unlogged"] == 1
    assert r["per_agent"]["4"]["not_stepped"] == 0
    rc, out, err = _cli(capsys, "replay", dst, "--verify")
    assert rc == 0 and "1 step computed by the agents whose setpoints are not in the log " \
                       "(agent 4: 1;" in err, err
    p = tmp_path / "skip.mcap"
    synth_log(p, tf_s=2.0, skip={4: {25}})
    rc, out, err = _cli(capsys, "replay", p, "--verify", "--json")
    r = json.loads(out)
    assert rc == 0 and r["ok"] and r["checked"] == 599 and r["computed_unlogged"] == 0, err


def test_verify_a_lost_setpoint_hidden_by_saturation(tmp_path, capsys):
    """Agent 10's setpoint of step 17 never reached the log, the step before its storage
    saturates: skipping step 17 and computing it give the same clipped setpoint at step 18
    (and 19), and only step 20's tells the two controller states apart. Verify keeps both
    while the clipped setpoints cannot tell (before: it kept the skip and failed from step 20
    on, 15 of 899 setpoints differing; seen in a full test run, real time under load, on
    test_dead_agent_hidden_by_a_forged_token's log)."""
    src = tmp_path / "full.mcap"
    synth_log(src, tf_s=3.0)
    log = read_log(src)
    key = wire.setpoint_key("syn", 10)
    sp = {wire.decode("setpoint", p)["k"]: wire.decode("setpoint", p)
          for t, _l, _p, p in log.messages if t == key}
    assert not sp[17]["saturated"] and all(sp[k]["saturated"] for k in (18, 19, 20))
    dst = _without_setpoint(log, tmp_path / "lost.mcap", 10, 17)
    rc, out, err = _cli(capsys, "replay", dst, "--verify", "--json")
    r = json.loads(out)
    assert rc == 0 and r["ok"] and r["mismatches"] == 0 and r["checked"] == 899, err
    assert r["per_agent"]["10"]["computed_unlogged"] == 1 and r["computed_unlogged"] == 1
    # a real-time skip of step 17 (no setpoint, the controller not stepped) still verifies
    p = tmp_path / "skip.mcap"
    synth_log(p, tf_s=3.0, skip={10: {17}})
    rc, out, err = _cli(capsys, "replay", p, "--verify", "--json")
    r = json.loads(out)
    assert rc == 0 and r["ok"] and r["checked"] == 899 and r["computed_unlogged"] == 0, err


# two logs of test_dead_agent_hidden_by_a_forged_token (tests/studies/test_run_access.py) from full
# test runs beside other sessions' work: real time, ten agents, the hub's rate limit dropping
# setpoints (29 and 6 in the run), some of them just before or while an agent was saturated
RT_LOGS = {"verify_rt_lost_setpoint_1.mcap": {"10": 1},
           "verify_rt_lost_setpoint_2.mcap": {"1": 1, "4": 1, "8": 1, "9": 1}}


@pytest.mark.parametrize("name", sorted(RT_LOGS))
def test_verify_real_time_logs_with_lost_setpoints(name, capsys):
    """Both verify OK, each computed-unlogged step found (before: FAILED, 12 of 758 and 7 of
    824 setpoints "not reproduced"; in the second, agent 1 had computed its lost step 42 with
    its three neighbours' values of step 41, the last of the 1 + 8 states a clipped step 43
    left, so verify had to keep more than 8)."""
    from dess.log.verify import verify
    r = verify(read_log(REPO / "tests" / "data" / name))
    assert r["ok"] and r["mismatches"] == 0 and r["unchecked"] == 0, r["first_mismatch_line"]
    assert {a: v["computed_unlogged"] for a, v in r["per_agent"].items()
            if v.get("computed_unlogged")} == RT_LOGS[name]


def test_verify_says_unchecked_when_it_follows_too_few_states(monkeypatch):
    """With fewer states followed than the clipped steps leave (MAX_STATES 2 on the second log),
    the agent's state is unknown from the step none of the kept ones reproduces: unchecked from
    there, with the reason - not a mismatch of a correct run."""
    from dess.log import verify_states
    from dess.log.verify import verify
    monkeypatch.setattr(verify_states, "MAX_STATES", 2)
    r = verify(read_log(REPO / "tests" / "data" / "verify_rt_lost_setpoint_2.mcap"))
    assert r["ok"] and r["mismatches"] == 0 and r["unchecked"] > 0, r["first_mismatch_line"]
    assert any("agent 1 from step 44: more controller states fit its log than verify follows"
               in x for x in r["unchecked_reasons"]), r["unchecked_reasons"]
