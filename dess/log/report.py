"""Report a recorded run (``dess report``): the run metrics, and the data of Fig. 4, from the
log alone.

Speeds ``d_omega`` at the sample instants t_k come from the ``meas`` messages. Rotor angles come
from the plant status field ``delta`` (one float per generator of the case, rad, the state after step k, i.e. at t_{k+1});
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
"""
from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

from dess.config.errors import UsageError
from dess.log.index import index_run, pick_run, scenario_of
from dess.log.access_report import recorded_access
from dess.log.reader import LogData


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
    gen_out_s: object = None                  # time each machine left service (gen_trip events)
    limit_k: object = None                    # each step's limit, when the timeline changed it
    P_out: object = None                      # a storage device with states: delivered power (meas P_s)
    soc: object = None                        # ... and state of charge (meas soc; nan: unlimited)
    energy_used_mwh: object = None            # ... E(0) - E(last sample), MWh

    def summary(self) -> dict:
        from plant_server.metrics import summarize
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


def step_ranges(steps) -> list[list[int]]:
    """Sorted steps as closed ranges: [0, 1, 2, 5] -> [[0, 2], [5, 5]]."""
    out: list[list[int]] = []
    for k in sorted(steps):
        if out and k == out[-1][1] + 1:
            out[-1][1] = k
        else:
            out.append([k, k])
    return out


def ranges_text(rs) -> str:
    return ", ".join(f"{a}" if a == b else f"{a}-{b}" for a, b in rs)


def runtime_events(rm, Ts: float) -> list[dict]:
    """What happened to the run's processes and links, from the plant's statuses (``misses``,
    ``dead``, ``failsafe``: the same gate as the plant's summary) and its link confirmations:
    ``{"k", "t", "event", "agents"}`` with event ``misses`` (deadline misses in that step),
    ``died`` / ``rejoined`` (an agent's liveliness token went / came back), ``failsafe`` /
    ``responding`` (an agent entered / left the failsafe), ``links`` (a link change applied,
    with ``changes``). In step order. The counters are cumulative: what happened in steps the
    log lacks is counted at the first step after them (``after_gap``), and a log that lacks its
    start takes its first status as the baseline (``before_log``: the misses, dead and
    failsafe agents it already reports)."""
    out: list[dict] = []
    prev_m, prev_dead, prev_fs = 0, set(), set()
    statuses = sorted(rm.status, key=lambda x: x[0]["k"])
    if statuses and statuses[0][0]["k"] > 0:          # the log lacks the run's start
        m0 = statuses[0][0]
        prev_m = m0["misses"]
        prev_dead, prev_fs = set(m0.get("dead") or []), set(m0.get("failsafe") or [])
        out.append({"k": m0["k"], "t": m0["k"] * Ts, "event": "before_log", "misses": prev_m,
                    "dead": sorted(prev_dead), "failsafe": sorted(prev_fs)})
    prev_k = statuses[0][0]["k"] - 1 if statuses else -1
    for msg, _raw in statuses:
        k = msg["k"]
        t = k * Ts
        m = msg["misses"]
        if m > prev_m:
            e = {"k": k, "t": t, "event": "misses", "count": m - prev_m}
            if k > prev_k + 1:
                e["after_gap"] = True
            out.append(e)
        prev_m = max(prev_m, m)
        prev_k = k
        for name, cur, prev, up, down in (
                ("dead", set(msg.get("dead") or []), prev_dead, "died", "rejoined"),
                ("failsafe", set(msg.get("failsafe") or []), prev_fs, "failsafe", "responding")):
            if cur - prev:
                out.append({"k": k, "t": t, "event": up, "agents": sorted(cur - prev)})
            if prev - cur:
                out.append({"k": k, "t": t, "event": down, "agents": sorted(prev - cur)})
            if name == "dead":
                prev_dead = cur
            else:
                prev_fs = cur
    for msg in rm.links:
        k = msg.get("k")
        changes = [c.get("link", "?") + ": " + ", ".join(
            f"{a}={v}" for a, v in sorted(c.items()) if a not in ("link", "at_s", "at_k"))
            for c in msg.get("changes") or [] if isinstance(c, dict)]
        out.append({"k": k, "t": k * Ts, "event": "links", "changes": changes})
    out.sort(key=lambda e: (e["k"], e["event"] != "links"))
    return out


def events_text(events: list[dict]) -> str:
    """The runtime events in words, grouped: '12 deadline misses in steps 30-41; agent 4
    failsafe at t=1.10 s; ...' ('' if none)."""
    parts = []
    miss = [e for e in events if e["event"] == "misses"]
    if miss:
        n = sum(e["count"] for e in miss)
        parts.append(f"{n} deadline miss{'es' if n > 1 else ''} in steps "
                     f"{ranges_text(step_ranges(e['k'] for e in miss))}")
    words = {"died": "died", "rejoined": "rejoined", "failsafe": "in failsafe",
             "responding": "out of failsafe"}
    for e in events:
        if e["event"] == "before_log" and (e["misses"] or e["dead"] or e["failsafe"]):
            parts.append(f"before step {e['k']} (the log's first status): {e['misses']} deadline misses"
                         + (f", agents {', '.join(map(str, e['dead']))} dead" if e["dead"] else "")
                         + (f", agents {', '.join(map(str, e['failsafe']))} in failsafe"
                            if e["failsafe"] else ""))
        elif e["event"] in words:
            who = ", ".join(map(str, e["agents"]))
            parts.append(f"agent{'s' if len(e['agents']) > 1 else ''} {who} {words[e['event']]} "
                         f"at t={e['t']:.2f} s")
        elif e["event"] == "links":
            parts.append(f"links at t={e['t']:.2f} s: {'; '.join(e['changes']) or 'change'}")
    return "; ".join(parts)


def _spec_text(spec) -> str:
    """A link's impairments in words: 'drop 0.1, delay 50 ms, down 1.00-4.00 s'."""
    parts = []
    if spec.drop:
        parts.append(f"drop {spec.drop:g}")
    if spec.ge:
        parts.append(f"bursts p={spec.ge[0]:g} r={spec.ge[1]:g} loss {spec.ge[2]:g}")
    if spec.delay_ms:
        parts.append(f"delay {spec.delay_ms:g} ms")
    if spec.jitter_ms:
        parts.append(f"jitter {spec.jitter_ms:g} ms {spec.jitter_dist}")
    for a, b in spec.down:
        parts.append(f"down {a:.2f}-{b:.2f} s")
    return ", ".join(parts)


def link_impairments(sc) -> dict:
    """The run's link configuration (the scenario's links file, read now, and its shorthands;
    :func:`dess.runtime.links_config.links_for_scenario`) in words: ``{"links": [...],
    "changes": [...]}`` (empty: ideal links), or ``{"unknown": why}`` if it cannot be read."""
    from dess.config.errors import UsageError as _UE
    from dess.runtime.links import PLANT
    from dess.runtime.links_config import links_for_scenario
    from topology.graph import load_graph
    try:
        cfg = links_for_scenario(sc, load_graph(sc.topology))
    except (_UE, OSError) as e:
        return {"unknown": f"the links configuration {sc.links_file or ''} cannot be read now: {e}"}
    out = []
    if cfg.default.impaired:
        out.append(f"every neighbour link: {_spec_text(cfg.default)}")
    for (j, i), spec in sorted(cfg.overrides.items()):
        if spec.impaired:
            out.append(f"{j}->{'plant' if i == PLANT else i}: {_spec_text(spec)}")
    changes = [f"at t={c.at_s:.2f} s {c.link}: " + ", ".join(
        f"{a}={v}" for a, v in sorted(c.settings.items())) + (" (reset)" if c.reset else "")
        for c in cfg.changes if c.at_s is not None]
    return {"links": out, "changes": changes}


def reconstruct(log: LogData, run: str | None = None):
    """(SimResult-like result at the sample instants, notes dict) from the log alone."""
    import numpy as np
    from plant_server.case import case_for

    run = pick_run(log, run)
    sc = scenario_of(log)
    rm = index_run(log, run, sc.n_steps)
    if not rm.meas:
        raise UsageError(f"{log.path}: no meas messages for run {run}: no speeds to report")
    case = case_for(sc)                     # the log's case (UsageError: not on this machine)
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
    lo = np.full((n, n_gen), np.nan)           # the plant's present limits (meas P_low, P_high)
    hi = np.full((n, n_gen), np.nan)
    P_out = np.full((n, n_gen), np.nan)        # a device with states: meas P_s, soc
    soc = np.full((n, n_gen), np.nan)
    for (i, k), m in rm.meas.items():
        if "P_high" in m:
            lo[k, i - 1], hi[k, i - 1] = m["P_low"], m["P_high"]
        if "P_s" in m:
            P_out[k, i - 1] = m["P_s"]
            soc[k, i - 1] = m.get("soc", np.nan)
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
    limit = sc.limit_frac * np.abs(pm)        # an older log (no P_low/P_high): the limit it ran with
    have_lims = np.isfinite(hi)
    lo = np.where(have_lims, lo, -limit)
    hi = np.where(have_lims, hi, limit)
    if have_lims.any():                       # the rating the plant reported first
        limit = np.array([hi[have_lims[:, g], g][0] if have_lims[:, g].any() else limit[g]
                          for g in range(n_gen)])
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
    from dess.config.events import gen_out_times, param_at
    out_s = np.array(gen_out_times(sc, n_gen))  # a tripped machine: no storage, no setpoint, not in the spread
    fracs = param_at(sc, "limit_frac", sc.limit_frac, t[:n_sp])     # a set of limit_frac: from its time on
    lim_k = np.array([float(f) * np.abs(pm) for f in fracs]).reshape(n_sp, n_gen)
    lim_k[t[:n_sp, None] >= out_s[None, :] - 1e-9] = 0.0
    changed = bool(np.any(lim_k != limit[None, :]))
    for k in range(n_sp):
        for i in range(1, n_gen + 1):
            sps = rm.setpoints.get((i, k))
            if sps:
                held[i - 1] = sps[0]["P_s"]
            elif t[k] >= out_s[i - 1] - 1e-9:
                held[i - 1] = 0.0
            else:
                sp_missing += 1
        P[k] = np.clip(held, lo[k], hi[k])
    last_status = rm.status[-1][0] if rm.status else None
    on = t[:, None] < out_s[None, :] - 1e-12
    spread = np.nanmax(np.where(on, delta, np.nan), axis=1) - np.nanmin(np.where(on, delta, np.nan), axis=1)
    over = np.nonzero(spread > math.radians(sc.max_angle_deg))[0]
    res = LogResult(scenario=sc, t=t, delta=delta, d_omega=w, P_e=pe * (sc.base_mva / case.base_mva),
                    t_k=t[:n_sp].copy(), P_s=P, limit_pu=limit, inertia_s=np.array(case.mach["H_s"], float),
                    gen_buses=np.array(case.gen_buses), clipped=int(last_status["clips"]) if last_status else 0,
                    unstable_time_s=float(t[over[0]]) if len(over) else None,
                    spread_max_rad=spread_max if not notes["angles_approximated"] else None,
                    gen_out_s=out_s, limit_k=lim_k if changed else None,
                    d_omega_max=w_max)
    if np.isfinite(P_out).any():              # a storage device with states
        from dess.config.storage import merged
        cap = np.array([merged(sc.storage, int(b), sc.limit_frac)["energy_mwh"] for b in case.gen_buses])
        res.P_out, res.soc = P_out, soc
        with np.errstate(invalid="ignore"):
            res.energy_used_mwh = np.where(np.isfinite(cap), cap * (soc[0] - soc[-1]), np.nan)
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
    # the steps the log holds: a plant status or a measurement of the step (a recorder that
    # joined late lacks the first ones, one restarted mid-run a stretch)
    present = {m["k"] for m, _r in rm.status if m["k"] < sc.n_steps} | {k for _i, k in rm.meas}
    done_k = max((m["k"] for m, _r in rm.status if m["done"]), default=None)
    horizon = sc.n_steps if done_k is None else min(sc.n_steps, done_k + 1)
    missing = step_ranges(set(range(horizon)) - present)
    from dess.config.events import describe
    notes["timeline"] = [{"t_s": te, "event": txt} for te, txt in describe(sc)]   # the scenario's, in order
    from dess.config.events import attack_spans
    notes["attacks"] = [{"from_s": a, "until_s": b, "attack": txt} for a, b, txt in attack_spans(sc)]
    notes.update({
        "run": run, "steps_recorded": len(present & set(range(sc.n_steps))),
        "steps_missing": missing, "n_steps": sc.n_steps, "generators": ids,
        "meas_missing": missing_meas, "setpoints_missing": sp_missing,
        "angle_extremes": ("over every integration step (plant status spread_max, d_omega_max)"
                           if spread_max is not None and not notes["angles_approximated"]
                           else "at the sample instants only"),
        "speeds": "d_omega of the meas messages at the sample instants t_k",
        "storage_power": "setpoints as sent by the agents (held when missing, clipped to the limit)",
        "messages_by_kind": dict(sorted(rm.counts.items())), "undecodable_messages": rm.bad,
        "rejected": rm.rejections.as_dict(),
        "duplicates": rm.duplicates,
        "deadline_misses": last_status["misses"] if last_status else None,
        "done": bool(last_status["done"]) if last_status else False,
        "events": events,
        "runtime_events": runtime_events(rm, Ts),
        "link_impairments": link_impairments(sc),
        "neighbour_values": {"used": sum(ages.values()), "not_used": n_none,
                             "age_steps": {str(a): c for a, c in sorted(ages.items())}},
    })
    return res, notes


def report_paths(log_path, out_dir=None) -> tuple[Path, Path]:
    """``<stem>.report.json`` and ``<stem>.fig4.png`` of the log as named (a run folder: its
    ``run.mcap``; a segment file read as its log: the log's base name), in ``out_dir``
    (default: beside the log)."""
    lp = Path(log_path)
    if lp.is_dir():
        lp = lp / "run.mcap"
    d = Path(out_dir) if out_dir is not None else lp.parent
    return d / f"{lp.stem}.report.json", d / f"{lp.stem}.fig4.png"


def fig4_title(log: LogData, res: LogResult, summary: dict, notes: dict) -> str:
    """The title of a report's Fig. 4: the log, the run and what it shows."""
    from plant_server.metrics import stabilisation_text
    sc = res.scenario
    st = summary["stabilization_time_s"]
    cp = recorded_controller(log)
    ctrl = sc.controller if cp is None else f"{cp.get('spec')} [{(cp.get('source_sha256') or '')[:12]}]"
    from dess.config.events import timeline_text
    what = timeline_text(sc) if sc.events else f"fault bus {sc.fault_bus}"
    return (f"from log {Path(log.path).name} (run {notes['run']}): {ctrl}, "
            f"{what}: {'stable' if summary['stable'] else 'UNSTABLE'}, stabilisation "
            f"{stabilisation_text(st, sc)}"
            + ("; angles approximated" if notes["angles_approximated"] else "")
            + ("" if log.complete else "; log truncated")
            + (f"; steps {ranges_text(notes['steps_missing'])} not in the log"
               if notes["steps_missing"] else ""))


def report(log: LogData, out_dir=None, run: str | None = None, draw=None) -> dict:
    """Metrics from the log alone, written to ``<stem>.report.json`` in ``out_dir`` (default:
    beside the log); returns the report dict.

    ``draw(res, path, title=...)``, when given, draws Fig. 4 of the reconstructed run (``res``, a
    :class:`LogResult`) to ``<stem>.fig4.png`` before the report is written; the command passes
    :func:`dess.studies.plots.fig4` (the log layer draws no figures)."""
    from dess.config.files import atomic_write_json
    res, notes = reconstruct(log, run)
    summary = res.summary()
    j_path, f_path = report_paths(_log_name(log), out_dir)
    try:
        j_path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UsageError(f"cannot create {j_path.parent}: {e.strerror or e}") from None
    files = {"report": str(j_path)}
    if draw is not None:
        draw(res, f_path, title=fig4_title(log, res, summary, notes))
        files["fig4"] = str(f_path)
    # complete: the file read whole AND every step of the run in it
    out = {"log": log.path, "complete": log.complete and not notes["steps_missing"],
           "file_complete": log.complete, "lost": log.lost, **summary,
           "source": notes, "files": files}
    out["access"] = recorded_access(log)
    cp = recorded_controller(log)
    if cp is not None:           # a plug-in: its spec, parameters and source hash as recorded
        out["controller_plugin"] = cp
    atomic_write_json(j_path, out)
    return out


def _log_name(log: LogData):
    """The log's name for its outputs: ``log.path``, but for the only file of a segmented run
    (``run-000.mcap`` read for ``run.mcap`` or its folder) the run's base name, so the outputs
    do not depend on the number of segments."""
    from dess.log.writer import SEGMENT_RECORD, segment_path
    p = Path(log.path)
    rec = log.metadata.get(SEGMENT_RECORD)
    if rec is not None and len(log.files) == 1 and not p.is_dir():
        try:
            base = p.with_name(rec.get("base") or "run.mcap")
            if segment_path(base, int(rec.get("index", ""))).name == p.name:
                return base
        except ValueError:
            pass
    return log.path


def recorded_controller(log: LogData) -> dict | None:
    """The plug-in controller's record (``dess.controller``: spec, params, source hash) of a log
    written by ``dess run``, else the plant's versions record's ``controller``; None if neither."""
    import json
    from dess.log.index import _meta_json
    rec = log.metadata.get("dess.controller")
    try:
        rec = _meta_json(rec) if rec is not None else None
    except ValueError:
        rec = None
    if not isinstance(rec, dict):
        v = (log.metadata.get("dess.plant.versions") or {}).get("controller")
        try:
            rec = json.loads(v) if isinstance(v, str) else None
        except json.JSONDecodeError:
            rec = None
    return rec if isinstance(rec, dict) else None
