"""The live view (issue: watch a run as it happens): a real Foxglove WebSocket client
(tests/foxglove_client.py, subprotocol foxglove.sdk.v1 as foxglove-sdk serves it) connects to a
real ``dess run --live`` and to ``dess view LOG``, subscribes, and receives decoded messages whose
values equal the log's; a second viewer and one that never reads do not hold the run up; a
non-loopback bind without the flag is refused; the observer identity is read only; ``dess export
--foxglove`` writes JSON channels at simulated time with the derived channels and the events."""
from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

import pytest

from dess import cli
from dess.runtime import wire
from helpers import REPO, popen_dess as _popen, run_dess as _dess

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from foxglove_client import FoxgloveClient  # noqa: E402


def _ready(path: Path, proc, timeout=120.0) -> dict:
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        if path.exists():
            try:
                return json.loads(path.read_text())
            except ValueError:
                pass
        if proc.poll() is not None:
            raise AssertionError(f"exited {proc.returncode}: {proc.stderr.read()[-2000:]}")
        time.sleep(0.05)
    raise AssertionError(f"{path} not written within {timeout} s")


def _log_values(log_dir: Path) -> dict:
    """(topic, k) -> the decoded message, JSON-shaped, of every meas / setpoint / status."""
    from dess.log.export import message_json
    from dess.log.index import open_log
    log = open_log(log_dir / "run.mcap")
    out = {}
    for topic, _l, _p, payload in log.messages:
        try:
            kind = wire.kind_of(topic)
        except wire.WireError:
            continue
        if kind in ("meas", "setpoint", "status"):
            m = message_json(payload, topic)
            out[(topic, m["k"])] = m
    return out


def _same(got: dict, want: dict) -> bool:
    for k, v in want.items():
        g = got.get(k)
        if isinstance(v, float):
            if not (isinstance(g, (int, float)) and math.isclose(g, v, rel_tol=0, abs_tol=0)):
                return False
        elif g != v:
            return False
    return True


@pytest.fixture(scope="module")
def live_run(tmp_path_factory):
    """One lockstep ``dess run --live 0`` of 1.5 s with three viewers: one that reads
    everything, a second one, and one that connects and never reads."""
    d = tmp_path_factory.mktemp("live")
    p = _popen("run", "--tf", "1.5", "--run", "lv", "--logs", d / "logs", "--live", "0",
               "--no-fig", "--json", cwd=d)
    info = _ready(d / "logs" / "lv" / "view.ready.json", p)
    a = FoxgloveClient(info["url"])
    b = FoxgloveClient(info["url"], want=lambda t: t.startswith("/dess/"))
    never = FoxgloveClient(info["url"], read=False)
    out, err = p.communicate(timeout=240)
    assert p.returncode == 0, err[-2000:]
    a.wait_for(lambda c: c.closed.is_set(), 20)
    b.wait_for(lambda c: c.closed.is_set(), 20)
    never.close()
    yield d / "logs" / "lv", json.loads(out), a, b, err


def test_live_viewer_receives_the_logs_values(live_run):
    log_dir, summary, a, b, err = live_run
    assert a.subprotocol == "foxglove.sdk.v1"
    assert "live view ws://127.0.0.1:" in err
    assert summary["steps"] == 45 and summary["deadline_misses"] == 0 and summary["complete"]
    want = _log_values(log_dir)
    got = {(t, v["k"]): v for t, _ns, v in a.messages if isinstance(v, dict) and "k" in v
           and not t.startswith("/")}
    meas = [k for k in want if k[0].endswith("/meas")]
    # the viewer connected before step 0: it has (nearly) every measurement
    assert sum(k in got for k in meas) >= len(meas) - 10, (len(got), len(meas))
    checked = 0
    for key, v in want.items():
        if key in got:
            assert _same(got[key], v), (key, got[key], v)
            checked += 1
    assert checked >= len(want) - 30
    # stamped with simulated time
    for topic, ns, v in a.messages[:200]:
        if not topic.startswith("/") and isinstance(v, dict) and "t" in v:
            assert ns == round(v["t"] * 1e9)
    # derived channels: the angle spread of the status' own angles, every step from the first
    # one this viewer got (it subscribes to them when they are advertised, at the first status:
    # under load that can be well into a 0.3-s lockstep run, which does not wait for viewers)
    ang = b.topic("/dess/angles")
    st = {v["k"]: v for (t, _k), v in want.items() if t.endswith("/plant/status")}
    last = max(st)
    t_first = min(v["t"] for _ns, v in ang)
    assert len(ang) >= sum(1 for v in st.values() if v["t"] + 1 / 30 >= t_first - 1e-9) - 1
    d = [math.degrees(x) for x in st[last]["delta"]]
    spreads = {round(v["t"], 9): v["spread_deg"] for _ns, v in ang}
    assert math.isclose(spreads[round(st[last]["t"] + 1 / 30, 9)], max(d) - min(d), abs_tol=1e-9)
    freq = b.topic("/dess/frequency")
    t_f = min(v["t"] for _ns, v in freq)
    assert len(freq) >= sum(1 for v in st.values() if v["t"] + 1 / 30 >= t_f - 1e-9) - 1
    assert {f"/dess/storage/{i}" for i in range(1, 11)} <= {t for t, _n, _v in b.messages}
    ev = [v for _ns, v in b.topic("/dess/events")]
    assert any(b"fault at bus 17" in x for x in ev)


def test_view_of_a_log_serves_it_at_simulated_time(live_run, tmp_path):
    log_dir = live_run[0]
    p = _popen("view", log_dir, "--port", "0", "--rate", "0", "--wait-viewer", "60",
               "--no-linger", "--ready-file", tmp_path / "r.json", cwd=tmp_path)
    info = _ready(tmp_path / "r.json", p)
    c = FoxgloveClient(info["url"])
    out, err = p.communicate(timeout=60)
    assert p.returncode == 0, err
    c.wait_for(lambda c: c.closed.is_set(), 10)
    want = _log_values(log_dir)
    got = {(t, v["k"]): v for t, _ns, v in c.messages if isinstance(v, dict) and "k" in v
           and not t.startswith("/")}
    assert set(want) <= set(got)                    # every message: the viewer subscribed first
    assert all(_same(got[k], v) for k, v in want.items())
    assert json.loads(out)["rejected"] == 0


def test_live_bind_elsewhere_refused(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for argv in (["run", "--live", "8765", "--live-host", "0.0.0.0"],
                 ["view", "x.mcap", "--host", "0.0.0.0"],
                 ["run", "--live-host", "127.0.0.1", "--live-allow-remote"]):
        try:
            rc = cli.main(argv)
        except SystemExit as e:
            rc = e.code
        assert rc == 2
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1, err
    assert "--live-allow-remote" in err or "--live" in err
    assert not (tmp_path / "logs").exists()


def test_observer_identity_reads_only(tmp_path):
    from dess.runtime import access
    from dess.runtime.transport import TransportOptions, close_session, free_port
    assert access.permissions("ob1", "observer", {}) == {
        "sub": ["dess/ob1/**"], "ask": ["dess/ob1/plant/config"]}
    ep = f"tcp/127.0.0.1:{free_port()}"
    r = _dess("access", "init", "--run", "ob1", "--agents", "10", "--out", tmp_path / "a",
              "--connect", ep, "--listen", ep, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    hub = TransportOptions(access=str(tmp_path / "a" / "hub.json5")).open()
    plant = TransportOptions(access=str(tmp_path / "a" / "plant.json5")).open()
    obs = TransportOptions(access=str(tmp_path / "a" / "observer.json5")).open()
    try:
        got, seen = [], []
        import zenoh
        s1 = plant.declare_subscriber("dess/ob1/**", lambda s: got.append(str(s.key_expr)),
                                      allowed_origin=zenoh.Locality.REMOTE)
        s2 = obs.declare_subscriber("dess/ob1/**", lambda s: seen.append(str(s.key_expr)),
                                    allowed_origin=zenoh.Locality.REMOTE)   # not its own puts
        time.sleep(0.3)
        for key in (wire.setpoint_key("ob1", 3), wire.status_key("ob1"), wire.links_key("ob1")):
            obs.put(key, b"forged by the observer")
        tok = obs.liveliness().declare_token(wire.alive_key("ob1", "recorder"))
        plant.put(wire.meas_key("ob1", 2), b"x")
        t_end = time.monotonic() + 3
        while not seen and time.monotonic() < t_end:
            time.sleep(0.02)
        time.sleep(0.3)
        assert seen == [wire.meas_key("ob1", 2)]            # it reads the run ...
        assert not got                                      # ... and writes nothing
        alive = []
        s3 = plant.liveliness().declare_subscriber("dess/ob1/alive/**", lambda s: alive.append(s))
        time.sleep(0.3)
        assert not alive                                     # no token either
        for x in (s1, s2, s3, tok):
            x.undeclare()
    finally:
        for s in (obs, plant, hub):
            close_session(s)


def test_export_foxglove_is_at_simulated_time_with_derived_channels(live_run, tmp_path):
    from mcap.reader import make_reader
    log_dir = live_run[0]
    assert cli.main(["export", str(log_dir / "run.mcap"), "--out", str(tmp_path), "--foxglove"]) == 0
    path = tmp_path / "run.foxglove.mcap"
    assert path.exists() and not (tmp_path / "run.json.mcap").exists()
    with open(path, "rb") as f:
        r = make_reader(f)
        summ = r.get_summary()
        chans = {c.topic: (c.message_encoding, summ.schemas[c.schema_id]) for c in summ.channels.values()}
        assert chans["dess/lv/gen/4/meas"][0] == "json"
        assert chans["dess/lv/gen/4/meas"][1].encoding == "jsonschema"
        assert chans["/dess/events"][1].name == "foxglove.Log"
        assert {"/dess/angles", "/dess/frequency", "/dess/storage/10"} <= set(chans)
        n = 0
        for _s, ch, m in r.iter_messages(topics=["dess/lv/gen/4/meas"]):
            v = json.loads(m.data)
            assert m.log_time == round(v["t"] * 1e9)
            n += 1
        assert n == 45
        meta = {m.name: m.metadata for m in r.iter_metadata()}
        assert "dess.scenario" in meta and meta["dess.export"]["log_time"] == "simulated time"


def test_shipped_layout_is_the_generated_one():
    from dess.log.foxglove import layout
    assert (REPO / "docs" / "foxglove_layout.json").read_text() == layout(10)
