"""Attacks on the control's communication (scenario events ``link_attack``, ``sensor_attack``,
``agent_attack``, declared in :mod:`dess.config.events`): what each does to a message or a
setpoint, written once and used by the in-process bus, the agent processes and ``dess replay
--verify`` alike.

Where they act:

* ``link_attack`` (link j -> i) and ``sensor_attack`` (agent i's own link i -> i) act on the
  receiving side of the links, in :class:`dess.runtime.links.Receiver`, as the impairments do: a
  message is tampered with iff it was *sent* inside the window [t_s, until_s). Value modes change
  its ``d_omega`` as a function of its own step m (and, for freeze and replay, of the sender's
  earlier values), so the recorded plant measurement of step m plus this function gives exactly
  what the agent was given: verify re-applies it. ``delay`` adds to its arrival time, ``jam``
  loses it (the ``used`` map records which step went in).
* ``agent_attack`` acts on agent i's output (:class:`agents.core.AgentCore`): the setpoint of a
  step k inside the window is replaced; the law's own state is untouched (the agent computes as
  before, then sends something else, within its limit: the plant clips anyway).

Value modes, x the sent speed deviation of step m (t_m = m Ts), v the event's ``value``:

    bias    x + v                   (rad/s)
    scale   v x
    ramp    x + v (t_m - t_s)       (v rad/s per s)
    noise   x + v n,  n ~ N(0, 1) from SeedSequence([seed, event number, j, i, m])
    freeze  x_{m0 - 1}              (m0 the first step of the window: the last value before it)
    replay  x_{m0 - W + ((m - m0) mod W)},  W = round(v / Ts) steps (the window before t_s, looped)

Agent modes, u the law's saturated setpoint, L = limit_frac |P_m|:
``constant`` clip(v), ``max`` L, ``min`` -L, ``negate`` -u, ``scale`` clip(v u).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

_T_EPS = 1e-9
LOST = None                                   # what tamper returns for a jammed message


@dataclass(frozen=True)
class Attack:
    n: int                    # its number on the timeline (1-based: the noise stream)
    kind: str                 # link_attack | sensor_attack | agent_attack
    src: int | None           # sender j (None: any)
    dst: int | None           # receiver i (None: any)
    mode: str
    value: float
    t0: float
    t1: float
    seed: int = 0

    def active(self, t: float) -> bool:
        return self.t0 - _T_EPS <= t < self.t1 - _T_EPS

    def targets(self, j: int, i: int) -> bool:
        """Does it act on link j -> i? (Never on a setpoint link, i = 0: links.PLANT.)"""
        if self.kind == "sensor_attack":
            return j == i == self.dst
        return j != i and i != 0 and (self.src is None or self.src == j) and (self.dst is None or self.dst == i)


def from_scenario(sc) -> list[Attack]:
    """Every attack of the scenario's timeline, in time order (UsageError: a bad entry)."""
    from dess.config.events import attack_link, timeline
    out = []
    for n, e in enumerate(timeline(sc), start=1):
        if e.grid:
            continue
        if e.kind == "link_attack":
            j, i = attack_link(e.link)
        else:
            j = i = e.agent
        out.append(Attack(n, e.kind, j, i, e.mode, float(e.value), float(e.t), float(e.until_s),
                          int(e.values.get("seed", 0))))
    return out


def check_graph(attacks, graph) -> None:
    """UsageError unless every link attack names links of ``graph``."""
    from dess.config.errors import UsageError
    for a in attacks:
        if a.kind != "link_attack":
            continue
        for x in (a.src, a.dst):
            if x is not None and x not in graph.ids:
                raise UsageError(f"link_attack: no agent {x} in graph {graph.name!r} (agents 1..{graph.n})")
        hit = [(j, i) for i in graph.ids for j in graph.neighbours(i) if a.targets(j, i)]
        if not hit:
            name = f"{'*' if a.src is None else a.src}-{'*' if a.dst is None else a.dst}"
            raise UsageError(f"link_attack: link {name} is not in the graph {graph.name!r}")


def on_links(attacks) -> list[Attack]:
    return [a for a in attacks if a.kind != "agent_attack"]


def of_agent(attacks, i: int) -> list[Attack]:
    return [a for a in attacks if a.kind == "agent_attack" and a.dst == i]


def _first_step(t0: float, Ts: float) -> int:
    return math.ceil(t0 / Ts - 1e-9)


def tamper(a: Attack, j: int, i: int, m: int, t_m: float, x: float, past, Ts: float):
    """(d_omega delivered, extra delay s) of j's message of step m (sent at t_m, value x) on
    link j -> i under attack ``a`` (active at t_m); d_omega ``LOST`` for a jammed message.
    ``past(step)``: the sender's d_omega at an earlier step, or None (not heard)."""
    mode, v = a.mode, a.value
    if mode == "bias":
        return x + v, 0.0
    if mode == "scale":
        return v * x, 0.0
    if mode == "ramp":
        return x + v * (t_m - a.t0), 0.0
    if mode == "noise":
        import numpy as np
        rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence([a.seed, a.n, j, i, m])))
        return x + v * float(rng.standard_normal()), 0.0
    if mode == "freeze":
        for s in range(_first_step(a.t0, Ts) - 1, -1, -1):
            y = past(s)
            if y is not None:
                return y, 0.0
        return x, 0.0
    if mode == "replay":
        m0 = _first_step(a.t0, Ts)
        W = max(1, round(v / Ts))
        y = past(m0 - W + (m - m0) % W)
        return (x if y is None else y), 0.0
    if mode == "delay":
        return x, v
    if mode == "jam":
        return LOST, 0.0
    raise ValueError(f"unknown attack mode {mode!r}")


def tampered(attacks, j: int, i: int, msg: dict, past, Ts: float):
    """(message as delivered or None if jammed, extra delay s): every attack on link j -> i
    active at the message's send time, in timeline order."""
    x, extra = msg["d_omega"], 0.0
    for a in attacks:
        if a.active(msg["t"]) and a.targets(j, i):
            x, d = tamper(a, j, i, int(msg["k"]), msg["t"], x, past, Ts)
            if x is LOST:
                return None, 0.0
            extra += d
    if x != msg["d_omega"] or math.copysign(1, x) != math.copysign(1, msg["d_omega"]):
        msg = {**msg, "d_omega": x}
    return msg, extra


def setpoint(attacks, P_s: float, saturated: bool, limit: float, t: float):
    """(P_s, saturated) agent i sends at time t: its law's, or an active agent attack's."""
    for a in attacks:
        if not a.active(t):
            continue
        mode, v = a.mode, a.value
        if mode == "max":
            P_s, saturated = limit, True
            continue
        if mode == "min":
            P_s, saturated = -limit, True
            continue
        u = -P_s if mode == "negate" else (v if mode == "constant" else v * P_s)
        P_s = limit if u > limit else (-limit if u < -limit else u)
        saturated = saturated if mode == "negate" else P_s != u
    return P_s, saturated
