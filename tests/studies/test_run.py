"""End to end over loopback with real OS processes: ``dess run`` (hub, plant, ten agents,
recorder), lockstep equality with the in-process loop, the MCAP log, agent death / failsafe /
rejoin, bad messages on the wire, teardown, and bad-input exit codes."""
from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time

import msgpack
import numpy as np
import pytest

from dess.runtime import wire
from dess.log.reader import decoded, read_log
from dess.config.scenario import Scenario
from dess.studies.simulate import simulate
from dess.runtime.transport import free_port
from helpers import DessProcess, REPO, run_dess as dess, subprocess_env

TF = "3"                     # s of simulated time: 90 control steps, keeps the suite quick


class Launch(DessProcess):
    """``dess run`` in the background; stderr collected line by line."""

    def __init__(self, cwd, *args):
        super().__init__(cwd, "run", *args)

    def pids(self):
        m = self.wait_for(r"hub (\S+); plant pid (\d+), recorder pid (\d+), agents (.*)$")
        agents = {int(a): int(b) for a, b in (x.split(":") for x in m[4].split())}
        return m[1], int(m[2]), int(m[3]), agents


def _alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:                                   # a zombie of ours is not alive
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] != "Z"
    except OSError:
        return False


def _rows_at_samples(t, t_k):
    """Row index of each sample instant in the trajectory."""
    idx = np.searchsorted(t, t_k - 1e-12)
    assert np.allclose(t[idx], t_k, atol=1e-12)
    return idx


@pytest.fixture(scope="module")
def lockstep_run(tmp_path_factory):
    """One lockstep run shared by the equality and MCAP tests."""
    cwd = tmp_path_factory.mktemp("run")
    r = dess("run", "--tf", TF, "--json", "--run", "ls1", "--no-fig", cwd=cwd, timeout=90)
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    return cwd, summary, r


def test_lockstep_equals_in_process(lockstep_run):
    cwd, s, r = lockstep_run
    for key in ("stable", "stabilization_time_s", "mcap", "steps", "messages",
                "deadline_misses", "agents", "clipped"):
        assert key in s, key
    assert s["steps"] == 90 and s["complete"] and s["deadline_misses"] == 0
    assert s["rejected_messages"] == 0
    assert s["scheduling"]["policy"] == "batch"          # lockstep's children (issue 27)
    assert sorted(map(int, s["agents"])) == list(range(1, 11))
    assert len(set(s["agents"].values())) == 10
    out = cwd / "logs" / "ls1"
    names = {p.name for p in out.iterdir()}
    assert {"run.mcap", "summary.json", "trajectory.npz", "scenario.json"} <= names
    assert not [n for n in names if n.startswith("run-")]  # a clean run: ONE log file, no segment
    assert [cwd / f for f in s["mcap"]] == [out / "run.mcap"]
    from mcap.reader import make_reader                  # a standard MCAP file, indexed
    with open(out / "run.mcap", "rb") as f:
        r = make_reader(f)
        assert r.get_summary().statistics.message_count == s["messages"]
    assert json.loads((out / "summary.json").read_text())["mcap"] == s["mcap"]
    sc = Scenario.from_dict(json.loads((out / "scenario.json").read_text()))
    assert sc.tf_s == 3.0
    ref = simulate(sc)
    tr = np.load(out / "trajectory.npz")
    assert tr["delta"].shape == ref.delta.shape
    assert np.max(np.abs(tr["delta"] - ref.delta)) < 1e-9
    assert np.max(np.abs(tr["P_s"] - ref.P_s)) < 1e-12
    assert s["stable"] == ref.summary()["stable"]
    assert s["clipped"] == ref.clipped


def test_mcap_channels_counts_and_values(lockstep_run):
    cwd, s, _ = lockstep_run
    run, n = "ls1", 90
    log = read_log([cwd / f for f in s["mcap"]])
    assert log.complete, log.lost
    expected = ({wire.meas_key(run, i) for i in range(1, 11)}
                | {wire.setpoint_key(run, i) for i in range(1, 11)} | {wire.status_key(run)})
    assert set(log.topics()) == expected | {wire.config_key(run), wire.event_key(run)}   # one channel per key
    assert log.count(wire.config_key(run)) == 1                # the plant's config, once
    assert log.count(wire.event_key(run)) == 3                 # fault, clear, open: each as it happens
    for topic in expected:
        ch = log.channels[topic]
        assert ch.message_encoding == "msgpack" and ch.schema_encoding == "jsonschema"
        assert log.count(topic) == (n if topic != wire.status_key(run) else n), topic
    assert s["messages"] == len(log.messages) == 21 * n + 1 + 3   # 10 meas, 10 setpoint, status; config, events
    # decode back to the published values
    tr = np.load(cwd / "logs" / run / "trajectory.npz")
    rows = _rows_at_samples(tr["t"], tr["t_k"])
    meas = {}
    setp = {}
    used = {}
    status = []
    for topic, kind, m in decoded(log, run=run, on_error="raise"):
        if kind == "meas":
            meas[(m["i"], m["k"])] = m
        elif kind == "setpoint":
            setp[(m["i"], m["k"])] = m
            used[(m["i"], m["k"])] = m                         # the used map rides along
        elif kind == "status":
            status.append(m)
    assert len(meas) == len(setp) == len(used) == 10 * n
    for (i, k), m in meas.items():
        assert m["d_omega"] == tr["d_omega"][rows[k], i - 1]
        assert m["t"] == pytest.approx(k * 2 / 60)
    for (i, k), m in setp.items():
        assert m["P_s"] == tr["P_s"][k, i - 1]                 # applied as sent (no clip)
    from topology.graph import load_graph
    g = load_graph("paper")
    for (i, k), m in used.items():
        assert set(m["used"]) == {str(j) for j in g.neighbours(i)} | {str(i)}
        assert all(v == k for v in m["used"].values())         # lockstep: same-step values
    assert [m["k"] for m in status] == list(range(n))
    assert status[-1]["done"] and not any(m["done"] for m in status[:-1])
    assert "fault at bus 17" in status[15]["events"]          # t = 0.5 s is step 15
    meta = log.metadata
    assert any("scenario" in name for name in meta), meta.keys()


LINKS = """
seed = 5
[default]
drop = 0.1
delay_ms = 40.0
jitter_ms = 20.0
[[link]]
from = 3
to = "plant"
drop = 0.3
delay_ms = 70.0
[[link]]
from = 4
to = 4
delay_ms = 100.0
[[link]]
from = 1
to = 8
down = [[0.5, 1.5]]
"""


def test_lockstep_with_link_impairments_equals_in_process(tmp_path):
    """Drops, delays, jitter, a partition, an impaired own link and an impaired setpoint link:
    applied on the receiving side by the same code (dess.runtime.links) as the in-process bus."""
    (tmp_path / "links.toml").write_text(LINKS)
    r = dess("run", "--tf", "2", "--links", "links.toml", "--run", "imp1", "--json",
             "--no-fig", "--quiet", "--no-batch", cwd=tmp_path, timeout=90)
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert s["deadline_misses"] == 0 and s["complete"]
    assert s["scheduling"]["policy"] == "other"          # --no-batch: equal all the same
    assert s["setpoint_links"]["3->0"]["dropped"] > 0
    out = tmp_path / "logs" / "imp1"
    sc = Scenario.from_dict(json.loads((out / "scenario.json").read_text()))
    ref = simulate(sc)
    assert ref.link_stats["1->8"]["down"] > 0 and ref.link_stats["2->3"]["dropped"] > 0
    tr = np.load(out / "trajectory.npz")
    assert np.max(np.abs(tr["delta"] - ref.delta)) < 1e-9
    assert np.array_equal(tr["P_s"], ref.P_s)
    log = read_log(out / "run.mcap")
    used4 = {m["k"]: m["used"]["4"] for _, kind, m in decoded(log) if kind == "setpoint"
             and m["i"] == 4}
    assert used4[0] is None and used4[10] == 7               # own link 4 -> 4 delayed 100 ms


# a restarted agent whose imports are done before it is needed: ``python -c`` this, then a line
# on its stdin starts ``dess ARGS`` (on a loaded host the imports alone took over 3 s)
_AGENT_READY = """
import sys
import msgpack, numpy, zenoh
import agents.agent, agents.controllers, dess.commands.runtime, dess.runtime.transport
from dess.cli import main
print("ready", flush=True)
sys.stdin.readline()
sys.argv = ["dess", *sys.argv[1:]]
sys.exit(main())
"""


def test_agent_killed_failsafe_rejoin(tmp_path):
    """Real time, 6 s: agent 3 is SIGKILLed, the plant zeroes its setpoint after 2 missed
    periods; a restarted agent 3 rejoins; the run finishes and the log is finalised. The new
    agent 3's process is started (imports done) before the run: under load its start-up alone
    took longer than the run (it came after the hub was gone: flaky, not the plant's fault)."""
    again = subprocess.Popen([sys.executable, "-c", _AGENT_READY, "agent", "--id", "3",
                              str(tmp_path / "logs" / "kill1" / "scenario.json"), "--run",
                              "kill1", "--access",     # the run's identity of agent 3
                              str(tmp_path / "logs/kill1/access/agent-3.json5"),
                              "--realtime"], cwd=tmp_path, env=subprocess_env(),
                             stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
    try:
        L = Launch(tmp_path, "--tf", "6", "--realtime", "--failsafe", "zero",
                   "--failsafe-after", "2", "--run", "kill1", "--no-fig", "--json")
        hub, plant_pid, rec_pid, agents = L.pids()
        assert again.stdout.readline() == "ready\n"
        L.wait_for(r"step \d+/180")
        time.sleep(0.4)
        os.kill(agents[3], signal.SIGKILL)
        time.sleep(0.3)
        again.stdin.write("go\n")               # dess agent --id 3 ... starts now
        again.stdin.flush()
        rc = L.finish()
        out, err = again.communicate(timeout=20)
    finally:
        if again.poll() is None:
            again.kill()
    assert rc == 0, "\n".join(L.lines)
    assert again.returncode == 0, err
    s = json.loads(L.stdout)
    assert s["complete"] and s["steps"] == 180
    ev = [(e["event"], e["i"], e["k"]) for e in s["presence_events"]]
    why = json.dumps(ev)            # (the whole list: pytest shortens a repr)
    died = [k for what, i, k in ev if what == "died" and i == 3]
    assert died, why               # (a loaded host can put agent 3 in failsafe before it dies)
    # its failsafe from its death on (the plant may see both at one step), its return after it (a
    # loaded host can put the rejoined agent in failsafe again later: "responding" then)
    fs = [k for what, i, k in ev if what == "failsafe-zero" and i == 3 and k >= died[0]]
    back = [k for what, i, k in ev if what == "rejoined" and i == 3 and k > died[0]]
    assert fs and back and fs[0] <= back[0] < 179, why
    assert s["misses_by_agent"]["3"] >= 2 and s["deadline_misses"] >= 2
    tr = np.load(tmp_path / "logs" / "kill1" / "trajectory.npz")
    P3 = tr["P_s"][:, 2]
    assert np.all(P3[fs[0]:back[0]] == 0.0)                    # failsafe zero while away
    assert np.any(P3[back[0] + 2:] != 0.0)                     # the rejoined agent acts
    log = read_log(tmp_path / "logs" / "kill1" / "run.mcap")
    assert log.complete, log.lost
    st = [m for _, kind, m in decoded(log) if kind == "status"]
    assert st[-1]["done"] and any(3 in m["dead"] for m in st)
    assert any(3 in m["failsafe"] for m in st)
    assert s["realtime"]["period_ms"] == pytest.approx(1000 / 30, abs=1e-3)
    for pid in [plant_pid, rec_pid, *agents.values()]:
        assert not _alive(pid)


def test_bad_messages_counted_nothing_crashes(tmp_path):
    from dess.runtime.transport import open_session
    port = free_port()
    L = Launch(tmp_path, "--tf", TF, "--run", "bad1", "--port", port, "--json", "--no-fig",
               "--insecure")      # garbage from anyone: what the decoder alone must stand
    hub, plant_pid, rec_pid, agents = L.pids()
    s = open_session("client", [hub], [])
    bad = [b"", b"\xc1garbage", msgpack.packb([1, 2, 3]), msgpack.packb({"v": 99}),
           wire.encode("meas", {"run": "other", "k": 0, "t": 0.0, "i": 3, "d_omega": 0.0,
                                "P_e": 1.0, "P_m": 1.0}),
           msgpack.packb({"v": 1, "run": "bad1", "k": 0, "t": 0.0, "i": 3,
                          "d_omega": float("nan"), "P_e": 1.0, "P_m": 1.0}),
           msgpack.packb({"v": 1, "run": "bad1", "k": 0, "t": 0.0, "i": 5,
                          "P_s": 1e300, "saturated": False})]
    sent = 0
    try:
        pm = s.declare_publisher(wire.meas_key("bad1", 3))
        ps = s.declare_publisher(wire.setpoint_key("bad1", 5))
        while L.proc.poll() is None:
            for b in bad:
                pm.put(b)
                ps.put(b)
                sent += 2
            time.sleep(0.005)
    finally:
        s.close()
    rc = L.finish()
    assert rc == 0, "\n".join(L.lines)
    summary = json.loads(L.stdout)
    assert sent > 0
    assert summary["rejected_messages"] > 0                    # plant: bad setpoints
    assert summary["agent_rejected_messages"].get("3", 0) > 0  # agent 3: bad meas
    assert summary["deadline_misses"] == 0 and summary["complete"]
    assert all(c == 0 for c in summary["agent_exit_codes"].values())
    assert summary["recorder_exit_code"] == 0
    sc = Scenario.from_dict(json.loads((tmp_path / "logs/bad1/scenario.json").read_text()))
    tr = np.load(tmp_path / "logs/bad1/trajectory.npz")
    assert np.max(np.abs(tr["delta"] - simulate(sc).delta)) < 1e-9
    log = read_log(tmp_path / "logs/bad1/run.mcap")
    assert log.complete
    good = sum(1 for _ in decoded(log, run="bad1"))
    assert len(log.messages) > good                            # garbage recorded as is


def test_ctrl_c_tears_down_everything(tmp_path):
    L = Launch(tmp_path, "--tf", "10", "--realtime", "--run", "int1", "--no-fig")
    hub, plant_pid, rec_pid, agents = L.pids()
    L.wait_for(r"step \d+/300")
    time.sleep(0.3)
    L.proc.send_signal(signal.SIGINT)
    rc = L.finish(timeout=30)
    assert rc == 130, "\n".join(L.lines)
    assert any("interrupted" in l for l in L.lines)
    for pid in [plant_pid, rec_pid, *agents.values()]:
        assert not _alive(pid), pid
    log = read_log(tmp_path / "logs/int1/run.mcap")
    assert log.complete, log.lost                               # finalised, not half written
    assert log.count() > 0
    s = json.loads((tmp_path / "logs/int1/summary.json").read_text())
    assert s["aborted"] and not s["complete"]


def test_plant_crash_tears_down_and_finalises_log(tmp_path):
    L = Launch(tmp_path, "--tf", "10", "--realtime", "--run", "crash1", "--no-fig")
    hub, plant_pid, rec_pid, agents = L.pids()
    L.wait_for(r"step \d+/300")
    time.sleep(0.3)
    os.kill(plant_pid, signal.SIGKILL)
    rc = L.finish(timeout=30)
    assert rc == 1, "\n".join(L.lines)
    assert any("plant killed by SIGKILL" in l for l in L.lines), L.lines
    s = json.loads((tmp_path / "logs/crash1/summary.json").read_text())   # written anyway
    assert s["error"].startswith("plant killed by SIGKILL") and not s["complete"]
    for pid in [rec_pid, *agents.values()]:
        assert not _alive(pid), pid
    log = read_log(tmp_path / "logs/crash1/run.mcap")
    assert log.complete, log.lost
    assert log.count(wire.meas_key("crash1", 1)) > 0


# ------------------------------------------------------------------------------ bad input
def _one_line_error(r, code=2, contains=None):
    assert r.returncode == code, (r.returncode, r.stdout, r.stderr)
    lines = [l for l in r.stderr.splitlines() if l.strip()]
    assert len(lines) == 1 and lines[0].startswith("dess: error:"), r.stderr
    if contains:
        assert contains in lines[0], lines[0]


@pytest.mark.parametrize("agent_id", ["0", "11", "x", "3.5", "-1"])
def test_unknown_agent_id(tmp_path, agent_id):
    r = dess("agent", "--id", agent_id, "--run", "x", "--connect", "tcp/127.0.0.1:9",
             cwd=tmp_path)
    _one_line_error(r, contains="agent")


def test_agent_not_in_topology(tmp_path):
    from agents.agent import Agent, AgentOptions
    from dess.config.errors import UsageError
    from topology.graph import Graph
    g = Graph(name="small", links=frozenset({(1, 2), (2, 1)}), ids=(1, 2))
    with pytest.raises(UsageError, match="not in topology"):
        Agent(3, Scenario(), AgentOptions(run="x"), session=None, graph=g)


def test_port_in_use(tmp_path):
    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    sock.listen(1)
    port = sock.getsockname()[1]
    try:
        _one_line_error(dess("run", "--port", port, "--tf", "1", cwd=tmp_path),
                        contains="in use")
        _one_line_error(dess("router", "--listen", f"tcp/127.0.0.1:{port}", "--insecure",
                             cwd=tmp_path), contains="in use")
    finally:
        sock.close()
    assert not (tmp_path / "logs").exists() or not any((tmp_path / "logs").iterdir())


def test_plant_hub_start_failures(tmp_path, monkeypatch):
    """The plant is the run's hub: a plant that stops with its own usage error is reported as
    that one line; one that crashes otherwise names its exit code; a port taken between the
    free-port pick and the plant's bind is retried on another port."""
    from dess.config.errors import UsageError
    from dess.runtime.supervisor import Supervisor
    from dess.apps.run import PlantStartError, _start_plant_hub
    sup = Supervisor(tmp_path)
    with pytest.raises(UsageError, match="cannot read scenario|No such file|not found"):
        _start_plant_hub(sup, ["plant", str(tmp_path / "missing.toml"), "--run", "h1"], None)
    sup.kill_all()

    class Crashed:                        # a plant that died before it listened (exit 3)
        pid, rc = 1, 3

        def poll(self):
            return 3

        def wait(self, timeout):
            return 3

        def last_line(self):
            return "Segmentation fault"

        def close(self):
            pass

    class CrashSup:
        children: dict = {}
        out = tmp_path

        def start(self, name, args):
            self.children[name] = Crashed()
            return self.children[name]

    with pytest.raises(PlantStartError, match=r"exit code 3\): Segmentation fault"):
        _start_plant_hub(CrashSup(), ["plant"], None)
    taken = socket.socket()
    taken.bind(("127.0.0.1", 0))
    taken.listen(1)
    ports = iter([taken.getsockname()[1], free_port()])
    monkeypatch.setattr("dess.runtime.transport.free_port", lambda host="127.0.0.1": next(ports))
    sup = Supervisor(tmp_path)
    try:
        sc = tmp_path / "s.toml"
        sc.write_text("[event]\ntf_s = 1.0\n")
        plant, ep = _start_plant_hub(sup, ["plant", str(sc), "--run", "h2", "--wait-agents",
                                           "1", "--no-fig"], None)
        assert plant_port(ep) != taken.getsockname()[1]         # the second port
        assert plant.poll() is None
    finally:
        taken.close()
        sup.kill_all()


def plant_port(ep: str) -> int:
    return int(ep.rsplit(":", 1)[1])


def test_unwritable_ready_file(tmp_path):
    """plant, router and recorder check --ready-file before they start anything."""
    (tmp_path / "afile").write_text("x")
    bad = tmp_path / "afile" / "ready.json"
    ep = f"tcp/127.0.0.1:{free_port()}"
    for args in (["plant", "--run", "rf1", "--listen", ep, "--wait-agents", "1"],
                 ["router", "--listen", ep, "--duration", "1"],
                 ["record", "--run", "rf1", "--connect", ep, "--out", tmp_path / "r.mcap"]):
        _one_line_error(dess(*args, "--ready-file", bad, cwd=tmp_path),
                        contains="cannot write ready file")
        _one_line_error(dess(*args, "--ready-file", tmp_path, cwd=tmp_path),
                        contains="it is a folder")
    assert not (tmp_path / "r.mcap").exists() and not (tmp_path / "logs").exists()


def test_unreachable_connect_fails_fast(tmp_path):
    port = free_port()
    t = time.monotonic()
    r = dess("agent", "--id", "1", "--run", "x", "--connect", f"tcp/127.0.0.1:{port}",
             "--connect-timeout", "1", cwd=tmp_path)
    _one_line_error(r, contains="cannot reach")
    assert time.monotonic() - t < 10
    r = dess("plant", "--run", "x", "--connect", f"tcp/127.0.0.1:{port}",
             "--connect-timeout", "0.5", cwd=tmp_path)
    _one_line_error(r, contains="cannot reach")


@pytest.mark.parametrize("ep", ["foo", "tcp/127.0.0.1", "tcp/127.0.0.1:99999", "http://x:1"])
def test_malformed_endpoint(tmp_path, ep):
    _one_line_error(dess("agent", "--id", "1", "--run", "x", "--connect", ep, cwd=tmp_path),
                    contains="endpoint")


def test_missing_topology_file(tmp_path):
    sc = tmp_path / "s.toml"
    sc.write_text('topology = "no/such/graph.toml"\ntf_s = 1.0\n')
    for args in (["run", sc], ["run", "--topology", "nope.toml"],
                 ["agent", "--id", "1", sc, "--run", "x", "--connect", "tcp/127.0.0.1:9"],
                 ["plant", sc, "--run", "x", "--connect", "tcp/127.0.0.1:9"]):
        _one_line_error(dess(*args, cwd=tmp_path), contains="topology")


def test_bad_run_id_and_options(tmp_path):
    _one_line_error(dess("run", "--run", "a/b", cwd=tmp_path), contains="run id")
    _one_line_error(dess("run", "--failsafe", "maybe", cwd=tmp_path))
    _one_line_error(dess("run", "--failsafe-after", "0", cwd=tmp_path))
    _one_line_error(dess("run", "--speed", "-1", cwd=tmp_path))
    _one_line_error(dess("plant", "--run", "x", cwd=tmp_path), contains="--connect")


def test_plant_names_missing_agents(tmp_path):
    port = free_port()
    r = dess("plant", "--run", "lonely", "--listen", f"tcp/127.0.0.1:{port}", "--insecure",
             "--wait-agents", "0.5", "--tf", "1", cwd=tmp_path)
    _one_line_error(r, code=1, contains="agent 1, agent 2")
    assert "agent 10" in r.stderr


def test_lockstep_detailed_model_equals_in_process(tmp_path):
    """The detailed plant (GENROU, static exciters, MB-PSS) behind the runtime, coop agents: the same
    trajectory and setpoints as ``simulate``, bit for bit."""
    r = dess("run", "--model", "detailed", "--pss", "pss4b", "--tf", "2", "--run", "det1", "--json",
             "--no-fig", "--quiet", cwd=tmp_path, timeout=90)
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert s["complete"] and s["deadline_misses"] == 0
    out = tmp_path / "logs" / "det1"
    sc = Scenario.from_dict(json.loads((out / "scenario.json").read_text()))
    assert (sc.model, sc.pss, sc.controller) == ("detailed", "pss4b", "coop")
    ref = simulate(sc)
    tr = np.load(out / "trajectory.npz")
    assert np.array_equal(tr["delta"], ref.delta) and np.array_equal(tr["P_s"], ref.P_s)
