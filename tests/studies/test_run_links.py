"""Link impairments in the distributed runtime: same seed -> identical log, scheduled
``[[change]]`` entries identical in process and in lockstep, ``dess links set`` while a
lockstep run goes (applied by every agent at the step the plant fixed), per-link statistics in
the summary, bad ``links`` messages counted, bad input of ``dess links set``."""
from __future__ import annotations

import json
import time

import msgpack
import numpy as np
import pytest

from dess.runtime import wire
from dess.log.reader import read_log
from dess.config.scenario import Scenario
from dess.studies.simulate import simulate
from dess.runtime.transport import free_port
from helpers import REPO, popen_dess as _popen, run_dess as _dess


LINKS = """
seed = {seed}
[default]
drop = 0.1
delay_ms = 20.0
jitter_ms = 20.0
[[link]]
from = 3
to = "plant"
drop = 0.2
[[change]]              # every neighbour link worse from 0.6 s
at_s = 0.6
link = "all"
drop = 0.5
[[change]]              # 4 and 5 cut off from each other from 1.0 s
at_s = 1.0
link = "5<->4"
drop = 1.0
[[change]]
at_s = 1.2
link = "3->plant"
delay_ms = 70.0
[[change]]
at_s = 1.5
link = "6->6"
delay_ms = 100.0
[[change]]              # all neighbour links ideal again
at_s = 1.6
link = "all"
reset = true
"""


def _payloads(mcap) -> dict:
    """Decoded meas / setpoint messages per key, in log order."""
    log = read_log(mcap)
    assert log.complete, log.lost
    out: dict[str, list] = {}
    for topic, _, _, payload in log.messages:
        kind = wire.kind_of(topic)
        if kind in ("meas", "setpoint"):
            out.setdefault(topic, []).append(wire.decode(kind, payload))
    return out


@pytest.fixture(scope="module")
def seeded_runs(tmp_path_factory):
    cwd = tmp_path_factory.mktemp("links")
    out = {}
    for name, seed in (("s5a", 5), ("s5b", 5), ("s6", 6)):
        f = cwd / f"links{seed}.toml"
        f.write_text(LINKS.format(seed=seed))
        r = _dess("run", "--tf", "2", "--links", f.name, "--run", name, "--json", "--no-fig",
                  "--quiet", cwd=cwd)
        assert r.returncode == 0, r.stderr
        out[name] = json.loads(r.stdout)
    return cwd, out


def test_same_seed_identical_log_other_seed_differs(seeded_runs):
    cwd, s = seeded_runs
    a, b, c = (_payloads(cwd / "logs" / n / "run.mcap") for n in ("s5a", "s5b", "s6"))
    strip = lambda p, run: {k.replace(f"dess/{run}/", ""): [{f: v for f, v in m.items()
                                                              if f != "run"} for m in ms]
                            for k, ms in p.items()}
    a, b, c = strip(a, "s5a"), strip(b, "s5b"), strip(c, "s6")
    assert len(a) == 20 and all(len(v) == 60 for v in a.values())
    assert a == b
    assert a != c
    assert s["s5a"]["links"] == s["s5b"]["links"] != s["s6"]["links"]


def test_scheduled_changes_same_in_process_and_lockstep(seeded_runs):
    cwd, s = seeded_runs
    out = cwd / "logs" / "s5a"
    sc = Scenario.from_dict(json.loads((out / "scenario.json").read_text()))
    ref = simulate(sc)
    tr = np.load(out / "trajectory.npz")
    assert np.max(np.abs(tr["delta"] - ref.delta)) < 1e-9
    assert s["s5a"]["links"] == ref.link_stats                  # agents' + setpoint links
    assert set(s["s5a"]["links"]) >= {"5->4", "4->5", "6->6", "3->0"}
    p = _payloads(out / "run.mcap")
    used4 = {m["k"]: m["used"] for m in p[wire.setpoint_key("s5a", 4)]}
    # 5 -> 4 dropped from t = 1.0 s (step 30) to 1.6 s (step 48): only values sent before
    assert all(used4[k]["5"] is None or used4[k]["5"] < 30 for k in range(30, 48))
    assert any(used4[k]["5"] is not None and used4[k]["5"] >= 48 for k in range(48, 60))


def test_links_set_during_lockstep_run(tmp_path):
    """Ideal links; `dess links set 5-4 --drop 1 --at 2.0` and `dess links set 6<->4
    --delay-ms 100` (no --at: two steps after the plant's status) while the run goes; bad
    links messages on the wire are rejected and counted; the run finishes, every agent applied
    the changes at the step the plant confirmed, and the same changes as [[change]] entries
    reproduce the trajectory in process."""
    port = free_port()
    hub = f"tcp/127.0.0.1:{port}"
    run = "set1"
    # the two clients first, waiting for the hub (--connect-timeout): a lockstep run of 4 s
    # takes well under a second, and a client that starts after it has ended finds no plant
    common = ["--run", run, "--connect", hub, "--timeout", "60", "--connect-timeout", "60", "--json"]
    c1 = _popen("links", "set", "5-4", "--drop", "1.0", "--at", "2.0", *common, cwd=tmp_path)
    c2 = _popen("links", "set", "6<->4", "--delay-ms", "100", *common, cwd=tmp_path)
    L = _popen("run", "--tf", "4", "--run", run, "--port", port, "--json", "--no-fig",
               "--quiet", cwd=tmp_path)
    from dess.runtime.transport import open_session
    bad = [b"\xc1garbage",
           wire.encode("links", {"run": run, "k": 0, "t": 0.0, "origin": "plant",
                                 "changes": [{"link": "3->4", "drop": 1.0}]}),   # not in graph
           wire.encode("links", {"run": run, "k": 0, "t": 0.0, "origin": "cli", "id": "x1",
                                 "changes": [{"link": "5->4", "drop": 7}]}),     # not a prob.
           msgpack.packb({"v": 1, "run": run, "k": 0, "t": 0.0, "origin": "plant",
                          "changes": [{"link": "5->4", "down": 5}]}),
           wire.encode("links", {"run": run, "k": 0, "t": 0.0, "origin": "plant",  # a valid
                                 "changes": [{"link": "all", "drop": 1.0}]})]  # one, as the plant
    # the links identity speaking as the plant, straight to agent 4 and to everyone: denied
    forged = [(wire.links_key(run, 4), bad[-1]), (wire.links_key(run, "confirmed"), bad[-1])]
    t_end = time.monotonic() + 60
    links_id = tmp_path / "logs" / run / "access" / "links.json5"   # bad input from an
    for _ in range(100):                   # identity allowed to send it; once the hub listens
        try:
            s = open_session("client", [hub], [], timeout_s=0.5, access=links_id)
            break
        except Exception:
            time.sleep(0.1)
    else:
        pytest.fail(f"hub {hub} not reachable")
    try:
        pub = s.declare_publisher(wire.links_key(run))
        while L.poll() is None and time.monotonic() < t_end:
            for b in bad:
                pub.put(b)
            for key, b in forged:
                s.put(key, b)
            # the hub passes one put per 1/LINKS_RATE_HZ on this key (Zenoh's downsampling): a
            # burst's first; each kind leads a burst in turn (a garbage lead every time can leave
            # the plant no bad request to count: seen once, 46 msgpack and 0 links rejections)
            bad = bad[1:] + bad[:1]
            time.sleep(0.05)
    finally:
        s.close()
    stdout, stderr = L.communicate(timeout=60)
    assert L.returncode == 0, stderr
    o1, e1 = c1.communicate(timeout=30)
    o2, e2 = c2.communicate(timeout=30)
    assert c1.returncode == 0 and c2.returncode == 0, (e1, e2)
    conf1, conf2 = json.loads(o1), json.loads(o2)
    assert conf1["origin"] == conf2["origin"] == "plant"
    (ch1,), (ch2,) = conf1["changes"], conf2["changes"]
    assert ch1["link"] == "5->4" and ch1["at_s"] == 2.0 and ch1["at_k"] == 60
    assert ch2["link"] == "6<->4" and ch2["delay_ms"] == 100.0
    k2 = ch2["at_k"]
    assert k2 + 3 < 120
    summ = json.loads(stdout)
    assert summ["complete"] and summ["steps"] == 120 and summ["deadline_misses"] == 0
    assert summ["links"]["5->4"]["dropped"] == 120 - 60                 # from step 60 on
    assert summ["links"]["6->4"]["delayed"] == summ["links"]["4->6"]["delayed"] == 120 - k2
    assert summ["rejected_by_reason"].get("links", 0) > 0                # plant: bad requests
    # each agent got the changes of its own links only, from the plant only: no request, no
    # bad or forged message reached an agent (5-4 is agent 4's link, 6<->4 agents 4 and 6's)
    out = tmp_path / "logs" / run
    st = {i: json.loads((out / f"agent{i}.links.json").read_text()) for i in range(1, 11)}
    assert {i: d["ctl_scheduled"] for i, d in st.items()} == {
        i: {4: 2, 6: 1}.get(i, 0) for i in range(1, 11)}
    assert all(d["ctl_ignored"] == 0 and d["rejected"] == 0 for d in st.values()), st
    assert sorted(c["at_k"] for c in summ["link_changes"]) == sorted([60, k2])
    p = _payloads(out / "run.mcap")
    used4 = {m["k"]: m["used"] for m in p[wire.setpoint_key(run, 4)]}
    used6 = {m["k"]: m["used"] for m in p[wire.setpoint_key(run, 6)]}
    for k in range(120):
        if k < 60:
            assert used4[k]["5"] == k
        else:                                   # 5's values stop arriving at step 60
            assert used4[k]["5"] is None or used4[k]["5"] < 60, (k, used4[k])
        if k < k2:
            assert used4[k]["6"] == k and used6[k]["4"] == k
        elif k >= k2 + 3:                       # 100 ms = 3 periods late from k2 on
            assert used4[k]["6"] == k - 3 and used6[k]["4"] == k - 3, (k, used4[k], used6[k])
    # the same changes, scheduled in the links file, in process
    (tmp_path / "ch.toml").write_text(
        f'[[change]]\nat_s = {ch1["at_s"]!r}\nlink = "5->4"\ndrop = 1.0\n'
        f'[[change]]\nat_s = {ch2["at_s"]!r}\nlink = "6<->4"\ndelay_ms = 100.0\n')
    sc = Scenario.from_dict(json.loads((out / "scenario.json").read_text()))
    ref = simulate(sc.replace(links_file=str(tmp_path / "ch.toml")))
    tr = np.load(out / "trajectory.npz")
    assert np.max(np.abs(tr["delta"] - ref.delta)) < 1e-9
    assert ref.link_stats["5->4"]["dropped"] == summ["links"]["5->4"]["dropped"]


@pytest.mark.parametrize("args,msg", [
    (["3-4", "--drop", "0.3"], "not in the graph"),
    (["5-4", "--delay-ms", "-50"], "must not be negative"),
    (["5-4", "--drop", "1.5"], "probability in [0, 1]"),
    (["--all", "--jitter-ms", "5", "--jitter-dist", "cauchy"], "unknown jitter distribution"),
    (["5-4"], "changes nothing"),
    (["5->x", "--drop", "1"], "bad link"),
    (["5-4", "--drop", "0.3", "--at", "-1"], "--at"),
])
def test_links_set_bad_input(capfd, args, msg):
    from dess.cli import main
    assert main(["links", "set", *args, "--run", "r", "--connect", "tcp/127.0.0.1:9"]) == 2
    err = [l for l in capfd.readouterr().err.splitlines() if l.strip()]
    assert len(err) == 1 and err[0].startswith("dess: error:") and msg in err[0], err


def test_links_set_unreachable_endpoint(capfd):
    from dess.cli import main
    port = free_port()
    assert main(["links", "set", "5-4", "--drop", "0.3", "--run", "r", "--connect",
                 f"tcp/127.0.0.1:{port}", "--connect-timeout", "0.5"]) == 2
    err = capfd.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cannot reach" in err[0]
