"""A minimal Foxglove WebSocket protocol client (subprotocol ``foxglove.sdk.v1``, as foxglove-sdk
serves it) for the tests, on the `websockets` library: it subscribes to every advertised channel
(or those a filter picks) and collects the messages. JSON channels are decoded; others are kept
as bytes.

Protocol (docs.foxglove.dev, ws-protocol): text frames are JSON control messages (serverInfo,
advertise, unadvertise, status); a binary frame starting with opcode 0x01 is message data:
uint32 LE subscription id, uint64 LE log time (ns), then the payload.
"""
from __future__ import annotations

import json
import struct
import threading
import time

from websockets.sync.client import connect

SUBPROTOCOL = "foxglove.sdk.v1"


class FoxgloveClient:
    def __init__(self, url: str, want=lambda topic: True, read: bool = True, open_timeout: float = 10.0):
        self.url, self.want, self.read = url, want, read
        self.ws = connect(url, subprotocols=[SUBPROTOCOL], open_timeout=open_timeout,
                          max_size=None)
        self.channels: dict[int, dict] = {}           # channel id -> advertised channel
        self.subs: dict[int, int] = {}                # subscription id -> channel id
        self.messages: list[tuple[str, int, object]] = []   # (topic, log_time_ns, value)
        self.server_info: dict | None = None
        self.closed = threading.Event()
        self.lock = threading.Lock()
        self._next = 1
        self.thread = threading.Thread(target=self._loop, daemon=True)
        if read:
            self.thread.start()

    @property
    def subprotocol(self) -> str | None:
        return self.ws.subprotocol

    def _loop(self):
        try:
            for frame in self.ws:
                if isinstance(frame, str):
                    self._control(json.loads(frame))
                elif frame and frame[0] == 0x01:
                    sub, ns = struct.unpack_from("<IQ", frame, 1)
                    payload = bytes(frame[13:])
                    ch = self.channels.get(self.subs.get(sub))
                    if ch is None:
                        continue
                    val = json.loads(payload) if ch.get("encoding") == "json" else payload
                    with self.lock:
                        self.messages.append((ch["topic"], ns, val))
        except Exception:           # noqa: BLE001 - the server went away
            pass
        finally:
            self.closed.set()

    def _control(self, msg: dict):
        op = msg.get("op")
        if op == "serverInfo":
            self.server_info = msg
        elif op == "advertise":
            subs = []
            for ch in msg.get("channels", []):
                self.channels[ch["id"]] = ch
                if self.want(ch["topic"]):
                    sid = self._next
                    self._next += 1
                    self.subs[sid] = ch["id"]
                    subs.append({"id": sid, "channelId": ch["id"]})
            if subs:
                self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def topic(self, topic: str) -> list[tuple[int, object]]:
        with self.lock:
            return [(ns, v) for t, ns, v in self.messages if t == topic]

    def wait_for(self, cond, timeout: float) -> bool:
        t_end = time.monotonic() + timeout
        while time.monotonic() < t_end:
            if cond(self):
                return True
            time.sleep(0.05)
        return cond(self)

    def close(self):
        try:
            self.ws.close()
        except Exception:           # noqa: BLE001
            pass
