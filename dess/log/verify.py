"""Verify a recorded run (``dess replay --verify``): re-run the controllers offline on the
recorded inputs and check that every recorded setpoint is reproduced bit for bit.

For each agent i a fresh :class:`agents.core.AgentCore` is built from the scenario stored in
the log's metadata (record ``dess.scenario``, written by ``dess run``) and its control law
:meth:`AgentCore.compute` is called on the recorded inputs of each step k, in step order:

* the agent's ``used`` record of step k is the ``used`` map of its setpoint (in logs written
  before that, a ``used`` message of its own);
* own input: generator i's ``meas`` of step k (of step ``used[str(i)]`` if the ``used`` record
  names its own id - an impaired own link);
* neighbour inputs: for each neighbour j in the agent's ``used`` record of step k, in
  neighbour-id order, generator j's whole ``meas`` (d_omega, P_e, P_m, t, k) at the step given
  there (``nil`` = not used: left out, exactly as ``AgentCore.step`` leaves it out). The links
  delay and drop messages but never change them, so the recorded meas is what the agent got -
  unless the scenario attacks them (link_attack, sensor_attack): then the attack's function of
  the recorded meas (:func:`dess.runtime.attacks.tampered`, the code the agent's receiver ran)
  is what the agent got; an agent_attack is applied to the law's output at step k, as the agent did.

The controller is the log's (a plug-in ``module:Class`` is imported again, with the scenario's
parameters); the hash of its source file in the log (``dess.controller``) is compared with the
current file's when a step differs.

The controllers have state (the PI integral, PFL's angle), so the replayed sequence must be
the sequence of calls the agent made:

* a step is *computed* by the agent iff the log holds its ``setpoint`` (or, in older logs, its
  ``used``) message for it; only computed steps are replayed. Steps the agent did not compute
  (a real-time agent that skipped to its newest measurement, a dead agent) are not stepped,
  because the agent did not step either;
* in older logs, a computed step whose setpoint is missing (but whose ``used`` is there) is
  still replayed - the state after it matters - and simply not compared;
* a step without a setpoint may also have been computed by the agent though its setpoint never
  reached the log (the hub's rate limit drops the second of two setpoints of one agent that
  arrive back to back, after a stall): when the next recorded setpoint is not reproduced with
  those steps skipped - or reproduced only as a clipped output, which a different controller
  state can give as well - some of them (at most two) are replayed as computed with the
  agent's recorded own meas and each neighbour's value from a step between those it used at
  the recorded steps around them (:func:`dess.log.verify_states.unlogged`), and every
  combination that reproduces the next setpoint bit for bit is kept (``computed_unlogged``);
* while the recorded setpoints are clipped (saturated) they cannot tell such controller states
  apart (measured: a step's setpoint dropped just before agent 10 saturated, its integral a step
  ahead of the "skipped" replay, the same clipped output for three steps): up to 64 states
  (:mod:`dess.log.verify_states`) that reproduced every setpoint so far are stepped side by
  side, the first one reported, and the first unclipped setpoint keeps those that reproduce it;
  a step is a mismatch only if none does - or, when a state may have been left out (more than
  64, or the search's budget spent), the agent is unchecked from there (the log does not tell);
* a computed step whose inputs are missing (no ``used`` record for a neighbour-using
  controller, or a referenced ``meas`` not in the log) leaves the controller state unknown: that
  step and every later step of that agent are *unchecked* (counted, with the reason);
* an agent that may have been restarted (listed ``dead`` in a plant status between two of its
  steps, or its setpoint's cumulative ``rejected`` counter going down) is replayed both ways -
  from a fresh controller, as a new process starts, and continuing - and the hypothesis that
  reproduces the recorded setpoint of that step is kept (without a setpoint: the fresh one).

What is checked is what the plant used: of the setpoints recorded for agent i at step k, the
first one inside the plant's window of step k (after the plant's first ``meas`` of step k,
before its ``status`` of step k, widened by two steps because the recorder's receive order lags
the plant's: :func:`classify`), as :class:`plant_server.gate.SetpointGate` keeps the first
setpoint of the open step. The others were ignored by the plant and are reported apart, by
reason (``late``: recorded after the plant had moved on; ``duplicate``: a second one in the
window; ``future``: before the plant opened the step), with how many of them the law does not
reproduce; they never make verify fail (a late or repeated setpoint from an authorised
identity - an attacker's or a slow agent's - did not change the run). The used map, the
``rejected`` counter and the restart test are taken from the used setpoint. Limits: the first
setpoint *recorded* in the window is taken as the one the plant got first, so a forged setpoint
of the open step racing the agent's own (from another session, within the same instant) may be
judged in the wrong order; a setpoint late by less than the slack is checked as used (it is the
agent's own, so it matches). A step with only ignored setpoints is replayed on a copy of the
controller: if one of them is the law's output it was the agent's own late answer and the copy
is kept; if none is, none was the agent's (another session's setpoint for a step the agent
skipped in real time) and the controller is not stepped (``not_stepped`` per agent).

An agent whose setpoints carry no ``used`` map while other agents' do is not a dess agent (an
*external* agent: every dess agent sends one): its inputs cannot be known, so it is named in
``external_agents`` and not checked; the others are. One segment file of a segmented log given
alone (:func:`segment_of`) is refused: its controllers' state at its start is in the earlier
segments.

Bit for bit: ``P_s`` is compared as IEEE-754 bits (so ``-0.0 != 0.0``) and ``saturated`` as a
bool.
"""
from __future__ import annotations

import copy
import struct
import time
from collections import defaultdict
from dataclasses import dataclass

from dess.config.errors import UsageError
from dess.log.index import RunMessages, index_run, pick_run, scenario_of
from dess.log.reader import LogData
from dess.log.verify_states import step_states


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


# why the plant ignored a recorded setpoint (plant_server/gate.py SetpointGate.offer)
IGNORED = {
    "late": "recorded after the plant had moved on from its step",
    "duplicate": "a second setpoint of the same agent and step (the plant keeps the first)",
    "future": "recorded before the plant opened its step (the plant refuses it)",
}


# The recorder's receive order is not the plant's: in a lockstep run on a loaded host a
# setpoint(k) is recorded up to one step after the plant's status(k) (measured: 4 runs of
# 60 steps, 2 cores, at most 1 status of a later step before it). A setpoint is only called
# late (or future) when it is recorded beyond this many steps of that slack.
ORDER_SLACK_STEPS = 2


def classify(rm: RunMessages, i: int, k: int) -> list[str]:
    """For each recorded setpoint of agent i at step k (log order): ``"used"`` (the first one
    recorded inside the plant's window of step k, widened by :data:`ORDER_SLACK_STEPS` on both
    sides: not before the plant's first meas of step k - slack, not after its status of step
    k + slack) or why the plant ignored it (a key of :data:`IGNORED`). Without those messages
    in the log (older logs, a gap, the last steps) that side of the window is open."""
    open_at = rm.meas_at.get(k - ORDER_SLACK_STEPS) if k >= ORDER_SLACK_STEPS else None
    close_at = rm.status_at.get(k + ORDER_SLACK_STEPS)
    out, have = [], False
    for pos in rm.setpoint_pos.get((i, k), []):
        if open_at is not None and pos < open_at:
            out.append("future")
        elif close_at is not None and pos > close_at:
            out.append("late")
        elif have:
            out.append("duplicate")
        else:
            out.append("used")
            have = True
    return out


def _used_map(rm: RunMessages, i: int, k: int, sps: list, kinds: list):
    """The ``used`` record of agent i at step k: that of the setpoint the plant used, else of
    the first ignored one that has one, else an older log's ``used`` message."""
    order = [m for m, c in zip(sps, kinds) if c == "used"] + \
            [m for m, c in zip(sps, kinds) if c != "used"]
    for m in order:
        if "used" in m:
            return m
    return rm.used.get((i, k))


def external_agents(rm: RunMessages) -> list[int]:
    """Agents whose setpoints carry no ``used`` map (and no older-log ``used`` message) while
    other agents' do: not dess agents (every dess agent sends its ``used`` map), so their inputs,
    and hence their law, cannot be replayed."""
    with_used = {i for (i, _k), sps in rm.setpoints.items() if any("used" in m for m in sps)}
    with_used |= {i for i, _k in rm.used}
    if not with_used:
        return []
    return sorted({i for i, _k in rm.setpoints} - with_used)


def segment_of(log: LogData) -> str | None:
    """If ``log`` is one segment file of a segmented log (``run-003.mcap`` given alone), a line
    saying so; else None. A segment is a file with the writer's ``dess.segment`` record named
    ``<base stem>-NNN``, whose index is above 0 or beside which other segments of its log lie."""
    from pathlib import Path

    from dess.log.writer import SEGMENT_RECORD, segment_files, segment_path
    rec = log.metadata.get(SEGMENT_RECORD)
    if rec is None or len(log.files) != 1:
        return None
    p = Path(log.files[0])
    try:
        index = int(rec.get("index", ""))
    except ValueError:
        return None
    base = p.with_name(rec.get("base") or "run.mcap")
    if segment_path(base, index).name != p.name:
        return None
    files = segment_files(base)
    if index == 0 and len(files) <= 1:
        return None                        # the whole log is this one segment
    where = (f"{len(files)} files of this log are in {p.parent}" if len(files) > 1 else
             f"the other segments of {base.name} are not beside it")
    return (f"{p} is segment {index} of the log {base.name} ({where}): its controllers' state "
            f"at its start is in the earlier segments; verify the whole log ({base} or {p.parent})")


def verify(log: LogData, run: str | None = None) -> dict:
    """Re-run every agent's control law on its recorded inputs (see the module docstring).

    Returns a dict: ``ok`` (no mismatch), ``checked``, ``setpoints``, ``mismatches``,
    ``first_mismatch`` (dict or None), ``unchecked`` / ``unchecked_reasons``, ``ignored``
    (setpoints the plant ignored, by reason, and how many of them the law does not reproduce),
    ``external_agents``, per-agent counts, ``elapsed_s``. UsageError if the log lacks what
    verification needs."""
    from agents.core import AgentCore
    from agents.plugins import resolve

    t0 = time.perf_counter()
    run = pick_run(log, run)
    sc = scenario_of(log)
    rm = index_run(log, run, sc.n_steps)
    if not rm.meas:
        raise UsageError(f"{log.path}: no meas messages for run {run}: nothing to verify against")
    if not rm.setpoints:
        raise UsageError(f"{log.path}: no setpoint messages for run {run}: nothing to verify")
    nb = resolve(sc.controller).uses_neighbours
    if nb and not rm.used:
        raise UsageError(f"{log.path}: no used records for run {run} (controller "
                         f"{sc.controller!r} needs them to know which neighbour values went in)")
    from dess.runtime.attacks import from_scenario, on_links
    link_att = on_links(from_scenario(sc)) if sc.events else []

    def heard(j, m):
        """What agent i was given of generator j's recorded meas m (link / sensor attacks)."""
        if not link_att:
            return m
        from dess.runtime.attacks import tampered
        past = lambda s: (rm.meas.get((j, s)) or {}).get("d_omega")   # noqa: E731
        return tampered(link_att, j, i, m, past, sc.Ts_s)[0] or m

    dead = _dead_steps(rm)
    logged = {msg["k"] for msg, _raw in rm.status}   # steps the recording holds (gaps:
    #                                                     a recorder restarted mid-run)
    external = external_agents(rm)
    agents = sorted(({i for i, _k in rm.setpoints} | {i for i, _k in rm.used}) - set(external))
    first: Mismatch | None = None
    n_mis = 0
    n_checked = 0
    n_unchecked = 0
    ignored: dict[str, int] = defaultdict(int)        # reason -> setpoints
    ignored_off: dict[str, int] = defaultdict(int)    # reason -> of which the law differs
    reasons: dict[int, str] = {}
    per_agent = {}
    restarts = {}

    def same(m, P_s, sat) -> bool:
        return _bits(m["P_s"]) == _bits(P_s) and m["saturated"] == sat

    for i in agents:
        steps = sorted({k for (a, k) in rm.setpoints if a == i} | {k for (a, k) in rm.used if a == i})
        core = AgentCore(i, sc, [])          # neighbours only matter for step(), not compute()
        lost_at = None
        prev_k = None
        prev_rej = None
        n_restart = 0
        a_checked = a_mis = a_unchecked = a_ignored = a_not_stepped = 0
        unlogged = 0            # steps computed unlogged in the reported state's history
        alts: list = []         # other states that reproduced every setpoint so far
        u_prev = None           # the used record of the previous step
        undecided = False       # a state may have been left out since the last unclipped step
        dsteps = dead.get(i, [])
        for k in steps:
            all_sps = rm.setpoints.get((i, k), [])
            kinds = classify(rm, i, k)
            sps = [m for m, c in zip(all_sps, kinds) if c == "used"]    # what the plant used
            off = [(m, c) for m, c in zip(all_sps, kinds) if c != "used"]
            a_ignored += len(off)
            for _m, c in off:
                ignored[c] += 1
            if lost_at is not None:
                a_unchecked += len(sps)
                continue
            gap = (next((x for x in range(prev_k + 1, k) if x not in logged), None)
                   if logged and prev_k is not None and k > prev_k + 1 else None)
            if gap is not None:     # the agent stepped its controller where the log is blind
                lost_at = k
                reasons[i] = (f"agent {i} from step {k}: steps from {gap} are not in the log "
                              f"(a gap in the recording)")
                a_unchecked += len(sps)
                continue
            # a restarted agent (new process) starts from a fresh controller
            ref = sps[0] if sps else (all_sps[0] if all_sps else None)
            rej = ref.get("rejected") if ref is not None else None
            suspect = prev_k is not None and (
                any(prev_k <= d < k for d in dsteps)
                or (rej is not None and prev_rej is not None and rej < prev_rej))
            skipped = list(range(prev_k + 1, k)) if prev_k is not None else []
            prev_k = k
            if rej is not None:
                prev_rej = rej
            u = _used_map(rm, i, k, all_sps, kinds)
            u_before, u_prev = u_prev, u
            own_k = k
            if u is not None and str(i) in u["used"] and u["used"][str(i)] is None:
                # the agent had never heard its own generator (impaired own link): it sent 0
                # without stepping its controller (agents/agent.py, dess/studies/simulate.py ImpairedBus)
                for m in sps:
                    a_checked += 1
                    if not same(m, 0.0, False):
                        a_mis += 1
                        bad = Mismatch(i, k, m["t"], "P_s", m["P_s"], 0.0)
                        if first is None or (bad.step, bad.agent) < (first.step, first.agent):
                            first = bad
                for m, c in off:
                    ignored_off[c] += not same(m, 0.0, False)
                continue
            if u is not None and str(i) in u["used"]:
                own_k = u["used"][str(i)]
            own = rm.meas.get((i, own_k))
            if own is not None:
                own = heard(i, own)
            why = None
            vals: dict[int, dict] = {}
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
                        vals[j] = heard(j, m)    # the whole measurement, as the agent had it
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
                P_f, sat_f = fresh.compute(own, vals, k)
                P_c, sat_c = cont.compute(own, vals, k)
                if ref is not None and same(ref, P_c, sat_c):
                    core, P_s, sat = cont, P_c, sat_c
                else:
                    core, P_s, sat = fresh, P_f, sat_f
                    n_restart += 1
                alts = []
            elif off and not sps:
                # only ignored setpoints of this step: the agent's own (late) answer if one of
                # them is the law's output, then its controller stepped; else none is its own
                # (another session's, on a step the agent skipped) and it did not step
                trial = copy.deepcopy(core)
                P_s, sat = trial.compute(own, vals, k)
                if any(same(m, P_s, sat) for m, _c in off):
                    core = trial
                else:
                    a_not_stepped += 1
                for n_a, (alt, n_u) in enumerate(alts):     # each other state the same way
                    t_a = copy.deepcopy(alt)
                    P_a, sat_a = t_a.compute(own, vals, k)
                    if any(same(m, P_a, sat_a) for m, _c in off):
                        alts[n_a] = (t_a, n_u)
            elif not alts and not undecided and not (skipped and ref is not None):
                P_s, sat = core.compute(own, vals, k)           # the usual step
            else:
                # the agent skipped the steps without a setpoint (real time, the newest only),
                # or computed some of them and their setpoints never reached the log (dropped
                # before the recorder: the hub's rate limit); every state that reproduces this
                # step is kept, the first reported (module docstring)
                kept, first_try, overflow = step_states([(core, unlogged), *alts], i, k, own,
                                                        vals, ref, skipped, u, rm, heard, same,
                                                        u_before)
                undecided = undecided or overflow
                if not kept and undecided:
                    # more states than verify follows, none of those it kept reproduces this
                    # step: the log does not tell the agent's state from here on
                    lost_at = k
                    reasons[i] = (f"agent {i} from step {k}: more controller states fit its "
                                  f"log than verify follows (setpoints lost while clipped)")
                    a_unchecked += len(sps)
                    continue
                core, P_s, sat, unlogged = kept[0] if kept else first_try
                alts = [(c, n) for c, _P, _s, n in kept[1:]]
                if ref is not None and not ref["saturated"] and kept:
                    undecided = False          # an unclipped setpoint reproduced: the state
            for m, c in off:                  # ignored by the plant: counted, never a mismatch
                ignored_off[c] += not same(m, P_s, sat)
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
                             "unchecked": a_unchecked, "ignored": a_ignored,
                             "not_stepped": a_not_stepped, "restarts": n_restart,
                             "computed_unlogged": unlogged}
    n_sp = sum(len(v) for v in rm.setpoints.values())
    n_ext = sum(len(v) for (i, _k), v in rm.setpoints.items() if i in external)
    for i in external:
        per_agent[str(i)] = {"external": True,
                             "setpoints": sum(len(v) for (a, _k), v in rm.setpoints.items() if a == i)}
    ks = [k for (i, k) in rm.setpoints if i not in external]
    elapsed = time.perf_counter() - t0
    revisions = None
    if n_mis:                 # a code change since the recording is the usual explanation
        from dess.runtime.versions import git_revision
        rec_rev = (log.metadata.get("dess.versions") or {}).get("git_revision", "")
        revisions = {"recorded": rec_rev, "current": git_revision()}
    out = {
        "log": log.path, "run": run, "complete": log.complete, "lost": log.lost,
        "controller": sc.controller, "agents": agents,
        "external_agents": external, "external_setpoints": n_ext,
        "steps": [min(ks), max(ks)] if ks else None,
        "messages": len(log.messages), "setpoints": n_sp, "checked": n_checked,
        "mismatches": n_mis, "unchecked": n_unchecked,
        "unchecked_reasons": [reasons[i] for i in sorted(reasons)],
        "ignored": {c: {"setpoints": ignored[c], "not_reproduced": ignored_off[c],
                        "why": IGNORED[c]} for c in IGNORED if ignored[c]},
        "first_mismatch": first.as_dict() if first else None,
        "first_mismatch_line": first.line() if first else None,
        "ok": n_mis == 0 and n_checked > 0,
        "per_agent": per_agent,
        "restarts": sum(restarts.values()),
        # steps an agent computed whose setpoint is not in the log (found by replay)
        "computed_unlogged": sum(a.get("computed_unlogged", 0) for a in per_agent.values()),
        "revisions": revisions,
        "elapsed_s": elapsed,
        "messages_per_s": len(log.messages) / elapsed if elapsed > 0 else None,
    }
    plugin = _plugin_source(log, sc)
    if plugin is not None:
        out["controller_plugin"] = plugin
    return out


def _plugin_source(log: LogData, sc) -> dict | None:
    """A plug-in's spec and its source hash as recorded (``dess.controller``, or the plant's
    versions record) and as now; None for a plain built-in."""
    from agents.plugins import plugin_info
    now = plugin_info(sc)
    if now is None:
        return None
    from dess.log.report import recorded_controller
    rec = recorded_controller(log)
    recorded = rec.get("source_sha256") if isinstance(rec, dict) else None
    return {"spec": now["spec"], "params": now["params"], "source_file": now["source_file"],
            "source_sha256_recorded": recorded, "source_sha256_current": now["source_sha256"],
            "source_changed": recorded is not None and recorded != now["source_sha256"]}

