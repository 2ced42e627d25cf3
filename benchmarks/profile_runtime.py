"""Where one lockstep step's CPU goes, per process (printed, never asserted).

Runs ``dess run --tf T --no-fig`` with every Python process of the run (launcher, plant + hub,
ten agents, recorder) under cProfile on the thread CPU clock (``time.thread_time``: CPU, not
wall time, so preemption on a loaded host does not count), its main loop only (the
profiler is switched on in the loop function), and reads the CPU each of its threads took during
the loop from ``/proc/self/task`` (the main thread runs dess's Python;
the others are Zenoh's Rust runtime: receive, transmit, routing). Prints, per role, the CPU
per step of the main thread and of Zenoh's threads during the process's loop, and the functions with the most own CPU
in the main thread, in microseconds per step (summed over the ten agents).

cProfile's own cost inflates call-heavy Python (roughly 1.5-2x here): read the shares, not
the absolute figures; the benchmark (``bench_runtime.py``) gives the real CPU per step.
``--no-profile``: no profiler, only each role's main thread and Zenoh's threads, CPU and context
switches (voluntary: it waited; involuntary: it was preempted) per step - the real figures, the
same split ``benchmarks/zenoh_loop.py`` prints for the bare loop.

    python benchmarks/profile_runtime.py [--tf 20] [--top 25] [--keep DIR] [--no-profile]
"""
from __future__ import annotations

import argparse
import collections
import json
import os
import pstats
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

SITECUSTOMIZE = r'''
# profile the main loop of each dess process only (not its start-up or its close)
import importlib.abc, json, os, sys, time
_out = os.environ.get("DESS_CPROFILE_DIR")
_off = os.environ.get("DESS_CPROFILE_OFF") == "1"       # the thread figures only
TARGETS = {"agents.agent": ("Agent", "run_loop"), "plant_server.server": ("PlantServer", "run_loop"),
           "dess.log.recorder": ("_Recorder", "serve")}


def _threads():
    tck = os.sysconf("SC_CLK_TCK")
    out = {}
    for tid in os.listdir("/proc/self/task"):
        try:
            with open(f"/proc/self/task/{tid}/stat") as f:
                raw = f.read()
            v = raw.rsplit(")", 1)[1].split()
            with open(f"/proc/self/task/{tid}/status") as f:
                st = dict(line.split(":", 1) for line in f.read().splitlines() if ":" in line)
            out[tid] = (raw[raw.index("(") + 1:raw.rindex(")")], (int(v[11]) + int(v[12])) / tck,
                        int(st["voluntary_ctxt_switches"]), int(st["nonvoluntary_ctxt_switches"]))
        except (OSError, ValueError, KeyError):
            pass
    return out


def _patch(mod):
    cls_name, meth = TARGETS[mod.__name__]
    cls = getattr(mod, cls_name)
    orig = getattr(cls, meth)

    def wrapped(self, *a, **k):
        import cProfile
        prof = cProfile.Profile(time.thread_time)
        t0 = _threads()
        if not _off:
            prof.enable()
        try:
            return orig(self, *a, **k)
        finally:
            prof.disable()
            t1 = _threads()
            tag = str(os.getpid())
            if not _off:
                prof.dump_stats(os.path.join(_out, tag + ".prof"))
            th = {tid: (name, cpu - t0.get(tid, (name, 0.0, 0, 0))[1],
                        vol - t0.get(tid, (name, 0.0, 0, 0))[2], inv - t0.get(tid, (name, 0.0, 0, 0))[3])
                  for tid, (name, cpu, vol, inv) in t1.items()}
            with open(os.path.join(_out, tag + ".json"), "w") as f:
                json.dump({"argv": sys.argv, "pid": os.getpid(), "role": mod.__name__,
                           "threads": th}, f)
    setattr(cls, meth, wrapped)


class _Finder(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path, target=None):
        if name not in TARGETS:
            return None
        for f in sys.meta_path:
            if f is self:
                continue
            spec = f.find_spec(name, path, target) if hasattr(f, "find_spec") else None
            if spec is not None:
                break
        else:
            return None
        loader = spec.loader
        exec_module = loader.exec_module

        def exec_and_patch(module):
            exec_module(module)
            _patch(module)
        loader.exec_module = exec_and_patch
        return spec


if _out:
    sys.meta_path.insert(0, _Finder())
'''

LOOPS = {"agent": "run_loop", "plant": "run_loop", "record": "serve"}
ROLES = {"agents.agent": "agent", "plant_server.server": "plant", "dess.log.recorder": "record"}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tf", type=float, default=20.0, help="simulated seconds (default 20)")
    ap.add_argument("--top", type=int, default=25)
    ap.add_argument("--keep", default=None, help="keep the profiles in this folder")
    ap.add_argument("--no-profile", action="store_true",
                    help="no cProfile: the thread CPU and context switches per step only")
    ap.add_argument("--no-batch", action="store_true", help="dess run --no-batch")
    ap.add_argument("--dess-arg", action="append", default=[], metavar="ARG",
                    help="one more argument for dess run (repeatable), e.g. --dess-arg=--no-acl-count")
    a = ap.parse_args(argv)
    work = Path(a.keep) if a.keep else Path(tempfile.mkdtemp(prefix="dess-prof-"))
    prof = work / "prof"
    site = work / "site"
    prof.mkdir(parents=True, exist_ok=True)
    site.mkdir(parents=True, exist_ok=True)
    (site / "sitecustomize.py").write_text(SITECUSTOMIZE)
    env = dict(os.environ, DESS_CPROFILE_DIR=str(prof), DESS_CPROFILE_OFF=str(int(a.no_profile)),
               PYTHONPATH=os.pathsep.join([str(site), str(REPO), os.environ.get("PYTHONPATH", "")]))
    p = subprocess.run([sys.executable, "-m", "dess.cli", "run", "--json", "--quiet", "--no-fig",
                        "--tf", str(a.tf), *(["--no-batch"] if a.no_batch else []), *a.dess_arg],
                       cwd=work, env=env, capture_output=True, text=True)
    if p.returncode != 0:
        sys.exit(f"dess run failed ({p.returncode}): {p.stderr[-2000:]}")
    s = json.loads(p.stdout)
    n = s["steps"]
    how = "without a profiler" if a.no_profile else "under cProfile (thread CPU clock)"
    print(f"dess run --tf {a.tf:g} {how}: {n} steps, "
          f"{s['steps_per_s']:.0f} steps/s, load average {os.getloadavg()[0]:.1f}")
    groups: dict[str, list] = collections.defaultdict(list)
    for meta in prof.glob("*.json"):
        info = json.loads(meta.read_text())
        groups[ROLES[info["role"]]].append((info, prof / (meta.stem + ".prof")))
    for role in ("plant", "agent", "record"):
        items = groups.get(role, [])
        if not items:
            continue
        main_cpu = zen = 0.0
        sw = dict.fromkeys(("main_vol", "main_invol", "zenoh_vol", "zenoh_invol"), 0)
        names: collections.Counter = collections.Counter()
        st = None
        for info, pf in items:
            pid = str(info["pid"])
            for tid, (name, cpu, vol, inv) in info["threads"].items():
                who = "main" if tid == pid else "zenoh"
                sw[f"{who}_vol"] += vol
                sw[f"{who}_invol"] += inv
                if tid == pid:
                    main_cpu += cpu
                else:
                    zen += cpu
                    names[name.rstrip("0123456789-")] += cpu
            if not a.no_profile:
                st = pstats.Stats(str(pf)) if st is None else st.add(str(pf))
        us = 1e6 / n
        if a.no_profile:
            print(f"  {role} ({len(items)}): main thread {main_cpu * us:.0f} us/step "
                  f"({sw['main_vol'] / n:.2f} voluntary, {sw['main_invol'] / n:.2f} involuntary "
                  f"switches), Zenoh's threads {zen * us:.0f} us/step ({sw['zenoh_vol'] / n:.2f}, "
                  f"{sw['zenoh_invol'] / n:.2f}; " + ", ".join(
                      f"{k} {v * us:.0f}" for k, v in names.most_common(4)) + ")")
            continue
        loop = [(v[3], f) for f, v in st.stats.items() if f[2] == LOOPS[role]
                and ("agent" in f[0] or "plant_server" in f[0] or "recorder" in f[0])]
        loop_cpu = max(loop)[0] if loop else float("nan")
        print(f"\n== {role} ({len(items)} process{'es' if len(items) > 1 else ''}), its loop "
              f"({LOOPS[role]}) only: main thread {main_cpu * us:.0f} us/step "
              f"(profiled: {loop_cpu * us:.0f}); Zenoh's threads "
              f"{zen * us:.0f} us/step (" + ", ".join(f"{k} {v * us:.0f}" for k, v in
                                                    names.most_common(6)) + ")")
        rows = sorted(st.stats.items(), key=lambda kv: -kv[1][2])
        shown = 0
        for (fn, line, func), (cc, nc, tt, ct, _callers) in rows:
            if "<frozen" in fn or "importlib" in fn:
                continue
            short = fn.replace(str(REPO) + "/", "")
            short = short.split("site-packages/")[-1]
            print(f"   {tt * us:8.1f} us own  {ct * us:8.1f} us incl  {nc / n:7.1f} calls  "
                  f"{func} ({short}:{line})")
            shown += 1
            if shown >= a.top:
                break


if __name__ == "__main__":
    main()
