"""What the live view costs the real-time loop (printed, never asserted).

    python benchmarks/bench_live.py                  # 3 pairs of 20-s real-time runs
    python benchmarks/bench_live.py --seconds 60 --pairs 2

Alternates, in this one invocation, ``dess run --realtime`` without and with ``--live 0`` (the
observer process serving Foxglove), the live runs with two viewers attached: one that reads
everything and one that connects and never reads. Prints each run's loop p50 / p99, misses and
the viewer's message count, then the medians and the p99 ratio live / plain (the target: no
worse than the host's run-to-run noise, and 0 misses in both).
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))


def _env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def one(cwd: Path, seconds: float, live: bool, k: int) -> dict:
    run = f"bl{k}{'l' if live else 'p'}"
    args = [sys.executable, "-m", "dess.cli", "run", "--realtime", "--tf", str(seconds), "--no-fig",
            "--quiet", "--json", "--run", run, "--logs", str(cwd / "logs")]
    if live:
        args += ["--live", "0"]
    p = subprocess.Popen(args, cwd=cwd, env=_env(), stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    viewers = []
    if live:
        from foxglove_client import FoxgloveClient
        ready = cwd / "logs" / run / "view.ready.json"
        t_end = time.monotonic() + 120
        while not ready.exists() and time.monotonic() < t_end and p.poll() is None:
            time.sleep(0.05)
        url = json.loads(ready.read_text())["url"]
        viewers = [FoxgloveClient(url), FoxgloveClient(url, read=False)]
    out, err = p.communicate(timeout=seconds * 5 + 180)
    if p.returncode != 0:
        raise SystemExit(f"dess run failed ({p.returncode}): {err[-1000:]}")
    s = json.loads(out)
    for v in viewers:
        v.close()
    return {"live": live, "p50": s["realtime"]["loop_ms"]["p50"], "p99": s["realtime"]["loop_ms"]["p99"],
            "misses": s["deadline_misses"], "viewer_messages": len(viewers[0].messages) if viewers else 0}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--pairs", type=int, default=3)
    a = ap.parse_args()
    res = []
    with tempfile.TemporaryDirectory() as d:
        for k in range(a.pairs):
            for live in ((False, True) if k % 2 == 0 else (True, False)):
                r = one(Path(d), a.seconds, live, k)
                res.append(r)
                print(f"  {'live ' if live else 'plain'}: loop p50 {r['p50']:.2f} ms p99 {r['p99']:.2f} ms, "
                      f"misses {r['misses']}" + (f", viewer got {r['viewer_messages']} messages" if live else ""),
                      flush=True)
    med = {lv: statistics.median(r["p99"] for r in res if r["live"] is lv) for lv in (False, True)}
    print(f"real time {a.seconds:g} s x {a.pairs}: loop p99 median plain {med[False]:.2f} ms, live "
          f"{med[True]:.2f} ms: ratio {med[True] / med[False]:.2f}; misses plain "
          f"{sum(r['misses'] for r in res if not r['live'])}, live {sum(r['misses'] for r in res if r['live'])}"
          f"; load {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
