"""The agent process (``dess agent --id N``): one generator's storage controller over Zenoh.

Agent i subscribes to its own generator's measurement key and to its neighbours' (per the
run's graph: ``--graph FILE``, the resolved graph ``dess run`` writes for its agents, else the
scenario's topology resolved for its case by :func:`topology.for_case.graph_for`), and to
nothing else; the agents of the run are the graph's 1..N (the case's generators); plus the plant's liveliness token, to know when the run
is over. Callbacks only queue samples; one loop does the work:

* on its own meas(k): lockstep - wait (at most ``neighbour_wait_ms``) until every neighbour's
  meas(k) has arrived too, then compute; real time - compute at once with whatever has arrived.
  The samples go straight into queues (the callback is the queue's C ``put``): the own
  generator's and the control items into the loop's queue, each neighbour's into a queue of its
  own, which wakes the loop only while it waits for that neighbour (own meas(k) taken, the
  neighbour's meas(k) not yet: it waits on the missing neighbour with the highest id, the
  plant's last in a burst). Each time it wakes the loop takes everything that has arrived, own
  first (the plant sends a step's measurements as one burst, so that is usually the whole
  burst); a neighbour's sample arriving before the own one costs no wake-up (issue 27).
  Each neighbour contributes its newest value from a step <= k (``AgentCore`` holds the last
  value heard when there is none).
* publish setpoint(k) on ``agent/<i>/setpoint``, with the count of rejected messages and
  ``used``: which step's value of each neighbour (and of its own generator) went in - one
  message per step.
* link impairments of the scenario (``dess.runtime.links``: drop, delay, jitter, partitions, also on
  the own link) are applied here, on the receiving side, by the same ``Receiver`` code as the
  in-process bus: every physically received message is offered once with its simulated send
  time and released at the first step at or after its arrival, so a lockstep run with
  impairments still reproduces ``dess simulate`` bit for bit.
* link changes while the run goes: the agent subscribes to ``ctl/links/<i>`` only, where the
  plant (the one identity the hub lets put there) confirms the changes of agent i's links
  (requests from ``dess links set`` go to the plant first, which fixes the step), and applies
  them at their ``at_s``, through the same ``Receiver``; with
  ideal links so far it switches to the impaired path at that moment (equivalent: the last
  values are held). A bad links message is rejected and counted, never a crash.
* at exit (``stats_out``) the per-link statistics go to a JSON file, which ``dess run``
  merges into the summary.
* a message that does not decode (:func:`dess.runtime.wire.decode`: not msgpack, wrong version
  / run / id, NaN, out of range) or whose step is implausible (:func:`dess.runtime.intake.check_step`:
  beyond the run's horizon, more than ``MAX_AHEAD`` steps past the newest own step, ``t`` not
  the step's time) is rejected and counted per reason and sender with a warning: a step far
  ahead is never taken as the latest (three consecutive own steps ahead are: own measurements
  were lost). A stale own step (<= the last one computed) is ignored and counted. Nothing a
  sender does can crash the agent.

One run, one scenario: before anything else the agent asks the plant for ``plant/config``
(:func:`agents.run_config.plant_config`) and runs the plant's scenario; a field given to the
agent explicitly (a flag, or a scenario file: all of them) that differs is refused with one
line, exit 2 (:func:`agents.run_config.reconcile`), so an agent left at its defaults can never run another law than the
plant's summary names.

Liveliness token ``alive/agent/<i>`` tells the plant the agent is there; it disappears when
the process dies. The agent exits when the plant's token goes away after the run, on
SIGINT/SIGTERM, or if no plant shows up within ``wait_plant_s``.
"""
from __future__ import annotations

import collections
import queue
import sys
import time
from dataclasses import dataclass, field

from msgpack import packb as _packb

from dess.config.errors import UsageError
from dess.runtime import intake, wire
from dess.runtime.process import RuntimeFailure, StopFlag, Warner, quiet_gc, run_process, stats_ms
from dess.runtime.transport import TransportOptions

_ALIVE, _WAKE, _CTL = 1, 2, 3
DEFAULT_NEIGHBOUR_WAIT_MS = 200.0
DEFAULT_WAIT_PLANT_S = 120.0
_HISTORY = 8                      # neighbour values kept per neighbour (by step)
_NB_SLICE_S = 0.02                # waiting on a neighbour's queue: the own one seen this often


def parse_agent_id(value, n: int | None = None) -> int:
    """The agent id as an int 1..n (the case's generators; None: the wire's sanity bound);
    UsageError otherwise."""
    top = n or wire.MAX_AGENTS
    try:
        i = int(str(value).strip())
        if str(value).strip() != str(i):
            raise ValueError
    except ValueError:
        raise UsageError(f"unknown agent id {value!r}: agents are 1..{top}") from None
    if not 1 <= i <= top:
        raise UsageError(f"unknown agent id {i}: agents are 1..{top} of the case")
    return i


@dataclass
class AgentOptions:
    """What an agent process needs besides its id and the scenario."""
    run: str
    transport: TransportOptions = field(default_factory=TransportOptions)
    realtime: bool = False
    neighbour_wait_ms: float = DEFAULT_NEIGHBOUR_WAIT_MS
    wait_plant_s: float = DEFAULT_WAIT_PLANT_S
    quiet: bool = False                 # no exit report on stderr
    stats_out: str | None = None        # the per-link statistics (JSON) at exit
    graph: str | None = None            # the run's resolved graph (TOML; dess run writes it)
    # what the user gave: the scenario fields set by a flag, and a scenario file (then every
    # field). The agent runs the plant's scenario (plant/config); a given one must match it.
    explicit: tuple = ()
    scenario_file: str | None = None

    def check(self) -> "AgentOptions":
        wire.run_id_arg(self.run)
        if not self.neighbour_wait_ms > 0 or not self.wait_plant_s > 0:
            raise UsageError("--neighbour-wait-ms and --wait-plant must be > 0")
        return self


class Agent:
    def __init__(self, i: int, sc, opts: AgentOptions, session, *, graph=None,
                 stop: StopFlag | None = None):
        from agents.core import AgentCore

        import zenoh
        self._zenoh = zenoh
        g = graph if graph is not None else agent_graph(sc, opts)
        if i not in g.ids:
            raise UsageError(f"agent {i} is not in topology {g.name!r} (agents "
                             f"{', '.join(map(str, g.ids))})")
        self.i, self.sc, self.run, self.session, self.opts = i, sc, opts.run, session, opts
        self.neighbours = list(g.neighbours(i))
        self.n = g.n                     # the run's agents 1..n: what the decoder accepts
        self._decode_meas = wire.decoder("meas", opts.run, self.n)     # the hot path, prepared:
        self._dec = {j: wire.decoder("meas", opts.run, self.n, j)      # per key, its id bound
                     for j in [i, *self.neighbours]}
        self._id_str = {j: str(j) for j in [i, *self.neighbours]}      # used's keys
        self.core = AgentCore(i, sc, self.neighbours)
        # link impairments (dess.runtime.links): applied on this receiving side, exactly as the
        # in-process bus does, so a lockstep run with impairments reproduces `dess simulate`
        from dess.runtime.links import Receiver
        from dess.runtime.links_config import links_for_scenario
        cfg = links_for_scenario(sc, g)
        self.graph, self.links_cfg = g, cfg
        self.rx = Receiver(cfg, i, [i] + self.neighbours) if cfg.impaired else None
        self.own_held = None             # impaired: the newest own meas delivered so far
        self.own_last = None             # ideal links: the last own meas computed with
        self.ctl_applied = 0             # link changes scheduled here (plant confirmations)
        self.ctl_ignored = 0             # links messages not from the plant (requests)
        self.unoffered = {j: collections.deque() for j in self.neighbours}
        self.realtime = bool(opts.realtime)
        self.neighbour_wait_s = opts.neighbour_wait_ms / 1e3
        self.wait_plant_s = opts.wait_plant_s
        self.stop = stop
        self.warn = Warner(f"agent {i}")
        self.q: queue.SimpleQueue = queue.SimpleQueue()      # own samples; (kind, x): the rest
        self.nq = {j: queue.SimpleQueue() for j in self.neighbours}   # each neighbour's samples
        self.hist = {j: collections.deque(maxlen=_HISTORY) for j in self.neighbours}
        self.newest = {j: -1 for j in self.neighbours}       # newest step heard per neighbour
        self.own: collections.deque = collections.deque()     # own meas waiting to be computed
        self.last_k = -1
        self.plant_seen = False
        self.plant_gone = False
        self.gone_why = "plant gone"        # the exit reason once it is (see _gone_why)
        self.rejections = intake.Rejections()
        self.n_steps, self.Ts_s = sc.n_steps, sc.Ts_s
        self._ahead = (-2, 0)            # (step, run length) of own meas rejected as ahead
        self.stale = 0
        self.skipped = 0
        self.steps = 0
        self.response: list[float] = []
        self.why = "error"
        self._declare()

    def _declare(self):
        z, s, run, q = self._zenoh, self.session, self.run, self.q
        # own + neighbours, nothing else, each on its exact key (so a queue's samples are that
        # generator's). The samples go straight into queues: the callback is the queue's own (C)
        # put, so no Python runs in Zenoh's thread per sample
        self.subs = [s.declare_subscriber(wire.meas_key(run, j), z.handlers.Callback(
            (q if j == self.i else self.nq[j]).put, indirect=False))
            for j in [self.i, *self.neighbours]]
        self.subs.append(s.liveliness().declare_subscriber(
            wire.alive_key(run, "plant"),
            z.handlers.Callback(lambda smp: q.put((_ALIVE, smp)), indirect=False), history=True))
        self.subs.append(s.declare_subscriber(
            wire.links_key(run, self.i),              # the plant's changes of its links
            z.handlers.Callback(lambda smp: q.put((_CTL, smp)), indirect=False)))
        from dess.runtime.transport import stream_qos
        self.pub_sp = s.declare_publisher(wire.setpoint_key(run, self.i), **stream_qos())

    def wake(self):
        for q in (self.q, *self.nq.values()):     # whichever the loop waits on
            q.put((_WAKE, None))

    def close(self):
        """Undeclare; write the link statistics (``stats_out``), also after an error."""
        for obj in [self.pub_sp, *self.subs]:
            try:
                obj.undeclare()
            except Exception:
                pass
        if self.opts.stats_out:
            try:
                from dess.config.files import atomic_write_json
                atomic_write_json(self.opts.stats_out, self.link_stats(self.why))
            except OSError as e:
                sys.stderr.write(f"dess agent {self.i}: warning: cannot write "
                                 f"{self.opts.stats_out}: {e}\n")

    def serve(self) -> int:
        """The main loop until the plant is gone (or a signal); the exit report; 0."""
        self.why = self.run_loop()
        if not self.opts.quiet:
            sys.stderr.write(self.report(self.why) + "\n")
        return 0

    # ------------------------------------------------------------------ messages
    @property
    def rejected(self) -> int:
        return self.rejections.total

    def _reject(self, e: "wire.WireError", key: str, what: str = "reject"):
        self.rejections.add(e.reason, intake.sender_of(key, self.n), str(e))
        self.warn(what, f"rejected message on {key}: {e}")

    def _take(self, item, now: float, j: int):
        """One queued item: a measurement sample of generator ``j`` (arrived by ``now``), or
        (kind, x). A measurement is decoded (its id must be ``j``, the key's) and its step
        checked (:func:`dess.runtime.intake.check_step`) here, inline: the hot path."""
        try:
            if type(item) is tuple:
                self._handle(item)
                return
            own = self.own
            newest = own[-1][0]["k"] if own else self.last_k
            try:
                m = self._dec[j](item.payload.to_bytes())
                intake.check_step(m, newest, self.n_steps, self.Ts_s)
            except wire.WireError as e:
                if not (e.reason == "ahead" and j == self.i and self._resync(m)):
                    self._reject(e, wire.meas_key(self.run, j))
                    return
            self._on_meas(j, m, now)
        except Exception as e:    # noqa: BLE001 - the last line: a sample never stops the agent
            self._reject(wire.WireError(f"{type(e).__name__} handling a sample: {e}",
                                        "internal"), "")

    def _handle(self, item):
        typ, smp = item
        if typ == _ALIVE:
            if smp.kind == self._zenoh.SampleKind.PUT:
                self.plant_seen, self.plant_gone = True, False
            elif self.plant_seen:
                self.plant_gone = True
                self.gone_why = self._gone_why()
            return
        if typ == _CTL:
            self._on_links(smp)

    def _gone_why(self) -> str:
        """The exit reason when the plant's token goes: the plant itself, or the link to the
        hub (this session has no router or peer left: the host is cut off or the hub
        stopped; in ``dess run`` the plant is the hub, so both read as no hub). After the
        last step the plant leaving is the normal end: "plant gone"."""
        if self.last_k >= self.n_steps - 1:
            return "plant gone"
        # measured across network namespaces (zenoh 1.10.2): at a cut, the token's DELETE
        # comes while the expired link is still listed; it is gone a moment later
        t_end = time.monotonic() + 1.0
        while True:
            try:
                info = self.session.info
                linked = list(info.routers_zid()) or list(info.peers_zid())
            except Exception:                               # noqa: BLE001 - closing
                return "plant gone"
            if not linked or time.monotonic() > t_end:
                break
            time.sleep(0.05)
        if linked:
            return "plant gone (its token withdrawn; the hub still reachable)"
        hub = self.opts.transport.hub or "the hub"
        return (f"no hub reachable: lost the link to {hub} (this host cut off, or the hub - "
                f"the plant, in dess run - stopped)")

    def _on_links(self, smp):
        from dess.runtime.links_config import changes_from_wire
        key = wire.links_key(self.run, self.i)
        try:
            msg = wire.decode("links", smp.payload, run=self.run)
            if msg.get("origin") != "plant":        # not a confirmation (insecure runs only)
                self.ctl_ignored += 1
                return
            changes = changes_from_wire(msg, self.graph)
        except wire.WireError as e:
            self._reject(e, key, "reject-links")
            return
        except (UsageError, TypeError, ValueError, KeyError, AttributeError) as e:
            self._reject(wire.WireError(str(e), "links"), key, "reject-links")
            return
        mine = [self.i] + self.neighbours
        for c in changes:
            if not any(c.targets(j, self.i) for j in mine):
                continue
            if self.rx is None:
                self._switch_to_links()
            self.rx.schedule(c)
            self.ctl_applied += 1

    def _switch_to_links(self):
        """Ideal links so far: from now on through a Receiver (no draws were made on ideal
        links, so its random streams start where the in-process bus's would be)."""
        from dess.runtime.links import Receiver
        self.rx = Receiver(self.links_cfg, self.i, [self.i] + self.neighbours)
        self.own_held = self.own_last
        for j in self.neighbours:                  # values not used yet
            self.unoffered[j] = collections.deque(
                sorted((m for m in self.hist[j] if m["k"] > self.last_k), key=lambda m: m["k"]))

    def _on_meas(self, j, m, t_arr):
        """Generator ``j``'s measurement ``m`` (decoded and checked) taken."""
        if j == self.i:
            if m["k"] <= self.last_k or (self.own and m["k"] <= self.own[-1][0]["k"]):
                self.stale += 1
                self.warn("stale", f"ignoring stale meas for step {m['k']} (at {self.last_k})")
                return
            self.own.append((m, t_arr))
        elif j in self.hist:
            self.hist[j].append(m)
            if m["k"] > self.newest[j]:
                self.newest[j] = m["k"]
            if self.rx is not None:
                self.unoffered[j].append(m)

    def _resync(self, m) -> bool:
        """Own meas far ahead: rejected, unless it is the third in a row of consecutive steps
        (own measurements were lost: the plant's stream moved on), which is taken."""
        k = m["k"]
        if k >= self.n_steps:
            return False
        prev, n = self._ahead
        self._ahead = (k, n + 1 if k == prev + 1 else 1)
        if self._ahead[1] < 3:
            return False
        self._ahead = (-2, 0)
        self.warn("resync", f"own measurements resumed at step {k} (newest was "
                            f"{self.own[-1][0]['k'] if self.own else self.last_k})")
        return True

    def _neighbour_value(self, j: int, k: int):
        """Newest value of neighbour j from a step <= k, or None."""
        h = self.hist[j]
        if h and h[-1]["k"] == self.newest[j] <= k:         # the usual case: the newest
            return h[-1]
        best = None
        for m in h:
            if m["k"] <= k and (best is None or m["k"] > best["k"]):
                best = m
        return best

    def _ready(self) -> bool:
        if not self.own:
            return False
        if self.realtime or len(self.own) > 1:
            return True
        own, t_arr = self.own[0]
        k = own["k"]
        newest = self.newest
        for j in self.neighbours:
            if newest[j] < k:
                return time.perf_counter() - t_arr >= self.neighbour_wait_s
        return True

    def _impaired_inputs(self, owns: list[dict]):
        """Through the links: every message physically received is offered once (same random
        draws as the in-process bus), then what has arrived by t_k is released."""
        rx, k, t = self.rx, owns[-1]["k"], owns[-1]["t"]
        for m in owns:
            rx.offer(self.i, m["t"], m)
        for j, pend in self.unoffered.items():
            while pend and pend[0]["k"] <= k:
                m = pend.popleft()
                rx.offer(j, m["t"], m)
        got = rx.release(t)
        own = got.pop(self.i, None)
        if own is not None and (self.own_held is None or own["k"] >= self.own_held["k"]):
            self.own_held = own
        return self.own_held, {j: got.get(j) for j in self.neighbours}

    def _compute(self):
        owns = []
        if self.realtime and len(self.own) > 1:           # act on the newest only
            self.skipped += len(self.own) - 1
            while len(self.own) > 1:
                owns.append(self.own.popleft()[0])
        own, t_arr = self.own.popleft()
        owns.append(own)
        k = own["k"]
        t = own["t"]
        own_k = k
        if self.rx is None:
            neigh = {j: self._neighbour_value(j, k) for j in self.neighbours}
            P_s, saturated, used = self.core.step(own, neigh, k)
            self.own_last = own
        else:
            own_in, neigh = self._impaired_inputs(owns)
            if own_in is None:                   # never heard its own generator: no action
                own_k = None
                P_s, saturated, used = 0.0, False, {j: None for j in self.core.neighbours}
            else:
                own_k = own_in["k"]
                P_s, saturated, used = self.core.step(own_in, neigh, k)
        if not self.core.out:               # a generator out of service: its agent stops publishing
            self.pub_sp.put(self._setpoint_bytes(k, t, P_s, saturated, used, own_k))
        self.response.append(time.perf_counter() - t_arr)
        self.last_k = k
        self.steps += 1
        if self.steps == 1:
            quiet_gc()                     # objects of the first step's imports / caches

    def _setpoint_bytes(self, k, t, P_s, saturated, used: dict, own_k) -> bytes:
        """``wire.encode("setpoint", ...)`` of this step's setpoint, ``used`` with the own
        generator's step last. With the plain types the built-in laws give (float P_s, bool
        saturated; steps are ints from the wire) the map is packed as it is - the bytes
        ``wire.encode`` writes (tested), at half its cost; anything else goes through it."""
        if type(P_s) is float and type(saturated) is bool and type(k) is int \
                and type(t) is float:
            ids = self._id_str
            u = {ids[j]: s for j, s in used.items()}
            u[ids[self.i]] = own_k
            return _packb({"run": self.run, "k": k, "t": t, "i": self.i, "P_s": P_s,
                           "saturated": saturated, "rejected": self.rejections.total,
                           "faults": self.core.faults, "used": u, "v": wire.VERSION},
                          use_bin_type=True)
        return wire.encode("setpoint", {"run": self.run, "k": k, "t": t, "i": self.i,
                                        "P_s": P_s, "saturated": saturated,
                                        "rejected": self.rejected, "faults": self.core.faults,
                                        "used": {**used, self.i: own_k}})

    def _get(self, q, timeout):
        try:
            return q.get(timeout=max(0.0, timeout))
        except queue.Empty:
            return None

    def _waited_for(self) -> int:
        """The neighbour own meas(k) waits for: the highest id of those missing."""
        k, newest = self.own[0][0]["k"], self.newest
        return max((j for j in self.neighbours if newest[j] < k), default=self.i)

    def _take_all(self, now: float):
        """Everything that has arrived: the own queue first (own steps, control items), then
        each neighbour's."""
        q, i = self.q, self.i
        while not q.empty():
            try:
                self._take(q.get_nowait(), now, i)
            except queue.Empty:
                break
        for j, q in self.nq.items():
            while not q.empty():
                try:
                    self._take(q.get_nowait(), now, j)
                except queue.Empty:
                    break

    # ------------------------------------------------------------------ loop
    def run_loop(self) -> str:
        self.cpu0 = time.process_time()
        t_start = time.monotonic()
        t_done = None
        n_steps = self.sc.n_steps
        while True:
            if self.stop:
                return "signal"
            if self.plant_gone:
                return self.gone_why
            now = time.monotonic()
            if not self.plant_seen and now - t_start > self.wait_plant_s:
                raise RuntimeFailure(f"agent {self.i}: no plant for run {self.run} after "
                                     f"{self.wait_plant_s:g} s")
            if t_done is None and self.last_k >= n_steps - 1:
                t_done = now
            if t_done is not None and now - t_done > 3.0:
                return "done"
            while self._ready():
                self._compute()
            if self.own:                        # own meas(k) waits for a neighbour's
                j = self._waited_for()
                timeout = self.neighbour_wait_s - (time.perf_counter() - self.own[0][1])
                if j != self.i:                 # and looks at its own queue now and then
                    timeout = min(timeout, _NB_SLICE_S)
            else:
                j, timeout = self.i, 0.5
            item = self._get(self.q if j == self.i else self.nq[j], timeout)
            now = time.perf_counter()
            if item is not None:                # it and everything already delivered
                self._take(item, now, j)
            self._take_all(now)

    def link_stats(self, why: str) -> dict:
        """What the agent's links did (for ``dess run``'s summary)."""
        return {"i": self.i, "why": why, "steps": self.steps,
                "mode": "realtime" if self.realtime else "lockstep",
                "links": self.rx.stats() if self.rx is not None else None,
                "changes_applied": self.rx.applied if self.rx is not None else [],
                "ctl_scheduled": self.ctl_applied, "ctl_ignored": self.ctl_ignored,
                "rejected": self.rejected, "rejections": self.rejections.as_dict(),
                "stale": self.stale,
                "controller_faults": self.core.faults, "controller_first_fault": self.core.first_fault}

    def report(self, why: str) -> str:
        r = stats_ms(self.response)
        links = f", links {self.rx.stats()}" if self.rx is not None else ""
        return (f"dess agent {self.i}: exit ({why}): {self.steps} "
                f"{'real-time' if self.realtime else 'lockstep'} steps, rejected "
                f"{self.rejected}, stale {self.stale}, skipped {self.skipped}, response p50 "
                f"{r['p50']} ms p99 {r['p99']} ms, cpu "
                f"{time.process_time() - getattr(self, 'cpu0', 0.0):.3f} s{links}"
                + (f", controller faults {self.core.faults} (first: {self.core.first_fault}; the last "
                   f"output held)" if self.core.faults else ""))


def agent_graph(sc, opts: AgentOptions):
    """The run's graph: ``opts.graph`` (a file: no numpy), else the scenario's for its case."""
    if opts.graph:
        from topology.graph import load_graph
        return load_graph(opts.graph)
    from topology.for_case import graph_for
    return graph_for(sc)


def main(i, sc, opts: AgentOptions) -> int:
    """Run agent ``i`` until the plant is gone; returns 0. UsageError on bad input."""
    i = parse_agent_id(i)
    opts.check()
    g = agent_graph(sc, opts)
    if i not in g.ids:
        raise UsageError(f"agent {i} is not in the case: graph {g.name!r} has agents "
                         f"1..{g.n}")

    from dataclasses import replace
    from agents.run_config import config_graph, plant_config, reconcile, run_mode

    def build(session, stop):
        # one run, one scenario: the plant's; what was given here must agree with it
        config = plant_config(session, opts.run, opts.wait_plant_s, stop)
        run_sc = reconcile(sc, opts, config)
        run_opts = replace(opts, realtime=run_mode(opts, config))    # and the plant's pacing
        graph = g if opts.graph or run_sc == sc else config_graph(config) or \
            agent_graph(run_sc, opts)
        if i not in graph.ids:
            raise UsageError(f"agent {i} is not in the plant's case: graph {graph.name!r} "
                             f"has agents 1..{graph.n}")
        return Agent(i, run_sc, run_opts, session, graph=graph, stop=stop)
    return run_process(opts.transport, build, alive=wire.alive_key(opts.run, f"agent/{i}"))
