"""Link configuration: TOML file, dict, CLI shorthands and wire messages -> :class:`LinkSpec`,
:class:`LinkChange`, :class:`LinksConfig` (the model in :mod:`dess.runtime.links`), with
one-line UsageErrors for anything bad.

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
"""
from __future__ import annotations

import math
import re
from dataclasses import replace
from pathlib import Path

from dess.config.errors import UsageError
from dess.config.numbers import NONNEG, PROBABILITY, number, seed as number_seed
from dess.runtime.links import (ALL, JITTER_DISTS, PLANT, LinkChange, LinksConfig, LinkSpec,
                                _SPEC_KEYS)


def _prob(name, v, src):
    return number(f"{src}: {name}", v, ok=PROBABILITY[0], must=PROBABILITY[1])


def _nonneg(name, v, src):
    return number(f"{src}: {name}", v, ok=NONNEG[0], must=NONNEG[1])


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


_CHANGE_KEYS = {"link", "from", "to", "at_s", "reset"}
MAX_AT_S = 1e7       # a change's time: beyond any run (10^6 samples at most, dess.config.scenario)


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
                or not 0 <= at <= MAX_AT_S:
            raise UsageError(f"{src}: at_s must be a simulated time in [0, {MAX_AT_S:g}] s, got {at!r}")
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


def links_from_dict(d: dict, graph=None, src: str = "links") -> LinksConfig:
    bad = set(d) - {"seed", "default", "link", "change"}
    if bad:
        raise UsageError(f"{src}: unknown key(s) {', '.join(sorted(bad))}")
    seed = number_seed(f"{src}: seed", d.get("seed", 0))
    default = spec_from_dict(d.get("default", {}), src=f"{src} [default]")
    ov = {}
    links = d.get("link", [])
    if not isinstance(links, list):
        raise UsageError(f"{src}: link must be an array of tables ([[link]])")
    for n, entry in enumerate(links):
        if not isinstance(entry, dict):
            raise UsageError(f"{src}: [[link]] #{n + 1} must be a table (from, to and settings), got {entry!r}")
        e = dict(entry)
        try:
            j, i = e.pop("from"), e.pop("to")
        except KeyError:
            raise UsageError(f"{src}: [[link]] #{n + 1} needs from and to") from None
        i = PLANT if i == "plant" else i
        if (isinstance(j, bool) or isinstance(i, bool) or not isinstance(j, int)
                or not isinstance(i, int)):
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
    from dess.config.files import read_toml
    d = read_toml(p, "links file")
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
    from dess.runtime.attacks import check_graph, from_scenario, on_links
    attacks = from_scenario(sc) if sc.events else []
    if graph is not None:
        check_graph(attacks, graph)
    cfg.attacks, cfg.Ts = on_links(attacks), sc.Ts_s
    return cfg
