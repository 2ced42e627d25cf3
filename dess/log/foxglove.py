"""A run as Foxglove sees it: every dess channel decoded to JSON with its JSON Schema, stamped
with simulated time, plus the derived channels a person looks at (:data:`DERIVED`):

    /dess/angles          rotor angles relative to the centre of inertia and their spread, deg
    /dess/frequency       centre-of-inertia frequency deviation and each machine's, Hz, with
                          the +-0.05 Hz band
    /dess/storage/<i>     agent i's storage power against its present limits (pu on the
                          storage base, and as a fraction of the limit), saturated or not
    /dess/events          the scenario's events as they happen, and every rejected message
                          (foxglove.Log)

:class:`View` turns the raw samples of a run (key, msgpack payload) into those messages and logs
them on a ``foxglove.Context``. The same View feeds the live WebSocket server (``dess view``,
``dess run --live``: :mod:`dess.log.live`) and ``dess export --foxglove`` (an MCAP file written by
foxglove-sdk), so what a person sees live is what the exported log holds.

Time stamps: a message's log time is its simulated time ``t`` (ns since 0); the status of step
k carries the state after the step, so the derived angles and frequency are stamped t_(k+1).
"""
from __future__ import annotations

import json
import math
from pathlib import Path

from dess.config.errors import UsageError
from dess.log.export import _jsonable

BAND_HZ = 0.05                      # the paper's stabilisation band (plant_server.metrics)
EVENTS_TOPIC = "/dess/events"
TWO_PI = 2.0 * math.pi


def _obj(props: dict, required=()) -> dict:
    return {"type": "object", "properties": props, "required": list(required)}


_NUM = {"type": "number"}
_NUMS = {"type": "array", "items": {"type": "number"}}

# derived topic (or topic prefix) -> (schema name, JSON schema)
DERIVED = {
    "/dess/angles": ("dess.view.angles", _obj({
        "t": _NUM | {"description": "simulated time, s"},
        "spread_deg": _NUM | {"description": "largest minus smallest rotor angle, deg"},
        "spread_max_deg": _NUM | {"description": "largest spread over the step's integration steps, deg"},
        "delta_coi_deg": _NUMS | {"description": "rotor angles relative to the centre of inertia, "
                                                  "deg, generator 1..N"},
    }, ["t", "spread_deg", "delta_coi_deg"])),
    "/dess/frequency": ("dess.view.frequency", _obj({
        "t": _NUM | {"description": "simulated time, s"},
        "f_coi_hz": _NUM | {"description": "centre-of-inertia frequency deviation, Hz"},
        "f_dev_hz": _NUMS | {"description": "each machine's frequency deviation, Hz, generator 1..N"},
        "band_hz": _NUM | {"description": "the stabilisation band (+-), Hz"},
        "f_dev_max_hz": _NUM | {"description": "largest |deviation| of any machine, Hz"},
    }, ["t", "f_coi_hz", "f_dev_hz", "band_hz"])),
    "/dess/storage": ("dess.view.storage", _obj({
        "t": _NUM | {"description": "simulated time of the setpoint's step, s"},
        "i": {"type": "integer", "description": "agent / generator id"},
        "P_s": _NUM | {"description": "storage power setpoint, pu on the storage base"},
        "low": _NUM | {"description": "the unit's present lower power limit, pu"},
        "high": _NUM | {"description": "the unit's present upper power limit, pu"},
        "frac": _NUM | {"description": "P_s as a fraction of the limit on its side (-1..1)"},
        "saturated": {"type": "boolean", "description": "the agent clipped P_s to its limit"},
        "soc": _NUM | {"description": "state of charge (fraction), when the plant reports it"},
    }, ["t", "i", "P_s", "low", "high", "frac"])),
}


def _schema(name: str, schema: dict):
    import foxglove
    return foxglove.Schema(name=name, encoding="jsonschema", data=json.dumps(schema).encode())


def _ns(t_s: float) -> int:
    return int(round(max(0.0, float(t_s)) * 1e9))


class View:
    """Feeds one run's samples to a foxglove Context as raw JSON channels and derived ones.

    ``inertia`` (H per generator, s) weights the centre of inertia (equal weights if None);
    ``limit_frac``: the storage limit ``limit_frac * |P_m|`` used when a measurement does not
    carry its unit's present limits. Not thread-safe: one feeder thread."""

    def __init__(self, ctx, run: str, *, n: int | None = None, inertia=None,
                 limit_frac: float = 0.1, Ts_s: float = 2.0 / 60.0):
        import foxglove
        from foxglove.channels import LogChannel
        self.ctx, self.run, self.n = ctx, run, n
        self.H = [float(h) for h in inertia] if inertia is not None else None
        self.limit_frac, self.Ts = float(limit_frac), float(Ts_s)
        self.channels: dict[str, object] = {}
        self.limits: dict[int, tuple[float, float]] = {}      # agent -> (low, high), from meas
        self.soc: dict[int, float] = {}
        self.events = LogChannel(EVENTS_TOPIC, context=ctx)
        self.counts = {"logged": 0, "rejected": 0, "events": 0}
        self.band_hz = BAND_HZ
        self._fg = foxglove

    # ---- channels
    def _channel(self, topic: str, schema_name: str, schema: dict):
        ch = self.channels.get(topic)
        if ch is None:
            ch = self._fg.Channel(topic, schema=_schema(schema_name, schema),
                                  message_encoding="json", context=self.ctx)
            self.channels[topic] = ch
        return ch

    def _log(self, topic: str, schema_name: str, schema: dict, msg: dict, t_s: float) -> None:
        self._channel(topic, schema_name, schema).log(msg, log_time=_ns(t_s))
        self.counts["logged"] += 1

    def _event(self, t_s: float, text: str, level: str = "Info", name: str = "plant") -> None:
        from foxglove.messages import Log, LogLevel, Timestamp
        ns = _ns(t_s)
        self.events.log(Log(timestamp=Timestamp(sec=ns // 10**9, nsec=ns % 10**9),
                            level=getattr(LogLevel, level), message=text, name=name),
                        log_time=ns)
        self.counts["events"] += 1

    def prepare(self, topics, agents=()) -> None:
        """Declare the channels of ``topics`` (raw keys of this run) and the derived ones for
        ``agents`` before any message, so a viewer can subscribe before playback starts."""
        from dess.runtime import wire
        for topic in topics:
            try:
                r, kind, _i = wire.parse_key(topic)
            except wire.WireError:
                continue
            if r == self.run:
                self._channel(topic, f"dess.{kind}", wire.SCHEMAS[kind])
        for topic in ("/dess/angles", "/dess/frequency"):
            self._channel(topic, *DERIVED[topic])
        for i in agents:
            self._channel(f"/dess/storage/{i}", *DERIVED["/dess/storage"])

    # ---- samples
    def offer(self, topic: str, payload: bytes) -> None:
        """One sample of the run as received (or recorded): decoded by the live receivers'
        decoder; a rejected one becomes a warning on /dess/events."""
        from dess.runtime import wire
        try:
            kind, i, msg = wire.decode_key(topic, payload, run=self.run, n=self.n)
        except wire.WireError as e:
            self.counts["rejected"] += 1
            self._event(self._t_last, f"rejected {topic}: {e.reason}: {str(e)[:160]}",
                        "Warning", "view")
            return
        t = float(msg.get("t", 0.0))
        self._t_last = max(self._t_last, t)
        self._log(topic, f"dess.{kind}", wire.SCHEMAS[kind], _jsonable(msg), t)
        derive = getattr(self, f"_derive_{kind}", None)
        if derive is not None:
            derive(i, msg, t)

    _t_last = 0.0

    def _derive_meas(self, i: int, msg: dict, t: float) -> None:
        lo, hi = msg.get("P_low"), msg.get("P_high")    # a plant that reports its units' limits
        if lo is None or hi is None:
            lim = self.limit_frac * abs(float(msg["P_m"]))
            lo, hi = -lim, lim
        self.limits[i] = (float(lo), float(hi))
        if msg.get("soc") is not None:
            self.soc[i] = float(msg["soc"])

    def _derive_setpoint(self, i: int, msg: dict, t: float) -> None:
        lo, hi = self.limits.get(i, (math.nan, math.nan))
        p = float(msg["P_s"])
        side = hi if p >= 0 else -lo
        frac = p / side if side and math.isfinite(side) and side > 0 else 0.0
        out = {"t": t, "i": i, "P_s": p, "low": lo, "high": hi, "frac": frac,
               "saturated": bool(msg.get("saturated", False))}
        if i in self.soc:
            out["soc"] = self.soc[i]
        name, schema = DERIVED["/dess/storage"]
        self._log(f"/dess/storage/{i}", name, schema, _jsonable(out), t)

    def _coi(self, x: list[float]) -> float:
        if self.H is None or len(self.H) != len(x):
            return sum(x) / len(x)
        return sum(h * v for h, v in zip(self.H, x)) / sum(self.H)

    def _derive_status(self, _i, msg: dict, t: float) -> None:
        for ev in msg.get("events") or ():
            self._event(t, f"step {msg['k']}: {ev}")
        t1 = t + self.Ts                        # the state after step k
        delta = msg.get("delta")
        if delta:
            c = self._coi(delta)
            d = [math.degrees(x - c) for x in delta]
            out = {"t": t1, "spread_deg": max(d) - min(d), "delta_coi_deg": d}
            if msg.get("spread_max") is not None:
                out["spread_max_deg"] = math.degrees(msg["spread_max"])
            name, schema = DERIVED["/dess/angles"]
            self._log("/dess/angles", name, schema, _jsonable(out), t1)
        w = msg.get("d_omega")
        if w:
            f = [x / TWO_PI for x in w]
            out = {"t": t1, "f_coi_hz": self._coi(f), "f_dev_hz": f, "band_hz": self.band_hz}
            if msg.get("d_omega_max") is not None:
                out["f_dev_max_hz"] = msg["d_omega_max"] / TWO_PI
            name, schema = DERIVED["/dess/frequency"]
            self._log("/dess/frequency", name, schema, _jsonable(out), t1)
        if msg.get("done"):
            self._event(t, f"run {self.run}: done at step {msg['k']} "
                           f"(misses {msg['misses']}, clips {msg['clips']})")

    def _derive_config(self, _i, msg: dict, t: float) -> None:
        sc = msg.get("scenario") or {}
        self.take_scenario(sc)

    def take_scenario(self, sc: dict) -> None:
        """Limits, sample period and inertias from a scenario map (the plant's config)."""
        if isinstance(sc.get("limit_frac"), (int, float)):
            self.limit_frac = float(sc["limit_frac"])
        if isinstance(sc.get("freq_band_hz"), (int, float)):
            self.band_hz = float(sc["freq_band_hz"])
        if isinstance(sc.get("Ts_s"), (int, float)) and sc["Ts_s"] > 0:
            self.Ts = float(sc["Ts_s"])
        if self.H is None:
            self.H = inertia_of(sc)


def inertia_of(sc: dict):
    """H (s) per generator of a scenario map's case, or None if the case cannot be loaded here."""
    try:
        from dess.config.scenario import Scenario
        from plant_server.case import case_for
        return [float(h) for h in case_for(Scenario.from_dict(dict(sc))).mach["H_s"]]
    except Exception:                   # noqa: BLE001 - then equal weights (said nowhere: a view)
        return None


def view_for_log(ctx, log, run: str | None = None) -> tuple["View", str]:
    """A View for a recorded run (its scenario from the log's metadata)."""
    from dess.log.index import pick_run, scenario_of
    run = pick_run(log, run)
    sc = scenario_of(log)
    v = View(ctx, run, inertia=inertia_of(sc.to_dict()), limit_frac=sc.limit_frac, Ts_s=sc.Ts_s)
    v.band_hz = float(getattr(sc, "freq_band_hz", BAND_HZ))
    from dess.runtime import wire
    ids = set()
    for topic in log.channels:
        try:
            r, kind, i = wire.parse_key(topic)
        except wire.WireError:
            continue
        if r == run and kind == "setpoint":
            ids.add(i)
    v.prepare(log.channels, sorted(ids))
    return v, run


def sim_order(log, run: str):
    """The log's messages of ``run`` in simulated-time order (stable: receive order within a
    time), skipping other runs' keys: what a viewer plays and the Foxglove export writes."""
    from dess.runtime import wire
    out = []
    for n, (topic, _log_ns, pub_ns, payload) in enumerate(log.messages):
        try:
            r = wire.parse_key(topic)[0]
        except wire.WireError:
            r = None
        if r is not None and r != run:
            continue
        out.append((pub_ns, n, topic, payload))
    out.sort(key=lambda x: (x[0], x[1]))
    return out


def export_foxglove(log, out_path, run: str | None = None) -> dict:
    """A Foxglove-ready MCAP of a recorded run: JSON channels with their schemas, log time =
    simulated time, the derived channels and the events, the log's metadata; written by
    foxglove-sdk into a temporary file and moved into place."""
    import os

    import foxglove
    from dess.log.export import _check_out
    out = Path(out_path)
    _check_out(out, log)                        # the input log itself, or a folder: one line
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UsageError(f"cannot create {out.parent}: {e.strerror or e}") from None
    tmp = out.with_name(f".{out.name}.tmp{os.getpid()}")
    ctx = foxglove.Context()
    view, run = view_for_log(ctx, log, run)
    try:
        w = foxglove.open_mcap(tmp, allow_overwrite=True, context=ctx)
        for name, rec in log.metadata.items():
            w.write_metadata(name, {str(k): str(v) for k, v in rec.items()})
        w.write_metadata("dess.export", {"source": str(log.path), "complete": json.dumps(log.complete),
                                         "lost": log.lost, "encoding": "json",
                                         "log_time": "simulated time"})
        for _pub, _n, topic, payload in sim_order(log, run):
            view.offer(topic, payload)
        w.close()
        os.replace(tmp, out)
    except OSError as e:
        tmp.unlink(missing_ok=True)
        raise UsageError(f"cannot write {out}: {e.strerror or e}") from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return {"out": str(out), "run": run, "channels": len(view.channels) + 1, **view.counts}


def layout(n_agents: int = 10) -> str:
    """A Foxglove layout (JSON, foxglove-sdk's layout types) for a run of ``n_agents`` agents:
    rotor angles to the centre of inertia with their spread, the frequencies with the band, each
    agent's storage power as a fraction of its limit, and the events."""
    import foxglove.layouts as fl
    ids = range(1, int(n_agents) + 1)

    def plot(title, series, y_label):
        return fl.PlotPanel(title=title, config=fl.PlotConfig(
            paths=series, show_legend=True, legend_display="left", y_axis_label=y_label,
            x_axis_val="timestamp", is_synced=True))

    angles = plot("Rotor angles to the centre of inertia, deg", [
        fl.PlotSeries(value="/dess/angles.spread_deg", label="spread", color="#000000", line_size=2),
        *(fl.PlotSeries(value=f"/dess/angles.delta_coi_deg[{i - 1}]", label=f"G{i}") for i in ids)],
        "deg")
    freq = plot("Frequency deviation, Hz (band dashed)", [
        fl.PlotSeries(value="/dess/frequency.f_coi_hz", label="COI", color="#000000", line_size=2),
        fl.PlotSeries(value="/dess/frequency.band_hz", label="+band", color="#888888", line_style="dashed"),
        fl.PlotSeries(value="/dess/frequency.band_hz.@negative", label="-band", color="#888888",
                      line_style="dashed"),
        *(fl.PlotSeries(value=f"/dess/frequency.f_dev_hz[{i - 1}]", label=f"G{i}") for i in ids)],
        "Hz")
    storage = plot("Storage power / its limit", [
        fl.PlotSeries(value=f"/dess/storage/{i}.frac", label=f"agent {i}", line_interpolation="step")
        for i in ids], "P_s / limit")
    events = fl.LogPanel(title="Events", config=fl.LogConfig(topic_to_render=EVENTS_TOPIC))
    content = fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=3, content=fl.SplitContainer(direction="column", items=[
            fl.SplitItem(proportion=1, content=angles), fl.SplitItem(proportion=1, content=freq),
            fl.SplitItem(proportion=1, content=storage)])),
        fl.SplitItem(proportion=1, content=events)])
    return json.dumps(json.loads(fl.Layout(content=content).to_json()), indent=1, sort_keys=True) + "\n"
