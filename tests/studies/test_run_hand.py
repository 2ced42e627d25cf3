"""A run launched by hand with access control (issue 20): the plant is a client of ``dess
router``, which holds the ACL; the plant's summary says what the hub enforced (before:
``acl: false``, from the plant's own client file). Real processes."""
from __future__ import annotations

import json
import subprocess
import sys
import time

from dess.runtime.transport import free_port
from helpers import popen_dess as _dess, subprocess_env


def test_hand_launched_summary_says_the_hub_enforced_acl(tmp_path):
    ep = f"tcp/127.0.0.1:{free_port()}"
    a = tmp_path / "access"
    r = subprocess.run([sys.executable, "-m", "dess.cli", "access", "init", "--run", "hand2",
                        "--out", a, "--connect", ep, "--listen", ep], cwd=tmp_path,
                       env=subprocess_env(), capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    router = _dess("router", "--access", a / "hub.json5", "--ready-file", tmp_path / "r.ready",
                   cwd=tmp_path)
    procs = [router]
    try:
        t_end = time.monotonic() + 30
        while not (tmp_path / "r.ready").exists():
            assert router.poll() is None and time.monotonic() < t_end, router.communicate()
            time.sleep(0.05)
        plant = _dess("plant", "--tf", "1", "--run", "hand2", "--access", a / "plant.json5",
                      "--out", tmp_path / "out", "--no-fig", "--json", cwd=tmp_path)
        procs.append(plant)
        procs += [_dess("agent", "--id", i, "--run", "hand2", "--access",
                        a / f"agent-{i}.json5", "--quiet", cwd=tmp_path) for i in range(1, 11)]
        out, err = plant.communicate(timeout=120)
        assert plant.returncode == 0, err
        sec = json.loads(out)["security"]
        assert sec["acl"] is True and sec["enforced_by"] == "the hub", sec
        assert sec["hub_security"]["hub"] == "dess router" and sec["hub_auth"] is True
        assert sec["user"] == "plant" and sec["insecure"] is False
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
            p.communicate()


_PLAIN_HUB = """
import sys, time, zenoh
from dess.runtime.access import load_access
s = zenoh.open(load_access(sys.argv[1]))      # the same ACL, but no dess router: it answers nothing
open(sys.argv[2], "w").write("up")
time.sleep(float(sys.argv[3]))
s.close()
"""


def test_hand_launched_plant_whose_hub_is_not_a_dess_router_says_not_known(tmp_path):
    """A plant (and recorder) whose hub is a plain Zenoh router with the run's ACL: the summary
    says the hub's ACL and refusals are not known, and why, and so do the log's end record and
    ``dess report`` (before: ``acl: null``, ``acl_drops: null``, nothing in the log)."""
    ep = f"tcp/127.0.0.1:{free_port()}"
    a = tmp_path / "access"
    r = subprocess.run([sys.executable, "-m", "dess.cli", "access", "init", "--run", "hand3",
                        "--out", a, "--connect", ep, "--listen", ep], cwd=tmp_path,
                       env=subprocess_env(), capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    hub = subprocess.Popen([sys.executable, "-c", _PLAIN_HUB, str(a / "hub.json5"),
                            str(tmp_path / "hub.up"), "120"], cwd=tmp_path, env=subprocess_env(),
                           stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    procs = [hub]
    try:
        t_end = time.monotonic() + 30
        while not (tmp_path / "hub.up").exists():
            assert hub.poll() is None and time.monotonic() < t_end, hub.communicate()
            time.sleep(0.05)
        log = tmp_path / "out" / "run.mcap"
        rec = _dess("record", "--run", "hand3", "--access", a / "recorder.json5", "--out", log,
                    "--ready-file", tmp_path / "rec.ready", cwd=tmp_path)
        procs.append(rec)
        while not (tmp_path / "rec.ready").exists():
            assert rec.poll() is None and time.monotonic() < t_end, rec.communicate()
            time.sleep(0.05)
        plant = _dess("plant", "--tf", "1", "--run", "hand3", "--access", a / "plant.json5",
                      "--out", tmp_path / "out", "--no-fig", "--json", "--wait-recorder", cwd=tmp_path)
        procs.append(plant)
        procs += [_dess("agent", "--id", i, "--run", "hand3", "--access",
                        a / f"agent-{i}.json5", "--quiet", cwd=tmp_path) for i in range(1, 11)]
        out, err = plant.communicate(timeout=120)
        assert plant.returncode == 0, err
        rec.communicate(timeout=30)
        s = json.loads(out)
        why = "hub not a dess router: not known"
        assert s["security"]["acl"] == why and s["security"]["enforced_by"].startswith("the hub ("), s["security"]
        assert s["acl_drops"]["counted"] is False and s["acl_drops"]["why"].startswith(why), s["acl_drops"]
        from dess.log.reader import read_log
        end = read_log(log).metadata["dess.recording.end"]
        assert json.loads(end["access"]) == s["acl_drops"]
        r = subprocess.run([sys.executable, "-m", "dess.cli", "report", str(log), "--no-fig"],
                           cwd=tmp_path, env=subprocess_env(), capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, r.stderr
        assert f"hub's refusals: {why}" in r.stdout, r.stdout
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
            p.communicate()
