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
