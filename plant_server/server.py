"""The plant process (``dess plant``): the grid integrated one control period at a time,
talking to the agents over Zenoh.

Protocol (keys in :mod:`dess.runtime.wire`):

1. Declare the liveliness token ``alive/plant``; wait until every agent of the topology has
   declared ``alive/agent/<i>`` (and the recorder, with ``wait_recorder``); give up after
   ``wait_agents_s`` naming who is missing.
2. Step k: publish meas(k) of generator i on ``gen/<i>/meas`` (i = 1..N, the case's generators).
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
   (a bad one, or one claiming ``origin = "plant"``, is rejected and counted), fixes its
   ``at_s`` (no earlier than the step about to run; a request that comes too late is applied
   from that step and marked ``late``), and confirms it with ``origin = "plant"`` just before
   that step's measurements: to agent i on ``ctl/links/<i>`` the changes of i's links, in full
   on ``ctl/links/confirmed``. Agents apply only their own key (which only the plant may put
   on), so all of them switch at the same step (the Zenoh route keeps the order of one
   session's messages). Changes of setpoint links are applied here.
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
future) are rejected by :func:`dess.runtime.wire.decode` and counted per reason and sender
(``rejections`` in the summary) with a warning; nothing a peer sends stops the plant. Late
ones (an older step) are counted.
At the end the summary (``Plant.result().summary()`` + runtime counters) is written to
``<out_dir>/summary.json`` atomically, the trajectory to ``trajectory.npz`` and a figure
(``fig4.png``) drawn by the caller's ``figure`` function, if it gives one.

This module is the Zenoh adapter only: the setpoint gate (misses, late and duplicate
setpoints, failsafe) is :mod:`plant_server.gate`, the link-change sequencer
:mod:`plant_server.sequencer`, the counters and the summary :mod:`plant_server.report`, the
options :mod:`plant_server.options`.
"""
from __future__ import annotations

import math
import queue
import time
from pathlib import Path

import numpy as np

from dess.config.errors import UsageError
from dess.runtime import intake, wire
from dess.runtime.process import RuntimeFailure, StopFlag, Warner, quiet_gc, run_process
from plant_server import report, server_info
from plant_server.gate import SetpointGate
from plant_server.options import PlantOptions, run_record
from plant_server.report import PlantCounters, scenario_events
from plant_server.sequencer import LinkSequencer

_ALIVE, _WAKE, _CTL, _ACK = 1, 2, 3, 4
LINGER_S = 5.0                   # the hub waits at most this long for the recorder to leave


class PlantServer:
    """One run of the plant over an open Zenoh session (see the module docstring)."""

    def __init__(self, sc, opts: PlantOptions, session, *, agent_ids=None,
                 stop: StopFlag | None = None):
        from plant_server.plant import make_plant
        from topology.for_case import graph_for
        from dess.runtime.links import PLANT, Receiver
        from dess.runtime.links_config import links_for_scenario

        import zenoh
        self._zenoh = zenoh
        self.opts = opts.check()
        self.sc, self.run, self.session = sc, opts.run, session
        self.plant = make_plant(sc)
        self.graph = graph_for(sc, self.plant.case)
        # compile (or load from numba's cache) the integrator's kernels now, while the agents
        # start, not inside step 0: on a fresh install that took ~1.4 s in the first step
        # (a stall in real time, a wrong steps/s in lockstep). A throwaway plant takes a step.
        warm = make_plant(sc)
        warm.measure()
        warm.advance(np.zeros(warm.n_gen))
        self.ids = sorted(agent_ids if agent_ids is not None else self.graph.ids)
        self.n = self.plant.n_gen                # the run's agents 1..n: what the decoder accepts
        self._agent_ids = frozenset(str(i) for i in range(1, self.n + 1))
        self._sp_dec: dict[str, tuple] = {}      # an agent's setpoint key -> (i, its decoder)
        if len(self.ids) != self.plant.n_gen or self.ids != list(range(1, self.plant.n_gen + 1)):
            raise UsageError(f"the plant needs one agent per generator 1..{self.plant.n_gen}")
        self.warn = Warner("plant")
        self.gate = SetpointGate(self.ids, sc.Ts_s, opts.failsafe, opts.failsafe_after,
                                 warn=self.warn)
        # setpoint links agent i -> plant: impaired only when the links file says so
        cfg = links_for_scenario(sc, self.graph)
        if cfg.touches(PLANT, self.ids):
            self.gate.rx = Receiver(cfg, PLANT, self.ids)
        self.sequencer = LinkSequencer(self.run, self.graph, cfg, self.ids, self.gate,
                                       sc.Ts_s, self.warn)
        self.counters = PlantCounters()
        self.speed = float(opts.speed)
        self.period_s = sc.Ts_s / self.speed
        self.deadline_s = opts.deadline_s(self.period_s)
        self.q: queue.SimpleQueue = queue.SimpleQueue()    # setpoint samples; (kind, x)
        self.stop = stop
        from plant_server.recorder_wait import RecorderWait
        self.recorder = RecorderWait(sc.Ts_s, self.warn, self._get, self._handle, stop)
        self.aborted = None
        self.acl_denials = None            # an AclDenials (main, --count-acl-drops)
        self.wall_s = self.cpu_s = 0.0
        self._t_start = time.monotonic()
        self._events = scenario_events(sc)
        from dess.config.events import records
        self._event_records = records(sc)       # published one by one as they happen
        self._rows_d, self._rows_w = server_info.trace_rows(self.plant)
        self.config = {"run": self.run, "k": 0, "t": 0.0, "scenario": sc.to_dict(),
                       "options": run_record(opts, opts.transport.hub, self.ids),
                       "versions": server_info.versions(sc),
                       "graph": server_info.graph_message(self.graph)}
        self._config_payload = wire.encode("config", self.config)
        if len(self._config_payload) > wire.MAX_PAYLOAD:     # a very large graph: name and N only
            self.config["graph"] = {k: v for k, v in self.config["graph"].items() if k != "links"}
            self._config_payload = wire.encode("config", self.config)
            self.warn("config", f"the graph's {len(self.graph.links)} links do not fit the config "
                                f"message ({wire.MAX_PAYLOAD} bytes): left out")
        self._declare()
        self.security = server_info.security(opts.transport, session, self.run)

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
        from dess.runtime.transport import stream_qos
        qos = stream_qos()                 # a flood on the hub never drops these
        self.pub_meas = {i: s.declare_publisher(wire.meas_key(run, i), **qos) for i in self.ids}
        self.pub_status = s.declare_publisher(wire.status_key(run), **qos)
        self.pub_event = s.declare_publisher(wire.event_key(run), **qos)
        self.sub_links = s.declare_subscriber(
            wire.links_key(run),
            z.handlers.Callback(lambda smp: q.put((_CTL, smp)), indirect=False))
        # confirmations: in full (dess links set, the log) and to each agent its own part
        self.pub_links = s.declare_publisher(wire.links_key(run, "confirmed"), **qos)
        self.pub_links_to = {i: s.declare_publisher(wire.links_key(run, i), **qos)
                             for i in self.ids}
        self.sub_ack = s.declare_subscriber(
            wire.ack_key(run),
            z.handlers.Callback(lambda smp: q.put((_ACK, smp)), indirect=False))
        self.pub_config = s.declare_publisher(wire.config_key(run))
        self.qbl_config = s.declare_queryable(wire.config_key(run), self._on_config_query)

    def _on_config_query(self, query):
        """Zenoh thread: answer with the encoded config (built once; nothing else to do)."""
        try:
            query.reply(wire.config_key(self.run), self._config_payload)
            self.counters.config_queries += 1
        except Exception:                # a query whose session went away
            pass

    def access_counts(self) -> dict | None:
        """What the hub refused so far (ACL drops, refused sessions): counted here when this
        plant is the hub, else the hub's answer (``dess router``); None if not counted."""
        if self.acl_denials is not None:
            return self.acl_denials.summary()
        if self.security.get("enforced_by") == "the hub":
            from dess.runtime.access import ask_hub_security
            got = (ask_hub_security(self.session, self.run, 1.0) or {}).get("denials")
            if got is not None:
                return got
        return server_info.access_not_counted(self.security, self.opts.count_acl_drops)

    def wake(self):
        self.q.put((_WAKE, None))

    def close(self):
        for obj in (self.sub_sp, self.sub_alive, self.pub_status, self.pub_event, self.sub_links,
                    self.sub_ack,
                    self.pub_links, self.pub_config, self.qbl_config, *self.pub_meas.values(),
                    *self.pub_links_to.values()):
            try:
                obj.undeclare()
            except Exception:
                pass

    # ------------------------------------------------------------------ message handling
    def _wall(self) -> float:
        return time.monotonic() - self._t_start

    def _handle(self, item) -> None:
        try:
            if type(item) is not tuple:                  # a setpoint sample
                self._on_setpoint(item)
                return
            typ, smp = item
            if typ == _ALIVE:
                self._on_alive(smp)
            elif typ == _CTL:
                self._on_links(smp)
            elif typ == _ACK:
                self._on_ack(smp)
        except Exception as e:     # noqa: BLE001 - the last line: a sample never stops the plant
            self._reject("internal", "", f"{type(e).__name__} handling a sample: {e}")

    def _reject(self, why: str, key: str, detail: str):
        self.counters.reject(why, intake.sender_of(key, self.n), detail)
        self.warn("reject", f"rejected message on {key[:wire.MAX_KEY]!r}: {detail}")

    def _on_links(self, smp):
        """A request to change link impairments: validated now, sent on at the next step."""
        key = wire.links_key(self.run)
        try:
            msg = wire.decode("links", smp.payload, run=self.run)
        except wire.WireError as e:
            self._reject(e.reason, key, str(e))
            return
        try:
            why = self.sequencer.request(msg)
        except Exception as e:            # noqa: BLE001 - a request must never stop the plant
            why = f"{type(e).__name__} in the request"
        if why is not None:
            self._reject("links", key, why)

    def _on_ack(self, smp):
        """The recorder's acknowledgement: every step up to k is written to its log."""
        key = wire.ack_key(self.run)
        try:
            msg = wire.decode("ack", smp.payload, run=self.run)
        except wire.WireError as e:
            self._reject(e.reason, key, str(e))
            return
        if msg["k"] > max(self.gate.k, 0):
            self._reject("ahead", key, f"recorder ack for step {msg['k']} at step {self.gate.k}")
            return
        self.recorder.ack(msg["k"])

    def _setpoint_decoder(self, key: str):
        """(i, decode) of an agent's setpoint key (:func:`dess.runtime.wire.key_decoder`),
        kept for the run's agents' keys only; WireError for any other key."""
        kind, i, dec = wire.key_decoder(key, self.run, self.n)
        if kind != "setpoint" or not self.gate.knows(i):
            raise wire.WireError(f"unexpected key {key[:wire.MAX_KEY]!r}", "key")
        self._sp_dec[key] = (i, dec)
        return i, dec

    def _on_setpoint(self, smp):
        key = str(smp.key_expr)
        try:
            i, dec = self._sp_dec.get(key) or self._setpoint_decoder(key)
            msg = dec(smp.payload.to_bytes())
        except wire.WireError as e:
            self._reject(e.reason, key, str(e))
            return
        if "rejected" in msg:
            self.counters.agent_rejected[i] = msg["rejected"]
        if "faults" in msg:
            self.counters.agent_faults[i] = msg["faults"]
        if self.gate.offer(i, msg, self._wall()) == "future":
            self._reject("ahead", key, f"setpoint for step {msg['k']} while at step "
                                       f"{self.gate.k}")

    def _on_alive(self, smp):
        key = str(smp.key_expr)
        who = key[len(self._alive_prefix):] if key.startswith(self._alive_prefix) else ""
        put = smp.kind == self._zenoh.SampleKind.PUT
        if who == "recorder":
            self.recorder.presence(put, self.gate.k)
            return
        if not who.startswith("agent/"):
            return
        idx = who[len("agent/"):]
        i = int(idx) if idx in self._agent_ids else None  # "agent/3" only (not "agent/٣")
        if i is None or not self.gate.knows(i):
            self.warn("unknown-agent", f"ignoring liveliness of unknown agent {who[:64]!r}")
            return
        self.gate.presence(i, put, self._wall())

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
        o = self.opts
        t_end = time.monotonic() + o.wait_agents_s
        while True:
            missing = [i for i in self.ids if i not in self.gate.alive]
            if not missing and (self.recorder.alive or not o.wait_recorder):
                return
            if self.stop:
                raise RuntimeFailure("interrupted while waiting for agents")
            rem = t_end - time.monotonic()
            if rem <= 0:
                who = [f"agent {i}" for i in missing]
                if o.wait_recorder and not self.recorder.alive:
                    who.append("the recorder")
                raise RuntimeFailure(
                    f"not present after {o.wait_agents_s:g} s: {', '.join(who)} "
                    f"(run {self.run}; started with the same --run and --connect?)")
            item = self._get(min(rem, 0.25))
            if item is not None:
                self._handle(item)

    def _publish_meas(self, meas: list[dict]):
        run = self.run
        for m in meas:
            m["run"] = run
            self.pub_meas[m["i"]].put(wire.encode("meas", m))
        self.counters.meas_sent += len(meas)

    def _collect(self, t_until: float):
        """Take setpoints of the current step until all awaited agents answered or t_until."""
        while True:
            self._drain()
            if not self.gate.pending() or self.stop:
                return
            item = self._get(t_until - time.perf_counter())
            if item is None:                 # the deadline
                self._drain()
                return
            self._handle(item)

    def _status(self, k: int, clips_total: int, done: bool, events: list[str],
                row0: int | None = None):
        gate = self.gate
        msg = {"run": self.run, "k": k, "t": k * self.sc.Ts_s, "misses": gate.misses,
               "clips": clips_total, "done": done, "events": events, "dead": gate.dead(),
               "failsafe": sorted(gate.failsafe_set), "mode": self.opts.mode}
        if done:                                   # the log's record of what was refused
            acc = self.access_counts()
            if acc is not None:
                msg["access"] = acc
        if row0 is not None:
            # the integration rows of this step, from its start (the previous step's end)
            r1 = self.plant._row
            d = self._rows_d[row0:r1]
            w = self._rows_w[row0:r1]
            # the spread over the machines in service (a tripped one's frozen rotor is not the grid's)
            dn = np.delete(d, sorted(self.plant._out), axis=1) if self.plant._out else d
            spread = float((dn.max(axis=1) - dn.min(axis=1)).max())
            w_max = float(np.abs(w).max())
            if math.isfinite(spread) and math.isfinite(w_max):   # a diverged run: left out
                msg["delta"] = d[-1].tolist()
                msg["d_omega"] = w[-1].tolist()
                msg["spread_max"] = spread
                msg["d_omega_max"] = w_max
        self.pub_status.put(wire.encode("status", msg))
        self.counters.status_sent += 1

    def _publish_events(self, k: int) -> None:
        """The timeline's events of step k, each a message of its own (plant/event)."""
        Ts = self.sc.Ts_s
        for r in self._event_records:
            if k * Ts - 1e-9 <= r["at_s"] < (k + 1) * Ts - 1e-9:
                self.pub_event.put(wire.encode("event", {"run": self.run, "k": k, "t": k * Ts, **r}))

    def _events_in(self, k: int) -> list[str]:
        Ts = self.sc.Ts_s
        return [d for te, d in self._events if k * Ts - 1e-9 <= te < (k + 1) * Ts - 1e-9]

    def _wait_tick(self, tick: float) -> None:
        """Real time: handle messages until the tick, then spin to it."""
        while True:
            item = self._get(tick - time.perf_counter() - 0.0008)
            if item is None:
                break
            self._handle(item)
        while time.perf_counter() < tick:
            pass
        lat = time.perf_counter() - tick
        self.counters.lateness.append(lat)
        if lat > self.period_s:
            self.counters.overruns += 1

    def _step(self, k: int, tick: float | None) -> None:
        """One control period: meas(k) out, setpoints in until the deadline, integrate."""
        plant, c, gate = self.plant, self.counters, self.gate
        self._drain()                              # presence changes before the step
        if tick is None and self.opts.wait_recorder:
            self.recorder.before_step(k)           # lockstep: a step waits for a restarted
                                                   # or a stalled recorder
        if self.sequencer.pending:                 # link changes: before meas(k)
            for msg in self.sequencer.confirm(k):
                for i, part in self.sequencer.addressed(msg).items():
                    self.pub_links_to[i].put(wire.encode("links", part))
                self.pub_links.put(wire.encode("links", msg))
        gate.begin(k)
        if len(plant._out) != len(gate.out):       # a generator tripped: its agent is not waited for
            for g in sorted(plant._out):
                gate.retire(g + 1, self._wall())
        pc = time.perf_counter
        t_pub = pc()
        self._publish_meas(plant.measure())
        t_out = pc()
        self._collect((tick if tick is not None else t_pub) + self.deadline_s)
        t_in = pc()
        if gate.complete():
            c.rtt.append(t_in - t_pub)
        P = gate.apply(self._wall())
        row0 = plant._row - 1
        plant.advance(P)
        t_adv = pc()
        if self._event_records:
            self._publish_events(k)
        self._status(k, plant.clipped, plant.done, self._events_in(k), row0)
        t_done = pc()
        ph = c.phases
        ph["publish"].append(t_out - t_pub)
        ph["wait"].append(t_in - t_out)
        ph["advance"].append(t_adv - t_in)
        ph["status"].append(t_done - t_adv)
        c.step_wall.append(t_done - t_pub)
        if tick is not None:
            c.loop.append(t_done - tick)

    def run_loop(self):
        plant = self.plant
        self._t_start = t_start = time.monotonic()
        cpu0 = time.process_time()
        t_prog = 0.0
        self.pub_config.put(self._config_payload)     # before step 0 (also a queryable)
        prog = None
        if self.opts.progress:
            from dess.runtime.progress import Progress
            prog = Progress("dess plant", total=plant.n_steps)
        t0 = time.perf_counter() + 0.001
        self.aborted = None
        while not plant.done:
            if self.stop:
                self.aborted = f"signal {self.stop.signum}"
                break
            k = plant.k
            tick = None
            if self.opts.realtime:
                tick = t0 + k * self.period_s
                self._wait_tick(tick)
            self._step(k, tick)
            if k == 0:                             # numba / first-call objects are here now
                quiet_gc()
            if prog and (time.monotonic() - t_prog > 0.5 or plant.done):
                t_prog = time.monotonic()
                prog.update(plant.k, f"t={plant.t:6.2f} s  misses {self.gate.misses}  "
                                     f"dead {len(self.gate.dead())}")
        if prog:
            prog.close()
        if self.aborted:                           # tell the recorder we stop here
            self._status(plant.k, plant.clipped, True, ["aborted"])
        self.wall_s = time.monotonic() - t_start
        self.cpu_s = time.process_time() - cpu0
        self._drain()

    def serve(self) -> dict:
        """The whole run: wait for the agents, step to the end; the summary."""
        self.wait_for_agents()
        self.run_loop()
        self._linger()
        return self.summary()

    def _linger(self, timeout_s: float = LINGER_S) -> None:
        """After the final status: while the recorder is there (at most ``timeout_s``), keep
        the session - the run's hub - up, so that what is still queued for the recorder (a
        flood's backlog ahead of the last steps) reaches it instead of going down with the
        hub. The recorder leaves on its own once it has the final status."""
        t_end = time.monotonic() + timeout_s
        while self.recorder.alive and not self.stop and time.monotonic() < t_end:
            item = self._get(0.05)
            if item is not None:
                self._handle(item)

    # ------------------------------------------------------------------ results
    def summary(self) -> dict:
        from topology.for_case import origin
        s = report.summary(self)
        s["graph"] = {"name": self.graph.name, "agents": self.graph.n,
                      "links": len(self.graph.links), "origin": origin(self.sc)}
        return s


def main(sc, opts: PlantOptions, figure=None) -> dict:
    """Run the plant process to the end of the scenario; returns the summary, also written to
    ``opts.out_dir``/summary.json (default ``logs/<run>``) with the trajectory and the figure
    (``figure(result, path)``, optional). UsageError on bad input, RuntimeFailure if the agents
    do not show up."""
    from topology.for_case import graph_for
    opts.check()
    graph_for(sc)                                # UsageError before any network activity
    srv = None
    denials = None
    if opts.count_acl_drops and opts.transport.access and opts.transport.listen:
        from dess.runtime.acl_log import AclDenials
        denials = AclDenials(opts.acl_detail).start()      # before the session opens

    def build(session, stop):
        nonlocal srv
        srv = PlantServer(sc, opts, session, stop=stop)
        srv.acl_denials = denials
        return srv

    # the ready file as soon as the session listens (dess run waits for it to start the
    # agents, while the plant builds and warms up)
    summary = run_process(opts.transport, build, alive=wire.alive_key(opts.run, "plant"),
                          ready_file=opts.ready_file,
                          ready_info={"listen": list(opts.transport.listen)},
                          ready_when="open")
    from dess.runtime import zenoh_log
    zenoh_log.stop()                             # the session is closed: its log's reader too
    return report.write_outputs(opts.out_dir or Path("logs") / opts.run, srv.plant.result(),
                                summary, figure=figure, warn=srv.warn)


__all__ = ["PlantServer", "PlantOptions", "main"]
