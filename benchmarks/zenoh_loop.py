"""The bare Zenoh loop: the ceiling for lockstep steps/s on this machine, measured beside dess.

The same process layout and the same traffic as ``dess run`` in lockstep, with none of its work:
a "plant" (router session, the hub) publishes ten small msgpack maps per step, one per
generator key; ten "agent" processes (clients) each subscribe to their own key and their
neighbours' keys of the paper graph and answer with one small map; a "recorder" subscribes to
everything and counts. No validation, no controller, no integration, no MCAP. ``dess run``'s
lockstep figure divided by this one, measured in the same benchmark run, is the share of the
machine's message rate that dess keeps (the machines are shared and noisy: compare ratios).

Each process also reports the CPU its loop took (process time, Zenoh's threads included, from
its first message to its last), so the CPU one step costs - per role and in all - can be set
beside dess's and beside the machine's budget (``os.cpu_count()`` cores / steps per second),
and how that splits between its main thread and Zenoh's, with the context switches of each
(:func:`thread_times`; ``benchmarks/profile_runtime.py --no-profile`` gives dess's the same way).

    python benchmarks/zenoh_loop.py [--steps 3000] [--no-recorder]
"""
from __future__ import annotations

import argparse
import json
import os
import queue
import subprocess
import sys
import time

REPO = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
SPLIT = ("main_s", "zenoh_s", "main_vol", "main_invol", "zenoh_vol", "zenoh_invol")


def thread_times() -> dict:
    """This process's threads now: {tid: (name, CPU s, voluntary, involuntary context
    switches)} from /proc/self/task (10-ms CPU ticks)."""
    tck = os.sysconf("SC_CLK_TCK")
    out = {}
    for tid in os.listdir("/proc/self/task"):
        try:
            with open(f"/proc/self/task/{tid}/stat") as f:
                raw = f.read()
            with open(f"/proc/self/task/{tid}/status") as f:
                st = dict(line.split(":", 1) for line in f.read().splitlines() if ":" in line)
            v = raw.rsplit(")", 1)[1].split()
            out[tid] = (raw[raw.index("(") + 1:raw.rindex(")")], (int(v[11]) + int(v[12])) / tck,
                        int(st["voluntary_ctxt_switches"]), int(st["nonvoluntary_ctxt_switches"]))
        except (OSError, ValueError, KeyError):
            pass
    return out


def split(t0: dict, t1: dict) -> dict:
    """What the main thread and Zenoh's threads took between two :func:`thread_times`:
    CPU s and context switches (the main thread's id is the process's)."""
    me, out = str(os.getpid()), dict.fromkeys(SPLIT, 0)
    for tid, (name, cpu, vol, inv) in t1.items():
        _n, c0, v0, i0 = t0.get(tid, (name, 0.0, 0, 0))
        who = "main" if tid == me else "zenoh"
        out[f"{who}_s"] += cpu - c0
        out[f"{who}_vol"] += vol - v0
        out[f"{who}_invol"] += inv - i0
    return out


def _session(mode, connect=(), listen=()):
    """The session dess's own processes open (dess.runtime.transport: explicit endpoints, no scouting)."""
    import zenoh
    sys.path.insert(0, REPO)
    from dess.runtime.transport import make_config
    return zenoh.open(make_config(mode, connect, listen))


def agent(i: int, neighbours: list[int], ep: str) -> None:
    import msgpack
    import zenoh
    s = _session("client", [ep])
    q: queue.SimpleQueue = queue.SimpleQueue()
    seen: list = []
    subs = [s.declare_subscriber(f"zl/meas/{i}", zenoh.handlers.Callback(q.put, indirect=False))]
    for j in neighbours:
        subs.append(s.declare_subscriber(
            f"zl/meas/{j}", zenoh.handlers.Callback(seen.append, indirect=False)))
    pub = s.declare_publisher(f"zl/sp/{i}")
    token = s.liveliness().declare_token(f"zl/alive/{i}")
    cpu0 = None
    while True:
        m = msgpack.unpackb(q.get().payload.to_bytes())
        if cpu0 is None:
            cpu0, th0 = time.process_time(), thread_times()
        seen.clear()
        if m["k"] < 0:
            break
        pub.put(msgpack.packb({"k": m["k"], "i": i, "P_s": 0.0}))
    print(json.dumps({"role": "agent", "cpu_s": time.process_time() - cpu0,
                      "threads": split(th0, thread_times())}), flush=True)
    del subs, token
    s.close()


def recorder(ep: str) -> None:
    import zenoh
    s = _session("client", [ep])
    sub = s.declare_subscriber("zl/**", zenoh.handlers.FifoChannel(16384))
    token = s.liveliness().declare_token("zl/alive/rec")
    cpu0 = None
    while str(sub.recv().key_expr) != "zl/stop":
        if cpu0 is None:
            cpu0, th0 = time.process_time(), thread_times()
    print(json.dumps({"role": "recorder", "cpu_s": time.process_time() - cpu0,
                      "threads": split(th0, thread_times())}), flush=True)
    del token
    s.close()


def plant(steps: int, ep: str, with_recorder: bool) -> dict:
    import msgpack
    import zenoh
    s = _session("router", listen=[ep])
    q: queue.SimpleQueue = queue.SimpleQueue()
    sub = s.declare_subscriber("zl/sp/*", zenoh.handlers.Callback(q.put, indirect=False))
    pubs = {i: s.declare_publisher(f"zl/meas/{i}") for i in range(1, 11)}
    stop = s.declare_publisher("zl/stop")
    alive: queue.SimpleQueue = queue.SimpleQueue()
    live = s.liveliness().declare_subscriber(
        "zl/alive/*", zenoh.handlers.Callback(lambda smp: alive.put(str(smp.key_expr)),
                                              indirect=False), history=True)
    need = 10 + (1 if with_recorder else 0)
    present: set = set()
    t_end = time.monotonic() + 60
    while len(present) < need:
        present.add(alive.get(timeout=max(0.01, t_end - time.monotonic())))
    time.sleep(0.3)
    rtt = []
    t0, cpu0, th0 = time.perf_counter(), time.process_time(), thread_times()
    for k in range(steps):
        ts = time.perf_counter()
        for i in range(1, 11):
            pubs[i].put(msgpack.packb({"k": k, "i": i, "t": k / 30, "d_omega": 1e-3,
                                       "P_e": 1.0, "P_m": 1.0}))
        got = 0
        while got < 10:
            if msgpack.unpackb(q.get().payload.to_bytes())["k"] == k:
                got += 1
        rtt.append(time.perf_counter() - ts)
    wall, cpu = time.perf_counter() - t0, time.process_time() - cpu0
    threads = split(th0, thread_times())
    for i in range(1, 11):
        pubs[i].put(msgpack.packb({"k": -1}))
    stop.put(b"")
    time.sleep(0.3)
    del sub, live
    s.close()
    rtt.sort()
    return {"steps": steps, "steps_per_s": steps / wall, "cpu_s": cpu, "threads": threads,
            "rtt_p50_ms": rtt[len(rtt) // 2] * 1e3, "rtt_p99_ms": rtt[int(len(rtt) * 0.99)] * 1e3}


def run(steps: int = 3000, with_recorder: bool = True, topology: str = "paper") -> dict:
    """Start the loop as 11 or 12 OS processes on a free localhost port; the plant's figures,
    and ``cpu_ms_per_step``: {"plant": (hub included), "agents": (all ten), "recorder"}.
    Agent i listens to the neighbours ``topology`` gives it (default: the paper graph)."""
    sys.path.insert(0, REPO)
    from dess.runtime.transport import free_port
    from topology.graph import load_graph
    g = load_graph(topology)
    ep = f"tcp/127.0.0.1:{free_port()}"
    me = os.path.abspath(__file__)
    py = sys.executable
    pl = subprocess.Popen([py, me, "--role", "plant", "--ep", ep, "--steps", str(steps)]
                          + ([] if with_recorder else ["--no-recorder"]),
                          stdout=subprocess.PIPE, text=True)
    import socket
    port = int(ep.rsplit(":", 1)[1])
    for _ in range(500):                       # until the hub listens
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
            break
        except OSError:
            time.sleep(0.02)
    kids = [subprocess.Popen([py, me, "--role", "agent", "--id", str(i), "--ep", ep,
                              "--neighbours", ",".join(map(str, g.neighbours(i)))],
                             stdout=subprocess.PIPE, text=True)
            for i in range(1, 11)]
    if with_recorder:
        kids.append(subprocess.Popen([py, me, "--role", "recorder", "--ep", ep],
                                     stdout=subprocess.PIPE, text=True))
    cpu = {"agents": 0.0, "recorder": 0.0}
    threads = {role: dict.fromkeys(SPLIT, 0) for role in ("plant", "agents", "recorder")}
    try:
        out, _ = pl.communicate(timeout=600)
    finally:
        for c in kids:
            try:
                kid_out, _ = c.communicate(timeout=5)
                for line in kid_out.splitlines():
                    r = json.loads(line)
                    role = "agents" if r["role"] == "agent" else "recorder"
                    cpu[role] += r["cpu_s"]
                    for k, v in r["threads"].items():
                        threads[role][k] += v
            except subprocess.TimeoutExpired:
                c.kill()
    if pl.returncode != 0:
        raise RuntimeError(f"bare Zenoh loop failed (exit {pl.returncode})")
    res = json.loads(out)
    cpu["plant"] = res.pop("cpu_s")
    threads["plant"] = res.pop("threads")
    res["cpu_ms_per_step"] = {k: v / res["steps"] * 1e3 for k, v in cpu.items()}
    res["threads_per_step"] = {role: {k: v / res["steps"] * (1e6 if k.endswith("_s") else 1)
                                      for k, v in t.items()} for role, t in threads.items()}
    return res


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--role", choices=("plant", "agent", "recorder"))
    ap.add_argument("--id", type=int)
    ap.add_argument("--neighbours", default="")
    ap.add_argument("--ep")
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--no-recorder", action="store_true")
    a = ap.parse_args(argv)
    if a.role == "agent":
        agent(a.id, [int(x) for x in a.neighbours.split(",") if x], a.ep)
    elif a.role == "recorder":
        recorder(a.ep)
    elif a.role == "plant":
        print(json.dumps(plant(a.steps, a.ep, not a.no_recorder)))
    else:
        r = run(a.steps, not a.no_recorder)
        print(f"bare Zenoh loop (plant hub + 10 agents{' + recorder' if not a.no_recorder else ''}"
              f", {r['steps']} steps): {r['steps_per_s']:.0f} steps/s, round trip p50 "
              f"{r['rtt_p50_ms']:.2f} ms p99 {r['rtt_p99_ms']:.2f} ms")
        c = r["cpu_ms_per_step"]
        print(f"  CPU per step: plant (hub) {c['plant']:.2f} ms, 10 agents {c['agents']:.2f} ms, "
              f"recorder {c['recorder']:.2f} ms, in all {sum(c.values()):.2f} ms")
        for role, t in r["threads_per_step"].items():
            print(f"  {role}: main thread {t['main_s']:.0f} us/step ({t['main_vol']:.2f} voluntary, "
                  f"{t['main_invol']:.2f} involuntary switches), Zenoh's threads "
                  f"{t['zenoh_s']:.0f} us/step ({t['zenoh_vol']:.2f}, {t['zenoh_invol']:.2f})")


if __name__ == "__main__":
    main()
