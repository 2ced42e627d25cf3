"""The end of a ``dess run`` (:mod:`dess.apps.run`): the children's exit, then the plant's
summary completed with the launcher's part (processes, the MCAP log and its coverage, every
agent's link statistics) and written again."""
from __future__ import annotations

import json
import os
import time
from pathlib import Path

from dess.config.files import atomic_write_json
from dess.runtime.process import DISK_FULL, is_disk_full
from dess.runtime.supervisor import Child, Supervisor
from dess.apps.run_faults import RecorderWatch, log_coverage, log_part

JOIN_S_PER_STEP = 0.004         # the launcher's wait for the recorder's join, per plant step


def link_key(name: str):
    """Links "j->i" in numeric order, anything else after them."""
    try:
        return tuple(int(x) for x in name.split("->"))
    except ValueError:
        return (1 << 30, name)


def merge_link_stats(out: Path, ids, setpoint_links) -> dict:
    """``links``: every agent's Receiver statistics and the plant's setpoint links, one map."""
    links, missing, faults, rejections = {}, [], {}, {}
    for i in ids:
        try:
            d = json.loads((out / f"agent{i}.links.json").read_text())
        except (OSError, json.JSONDecodeError):
            missing.append(i)
            continue
        if isinstance(d, dict) and d.get("controller_faults"):
            faults[str(i)] = {"count": d["controller_faults"], "first": d.get("controller_first_fault")}
        if isinstance(d, dict) and isinstance(d.get("links"), dict):
            links.update(d["links"])
        if isinstance(d, dict) and isinstance(d.get("rejections"), dict):
            rejections[str(i)] = d["rejections"]
    if setpoint_links:
        links.update(setpoint_links)
    res = {"links": {k: links[k] for k in sorted(links, key=link_key)} or None,
           "agent_rejections": rejections}
    if faults:
        res["controller_faults"] = faults
    if missing:
        res["link_stats_missing"] = missing
    return res


def finish(sup: Supervisor, plant: Child, recw: RecorderWatch, ids, ep: str, out: Path,
           t_start: float, external=(), insecure: bool = False,
           n_steps: int = 0) -> tuple[dict, str | None, int]:
    """The children's exit, then the plant's summary completed with the launcher's part
    (processes, MCAP, message counts, link statistics): (summary, error, exit code)."""
    # it stops by itself after the final status, once it has joined its segments into one
    # file (measured: about 4 s for 3000 steps on a loaded host): time for that
    sup.wait_exit([recw.child], 10.0 + JOIN_S_PER_STEP * n_steps)
    sup.wait_exit(sup.agents(), 3.0)    # exit when the plant's token goes
    rec_stuck = recw.child.poll() is None and recw.child.cause()
    sup.teardown(plant_grace=1.0, agent_grace=5.0, recorder_grace=5.0)   # time to clean up
    rec = recw.child
    late = recw.restarts and rec.rc == 2     # restarted as the run ended: the hub was gone
    if late:
        recw.restarts[-1]["not_restarted"] = f"the run ended first: {rec.cause()}"
    summary = json.loads((out / "summary.json").read_text())
    summary.update(log_part(out, recw))
    summary.update({
        "agents": {str(i): c.pid for i, c in zip(ids, sup.agents())},
        "agent_exit_codes": {str(i): c.rc for i, c in zip(ids, sup.agents())},
        "pids": {"launcher": os.getpid(), "plant": plant.pid, "recorder": rec.pid},
        "recorder_exit_code": rec.rc,
        "hub": ep,
        "insecure": insecure,
        "access": None if insecure else str(out / "access"),
        "logs": str(out),
        "wall_total_s": round(time.monotonic() - t_start, 3),
    })
    failed = {n: c.cause() for n, c in sup.children.items() if c.rc not in (0, None)}
    if failed:                          # an agent killed mid-run, ...: how each one ended
        summary["process_failures"] = failed
    if external:
        summary["external_agents"] = sorted(external)
    summary.update(merge_link_stats(out, ids, summary.get("setpoint_links")))
    summary.setdefault("files", {})["mcap"] = summary["mcap"]
    # the log holds the whole run, or the run says it does not: the plant's steps it lacks
    cov = log_coverage(out, summary["run"], int(summary.get("steps") or 0),
                       range(1, int((summary.get("graph") or {}).get("agents") or len(ids)) + 1))
    summary["log_steps"] = cov
    summary["log_complete"] = cov["missing"] == 0 and "error" not in cov
    if not summary["log_complete"]:
        summary["complete"] = False
    error = None
    if rec_stuck:
        error = f"recorder did not finish after the run's end ({rec_stuck}): stopped"
    elif rec.rc not in (0, None) and not late:
        error = f"recorder {rec.cause()}"
    if error:
        summary["error"] = error
    elif str(summary.get("error", "")).startswith(DISK_FULL):     # the plant's outputs
        error = f"plant: {summary['error']}"
    if summary.get("recorder_join_error"):
        summary["complete"] = False
        error = error or f"the log's segments could not be joined into run.mcap: " \
                         f"{summary['recorder_join_error']} (they stay: dess recover)"
    try:
        atomic_write_json(out / "summary.json", summary)
    except OSError as e:
        if not is_disk_full(e):
            raise
        error = error or f"{DISK_FULL}: summary.json not written ({e.strerror})"
    if error:
        return summary, error, 1
    return summary, None, 0 if summary.get("complete") else 1
