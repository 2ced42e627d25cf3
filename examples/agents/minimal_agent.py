#!/usr/bin/env python3
"""A dess agent written only against docs/protocol.md: Python with zenoh and msgpack, nothing
of dess. It is one generator's storage controller in a `dess run` (started with
``--external-agent N``) or under `dess agent-check`; the same steps port to C, C++ or Rust.

    python minimal_agent.py --id 3 --run RUN --connect tcp/127.0.0.1:7447 [--neighbours 2,10]

What it does (the section of docs/protocol.md in brackets):
  1. opens a Zenoh client session to the run's hub                          [Sessions]
  2. asks the plant for the run's configuration (gains, Ts, limits, and the
     graph: its neighbours, unless --neighbours names them)                  [config]
  3. subscribes to its own and its neighbours' measurements                  [Keys]
  4. declares its liveliness token: from now on the plant waits for it       [Liveliness]
  5. per step k: waits for meas(k) of itself and of every neighbour (at most
     200 ms), runs the scenario's control law, publishes setpoint(k) with
     the ``used`` map                                                         [Lockstep]
  6. exits when the plant's liveliness token goes away.

The control laws below are the built-in ones (coop, local, pfl, none), written out with the
same floating-point operations in the same order, so a lockstep run with this agent in place
of dess's own is bit for bit the same. Link impairments (``ctl/links``, a links file) are not
emulated: use it with ideal links.
"""
from __future__ import annotations

import argparse
import json
import math
import queue
import sys
import time

import msgpack
import zenoh

VERSION = 1                                    # wire version (docs/protocol.md, Versioning)
NEIGHBOUR_WAIT_S = 0.2


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--id", type=int, required=True, help="generator / agent id 1..N of the case")
    p.add_argument("--neighbours", default=None,
                   help="comma-separated ids whose measurements this agent receives (default: "
                        "the run's graph, from the plant's config message)")
    p.add_argument("--run", required=True, help="run id")
    p.add_argument("--connect", default="tcp/127.0.0.1:7447", help="the hub's endpoint")
    p.add_argument("--zenoh-config", default=None,
                   help="a Zenoh config file (JSON5) to open the session with, e.g. the one a "
                        "run with access files gave you; --connect is ignored then")
    p.add_argument("--wait", type=float, default=60.0, help="give up after S s without a plant")
    a = p.parse_args(argv)
    if a.neighbours is not None:
        a.neighbours = sorted(int(x) for x in a.neighbours.split(",") if x.strip())
    return a


def open_session(a):
    if a.zenoh_config:
        conf = zenoh.Config.from_file(a.zenoh_config)
    else:
        conf = zenoh.Config()
        conf.insert_json5("mode", '"client"')
        conf.insert_json5("connect/endpoints", json.dumps([a.connect]))
        conf.insert_json5("scouting/multicast/enabled", "false")
    t_end = time.monotonic() + a.wait
    while True:                                 # the hub may not listen yet
        try:
            return zenoh.open(conf)
        except zenoh.ZError:
            if time.monotonic() > t_end:
                raise
            time.sleep(0.2)


def get_config(session, run, wait_s):
    """The plant's config message (a queryable on dess/<run>/plant/config)."""
    key = f"dess/{run}/plant/config"
    t_end = time.monotonic() + wait_s
    while time.monotonic() < t_end:
        for reply in session.get(key, timeout=1.0):
            if reply.ok is not None:
                msg = msgpack.unpackb(reply.ok.payload.to_bytes(), raw=False)
                if msg.get("v") == VERSION and msg.get("run") == run:
                    return msg
        time.sleep(0.2)
    raise SystemExit(f"minimal agent: no plant config on {key} within {wait_s:g} s")


class Law:
    """The scenario's control law (the built-in laws; u unsaturated, pu)."""

    def __init__(self, sc):
        self.name = sc["controller"]
        if self.name not in ("coop", "local", "pfl", "none", "pss"):
            raise SystemExit(f"minimal agent: controller {self.name!r} is not implemented here")
        self.Ts = sc["Ts_s"]
        self.k_p, self.k_i = sc["k_p"], sc["k_i"]
        self.k_cp, self.k_ci = (sc["k_cp"], sc["k_ci"]) if self.name == "coop" else (0.0, 0.0)
        self.integrator, self.anti_windup = sc["integrator"], sc["anti_windup"]
        self.alpha, self.beta = sc["alpha"], sc["beta"]
        self.z = 0.0                             # PI integral state
        self.ddelta = 0.0                        # PFL angle estimate

    def step(self, d_omega, neigh, P_e, P_m, limit):
        if self.name in ("none", "pss"):
            return 0.0
        if self.name == "pfl":
            u = P_e - P_m - self.alpha * d_omega - self.beta * self.ddelta
            self.ddelta += self.Ts * d_omega
            return u
        e_l = d_omega
        e_d = len(neigh) * d_omega - sum(neigh)
        dz = self.Ts * (self.k_i * e_l + self.k_ci * e_d)
        pd = self.k_p * e_l + self.k_cp * e_d
        u = -(pd + self.z + dz) if self.integrator == "backward" else -(pd + self.z)
        if self.anti_windup == "clamp" and ((u >= limit and dz < 0) or (u <= -limit and dz > 0)):
            if self.integrator == "backward":
                u += dz
            dz = 0.0
        self.z += dz
        return u


def main(argv=None) -> int:
    a = parse_args(argv)
    i, run = a.id, a.run
    session = open_session(a)
    q: queue.SimpleQueue = queue.SimpleQueue()
    config = get_config(session, run, a.wait)
    if a.neighbours is None:            # the run's graph: agent i receives j for each [j, i]
        a.neighbours = sorted(j for j, r in config.get("graph", {}).get("links", []) if r == i)
    ids = [i] + a.neighbours
    subs = [session.declare_subscriber(f"dess/{run}/gen/{j}/meas", q.put) for j in ids]
    plant = {"seen": False, "gone": False}

    def on_plant(sample):
        if sample.kind == zenoh.SampleKind.PUT:
            plant["seen"], plant["gone"] = True, False
        elif plant["seen"]:
            plant["gone"] = True

    subs.append(session.liveliness().declare_subscriber(f"dess/{run}/alive/plant", on_plant,
                                                         history=True))
    sc = config["scenario"]
    law = Law(sc)
    neighbours = a.neighbours if law.name == "coop" else []    # only coop uses them
    stale_steps = sc["stale_limit_s"] / sc["Ts_s"]
    pub = session.declare_publisher(f"dess/{run}/agent/{i}/setpoint")
    token = session.liveliness().declare_token(f"dess/{run}/alive/agent/{i}")

    meas = {}                         # (j, k) -> measurement map
    last = {}                         # j -> (k_j, d_omega_j): newest neighbour value used
    next_k, waiting_since = 0, None
    rejected = 0
    t_start = time.monotonic()
    while not plant["gone"]:
        if not plant["seen"] and time.monotonic() - t_start > a.wait:
            sys.stderr.write(f"minimal agent {i}: no plant after {a.wait:g} s\n")
            break
        try:
            smp = q.get(timeout=0.05)
        except queue.Empty:
            smp = None
        if smp is not None:
            try:
                m = msgpack.unpackb(smp.payload.to_bytes(), raw=False)
                j = int(str(smp.key_expr).split("/")[3])
                if m["v"] != VERSION or m["run"] != run or m["i"] != j:
                    raise ValueError
                meas[(j, m["k"])] = m
            except Exception:
                rejected += 1
        own = meas.get((i, next_k))
        if own is None:
            # a jump (this agent missed steps): go on with the newest own measurement
            later = [k for (j, k) in meas if j == i and k > next_k]
            if not later:
                continue
            next_k = max(later)
            own = meas[(i, next_k)]
        k = next_k
        if any((j, k) not in meas for j in neighbours):
            waiting_since = waiting_since or time.monotonic()
            if time.monotonic() - waiting_since < NEIGHBOUR_WAIT_S:
                continue                        # wait a little for the neighbours' meas(k)
        waiting_since = None
        for name, value in own.get("set", {}).items():     # a set event (docs/protocol.md, meas.set)
            if name == "limit_frac":
                sc["limit_frac"] = value
            elif hasattr(law, name):
                setattr(law, name, value)
        if own.get("out"):                      # our generator is out of service: send nothing more
            next_k = k + 1
            continue
        used, vals = {}, []
        for j in neighbours:                    # newest value from a step <= k (an `out` one is no value)
            ks = [kk for (jj, kk) in meas if jj == j and kk <= k and not meas[(jj, kk)].get("out")]
            if ks and (j not in last or max(ks) >= last[j][0]):
                last[j] = (max(ks), float(meas[(j, max(ks))]["d_omega"]))
            h = last.get(j)
            if h is not None and k - h[0] <= stale_steps + 1e-9:
                used[str(j)] = h[0]
                vals.append(h[1])
            else:
                used[str(j)] = None
        # the plant's present storage limits (meas P_low, P_high); an older plant: +-limit_frac |P_m|
        hi = own.get("P_high", sc["limit_frac"] * abs(own["P_m"]))
        lo = own.get("P_low", -hi)
        limit = hi if hi >= -lo else -lo
        u = law.step(own["d_omega"], vals, own["P_e"], own["P_m"], limit)
        if not math.isfinite(u):
            u = 0.0
        P_s = hi if u > hi else (lo if u < lo else u)
        used[str(i)] = k
        pub.put(msgpack.packb({"v": VERSION, "run": run, "k": k, "t": own["t"], "i": i,
                               "P_s": float(P_s), "saturated": P_s != u,
                               "rejected": rejected, "used": used}, use_bin_type=True))
        for key in [key for key in meas if key[1] < k - 16]:    # keep a short history
            del meas[key]
        next_k = k + 1
    token.undeclare()
    for s in subs:
        s.undeclare()
    pub.undeclare()
    # Session.close() can block ~10 s once the hub is gone (eclipse-zenoh/zenoh#2675)
    import threading
    threading.Thread(target=session.close, daemon=True).start()
    time.sleep(0.2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
