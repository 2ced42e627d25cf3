"""What a SIGKILLed recorder costs the log: real ``dess run`` runs (lockstep and real time), the
recorder SIGKILLed mid-run; the launcher restarts it.

    python benchmarks/bench_faults.py [--repeat N] [--tf-lockstep 40] [--tf-realtime 8]

For each run it prints, in steps and in wall seconds:
  * lost to the default reader: from the last message of the closed segments to the kill (what
    ``mcap.reader.make_reader`` opens before ``dess recover``: the open segment is truncated);
  * lost to dess's reader / after ``dess recover``: from the last flushed chunk to the kill;
  * the restart gap: steps the plant ran with no recorder (from the kill to the new recorder's
    first status).
The step at the kill is the launcher's (its status stream when it saw the death: a few ms
late). Figures only; nothing is asserted; the host's load changes them (compare ratios of one run).
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _pid_of(run: str, cmd: str) -> int | None:
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            c = [x.decode(errors="replace") for x in open(f"/proc/{d}/cmdline", "rb").read().split(b"\0")]
        except OSError:
            continue
        if run in c and "dess.cli" in c and c[c.index("dess.cli") + 1] == cmd:
            return int(d)
    return None


def one(tmp: Path, run: str, tf: float, realtime: bool, kill_after_s: float) -> dict:
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    args = [sys.executable, "-m", "dess.cli", "run", "--run", run, "--tf", str(tf), "--json",
            "--no-fig", "--logs", str(tmp), *(["--realtime"] if realtime else [])]
    p = subprocess.Popen(args, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lines: list[str] = []
    import threading
    threading.Thread(target=lambda: lines.extend(p.stderr), daemon=True).start()
    t_end = time.monotonic() + 90
    while p.poll() is None and time.monotonic() < t_end and \
            not any(" step " in l for l in lines):          # the run goes
        time.sleep(0.005)
    time.sleep(kill_after_s)
    pid = _pid_of(run, "record")
    os.kill(pid, signal.SIGKILL)
    p.wait(timeout=180)
    so = p.stdout.read()
    s = json.loads(so)
    gap = s["recorder_restarts"][0]
    rec = (s.get("recorder_recovered") or [{}])[-1]
    rate = s["steps"] / s["wall_s"] if s.get("wall_s") else None
    k_kill = gap["launcher_step"]
    t_closed = rec.get("t_first_s")              # first message of the open segment
    t_flushed = rec.get("t_last_s")
    steps = {
        "lost_default_reader": None if t_closed is None else k_kill - round(t_closed * 30),
        "lost_dess_reader": None if t_flushed is None else k_kill - round(t_flushed * 30),
        "restart_gap": gap.get("missing_steps"),
    }
    return {"mode": "real time" if realtime else "lockstep", "steps_per_s": rate,
            "k_kill": k_kill, "steps": steps,
            "wall_s": {k: None if v is None or not rate else round(v / rate, 3)
                       for k, v in steps.items()},
            "rc": p.returncode, "complete": s["complete"]}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--tf-lockstep", type=float, default=40.0)
    ap.add_argument("--tf-realtime", type=float, default=8.0)
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        for n in range(a.repeat):
            for rt, tf, after in ((False, a.tf_lockstep, 0.8), (True, a.tf_realtime, 2.7)):
                r = one(Path(d), f"bf{n}{int(rt)}", tf, rt, after)
                print(json.dumps(r, sort_keys=True), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
