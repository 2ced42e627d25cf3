"""Communication-link impairments: drop (Bernoulli, Gilbert-Elliott), delay + jitter, partitions.

A link is one direction of a graph edge, ``j -> i`` (agent i receiving generator j's speed); the
own measurement ``i -> i`` and the setpoint link ``i -> plant`` can be impaired too when the
configuration names them. Impairments are applied on the *receiving* side by the same code in
the in-process bus and in the Zenoh agent/plant processes, so a lockstep run reproduces the
in-process run bit for bit.

Seeded: each link draws from its own generator, ``SeedSequence([seed, j, i])``, and every message
consumes the same number of draws whatever happens to it, so the same seed gives the same drops
and delays. Delays are in simulated time in lockstep mode (a message is delivered at the first
control step at or after its arrival) and in wall time in real-time mode.

Configuration: a TOML file (``--links FILE``) and the scenario's options, parsed by
:mod:`dess.runtime.links_config`.

Changes while a run goes are data with a time (:class:`LinkChange`), applied by
:meth:`Receiver.advance` at the first step with t >= at_s, before that step's messages are
offered: the link's spec is replaced, its random stream continues. ``[[change]]`` entries are
scheduled identically by the in-process bus and by the agent and plant processes. At run time
(``dess links set``) they travel as a ``links`` message on ``dess/<run>/ctl/links``; the plant
is the sequencer: it validates the request, fixes ``at_s`` (at least its next step), and
re-publishes it with ``origin = "plant"`` just before that step's measurements, so every agent
has it before it computes the step where it applies (same step everywhere, in lockstep bit for
bit reproducible by the same change written as a ``[[change]]``).
"""
from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field, replace



JITTER_DISTS = ("uniform", "normal", "exponential")
PLANT = 0                      # receiver id of the setpoint link i -> plant
ALL = "all"                    # a change on every neighbour link j -> i (not own, not setpoint)
_SPEC_KEYS = {"drop", "delay_ms", "jitter_ms", "jitter_dist", "ge", "down"}
_T_EPS = 1e-9                  # s: "t >= at_s" on step times k * Ts


@dataclass(frozen=True)
class LinkSpec:
    drop: float = 0.0
    delay_ms: float = 0.0
    jitter_ms: float = 0.0
    jitter_dist: str = "uniform"
    ge: tuple | None = None              # (p good->bad, r bad->good, loss probability in bad)
    down: tuple = ()                     # ((t_down_s, t_up_s), ...)

    @property
    def impaired(self) -> bool:
        return bool(self.drop or self.delay_ms or self.jitter_ms or self.ge or self.down)


@dataclass
class LinkStats:
    sent: int = 0
    dropped: int = 0
    delayed: int = 0
    down: int = 0
    stale: int = 0

    def as_dict(self):
        return {"sent": self.sent, "dropped": self.dropped, "delayed": self.delayed,
                "down": self.down, "stale": self.stale}


class Link:
    """One direction j -> i; decides, per message, whether and when it arrives."""

    def __init__(self, j: int, i: int, spec: LinkSpec, seed: int):
        import numpy as np        # here: an agent on ideal links never needs numpy
        self.j, self.i, self.spec = j, i, spec
        self.rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence([int(seed), j, i])))
        self.bad = False
        self.stats = LinkStats()

    def transmit(self, t_send: float) -> float | None:
        """Arrival time (s) of a message sent at t_send, or None when it is lost."""
        s = self.spec
        u_loss, u_ge, u_jit = self.rng.random(3)           # same draws for every message
        self.stats.sent += 1
        if s.ge is not None:
            p, r, h = s.ge
            self.bad = (u_ge >= r) if self.bad else (u_ge < p)
            lost = self.bad and u_loss < h
        else:
            lost = u_loss < s.drop
        if any(a <= t_send < b for a, b in s.down):
            self.stats.down += 1
            return None
        if lost:
            self.stats.dropped += 1
            return None
        d = s.delay_ms
        if s.jitter_ms:
            J = s.jitter_ms
            if s.jitter_dist == "uniform":
                d += J * u_jit
            elif s.jitter_dist == "normal":
                d += abs(J * math.sqrt(2) * _erfinv(2 * u_jit - 1))
            else:
                d += -J * math.log(1 - u_jit)
        if d > 0:
            self.stats.delayed += 1
        return t_send + d * 1e-3


def _erfinv(y: float) -> float:
    from scipy.special import erfinv
    return float(erfinv(y))


@dataclass(frozen=True)
class LinkChange:
    """A change of link settings from simulated time ``at_s`` on (None: from the next step the
    receiver processes). ``settings`` as in a ``[[link]]`` entry; settings not given keep their
    current value (``reset``: start from an ideal link)."""
    link: str                          # canonical name: "5->4", "5<->4", "5->plant", "all"
    pairs: tuple | None                # ((j, i), ...); None: every neighbour link
    settings: dict
    at_s: float | None = None
    reset: bool = False

    def targets(self, j: int, i: int) -> bool:
        if self.pairs is None:
            return j != i and i != PLANT
        return (j, i) in self.pairs

    def apply(self, spec: LinkSpec) -> LinkSpec:
        """``spec`` with the settings (validated and normalised by
        :func:`dess.runtime.links_config.change_from_dict`) on top."""
        ch = dict(self.settings)
        if ch.get("ge") is not None:
            g = ch["ge"]
            ch["ge"] = (g["p"], g["r"], g["loss_bad"])
        if "down" in ch:
            ch["down"] = tuple((a, b) for a, b in ch["down"])
        return replace(LinkSpec() if self.reset else spec, **ch)

    def to_dict(self) -> dict:
        d = {"link": self.link, **self.settings}
        if self.at_s is not None:
            d["at_s"] = self.at_s
        if self.reset:
            d["reset"] = True
        return d


@dataclass
class LinksConfig:
    seed: int = 0
    default: LinkSpec = field(default_factory=LinkSpec)
    overrides: dict = field(default_factory=dict)      # (j, i) -> LinkSpec ; i = 0: plant
    changes: list = field(default_factory=list)        # [LinkChange] scheduled ([[change]])
    attacks: list = field(default_factory=list)        # [dess.runtime.attacks.Attack] on links
    Ts: float = 0.0                                    # s: the control period (freeze, replay)

    def spec(self, j: int, i: int) -> LinkSpec:
        if (j, i) in self.overrides:
            return self.overrides[(j, i)]
        return self.default if (i != j and i != PLANT) else LinkSpec()

    @property
    def impaired(self) -> bool:
        return (self.default.impaired or any(s.impaired for s in self.overrides.values())
                or bool(self.changes) or bool(self.attacks))

    def touches(self, receiver: int, senders) -> bool:
        """Does any link into ``receiver`` need a Receiver (impaired or changed later)?"""
        return (any(self.spec(j, receiver).impaired for j in senders)
                or any(c.targets(j, receiver) for c in self.changes for j in senders)
                or any(a.targets(j, receiver) for a in self.attacks for j in senders))


class Receiver:
    """The receiving end of a set of links, for one receiver (agent i, or the plant): accepts
    messages tagged with a send time, releases them at the first step at or after arrival.
    Scheduled changes (:class:`LinkChange`) take effect at the first step with t >= at_s,
    before the messages of that step are offered."""

    def __init__(self, cfg: LinksConfig, receiver: int, senders):
        self.receiver = receiver
        self.links = {j: Link(j, receiver, cfg.spec(j, receiver), cfg.seed) for j in senders}
        self.pending: list[tuple[float, int, int, object]] = []   # (arrival, seq, j, msg)
        self._seq = 0
        self._sched: list[tuple[float, int, LinkChange]] = []     # (at_s, seq, change)
        self._nsched = 0
        self.applied: list[dict] = []                              # changes in effect, in order
        # attacks on these links (dess.runtime.attacks): applied to a message as it is offered,
        # before the link's own draws; the senders' raw values kept for freeze / replay
        self.attacks = {j: [a for a in cfg.attacks if a.targets(j, receiver)] for j in senders}
        self.attacks = {j: a for j, a in self.attacks.items() if a}
        self.past: dict[int, dict[int, float]] = {j: {} for j in self.attacks}
        self.Ts = cfg.Ts
        for c in cfg.changes:
            self.schedule(c)

    def relevant(self, change: LinkChange) -> bool:
        return any(change.targets(j, self.receiver) for j in self.links)

    def schedule(self, change: LinkChange, at_s: float | None = None) -> bool:
        """Apply ``change`` at the first step with t >= at_s (default ``change.at_s``; None:
        the next step). False if it concerns none of this receiver's links."""
        if not self.relevant(change):
            return False
        at = change.at_s if at_s is None else at_s
        bisect.insort(self._sched, (-math.inf if at is None else float(at), self._nsched, change),
                      key=lambda x: (x[0], x[1]))
        self._nsched += 1
        return True

    def advance(self, t: float) -> None:
        """Put into effect every change scheduled at or before t (in at_s, then arrival order)."""
        sched = self._sched
        while sched and sched[0][0] <= t + _T_EPS:
            at, _, c = sched.pop(0)
            for j, link in self.links.items():
                if c.targets(j, self.receiver):
                    link.spec = c.apply(link.spec)
            self.applied.append({"link": c.link, "at_s": None if at == -math.inf else at,
                                 "t": t})

    def offer(self, j: int, t_send: float, msg) -> None:
        if self._sched and self._sched[0][0] <= t_send + _T_EPS:
            self.advance(t_send)
        link = self.links[j]
        extra = 0.0
        if j in self.attacks:
            from dess.runtime.attacks import tampered
            past = self.past[j]
            past[int(msg["k"])] = msg["d_omega"]
            msg, extra = tampered(self.attacks[j], j, self.receiver, msg, past.get, self.Ts)
        if not link.spec.impaired:
            link.stats.sent += 1                     # counted, no random draws
            if msg is None:                          # jammed
                return
            self.pending.append((t_send + extra, self._seq, j, msg))
        else:
            ta = link.transmit(t_send)               # its draws whatever the attack did
            if ta is None or msg is None:
                return
            self.pending.append((ta + extra, self._seq, j, msg))
        self._seq += 1

    def release(self, t_now: float) -> dict:
        """Messages arrived by t_now: {j: newest msg}, older ones of the same sender counted
        stale (superseded before use)."""
        out, keep = {}, []
        for item in sorted(self.pending, key=lambda x: (x[0], x[1])):
            ta, _, j, msg = item
            if ta <= t_now + 1e-9:
                if j in out:                       # two arrived: keep the newest by step number
                    self.links[j].stats.stale += 1
                    if msg["k"] < out[j]["k"]:
                        continue
                out[j] = msg
            else:
                keep.append(item)
        self.pending = keep
        return out

    def stats(self) -> dict:
        return {f"{j}->{i}": l.stats.as_dict() for j, l in self.links.items() for i in [l.i]}
