"""Golden outputs of the commands: record them before a restructure, compare after.

    python validation/golden.py record DIR     # run every command, keep the normalised outputs
    python validation/golden.py compare DIR    # run again; exit 1 and list what differs

Covers the ``--json`` of simulate, cct, eig, kron, paper (short horizon), a lockstep ``dess run``
with impairments and one with the detailed model, and report / verify of a run's log. Values
that differ from run to run (wall times, rates, run ids, paths, versions) are dropped; every
other number must be identical, bit for bit.
"""
from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

LINKS = """seed = 3
[default]
drop = 0.1
delay_ms = 20.0
jitter_ms = 10.0
[[change]]
at_s = 0.8
link = "5<->4"
drop = 1.0
"""

# name -> dess arguments ({tmp} is a scratch folder)
CASES = {
    "simulate_coop": ["simulate", "--json"],
    "simulate_pfl_drop": ["simulate", "--controller", "pfl", "--drop", "0.2", "--delay-ms", "50",
                          "--seed", "1", "--json"],
    "simulate_detailed": ["simulate", "--model", "detailed", "--pss", "pss4b", "--tf", "3", "--json"],
    "cct_coop": ["cct", "--json", "--quiet"],
    "cct_pfl_5s": ["cct", "--controller", "pfl", "--tf", "5", "--json", "--quiet"],
    "cct_islanded": ["cct", "--fault-bus", "16", "--trip", "16-19", "--json", "--quiet"],
    "eig_coop": ["eig", "--json"],
    "eig_detailed": ["eig", "--model", "detailed", "--json"],
    "kron": ["kron", "--json"],
    "paper_short": ["paper", "--tf", "2", "--tol", "0.01", "--json", "--quiet", "--no-choices", "--out", "{tmp}/paper"],
    "run_links": ["run", "--tf", "2", "--links", "{tmp}/links.toml", "--json", "--quiet", "--no-fig",
                  "--run", "gold1", "--logs", "{tmp}/logs"],
    "run_detailed": ["run", "--model", "detailed", "--tf", "1", "--json", "--quiet", "--no-fig",
                     "--run", "gold2", "--logs", "{tmp}/logs"],
    "report_links": ["report", "{tmp}/logs/gold1/run.mcap", "--json", "--out", "{tmp}/report"],
    "verify_links": ["replay", "{tmp}/logs/gold1/run.mcap", "--verify", "--json"],
}

# keys whose values change from run to run
VOLATILE = re.compile(r"(wall|elapsed|_ms$|ms_|per_s|steps_per|rate|time_s$|duration|started|"
                      r"finished|pid|version|git|path|mcap|file|dir|out|host|python|platform|"
                      r"run$|run_id|port|endpoint|hub|^agents$|cpu|rss|memory|p50|p99|latency|late)", re.I)
KEEP = {"stabilization_time_s", "saturated_time_s", "t_fault_s", "tf_s", "clear_s"}


def normalise(obj, key=""):
    if isinstance(obj, dict):
        return {k: normalise(v, k) for k, v in sorted(obj.items())
                if k in KEEP or not VOLATILE.search(k)}
    if isinstance(obj, list):
        return [normalise(v, key) for v in obj]
    if isinstance(obj, str):
        return re.sub(r"/tmp/[^\s\"']+", "<tmp>", obj)
    return obj


def run_all() -> dict:
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        Path(tmp, "links.toml").write_text(LINKS)
        env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
        for name, args in CASES.items():
            argv = [a.replace("{tmp}", tmp) for a in args]
            r = subprocess.run([sys.executable, "-m", "dess.cli", *argv], cwd=tmp, env=env,
                               capture_output=True, text=True, timeout=900)
            try:
                body = normalise(json.loads(r.stdout))
            except json.JSONDecodeError:
                body = {"stdout": r.stdout[-2000:]}
            out[name] = {"rc": r.returncode, "out": body}
            sys.stderr.write(f"{name}: rc {r.returncode}\n")
    return out


def main(argv) -> int:
    if len(argv) != 2 or argv[0] not in ("record", "compare"):
        sys.stderr.write(__doc__)
        return 2
    d = Path(argv[1])
    got = run_all()
    if argv[0] == "record":
        d.mkdir(parents=True, exist_ok=True)
        for name, v in got.items():
            (d / f"{name}.json").write_text(json.dumps(v, indent=1, sort_keys=True))
        return 0
    bad = []
    for name, v in got.items():
        ref = json.loads((d / f"{name}.json").read_text())
        if json.dumps(ref, sort_keys=True) != json.dumps(v, sort_keys=True):
            bad.append(name)
    print("identical" if not bad else "differ: " + ", ".join(bad))
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
