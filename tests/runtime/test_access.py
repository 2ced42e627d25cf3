"""Identities and access control on a hub made from ``dess access init`` files, with real
Zenoh sessions on loopback: each identity may do only its role's part (tokens, puts, reads,
queries); sessions without valid credentials are refused; files are private; the process
commands' defaults (a listening process needs --access or --insecure, the router listens on
127.0.0.1)."""
from __future__ import annotations

import json
import stat
import subprocess
import sys
import time

import pytest

from dess.config.errors import UsageError
from dess.runtime import access, wire
from dess.runtime.transport import TransportOptions, close_session, free_port, open_session
from helpers import run_dess as dess, subprocess_env

RUN = "acc1"


@pytest.fixture(scope="module")
def hub(tmp_path_factory):
    d = tmp_path_factory.mktemp("acc")
    ep = f"tcp/127.0.0.1:{free_port()}"
    r = dess("access", "init", "--run", RUN, "--agents", "10", "--out", d / "a",
             "--connect", ep, "--listen", ep, cwd=d)
    assert r.returncode == 0, r.stderr
    h = TransportOptions(access=str(d / "a" / "hub.json5")).open()
    sessions = {}

    def client(role):
        if role not in sessions:
            sessions[role] = TransportOptions(access=str(d / "a" / f"{role}.json5")).open()
        return sessions[role]
    yield d / "a", ep, h, client
    for s in sessions.values():
        close_session(s)
    close_session(h)


def _wait(pred, timeout=3.0):
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end and not pred():
        time.sleep(0.02)
    return pred()


def test_files(hub):
    d, ep, _h, _c = hub
    names = {p.name for p in d.iterdir()}
    assert {"hub.json5", "users.txt", "plant.json5", "recorder.json5", "links.json5",
            *(f"agent-{i}.json5" for i in range(1, 11))} <= names
    for p in d.iterdir():
        assert stat.S_IMODE(p.stat().st_mode) == 0o600
    a3 = json.loads((d / "agent-3.json5").read_text())
    assert a3["mode"] == "client" and a3["connect"]["endpoints"] == [ep]
    assert a3["transport"]["auth"]["usrpwd"]["user"] == "agent-3"
    hubc = json.loads((d / "hub.json5").read_text())
    assert hubc["access_control"]["default_permission"] == "deny"
    assert hubc["listen"]["endpoints"] == [ep]
    # two inits: fresh credentials each time
    assert access.new_credentials([1]) != access.new_credentials([1])


def test_refused_without_valid_credentials(hub):
    d, ep, _h, _c = hub
    with pytest.raises(UsageError, match="cannot reach"):
        open_session("client", [ep], [], timeout_s=1.0)
    bad = d.parent / "bad.json5"
    c = json.loads((d / "agent-3.json5").read_text())
    c["transport"]["auth"]["usrpwd"]["password"] = "nope"
    bad.write_text(json.dumps(c))
    with pytest.raises(UsageError, match="cannot reach"):
        TransportOptions(access=str(bad), timeout_s=1.0).open()


def test_each_identity_only_its_part(hub):
    _d, _ep, h, client = hub
    got = []
    h_sub = h.declare_subscriber(f"dess/{RUN}/**", lambda s: got.append(str(s.key_expr)))
    alive = set()
    obs = client("launcher")
    obs_sub = obs.liveliness().declare_subscriber(
        f"dess/{RUN}/alive/**", lambda s: alive.add((str(s.key_expr), str(s.kind))))
    a3, a4, links = client("agent-3"), client("agent-4"), client("links")
    time.sleep(0.3)
    t_forged = a4.liveliness().declare_token(wire.alive_key(RUN, "agent/3"))
    t_plant = a4.liveliness().declare_token(wire.alive_key(RUN, "plant"))
    a4.put(wire.setpoint_key(RUN, 3), b"forged")
    a4.put(wire.status_key(RUN), b"forged")
    a4.put(wire.links_key(RUN), b"forged")
    links.put(wire.status_key(RUN), b"forged")
    a4.put(wire.setpoint_key(RUN, 4), b"own")
    links.put(wire.links_key(RUN), b"links")
    assert _wait(lambda: len(got) >= 2)
    time.sleep(0.3)
    assert sorted(got) == sorted([wire.setpoint_key(RUN, 4), wire.links_key(RUN)])
    assert not alive                        # agent 4 may not claim agent 3 or the plant
    t_real = a3.liveliness().declare_token(wire.alive_key(RUN, "agent/3"))
    assert _wait(lambda: (wire.alive_key(RUN, "agent/3"), "SampleKind.PUT") in alive)
    for x in (t_forged, t_plant, t_real, h_sub, obs_sub):
        x.undeclare()


def test_link_changes_only_from_their_senders_to_their_agents(hub):
    """Requests only from ``links`` on ctl/links; confirmations only from the plant on
    ctl/links/* ; agent i reads ctl/links/<i> and nothing else of ctl/links."""
    _d, _ep, _h, client = hub
    plant, links, a3, a4, rec = (client(r) for r in ("plant", "links", "agent-3", "agent-4",
                                                      "recorder"))
    rx = {"plant": [], "links": [], "a3": [], "a4": [], "rec": []}

    def into(name):
        return lambda s: rx[name].append((str(s.key_expr), s.payload.to_bytes()))
    remote = {"allowed_origin": __import__("zenoh").Locality.REMOTE}
    subs = [plant.declare_subscriber(wire.links_key(RUN), into("plant"), **remote),
            links.declare_subscriber(wire.links_key(RUN, "confirmed"), into("links"), **remote),
            a3.declare_subscriber(wire.links_key(RUN, 3), into("a3"), **remote),
            a4.declare_subscriber(wire.links_key(RUN, 4), into("a4"), **remote),
            a4.declare_subscriber(wire.links_key(RUN, 3), into("a4"), **remote),  # not its own
            a4.declare_subscriber(wire.links_key(RUN, "confirmed"), into("a4"), **remote),
            rec.declare_subscriber(f"dess/{RUN}/ctl/**", into("rec"), **remote)]
    time.sleep(0.3)
    links.put(wire.links_key(RUN, 3), b"links as the plant")        # denied
    links.put(wire.links_key(RUN, "confirmed"), b"links as the plant")
    a4.put(wire.links_key(RUN), b"agent 4 asks")                    # denied
    a4.put(wire.links_key(RUN, 3), b"agent 4 to agent 3")           # denied
    links.put(wire.links_key(RUN), b"request")
    plant.put(wire.links_key(RUN, 3), b"to 3")
    plant.put(wire.links_key(RUN, 4), b"to 4")
    plant.put(wire.links_key(RUN, "confirmed"), b"confirmed")
    assert _wait(lambda: len(rx["rec"]) >= 4)
    time.sleep(0.3)
    assert rx["plant"] == [(wire.links_key(RUN), b"request")]
    assert rx["a3"] == [(wire.links_key(RUN, 3), b"to 3")]
    assert rx["a4"] == [(wire.links_key(RUN, 4), b"to 4")]         # not 3's, not the full one
    assert rx["links"] == [(wire.links_key(RUN, "confirmed"), b"confirmed")]
    assert sorted(p for _k, p in rx["rec"]) == [b"confirmed", b"request", b"to 3", b"to 4"]
    for x in subs:
        x.undeclare()


def test_reads_and_queries(hub):
    _d, _ep, h, client = hub
    plant, rec, a4 = client("plant"), client("recorder"), client("agent-4")
    q = plant.declare_queryable(wire.config_key(RUN),
                                lambda qq: qq.reply(wire.config_key(RUN), b"cfg"))
    rx = {"rec": [], "a4": []}
    s1 = rec.declare_subscriber(f"dess/{RUN}/**", lambda s: rx["rec"].append(str(s.key_expr)))
    s2 = a4.declare_subscriber(wire.meas_key(RUN, 9), lambda s: rx["a4"].append(1))
    s3 = a4.declare_subscriber(wire.meas_key(RUN, 4), lambda s: rx["a4"].append(4))
    time.sleep(0.3)
    for i in (4, 9):
        plant.put(wire.meas_key(RUN, i), b"m")
    assert _wait(lambda: len(rx["rec"]) == 2 and rx["a4"] == [4])
    time.sleep(0.2)
    assert rx["a4"] == [4]                   # 9 is not agent 4's neighbour (paper graph)
    replies = [r for r in rec.get(wire.config_key(RUN), timeout=2.0) if r.ok is not None]
    assert [r.ok.payload.to_bytes() for r in replies] == [b"cfg"]
    # an agent may ask for its run's configuration (the scenario: an agent in any language)
    replies = [r for r in a4.get(wire.config_key(RUN), timeout=2.0) if r.ok is not None]
    assert [r.ok.payload.to_bytes() for r in replies] == [b"cfg"]
    for x in (q, s1, s2, s3):
        x.undeclare()


def test_listening_needs_access_or_insecure(tmp_path):
    ep = f"tcp/127.0.0.1:{free_port()}"
    for args in (["router", "--listen", ep, "--duration", "1"],
                 ["plant", "--run", "x", "--listen", ep, "--wait-agents", "1"],
                 ["record", "--run", "x", "--listen", ep, "--out", tmp_path / "r.mcap"]):
        r = dess(*args, cwd=tmp_path)
        assert r.returncode == 2 and "--insecure" in r.stderr, (args, r.stderr)
        assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1
    r = dess("router", "--access", tmp_path / "none.json5", cwd=tmp_path)
    assert r.returncode == 2 and "access file" in r.stderr
    from dess.runtime.transport import port_in_use
    if port_in_use("127.0.0.1", 7447):
        pytest.skip("the default port 7447 is taken on this machine")
    r = dess("router", "--duration", "0.5", "--insecure", "--ready-file", tmp_path / "r.json",
             cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    ready = json.loads((tmp_path / "r.json").read_text())
    assert ready["listen"] == ["tcp/127.0.0.1:7447"] and ready["security"]["insecure"]
    assert "WITHOUT authentication" in r.stderr


def _router_drops(tmp_path, *flags, own=1):
    """A ``dess router`` (with ``flags``) and, from a separate session with agent 4's
    credentials, 5 forged puts on agent 3's key, ``own`` of its own, an oversized one, two of its
    own back to back (the second over the rate limit) and a token of agent 3: the router's
    counts at exit."""
    ep = f"tcp/127.0.0.1:{free_port()}"
    r = dess("access", "init", "--run", RUN, "--agents", "4", "--out", tmp_path / "a",
             "--connect", ep, "--listen", ep, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    ready = tmp_path / "ready.json"
    p = subprocess.Popen([sys.executable, "-m", "dess.cli", "router", "--access",
                          str(tmp_path / "a" / "hub.json5"), *flags, "--duration",
                          "4", "--ready-file", str(ready)], cwd=tmp_path, env=subprocess_env(),
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        assert _wait(ready.is_file, timeout=20)
        a4 = TransportOptions(access=str(tmp_path / "a" / "agent-4.json5")).open()
        for _ in range(5):      # spaced: the hub's rate limit (before its ACL) drops a put
            a4.put(wire.setpoint_key(RUN, 3), b"forged")        # denied: 5 drops
            time.sleep(0.02)    # closer than 1/RATE_HZ to the last: a loaded client sends two in one batch
        for _ in range(own):
            a4.put(wire.setpoint_key(RUN, 4), b"own")           # allowed
            time.sleep(0.002)
        time.sleep(0.02)
        a4.put(wire.used_key(RUN, 4), b"\0" * 100_000)        # over the size limit
        time.sleep(0.02)
        a4.put(wire.setpoint_key(RUN, 4), b"a")                # back to back: the second
        a4.put(wire.setpoint_key(RUN, 4), b"b")                # within 1/RATE_HZ (unless late)
        t = a4.liveliness().declare_token(wire.alive_key(RUN, "agent/3"))   # denied
        time.sleep(0.5)
        t.undeclare()
        close_session(a4)
        _out, err = p.communicate(timeout=30)
    finally:
        if p.poll() is None:
            p.kill()
    line = [l for l in err.splitlines() if "ACL drops" in l]
    assert line, err
    return json.loads(line[0].split("ACL drops ", 1)[1])


def _rated(d, who) -> int:
    # a rate-limit drop is counted by key and sender; which puts it hits depends on timing
    rated = d["rate_limited"]["by_identity"]
    assert set(rated) <= {who}, d
    assert set(rated.get(who, {})) <= {wire.setpoint_key(RUN, 3), wire.setpoint_key(RUN, 4)}, d
    # (how many of the 300 own puts 2 ms apart a loaded client sends in one batch: any number)
    return d["rate_limited"]["total"]


def test_router_counts_drops_by_default(tmp_path):
    """``dess router``'s default counts (detail "drops": Zenoh traces the drops, not the ACL's
    decisions, so a clean run costs nothing): the ACL drops (the forged puts and the token), the
    oversized payload (told by the hub config's qos mark, without its sender) and the rate
    limit's drops by key (before, every decision was traced by default)."""
    d = _router_drops(tmp_path, own=300)
    assert d["detail"] == "drops" and "by_identity" not in d and "by_action" not in d, d
    # no line per allowed message: what Zenoh wrote is a few lines per session and per drop
    drops = d["total"] + d["oversized"]["total"] + d["rate_limited"]["total"]
    assert d["log_lines"] < 60 + 3 * drops, d
    forged_rated = sum(n for k, n in d["rate_limited"]["by_identity"].get("unknown", {}).items()
                       if k == wire.setpoint_key(RUN, 3))
    _rated(d, "unknown")                          # the sender of a rate-limit drop: not traced
    assert d["total"] == 5 - forged_rated + 1, d                 # puts and the token
    assert d["oversized"] == {"total": 1, "by_identity": {}}, d
    assert d["unattributed_drops"] == 0, d


def test_router_counts_acl_drops(tmp_path):
    """``dess router --count-acl-drops``: what its ACL dropped, per identity, on stderr at exit
    (from Zenoh's own trace log: dess.runtime.acl_log); the oversized payload by identity and key
    (its allowed decision, not the qos mark after it)."""
    d = _router_drops(tmp_path, "--count-acl-drops", own=300)
    assert d["detail"] == "identities", d
    assert d["log_lines"] > 300, d                      # a decision per message
    forged_rated = _rated(d, "agent-4") - sum(n for k, n in d["rate_limited"]["by_identity"].get(
        "agent-4", {}).items() if k == wire.setpoint_key(RUN, 4))
    assert d["by_action"] == {"put ingress": 5 - forged_rated, "liveliness_token ingress": 1}, d
    assert d["by_identity"] == {"agent-4": d["total"]}, d
    assert d["oversized"] == {"total": 1, "by_identity": {"agent-4": {wire.used_key(RUN, 4): 1}}}, d
    assert d["unattributed_drops"] == 0, d
