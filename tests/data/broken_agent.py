#!/usr/bin/env python3
"""A deliberately broken external agent (zenoh + msgpack, nothing of dess) for the tests of
``dess agent-check``: it answers every own meas(k) with P_s = 0, and breaks one rule of
docs/protocol.md, chosen by ``--fault``:

  type      P_s sent as a string               no-used   the setpoint has no used map
  step      tagged k + 1 instead of k           key       published on .../agent/<i>/setpoints
  late      answers 0.3 s after meas(k)         token     never declares its liveliness token
"""
import argparse
import json
import queue
import threading
import time

import msgpack
import zenoh

p = argparse.ArgumentParser()
p.add_argument("--id", type=int, required=True)
p.add_argument("--run", required=True)
p.add_argument("--connect", required=True)
p.add_argument("--fault", required=True,
               choices=("type", "no-used", "step", "key", "late", "token"))
a = p.parse_args()
conf = zenoh.Config()
conf.insert_json5("mode", '"client"')
conf.insert_json5("connect/endpoints", json.dumps([a.connect]))
conf.insert_json5("scouting/multicast/enabled", "false")
for _ in range(100):
    try:
        s = zenoh.open(conf)
        break
    except zenoh.ZError:
        time.sleep(0.1)
q = queue.SimpleQueue()
sub = s.declare_subscriber(f"dess/{a.run}/gen/{a.id}/meas", q.put)
gone = threading.Event()
seen = threading.Event()


def on_plant(smp):
    if smp.kind == zenoh.SampleKind.PUT:
        seen.set()
    elif seen.is_set():
        gone.set()


live = s.liveliness().declare_subscriber(f"dess/{a.run}/alive/plant", on_plant, history=True)
key = f"dess/{a.run}/agent/{a.id}/setpoint" + ("s" if a.fault == "key" else "")
pub = s.declare_publisher(key)
token = None if a.fault == "token" else s.liveliness().declare_token(
    f"dess/{a.run}/alive/agent/{a.id}")
t_end = time.monotonic() + 30
while not gone.is_set() and time.monotonic() < t_end:
    try:
        m = msgpack.unpackb(q.get(timeout=0.1).payload.to_bytes())
    except queue.Empty:
        continue
    if a.fault == "late":
        time.sleep(0.3)
    sp = {"v": 1, "run": a.run, "k": m["k"] + (a.fault == "step"), "t": m["t"], "i": a.id,
          "P_s": "0.0" if a.fault == "type" else 0.0, "saturated": False,
          "used": {str(a.id): m["k"]}}
    if a.fault == "no-used":
        del sp["used"]
    pub.put(msgpack.packb(sp))
threading.Thread(target=s.close, daemon=True).start()
time.sleep(0.1)
