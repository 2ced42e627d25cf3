"""Reading a recorded run (MCAP log written by :mod:`dess.log.writer`): open it, find its
runs and scenario, and index its decoded messages by (id, step). Shared by verify, report, export
and play.

Every reader goes through :func:`dess.log.reader.read_log`, so a truncated or SIGKILLed log is read
up to its last complete chunk; ``LogData.lost`` says what was lost and every command repeats it.
"""
from __future__ import annotations

import json
from collections import Counter, defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import msgpack

from dess.config.errors import UsageError
from dess.log.reader import LogData, read_log
from dess.runtime import intake, wire

SCENARIO_RECORD = "dess.scenario"     # metadata record written by dess run (via the recorder)
RUN_RECORD = "dess.run"


def open_log(path) -> LogData:
    """Read a log: an ``.mcap`` file, the base name of a segmented run (``run.mcap`` for
    ``run-000.mcap``...), or a run directory. UsageError if it cannot be read or is not MCAP."""
    from dess.log.reader import log_files
    files = log_files(path)
    if not files[0].exists():
        raise UsageError(f"{files[0]}: no such file")
    return read_log(path)


def lost_line(log: LogData) -> str:
    """One line describing what a damaged log lost ('' for a complete log)."""
    if log.complete:
        return ""
    return f"log {log.path} is incomplete: {log.lost}"


def _unpack(payload: bytes):
    try:
        return msgpack.unpackb(payload, raw=False, strict_map_key=False)
    except Exception:
        return None


def _meta_json(rec: dict):
    """A metadata record's value: ``{"json": text}`` -> the parsed JSON; else the str map with
    JSON-looking values parsed."""
    if set(rec) == {"json"}:
        return json.loads(rec["json"])
    out = {}
    for k, v in rec.items():
        try:
            out[k] = json.loads(v)
        except (TypeError, ValueError):
            out[k] = v
    return out


def scenario_of(log: LogData):
    """The run's Scenario from the log's ``dess.scenario`` metadata; UsageError if absent."""
    from dess.config.scenario import Scenario
    rec = log.metadata.get(SCENARIO_RECORD)
    if rec is None:
        raise UsageError(f"{log.path} has no {SCENARIO_RECORD} metadata record (not written "
                         f"by dess run?): the scenario is needed")
    try:
        d = _meta_json(rec)
    except ValueError as e:
        raise UsageError(f"{log.path}: metadata {SCENARIO_RECORD} is not valid JSON: {e}") from None
    if not isinstance(d, dict):
        raise UsageError(f"{log.path}: metadata {SCENARIO_RECORD} is not a JSON object")
    try:
        return Scenario.from_dict(d)
    except UsageError as e:
        raise UsageError(f"{log.path}: metadata {SCENARIO_RECORD}: {e}") from None
    except (TypeError, ValueError) as e:
        raise UsageError(f"{log.path}: metadata {SCENARIO_RECORD} is not a scenario: {e}") from None


@dataclass
class RunMessages:
    """The decoded messages of one run in a log, indexed by (id, step)."""
    run: str
    meas: dict = field(default_factory=dict)            # (i, k) -> meas msg (first seen)
    setpoints: dict = field(default_factory=lambda: defaultdict(list))   # (i, k) -> [msg, ...]
    used: dict = field(default_factory=dict)            # (i, k) -> used msg (first seen)
    status: list = field(default_factory=list)          # [(msg, raw map)] in log order
    counts: Counter = field(default_factory=Counter)    # kind -> messages
    bad: int = 0                                        # rejected (see rejections)
    rejections: intake.Rejections = field(default_factory=intake.Rejections)
    duplicates: int = 0
    # log positions (index in log.messages), for telling what the plant used from what it ignored
    setpoint_pos: dict = field(default_factory=lambda: defaultdict(list))  # (i, k) -> [pos, ...]
    meas_at: dict = field(default_factory=dict)         # k -> position of the first meas of step k
    status_at: dict = field(default_factory=dict)       # k -> position of the first status of step k
    links: list = field(default_factory=list)           # the plant's link confirmations, log order


def runs_in(log: LogData) -> list[str]:
    runs = set()
    for topic in log.channels:
        try:
            runs.add(wire.parse_key(topic)[0])
        except wire.WireError:
            pass
    return sorted(runs)


def pick_run(log: LogData, run: str | None) -> str:
    runs = runs_in(log)
    if run is not None:
        if run not in runs:
            raise UsageError(f"run {run!r} is not in {log.path} (runs: {', '.join(runs) or 'none'})")
        return run
    if not runs:
        raise UsageError(f"{log.path} holds no dess messages")
    if len(runs) > 1:
        raise UsageError(f"{log.path} holds several runs ({', '.join(runs)}): choose one with --run")
    return runs[0]


def index_run(log: LogData, run: str, n_steps: int | None = None) -> RunMessages:
    """The run's messages through the live receivers' decoder (:func:`dess.runtime.wire.decode_key`,
    same size limit): what a process rejected is rejected here too (``bad``, and per reason and
    sender in ``rejections``), also steps beyond the horizon ``n_steps``; statuses are those that
    continue the plant's status stream (:class:`dess.runtime.intake.StatusStream`)."""
    rm = RunMessages(run)
    stream = intake.StatusStream(run, n_steps, rm.rejections)
    for pos, (topic, _log_ns, _pub_ns, payload) in enumerate(log.messages):
        try:
            r, kind, i = wire.parse_key(topic)
        except wire.WireError:
            continue
        if r != run:
            continue
        try:
            kind, i, msg = wire.decode_key(topic, payload, run=run)
            if n_steps is not None and kind != "config" and msg["k"] >= n_steps:
                raise wire.WireError(f"step {msg['k']} beyond the run's {n_steps} steps",
                                     "ahead")
        except wire.WireError as e:
            rm.bad += 1
            rm.rejections.add(e.reason, intake.sender_of(topic), str(e))
            continue
        if kind == "status":
            if stream.offer(payload) is None:
                rm.bad += 1
                continue
        rm.counts[kind] += 1
        if kind == "meas":
            rm.meas_at.setdefault(msg["k"], pos)
            key = (i, msg["k"])
            if key in rm.meas:
                rm.duplicates += 1
            else:
                rm.meas[key] = msg
        elif kind == "setpoint":
            rm.setpoints[(i, msg["k"])].append(msg)
            rm.setpoint_pos[(i, msg["k"])].append(pos)
            if "used" in msg:                    # the used map rides in the setpoint
                rm.used.setdefault((i, msg["k"]), msg)
        elif kind == "used":                     # older logs: a message of its own
            key = (i, msg["k"])
            if key in rm.used:
                rm.duplicates += 1
            else:
                rm.used[key] = msg
        elif kind == "links":
            if msg.get("origin") == "plant":      # what the plant applied (not the requests)
                rm.links.append(msg)
        elif kind == "status":
            rm.status_at.setdefault(msg["k"], pos)
            rm.status.append((msg, msg))          # (decoded, as the fields the report reads)
    return rm

