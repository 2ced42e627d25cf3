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

Configuration (TOML, ``--links FILE``)::

    seed = 1
    [default]                  # every neighbour link j -> i (not own, not setpoint links)
    drop = 0.1                 # Bernoulli loss probability
    delay_ms = 50.0            # constant delay
    jitter_ms = 10.0           # jitter scale
    jitter_dist = "uniform"    # uniform on [0, J] | normal (|N(0, J)|) | exponential (mean J)
    [[link]]                   # per-link overrides; from/to agent ids, to = "plant" for setpoints
    from = 3
    to = 4
    ge = { p = 0.05, r = 0.3, loss_bad = 0.9 }   # Gilbert-Elliott bursts (replaces drop)
    down = [[2.0, 3.0]]        # partition: link down from 2.0 s to 3.0 s (simulated time)
    [[change]]                 # scheduled change: from the first step with t >= at_s on
    at_s = 1.5
    link = "5->4"              # "j->i" (also "j-i"), "j<->i" (both directions), "j->plant", "all"
    drop = 1.0                 # settings as in [[link]]; settings not given keep their value
    reset = false              # true: start from an ideal link, then apply the settings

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
import re
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path


from dess.config.errors import UsageError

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


def _prob(name, v, src):
    try:
        x = float(v)
    except (TypeError, ValueError):
        raise UsageError(f"{src}: {name} must be a number, got {v!r}") from None
    if not (0.0 <= x <= 1.0):
        raise UsageError(f"{src}: {name} must be a probability in [0, 1], got {v!r}")
    return x


def _nonneg(name, v, src):
    try:
        x = float(v)
    except (TypeError, ValueError):
        raise UsageError(f"{src}: {name} must be a number, got {v!r}") from None
    if not math.isfinite(x) or x < 0:
        raise UsageError(f"{src}: {name} must not be negative, got {v!r}")
    return x


def spec_from_dict(d: dict, base: LinkSpec = LinkSpec(), src: str = "links") -> LinkSpec:
    try:
        return _spec_from_dict(d, base, src)
    except (TypeError, ValueError, AttributeError, KeyError) as e:   # ill-typed input
        raise UsageError(f"{src}: bad link setting: {e}") from None


def _spec_from_dict(d: dict, base: LinkSpec, src: str) -> LinkSpec:
    if not isinstance(d, dict):
        raise UsageError(f"{src}: link settings must be a table")
    bad = set(d) - _SPEC_KEYS
    if bad:
        raise UsageError(f"{src}: unknown link setting(s) {', '.join(sorted(bad))}")
    ch = {}
    if "drop" in d:
        ch["drop"] = _prob("drop", d["drop"], src)
    for k in ("delay_ms", "jitter_ms"):
        if k in d:
            ch[k] = _nonneg(k, d[k], src)
    if "jitter_dist" in d:
        if not isinstance(d["jitter_dist"], str) or d["jitter_dist"] not in JITTER_DISTS:
            raise UsageError(f"{src}: unknown jitter distribution {d['jitter_dist']!r} (choose from {', '.join(JITTER_DISTS)})")
        ch["jitter_dist"] = d["jitter_dist"]
    if "ge" in d:
        g = d["ge"]
        if not isinstance(g, dict) or set(g) != {"p", "r", "loss_bad"}:
            raise UsageError(f"{src}: ge needs p, r and loss_bad")
        ch["ge"] = (_prob("ge.p", g["p"], src), _prob("ge.r", g["r"], src), _prob("ge.loss_bad", g["loss_bad"], src))
    if "down" in d:
        iv = []
        if not isinstance(d["down"], (list, tuple)):
            raise UsageError(f"{src}: down takes a list of [t_down, t_up] pairs")
        for w in d["down"]:
            if not (isinstance(w, (list, tuple)) and len(w) == 2):
                raise UsageError(f"{src}: down takes [t_down, t_up] pairs")
            a, b = _nonneg("down", w[0], src), _nonneg("down", w[1], src)
            if b < a:
                raise UsageError(f"{src}: link comes up ({b}) before it goes down ({a})")
            iv.append((a, b))
        ch["down"] = tuple(iv)
    return replace(base, **ch)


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


_LINK_RE = re.compile(r"^\s*(\d+)\s*(<->|->|-)\s*(\d+|plant)\s*$")


def _check_link(j: int, i: int, graph, src: str) -> None:
    """(j, i) is a link of the graph: a neighbour link, the own link i -> i or a setpoint link."""
    if graph is None:
        return
    if j not in graph.ids or (i != PLANT and i not in graph.ids):
        raise UsageError(f"{src}: link {j}->{i if i else 'plant'}: unknown agent")
    if i not in (PLANT, j) and j not in graph.neighbours(i):
        raise UsageError(f"{src}: link {j}->{i} is not in the graph {graph.name!r}")


def parse_link(text, graph=None, src: str = "links") -> tuple[tuple | None, str]:
    """``(pairs, canonical)`` of a link name: ``"3->4"`` or ``"3-4"`` (agent 4 receiving
    generator 3's speed), ``"3<->4"`` (both directions), ``"3->plant"`` (agent 3's setpoint
    link), ``"all"`` (every neighbour link; pairs None). UsageError if malformed or not in
    the graph."""
    if not isinstance(text, str):
        raise UsageError(f"{src}: link must be a string like \"3->4\", got {text!r}")
    if text.strip().lower() == ALL:
        return None, ALL
    m = _LINK_RE.match(text)
    if not m:
        raise UsageError(f"{src}: bad link {text!r}: use J->I (or J-I: agent I receiving J's "
                         f"speed), J<->I, J->plant or all")
    j, arrow, to = int(m[1]), m[2], m[3]
    i = PLANT if to == "plant" else int(to)
    if arrow == "<->":
        if i == PLANT:
            raise UsageError(f"{src}: bad link {text!r}: the setpoint link goes one way, J->plant")
        pairs = ((j, i),) if i == j else ((j, i), (i, j))
    else:
        pairs = ((j, i),)
    for a, b in pairs:
        _check_link(a, b, graph, src)
    if len(pairs) == 2:
        return pairs, f"{j}<->{i}"
    return pairs, f"{j}->{'plant' if i == PLANT else i}"


def _settings_out(spec: LinkSpec, keys) -> dict:
    """The validated settings named by ``keys``, as plain JSON / msgpack values."""
    out = {}
    for k in sorted(keys):
        v = getattr(spec, k)
        if k == "ge":
            v = None if v is None else {"p": v[0], "r": v[1], "loss_bad": v[2]}
        elif k == "down":
            v = [[a, b] for a, b in v]
        out[k] = v
    return out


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
        return spec_from_dict(self.settings, LinkSpec() if self.reset else spec,
                              src=f"change {self.link}")

    def to_dict(self) -> dict:
        d = {"link": self.link, **self.settings}
        if self.at_s is not None:
            d["at_s"] = self.at_s
        if self.reset:
            d["reset"] = True
        return d


_CHANGE_KEYS = {"link", "from", "to", "at_s", "reset"}


def change_from_dict(d, graph=None, src: str = "change", need_at: bool = False,
                     extra=()) -> LinkChange:
    """A validated :class:`LinkChange` from a ``[[change]]`` entry or a wire change map;
    UsageError (one line) on anything bad. Keys in ``extra`` are accepted and ignored."""
    if not isinstance(d, dict):
        raise UsageError(f"{src}: a change must be a table / map")
    d = {k: v for k, v in d.items() if k not in extra}
    if "link" in d:
        if "from" in d or "to" in d:
            raise UsageError(f"{src}: give link or from/to, not both")
        pairs, name = parse_link(d["link"], graph, src)
    elif "from" in d and "to" in d:
        j, i = d["from"], d["to"]
        i = PLANT if i == "plant" else i
        if (isinstance(j, bool) or isinstance(i, bool) or not isinstance(j, int)
                or not isinstance(i, int)):
            raise UsageError(f"{src}: from/to are agent ids (to may be \"plant\")")
        _check_link(j, i, graph, src)
        pairs, name = ((j, i),), f"{j}->{'plant' if i == PLANT else i}"
    else:
        raise UsageError(f"{src}: needs link = \"J->I\" (or from and to)")
    src = f"{src} {name}"
    at = d.get("at_s")
    if at is None:
        if need_at:
            raise UsageError(f"{src}: needs at_s (simulated time from which it applies)")
    else:
        if isinstance(at, bool) or not isinstance(at, (int, float)) or not math.isfinite(at) \
                or not 0 <= at <= 1e7:
            raise UsageError(f"{src}: at_s must be a time >= 0 s, got {at!r}")
        at = float(at)
    reset = d.get("reset", False)
    if not isinstance(reset, bool):
        raise UsageError(f"{src}: reset must be true or false")
    settings = {k: v for k, v in d.items() if k not in _CHANGE_KEYS}
    if not settings and not reset:
        raise UsageError(f"{src}: changes nothing (give drop, delay_ms, jitter_ms, jitter_dist, "
                         f"ge, down or reset)")
    spec = spec_from_dict(settings, src=src)            # validates (unknown keys too)
    return LinkChange(link=name, pairs=pairs, settings=_settings_out(spec, settings), at_s=at,
                      reset=reset)


def changes_from_wire(msg: dict, graph=None, src: str = "links message") -> list[LinkChange]:
    """The changes of a decoded ``links`` message (``wire.decode("links", ...)``); UsageError
    if any is bad (the whole message is then rejected)."""
    ch = msg.get("changes") or []
    if not ch:
        raise UsageError(f"{src}: no changes")
    return [change_from_dict(c, graph, src=f"{src} change #{n + 1}", extra=("at_k",))
            for n, c in enumerate(ch)]


@dataclass
class LinksConfig:
    seed: int = 0
    default: LinkSpec = field(default_factory=LinkSpec)
    overrides: dict = field(default_factory=dict)      # (j, i) -> LinkSpec ; i = 0: plant
    changes: list = field(default_factory=list)        # [LinkChange] scheduled ([[change]])

    def spec(self, j: int, i: int) -> LinkSpec:
        if (j, i) in self.overrides:
            return self.overrides[(j, i)]
        return self.default if (i != j and i != PLANT) else LinkSpec()

    @property
    def impaired(self) -> bool:
        return (self.default.impaired or any(s.impaired for s in self.overrides.values())
                or bool(self.changes))

    def touches(self, receiver: int, senders) -> bool:
        """Does any link into ``receiver`` need a Receiver (impaired or changed later)?"""
        return (any(self.spec(j, receiver).impaired for j in senders)
                or any(c.targets(j, receiver) for c in self.changes for j in senders))


def links_from_dict(d: dict, graph=None, src: str = "links") -> LinksConfig:
    bad = set(d) - {"seed", "default", "link", "change"}
    if bad:
        raise UsageError(f"{src}: unknown key(s) {', '.join(sorted(bad))}")
    seed = d.get("seed", 0)
    if not isinstance(seed, int):
        raise UsageError(f"{src}: seed must be an integer")
    default = spec_from_dict(d.get("default", {}), src=f"{src} [default]")
    ov = {}
    for n, entry in enumerate(d.get("link", [])):
        e = dict(entry)
        try:
            j, i = e.pop("from"), e.pop("to")
        except KeyError:
            raise UsageError(f"{src}: [[link]] #{n + 1} needs from and to") from None
        i = PLANT if i == "plant" else i
        if not isinstance(j, int) or not isinstance(i, int):
            raise UsageError(f"{src}: [[link]] #{n + 1}: from/to are agent ids (to may be \"plant\")")
        _check_link(j, i, graph, src)
        base = default if (i != j and i != PLANT) else LinkSpec()
        ov[(j, i)] = spec_from_dict(e, base, src=f"{src} link {j}->{i if i else 'plant'}")
    changes = d.get("change", [])
    if not isinstance(changes, list):
        raise UsageError(f"{src}: change must be an array of tables ([[change]])")
    ch = [change_from_dict(c, graph, src=f"{src} [[change]] #{n + 1}", need_at=True)
          for n, c in enumerate(changes)]
    return LinksConfig(seed=seed, default=default, overrides=ov, changes=ch)


def load_links(path: str | Path, graph=None) -> LinksConfig:
    p = Path(path)
    try:
        d = tomllib.loads(p.read_text())
    except OSError as e:
        raise UsageError(f"cannot read links file {p}: {e.strerror or e}") from None
    except tomllib.TOMLDecodeError as e:
        raise UsageError(f"links file {p} is not valid TOML: {e}") from None
    return links_from_dict(d, graph, src=p.name)


def links_for_scenario(sc, graph) -> LinksConfig:
    """The scenario's link configuration: the file (if any), then the CLI shorthands on top."""
    cfg = load_links(sc.links_file, graph) if sc.links_file else LinksConfig()
    short = {}
    if sc.drop is not None:
        short["drop"] = sc.drop
    if sc.delay_ms is not None:
        short["delay_ms"] = sc.delay_ms
    if sc.jitter_ms is not None:
        short["jitter_ms"] = sc.jitter_ms
    if sc.jitter_dist is not None:
        short["jitter_dist"] = sc.jitter_dist
    if short:
        cfg.default = spec_from_dict(short, cfg.default, src="options")
        cfg.overrides = {k: (spec_from_dict(short, v, src="options") if k[1] not in (PLANT, k[0]) else v)
                         for k, v in cfg.overrides.items()}
    if sc.seed is not None:
        cfg.seed = int(sc.seed)
    return cfg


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
        if not link.spec.impaired:
            link.stats.sent += 1                     # counted, no random draws
            self.pending.append((t_send, self._seq, j, msg))
        else:
            ta = link.transmit(t_send)
            if ta is None:
                return
            self.pending.append((ta, self._seq, j, msg))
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
