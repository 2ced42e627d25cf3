"""N agent processes on these cores (printed, never asserted).

    python benchmarks/bench_nagents.py                       # NPCC 140-bus, 48 agents (ANDES)
    python benchmarks/bench_nagents.py --case tests/data/kundur --dyr ''   # any case
    python benchmarks/bench_nagents.py --importtime          # where an agent's start-up goes

``dess run --case npcc.raw --dyr npcc_full.dyr --model classical`` (the files of the installed
ANDES, andes/cases/npcc/) for the 10-s scenario: N agent processes + plant + recorder. Printed:
total wall time (start included; target <= 60 s), the start-up (launch to the first step), the
lockstep steps/s of the plant's loop, the peak of the summed resident memory (RSS) of every
process of the run (sampled every 0.1 s), and whether the trajectory equals ``dess simulate``'s
bit for bit. ``--importtime``: the cumulative import time of an agent process's modules
(``python -X importtime``), the largest first. Timing figures depend on the machine's load (2
cores shared here): compare figures of one invocation.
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


def andes_case(name: str) -> str:
    import andes                                    # only to find its case folder
    return str(Path(andes.__file__).parent / "cases" / name)


def _tree(root: int) -> list[int]:
    """root and all its descendants (from /proc)."""
    kids: dict[int, list[int]] = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as f:
                    ppid = int(f.read().split(")")[-1].split()[1])
                kids.setdefault(ppid, []).append(int(d))
            except (OSError, ValueError, IndexError):
                pass
    out, todo = [], [root]
    while todo:
        p = todo.pop()
        out.append(p)
        todo += kids.get(p, [])
    return out


def _cpu_s(pid: int) -> float | None:
    try:
        with open(f"/proc/{pid}/stat") as f:
            v = f.read().split(")")[-1].split()
        return (int(v[11]) + int(v[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return None


def _cmd(pid: int) -> str:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return f.read().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return ""


def _rss_mb(pid: int) -> float:
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        pass
    return 0.0


def run_once(cwd: Path, args: list[str]) -> dict:
    t0 = time.monotonic()
    p = subprocess.Popen([sys.executable, "-m", "dess.cli", "run", "--json", "--no-fig", *args],
                         cwd=cwd, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True)
    marks: dict = {}
    lines: list[str] = []

    def watch():
        for line in p.stderr:
            lines.append(line)
            if "agents " in line and "plant pid" in line and "started" not in marks:
                marks["started"] = time.monotonic() - t0          # all processes launched
            if re.search(r"step 1/", line) and "first_step" not in marks:
                marks["first_step"] = time.monotonic() - t0

    th = threading.Thread(target=watch, daemon=True)
    th.start()
    out: list[str] = []
    rd = threading.Thread(target=lambda: out.append(p.stdout.read()), daemon=True)
    rd.start()
    peak, n_proc, peak_by_role = 0.0, 0, {}
    cpu: dict[int, float] = {}               # pid -> the last CPU seconds seen
    role: dict[int, str] = {}
    while p.poll() is None:
        pids = _tree(p.pid)
        each = {q: _rss_mb(q) for q in pids}
        rss = sum(each.values())
        if rss > peak:
            peak, n_proc = rss, len(pids)
            peak_by_role = {}
            for q, m in each.items():
                peak_by_role.setdefault(role.get(q, "?"), []).append(m)
        for q in pids:
            c = _cpu_s(q)
            if c is not None:
                cpu[q] = c
                if q not in role or (role[q] == "launcher" and q != p.pid):   # forked, not exec'd yet
                    cmd = _cmd(q)
                    role[q] = ("agent" if " agent " in cmd else "plant" if " plant " in cmd
                               else "recorder" if " record " in cmd else "launcher")
        time.sleep(0.1)
    wall = time.monotonic() - t0
    rd.join(10)
    th.join(10)
    if p.returncode != 0:
        sys.exit(f"dess run failed ({p.returncode}):\n" + "".join(lines[-20:]))
    by_role: dict[str, list[float]] = {}
    for q, c in cpu.items():
        by_role.setdefault(role.get(q, "launcher"), []).append(c)
    return {"summary": json.loads(out[0]), "wall_s": wall, "peak_rss_mb": peak,
            "processes_at_peak": n_proc, "cpu_by_role": by_role,
            "rss_by_role_at_peak": peak_by_role, **marks}


def agents_loop_cpu(run_dir: Path) -> list[float]:
    """Each agent's CPU inside its loop (its exit report in agent<i>.log)."""
    out = []
    for f in run_dir.glob("agent*.log"):
        m = re.search(r"cpu ([0-9.]+) s", f.read_text(errors="replace"))
        if m:
            out.append(float(m[1]))
    return out


def importtime(top: int = 15) -> None:
    """Cumulative import times of what an agent process imports (dess agent's path)."""
    code = ("import dess.cli, dess.commands.runtime, agents.agent, agents.core, "
            "dess.runtime.links, dess.runtime.links_config, topology.graph, zenoh")
    r = subprocess.run([sys.executable, "-X", "importtime", "-c", code], env=_env(),
                       capture_output=True, text=True)
    rows = []
    for line in r.stderr.splitlines():
        m = re.match(r"import time:\s+(\d+) \|\s+(\d+) \|(\s*)(\S+)", line)
        if m:
            rows.append((int(m[2]) / 1e3, len(m[3]), m[4]))
    t = time.perf_counter()
    subprocess.run([sys.executable, "-c", code], env=_env(), check=True)
    wall = time.perf_counter() - t
    print(f"agent imports: {wall * 1e3:.0f} ms wall for one interpreter (python start included); "
          f"numpy imported: {any(n == 'numpy' for _c, _d, n in rows)}")
    for c, _d, name in sorted((r for r in rows if r[1] <= 3), reverse=True)[:top]:
        print(f"  {c:8.1f} ms  {name}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--case", default=None, help="default: ANDES's npcc/npcc.raw")
    ap.add_argument("--dyr", default=None, help="default: ANDES's npcc/npcc_full.dyr ('' none)")
    ap.add_argument("--model", default="classical")
    ap.add_argument("--tf", default="10")
    ap.add_argument("--extra", default="", help="more dess run options, e.g. '--fault-bus 5'")
    ap.add_argument("--importtime", action="store_true", help="only the import-time table")
    ap.add_argument("--no-compare", action="store_true", help="skip the in-process comparison")
    a = ap.parse_args(argv)
    if a.importtime:
        importtime()
        return 0
    case = a.case or andes_case("npcc/npcc.raw")
    dyr = a.dyr if a.dyr is not None else andes_case("npcc/npcc_full.dyr")
    args = ["--case", case, *(["--dyr", dyr] if dyr else []), "--model", a.model, "--tf", a.tf,
            *a.extra.split()]
    with tempfile.TemporaryDirectory() as d:
        r = run_once(Path(d), [*args, "--run", "bench"])
        s = r["summary"]
        n = len(s["agents"])
        print(f"dess run {' '.join(args)}")
        print(f"  {n} agent processes + plant + recorder (+ launcher), {s['steps']} steps, "
              f"complete {s['complete']}, deadline misses {s['deadline_misses']}")
        print(f"  wall total {r['wall_s']:.1f} s (target <= 60 s; dess's own figure "
              f"{s['wall_total_s']:.1f} s); processes launched at {r.get('started', float('nan')):.1f} s, "
              f"first step at {r.get('first_step', float('nan')):.1f} s")
        print(f"  lockstep loop {s['steps_per_s']} steps/s ({s['wall_s']:.1f} s for the steps)")
        print(f"  peak memory {r['peak_rss_mb']:.0f} MB summed RSS over {r['processes_at_peak']} "
              f"processes ({r['peak_rss_mb'] / max(1, r['processes_at_peak']):.0f} MB each on "
              f"average; shared pages counted in each): " + ", ".join(
                  f"{k} {sum(v) / len(v):.0f} MB" + (f" x {len(v)}" if len(v) > 1 else "")
                  for k, v in sorted(r["rss_by_role_at_peak"].items())))
        cr = r["cpu_by_role"]
        print("  CPU by role (s, sampled every 0.1 s): " + ", ".join(
            f"{k} {sum(v):.1f}" + (f" ({len(v)} processes)" if len(v) > 1 else "")
            for k, v in sorted(cr.items())))
        loop = agents_loop_cpu(Path(d) / "logs" / "bench")
        if loop and cr.get("agent"):
            tot = sum(cr["agent"])
            print(f"  agents: {tot / len(cr['agent']):.2f} s CPU each, of which "
                  f"{sum(loop) / len(loop):.2f} s in the loop and {(tot - sum(loop)) / len(cr['agent']):.2f} s "
                  f"start-up and exit (python, imports, session, declarations)")
        if not a.no_compare:
            import numpy as np
            from dess.config.scenario import Scenario
            from dess.studies.simulate import simulate
            out = Path(d) / "logs" / "bench"
            sc = Scenario.from_dict(json.loads((out / "scenario.json").read_text()))
            t = time.perf_counter()
            ref = simulate(sc)
            t_in = time.perf_counter() - t
            tr = np.load(out / "trajectory.npz")
            same = (tr["delta"].shape == ref.delta.shape and np.array_equal(tr["delta"], ref.delta)
                    and np.array_equal(tr["P_s"], ref.P_s))
            print(f"  lockstep equals in process bit for bit: {same} (dess simulate: "
                  f"{t_in:.2f} s, case load and compile included)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
