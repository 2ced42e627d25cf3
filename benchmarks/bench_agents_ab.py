"""Two agent codes in one lockstep run: the agents' CPU per step, A against B (printed, never asserted).

``dess run`` (this checkout's plant and recorder) with all ten agents external; agents of
one parity run checkout A's code, the others checkout B's, all under the same load at the same
moment, and the next run swaps the parities, so each agent id (its neighbours, its place in the
plant's burst) runs both codes. Each agent's CPU is its exit report's (process time of its loop,
Zenoh's threads included). The agents run under SCHED_BATCH as ``dess run``'s own do in lockstep
(``--no-batch``: both the run and the agents under normal scheduling). The host's noise moves both halves of a run together, so the ratio
B / A of a pair of runs is the comparison (the benchmark's ratio to the bare loop moves with the
host by more than one change moves it).

    python benchmarks/bench_agents_ab.py --b /path/to/other/checkout [--pairs 2] [--tf 20]
"""
from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
N = 10


def one(a: Path, b: Path, tf: float, a_parity: int, in_batch: bool = True) -> dict:
    """One run; agents with ``i % 2 == a_parity`` from checkout ``a``, the others from ``b``:
    {"load", "steps", "a_ms", "b_ms"} (CPU per step summed over each half's five agents)."""
    d = Path(tempfile.mkdtemp(prefix="dess-agents-ab-"))
    run = f"aab{os.getpid()}{int(time.time()) % 100000}"
    env = lambda tree: dict(os.environ, PYTHONPATH=str(tree))    # noqa: E731
    ext = [x for i in range(1, N + 1) for x in ("--external-agent", str(i))]
    p = subprocess.Popen([sys.executable, "-m", "dess.cli", "run", "--run", run, "--json",
                          "--no-fig", "--quiet", "--tf", str(tf), *ext,
                          *([] if in_batch else ["--no-batch"])], cwd=d, env=env(REPO),
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    access = d / "logs" / run / "access"
    t_end = time.monotonic() + 60
    while not (access / f"agent-{N}.json5").exists() and p.poll() is None \
            and time.monotonic() < t_end:
        time.sleep(0.05)
    sys.path.insert(0, str(REPO))
    from dess.runtime.realtime import batch
    with batch(in_batch):
        agents = {i: subprocess.Popen(
            [sys.executable, "-m", "dess.cli", "agent", "--id", str(i), "--run", run,
             "--access", str(access / f"agent-{i}.json5")], cwd=d,
            env=env(a if i % 2 == a_parity else b), stdout=subprocess.PIPE,
            stderr=subprocess.PIPE, text=True) for i in range(1, N + 1)}
    out, err = p.communicate(timeout=600)
    if p.returncode != 0:
        sys.exit(f"dess run failed ({p.returncode}): {err.strip()[-400:]}")
    steps = json.loads(out)["steps"]
    cpu = {"a": 0.0, "b": 0.0}
    for i, ag in agents.items():
        _o, e = ag.communicate(timeout=60)
        m = re.search(r"(\d+) (?:lockstep |real-time )?steps, .*cpu ([0-9.]+) s", e)
        if ag.returncode != 0 or m is None or int(m[1]) != steps:
            sys.exit(f"agent {i} failed ({ag.returncode}): {e.strip()[-400:]}")
        cpu["a" if i % 2 == a_parity else "b"] += float(m[2])
    return {"load": os.getloadavg()[0], "steps": steps,
            "a_ms": cpu["a"] / steps * 1e3, "b_ms": cpu["b"] / steps * 1e3}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--a", type=Path, default=REPO, help="checkout A (default: this one)")
    ap.add_argument("--b", type=Path, required=True, help="checkout B")
    ap.add_argument("--tf", type=float, default=20.0, help="simulated seconds (default 20)")
    ap.add_argument("--pairs", type=int, default=1, help="pairs of runs, the parities swapped")
    ap.add_argument("--no-batch", action="store_true", help="normal scheduling (see above)")
    o = ap.parse_args(argv)
    tot = {"a_ms": 0.0, "b_ms": 0.0}
    for n in range(2 * o.pairs):
        r = one(o.a, o.b, o.tf, n % 2, not o.no_batch)
        tot["a_ms"] += r["a_ms"]
        tot["b_ms"] += r["b_ms"]
        print(f"load {r['load']:.1f}, {r['steps']} steps: five agents' CPU per step, A "
              f"({'odd' if n % 2 else 'even'} ids) {r['a_ms']:.3f} ms, B {r['b_ms']:.3f} ms",
              flush=True)
        if n % 2:
            print(f"  pair: B / A = {tot['b_ms'] / tot['a_ms']:.3f} (A {tot['a_ms'] / 2:.3f}, "
                  f"B {tot['b_ms'] / 2:.3f} ms a step for five agents)", flush=True)
            tot = {"a_ms": 0.0, "b_ms": 0.0}


if __name__ == "__main__":
    main()
