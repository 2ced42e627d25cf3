"""Several machines, on loopback with real sessions: the access files of ``dess access init``
work from another folder (their paths are relative to the file); a client that cannot reach
its hub says why (nothing listening, the hub's certificate lacks the name connected to, another
run's CA, its own certificate refused, a missing certificate file, refused credentials); the
options that made a broken folder are refused (one line, exit 2); the router logs each refused
client; an agent whose hub link is gone says so, not "plant gone"."""
from __future__ import annotations

import copy
import json
import shutil
import subprocess
import sys
import time
import types

import pytest

from dess.cli import main
from dess.config.errors import UsageError
from dess.runtime import access
from dess.runtime.transport import TransportOptions, close_session, free_port, open_session
from helpers import DessProcess

RUN = "hosts1"


def _init(d, *args) -> int:
    return main(["access", "init", "--run", RUN, "--agents", "2", "--out", str(d), *args])


@pytest.fixture(scope="module")
def folders(tmp_path_factory):
    """A TLS access folder copied to another path (as onto another host), its hub listening on
    0.0.0.0 (so 127.0.0.2 reaches it under a name its certificate lacks), and another run's."""
    d = tmp_path_factory.mktemp("hosts")
    port = free_port()
    ep = f"tls/127.0.0.1:{port}"
    assert _init(d / "made", "--tls", "--connect", ep, "--listen", f"tls/0.0.0.0:{port}") == 0
    assert _init(d / "other", "--tls", "--connect", ep, "--listen", ep) == 0
    shutil.copytree(d / "made", d / "moved")
    shutil.rmtree(d / "made")                    # nothing may point back at the first place
    hub = TransportOptions(access=str(d / "moved" / "hub.json5")).open()
    yield d / "moved", d / "other", port
    close_session(hub)


def _client(d, name, change=None, timeout_s=1.0):
    """Open agent-1's session from a copy of its file in ``d``, changed by ``change(conf)``."""
    c = json.loads((d / "agent-1.json5").read_text())
    if change:
        change(c)
    p = d / f"{name}.json5"
    p.write_text(json.dumps(c))
    return TransportOptions(access=str(p), timeout_s=timeout_s).open()


def test_paths_relative_to_the_file(folders):
    d, _o, _p = folders
    c = json.loads((d / "agent-1.json5").read_text())
    assert c["transport"]["link"]["tls"]["root_ca_certificate"] == "tls/ca.pem"
    h = json.loads((d / "hub.json5").read_text())
    assert h["transport"]["auth"]["usrpwd"]["dictionary_file"] == "users.txt"
    s = _client(d, "good")                       # the moved folder: hub and client work
    close_session(s)
    # dess run's own folder (read in place) keeps absolute paths
    paths = access.write_access_dir(d.parent / "inplace", RUN, [1], {1: []},
                                    ["tcp/127.0.0.1:1"], ["tcp/127.0.0.1:1"])
    dic = json.loads(paths["hub"].read_text())["transport"]["auth"]["usrpwd"]["dictionary_file"]
    assert dic == str((d.parent / "inplace" / "users.txt").resolve())


def _tls(**kw):
    return lambda c: c["transport"]["link"]["tls"].update(**kw)


def test_each_failure_says_which(folders):
    d, other, port = folders
    cases = {
        "password": (lambda c: c["transport"]["auth"]["usrpwd"].update(password="nope"),
                     "refuses these credentials (user 'agent-1'"),
        "name": (lambda c: c["connect"].update(endpoints=[f"tls/127.0.0.2:{port}"]),
                 "certificate does not name 127.0.0.2"),
        "hub CA": (_tls(root_ca_certificate=str(other / "tls" / "ca.pem")),
                   "not signed by this run's CA"),
        "client cert": (_tls(connect_certificate=str(other / "tls" / "agent-1.pem"),
                             connect_private_key=str(other / "tls" / "agent-1.key")),
                        "refuses this identity's certificate"),
        "nothing": (lambda c: c["connect"].update(endpoints=[f"tls/127.0.0.1:{free_port()}"]),
                    "nothing listens at 127.0.0.1:"),
    }
    for name, (change, said) in cases.items():
        with pytest.raises(UsageError, match="cannot reach") as e:
            _client(d, name, change)
        assert said in str(e.value), (name, str(e.value))
    with pytest.raises(UsageError) as e:          # before any connection is tried
        _client(d, "missing", _tls(connect_certificate="tls/agent-9.pem"))
    assert "connect_certificate tls/agent-9.pem (relative to the file's folder): no such file" \
        in str(e.value) and str(d / "tls" / "agent-9.pem") in str(e.value)


@pytest.mark.parametrize("args, said", [
    (["--tls", "--tls-host", "10.77.0.1:7447"], "not a host name or an IP address (without the port)"),
    (["--tls", "--tls-host", "bad host!"], "'bad host!' is not a host name or an IP address"),
    (["--connect", "tls/127.0.0.1:7447"], "tls/ endpoints need --tls"),
    (["--listen", "tls/0.0.0.0:7447"], "tls/ endpoints need --tls"),
])
def test_init_refuses_a_broken_folder(tmp_path, capsys, args, said):
    assert _init(tmp_path / "x", *args) == 2
    err = capsys.readouterr().err
    assert said in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "x").exists()


def test_init_takes_host_names_and_addresses(tmp_path):
    assert _init(tmp_path / "x", "--tls", "--tls-host", "hub-1.lan", "--tls-host", "[::1]") == 0
    x509 = pytest.importorskip("cryptography.x509")
    hub = x509.load_pem_x509_certificate((tmp_path / "x" / "tls" / "hub.pem").read_bytes())
    san = hub.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert "hub-1.lan" in san.get_values_for_type(x509.DNSName)
    assert "::1" in [str(i) for i in san.get_values_for_type(x509.IPAddress)]


def test_router_logs_refused_clients(tmp_path):
    ep = f"tcp/127.0.0.1:{free_port()}"
    assert _init(tmp_path / "a", "--connect", ep, "--listen", ep) == 0
    r = DessProcess(tmp_path, "router", "--access", tmp_path / "a" / "hub.json5",
                    "--duration", "20")
    try:
        r.wait_for("dess router: listening on")
        for user, pw in (("agent-1", "nope"), ("nobody", "x")):
            c = json.loads((tmp_path / "a" / "agent-1.json5").read_text())
            c["transport"]["auth"]["usrpwd"].update(user=user, password=pw)
            (tmp_path / f"{user}.json5").write_text(json.dumps(c))
            with pytest.raises(UsageError, match="refuses these credentials"):   # 2 s: room for
                # the handshake on a loaded host (the hub logs only a refused OpenSyn)
                TransportOptions(access=str(tmp_path / f"{user}.json5"), timeout_s=2.0).open()
        r.wait_for(r"refused a client from 127\.0\.0\.1:\d+: Invalid password", timeout=10)
        r.wait_for(r"refused a client from 127\.0\.0\.1:\d+: Invalid user", timeout=10)
    finally:
        r.proc.terminate()
        r.finish(timeout=30)


def test_agent_says_the_hub_is_gone():
    """The plant's token withdrawn because the link to the hub went (the hub's process killed,
    as a cut host sees it) is not "plant gone"; a plant leaving a live hub is, and so is the
    end of a complete run (in dess run the plant is the hub)."""
    from agents.agent import Agent
    ep = f"tcp/127.0.0.1:{free_port()}"
    hub = subprocess.Popen([sys.executable, "-m", "dess.cli", "router", "--insecure",
                            "--listen", ep], stderr=subprocess.PIPE, text=True)
    try:
        hub.stderr.readline()                        # "listening on ..."
        s = open_session("client", [ep], [], timeout_s=5.0, lease_ms=1000)
        me = types.SimpleNamespace(session=s, last_k=3, n_steps=300, opts=types.SimpleNamespace(
            transport=TransportOptions(connect=(ep,))))
        assert Agent._gone_why(me).startswith("plant gone (its token withdrawn; the hub still")
        assert Agent._gone_why(types.SimpleNamespace(**{**vars(me), "last_k": 299})) == "plant gone"
        hub.kill()
        t_end = time.monotonic() + 5
        while list(s.info.routers_zid()) and time.monotonic() < t_end:
            time.sleep(0.05)
        assert Agent._gone_why(me) == (f"no hub reachable: lost the link to {ep} (this host cut "
                                       f"off, or the hub - the plant, in dess run - stopped)")
        me.last_k = 299                              # after the last step: the normal end
        assert Agent._gone_why(me) == "plant gone"
        close_session(s)
    finally:
        hub.kill()
        hub.wait()


def test_hub_log_lines(capsys):
    """Zenoh 1.10.2's own lines (as measured at a hub) become one line per refused client."""
    from dess.runtime.hub_log import Refusals
    r = Refusals("dess plant")
    t = "2026-12-21T12:31:18.07Z DEBUG acc-0 ThreadId(05) "
    for line in (
            t + "zenoh_link_tls::unicast: Accepted TLS connection on 127.0.0.1:17472: 127.0.0.1:39782. "
                "Common Name: agent-1.",
            t + "zenoh_transport::unicast::establishment::accept: UsrPwd extension - Recv OpenSyn. "
                "Invalid password. at /root/.cargo/git/x/usrpwd.rs:424.",
            t + "zenoh_link_tcp::unicast: Accepted TCP connection on 127.0.0.1:17471: 127.0.0.1:59322",
            t + "zenoh_transport::unicast::establishment::accept: New transport link accepted from a to b",
            t.replace("DEBUG", " WARN") + "zenoh_link_tls::unicast: invalid peer certificate: BadSignature. "
                                          "Hint: increase the system open file limit.",
            t.replace("DEBUG", " WARN") + "zenoh_link_tls::unicast: received fatal alert: BadCertificate",
            t + "zenoh_link_tcp::unicast: Accepted TCP connection on 127.0.0.1:17491: 127.0.0.1:34904",
            t + "zenoh_transport::unicast::establishment::accept: Read error on TCP link 127.0.0.1:17491 "
                "=> 127.0.0.1:34904: early eof"):
        r.feed(line.encode())
    assert r.lines == [
        "dess plant: refused a client from 127.0.0.1:39782 (certificate agent-1): Invalid password",
        "dess plant: refused a client (TLS handshake): invalid peer certificate: BadSignature",
        "dess plant: a client refused the hub's certificate (received fatal alert: BadCertificate): it "
        "trusts another CA, or connected to a name the certificate lacks",
        "dess plant: refused a client from 127.0.0.1:34904: closed the connection before the handshake "
        "(a port probe?)"]
    assert capsys.readouterr().err.splitlines() == r.lines


def test_one_reader_of_zenoh_log_for_both(tmp_path, monkeypatch, capsys):
    """Refusals and AclDenials read the hub's Zenoh log through one pipe and one thread: each
    gets every line, the ACL's allowed decisions reach Python only just before another line, a line neither takes goes
    on to the real output; stop() ends the thread (nothing left to take the GIL at exit)."""
    import os
    import threading
    from dess.runtime.acl_log import AclDenials
    from dess.runtime.hub_log import Refusals
    from dess.runtime.zenoh_log import ZenohLog
    monkeypatch.delenv("RUST_LOG", raising=False)
    real = tmp_path / "stdout"
    with open(real, "wb") as f:
        fd = os.dup(f.fileno())                          # Zenoh's "fd 1" in this test
    log = ZenohLog(fd)
    ref, acl = Refusals("dess plant"), AclDenials()
    log.add(ref, "zenoh_link_tcp::unicast=debug", init_log=False)
    log.add(acl, "zenoh::net::routing::interceptor=trace", init_log=False)
    assert os.environ["RUST_LOG"] == ("zenoh_link_tcp::unicast=debug,"
                                      "zenoh::net::routing::interceptor=trace")
    assert [t.name for t in threading.enumerate()].count("zenoh-log") == 1
    t = "2026-12-21T12:31:18.07Z DEBUG acc-0 ThreadId(05) "
    lines = [
        t + "zenoh_link_tcp::unicast: Accepted TCP connection on 127.0.0.1:17471: 127.0.0.1:59322",
        t + "zenoh_transport::unicast::establishment::accept: UsrPwd extension - Recv OpenSyn. "
            "Invalid password. at /root/.cargo/git/x/usrpwd.rs:424.",
        t + "zenoh::net::routing::interceptor::access_control: 0a1b on Interface(lo)+Username("
            "agent-1)+Transport(Tcp)+0a1b is authorized to Put (ingress) on dess/r/agent/1/setpoint",
        "a user's own RUST_LOG line"]
    allowed = lines[2]                       # the bulk: allowed decisions with no line after them
    os.write(fd, "".join(l + "\n" for l in lines + [allowed] * 12).encode())
    th = log._thread
    log.stop()
    assert not th.is_alive()
    assert ref.lines == ["dess plant: refused a client from 127.0.0.1:59322: Invalid password"]
    assert acl.refused_by == {"Recv OpenSyn. Invalid password.": 1}
    assert acl.lines == 4       # the 12 allowed decisions at the end filtered; the one before another
                                # line kept (grep -B: the decision before a size or rate drop)
    assert real.read_bytes() == b"a user's own RUST_LOG line\n"
    os.write(fd, b"after the stop\n")                     # Zenoh's later lines go nowhere
    os.close(fd)
    assert real.read_bytes() == b"a user's own RUST_LOG line\n"


def test_zenoh_log_reader_sleeps_while_nothing_is_written(tmp_path, monkeypatch):
    """The reader of the hub's Zenoh log waits on the pipe while Zenoh writes nothing (the
    default counts: no line in a run without drops), instead of waking every BATCH_S (50 times
    a second, each time taking the GIL from the plant's loop); a line still reaches its reader."""
    import os
    import time
    from dess.runtime.zenoh_log import ZenohLog
    monkeypatch.delenv("RUST_LOG", raising=False)
    with open(tmp_path / "stdout", "wb") as f:
        fd = os.dup(f.fileno())
    got = []

    class Reader:
        def feed(self, line):
            got.append(line)
            return True
    log = ZenohLog(fd)
    log.add(Reader(), "zenoh_link_tcp::unicast=debug", init_log=False)
    tid = log._thread.native_id

    def switches():
        for row in open(f"/proc/self/task/{tid}/status"):
            if row.startswith("voluntary_ctxt_switches"):
                return int(row.split()[1])
    time.sleep(0.1)
    n0 = switches()
    time.sleep(0.5)
    idle = switches() - n0
    os.write(fd, b"a line\n")
    t_end = time.monotonic() + 2
    while not got and time.monotonic() < t_end:
        time.sleep(0.01)
    log.stop()
    os.close(fd)
    assert idle <= 2, idle                  # before: 25 wake-ups in the 0.5 s
    assert got == [b"a line"]
