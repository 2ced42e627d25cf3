"""Decoder rejects per second: mutated messages of every kind (tests/fuzz.py's recipes) thrown
at dess.runtime.wire.decode; prints rejects/s per kind and for the issue's messages.

    PYTHONPATH=.:tests python3 benchmarks/bench_rejects.py
    PYTHONPATH=.:tests python3 benchmarks/bench_rejects.py --acl [PAIRS] [--traced]

``--acl``: the cost of counting the hub's ACL drops and refused sessions (on by default,
dess.runtime.acl_log; ``--traced``: also with ``--count-acl-drops``, every ACL decision traced):
lockstep ``dess run`` with and without ``--no-acl-count``, alternated
PAIRS times in one run (default 5; ABBA order, so a drift of the host's load falls on both), and
per configuration the medians of: steps/s (wall time: load-sensitive on a shared host), the
hub's CPU per step (the plant's process over its loop - Zenoh's threads formatting the trace
lines, the log reader's thread - plus any child it leaves, e.g. the ``grep`` filter of earlier
versions, reaped here as a subreaper with its own rusage, so old and new trees compare) and the whole run's CPU per step (every process of ``dess
run``, start-up included); the costs counted vs not counted, and the host's load average.
"""
from __future__ import annotations

import random
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import fuzz  # noqa: E402
from dess.runtime import wire  # noqa: E402

RUN = "bench"


def rate(pairs, decode) -> tuple[float, int]:
    n_rej = 0
    t0 = time.perf_counter()
    for kind, p in pairs:
        try:
            decode(kind, p, run=RUN)
        except wire.WireError:
            n_rej += 1
    return n_rej / (time.perf_counter() - t0), n_rej


def main(n: int = 100_000) -> None:
    rng = random.Random(3)
    for kind in wire.KINDS:
        pairs = []
        while len(pairs) < n:
            r = ([rng.choice(fuzz.OPS) for _ in range(rng.randrange(0, 3))], fuzz.BYTE_OPS,
                 rng.randrange(1 << 30))
            pairs += [(kind, p) for p in fuzz.expand(kind, RUN, r, 500)]
        r_s, n_rej = rate(pairs[:n], wire.decode)
        print(f"{kind:9s} {n_rej:6d} of {n} mutated rejected: {r_s / 1e3:8.1f} k rejects/s")
    burst = fuzz.hostile_burst(RUN, rng, 20_000)
    t0 = time.perf_counter()
    for key, p in burst:
        try:
            wire.decode_key(key, p, run=RUN)
        except wire.WireError:
            pass
    dt = time.perf_counter() - t0
    print(f"hostile burst (decode_key, crafted keys included): {len(burst) / dt / 1e3:8.1f} k/s")
    good = wire.encode("setpoint", {"run": RUN, **fuzz.GOOD["setpoint"]})
    t0 = time.perf_counter()
    for _ in range(n):
        wire.decode("setpoint", good, run=RUN)
    print(f"valid setpoint (for comparison): {n / (time.perf_counter() - t0) / 1e3:8.1f} k "
          f"decodes/s")


def _subreaper() -> bool:
    """Become the reaper of orphaned descendants (Linux prctl PR_SET_CHILD_SUBREAPER), so the
    plant's children that outlive it (earlier versions' grep filter) are counted in RUSAGE_CHILDREN."""
    try:
        import ctypes
        return ctypes.CDLL(None, use_errno=True).prctl(36, 1, 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def _reap() -> float:
    """Reap the orphans (earlier versions' grep filter of the plant): their CPU seconds."""
    import os
    cpu = 0.0
    while True:
        try:
            pid, _st, ru = os.wait4(-1, os.WNOHANG)
        except ChildProcessError:
            return cpu
        if pid == 0:
            time.sleep(0.05)        # one still running (grep finishing its last lines)
        else:
            cpu += ru.ru_utime + ru.ru_stime


def _one(what: str, extra: list, d: str, name: str, tf: str) -> dict:
    import json
    import os
    import resource
    import subprocess
    load0 = os.getloadavg()[0]
    ru0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    r = subprocess.run([sys.executable, "-m", "dess.cli", "run", "--tf", tf, "--run", name, "--logs", d,
                        "--no-fig", "--quiet", "--json", *extra], capture_output=True, text=True)
    grep = _reap()
    ru1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    s = json.loads(r.stdout)
    steps = s["steps_per_s"] * s["wall_s"]
    tree = (ru1.ru_utime - ru0.ru_utime) + (ru1.ru_stime - ru0.ru_stime)
    row = {"what": what, "steps_per_s": s["steps_per_s"],
           # the hub's counting cost: the plant's loop (its process, every thread) and grep
           "hub_cpu_ms_per_step": 1e3 * (s["cpu_s"] + grep) / steps, "grep_cpu_ms_per_step": 1e3 * grep / steps,
           "run_cpu_ms_per_step": 1e3 * tree / steps, "load": (load0 + os.getloadavg()[0]) / 2}
    print(f"{what:12s} {row['steps_per_s']:7.1f} steps/s, hub CPU {row['hub_cpu_ms_per_step']:6.3f} ms/step "
          f"(grep {row['grep_cpu_ms_per_step']:5.3f}), whole run CPU {row['run_cpu_ms_per_step']:6.3f} ms/step "
          f"(start-up included), load {row['load']:.1f}", flush=True)
    return row


def acl_cost(pairs: int = 5, tf: str = "20", traced: bool = False) -> dict:
    import statistics
    import tempfile
    reaper = _subreaper()
    rows: list[dict] = []
    # "counted": the default (acl_log detail "drops"); "traced": --count-acl-drops (every ACL
    # decision traced: detail "identities"); each against "not counted" (--no-acl-count)
    configs = (("counted", []), ("not counted", ["--no-acl-count"])) + (
        (("traced", ["--count-acl-drops"]),) if traced else ())
    with tempfile.TemporaryDirectory() as d:
        for n in range(pairs):
            for what, extra in (configs if n % 2 == 0 else configs[::-1]):      # ABBA
                rows.append(_one(what, extra, d, f"b{n}{len(extra)}{what[0]}", tf))
    med = {w: {k: statistics.median(r[k] for r in rows if r["what"] == w)
               for k in ("steps_per_s", "hub_cpu_ms_per_step", "grep_cpu_ms_per_step", "run_cpu_ms_per_step", "load")}
           for w, _ in configs}
    b = med["not counted"]
    print(f"medians of {pairs} each (tf {tf} s, lockstep; load average {min(r['load'] for r in rows):.1f}-"
          f"{max(r['load'] for r in rows):.1f}" + ("" if reaper else "; grep's CPU not counted: no subreaper") + "):")
    for what in [w for w, _ in configs if w != "not counted"]:
        a = med[what]
        for k in ("steps_per_s", "hub_cpu_ms_per_step", "run_cpu_ms_per_step"):
            wall = k == "steps_per_s"              # a rate (cost: fewer steps/s) or CPU per step
            cost = 1 - a[k] / b[k] if wall else a[k] / b[k] - 1
            print(f"  {k:22s} {what} {a[k]:8.3f}, not counted {b[k]:8.3f} {'steps/s' if wall else 'ms/step'}: "
                  f"cost {100 * cost:+.1f} %")
    return med


if __name__ == "__main__":
    if "--acl" in sys.argv:
        rest = [x for x in sys.argv[1:] if x not in ("--acl", "--traced")]
        acl_cost(int(rest[0]) if rest else 5, traced="--traced" in sys.argv)
    else:
        main()
