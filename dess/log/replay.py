"""Working with recorded runs (MCAP logs written by :mod:`dess.log.recorder`): re-publish, verify,
report and export. The CLI is :mod:`dess.cmd_replay` (``dess replay | report | export``).

Every function reads the log with :func:`dess.log.reader.read_log`, so a truncated or SIGKILLed
log is read up to its last complete chunk; ``LogData.lost`` says what was lost and every
command repeats it.

Verify (:func:`verify`) - re-running the controllers offline
-------------------------------------------------------------
For each agent i a fresh :class:`agents.core.AgentCore` is built from the scenario stored in
the log's metadata (record ``dess.scenario``, written by ``dess run``) and its control law
:meth:`AgentCore.compute` is called on the recorded inputs of each step k, in step order:

* the agent's ``used`` record of step k is the ``used`` map of its setpoint (in logs written
  before that, a ``used`` message of its own);
* own input: generator i's ``meas`` of step k (of step ``used[str(i)]`` if the ``used`` record
  names its own id - an impaired own link);
* neighbour inputs: for each neighbour j in the agent's ``used`` record of step k, in
  neighbour-id order, ``d_omega`` of generator j's ``meas`` at the step given there (``nil`` =
  not used: left out, exactly as ``AgentCore.step`` leaves it out).

The controllers have state (the PI integral, PFL's angle), so the replayed sequence must be
the sequence of calls the agent made:

* a step is *computed* by the agent iff the log holds its ``setpoint`` (or, in older logs, its
  ``used``) message for it; only computed steps are replayed. Steps the agent did not compute
  (a real-time agent that skipped to its newest measurement, a dead agent) are not stepped,
  because the agent did not step either;
* in older logs, a computed step whose setpoint is missing (but whose ``used`` is there) is
  still replayed - the state after it matters - and simply not compared;
* a computed step whose inputs are missing (no ``used`` record for a neighbour-using
  controller, or a referenced ``meas`` not in the log) leaves the controller state unknown: that
  step and every later step of that agent are *unchecked* (counted, with the reason);
* an agent that may have been restarted (listed ``dead`` in a plant status between two of its
  steps, or its setpoint's cumulative ``rejected`` counter going down) is replayed both ways -
  from a fresh controller, as a new process starts, and continuing - and the hypothesis that
  reproduces the recorded setpoint of that step is kept (without a setpoint: the fresh one).

Bit for bit: ``P_s`` is compared as IEEE-754 bits (so ``-0.0 != 0.0``) and ``saturated`` as a
boolean. The first mismatch (lowest step, then lowest agent) is reported.

Report (:func:`report`) - metrics from the log alone
----------------------------------------------------
Speeds ``d_omega`` at the sample instants t_k come from the ``meas`` messages. Rotor angles come
from the plant status field ``delta`` (10 floats, rad, the state after step k, i.e. at t_{k+1});
the status also carries the speeds after the step (so the rows reach t_N, the end of the
horizon) and the largest angle spread and speed deviation over the step's integration steps
(``spread_max``, ``d_omega_max``), from which the report takes the maximum angle spread, the
stability verdict and the maximum frequency deviation: the same values as the plant's
``summary.json`` and ``dess simulate``. In older logs without these fields the angles are
approximated: the initial angles of the scenario's power flow plus the trapezoidal integral of
the sampled speeds (this is said in the output, and the angle metrics are then approximate),
and the extremes are those of the sample instants (slightly smaller than the plant's). The
stabilisation time is always interpolated between sample instants. Storage power: the
setpoints as sent by the agents, held when one is missing and clipped to the limit as the plant
does. Inertias and bus numbers come from the case data (``plant_server.case``). The metrics are
those of :func:`plant_server.metrics.summarize`.

Replay (:func:`publish`) - like ``ros2 bag play``
-------------------------------------------------
Each recorded payload is put, unchanged, on its recorded key, paced by the recorded
``log_time`` (receive wall time) divided by ``rate`` (or by the simulated time with
``clock="sim"``), or as fast as possible. ``start``/``end`` select by *simulated* time (the
message's ``t``, stored as MCAP publish_time); a message without a simulated time takes that of
the message before it in the log.

Export (:func:`export_json`, :func:`export_csv`)
------------------------------------------------
A JSON-encoded MCAP copy (message encoding ``json``, schema encoding ``jsonschema`` with the
recorded JSON schemas) that Foxglove shows as is, and one CSV per topic.
"""
from __future__ import annotations

import base64
import copy
import csv
import fnmatch
import json
import math
import os
import shutil
import struct
import sys
import time
from collections import Counter, defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import msgpack

from dess.runtime import wire
from dess.config.errors import UsageError
from dess.log.reader import LogData, read_log

SCENARIO_RECORD = "dess.scenario"     # metadata record written by dess.launch (via the recorder)
RUN_RECORD = "dess.run"


# ============================================================================ loading

def open_log(path) -> LogData:
    """Read a log: an ``.mcap`` file, or a run directory holding ``run.mcap``. UsageError if it
    cannot be read or is not MCAP."""
    p = Path(path)
    if p.is_dir():
        cand = p / "run.mcap"
        if not cand.is_file():
            raise UsageError(f"{p} is a directory without run.mcap")
        p = cand
    elif not p.exists():
        raise UsageError(f"{p}: no such file")
    return read_log(p)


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
    bad: int = 0                                        # did not decode
    duplicates: int = 0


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


def index_run(log: LogData, run: str) -> RunMessages:
    rm = RunMessages(run)
    for topic, _log_ns, _pub_ns, payload in log.messages:
        try:
            r, kind, i = wire.parse_key(topic)
        except wire.WireError:
            continue
        if r != run:
            continue
        obj = _unpack(payload)
        try:
            if obj is None:
                raise wire.WireError("not msgpack")
            msg = wire.check(kind, obj, run=run)
            if i is not None and msg["i"] != i:
                raise wire.WireError("id does not match the key")
        except wire.WireError:
            rm.bad += 1
            continue
        rm.counts[kind] += 1
        if kind == "meas":
            key = (i, msg["k"])
            if key in rm.meas:
                rm.duplicates += 1
            else:
                rm.meas[key] = msg
        elif kind == "setpoint":
            rm.setpoints[(i, msg["k"])].append(msg)
            if "used" in msg:                    # the used map rides in the setpoint
                rm.used.setdefault((i, msg["k"]), msg)
        elif kind == "used":                     # older logs: a message of its own
            key = (i, msg["k"])
            if key in rm.used:
                rm.duplicates += 1
            else:
                rm.used[key] = msg
        elif kind == "status":
            rm.status.append((msg, obj))
    return rm


# ============================================================================ verify

def _bits(x: float) -> str:
    return struct.pack(">d", float(x)).hex()


@dataclass
class Mismatch:
    agent: int
    step: int
    t: float
    field: str
    expected: object
    got: object

    def as_dict(self) -> dict:
        d = {"agent": self.agent, "step": self.step, "t": self.t, "field": self.field,
             "expected": self.expected, "got": self.got}
        if self.field == "P_s":
            d["expected_bits"] = _bits(self.expected)
            d["got_bits"] = _bits(self.got)
        return d

    def line(self) -> str:
        if self.field == "P_s":
            return (f"agent {self.agent}, step {self.step} (t={self.t:.4f} s): expected "
                    f"P_s={self.expected!r} (0x{_bits(self.expected)}), got {self.got!r} "
                    f"(0x{_bits(self.got)})")
        return (f"agent {self.agent}, step {self.step} (t={self.t:.4f} s): expected "
                f"{self.field}={self.expected!r}, got {self.got!r}")


def _dead_steps(rm: RunMessages) -> dict[int, list[int]]:
    """agent -> sorted steps at which a plant status listed it dead."""
    out: dict[int, list[int]] = defaultdict(list)
    for msg, _raw in rm.status:
        for i in msg.get("dead", []) or []:
            out[i].append(msg["k"])
    return {i: sorted(v) for i, v in out.items()}


def verify(log: LogData, run: str | None = None) -> dict:
    """Re-run every agent's control law on its recorded inputs (see the module docstring).

    Returns a dict: ``ok`` (no mismatch), ``checked``, ``setpoints``, ``mismatches``,
    ``first_mismatch`` (dict or None), ``unchecked`` / ``unchecked_reasons``, per-agent counts,
    ``elapsed_s``. UsageError if the log lacks what verification needs."""
    from agents.controllers import uses_neighbours
    from agents.core import AgentCore

    t0 = time.perf_counter()
    run = pick_run(log, run)
    sc = scenario_of(log)
    rm = index_run(log, run)
    if not rm.meas:
        raise UsageError(f"{log.path}: no meas messages for run {run}: nothing to verify against")
    if not rm.setpoints:
        raise UsageError(f"{log.path}: no setpoint messages for run {run}: nothing to verify")
    nb = uses_neighbours(sc.controller)
    if nb and not rm.used:
        raise UsageError(f"{log.path}: no used records for run {run} (controller "
                         f"{sc.controller!r} needs them to know which neighbour values went in)")
    dead = _dead_steps(rm)
    agents = sorted({i for i, _k in rm.setpoints} | {i for i, _k in rm.used})
    first: Mismatch | None = None
    n_mis = 0
    n_checked = 0
    n_unchecked = 0
    reasons: dict[int, str] = {}
    per_agent = {}
    restarts = {}
    for i in agents:
        steps = sorted({k for (a, k) in rm.setpoints if a == i} | {k for (a, k) in rm.used if a == i})
        core = AgentCore(i, sc, [])          # neighbours only matter for step(), not compute()
        lost_at = None
        prev_k = None
        prev_rej = None
        n_restart = 0
        a_checked = a_mis = a_unchecked = 0
        dsteps = dead.get(i, [])
        for k in steps:
            sps = rm.setpoints.get((i, k), [])
            if lost_at is not None:
                a_unchecked += len(sps)
                continue
            # a restarted agent (new process) starts from a fresh controller
            rej = next((m["rejected"] for m in sps if "rejected" in m), None)
            suspect = prev_k is not None and (
                any(prev_k <= d < k for d in dsteps)
                or (rej is not None and prev_rej is not None and rej < prev_rej))
            prev_k = k
            if rej is not None:
                prev_rej = rej
            u = rm.used.get((i, k))
            own_k = k
            if u is not None and str(i) in u["used"] and u["used"][str(i)] is None:
                # the agent had never heard its own generator (impaired own link): it sent 0
                # without stepping its controller (agents/agent.py, dess/sim.py ImpairedBus)
                for m in sps:
                    a_checked += 1
                    if _bits(m["P_s"]) != _bits(0.0) or m["saturated"]:
                        a_mis += 1
                        bad = Mismatch(i, k, m["t"], "P_s", m["P_s"], 0.0)
                        if first is None or (bad.step, bad.agent) < (first.step, first.agent):
                            first = bad
                continue
            if u is not None and str(i) in u["used"]:
                own_k = u["used"][str(i)]
            own = rm.meas.get((i, own_k))
            why = None
            vals: list[float] = []
            if own is None:
                why = f"meas of generator {i} at step {own_k} is not in the log"
            elif nb:
                if u is None:
                    why = "its used record is not in the log"
                else:
                    for j in sorted((int(x) for x in u["used"] if int(x) != i)):
                        s = u["used"][str(j)]
                        if s is None:
                            continue
                        m = rm.meas.get((j, s))
                        if m is None:
                            why = f"meas of neighbour {j} at step {s} is not in the log"
                            break
                        vals.append(m["d_omega"])
            if why is not None:
                lost_at = k
                reasons[i] = f"agent {i} from step {k}: {why}"
                a_unchecked += len(sps)
                continue
            if suspect:
                # restart or not? the hypothesis that reproduces the recorded setpoint wins
                # (a frozen agent can look dead and come back with its state); without a
                # setpoint to tell, the restart signal is believed
                fresh = AgentCore(i, sc, [])
                cont = copy.deepcopy(core)
                P_f, sat_f = fresh.compute(own, vals)
                P_c, sat_c = cont.compute(own, vals)
                ref = sps[0] if sps else None
                if ref is not None and _bits(ref["P_s"]) == _bits(P_c) and ref["saturated"] == sat_c:
                    core, P_s, sat = cont, P_c, sat_c
                else:
                    core, P_s, sat = fresh, P_f, sat_f
                    n_restart += 1
            else:
                P_s, sat = core.compute(own, vals)
            for m in sps:
                a_checked += 1
                bad = None
                if _bits(m["P_s"]) != _bits(P_s):
                    bad = Mismatch(i, k, m["t"], "P_s", m["P_s"], P_s)
                elif m["saturated"] != sat:
                    bad = Mismatch(i, k, m["t"], "saturated", m["saturated"], sat)
                if bad is not None:
                    a_mis += 1
                    if first is None or (bad.step, bad.agent) < (first.step, first.agent):
                        first = bad
        n_checked += a_checked
        n_mis += a_mis
        n_unchecked += a_unchecked
        restarts[i] = n_restart
        per_agent[str(i)] = {"steps": len(steps), "checked": a_checked, "mismatches": a_mis,
                             "unchecked": a_unchecked, "restarts": n_restart}
    n_sp = sum(len(v) for v in rm.setpoints.values())
    ks = [k for (_i, k) in rm.setpoints]
    elapsed = time.perf_counter() - t0
    revisions = None
    if n_mis:                 # a code change since the recording is the usual explanation
        from dess.log.recorder import git_revision
        rec_rev = (log.metadata.get("dess.versions") or {}).get("git_revision", "")
        revisions = {"recorded": rec_rev, "current": git_revision()}
    return {
        "log": log.path, "run": run, "complete": log.complete, "lost": log.lost,
        "controller": sc.controller, "agents": agents,
        "steps": [min(ks), max(ks)] if ks else None,
        "messages": len(log.messages), "setpoints": n_sp, "checked": n_checked,
        "mismatches": n_mis, "unchecked": n_unchecked,
        "unchecked_reasons": [reasons[i] for i in sorted(reasons)],
        "first_mismatch": first.as_dict() if first else None,
        "first_mismatch_line": first.line() if first else None,
        "ok": n_mis == 0 and n_checked > 0,
        "per_agent": per_agent,
        "restarts": sum(restarts.values()),
        "revisions": revisions,
        "elapsed_s": elapsed,
        "messages_per_s": len(log.messages) / elapsed if elapsed > 0 else None,
    }


# ============================================================================ report

def _status_delta(raw: dict, n: int):
    d = raw.get("delta") if isinstance(raw, dict) else None
    if not isinstance(d, list) or len(d) != n:
        return None
    try:
        out = [float(x) for x in d]
    except (TypeError, ValueError):
        return None
    if not all(math.isfinite(x) for x in out) or any(isinstance(x, bool) for x in d):
        return None
    return out


def _status_float(raw: dict, name: str):
    x = raw.get(name) if isinstance(raw, dict) else None
    if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
        return None
    return float(x)


@dataclass
class LogResult:
    """The fields of :class:`plant_server.plant.SimResult` that metrics and plots use, rebuilt
    from a log at the sample instants (importing the plant module costs seconds: numba)."""
    scenario: object
    t: object
    delta: object
    d_omega: object
    P_e: object
    t_k: object
    P_s: object
    limit_pu: object
    inertia_s: object
    gen_buses: object
    clipped: int
    unstable_time_s: float | None
    spread_max_rad: float | None = None       # over every integration step (plant status)
    d_omega_max: float | None = None

    def summary(self) -> dict:
        from plant_server.metrics import summarize, stabilization_time
        s = summarize(self)
        if self.spread_max_rad is not None:
            sc = self.scenario
            deg = max(s["max_angle_spread_deg"], math.degrees(self.spread_max_rad))
            s["max_angle_spread_deg"] = deg
            s["stable"] = bool(self.unstable_time_s is None and deg < sc.max_angle_deg)
            if not s["stable"]:
                s["stabilization_time_s"] = None
        if self.d_omega_max is not None:
            s["max_freq_dev_hz"] = max(s["max_freq_dev_hz"], self.d_omega_max / (2 * math.pi))
        return s


def reconstruct(log: LogData, run: str | None = None):
    """(SimResult-like result at the sample instants, notes dict) from the log alone."""
    import numpy as np
    from plant_server.case import load_case

    run = pick_run(log, run)
    sc = scenario_of(log)
    rm = index_run(log, run)
    if not rm.meas:
        raise UsageError(f"{log.path}: no meas messages for run {run}: no speeds to report")
    case = load_case()
    ids = sorted({i for i, _k in rm.meas})
    n_gen = case.n_gen
    if ids[-1] > n_gen:
        raise UsageError(f"{log.path}: generator {ids[-1]} is not in the case ({n_gen} machines)")
    k_max = max(k for _i, k in rm.meas)
    n = k_max + 1
    Ts = sc.Ts_s
    t = np.arange(n) * Ts
    w = np.full((n, n_gen), np.nan)
    pe = np.full((n, n_gen), np.nan)
    pm = np.full(n_gen, np.nan)
    for (i, k), m in rm.meas.items():
        w[k, i - 1] = m["d_omega"]
        pe[k, i - 1] = m["P_e"]
        t[k] = m["t"]
        if not math.isfinite(pm[i - 1]):
            pm[i - 1] = m["P_m"]
    missing_meas = int(np.isnan(w).sum())
    for arr in (w, pe):                      # hold the last value (a lost sample)
        for r in range(n):
            bad = np.isnan(arr[r])
            if bad.any():
                arr[r, bad] = arr[r - 1, bad] if r > 0 else 0.0
    pm = np.where(np.isfinite(pm), pm, 0.0)
    limit = sc.limit_frac * np.abs(pm)
    notes: dict = {}
    # ---- rotor angles
    deltas = {}
    w_after = {}
    spread_max = w_max = None
    n_spread = 0
    for msg, raw in rm.status:
        d = _status_delta(raw, n_gen)
        if d is not None:
            deltas[msg["k"]] = d           # state after step k, at t_{k+1}
        dw = _status_delta({"delta": raw.get("d_omega")}, n_gen) if isinstance(raw, dict) else None
        if dw is not None:
            w_after[msg["k"]] = dw
        sm, wm = _status_float(raw, "spread_max"), _status_float(raw, "d_omega_max")
        if sm is not None:
            spread_max = sm if spread_max is None else max(spread_max, sm)
            n_spread += 1
        if wm is not None:
            w_max = wm if w_max is None else max(w_max, wm)
    # the state after the last recorded step (t_N at the end of a complete run): one more row
    if k_max in deltas and k_max in w_after:
        n += 1
        t = np.append(t, (k_max + 1) * Ts)
        w = np.vstack([w, w_after[k_max]])
        pe = np.vstack([pe, pe[-1]])          # P_e is not in the status: held (not a metric)
    delta = None
    if len(deltas) >= max(1, (n - 1) // 2):
        delta = np.full((n, n_gen), np.nan)
        for k, d in deltas.items():
            if 0 <= k + 1 < n:
                delta[k + 1] = d
        first_k = min(deltas)
        # t_0 is before any step: back out with the speed at t_0
        delta[0] = np.array(deltas[first_k]) - Ts * w[0]
        gaps = 0
        for r in range(1, n):
            if not np.isfinite(delta[r]).all():
                delta[r] = delta[r - 1] + 0.5 * Ts * (w[r - 1] + w[r])
                gaps += 1
        notes["angles"] = ("from the plant status (delta, the state after step k)"
                           + (f"; {gaps} missing rows integrated from the speeds" if gaps else ""))
    if delta is None:
        delta0, how = None, ""
        try:
            from plant_server.plant import make_plant
            delta0 = np.array(make_plant(sc).params.delta0, float)
            how = "initial angles from the scenario's power flow"
        except Exception:            # noqa: BLE001 - a model we cannot build: relative angles
            delta0 = np.zeros(n_gen)
            how = "initial angles unknown (taken as 0: the spread is of the deviations only)"
        delta = np.empty((n, n_gen))
        delta[0] = delta0
        for r in range(1, n):
            delta[r] = delta[r - 1] + 0.5 * Ts * (w[r - 1] + w[r])
        notes["angles"] = ("APPROXIMATED: the log has no rotor angles (status.delta); "
                           f"{how} plus the trapezoidal integral of the sampled speeds")
        notes["angles_approximated"] = True
    else:
        notes["angles_approximated"] = False
    # ---- storage power as sent (held when missing), clipped like the plant
    n_sp = k_max + 1                          # setpoints of steps 0..k_max
    P = np.zeros((n_sp, n_gen))
    held = np.zeros(n_gen)
    sp_missing = 0
    for k in range(n_sp):
        for i in range(1, n_gen + 1):
            sps = rm.setpoints.get((i, k))
            if sps:
                held[i - 1] = sps[0]["P_s"]
            else:
                sp_missing += 1
        P[k] = np.clip(held, -limit, limit)
    last_status = rm.status[-1][0] if rm.status else None
    spread = np.max(delta, axis=1) - np.min(delta, axis=1)
    over = np.nonzero(spread > math.radians(sc.max_angle_deg))[0]
    res = LogResult(scenario=sc, t=t, delta=delta, d_omega=w, P_e=pe * (sc.base_mva / case.base_mva),
                    t_k=t[:n_sp].copy(), P_s=P, limit_pu=limit, inertia_s=np.array(case.mach["H_s"], float),
                    gen_buses=np.array(case.gen_buses), clipped=int(last_status["clips"]) if last_status else 0,
                    unstable_time_s=float(t[over[0]]) if len(over) else None,
                    spread_max_rad=spread_max if not notes["angles_approximated"] else None,
                    d_omega_max=w_max)
    # ---- neighbour-value ages (what the links delivered)
    ages: Counter = Counter()
    n_none = 0
    for (i, k), u in rm.used.items():
        for j, s in u["used"].items():
            if int(j) == i:
                continue
            if s is None:
                n_none += 1
            else:
                ages[k - s] += 1
    events = [{"k": m["k"], "t": m["t"], "events": m["events"]} for m, _r in rm.status if m["events"]]
    notes.update({
        "run": run, "steps_recorded": n_sp, "n_steps": sc.n_steps, "generators": ids,
        "meas_missing": missing_meas, "setpoints_missing": sp_missing,
        "angle_extremes": ("over every integration step (plant status spread_max, d_omega_max)"
                           if spread_max is not None and not notes["angles_approximated"]
                           else "at the sample instants only"),
        "speeds": "d_omega of the meas messages at the sample instants t_k",
        "storage_power": "setpoints as sent by the agents (held when missing, clipped to the limit)",
        "messages_by_kind": dict(sorted(rm.counts.items())), "undecodable_messages": rm.bad,
        "duplicates": rm.duplicates,
        "deadline_misses": last_status["misses"] if last_status else None,
        "done": bool(last_status["done"]) if last_status else False,
        "events": events,
        "neighbour_values": {"used": sum(ages.values()), "not_used": n_none,
                             "age_steps": {str(a): c for a, c in sorted(ages.items())}},
    })
    return res, notes


def report_paths(log_path, out_dir=None) -> tuple[Path, Path]:
    lp = Path(log_path)
    d = Path(out_dir) if out_dir is not None else lp.parent
    return d / f"{lp.stem}.report.json", d / f"{lp.stem}.fig4.png"


def report(log: LogData, out_dir=None, run: str | None = None, fig: bool = True) -> dict:
    """Metrics (and Fig. 4) from the log alone; writes ``<stem>.report.json`` and
    ``<stem>.fig4.png`` into ``out_dir`` (default: beside the log). Returns the report dict."""
    from dess.config.files import atomic_write_json
    res, notes = reconstruct(log, run)
    summary = res.summary()
    j_path, f_path = report_paths(log.path, out_dir)
    try:
        j_path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UsageError(f"cannot create {j_path.parent}: {e.strerror or e}") from None
    files = {"report": str(j_path)}
    if fig:
        from dess.studies import plots
        sc = res.scenario
        st = summary["stabilization_time_s"]
        title = (f"from log {Path(log.path).name} (run {notes['run']}): {sc.controller}, fault bus "
                 f"{sc.fault_bus}: {'stable' if summary['stable'] else 'UNSTABLE'}, stabilisation "
                 f"{'never' if st is None else f'{st:.2f} s'}"
                 + ("; angles approximated" if notes["angles_approximated"] else "")
                 + ("" if log.complete else "; log truncated"))
        plots.fig4(res, f_path, title=title)        # writes a temporary file, then renames
        files["fig4"] = str(f_path)
    out = {"log": log.path, "complete": log.complete, "lost": log.lost, **summary,
           "source": notes, "files": files}
    atomic_write_json(j_path, out)
    return out


# ============================================================================ export

def _jsonable(obj):
    """msgpack value -> JSON value: bytes as base64, non-finite floats as null, keys as str."""
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, (bytes, bytearray, memoryview)):
        return base64.b64encode(bytes(obj)).decode()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, msgpack.ExtType):
        return {"ext_type": obj.code, "data_base64": base64.b64encode(obj.data).decode()}
    return obj


def message_json(payload: bytes):
    """The JSON value of a recorded payload (an undecodable one becomes a marker map)."""
    try:
        obj = msgpack.unpackb(payload, raw=False, strict_map_key=False)
    except Exception:
        return {"_undecodable": True, "_raw_base64": base64.b64encode(payload).decode()}
    return _jsonable(obj)


def _tmp_beside(p: Path) -> Path:
    return p.with_name(f".{p.name}.tmp{os.getpid()}")


def _check_out(out: Path, log: LogData) -> None:
    try:
        same = out.exists() and out.resolve() == Path(log.path).resolve()
    except OSError:
        same = False
    if same:
        raise UsageError(f"output {out} is the input log")
    if out.is_dir():
        raise UsageError(f"output {out} is a directory")


def export_json(log: LogData, out_path) -> dict:
    """JSON-encoded MCAP copy of ``log`` (same topics, times, metadata, schemas)."""
    from mcap.writer import CompressionType, Writer
    out = Path(out_path)
    _check_out(out, log)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UsageError(f"cannot create {out.parent}: {e.strerror or e}") from None
    tmp = _tmp_beside(out)
    n = 0
    try:
        with open(tmp, "wb") as f:
            w = Writer(f, compression=CompressionType.ZSTD)
            from dess import __version__
            w.start(profile="", library=f"dess {__version__} export")
            schema_ids: dict[tuple, int] = {}
            chan_ids: dict[str, int] = {}
            seq: Counter = Counter()
            for name, rec in log.metadata.items():
                w.add_metadata(name, dict(rec))
            w.add_metadata("dess.export", {"source": str(log.path), "complete": json.dumps(log.complete),
                                           "lost": log.lost, "encoding": "json"})
            for topic, log_ns, pub_ns, payload in log.messages:
                cid = chan_ids.get(topic)
                if cid is None:
                    info = log.channels.get(topic)
                    sname = info.schema_name if info and info.schema_name else "dess.unknown"
                    sdata = info.schema_data if info and info.schema_encoding == "jsonschema" else b"{}"
                    skey = (sname, sdata)
                    sid = schema_ids.get(skey)
                    if sid is None:
                        sid = w.register_schema(name=sname, encoding="jsonschema", data=sdata or b"{}")
                        schema_ids[skey] = sid
                    cid = w.register_channel(topic=topic, message_encoding="json", schema_id=sid,
                                             metadata=dict(info.metadata) if info else {})
                    chan_ids[topic] = cid
                seq[cid] += 1
                data = json.dumps(message_json(payload), allow_nan=False,
                                  separators=(",", ":")).encode()
                w.add_message(channel_id=cid, log_time=log_ns, publish_time=pub_ns, data=data,
                              sequence=seq[cid] & 0xFFFFFFFF)
                n += 1
            w.finish()
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, out)
    except OSError as e:
        _unlink(tmp)
        raise UsageError(f"cannot write {out}: {e.strerror or e}") from None
    except BaseException:
        _unlink(tmp)
        raise
    return {"out": str(out), "messages": n, "topics": len(chan_ids)}


def _unlink(p: Path) -> None:
    try:
        p.unlink()
    except OSError:
        pass


def _flatten(prefix: str, v, row: dict) -> None:
    if isinstance(v, dict):
        for k, x in v.items():
            _flatten(f"{prefix}.{k}" if prefix else str(k), x, row)
    elif isinstance(v, list):
        row[prefix] = json.dumps(v, separators=(",", ":"))
    else:
        row[prefix] = v


def _cell(v) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)
    return str(v)


def csv_name(topic: str, strip_run: str | None) -> str:
    t = topic
    if strip_run is not None and t.startswith(f"dess/{strip_run}/"):
        t = t[len(f"dess/{strip_run}/"):]
    safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in t.replace("/", "_"))
    return (safe or "topic") + ".csv"


def export_csv(log: LogData, out_dir) -> dict:
    """One CSV per topic in ``out_dir``: log_time_ns, publish_time_ns, then the message's fields
    (nested maps flattened with '.', lists as JSON text). Written to a temporary directory and
    moved into place."""
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise UsageError(f"--csv {out} exists and is not a directory")
    runs = runs_in(log)
    strip = runs[0] if len(runs) == 1 else None
    rows: dict[str, list[dict]] = defaultdict(list)
    for topic, log_ns, pub_ns, payload in log.messages:
        row = {"log_time_ns": log_ns, "publish_time_ns": pub_ns}
        _flatten("", message_json(payload), row)
        rows[topic].append(row)
    names: dict[str, str] = {}
    used_names: set[str] = set()
    for topic in sorted(rows):
        name = csv_name(topic, strip)
        base, i = name[:-4], 2
        while name in used_names:
            name = f"{base}_{i}.csv"
            i += 1
        used_names.add(name)
        names[topic] = name
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        tmpd = out.parent / f".{out.name}.tmp{os.getpid()}"
        if tmpd.exists():
            shutil.rmtree(tmpd)
        tmpd.mkdir()
    except OSError as e:
        raise UsageError(f"cannot write {out}: {e.strerror or e}") from None
    try:
        for topic, rs in rows.items():
            cols: dict[str, None] = {}
            for r in rs:
                for c in r:
                    cols.setdefault(c, None)
            with open(tmpd / names[topic], "w", newline="") as f:
                wr = csv.writer(f)
                wr.writerow(list(cols))
                for r in rs:
                    wr.writerow([_cell(r.get(c)) for c in cols])
        if not out.exists():
            os.replace(tmpd, out)
        else:
            for name in names.values():
                os.replace(tmpd / name, out / name)
            shutil.rmtree(tmpd, ignore_errors=True)
    except OSError as e:
        shutil.rmtree(tmpd, ignore_errors=True)
        raise UsageError(f"cannot write {out}: {e.strerror or e}") from None
    except BaseException:
        shutil.rmtree(tmpd, ignore_errors=True)
        raise
    return {"out": str(out), "files": len(names), "messages": len(log.messages),
            "topics": {t: names[t] for t in sorted(names)}}


# ============================================================================ replay (publish)

def topic_matcher(globs):
    """A predicate over topics: any glob (fnmatch; ``*`` also matches '/') matching the full
    topic or the part after ``dess/<run>/``. None/empty: everything."""
    globs = [g for g in (globs or []) if g]
    if not globs:
        return lambda topic: True

    def match(topic: str) -> bool:
        parts = topic.split("/", 2)
        short = parts[2] if len(parts) == 3 and parts[0] == "dess" else None
        return any(fnmatch.fnmatchcase(topic, g) or (short is not None and fnmatch.fnmatchcase(short, g))
                   for g in globs)
    return match


def select(log: LogData, topics=None, start_s: float | None = None, end_s: float | None = None
           ) -> list[tuple[str, int, float, bytes]]:
    """(topic, log_ns, sim_s, payload) of the messages to replay, in log order."""
    match = topic_matcher(topics)
    out = []
    sim = 0.0
    for topic, log_ns, pub_ns, payload in log.messages:
        if pub_ns != log_ns:                 # the recorder's fallback: no simulated time
            sim = pub_ns / 1e9
        if not match(topic):
            continue
        if start_s is not None and sim < start_s - 1e-9:
            continue
        if end_s is not None and sim > end_s + 1e-9:
            continue
        out.append((topic, log_ns, sim, payload))
    return out


def _rerun(topic: str, payload: bytes, old: str, new: str) -> tuple[str, bytes]:
    pre = f"dess/{old}/"
    if topic.startswith(pre):
        topic = f"dess/{new}/" + topic[len(pre):]
    obj = _unpack(payload)
    if isinstance(obj, dict) and obj.get("run") == old:
        obj["run"] = new
        payload = msgpack.packb(obj, use_bin_type=True)
    return topic, payload


class _Progress:
    def __init__(self, n: int, enabled: bool, stream=None):
        self.n, self.enabled = n, enabled
        self.stream = stream or sys.stderr
        self.tty = enabled and self.stream.isatty()
        self.t_last = 0.0
        self.last_frac = 0.0
        self.last_done = -1

    def update(self, done: int, sim_s: float, final: bool = False):
        if not self.enabled:
            return
        now = time.monotonic()
        frac = done / max(1, self.n)
        line = f"dess replay: {done}/{self.n} messages  t={sim_s:7.3f} s"
        if self.tty:
            if final or now - self.t_last > 0.1:
                self.stream.write("\r\033[K" + line + ("\n" if final else ""))
                self.stream.flush()
                self.t_last = now
        elif (final and self.last_done != done) or frac - self.last_frac >= 0.25:
            self.stream.write(line + "\n")
            self.stream.flush()
            self.last_frac = frac
            self.last_done = done


def publish(log: LogData, session, *, rate: float = 1.0, as_fast: bool = False,
            clock: str = "log", topics=None, start_s=None, end_s=None, as_run: str | None = None,
            wait_subscribers_s: float = 0.0, stop=None, progress: bool = True) -> dict:
    """Re-publish the selected messages of ``log`` on ``session`` (see the module docstring).
    ``stop``: anything truthy when the replay must stop (e.g. :class:`dess.runtime.process.StopFlag`).
    Returns counts; ``interrupted`` is True if ``stop`` ended it."""
    import zenoh
    if clock not in ("log", "sim"):
        raise UsageError(f"clock must be log or sim, got {clock!r}")
    msgs = select(log, topics, start_s, end_s)
    if not msgs:
        raise UsageError(f"nothing to replay: no message of {log.path} matches the selection")
    old_run = None
    if as_run is not None:
        try:
            wire.check_run_id(as_run)
        except wire.WireError as e:
            raise UsageError(str(e)) from None
        runs = runs_in(log)
        if len(runs) != 1:
            raise UsageError(f"--as-run needs a log of one run (this one has {len(runs)})")
        old_run = runs[0]
    pubs = {}
    for topic in dict.fromkeys(m[0] for m in msgs):
        key = _rerun(topic, b"", old_run, as_run)[0] if old_run else topic
        try:
            pubs[topic] = session.declare_publisher(
                key, congestion_control=zenoh.CongestionControl.BLOCK)
        except zenoh.ZError as e:
            raise UsageError(f"cannot publish on {key!r}: {e}") from None
    waited = 0.0
    matched = None
    try:
        if wait_subscribers_s > 0:
            t_w = time.monotonic()
            while True:
                matched = any(p.matching_status.matching for p in pubs.values())
                if matched or time.monotonic() - t_w >= wait_subscribers_s or stop:
                    break
                time.sleep(0.01)
            waited = time.monotonic() - t_w
            if not matched and progress:
                sys.stderr.write(f"dess replay: warning: no subscriber after "
                                 f"{wait_subscribers_s:g} s; publishing anyway\n")
        prog = _Progress(len(msgs), progress)
        t_first = msgs[0][1] / 1e9 if clock == "log" else msgs[0][2]
        wall0 = time.monotonic()
        target = 0.0
        n = 0
        interrupted = False
        evt = getattr(stop, "event", None)
        for topic, log_ns, sim_s, payload in msgs:
            if stop:
                interrupted = True
                break
            if not as_fast:
                rel = ((log_ns / 1e9) if clock == "log" else sim_s) - t_first
                target = max(target, rel / rate)        # never backwards
                delay = wall0 + target - time.monotonic()
                if delay > 0:
                    if evt is not None:
                        if evt.wait(delay):
                            interrupted = True
                            break
                    else:
                        time.sleep(delay)
            if old_run is not None:
                _t, payload = _rerun(topic, payload, old_run, as_run)
            pubs[topic].put(payload)
            n += 1
            prog.update(n, sim_s)
        prog.update(n, msgs[n - 1][2] if n else 0.0, final=True)
        wall = time.monotonic() - wall0
        time.sleep(0.05)             # let the last batches leave before the session closes
    finally:
        for p in pubs.values():
            try:
                p.undeclare()
            except Exception:
                pass
    span = (msgs[-1][1] - msgs[0][1]) / 1e9
    return {"log": log.path, "published": n, "selected": len(msgs), "topics": len(pubs),
            "wall_s": wall, "log_span_s": span,
            "sim_span_s": [msgs[0][2], msgs[-1][2]],
            "rate": None if as_fast else rate, "clock": clock, "max": bool(as_fast),
            "subscriber_matched": matched, "waited_s": waited,
            "messages_per_s": n / wall if wall > 0 else None,
            "interrupted": interrupted, "complete": log.complete, "lost": log.lost}
