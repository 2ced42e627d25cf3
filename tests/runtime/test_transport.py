"""dess.runtime.transport: explicit endpoints only, scouting off, clear one-line errors."""
import json
import time

import pytest

from dess.config.errors import UsageError
from dess.runtime.transport import free_port, make_config, open_session, parse_endpoint, port_in_use


def test_parse_endpoint():
    assert parse_endpoint("tcp/127.0.0.1:7447") == ("tcp", "127.0.0.1", 7447)
    assert parse_endpoint("tcp/router:7447") == ("tcp", "router", 7447)
    assert parse_endpoint("tcp/[::1]:7447") == ("tcp", "::1", 7447)
    for bad in ["", "127.0.0.1:7447", "tcp/127.0.0.1", "tcp/x:70000", "http/x:1", "tcp/:1"]:
        with pytest.raises(UsageError, match="endpoint"):
            parse_endpoint(bad)


def test_config_has_no_scouting_and_explicit_endpoints():
    c = make_config("client", ["tcp/127.0.0.1:1234"], [])
    assert json.loads(c.get_json("mode")) == "client"
    assert json.loads(c.get_json("scouting/multicast/enabled")) is False
    assert json.loads(c.get_json("scouting/gossip/enabled")) is False
    assert json.loads(c.get_json("connect/endpoints")) == ["tcp/127.0.0.1:1234"]
    assert json.loads(c.get_json("listen/endpoints")) == []
    with pytest.raises(UsageError):
        make_config("server")


def test_router_and_client_talk_and_port_in_use():
    import zenoh
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    r = open_session("router", [], [ep])
    try:
        assert port_in_use("127.0.0.1", port)
        with pytest.raises(UsageError, match="in use"):
            open_session("router", [], [ep])
        c = open_session("client", [ep], [])
        got = []
        sub = r.declare_subscriber("zc/x", zenoh.handlers.Callback(got.append, indirect=False))
        time.sleep(0.2)
        c.put("zc/x", b"hi")
        t = time.monotonic()
        while not got and time.monotonic() - t < 3:
            time.sleep(0.01)
        assert got and got[0].payload.to_bytes() == b"hi"
        sub.undeclare()
        c.close()
    finally:
        r.close()


def test_unreachable_is_fast_usage_error():
    port = free_port()
    t = time.monotonic()
    with pytest.raises(UsageError, match="cannot reach"):
        open_session("client", [f"tcp/127.0.0.1:{port}"], [], timeout_s=0.5)
    assert time.monotonic() - t < 5
    with pytest.raises(UsageError, match="needs --connect"):
        open_session("client", [], [])


_HUB_CLOSING = r"""
import atexit, os, signal, subprocess, sys, threading
from dess.runtime.process import end_process
from dess.runtime.transport import close_session, closes_pending, free_port, open_session, stream_qos
ep = f"tcp/127.0.0.1:{free_port()}"
hub = open_session("router", [], [ep])
client = subprocess.Popen([sys.executable, "-c",
    "import time; from dess.runtime.transport import open_session; "
    f"s = open_session('client', [{ep!r}], []); s.declare_subscriber('x/**', lambda s: None); "
    "print('up', flush=True); time.sleep(60)"], stdout=subprocess.PIPE)
client.stdout.readline()
os.kill(client.pid, signal.SIGSTOP)             # a client that does not answer (dess run's launcher)
pub = hub.declare_publisher("x/y", **stream_qos())
for _ in range(100):                            # what the hub still has to send it
    pub.put(b"z" * 20000)
close_session(hub, 0.05)
sys.stderr.write(f"close under way: {closes_pending(0)}\n")
os.kill(client.pid, signal.SIGCONT)             # the close now ends, as the interpreter would finalise
client.kill()
atexit.register(lambda: print("exit handlers ran", flush=True))
sys.exit(end_process(3))
"""


def test_process_end_waits_out_a_session_close():
    """A hub whose close is still under way when its process ends (close_session gave up on a
    SIGSTOPped client) ends with its own exit code, exit handlers run. Before: the close's
    thread took the GIL back while the interpreter finalised and the process aborted
    ("FATAL: exception not rethrown", SIGABRT: 9 of 10 runs of this script without
    end_process whose close was still under way; the plant of
    test_launcher_sigstop_adds_no_false_entries: 1 run in 8 alone)."""
    import subprocess
    import sys
    for _ in range(4):        # until a run whose close outlives close_session's wait (~1 in 2)
        p = subprocess.run([sys.executable, "-c", _HUB_CLOSING], capture_output=True,
                           text=True, timeout=60)
        assert p.returncode == 3 and "FATAL" not in p.stderr, (p.returncode, p.stderr)
        assert p.stdout.splitlines() == ["exit handlers ran"]
        if "close under way: True" in p.stderr:
            return
    pytest.skip("the hub's close ended within close_session's wait in every run")


def test_process_end_skips_finalisation_while_a_close_hangs():
    """The same end, deterministic: a close that never ends (a thread standing for it) costs
    the process CLOSE_GRACE_S, then it ends with its exit code, its handlers run, no waiting
    for the close."""
    import subprocess
    import sys
    code = ("import atexit, sys, threading, time\n"
            "from dess.runtime import process, transport\n"
            "th = threading.Thread(target=time.sleep, args=(60,), daemon=True)\n"
            "th.start()\n"
            "transport._CLOSING.append(th)\n"
            "atexit.register(lambda: print('exit handlers ran', flush=True))\n"
            "sys.exit(process.end_process(3))\n")
    t0 = time.monotonic()
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    from dess.runtime.process import CLOSE_GRACE_S
    assert p.returncode == 3, p.stderr
    assert p.stdout.splitlines() == ["exit handlers ran"]
    assert CLOSE_GRACE_S <= time.monotonic() - t0 < 30
