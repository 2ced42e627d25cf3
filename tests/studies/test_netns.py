"""Network level: the plant and ten agents in separate Linux network namespaces, real Zenoh over
TCP across veth links, links cut with ``ip link set down`` and made lossy with iptables
``-m statistic --mode random`` (``tc netem`` is not available in this kernel, so delays stay
in the application layer, see ``agents/links.py``).

Topology (``netns_util.NetLab``): a hub namespace holding a bridge (192.0.2.1/24) with the
Zenoh router (``dess router``), the plant and the recorder; one namespace per agent
(192.0.2.10+i) joined to the bridge by its own veth pair. One namespace per agent, not a few
shared ones, because an agent is a machine with its own link: cutting or dropping on agent 3's
link must affect agent 3 only, and iptables counters per link say what was really dropped.
Agents are Zenoh clients of the hub, so neighbour measurements also cross the lossy links.

Needs root (``ip netns add``), iproute2 and iptables (nft or legacy backend, probed); skips
with the reason otherwise. Every namespace is removed at teardown, also on failure; nothing is
created in the host's namespace. Whole file: 55-65 s on 2 cores (four runs of 11 processes).
"""
from __future__ import annotations

import json
import secrets
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from dess.log.reader import decoded, read_log
from dess.config.scenario import Scenario
from dess.studies.simulate import simulate

sys.path.insert(0, str(Path(__file__).resolve().parent))
import netns_util as nu  # noqa: E402
from helpers import REPO, subprocess_env

HUB = f"tcp/{nu.HUB_IP}:7447"
IDS = list(range(1, 11))
pytestmark = pytest.mark.xdist_group("netns")     # one lab at a time, on one worker


# ------------------------------------------------------------------------------ fixtures
@pytest.fixture(scope="module")
def iptables():
    reason, exe = nu.skip_reason()
    if reason:
        pytest.skip(reason)
    return exe


@pytest.fixture
def lab(iptables, tmp_path):
    lab = nu.NetLab(IDS, iptables, tmp_path / "proc")
    try:
        yield lab
    finally:
        left = lab.close()
        assert not left, f"namespaces / interfaces left behind: {left}"


def _wait_file(path: Path, lab, timeout: float = 20.0):
    t_end = time.monotonic() + timeout
    while not path.exists():
        if time.monotonic() > t_end or any(p.poll() is not None for p in lab.procs):
            raise AssertionError(f"{path.name} not written\n" + lab.tails())
        time.sleep(0.02)


class NsRun:
    """Hub, recorder and agents started in the lab; then :meth:`plant`; then :meth:`finish`."""

    def __init__(self, lab, out: Path, tf: str, *, realtime=False, agent_opts=()):
        self.lab, self.out, self.tf, self.realtime = lab, out, tf, realtime
        self.run = f"netns-{secrets.token_hex(3)}"
        self.py = [sys.executable, "-m", "dess.cli"]
        env, cwd = subprocess_env(), str(out)
        out.mkdir(parents=True, exist_ok=True)
        self.t0 = time.monotonic()
        rt = ["--realtime"] if realtime else []
        lab.start("router", lab.hub_ns, [*self.py, "router", "--listen", HUB, "--insecure",
                                          "--ready-file",
                                         out / "router.ready"], env=env, cwd=cwd)
        _wait_file(out / "router.ready", lab)
        self.rec = lab.start("recorder", lab.hub_ns,
                             [*self.py, "record", "--run", self.run, "--out", out / "run.mcap",
                              "--connect", HUB, "--ready-file", out / "recorder.ready"],
                             env=env, cwd=cwd)
        _wait_file(out / "recorder.ready", lab)
        self.agents = {i: lab.start(f"agent{i}", lab.agent_ns[i],
                                    [*self.py, "agent", "--id", i, "--run", self.run, "--connect",
                                     HUB, "--tf", tf, *rt, *agent_opts], env=env, cwd=cwd)
                       for i in IDS}
        lab.wait_connected(IDS)          # every agent's TCP session to the hub is up

    def plant(self, *opts):
        rt = ["--realtime"] if self.realtime else []
        self.p = self.lab.start("plant", self.lab.hub_ns,
                                [*self.py, "plant", "--run", self.run, "--connect", HUB, "--tf",
                                 self.tf, *rt, "--wait-recorder", "--wait-agents", "20",
                                 "--out", self.out, "--no-fig", "--progress", *opts],
                                env=subprocess_env(), cwd=str(self.out))
        return self.p

    def wait_started(self, timeout=30.0) -> float:
        """Wall time (monotonic) at which the plant reported its first step."""
        t_end = time.monotonic() + timeout
        while "dess plant: 1/" not in self.p.text():
            if time.monotonic() > t_end or self.p.poll() is not None:
                raise AssertionError("the plant did not start\n" + self.lab.tails())
            time.sleep(0.005)
        return time.monotonic()

    def finish(self, timeout=60.0, agents=IDS):
        rc = self.p.wait(timeout)
        assert rc == 0, f"plant exit code {rc}\n" + self.lab.tails()
        assert self.rec.wait(10.0) == 0, "recorder did not finish\n" + self.lab.tails()
        t_end = time.monotonic() + 8.0          # agents exit when the plant's token goes
        rcs = {i: self.agents[i].wait(t_end - time.monotonic()) for i in agents}
        assert all(rc == 0 for rc in rcs.values()), f"agent exit codes {rcs}\n" + \
            self.lab.tails()
        self.wall_total = time.monotonic() - self.t0
        s = json.loads((self.out / "summary.json").read_text())
        log = read_log(self.out / "run.mcap")
        assert log.complete, log.lost
        return s, log

    def scenario(self):
        return Scenario().replace(tf_s=float(self.tf))


def _by_kind(log, run):
    out = {"meas": {}, "setpoint": {}, "used": {}, "status": [], "config": [], "event": []}
    for _topic, kind, m in decoded(log, run=run, on_error="raise"):
        if kind in ("status", "config", "event"):
            out[kind].append(m)
        else:
            out[kind][(m["i"], m["k"])] = m
            if kind == "setpoint":                  # the used map rides in the setpoint
                out["used"][(m["i"], m["k"])] = m
    return out


def _events(s, what, i):
    return [e for e in s["presence_events"] if e["event"] == what and e["i"] == i]


def _report(name, s, run, extra=""):
    rt = s.get("round_trip_ms") or {}
    sys.stderr.write(f"\n[{name}] {s['steps']}/{s['n_steps']} steps in {s['wall_s']} s, misses "
                     f"{s['deadline_misses']} {s['misses_by_agent']}, late "
                     f"{s['late_setpoints']}, rtt p50 {rt.get('p50')} max {rt.get('max')} ms, "
                     f"total {run.wall_total:.1f} s {extra}\n")


# ------------------------------------------------------------------------------ tests
def test_lockstep_across_namespaces_equals_in_process(lab, tmp_path):
    """No impairment: real Zenoh over TCP between 11 namespaces reproduces the in-process loop
    bit for bit, and every agent's traffic went over its own veth to the hub."""
    r = NsRun(lab, tmp_path / "out", "2")
    before = {i: lab.link_stats(i) for i in IDS}
    for i in IDS:
        assert lab.tcp_established(i) >= 1, i     # a TCP session to 192.0.2.1:7447 only
    r.plant()
    s, log = r.finish()
    _report("baseline", s, r)
    n = 60
    assert s["complete"] and s["steps"] == n and s["deadline_misses"] == 0
    assert s["rejected_messages"] == 0 and s["dead_at_end"] == []
    ref = simulate(r.scenario())
    tr = np.load(tmp_path / "out" / "trajectory.npz")
    assert tr["delta"].shape == ref.delta.shape
    assert np.max(np.abs(tr["delta"] - ref.delta)) < 1e-9
    # every message of every step, as over loopback
    n_ev = sum(1 for m in log.messages if m[0].endswith("/plant/event"))
    assert n_ev == 3                            # fault, clearing, line opened (the timeline)
    assert len(log.messages) == 21 * n + 1 + n_ev   # + the plant's config and event messages
    msgs = _by_kind(log, r.run)
    assert len(msgs["meas"]) == len(msgs["setpoint"]) == len(msgs["used"]) == 10 * n
    assert [m["k"] for m in msgs["status"]] == list(range(n)) and msgs["status"][-1]["done"]
    for i in IDS:                                   # per step: own + neighbours' meas in,
        after = lab.link_stats(i)                   # setpoint out (>= 1 packet each)
        assert after["rx_packets"] - before[i]["rx_packets"] >= n, (i, before[i], after)
        assert after["tx_packets"] - before[i]["tx_packets"] >= n, (i, before[i], after)


def test_cut_link_mid_run(lab, tmp_path):
    """Real time at speed 0.2 (15 s wall for 3 s simulated): 1 s into the run agent 3's link
    goes down for good and agent 7's for 1.5 s. The plant counts deadline misses, puts both in
    failsafe, takes agent 7 back when its link returns, declares agent 3 dead when its Zenoh
    lease (10 s default) expires, and finishes the run and the log; the other agents are not
    affected."""
    speed = 0.2
    period = (2 / 60) / speed
    r = NsRun(lab, tmp_path / "out", "3", realtime=True)
    r.plant("--speed", str(speed), "--failsafe", "hold", "--failsafe-after", "3")
    t_start = r.wait_started()
    while time.monotonic() < t_start + 1.0:
        time.sleep(0.002)
    lab.cut(3)
    lab.cut(7)
    t_cut = time.monotonic() - t_start
    while time.monotonic() < t_start + 2.5:
        time.sleep(0.002)
    lab.restore(7)
    t_restore = time.monotonic() - t_start
    s, log = r.finish(timeout=40.0, agents=[i for i in IDS if i != 3])
    # agent 3 lost its own session at lease expiry and exited by itself, rc 0, saying so (not
    # "plant gone": the plant is alive, its link to the hub is not)
    assert r.agents[3].wait(5.0) == 0, lab.tails()
    assert "exit (no hub reachable: lost the link to tcp/" in r.agents[3].text(), lab.tails()
    _report("cut", s, r, f"(cut at {t_cut:.2f} s, 7 restored at {t_restore:.2f} s)")

    n = 90
    assert s["complete"] and s["steps"] == n and s["aborted"] is None
    # step running when the links went down / came back (t_start is the end of step 0, the
    # plant's own clock starts at its tick 0: the estimates are good to +-1 step)
    k_cut = int(t_cut / period)
    k_restore = int(t_restore / period)
    for i in (3, 7):
        assert s["misses_by_agent"].get(str(i), 0) >= 3, (i, s["misses_by_agent"])
        fs = [e for e in _events(s, "failsafe-hold", i) if e["k"] >= k_cut]
        assert fs, (i, s["presence_events"])
        assert fs[0]["k"] <= k_cut + 3 + 2, (i, fs, k_cut)   # after 3 missed periods
    # agent 3: liveliness lost when its lease ran out (not at once: TCP does not know)
    died = _events(s, "died", 3)
    assert died, s["presence_events"]
    assert died[0]["wall_s"] - t_cut > 5.0, (died, t_cut)
    assert 3 in s["dead_at_end"]
    assert s["misses_by_agent"]["3"] >= n - k_cut - 3 - 2
    # agent 7: back after its link came up (TCP retransmission), never declared dead
    back = [e for e in _events(s, "responding", 7)
            if e["k"] >= k_restore - 1 and e["wall_s"] >= t_restore - 0.1]
    assert back, (s["presence_events"], k_restore, t_restore)
    assert not _events(s, "died", 7) and 7 not in s["dead_at_end"]
    assert 7 not in s["failsafe_at_end"]
    # the others ran on: no deaths, nobody in failsafe at the end
    others = [i for i in IDS if i not in (3, 7)]
    assert not any(e["event"] == "died" and e["i"] in others for e in s["presence_events"])
    assert not set(s["failsafe_at_end"]) & set(others)
    # the log: complete, finalised, explains what happened
    msgs = _by_kind(log, r.run)
    assert [m["k"] for m in msgs["status"]] == list(range(n)) and msgs["status"][-1]["done"]
    assert len(msgs["meas"]) == 10 * n                  # the plant's side: nothing lost
    ks3 = sorted(k for (i, k) in msgs["setpoint"] if i == 3)
    ks7 = sorted(k for (i, k) in msgs["setpoint"] if i == 7)
    assert ks3 and max(ks3) <= k_cut + 1, (ks3[-3:], k_cut)     # silent after the cut
    assert any(k > k_restore for k in ks7), (ks7[-3:], k_restore)
    last_status = msgs["status"][-1]
    assert 3 in last_status["dead"]
    for i in others:
        ks = {k for (j, k) in msgs["setpoint"] if j == i}
        assert len(ks) >= 0.8 * n, (i, len(ks))


def test_random_loss_lockstep_exact(lab, tmp_path):
    """5 % of packets dropped at random on every agent link, both directions (iptables
    statistic): TCP retransmits, so with generous waits the lockstep run is still bit for bit
    the in-process one and the log has every message; only the round trips get longer."""
    p = 0.05
    r = NsRun(lab, tmp_path / "out", "2", agent_opts=("--neighbour-wait-ms", "8000"))
    for i in IDS:
        lab.drop(i, p)
    r.plant("--deadline-ms", "8000")
    s, log = r.finish(timeout=60.0)
    dropped = {i: sum(lab.dropped(i).values()) for i in IDS}
    _report("loss lockstep", s, r, f"dropped {dropped}")
    n = 60
    assert all(d > 0 for d in dropped.values()), dropped        # the loss really happened
    assert s["complete"] and s["steps"] == n
    assert s["deadline_misses"] == 0 and s["late_setpoints"] == 0 and s["dead_at_end"] == []
    ref = simulate(r.scenario())
    tr = np.load(tmp_path / "out" / "trajectory.npz")
    assert np.max(np.abs(tr["delta"] - ref.delta)) < 1e-9
    n_ev = sum(1 for m in log.messages if m[0].endswith("/plant/event"))
    assert n_ev == 3                            # fault, clearing, line opened (the timeline)
    assert len(log.messages) == 21 * n + 1 + n_ev   # + the plant's config and event messages
    msgs = _by_kind(log, r.run)
    assert all(set(m["used"].values()) == {k} for (_i, k), m in msgs["used"].items())
    # a lost segment costs a retransmission timeout (>= 200 ms on Linux) or a tail loss probe
    assert s["round_trip_ms"]["max"] > 100.0, s["round_trip_ms"]


def test_random_loss_realtime_completes(lab, tmp_path):
    """10 % random loss on every agent link in real time (3 s): retransmitted setpoints come
    late, the plant counts misses / late setpoints and holds values, and the run ends on time
    with a complete log; no agent is declared dead."""
    p = 0.10
    r = NsRun(lab, tmp_path / "out", "3", realtime=True)
    for i in IDS:
        lab.drop(i, p)
    r.plant()
    s, log = r.finish(timeout=30.0)
    dropped = {i: sum(lab.dropped(i).values()) for i in IDS}
    msgs = _by_kind(log, r.run)
    sent = {i: sum(1 for (j, _k) in msgs["setpoint"] if j == i) for i in IDS}
    _report("loss realtime", s, r, f"dropped {dropped} setpoints {sent}")
    n = 90
    assert all(d > 0 for d in dropped.values()), dropped
    assert s["complete"] and s["steps"] == n
    assert s["wall_s"] < n * (2 / 60) + 2.0                     # paced, not stalled
    assert s["deadline_misses"] + s["late_setpoints"] > 0
    assert s["dead_at_end"] == [] and not any(e["event"] == "died"
                                              for e in s["presence_events"])
    assert s["rejected_messages"] == 0
    assert [m["k"] for m in msgs["status"]] == list(range(n)) and msgs["status"][-1]["done"]
    assert len(msgs["meas"]) == 10 * n
    # every agent kept contributing. Not a fixed share: a retransmission lost again backs
    # off (0.2 + 0.4 + 0.8 s ...), and a real-time agent skips to the newest measurement
    assert all(c >= 10 for c in sent.values()), sent
