"""``dess agent-check``: a plant for one external agent (any language), and what it does wrong.

The checker opens a Zenoh hub (a router-mode session listening on ``listen``), plays the plant
of docs/protocol.md for agent ``i`` - the liveliness token ``alive/plant``, the config
message (put and queryable), meas(k) of all generators, status(k) - and runs the other agents
in process with the scenario's controller (the same ``AgentCore`` as ``dess simulate``). It
listens to everything any remote session publishes, on any key, and to every liveliness token,
and checks the agent against the protocol in lockstep (ideal links):

======================  ==================================================================
fault                   what it means
======================  ==================================================================
``no-token``            no ``dess/<run>/alive/agent/<i>`` within ``wait_s``: a plant waits
``wrong-token``         a liveliness token on another key (run id, agent id, spelling)
``token-dropped``       the token went away before the run was over
``wrong-key``           a message on a key that is not ``dess/<run>/agent/<i>/setpoint``
``malformed``           a setpoint the wire decoder rejects (type, range, NaN, version, ...)
``wrong-run``           a setpoint whose ``run`` field is another run's
``wrong-id``            a setpoint whose ``i`` is not the key's agent id
``wrong-step``          a setpoint tagged with a step the plant is not at (a future step, or
                        a second one for the same step)
``wrong-t``             ``t`` is not meas(k)'s ``t``
``missing-used``        a setpoint without the ``used`` map
``bad-used``            ``used`` lacks the agent's own id or a neighbour, names an id that is
                        not a neighbour, or a step after k
``not-saturated``       ``P_s`` outside the storage's present limits ``[P_low, P_high]`` that
                        the measurement carried (the plant clips it)
``missing``             no setpoint(k) by the deadline (the plant holds the last value)
``late``                setpoint(k) arrived after step k's deadline
======================  ==================================================================

Notes (not faults): whether ``P_s`` equals the scenario's built-in controller's on the same
inputs (it need not: the agent may run its own law), the agent's own ``rejected`` count, and
whether it left (its token gone) after the plant's token went away.
"""
from __future__ import annotations

import queue
import time
from dataclasses import dataclass, field

from dess.config.errors import UsageError
from dess.runtime import wire

FAULTS = ("no-token", "wrong-token", "token-dropped", "wrong-key", "malformed", "wrong-run",
          "wrong-id", "wrong-step", "wrong-t", "missing-used", "bad-used", "not-saturated",
          "missing", "late")
DEFAULT_LISTEN = "tcp/127.0.0.1:7447"


@dataclass
class CheckOptions:
    scenario: object                       # dess.config.scenario.Scenario
    agent: int
    run: str = "check"
    listen: tuple = (DEFAULT_LISTEN,)
    steps: int | None = 60                 # None: the whole scenario
    deadline_ms: float = 1000.0
    wait_s: float = 60.0
    linger_s: float = 3.0                  # how long to watch the agent leave after the run
    progress: object = None                # callable(str) for progress lines, or None


@dataclass
class _Fault:
    count: int = 0
    first_k: int | None = None
    detail: str = ""


@dataclass
class Findings:
    faults: dict = field(default_factory=dict)       # name -> _Fault

    def add(self, name: str, k, detail: str) -> None:
        f = self.faults.setdefault(name, _Fault())
        f.count += 1
        if f.first_k is None:
            f.first_k, f.detail = k, detail


def _prepare(o: CheckOptions):
    from topology.for_case import graph_for
    sc = o.scenario
    g = graph_for(sc)
    if o.agent not in g.ids:
        raise UsageError(f"agent {o.agent} is not in the case: graph {g.name!r} has agents 1..{g.n}")
    if getattr(sc, "links_file", None):
        raise UsageError("dess agent-check runs with ideal links: drop --links")
    wire.run_id_arg(o.run)
    if o.steps is not None and o.steps < 1:
        raise UsageError(f"--steps must be >= 1, got {o.steps}")
    if not (o.deadline_ms > 0 and o.wait_s > 0):
        raise UsageError("--deadline-ms and --wait must be > 0")
    return sc, g


class _Checker:
    def __init__(self, o: CheckOptions, sc, g, session):
        import zenoh
        from dess.studies.simulate import make_agents
        from plant_server.plant import make_plant
        from plant_server.server_info import graph_message
        self.z, self.o, self.sc, self.s = zenoh, o, sc, session
        self.i, self.run = o.agent, o.run
        self.plant = make_plant(sc)
        self.cores = make_agents(sc, g, self.plant.n_gen)
        self.required = {self.i, *self.cores[self.i].neighbours}
        self.allowed = {self.i, *g.neighbours(self.i)}
        self.f = Findings()
        self.q: queue.SimpleQueue = queue.SimpleQueue()
        self.k = -1
        self.t_k = 0.0
        self.limit = 0.0
        self.limit_lo = 0.0
        self.got = None                      # the agent's setpoint of the current step
        self.present = False
        self.finished = False                # the plant's token has gone
        self.token_seen_s = None
        self.left_s = None
        self.t0 = time.monotonic()
        self.response: list[float] = []
        self.t_pub = time.perf_counter()
        self.same = self.compared = 0
        self.max_diff = 0.0
        self.rejected = 0
        self.queries = 0
        run = self.run
        self.my_key = wire.setpoint_key(run, self.i)
        self.token_key = wire.alive_key(run, f"agent/{self.i}")
        self.plant_token_key = wire.alive_key(run, "plant")
        remote = zenoh.Locality.REMOTE
        self.sub = session.declare_subscriber("**", lambda smp: self.q.put(("data", smp)),
                                              allowed_origin=remote)
        self.sub_alive = session.liveliness().declare_subscriber(
            "**", lambda smp: self.q.put(("alive", smp)), history=True)
        self.pub_meas = {j: session.declare_publisher(wire.meas_key(run, j))
                         for j in range(1, self.plant.n_gen + 1)}
        self.pub_status = session.declare_publisher(wire.status_key(run))
        from dess.runtime.versions import versions_metadata
        self.config = wire.encode("config", {
            "run": run, "k": 0, "t": 0.0, "scenario": sc.to_dict(),
            "options": {"run": run, "mode": "lockstep", "deadline_ms": o.deadline_ms,
                        "hub": list(o.listen)[0], "agents": list(g.ids),
                        "checker": "dess agent-check"},
            "versions": versions_metadata(), "graph": graph_message(g)})
        self.qbl = session.declare_queryable(wire.config_key(run), self._on_query)
        self.pub_config = session.declare_publisher(wire.config_key(run))

    # ------------------------------------------------------------------ incoming
    def _on_query(self, query):
        try:
            query.reply(wire.config_key(self.run), self.config)
            self.queries += 1
        except Exception:
            pass

    def _now(self) -> float:
        return time.monotonic() - self.t0

    def _handle(self, item) -> None:
        what, smp = item
        key = str(smp.key_expr)
        if what == "alive":
            if key in (self.plant_token_key,):
                return
            put = smp.kind == self.z.SampleKind.PUT
            if key == self.token_key:
                if put:
                    self.present = True
                    self.token_seen_s = self.token_seen_s or self._now()
                else:
                    self.present = False
                    if self.k >= 0 and not self.finished:
                        self.f.add("token-dropped", self.k, f"{key} went away at step {self.k}")
                    self.left_s = self._now()
            elif put:
                self.f.add("wrong-token", max(self.k, 0),
                           f"liveliness token {key}, expected {self.token_key}")
            return
        if smp.kind != self.z.SampleKind.PUT:
            return
        if key != self.my_key:
            self.f.add("wrong-key", max(self.k, 0), _why_key(key, self.run, self.i))
            return
        self._on_setpoint(smp)

    def _on_setpoint(self, smp) -> None:
        k_now = max(self.k, 0)
        try:
            msg = wire.decode("setpoint", smp.payload.to_bytes(), n=self.plant.n_gen)
        except wire.WireError as e:
            self.f.add("malformed", k_now, str(e))
            return
        if msg["run"] != self.run:
            self.f.add("wrong-run", k_now, f"run {msg['run']!r} in the message, expected "
                                           f"{self.run!r}")
            return
        if msg["i"] != self.i:
            self.f.add("wrong-id", k_now, f"i = {msg['i']} on agent {self.i}'s key")
            return
        k = msg["k"]
        if k < self.k:
            self.f.add("late", k, f"setpoint({k}) arrived at step {self.k}, after its "
                                  f"deadline ({self.o.deadline_ms:g} ms)")
            return
        if k > self.k or self.got is not None:
            what = "a future step" if k > self.k else "a second setpoint for this step"
            self.f.add("wrong-step", k_now, f"setpoint tagged k = {k} while the plant is at "
                                            f"step {self.k} ({what})")
            return
        if abs(msg["t"] - self.t_k) > 1e-9:
            self.f.add("wrong-t", k, f"t = {msg['t']!r}, meas({k}) had t = {self.t_k!r}")
        self._check_used(msg, k)
        tol = 1e-12 * max(self.limit, -self.limit_lo)
        if not self.limit_lo - tol <= msg["P_s"] <= self.limit + tol:
            self.f.add("not-saturated", k, f"P_s = {msg['P_s']:.6g} outside the plant's limits "
                                           f"[{self.limit_lo:.6g}, {self.limit:.6g}] pu (meas P_low, P_high)")
        self.rejected = msg.get("rejected", self.rejected)
        self.got = msg
        self.response.append(time.perf_counter() - self.t_pub)

    def _check_used(self, msg, k) -> None:
        used = msg.get("used")
        if used is None:
            self.f.add("missing-used", k, "setpoint without the 'used' map")
            return
        ids = {int(j) for j in used}
        lacks = sorted(self.required - ids)
        extra = sorted(ids - self.allowed)
        future = sorted(int(j) for j, s in used.items() if s is not None and s > k)
        if lacks or extra or future:
            parts = ([f"lacks {', '.join(map(str, lacks))}"] if lacks else []) + \
                ([f"names {', '.join(map(str, extra))} (not neighbours)"] if extra else []) + \
                ([f"steps after k for {', '.join(map(str, future))}"] if future else [])
            self.f.add("bad-used", k, f"used = {used}: " + "; ".join(parts))

    def _pump(self, until: float, stop_when=None) -> None:
        """Handle incoming samples until ``until`` (perf_counter) or ``stop_when()``."""
        while not (stop_when and stop_when()):
            try:
                item = self.q.get(timeout=max(0.0, until - time.perf_counter()))
            except queue.Empty:
                return
            self._handle(item)

    # ------------------------------------------------------------------ the run
    def wait_for_agent(self) -> bool:
        self._pump(time.perf_counter() + self.o.wait_s, lambda: self.present)
        while not self.q.empty():
            self._handle(self.q.get())
        return self.present

    def run_steps(self, n: int) -> None:
        import numpy as np
        plant, cores, i = self.plant, self.cores, self.i
        self.pub_config.put(self.config)
        P_i = 0.0
        deadline = self.o.deadline_ms / 1e3
        for _ in range(n):
            k = self.k = plant.k
            meas = plant.measure()
            by = {m["i"]: m for m in meas}
            own = by[i]
            # the plant's present limits (meas P_low, P_high); an older plant: limit_frac |P_m|
            lim = own.get("P_high", self.sc.limit_frac * abs(own["P_m"]))
            self.t_k, self.limit, self.limit_lo = own["t"], lim, own.get("P_low", -lim)
            self.got = None
            self.t_pub = time.perf_counter()
            for m in meas:
                self.pub_meas[m["i"]].put(wire.encode("meas", {**m, "run": self.run}))
            P = {j: c.step(by[j], {n_: by[n_] for n_ in c.neighbours}, k)[0]
                 for j, c in cores.items()}
            self._pump(self.t_pub + deadline, lambda: self.got is not None)
            if self.got is None:
                self.f.add("missing", k, f"no setpoint({k}) within {self.o.deadline_ms:g} ms")
            else:
                d = abs(self.got["P_s"] - P[i])
                self.compared += 1
                self.same += d == 0.0
                self.max_diff = max(self.max_diff, d)
                P_i = self.got["P_s"]
            P[i] = P_i
            plant.advance(np.array([P[j] for j in sorted(P)]))
            last = plant.done or _ == n - 1
            self.pub_status.put(wire.encode("status", {
                "run": self.run, "k": k, "t": k * self.sc.Ts_s, "misses": 0, "clips": 0,
                "done": last, "events": [], "mode": "lockstep"}))

    def finish(self, token) -> None:
        """The plant's token goes; watch the agent leave (and late messages) for linger_s."""
        self.k = self.plant.k
        self.finished = True
        token.undeclare()
        t_gone = self._now()
        self._pump(time.perf_counter() + self.o.linger_s, lambda: not self.present)
        self.gone_after_s = None if self.present else max(0.0, (self.left_s or t_gone) - t_gone)

    def close(self) -> None:
        for obj in (self.sub, self.sub_alive, self.qbl, self.pub_status, self.pub_config,
                    *self.pub_meas.values()):
            try:
                obj.undeclare()
            except Exception:
                pass


def _why_key(key: str, run: str, i: int) -> str:
    try:
        r, kind, j = wire.parse_key(key)
    except wire.WireError:
        return f"message on {key}: not a dess key (expected {wire.setpoint_key(run, i)})"
    if r != run:
        return f"message on {key}: run id {r!r} in the key, expected {run!r}"
    if kind == "used":
        return (f"message on {key}: the separate 'used' message of older logs; put the used "
                f"map into the setpoint")
    if kind == "setpoint":
        return f"message on {key}: agent {j}'s setpoint key (this is agent {i})"
    return f"message on {key}: a key the plant publishes (an agent publishes only its setpoint)"


def check_agent(o: CheckOptions) -> dict:
    """Run the check (see the module docstring); the report (a JSON-able dict)."""
    from dess.runtime.transport import TransportOptions, close_session
    sc, g = _prepare(o)
    n = min(o.steps or sc.n_steps, sc.n_steps)
    say = o.progress or (lambda line: None)
    session = TransportOptions(listen=tuple(o.listen), mode="router").open()
    chk = None
    try:
        chk = _Checker(o, sc, g, session)
        token = session.liveliness().declare_token(chk.plant_token_key)
        say(f"listening on {', '.join(o.listen)}, run {o.run}: waiting up to {o.wait_s:g} s "
            f"for agent {o.agent} (its token {chk.token_key})")
        steps = 0
        if chk.wait_for_agent():
            say(f"agent {o.agent} is present after {chk.token_seen_s:.2f} s; {n} lockstep "
                f"steps of {sc.Ts_s:g} s, deadline {o.deadline_ms:g} ms")
            chk.run_steps(n)
            steps = n
            chk.finish(token)
        else:
            chk.f.add("no-token", 0, f"no liveliness token {chk.token_key} within "
                                     f"{o.wait_s:g} s (a plant waits for it before step 0)")
            token.undeclare()
        return _report(o, sc, chk, steps)
    finally:
        if chk is not None:
            chk.close()
        close_session(session)


def _report(o, sc, chk: _Checker, steps: int) -> dict:
    from dess.runtime.process import stats_ms
    faults = [{"fault": name, "count": f.count, "first_k": f.first_k, "detail": f.detail}
              for name in FAULTS if (f := chk.f.faults.get(name)) is not None]
    notes = []
    if chk.compared:
        notes.append(f"P_s equals the built-in {sc.controller!r} controller's on the same inputs "
                     f"at {chk.same}/{chk.compared} steps (largest difference "
                     f"{chk.max_diff:.3g} pu)")
    if chk.rejected:
        notes.append(f"the agent reports {chk.rejected} rejected messages (all sent were valid)")
    if steps:
        gone = getattr(chk, "gone_after_s", None)
        notes.append("the agent left after the plant's token went away" if gone is not None
                     else f"the agent's token was still there {o.linger_s:g} s after the "
                          f"plant's went away")
    return {"agent": o.agent, "run": o.run, "hub": list(o.listen), "steps": steps,
            "on_time": len(chk.response), "response_ms": stats_ms(chk.response),
            "config_queries": chk.queries, "conforms": not faults, "faults": faults,
            "notes": notes}


def format_report(r: dict) -> str:
    """The report as text: a header, one line per fault, the notes, the verdict."""
    rt = r["response_ms"]
    lines = [f"dess agent-check: agent {r['agent']}, run {r['run']}, hub {', '.join(r['hub'])}",
             f"  steps {r['steps']}, setpoints on time {r['on_time']}/{r['steps']}"
             + (f", response p50 {rt['p50']} ms, max {rt['max']} ms" if rt["n"] else "")]
    if r["faults"]:
        lines.append(f"  faults ({len(r['faults'])}):")
        for f in r["faults"]:
            at = f" first at step {f['first_k']}" if f["first_k"] is not None else ""
            lines.append(f"    {f['fault']:<14} x{f['count']}{at}: {f['detail']}")
    for note in r["notes"]:
        lines.append(f"  note: {note}")
    lines.append(f"agent {r['agent']} conforms to the dess protocol (wire v{wire.VERSION})"
                 if r["conforms"] else
                 f"agent {r['agent']} does NOT conform: {', '.join(f['fault'] for f in r['faults'])}")
    return "\n".join(lines)
