"""One run, one scenario: an agent process takes the run's scenario from the plant's
``plant/config`` (:func:`plant_config`, a Zenoh query), refuses one line if what it was given
explicitly differs (:func:`reconcile`), and takes the run's graph from the same message
(:func:`config_graph`) and its pacing (:func:`run_mode`)."""
from __future__ import annotations

import time

from dess.config.errors import UsageError
from dess.runtime import wire
from dess.runtime.process import RuntimeFailure

CONFIG_ASK_EVERY_S = 0.25        # ask the plant for its configuration until it answers


def plant_config(session, run: str, wait_s: float, stop=None) -> dict:
    """The plant's ``plant/config`` of run ``run`` (asked for as a Zenoh query, again every
    0.25 s, until ``wait_s``): the decoded message. RuntimeFailure if no plant answers."""
    t_end = time.monotonic() + wait_s
    key = wire.config_key(run)
    bad = ""
    while not stop:
        try:
            for r in session.get(key, timeout=CONFIG_ASK_EVERY_S * 4):
                if r.ok is None:
                    continue
                try:
                    return wire.decode("config", r.ok.payload.to_bytes(), run=run)
                except wire.WireError as e:
                    bad = f" (a reply was rejected: {e})"
        except Exception:              # noqa: BLE001 - a session still connecting: ask again
            pass
        if time.monotonic() >= t_end:
            break
        time.sleep(CONFIG_ASK_EVERY_S)
    if stop:
        raise RuntimeFailure("interrupted while asking the plant for its configuration")
    raise RuntimeFailure(f"no plant configuration for run {run} after {wait_s:g} s{bad}")


def _same(a, b) -> bool:
    if a == b:
        return True
    if isinstance(a, str) and isinstance(b, str) and a and b:     # a path given relative
        from pathlib import Path
        try:
            return Path(a).resolve() == Path(b).resolve()
        except (OSError, ValueError):
            return False
    return False


def _shown(v) -> str:
    text = repr(v)
    return text if len(text) <= 80 else text[:77] + "..."


def reconcile(own, opts, config: dict):
    """The scenario agent processes run: the plant's (``config["scenario"]``). What the user
    gave the agent explicitly (``opts.explicit`` flags, or a scenario file: every field) must
    be the same there: UsageError (one line) naming the first field that differs."""
    from dess.config.scenario import PARAMS, Scenario
    try:
        plant = Scenario.from_dict(config["scenario"])
    except (UsageError, TypeError, ValueError, KeyError) as e:
        raise UsageError(f"the plant's configuration of run {opts.run} holds no valid "
                         f"scenario: {e}") from None
    names = list(PARAMS) if opts.scenario_file else list(opts.explicit)
    for name in names:
        a, b = getattr(own, name), getattr(plant, name)
        if name == "params":            # --param k=v: those keys only
            keys = sorted(a) if not opts.scenario_file else sorted(set(a) | set(b))
            diff = [k for k in keys if not _same(a.get(k), b.get(k))]
            if not diff:
                continue
            a, b, name = a.get(diff[0]), b.get(diff[0]), f"param {diff[0]}"
        elif _same(a, b):
            continue
        flag = PARAMS[name].flag if name in PARAMS else None
        given = (f"scenario file {opts.scenario_file} has {name} = {_shown(a)}"
                 if opts.scenario_file else f"{flag or name} {_shown(a)} given")
        raise UsageError(f"{given}, but the plant of run {opts.run} runs {name} = {_shown(b)}: "
                         f"leave it out (an agent takes the plant's scenario) or start the "
                         f"plant with it")
    from agents.plugins import check
    check(plant)                         # the plant's law loads here too (one line if not)
    return plant


def run_mode(opts, config: dict) -> bool:
    """Whether the run is paced in real time, as the plant's config says (its ``options.mode``):
    an agent started without ``--realtime`` for a real-time plant acts as a real-time agent
    (the newest measurement, no wait for neighbours); ``--realtime`` given for a lockstep
    plant is refused (UsageError, one line). A config without the mode: ``opts.realtime``."""
    mode = (config.get("options") or {}).get("mode") if isinstance(config, dict) else None
    if mode not in ("lockstep", "realtime"):
        return bool(opts.realtime)
    if opts.realtime and mode == "lockstep":
        raise UsageError(f"--realtime given, but the plant of run {opts.run} runs lockstep: "
                         f"leave it out (an agent takes the plant's pacing) or start the plant "
                         f"with it")
    return mode == "realtime"


def config_graph(config: dict):
    """The run's graph as the plant's config message carries it (its links: no topology file
    needed on this host), None if it left them out (a very large graph)."""
    g = config.get("graph")
    if not isinstance(g, dict) or not isinstance(g.get("links"), list):
        return None
    from topology.graph import graph_from_dict
    try:
        return graph_from_dict({"name": g.get("name", "config"), "agents": g.get("agents"),
                                "links": g["links"], "two_way": False}, "the plant's graph")
    except UsageError:
        return None
