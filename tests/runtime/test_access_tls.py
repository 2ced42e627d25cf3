"""TLS for multi-host runs, on loopback: ``dess access init --tls`` writes a per-run CA, the
hub's certificate and one client certificate per identity; a client with the run's CA and its
own certificate connects and its messages go through, while a client with another CA, without
a client certificate, with a certificate of another CA, or over plain tcp is refused; a valid
certificate of another identity does not match the ACL (username and certificate name must
both be the identity's). The certificates from the openssl command work the same."""
from __future__ import annotations

import copy
import json
import stat
import subprocess
import sys
import time

import pytest

from dess.runtime import access, certs, wire
from dess.runtime.transport import TransportOptions, close_session, free_port
from helpers import subprocess_env

RUN = "tls1"


def _init(d, ep, *extra):
    r = subprocess.run([sys.executable, "-m", "dess.cli", "access", "init", "--tls", "--run", RUN,
                        "--agents", "3", "--out", str(d), "--connect", ep, "--listen", ep,
                        *extra], env=subprocess_env(), capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    return r


def _open(conf: dict, base=None):
    """A session from a client configuration (dict; its relative paths against ``base``, as
    :func:`access.load_access` does); None if the hub refuses it."""
    import zenoh
    c = copy.deepcopy(conf)
    c["connect"].update({"timeout_ms": 800, "exit_on_failure": True})
    for k, v in c["transport"].get("link", {}).get("tls", {}).items():
        if base is not None and isinstance(v, str) and v.startswith("tls/"):
            c["transport"]["link"]["tls"][k] = str(base / v)
    try:
        return zenoh.open(zenoh.Config.from_json5(json.dumps(c)))
    except zenoh.ZError:
        return None


def _hub(d):
    h = TransportOptions(access=str(d / "hub.json5")).open()
    got = []
    sub = h.declare_subscriber(f"dess/{RUN}/**", lambda s: got.append(str(s.key_expr)))
    return h, sub, got


def _delivered(session, key, got, timeout=3.0) -> bool:
    """Does a put of ``session`` on ``key`` reach the hub?"""
    got.clear()
    time.sleep(0.2)                     # the hub's subscriber declared to the new session
    session.put(key, b"x")
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end and key not in got:
        time.sleep(0.02)
    return key in got


@pytest.fixture(scope="module")
def run_dirs(tmp_path_factory):
    d = tmp_path_factory.mktemp("tls")
    ep = f"tls/127.0.0.1:{free_port()}"
    _init(d / "a", ep)
    _init(d / "other", ep)              # another run: another CA, other certificates
    return d / "a", d / "other", ep


def test_files(run_dirs):
    a, _o, ep = run_dirs
    tls = a / "tls"
    names = {p.name for p in tls.iterdir()}
    assert {"ca.pem", "hub.pem", "hub.key", "agent-1.pem", "agent-1.key", "plant.pem",
            "links.pem", "recorder.key"} <= names
    assert "ca.key" not in names                      # nobody can sign more for this run
    assert stat.S_IMODE(tls.stat().st_mode) == 0o700
    assert all(stat.S_IMODE(p.stat().st_mode) == 0o600 for p in tls.iterdir())
    c = json.loads((a / "agent-1.json5").read_text())
    assert c["connect"]["endpoints"] == [ep]
    t = c["transport"]["link"]["tls"]
    assert t["root_ca_certificate"] == "tls/ca.pem" and t["enable_mtls"]   # the file's folder
    h = json.loads((a / "hub.json5").read_text())
    assert h["transport"]["link"]["tls"]["listen_certificate"].endswith("hub.pem")
    subj = {s["id"]: s for s in h["access_control"]["subjects"]}
    assert subj["agent-1"] == {"id": "agent-1", "usernames": ["agent-1"],
                               "cert_common_names": ["agent-1"]}
    x509 = pytest.importorskip("cryptography.x509")    # (or openssl makes them)
    hub = x509.load_pem_x509_certificate((tls / "hub.pem").read_bytes())
    san = hub.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert "localhost" in san.get_values_for_type(x509.DNSName)
    a1 = x509.load_pem_x509_certificate((tls / "agent-1.pem").read_bytes())
    assert a1.subject.rfc4514_string() == "CN=agent-1"
    assert TransportOptions(access=str(a / "hub.json5")).security["mtls"] is True


def test_right_ca_connects_others_refused(run_dirs):
    a, other, ep = run_dirs
    h, sub, got = _hub(a)
    try:
        good = json.loads((a / "agent-1.json5").read_text())
        s = _open(good, a)
        assert s is not None and _delivered(s, wire.setpoint_key(RUN, 1), got)
        close_session(s)
        bad = {}
        c = copy.deepcopy(good)                     # the hub's certificate is not of this CA
        c["transport"]["link"]["tls"]["root_ca_certificate"] = str(other / "tls" / "ca.pem")
        bad["wrong CA"] = c
        c = copy.deepcopy(good)                     # no client certificate (mutual TLS)
        del c["transport"]["link"]["tls"]["connect_certificate"]
        del c["transport"]["link"]["tls"]["connect_private_key"]
        bad["no client certificate"] = c
        c = copy.deepcopy(good)                     # a client certificate of another CA
        c["transport"]["link"]["tls"].update(
            connect_certificate=str(other / "tls" / "agent-1.pem"),
            connect_private_key=str(other / "tls" / "agent-1.key"))
        bad["client certificate of another CA"] = c
        c = copy.deepcopy(good)                     # the right credentials over plain tcp
        c["connect"]["endpoints"] = [ep.replace("tls/", "tcp/")]
        bad["plain tcp"] = c
        for what, conf in bad.items():
            assert _open(conf, a) is None, what
        # agent 1's user/password with agent 2's (valid) certificate: the session opens,
        # the ACL matches neither identity (username and certificate name must agree)
        c = copy.deepcopy(good)
        c["transport"]["link"]["tls"].update(
            connect_certificate=str(a / "tls" / "agent-2.pem"),
            connect_private_key=str(a / "tls" / "agent-2.key"))
        s = _open(c, a)
        assert s is not None
        assert not _delivered(s, wire.setpoint_key(RUN, 1), got, timeout=0.5)
        assert not _delivered(s, wire.setpoint_key(RUN, 2), got, timeout=0.5)
        close_session(s)
    finally:
        sub.undeclare()
        close_session(h)


def test_certificates_from_openssl(tmp_path, monkeypatch):
    """Without the cryptography package: the openssl command's certificates work the same."""
    import shutil
    if shutil.which("openssl") is None:
        pytest.skip("no openssl command")

    def missing(*a, **k):
        raise ImportError("cryptography")
    monkeypatch.setattr(certs, "_with_cryptography", missing)
    ep = f"tls/127.0.0.1:{free_port()}"
    paths = access.write_access_dir(tmp_path / "a", RUN, [1], {1: []}, [ep], [ep], tls=True)
    h, sub, got = _hub(tmp_path / "a")
    try:
        s = _open(json.loads(paths["agent-1"].read_text()))
        assert s is not None and _delivered(s, wire.setpoint_key(RUN, 1), got)
        close_session(s)
    finally:
        sub.undeclare()
        close_session(h)
    x509 = pytest.importorskip("cryptography.x509")    # (or openssl makes them)
    a1 = x509.load_pem_x509_certificate((tmp_path / "a" / "tls" / "agent-1.pem").read_bytes())
    assert a1.subject.rfc4514_string() == "CN=agent-1"


def test_tls_options_checked(tmp_path):
    def init(*args):
        return subprocess.run([sys.executable, "-m", "dess.cli", "access", "init", "--run", RUN,
                               "--out", str(tmp_path / "x"), *args], env=subprocess_env(),
                              capture_output=True, text=True, timeout=60)
    for args, msg in ((["--tls", "--connect", "tcp/127.0.0.1:7447"], "tls/HOST:PORT"),
                      (["--tls-host", "h1"], "--tls-host needs --tls")):
        r = init(*args)
        assert r.returncode == 2 and msg in r.stderr and "Traceback" not in r.stderr, r.stderr
        assert not (tmp_path / "x").exists()
    r = init("--tls", "--tls-host", "plant.example", "--tls-host", "10.0.0.5")
    assert r.returncode == 0, r.stderr
    x509 = pytest.importorskip("cryptography.x509")    # (or openssl makes them)
    hub = x509.load_pem_x509_certificate((tmp_path / "x" / "tls" / "hub.pem").read_bytes())
    san = hub.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert "plant.example" in san.get_values_for_type(x509.DNSName)
    assert [str(i) for i in san.get_values_for_type(x509.IPAddress)] == ["10.0.0.5", "127.0.0.1"]
    c = json.loads((tmp_path / "x" / "agent-1.json5").read_text())
    assert c["connect"]["endpoints"] == ["tls/127.0.0.1:7447"]     # the TLS default
