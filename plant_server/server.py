"""The plant process (``dess plant``): the grid integrated one control period at a time,
talking to the agents over Zenoh.

Protocol (keys in :mod:`dess.runtime.wire`):

1. Declare the liveliness token ``alive/plant``; wait until every agent of the topology has
   declared ``alive/agent/<i>`` (and the recorder, with ``wait_recorder``); give up after
   ``wait_agents_s`` naming who is missing.
2. Step k: publish meas(k) of generator i on ``gen/<i>/meas`` (i = 1..10).
3. Lockstep: wait for setpoint(k) from every live agent that is not in failsafe, up to a
   wall-clock deadline (``deadline_ms`` after meas(k) went out). Real time: meas(k) goes out at
   wall time t0 + k Ts / speed and setpoints are taken until the deadline inside the period.
4. Agent i without setpoint(k): a miss; the plant holds i's last value. After
   ``failsafe_after`` consecutive misses agent i is in failsafe: ``hold`` keeps the last value,
   ``zero`` applies 0; an agent in failsafe (dead, frozen or too slow) is no longer waited for,
   and leaves failsafe with its next on-time setpoint. An agent whose token disappears is not
   waited for at all; a restarted agent (token back) is waited for again from the next step.
   Impaired setpoint links (``to = "plant"`` in the links file) go through the same
   ``dess.runtime.links.Receiver`` as in the in-process bus: the plant holds the last setpoint that
   has *arrived* through the link.
   Impairment changes while the run goes (``links`` messages on ``ctl/links``, e.g. from
   ``dess links set``): the plant is the sequencer. It validates a request against the graph
   (a bad one is rejected and counted), fixes its ``at_s`` (no earlier than the step about to
   run; a request that comes too late is applied from that step and marked ``late``), and
   re-publishes it with ``origin = "plant"`` just before that step's measurements. Agents apply
   only these confirmations, so all of them switch at the same step (the Zenoh route keeps the
   order of one session's messages). Changes of setpoint links are applied here.
5. ``Plant.advance`` (``make_plant``: classical or detailed model) applies the setpoints
   (ZOH) and clips them to the storage limit again (defence in depth; clips counted). Status
   goes out on ``plant/status`` (``done`` on the last), with the rotor angles and speeds after
   the step and the largest angle spread and speed deviation over its integration steps, so
   a report from the log alone has the plant's own angle metrics.

The run's configuration (the resolved scenario, the runtime options, versions) goes out once
on ``plant/config`` before step 0 and is answered on the same key as a Zenoh queryable for the
whole run: a recorder started by hand, or late, still gets it and writes it into the log's
metadata exactly as ``dess run`` hands it over.

Bad setpoints (not msgpack, wrong version or run, NaN, out of range, wrong id, a step from the
future) are rejected and counted with a warning; late ones (an older step) are counted.
At the end the summary (``Plant.result().summary()`` + runtime counters) is written to
``<out_dir>/summary.json`` atomically, the trajectory to ``trajectory.npz`` and Fig. 4 to
``fig4.png`` (if :func:`dess.studies.plots.fig4` exists).
"""
from __future__ import annotations

import io
import math
import os
import queue
import time
from pathlib import Path

import numpy as np

from dess.runtime import wire
from dess.config.errors import UsageError
from dess.config.files import atomic_write_json, to_json
from dess.runtime.process import RuntimeFailure, StopFlag, Warner, quiet_gc, stats_ms

FAILSAFES = ("hold", "zero")
DEFAULT_DEADLINE_MS = 1000.0        # lockstep: only a frozen agent ever meets it
DEFAULT_RT_DEADLINE_FRAC = 0.75     # real time: fraction of the (wall) period
DEFAULT_FAILSAFE_AFTER = 3
DEFAULT_WAIT_AGENTS_S = 30.0

_ALIVE, _WAKE, _CTL = 1, 2, 3


def scenario_events(sc) -> list[tuple[float, str]]:
    """(time, description) of the scenario's events, as ``Plant`` applies them."""
    trips = ", ".join(f"{a}-{b}" for a, b in sc.trip)
    out = []
    if sc.fault_bus is not None:
        out.append((sc.t_fault_s, f"fault at bus {sc.fault_bus}"))
        out.append((sc.t_clear_s, "fault cleared" + (f", line {trips} opened" if trips else "")))
    elif sc.trip:
        out.append((sc.t_fault_s, f"line {trips} opened"))
    return out


def check_options(deadline_ms, failsafe, failsafe_after, realtime, speed, wait_agents_s):
    if failsafe not in FAILSAFES:
        raise UsageError(f"--failsafe must be hold or zero, got {failsafe!r}")
    if not isinstance(failsafe_after, int) or failsafe_after < 1:
        raise UsageError(f"--failsafe-after must be a whole number >= 1, got {failsafe_after!r}")
    if deadline_ms is not None and not (math.isfinite(deadline_ms) and deadline_ms > 0):
        raise UsageError(f"--deadline-ms must be > 0, got {deadline_ms!r}")
    if not (math.isfinite(speed) and speed > 0):
        raise UsageError(f"--speed must be > 0, got {speed!r}")
    if not (math.isfinite(wait_agents_s) and wait_agents_s > 0):
        raise UsageError(f"--wait-agents must be > 0 s, got {wait_agents_s!r}")


class PlantServer:
    """One run of the plant over an open Zenoh session (see the module docstring)."""

    def __init__(self, sc, run: str, session, *, agent_ids=None, deadline_ms=None,
                 failsafe: str = "hold", failsafe_after: int = DEFAULT_FAILSAFE_AFTER,
                 realtime: bool = False, speed: float = 1.0,
                 wait_agents_s: float = DEFAULT_WAIT_AGENTS_S, wait_recorder: bool = False,
                 progress: bool = False, stop: StopFlag | None = None, hub: str | None = None):
        from plant_server.plant import make_plant
        from topology.graph import load_graph
        from dess.runtime.links import PLANT, Receiver
        from dess.runtime.links_config import links_for_scenario

        import zenoh
        self._zenoh = zenoh
        wire.check_run_id(run)
        check_options(deadline_ms, failsafe, failsafe_after, realtime, speed, wait_agents_s)
        self.sc, self.run, self.session = sc, run, session
        self.graph = load_graph(sc.topology)
        self.plant = make_plant(sc)
        # compile (or load from numba's cache) the integrator's kernels now, while the agents
        # start, not inside step 0: on a fresh install that took ~1.4 s in the first step
        # (a stall in real time, a wrong steps/s in lockstep). A throwaway plant takes a step.
        warm = make_plant(sc)
        warm.measure()
        warm.advance(np.zeros(warm.n_gen))
        self.ids = sorted(agent_ids if agent_ids is not None else self.graph.ids)
        if len(self.ids) != self.plant.n_gen or self.ids != list(range(1, self.plant.n_gen + 1)):
            raise UsageError(f"the plant needs one agent per generator 1..{self.plant.n_gen}")
        # setpoint links agent i -> plant: impaired only when the links file says so
        cfg = links_for_scenario(sc, self.graph)
        self.links_cfg = cfg
        self.sp_rx = Receiver(cfg, PLANT, self.ids) if cfg.touches(PLANT, self.ids) else None
        self.ctl_pending: list[tuple[dict, list]] = []   # validated requests, not yet sent
        self.link_changes: list[dict] = []                 # confirmed changes (summary)
        self._ctl_seen: set[str] = set()                   # request ids taken
        self.realtime, self.speed = bool(realtime), float(speed)
        self.period_s = sc.Ts_s / self.speed
        if realtime:
            frac = DEFAULT_RT_DEADLINE_FRAC * self.period_s
            self.deadline_s = min(deadline_ms / 1e3, 0.95 * self.period_s) if deadline_ms else frac
        else:
            self.deadline_s = (deadline_ms or DEFAULT_DEADLINE_MS) / 1e3
        self.failsafe, self.failsafe_after = failsafe, failsafe_after
        self.wait_agents_s, self.wait_recorder = wait_agents_s, wait_recorder
        self.progress = progress
        self.warn = Warner("plant")
        self.q: queue.SimpleQueue = queue.SimpleQueue()    # setpoint samples; (kind, x)
        self.stop = stop
        # presence and failure state
        self.alive: set[int] = set()
        self.recorder_alive = False
        self.failsafe_set: set[int] = set()
        self.streak = {i: 0 for i in self.ids}
        self.P_last = np.zeros(self.plant.n_gen)
        # counters
        self.misses = 0
        self.miss_by = {i: 0 for i in self.ids}
        self.late = 0
        self.late_by = {i: 0 for i in self.ids}
        self.duplicates = 0
        self.rejected = 0
        self.rejected_by: dict[str, int] = {}
        self.agent_rejected: dict[int, int] = {}
        self.setpoints_ok = 0
        self.meas_sent = 0
        self.status_sent = 0
        self.log: list[dict] = []          # presence / failsafe events
        self.rtt: list[float] = []         # meas(k) out -> last setpoint(k) in, s
        self.step_wall: list[float] = []   # whole step incl. integration, s
        self.lateness: list[float] = []    # real time: tick start - scheduled tick, s
        self.loop: list[float] = []        # real time: scheduled tick -> step done, s
        self.overruns = 0
        self.k_cur = -1
        self._got: dict[int, dict] = {}
        self._events = scenario_events(sc)
        self._rows_d, self._rows_w = _trace_rows(self.plant)
        self.config = self._config(deadline_ms, hub)
        self._config_payload = wire.encode("config", self.config)
        self.config_queries = 0
        self._declare()

    def _config(self, deadline_ms, hub) -> dict:
        """The config message: what ``dess run`` writes as the metadata records dess.scenario
        and dess.run (same content), plus the plant's versions."""
        from dess.log.recorder import versions_metadata
        options = {"run": self.run, "mode": "realtime" if self.realtime else "lockstep",
                   "speed": self.speed, "deadline_ms": deadline_ms, "failsafe": self.failsafe,
                   "failsafe_after": self.failsafe_after, "hub": hub, "agents": list(self.ids)}
        return {"run": self.run, "k": 0, "t": 0.0, "scenario": self.sc.to_dict(),
                "options": options, "versions": versions_metadata()}

    # ------------------------------------------------------------------ zenoh plumbing
    def _declare(self):
        z, s, run = self._zenoh, self.session, self.run
        q = self.q
        self._alive_prefix = wire.alive_key(run, "")
        # setpoint samples go straight into the loop's queue (the queue's C put as the
        # callback: no Python in Zenoh's threads), each decoded as soon as the loop has it
        self.sub_sp = s.declare_subscriber(
            f"dess/{run}/agent/*/setpoint", z.handlers.Callback(q.put, indirect=False))
        self.sub_alive = s.liveliness().declare_subscriber(
            f"dess/{run}/alive/**",
            z.handlers.Callback(lambda smp: q.put((_ALIVE, smp)), indirect=False), history=True)
        self.pub_meas = {i: s.declare_publisher(wire.meas_key(run, i)) for i in self.ids}
        self.pub_status = s.declare_publisher(wire.status_key(run))
        self.sub_links = s.declare_subscriber(
            wire.links_key(run),
            z.handlers.Callback(lambda smp: q.put((_CTL, smp)), indirect=False))
        self.pub_links = s.declare_publisher(wire.links_key(run))
        self.pub_config = s.declare_publisher(wire.config_key(run))
        self.qbl_config = s.declare_queryable(wire.config_key(run), self._on_config_query)
        self.token = s.liveliness().declare_token(wire.alive_key(run, "plant"))

    def _on_config_query(self, query):
        """Zenoh thread: answer with the encoded config (built once; nothing else to do)."""
        try:
            query.reply(wire.config_key(self.run), self._config_payload)
            self.config_queries += 1
        except Exception:                # a query whose session went away
            pass

    def wake(self):
        self.q.put((_WAKE, None))

    def close(self):
        for obj in (self.token, self.sub_sp, self.sub_alive, self.pub_status,
                    self.sub_links, self.pub_links, self.pub_config, self.qbl_config,
                    *self.pub_meas.values()):
            try:
                obj.undeclare()
            except Exception:
                pass

    # ------------------------------------------------------------------ message handling
    def _handle(self, item) -> None:
        if type(item) is not tuple:                      # a setpoint sample
            self._on_setpoint(item)
            return
        typ, smp = item
        if typ == _ALIVE:
            self._on_alive(smp)
        elif typ == _CTL:
            self._on_links(smp)

    def _on_links(self, smp):
        """A request to change link impairments: validated now, sent on at the next step."""
        from dess.runtime.links_config import changes_from_wire
        key = wire.links_key(self.run)
        try:
            msg = wire.decode("links", smp.payload.to_bytes(), run=self.run)
        except wire.WireError as e:
            self._reject("links", key, str(e))
            return
        if msg.get("origin") == "plant":             # a confirmation (ours)
            return
        rid = msg.get("id")
        if rid is not None and rid in self._ctl_seen:  # requests are re-sent until confirmed
            return
        try:
            changes = changes_from_wire(msg, self.graph)
        except UsageError as e:
            self._reject("links", key, str(e))
            return
        if rid is not None:
            self._ctl_seen.add(rid)
        self.ctl_pending.append((msg, changes))

    def _forward_links(self, k: int):
        """Confirm the pending requests for step k on: fix at_s (>= t_k), apply the setpoint-
        link changes here and re-publish for the agents, before meas(k) goes out."""
        from dataclasses import replace

        from dess.runtime.links import PLANT, Receiver
        Ts = self.sc.Ts_s
        t = k * Ts
        for msg, changes in self.ctl_pending:
            out = []
            for c in changes:
                late = c.at_s is not None and c.at_s < t - 1e-9
                at = t if (c.at_s is None or late) else c.at_s
                at_k = max(k, math.ceil(at / Ts - 1e-6))
                req = c.at_s
                c = replace(c, at_s=at)
                if any(c.targets(i, PLANT) for i in self.ids):
                    if self.sp_rx is None:
                        self.sp_rx = Receiver(self.links_cfg, PLANT, self.ids)
                    self.sp_rx.schedule(c)
                d = {**c.to_dict(), "at_k": at_k}
                out.append(d)
                self.link_changes.append({**d, "id": msg.get("id"), "confirmed_k": k,
                                          "requested_at_s": req, "late": late})
                if late:
                    self.warn("links-late", f"link change {c.link} for t={req} s came "
                                            f"at step {k}: applied from t={t:.4f} s")
            self.pub_links.put(wire.encode("links", {
                "run": self.run, "k": k, "t": t, "changes": out, "origin": "plant",
                "id": msg.get("id")}))
        self.ctl_pending = []

    def _reject(self, why: str, key: str, detail: str):
        self.rejected += 1
        self.rejected_by[why] = self.rejected_by.get(why, 0) + 1
        self.warn("reject", f"rejected message on {key}: {detail}")

    def _on_setpoint(self, smp):
        key = str(smp.key_expr)
        try:
            _run, kind, i = wire.parse_key(key)
            if kind != "setpoint" or i not in self.streak:
                raise wire.WireError(f"unexpected key {key}")
            msg = wire.decode("setpoint", smp.payload.to_bytes(), run=self.run)
            if msg["i"] != i:
                raise wire.WireError(f"agent id {msg['i']} on agent {i}'s key")
        except wire.WireError as e:
            self._reject("malformed", key, str(e))
            return
        if "rejected" in msg:
            self.agent_rejected[i] = msg["rejected"]
        k = msg["k"]
        if k == self.k_cur:
            if i in self._got:
                self.duplicates += 1
                return
            self._got[i] = msg
        elif k < self.k_cur:
            self.late += 1
            self.late_by[i] += 1
            self.warn("late", f"late setpoint from agent {i}: step {k} at step {self.k_cur}")
            if i in self.failsafe_set and i in self.alive:     # it is back: wait for it again
                self.failsafe_set.discard(i)
                self.streak[i] = 0
                self._event("responding", i)
        else:
            self._reject("future", key, f"setpoint for step {k} while at step {self.k_cur}")

    def _on_alive(self, smp):
        key = str(smp.key_expr)
        who = key[len(self._alive_prefix):] if key.startswith(self._alive_prefix) else ""
        put = smp.kind == self._zenoh.SampleKind.PUT
        if who == "recorder":
            self.recorder_alive = put
            return
        if not who.startswith("agent/"):
            return
        try:
            i = int(who.split("/", 1)[1])
        except ValueError:
            return
        if i not in self.streak:
            self.warn("unknown-agent", f"ignoring liveliness of unknown agent {who!r}")
            return
        if put and i not in self.alive:
            self.alive.add(i)
            if self.k_cur >= 0:
                self._event("rejoined", i)
                self.failsafe_set.discard(i)
                self.streak[i] = 0
        elif not put and i in self.alive:
            self.alive.discard(i)
            self._event("died", i)
            self.warn("died", f"agent {i} is gone (liveliness token dropped) at step "
                              f"{max(self.k_cur, 0)}")

    def _event(self, what: str, i: int):
        k = max(self.k_cur, 0)
        self.log.append({"event": what, "i": i, "k": k, "t": k * self.sc.Ts_s,
                         "wall_s": round(time.monotonic() - getattr(self, "_t_start", 0.0), 6)})

    def _drain(self):
        q = self.q
        while not q.empty():
            try:
                item = q.get_nowait()
            except queue.Empty:
                return
            self._handle(item)

    def _get(self, timeout: float):
        try:
            return self.q.get(timeout=max(0.0, timeout))
        except queue.Empty:
            return None

    # ------------------------------------------------------------------ phases
    def wait_for_agents(self):
        t_end = time.monotonic() + self.wait_agents_s
        while True:
            missing = [i for i in self.ids if i not in self.alive]
            if not missing and (self.recorder_alive or not self.wait_recorder):
                return
            if self.stop:
                raise RuntimeFailure("interrupted while waiting for agents")
            rem = t_end - time.monotonic()
            if rem <= 0:
                who = [f"agent {i}" for i in missing]
                if self.wait_recorder and not self.recorder_alive:
                    who.append("the recorder")
                raise RuntimeFailure(
                    f"not present after {self.wait_agents_s:g} s: {', '.join(who)} "
                    f"(run {self.run}; started with the same --run and --connect?)")
            item = self._get(min(rem, 0.25))
            if item is not None:
                self._handle(item)

    def _publish_meas(self, meas: list[dict]):
        run = self.run
        for m in meas:
            m["run"] = run
            self.pub_meas[m["i"]].put(wire.encode("meas", m))
        self.meas_sent += len(meas)

    def _collect(self, t_until: float):
        """Take setpoints of the current step until all awaited agents answered or t_until."""
        got = self._got
        while True:
            self._drain()
            pending = [i for i in self.ids
                       if i in self.alive and i not in self.failsafe_set and i not in got]
            if not pending or self.stop:
                return
            item = self._get(t_until - time.perf_counter())
            if item is None:                 # the deadline
                self._drain()
                return
            self._handle(item)

    def _apply(self) -> np.ndarray:
        got = self._got
        if self.sp_rx is not None:                 # impaired setpoint links: what arrives
            t = self.k_cur * self.sc.Ts_s
            for i in self.ids:
                if i in got:
                    self.sp_rx.offer(i, t, {"k": self.k_cur, "P_s": got[i]["P_s"]})
            for i, m in self.sp_rx.release(t).items():
                self.P_last[i - 1] = m["P_s"]
        P = self.P_last.copy()
        for i in self.ids:
            m = got.get(i)
            if m is not None:
                if self.sp_rx is None:
                    P[i - 1] = m["P_s"]
                    self.P_last[i - 1] = m["P_s"]
                self.setpoints_ok += 1
                self.streak[i] = 0
                if i in self.failsafe_set:
                    self.failsafe_set.discard(i)
                    self._event("responding", i)
                continue
            self.misses += 1
            self.miss_by[i] += 1
            self.streak[i] += 1
            if self.streak[i] >= self.failsafe_after and i not in self.failsafe_set:
                self.failsafe_set.add(i)
                self._event(f"failsafe-{self.failsafe}", i)
                self.warn("failsafe", f"agent {i}: {self.streak[i]} missed periods, failsafe "
                                      f"{self.failsafe} from step {self.k_cur}")
            if i in self.failsafe_set and self.failsafe == "zero":
                P[i - 1] = 0.0
                self.P_last[i - 1] = 0.0        # held until the agent sends a new value
        return P

    def _status(self, k: int, clips_total: int, done: bool, events: list[str],
                row0: int | None = None):
        msg = {"run": self.run, "k": k, "t": k * self.sc.Ts_s, "misses": self.misses,
               "clips": clips_total, "done": done, "events": events,
               "dead": [i for i in self.ids if i not in self.alive],
               "failsafe": sorted(self.failsafe_set),
               "mode": "realtime" if self.realtime else "lockstep"}
        if row0 is not None:
            # the integration rows of this step, from its start (the previous step's end)
            r1 = self.plant._row
            d = self._rows_d[row0:r1]
            w = self._rows_w[row0:r1]
            spread = float((d.max(axis=1) - d.min(axis=1)).max())
            w_max = float(np.abs(w).max())
            if math.isfinite(spread) and math.isfinite(w_max):   # a diverged run: left out
                msg["delta"] = d[-1].tolist()
                msg["d_omega"] = w[-1].tolist()
                msg["spread_max"] = spread
                msg["d_omega_max"] = w_max
        self.pub_status.put(wire.encode("status", msg))
        self.status_sent += 1

    def _events_in(self, k: int) -> list[str]:
        Ts = self.sc.Ts_s
        return [d for te, d in self._events if k * Ts - 1e-9 <= te < (k + 1) * Ts - 1e-9]

    def run_loop(self):
        plant = self.plant
        n = plant.n_steps
        self._t_start = t_start = time.monotonic()
        cpu0 = time.process_time()
        t_prog = 0.0
        self.pub_config.put(self._config_payload)     # before step 0 (also a queryable)
        prog = None
        if self.progress:
            from dess.runtime.progress import Progress
            prog = Progress("dess plant", total=n)
        t0 = time.perf_counter() + 0.001
        self.aborted = None
        while not plant.done:
            if self.stop:
                self.aborted = f"signal {self.stop.signum}"
                break
            k = plant.k
            if self.realtime:
                tick = t0 + k * self.period_s
                while True:                       # wait for the tick, handling messages
                    item = self._get(tick - time.perf_counter() - 0.0008)
                    if item is None:
                        break
                    self._handle(item)
                while time.perf_counter() < tick:
                    pass
                lat = time.perf_counter() - tick
                self.lateness.append(lat)
                if lat > self.period_s:
                    self.overruns += 1
            self._drain()                          # presence changes before the step
            if self.ctl_pending:                   # link changes: before meas(k)
                self._forward_links(k)
            self.k_cur = k
            self._got = {}
            t_pub = time.perf_counter()
            self._publish_meas(plant.measure())
            t_until = (tick if self.realtime else t_pub) + self.deadline_s
            self._collect(t_until)
            if len(self._got) == len(self.ids):
                self.rtt.append(time.perf_counter() - t_pub)
            P = self._apply()
            row0 = plant._row - 1
            plant.advance(P)
            self._status(k, plant.clipped, plant.done, self._events_in(k), row0)
            t_done = time.perf_counter()
            self.step_wall.append(t_done - t_pub)
            if self.realtime:
                self.loop.append(t_done - tick)
            if k == 0:                             # numba / first-call objects are here now
                quiet_gc()
            if prog and (time.monotonic() - t_prog > 0.5 or plant.done):
                t_prog = time.monotonic()
                prog.update(plant.k, f"t={plant.t:6.2f} s  misses {self.misses}  "
                                     f"dead {len(self.ids) - len(self.alive)}")
        if prog:
            prog.close()
        if self.aborted:                           # tell the recorder we stop here
            self._status(plant.k, plant.clipped, True, ["aborted"])
        self.wall_s = time.monotonic() - t_start
        self.cpu_s = time.process_time() - cpu0
        self._drain()

    # ------------------------------------------------------------------ results
    def summary(self) -> dict:
        plant = self.plant
        s = dict(plant.result().summary())
        steps = plant.k
        s.update({
            "run": self.run,
            "mode": "realtime" if self.realtime else "lockstep",
            "speed": self.speed if self.realtime else None,
            "steps": steps,
            "n_steps": plant.n_steps,
            "complete": steps == plant.n_steps and not self.aborted,
            "aborted": self.aborted,
            "wall_s": round(self.wall_s, 4),
            "cpu_s": round(self.cpu_s, 4),
            "steps_per_s": round(steps / self.wall_s, 1) if self.wall_s > 0 else None,
            "deadline_ms": round(self.deadline_s * 1e3, 3),
            "failsafe": self.failsafe,
            "failsafe_after": self.failsafe_after,
            "deadline_misses": self.misses,
            "misses_by_agent": {str(i): c for i, c in self.miss_by.items() if c},
            "late_setpoints": self.late,
            "duplicate_setpoints": self.duplicates,
            "rejected_messages": self.rejected,
            "rejected_by_reason": self.rejected_by,
            "agent_rejected_messages": {str(i): c for i, c in sorted(self.agent_rejected.items())},
            "presence_events": self.log,
            "failsafe_at_end": sorted(self.failsafe_set),
            "dead_at_end": [i for i in self.ids if i not in self.alive],
            "plant_messages": {"meas_sent": self.meas_sent, "status_sent": self.status_sent,
                               "setpoints_used": self.setpoints_ok,
                               "config_queries": self.config_queries},
            "round_trip_ms": stats_ms(self.rtt),
            "setpoint_links": self.sp_rx.stats() if self.sp_rx is not None else None,
            "link_changes": self.link_changes,
            "step_ms": stats_ms(self.step_wall),
            "scenario": self.sc.to_dict(),
        })
        if self.realtime:
            s["realtime"] = {"period_ms": round(self.period_s * 1e3, 4),
                             "tick_lateness_ms": stats_ms(self.lateness),
                             "loop_ms": stats_ms(self.loop), "overruns": self.overruns}
        return s

    def write_outputs(self, out_dir, summary: dict, fig: bool = True) -> dict:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        res = self.plant.result()
        buf = io.BytesIO()
        np.savez(buf, t=res.t, delta=res.delta, d_omega=res.d_omega, P_e=res.P_e, t_k=res.t_k,
                 P_s=res.P_s, limit_pu=res.limit_pu)
        tmp = out / f".trajectory.npz.tmp{os.getpid()}"
        tmp.write_bytes(buf.getvalue())
        os.replace(tmp, out / "trajectory.npz")
        files = {"summary": str(out / "summary.json"), "trajectory": str(out / "trajectory.npz")}
        if fig:
            figpath = out / "fig4.png"
            try:
                from dess.studies import plots
                f4 = getattr(plots, "fig4", None)
            except ImportError:
                f4 = None
            if f4 is not None:
                try:
                    tmpfig = out / f".fig4.tmp{os.getpid()}.png"
                    f4(res, tmpfig)
                    os.replace(tmpfig, figpath)
                    files["fig4"] = str(figpath)
                except Exception as e:      # a plot must never lose the run
                    self.warn("fig4", f"fig4.png not written: {type(e).__name__}: {e}")
        summary["files"] = files
        atomic_write_json(out / "summary.json", summary)
        return summary


def _trace_rows(plant):
    """(rotor angles, speed deviations) of every integration row, as views of the plant's
    history arrays (rows x generators): the classical plant's and the detailed one's."""
    if hasattr(plant, "_d"):
        return plant._d, plant._w
    return plant._x[:, 0], plant._x[:, 1]


def main(sc, run: str, connect=(), listen=(), *, mode: str | None = None,
         deadline_ms: float | None = None, failsafe: str = "hold",
         failsafe_after: int = DEFAULT_FAILSAFE_AFTER, realtime: bool = False,
         speed: float = 1.0, wait_agents_s: float = DEFAULT_WAIT_AGENTS_S,
         wait_recorder: bool = False, out_dir=None, progress: bool = False,
         connect_timeout_s: float = 3.0, fig: bool = True, ready_file=None) -> dict:
    """Run the plant process to the end of the scenario; returns the summary (also written to
    ``out_dir``/summary.json, default ``logs/<run>``). UsageError on bad input, RuntimeFailure
    if the agents do not show up."""
    from dess.runtime.transport import open_session

    _valid_run(run)
    check_options(deadline_ms, failsafe, failsafe_after, realtime, speed, wait_agents_s)
    from topology.graph import load_graph
    load_graph(sc.topology)                      # UsageError before any network activity
    if mode is None:
        mode = "client" if connect and not listen else "router"
    session = open_session(mode, connect, listen, timeout_s=connect_timeout_s)
    if ready_file:                               # listening now (dess run waits for this)
        from dess.runtime.process import write_ready_file
        write_ready_file(ready_file, {"pid": os.getpid(), "listen": list(listen)})
    srv = None
    stop = StopFlag()
    try:
        srv = PlantServer(sc, run, session, deadline_ms=deadline_ms, failsafe=failsafe,
                          failsafe_after=failsafe_after, realtime=realtime, speed=speed,
                          wait_agents_s=wait_agents_s, wait_recorder=wait_recorder,
                          progress=progress, stop=stop,
                          hub=(list(listen) or list(connect) or [None])[0])
        stop._wake = srv.wake
        quiet_gc()
        srv.wait_for_agents()
        srv.run_loop()
        summary = srv.summary()
        summary = srv.write_outputs(out_dir or Path("logs") / run, summary, fig=fig)
        return summary
    finally:
        stop.restore()
        if srv is not None:
            srv.close()
        from dess.runtime.transport import close_session
        close_session(session)


def _valid_run(run) -> bool:
    try:
        wire.check_run_id(run)
        return True
    except wire.WireError as e:
        raise UsageError(str(e)) from None


def one_line(summary: dict) -> str:
    st = summary.get("stabilization_time_s")
    return (f"run {summary['run']}: {'stable' if summary.get('stable') else 'UNSTABLE'}"
            f", stabilisation {'never within the band' if st is None else f'{st:.2f} s'}, {summary['steps']}/"
            f"{summary['n_steps']} steps in {summary['wall_s']:.2f} s "
            f"({summary['steps_per_s']} steps/s), misses {summary['deadline_misses']}, "
            f"clipped {summary.get('clipped')}, rejected {summary['rejected_messages']}")


__all__ = ["PlantServer", "main", "scenario_events", "one_line", "to_json"]
