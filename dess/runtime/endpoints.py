"""Zenoh endpoint text: the default hub endpoint and the one parser of ``proto/host:port``
(shared by the transport and the access files, which must not import each other)."""
from __future__ import annotations

import re

from dess.config.errors import UsageError

DEFAULT_PORT = 7447
DEFAULT_ENDPOINT = f"tcp/127.0.0.1:{DEFAULT_PORT}"
MODES = ("peer", "client", "router")

_EP_RE = re.compile(
    r"^(?P<proto>tcp|udp|tls|quic|ws|unixsock-stream)/"
    r"(?P<addr>\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+):(?P<port>\d{1,5})(?P<meta>[?#].*)?$")


def parse_endpoint(ep: str) -> tuple[str, str, int]:
    """``(proto, host, port)`` of a ``proto/host:port`` endpoint; UsageError if malformed."""
    m = _EP_RE.match(str(ep).strip())
    if not m or not 0 <= int(m["port"]) <= 65535:
        raise UsageError(f"bad Zenoh endpoint {ep!r}: expected e.g. tcp/127.0.0.1:7447")
    host = m["addr"].strip("[]")
    return m["proto"], host, int(m["port"])
