"""What the plant process counts while it runs and reports at the end: the counters, the
summary (``summary.json``), the trajectory (``trajectory.npz``) and the one-line report."""
from __future__ import annotations

import io
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dess.config.files import atomic_write_json
from dess.runtime.process import stats_ms


PHASES = ("publish", "wait", "advance", "status")


@dataclass
class PlantCounters:
    """Messages and timings of one plant run (the gate counts the setpoints)."""
    meas_sent: int = 0
    status_sent: int = 0
    config_queries: int = 0
    rejections: object = None                        # dess.runtime.wire.Rejections
    agent_rejected: dict = field(default_factory=dict)
    agent_faults: dict = field(default_factory=dict)     # controller faults per agent, from its setpoints
    rtt: list = field(default_factory=list)          # meas(k) out -> last setpoint(k) in, s
    step_wall: list = field(default_factory=list)    # whole step incl. integration, s
    lateness: list = field(default_factory=list)     # real time: tick start - scheduled tick, s
    loop: list = field(default_factory=list)         # real time: scheduled tick -> step done, s
    # where a step's time goes, s per step: publishing meas(k), waiting for the setpoints,
    # integrating, the status (what the loop waits for under load)
    phases: dict = field(default_factory=lambda: {p: [] for p in PHASES})
    overruns: int = 0

    def __post_init__(self):
        if self.rejections is None:
            from dess.runtime.intake import Rejections
            self.rejections = Rejections()

    def reject(self, why: str, sender: str = "unknown", detail: str = "") -> None:
        self.rejections.add(why, sender, detail)

    @property
    def rejected(self) -> int:
        return self.rejections.total


def scenario_events(sc) -> list[tuple[float, str]]:
    """(time, description) of the scenario's events, as ``Plant`` applies them (the shorthand:
    the clearing and the lines opened with it in one line, as before)."""
    from dess.config.events import describe
    if getattr(sc, "events", None):
        return describe(sc)
    from plant_server.case import line_text
    trips = ", ".join(line_text(l) for l in sc.trip)
    out = []
    if sc.fault_bus is not None:
        out.append((sc.t_fault_s, f"fault at bus {sc.fault_bus}"))
        out.append((sc.t_clear_s, "fault cleared" + (f", line {trips} opened" if trips else "")))
    elif sc.trip:
        out.append((sc.t_fault_s, f"line {trips} opened"))
    return out


def summary(srv) -> dict:
    """The summary of a finished (or aborted) :class:`plant_server.server.PlantServer` run:
    ``Plant.result().summary()`` plus the runtime counters."""
    plant, gate, c, o = srv.plant, srv.gate, srv.counters, srv.opts
    s = dict(plant.result().summary())
    steps = plant.k
    s.update({
        "run": o.run,
        "mode": o.mode,
        "speed": srv.speed if o.realtime else None,
        "steps": steps,
        "n_steps": plant.n_steps,
        "complete": steps == plant.n_steps and not srv.aborted,
        "aborted": srv.aborted,
        "wall_s": round(srv.wall_s, 4),
        "cpu_s": round(srv.cpu_s, 4),
        "steps_per_s": round(steps / srv.wall_s, 1) if srv.wall_s > 0 else None,
        "deadline_ms": round(srv.deadline_s * 1e3, 3),
        "failsafe": o.failsafe,
        "failsafe_after": o.failsafe_after,
        "deadline_misses": gate.misses,
        "misses_by_agent": {str(i): n for i, n in gate.miss_by.items() if n},
        "late_setpoints": gate.late,
        "duplicate_setpoints": gate.duplicates,
        "rejected_messages": c.rejected,
        "rejected_by_reason": dict(sorted(c.rejections.by_reason.items())),
        "rejections": c.rejections.as_dict(),
        "agent_rejected_messages": {str(i): n for i, n in sorted(c.agent_rejected.items())},
        # steps whose controller law failed, as each agent reports them on the wire (any host, any language)
        "agent_controller_faults": {str(i): n for i, n in sorted(c.agent_faults.items()) if n},
        "presence_events": gate.events,
        "failsafe_at_end": sorted(gate.failsafe_set),
        "dead_at_end": gate.dead(),
        "plant_messages": {"meas_sent": c.meas_sent, "status_sent": c.status_sent,
                           "setpoints_used": gate.used, "config_queries": c.config_queries},
        "round_trip_ms": stats_ms(c.rtt),
        "setpoint_links": gate.rx.stats() if gate.rx is not None else None,
        "link_changes": srv.sequencer.confirmed,
        "step_ms": stats_ms(c.step_wall),
        "scenario": srv.sc.to_dict(),
        "security": srv.security,       # what was enforced (a client plant: the hub's answer)
        # what the hub's ACL dropped, per identity (None: not counted, see acl_log)
        "acl_drops": srv.access_counts(),   # also refused sessions; a client plant: the hub's
        # lockstep: the steps that waited for a new recorder (k, t, wall_s, resumed)
        "recorder_pauses": srv.recorder.pauses,
        "recorder_ack_waits": srv.recorder.ack_waits,
        "scheduling": _scheduling(),    # this process's: "batch" in a dess run's lockstep
    })
    if o.realtime:
        s["realtime"] = {"period_ms": round(srv.period_s * 1e3, 4),
                         "tick_lateness_ms": stats_ms(c.lateness),
                         "loop_ms": stats_ms(c.loop), "overruns": c.overruns,
                         "phase_ms": phase_stats(c), "scheduling": _scheduling()}
    return s


def _scheduling() -> dict:
    from dess.runtime.realtime import current
    return current()


def phase_stats(c: PlantCounters) -> dict:
    """Each phase's p50 / p99 / max, and its mean over the slowest 1 % of the loops (which
    phase makes the p99)."""
    out = {p: stats_ms(v) for p, v in c.phases.items()}
    n = min(len(c.loop), *(len(v) for v in c.phases.values()))
    if n:
        worst = sorted(range(n), key=lambda k: c.loop[k])[-max(1, n // 100):]
        out["slowest_1pct_mean_ms"] = {
            "tick_lateness": round(sum(c.lateness[k] for k in worst) / len(worst) * 1e3, 3)
            if len(c.lateness) >= n else None,
            **{p: round(sum(v[k] for k in worst) / len(worst) * 1e3, 3)
               for p, v in c.phases.items()}}
    return out


def write_outputs(out_dir, res, summary: dict, figure=None, warn=None) -> dict:
    """``trajectory.npz`` of the plant result ``res``, the figure (``figure(res, path)``, e.g.
    Fig. 4; a failing plot is a warning, never a lost run) and ``summary.json`` (last, with
    the files written); returns the summary."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    buf = io.BytesIO()
    np.savez(buf, t=res.t, delta=res.delta, d_omega=res.d_omega, P_e=res.P_e, t_k=res.t_k,
             P_s=res.P_s, limit_pu=res.limit_pu)
    from dess.config.files import atomic_write_bytes
    from dess.runtime.process import DiskFull, is_disk_full
    files = {"summary": str(out / "summary.json"), "trajectory": str(out / "trajectory.npz")}
    full = None
    try:                            # atomic: no temporary file left if it fails
        atomic_write_bytes(out / "trajectory.npz", buf.getvalue())
    except OSError as e:
        if not is_disk_full(e):
            raise
        full = DiskFull("trajectory.npz not written", e)
        files["trajectory"] = None
        summary.update(complete=False, error=str(full))
    if figure is not None and full is None:
        figpath = out / "fig4.png"
        tmpfig = out / f".fig4.tmp{os.getpid()}.png"
        try:
            figure(res, tmpfig)
            os.replace(tmpfig, figpath)
            files["fig4"] = str(figpath)
        except Exception as e:      # a plot must never lose the run
            tmpfig.unlink(missing_ok=True)
            if warn is not None:
                warn("fig4", f"fig4.png not written: {type(e).__name__}: {e}")
    summary["files"] = files
    try:
        atomic_write_json(out / "summary.json", summary)
    except OSError as e:
        if not is_disk_full(e):
            raise
        raise DiskFull("summary.json not written", e) from None
    if full is not None:            # the summary says it; the process ends with one line
        raise full
    return summary


def one_line(summary: dict) -> str:
    from plant_server.metrics import stabilisation_text
    st = summary.get("stabilization_time_s")
    return (f"run {summary['run']}: {'stable' if summary.get('stable') else 'UNSTABLE'}"
            f", stabilisation {stabilisation_text(st, summary)}, "
            f"{summary['steps']}/{summary['n_steps']} steps in {summary['wall_s']:.2f} s "
            f"({summary['steps_per_s']} steps/s), misses {summary['deadline_misses']}, "
            f"clipped {summary.get('clipped')}, rejected {summary['rejected_messages']}"
            + _controller_note(summary))


def _controller_note(summary: dict) -> str:
    """A plug-in's spec and source hash, and the controller faults (a plain built-in: nothing)."""
    out = ""
    cp = summary.get("controller_plugin")
    if cp:
        out += f", controller {cp['spec']} [{(cp.get('source_sha256') or '')[:12]}]"
    f = summary.get("controller_faults")
    if f:
        out += (f", controller faults {sum(x['count'] for x in f.values())} in agents "
                f"{','.join(sorted(f, key=int))} (last output held)")
    return out
