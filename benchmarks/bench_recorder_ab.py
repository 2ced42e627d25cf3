"""Two recorders on one run: the recorder's process CPU per message, A against B, in the same
run (printed, never asserted).

The host's load moves a recorder's cost run to run by more than most changes do; two recorders
recording the same messages at the same time under the same load do not have that noise.
Runs ``dess run --tf T`` (its own recorder: this checkout, or ``--a DIR``) and, once the hub is
up, a second ``dess record`` of the checkout ``--b DIR`` (default: this one) on the same run,
connected with the run's recorder identity. Each recorder's process CPU (main thread and
Zenoh's threads) is read from ``/proc/<pid>/stat`` from the run's first step until it exits,
so it includes its close (the join of its segments), as ``bench_runtime.py``'s recorder
figure does.

    python benchmarks/bench_recorder_ab.py --b /path/to/other/checkout [--tf 20] [--pairs 1]

``--pairs N`` alternates which checkout is dess run's own recorder (A B, then B A, ...).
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


def _cpu_s(pid: int) -> float | None:
    try:
        with open(f"/proc/{pid}/stat") as f:
            v = f.read().split(")")[-1].split()
        return (int(v[11]) + int(v[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return None


def _watch(pid: int, out: dict) -> None:
    """The process's CPU, sampled every 10 ms until it is gone (the last sample kept)."""
    while True:
        c = _cpu_s(pid)
        if c is None:
            return
        out["cpu"] = c
        time.sleep(0.01)


def one(a: Path, b: Path, tf: float) -> dict:
    """One run: dess run from checkout ``a`` (its recorder), a second recorder from ``b``."""
    d = Path(tempfile.mkdtemp(prefix="dess-rec-ab-"))
    run = f"ab{os.getpid()}{int(time.time()) % 100000}"
    env = lambda tree: dict(os.environ, PYTHONPATH=str(tree))    # noqa: E731
    p = subprocess.Popen([sys.executable, "-m", "dess.cli", "run", "--run", run, "--json",
                          "--no-fig", "--tf", str(tf)], cwd=d, env=env(a),
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    cpu = {"a": {}, "b": {}}
    watchers, second, pids = [], None, {}
    for line in p.stderr:
        if pids and "cpu0" not in cpu["a"] and re.search(r"step \d+/", line):
            for who, pid in pids.items():                    # the loop starts: the baseline
                cpu[who]["cpu0"] = _cpu_s(pid)
        m = re.search(r"hub (tcp/[0-9.:]+); plant pid \d+, recorder pid (\d+)", line)
        if m and second is None:
            second = subprocess.Popen(
                [sys.executable, "-m", "dess.cli", "record", "--run", run, "--connect", m[1],
                 "--access", str(d / "logs" / run / "access" / "recorder.json5"),
                 "--out", str(d / "b" / "run.mcap"), "--print-counts"],
                cwd=d, env=env(b), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            pids = {"a": int(m[2]), "b": second.pid}
            for pid, out in ((int(m[2]), cpu["a"]), (second.pid, cpu["b"])):
                th = threading.Thread(target=_watch, args=(pid, out), daemon=True)
                th.start()
                watchers.append(th)
    p.wait()
    if p.returncode != 0 or second is None:
        sys.exit(f"dess run failed ({p.returncode})")
    out_b, _err = second.communicate(timeout=60)
    for th in watchers:
        th.join(10)
    s = json.loads(p.stdout.read())
    n_b = json.loads(out_b.splitlines()[-1])["messages"]
    return {"load": os.getloadavg()[0], "steps_per_s": s["steps_per_s"],
            "a_us": (cpu["a"]["cpu"] - cpu["a"]["cpu0"]) / s["messages"] * 1e6,
            "b_us": (cpu["b"]["cpu"] - cpu["b"]["cpu0"]) / n_b * 1e6,
            "messages": (s["messages"], n_b)}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--a", type=Path, default=REPO, help="checkout A (default: this one)")
    ap.add_argument("--b", type=Path, default=REPO, help="checkout B (default: this one)")
    ap.add_argument("--tf", type=float, default=20.0, help="simulated seconds (default 20)")
    ap.add_argument("--pairs", type=int, default=1, help="runs with A, B swapped each time")
    a = ap.parse_args(argv)
    for n in range(a.pairs * 2 if a.pairs > 1 else 1):
        first, other = (a.a, a.b) if n % 2 == 0 else (a.b, a.a)
        r = one(first, other, a.tf)
        print(f"load {r['load']:.1f}, {r['steps_per_s']:.0f} steps/s: recorder process CPU per "
              f"message, A ({a.a}) {r['a_us' if first == a.a else 'b_us']:.1f} us, B ({a.b}) "
              f"{r['b_us' if first == a.a else 'a_us']:.1f} us (dess run's own: "
              f"{'A' if first == a.a else 'B'}; {r['messages'][0]} / {r['messages'][1]} messages)")


if __name__ == "__main__":
    main()
