"""Distributed runtime figures (printed, never asserted).

    python benchmarks/bench_runtime.py                 # quick: real time for 10 s
    python benchmarks/bench_runtime.py --rt-seconds 60 # the 60-s real-time figure

0. the bare Zenoh loop (``zenoh_loop.py``): the same processes and messages with none of the
   work - this machine's ceiling right now;
1. lockstep: steps/s with 10 agent processes, p50 / p99 of one step's
   plant -> agents -> plant round trip (the paper scenario run for ``--lockstep-tf`` = 40 s,
   1200 steps, so that start-up costs weigh little in the CPU figures), its ratio to the bare
   loop, and the CPU each step costs per role (plant with the hub, agents, recorder) beside the
   bare loop's and the machine's budget (cores / 700 steps/s);
2. total wall time of ``dess run`` for the 10-s paper scenario, process start included
   (target <= 10 s), with fig4.png;
3. real time at 30 Hz (speed 1) for ``--rt-seconds``: deadline misses (target 0), loop
   latency p99 (target <= 8 ms), tick lateness, where the slowest loops went (publish / wait
   for the setpoints / integrate / status); with ``--rt-priority N`` also the same run under
   SCHED_FIFO (``--only-realtime``: just this part);
4. recorder cost per message: the recorder process's CPU during the run / messages recorded,
   and the MCAP writer alone (in process);
5. security: lockstep steps/s (and, with ``--security-rt S``, the real-time loop p99) with
   authentication and access control on (the default) beside the same run with
   ``--insecure``, alternated ``--security-pairs`` times in this one invocation (best of each
   kept); the ratio must stay >= 0.9. Also over TLS (``--tls``) and with the hub counting its
   ACL drops (``--count-acl-drops``), each against the secure run. ``--only-security`` runs
   just this part.
Targets: >= 700 steps/s on 2 cores, <= 10 s total, 0 misses, p99 loop <= 8 ms.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _env():
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def _cpu_s(pid: int) -> float | None:
    try:
        with open(f"/proc/{pid}/stat") as f:
            v = f.read().split(")")[-1].split()
        return (int(v[11]) + int(v[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return None


def dess_run(cwd: Path, *args) -> tuple[dict, float, dict]:
    """Run ``dess run --json ARGS``; (summary, wall seconds, recorder cpu info)."""
    t0 = time.monotonic()
    p = subprocess.Popen([sys.executable, "-m", "dess.cli", "run", "--json", *map(str, args)],
                         cwd=cwd, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True)
    rec = {"pid": None, "cpu_at_start": None, "cpu_last": None}
    lines: list[str] = []

    def watch():
        for line in p.stderr:
            lines.append(line)
            m = re.search(r"recorder pid (\d+)", line)
            if m:
                rec["pid"] = int(m[1])
            if rec["pid"] and rec["cpu_at_start"] is None and re.search(r"step \d+/", line):
                rec["cpu_at_start"] = _cpu_s(rec["pid"])

    th = threading.Thread(target=watch, daemon=True)
    th.start()
    out_chunks = []
    reader = threading.Thread(target=lambda: out_chunks.append(p.stdout.read()), daemon=True)
    reader.start()
    while p.poll() is None:
        if rec["pid"]:
            c = _cpu_s(rec["pid"])
            if c is not None:
                rec["cpu_last"] = c
        time.sleep(0.01)
    wall = time.monotonic() - t0
    reader.join(10)
    th.join(10)
    if p.returncode != 0:
        sys.exit(f"dess run failed ({p.returncode}):\n" + "".join(lines[-20:]))
    return json.loads(out_chunks[0]), wall, rec


def agents_cpu_s(run_dir: Path) -> float | None:
    """Sum of the agents' CPU during their loops (their exit reports in agent<i>.log)."""
    tot, n = 0.0, 0
    for f in run_dir.glob("agent*.log"):
        m = re.search(r"cpu ([0-9.]+) s", f.read_text(errors="replace"))
        if m:
            tot += float(m[1])
            n += 1
    return tot if n else None


def mcap_writer_cost(n: int = 20000) -> float:
    from dess.runtime import wire
    from dess.log.writer import McapRecorder
    payload = wire.encode("meas", {"run": "b", "k": 1, "t": 0.1, "i": 3, "d_omega": 0.01,
                                   "P_e": 5.0, "P_m": 5.0})
    with tempfile.TemporaryDirectory() as d:
        rec = McapRecorder(Path(d) / "x.mcap", {})
        keys = [wire.meas_key("b", i) for i in range(1, 11)]
        t = time.perf_counter()
        for k in range(n):
            rec.write(keys[k % 10], payload, time.time_ns(), k)
        rec.close()
        return (time.perf_counter() - t) / n


VARIANTS = (("secure", []), ("insecure", ["--insecure"]), ("tls", ["--tls"]),
            ("acl-count", ["--count-acl-drops"]))


def security_cost(cwd: Path, tf: float, pairs: int, rt_s: float = 0.0, prio=None) -> dict:
    """Lockstep steps/s with auth + ACL, with --insecure, over TLS (mutual, + auth + ACL) and
    with the ACL drops counted from Zenoh's trace log, alternated ``pairs`` times (best of
    each), and optionally the real-time loop p99 of secure / insecure for ``rt_s`` seconds;
    ``prio``: every run with --rt-priority (less noise from other load on the host)."""
    pr = ["--rt-priority", prio] if prio else []
    best = {name: 0.0 for name, _ in VARIANTS}
    for _ in range(pairs):
        for name, extra in VARIANTS:
            s, _w, _r = dess_run(cwd, "--tf", tf, "--no-fig", "--quiet", *extra, *pr)
            assert s["insecure"] is (name == "insecure")
            best[name] = max(best[name], s["steps_per_s"])
    res = {"steps_per_s": best, "ratio": best["secure"] / best["insecure"],
           "tls_ratio": best["tls"] / best["secure"],
           "count_ratio": best["acl-count"] / best["secure"]}
    if rt_s > 0:
        res["rt_loop_p99_ms"] = {}
        for name, extra in (("secure", []), ("insecure", ["--insecure"])):
            s, _w, _r = dess_run(cwd, "--realtime", "--tf", rt_s, "--no-fig", "--quiet", *extra,
                                 *pr)
            res["rt_loop_p99_ms"][name] = (s["realtime"]["loop_ms"]["p99"],
                                           s["deadline_misses"])
    return res


def print_security(cwd: Path, a) -> None:
    r = security_cost(cwd, a.lockstep_tf, a.security_pairs, a.security_rt, a.rt_priority)
    b = r["steps_per_s"]
    print(f"security: lockstep {b['secure']:.0f} steps/s with authentication + access control, "
          f"{b['insecure']:.0f} with --insecure (best of {a.security_pairs} alternated runs "
          f"each{', all with --rt-priority ' + str(a.rt_priority) if a.rt_priority else ''}): "
          f"ratio {r['ratio']:.3f} (target >= 0.9)")
    print(f"  over TLS (--tls, mutual): {b['tls']:.0f} steps/s, {r['tls_ratio']:.3f} of the tcp "
          f"secure run; counting ACL drops (--count-acl-drops): {b['acl-count']:.0f} steps/s, "
          f"{r['count_ratio']:.3f} of it")
    if "rt_loop_p99_ms" in r:
        (ps, ms), (pi, mi) = r["rt_loop_p99_ms"]["secure"], r["rt_loop_p99_ms"]["insecure"]
        print(f"  real time {a.security_rt:g} s: loop p99 {ps:.2f} ms / {ms} misses secure, "
              f"{pi:.2f} ms / {mi} misses insecure")


def print_realtime(s3: dict, seconds: float, load: float) -> None:
    r = s3["realtime"]
    sch = r.get("scheduling") or {}
    print(f"real time 30 Hz for {seconds:g} s ({s3['steps']} steps; scheduling "
          f"{sch.get('policy')} {sch.get('priority')}; load average {load:.1f}): deadline misses "
          f"{s3['deadline_misses']} (target 0), loop p50 {r['loop_ms']['p50']:.2f} ms p99 "
          f"{r['loop_ms']['p99']:.2f} ms max {r['loop_ms']['max']:.2f} ms (target p99 <= 8), "
          f"tick lateness p99 {r['tick_lateness_ms']['p99']:.3f} ms, overruns "
          f"{r['overruns']}, late setpoints {s3['late_setpoints']}")
    print(f"  round trip p50 {s3['round_trip_ms']['p50']:.2f} ms p99 "
          f"{s3['round_trip_ms']['p99']:.2f} ms")
    ph = r.get("phase_ms")
    if ph:
        w = ph["slowest_1pct_mean_ms"]
        print("  where the slowest 1 % of the loops went (mean ms): " + ", ".join(
            f"{k} {v}" for k, v in w.items()) + "; p99 per phase: " + ", ".join(
            f"{k} {ph[k]['p99']}" for k in ("publish", "wait", "advance", "status")))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rt-seconds", type=float, default=10.0,
                    help="simulated = wall seconds of the real-time run (default 10; the target is set for 60)")
    ap.add_argument("--repeat", type=int, default=1, help="lockstep repetitions (best kept)")
    ap.add_argument("--lockstep-tf", type=float, default=40.0,
                    help="simulated seconds of the lockstep run (default 40 = 1200 steps)")
    ap.add_argument("--security-pairs", type=int, default=3,
                    help="secure / --insecure lockstep run pairs for the security figure")
    ap.add_argument("--security-rt", type=float, default=0.0, metavar="S",
                    help="also compare the real-time loop p99 for S seconds (default: skip)")
    ap.add_argument("--only-security", action="store_true", help="run only the security part")
    ap.add_argument("--rt-priority", type=int, default=None, metavar="N",
                    help="also run the real-time part with --rt-priority N (SCHED_FIFO)")
    ap.add_argument("--only-realtime", action="store_true", help="run only the real-time part")
    ap.add_argument("--only-lockstep", action="store_true",
                    help="run only the bare loop, the lockstep run and the recorder figures")
    ap.add_argument("--bare-steps", type=int, default=3000,
                    help="steps of the bare Zenoh loop (default 3000)")
    ap.add_argument("--no-batch", action="store_true",
                    help="the lockstep run with dess run --no-batch (SCHED_OTHER)")
    a = ap.parse_args(argv)
    if a.only_security:
        with tempfile.TemporaryDirectory() as d:
            print_security(Path(d), a)
        return
    if a.only_realtime:
        with tempfile.TemporaryDirectory() as d:
            for prio in (None, a.rt_priority) if a.rt_priority else (None,):
                extra = ["--rt-priority", prio] if prio else []
                s3, _w, _r = dess_run(Path(d), "--realtime", "--tf", a.rt_seconds, "--no-fig",
                                      "--quiet", *extra)
                print_realtime(s3, a.rt_seconds, os.getloadavg()[0])
        return
    print(f"dess runtime benchmark: {os.cpu_count()} CPUs, python {sys.version.split()[0]}")
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import zenoh_loop
    with tempfile.TemporaryDirectory() as d:
        cwd = Path(d)
        # 0. the ceiling: the bare Zenoh loop, same processes and traffic, no work
        bare = zenoh_loop.run(a.bare_steps)
        print(f"bare Zenoh loop (plant hub + 10 agents + recorder, no work): "
              f"{bare['steps_per_s']:.0f} steps/s, round trip p50 {bare['rtt_p50_ms']:.2f} ms")
        bc = bare["cpu_ms_per_step"]
        # 1. lockstep throughput (no figure: the loop only)
        best = None
        for _ in range(a.repeat):
            s, wall, rec = dess_run(cwd, "--tf", a.lockstep_tf, "--no-fig",
                                    *(["--no-batch"] if a.no_batch else []))
            if best is None or s["steps_per_s"] > best[0]["steps_per_s"]:
                best = (s, wall, rec)
        s, wall, rec = best
        rt = s["round_trip_ms"]
        print(f"lockstep, 10 agent processes: {s['steps_per_s']:.0f} steps/s "
              f"({s['steps']} steps in {s['wall_s']:.2f} s; target >= 700); "
              f"{s['steps_per_s'] / bare['steps_per_s']:.2f} of the bare loop")
        print(f"  round trip plant -> agents -> plant: p50 {rt['p50']:.2f} ms, p99 "
              f"{rt['p99']:.2f} ms, max {rt['max']:.2f} ms")
        ag = agents_cpu_s(cwd / s["logs"])
        rec_cpu = (rec["cpu_last"] - rec["cpu_at_start"]
                   if rec["cpu_at_start"] is not None and rec["cpu_last"] is not None else None)
        if ag is not None and rec_cpu is not None and s["steps"]:
            n, ms = s["steps"], 1e3
            dc = {"plant": s["cpu_s"] / n * ms, "agents": ag / n * ms, "recorder": rec_cpu / n * ms}
            print("  CPU per step (ms)      plant+hub  10 agents  recorder   in all")
            for name, c in (("dess", dc), ("bare loop", bc)):
                print(f"    {name:18s} {c['plant']:9.2f}  {c['agents']:9.2f}  "
                      f"{c['recorder']:8.2f}  {sum(c.values()):7.2f}")
            print(f"    budget for 700 steps/s on {os.cpu_count()} cores: "
                  f"{os.cpu_count() / 700 * ms:.2f} ms in all; at dess's CPU per step these cores "
                  f"allow at most {os.cpu_count() / (sum(dc.values()) / ms):.0f} steps/s, at the bare "
                  f"loop's {os.cpu_count() / (sum(bc.values()) / ms):.0f}")
        if rec_cpu is not None and s["messages"]:
            print(f"recorder: {s['messages']} messages, process CPU {rec_cpu / s['messages'] * 1e6:.1f} "
                  f"us/message (Zenoh receive + decode t + MCAP write; 10 ms CPU-tick resolution)")
        print(f"  MCAP writer alone: {mcap_writer_cost() * 1e6:.1f} us/message")
        if a.only_lockstep:
            print(f"load average {os.getloadavg()[0]:.1f}")
            return
        # 2. the whole command, paper scenario, figure included
        s2, wall2, _ = dess_run(cwd, "--quiet")
        print(f"dess run (10-s paper scenario, start + run + teardown + fig4): {wall2:.2f} s "
              f"wall (target <= 10 s); stable={s2['stable']} "
              f"stabilization_time_s={s2['stabilization_time_s']}")
        # 3. real time at 30 Hz (and, with --rt-priority, the same under SCHED_FIFO)
        for prio in (None, a.rt_priority) if a.rt_priority else (None,):
            extra = ["--rt-priority", prio] if prio else []
            s3, wall3, _ = dess_run(cwd, "--realtime", "--tf", a.rt_seconds, "--no-fig",
                                    "--quiet", *extra)
            print_realtime(s3, a.rt_seconds, os.getloadavg()[0])
        ag3 = agents_cpu_s(cwd / s3["logs"])
        if ag3 is not None and s3["steps"] and ag is not None:
            print(f"  CPU per step: 10 agents {ag3 / s3['steps'] * 1e3:.2f} ms, plant "
                  f"{s3['cpu_s'] / s3['steps'] * 1e3:.2f} ms (lockstep above: "
                  f"{ag / s['steps'] * 1e3:.2f} / {s['cpu_s'] / s['steps'] * 1e3:.2f} ms): the same "
                  f"work, each process woken from sleep every period")
        # 5. the cost of authentication + access control
        print_security(cwd, a)


if __name__ == "__main__":
    main()
