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
