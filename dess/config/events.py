"""The event kinds of a scenario's timeline: one small declared class per kind.

A scenario holds an ordered list of events (TOML ``[[events]]``, ``--event "KIND key=value ..."``,
or the ``[event]`` shorthand: one fault, its clearing and the lines opened with it). Each kind
declares its keys (``KEYS``: name -> kind of value, default; ``...``: required), its check
against the case (``check``: the bus, branch or generator exists), its effect on the grid state
(``apply``: the network, the machines in service, the parameters in force; a contradiction with
the state, e.g. opening an open branch, is a UsageError) and its text (``text``). The plants,
the status lines, the figures, the metrics and the reports read the resolved list
(:func:`timeline`); nothing re-derives it. A new kind is one class added to ``KINDS``.

Attacks on the control's communication (``link_attack``, ``sensor_attack``, ``agent_attack``:
:mod:`dess.config.attack_events`) are kinds of the same timeline that leave the grid state alone.

Times: ``t_s`` (absolute) or ``after_clear_s`` (relative to the clearing of the first fault, so it
moves with it in a CCT search, :func:`with_first_fault_duration`).

This module is in the config layer and knows a case only through its methods (``bus_index``,
``line_index``, ``n_gen``, ``branch``); ``plant_server.network`` turns a :class:`GridState` into
a network topology.
"""
from __future__ import annotations

import math
import shlex
from dataclasses import dataclass, field

from dess.config.attack_events import AgentAttack, LinkAttack, SensorAttack, attack_link  # noqa: F401
from dess.config.errors import UsageError
from dess.config.event_base import Event
from dess.config.numbers import integer, number, seed

_T_EPS = 1e-9            # events closer than this are at one instant (the plants' _EPS_T)
# scenario fields a `set` may change during a run (plant and agents); besides these, any parameter
# of the scenario's controller (checked against its class by plant_server.case)
SETTABLE = ("limit_frac",)
# other names of a settable field ([storage] p_max_frac is kept in the scenario's limit_frac)
SET_ALIASES = {"p_max_frac": "limit_frac"}


# ---------------------------------------------------------------------------------- state
@dataclass
class GridState:
    """What is in force between two event instants: faults {bus: z_pu}, opened branches
    {branch index: item as written}, generators out of service (0-based), switched loads
    {bus: S pu system base} and the parameter values set ({name: value})."""
    faults: dict = field(default_factory=dict)
    open: dict = field(default_factory=dict)
    gens_out: set = field(default_factory=set)
    loads: dict = field(default_factory=dict)
    params: dict = field(default_factory=dict)

    def copy(self) -> "GridState":
        return GridState(dict(self.faults), dict(self.open), set(self.gens_out), dict(self.loads),
                         dict(self.params))


# ---------------------------------------------------------------------------------- kinds
def _branch(v):
    """A branch as written: "A-B" or "A-B:CKT" -> [A, B] or [A, B, "CKT"]; a list as [[A, B]]."""
    if isinstance(v, (list, tuple)) and len(v) in (2, 3):
        try:
            return [integer(v[0]), integer(v[1])] + ([str(v[2]).strip()] if len(v) == 3 else [])
        except (TypeError, ValueError):
            pass
    if isinstance(v, str):
        ab, _, ckt = v.strip().partition(":")
        a, dash, b = ab.partition("-")
        try:
            return [int(a), int(b)] + ([ckt.strip()] if ckt.strip() else [])
        except ValueError:
            pass
    raise UsageError(f"a branch is written A-B or A-B:CKT (e.g. 16-17, 7-8:2), got {v!r}")


def branch_text(item) -> str:
    return f"{int(item[0])}-{int(item[1])}" + (f":{item[2]}" if len(item) > 2 else "")


def _text(k, v):
    if not isinstance(v, str) or not v:
        raise UsageError(f"{k} must be text, got {v!r}")
    return v


def _value(k, v):
    """A `set` value: a finite number or text (checked against the field by ``settable``)."""
    if isinstance(v, bool) or not isinstance(v, (int, float, str)) or (isinstance(v, float) and not math.isfinite(v)):
        raise UsageError(f"{k} must be a finite number or text, got {v!r}")
    return v


_VALUE = {
    "float": lambda k, v: number(k, v),
    "bus": lambda k, v: number(k, v, cast=integer, kind="a bus number"),
    "gen": lambda k, v: number(k, v, cast=integer, kind="a generator number (1..N)"),
    "branch": lambda k, v: _branch(v),
    "text": _text,
    "value": _value,
    "int": lambda k, v: number(k, v, cast=integer, kind="an integer"),
    "seed": lambda k, v: seed(k, v),
}


class Fault(Event):
    """A three-phase fault at a bus through r_pu + j x_pu (0, 0: bolted)."""
    kind = "fault"
    KEYS = {"bus": ("bus", ...), "r_pu": ("float", 0.0), "x_pu": ("float", 0.0)}

    def check(self, case, sc, ctx):
        case.bus_index(self.bus)
        if self.r_pu < 0:
            raise UsageError(f"fault r_pu must not be negative, got {self.r_pu}")

    def apply(self, state, case):
        if self.bus in state.faults:
            raise UsageError(f"event at {self.t:g} s: bus {self.bus} is already faulted")
        state.faults[self.bus] = complex(self.r_pu, self.x_pu)

    def element(self):
        return ("bus", self.bus)

    def text(self):
        solid = self.r_pu == 0 and self.x_pu == 0
        return f"fault at bus {self.bus}" + ("" if solid else f" (z = {self.r_pu:g}+j{self.x_pu:g} pu)")


class Clear(Event):
    """The fault at this bus is removed."""
    kind = "clear"
    KEYS = {"bus": ("bus", ...)}

    def check(self, case, sc, ctx):
        case.bus_index(self.bus)

    def apply(self, state, case):
        if state.faults.pop(self.bus, None) is None:
            raise UsageError(f"event at {self.t:g} s: clear of bus {self.bus}, which has no fault")

    def element(self):
        return ("bus", self.bus)

    def text(self):
        return f"fault at bus {self.bus} cleared"


class Open(Event):
    """A branch opens ("A-B" or "A-B:CKT")."""
    kind = "open"
    KEYS = {"branch": ("branch", ...)}

    def check(self, case, sc, ctx):
        i = case.line_index(self.branch)
        if not case.branch["status"][i] > 0:
            raise UsageError(f"branch {branch_text(self.branch)} is out of service in case {case.name}")

    def apply(self, state, case):
        i = case.line_index(self.branch)
        if i in state.open:
            raise UsageError(f"event at {self.t:g} s: branch {branch_text(self.branch)} is already open")
        state.open[i] = tuple(self.branch)

    def element(self):
        return ("branch", tuple(self.branch))

    def text(self):
        return f"line {branch_text(self.branch)} opened"


class Close(Event):
    """A branch opened earlier (re)closes."""
    kind = "close"
    KEYS = {"branch": ("branch", ...)}

    def check(self, case, sc, ctx):
        case.line_index(self.branch)

    def apply(self, state, case):
        if state.open.pop(case.line_index(self.branch), None) is None:
            raise UsageError(f"event at {self.t:g} s: branch {branch_text(self.branch)} is already closed")

    def element(self):
        return ("branch", tuple(self.branch))

    def text(self):
        return f"line {branch_text(self.branch)} reclosed"


class GenTrip(Event):
    """Generator ``gen`` (1..N, the agent id) is disconnected: its EMF and internal reactance
    leave the network, its bus stays as a passive node; its agent is told and stops."""
    kind = "gen_trip"
    KEYS = {"gen": ("gen", ...)}

    def check(self, case, sc, ctx):
        if not 1 <= self.gen <= case.n_gen:
            raise UsageError(f"no generator {self.gen} in case {case.name} (generators are 1..{case.n_gen})")

    def apply(self, state, case):
        k = self.gen - 1
        if k in state.gens_out:
            raise UsageError(f"event at {self.t:g} s: generator {self.gen} is already tripped")
        if len(state.gens_out) + 1 >= case.n_gen:
            raise UsageError(f"event at {self.t:g} s: tripping generator {self.gen} leaves no generator in service")
        state.gens_out.add(k)

    def element(self):
        return ("gen", self.gen)

    def text(self):
        return f"generator {self.gen} tripped"


class Load(Event):
    """A constant-impedance load P + jQ (at 1.0 pu voltage) switched in at a bus; negative sheds."""
    kind = "load"
    KEYS = {"bus": ("bus", ...), "p_mw": ("float", 0.0), "q_mvar": ("float", 0.0)}

    def check(self, case, sc, ctx):
        case.bus_index(self.bus)
        if self.p_mw == 0 and self.q_mvar == 0:
            raise UsageError(f"load event at bus {self.bus}: p_mw and q_mvar are both 0")

    def apply(self, state, case):
        S = complex(self.p_mw, self.q_mvar) / case.base_mva
        state.loads[self.bus] = state.loads.get(self.bus, 0j) + S

    def text(self):
        return f"load {self.p_mw:+g} MW {self.q_mvar:+g} Mvar at bus {self.bus}"


class Set(Event):
    """A scenario field or a controller parameter takes a new value (reaches the agents on the
    wire at its time)."""
    kind = "set"
    KEYS = {"field": ("text", ...), "value": ("value", ...)}

    def __init__(self, **values):
        if values.get("field") in SET_ALIASES:             # one name on the wire and in the log
            values = {**values, "field": SET_ALIASES[values["field"]]}
        super().__init__(**values)

    def check(self, case, sc, ctx):
        settable(self.field, self.value, ctx.get("controller_params", ()))
        if "check_param" in ctx and self.field not in SETTABLE:
            # the value as --param would take it (type, a built-in's declared range): a set of
            # k_cp = -1 or anti_windup = "bogus" was accepted where --param refuses it
            ctx["check_param"](self.field, self.value)

    def apply(self, state, case):
        state.params[self.field] = self.value

    def element(self):
        return ("field", self.field)

    def text(self):
        return f"{self.field} = {self.value:g}" if isinstance(self.value, (int, float)) else \
            f"{self.field} = {self.value}"


KINDS: dict[str, type[Event]] = {c.kind: c for c in (Fault, Clear, Open, Close, GenTrip, Load, Set,
                                                     LinkAttack, SensorAttack, AgentAttack)}
_TIME_KEYS = ("t_s", "after_clear_s")


def settable(name: str, value, controller_params=()) -> None:
    """UsageError unless ``name`` may change during a run: limit_frac (a number >= 0) or a
    parameter of the scenario's controller (``controller_params``: its names, given by the
    caller that knows the controller, plant_server.case)."""
    if name in SETTABLE:                                    # limit_frac
        if isinstance(value, bool) or not isinstance(value, (int, float)) or value < 0:
            raise UsageError(f"set limit_frac must be a number >= 0, got {value!r}")
        return
    if name not in controller_params:
        raise UsageError(f"set of {name!r}: it cannot change during a run (limit_frac, alias p_max_frac, or a "
                         f"parameter of the controller: {', '.join(controller_params) or 'none'})")


# ---------------------------------------------------------------------------------- reading
def parse_entry(d, where: str = "event") -> Event:
    """One ``[[events]]`` table (or ``--event`` entry) as its checked Event."""
    if not isinstance(d, dict):
        raise UsageError(f"{where} must be a table with kind = ..., got {d!r}")
    kind = d.get("kind")
    cls = KINDS.get(kind)
    if cls is None:
        raise UsageError(f"{where}: unknown kind {kind!r} ({', '.join(KINDS)})")
    allowed = {"kind", "name", *_TIME_KEYS, *cls.KEYS}
    unknown = sorted(set(d) - allowed)
    if unknown:
        raise UsageError(f"{where} ({kind}): unknown key(s) {', '.join(unknown)} (it takes "
                         f"{', '.join(k for k in allowed if k != 'kind')})")
    times = [k for k in _TIME_KEYS if k in d]
    if len(times) != 1:
        raise UsageError(f"{where} ({kind}): give exactly one of t_s or after_clear_s")
    vals = {times[0]: number(f"{where} {times[0]}", d[times[0]])}
    if "name" in d:
        vals["name"] = _VALUE["text"](f"{where} name", d["name"])
    for key, (vk, default) in cls.KEYS.items():
        if key in d:
            vals[key] = _VALUE[vk](f"{where} ({kind}) {key}", d[key])
        elif default is ...:
            raise UsageError(f"{where} ({kind}): {key} is missing")
        else:
            vals[key] = default
    return cls(**vals)


def parse_flag(text: str) -> dict:
    """``--event "KIND key=value ..."`` as the table it writes (values as TOML would read them)."""
    try:
        words = shlex.split(text)
    except ValueError as e:
        raise UsageError(f"--event {text!r}: {e}") from None
    if not words:
        raise UsageError('--event is written "KIND key=value ..." (e.g. "close after_clear_s=0.5 branch=16-17")')
    out = {"kind": words[0]}
    for w in words[1:]:
        k, eq, v = w.partition("=")
        if not eq or not k:
            raise UsageError(f'--event {text!r}: {w!r} is not key=value')
        out[k] = _flag_value(v)
    return out


def _flag_value(v: str):
    for cast in (int, float):
        try:
            return cast(v)
        except ValueError:
            pass
    return v


def entries(events: list) -> list[dict]:
    """The scenario's stored form: each entry as a checked table (kind first)."""
    return [parse_entry(d, f"event {n + 1}").as_dict() for n, d in enumerate(events)]


# ---------------------------------------------------------------------------------- timeline
def shorthand(sc) -> list[Event]:
    """The ``[event]`` fields as events: fault + clearing + opened lines, or lines opened at
    t_fault_s with no fault, exactly as they always meant."""
    out: list[Event] = []
    if sc.fault_bus is not None:
        out.append(Fault(t_s=sc.t_fault_s, bus=sc.fault_bus, r_pu=sc.fault_r_pu, x_pu=sc.fault_x_pu))
        out.append(Clear(t_s=sc.t_clear_s, bus=sc.fault_bus))
        out += [Open(t_s=sc.t_clear_s, branch=list(l)) for l in sc.trip]
    else:
        out += [Open(t_s=sc.t_fault_s, branch=list(l)) for l in sc.trip]
    return out


def timeline(sc) -> list[Event]:
    """The scenario's events with their times resolved, in time order (ties: as written)."""
    evs = [parse_entry(d, f"event {n + 1}") for n, d in enumerate(sc.events)] if sc.events else shorthand(sc)
    t_clear = _first_clear(evs)
    for n, e in enumerate(evs):
        if "after_clear_s" in e.values:
            if t_clear is None:
                raise UsageError(f"event {n + 1} ({e.kind}): after_clear_s needs a fault and its clear event")
            e.t = t_clear + e.values["after_clear_s"]
        else:
            e.t = e.values["t_s"]
        if sc.events and (e.t < 0 or e.t >= sc.tf_s):       # (the shorthand's checks are its own, as before)
            raise UsageError(f"event {n + 1} ({e.kind}) at {e.t:g} s is not inside the run [0, {sc.tf_s:g}) s")
    return sorted(evs, key=lambda e: e.t)         # stable: ties keep their written order


def _first_fault(evs):
    for n, e in enumerate(evs):
        if e.kind == "fault":
            return n
    return None


def _first_clear(evs):
    """The time of the clear of the first fault (absolute times only), or None."""
    n = _first_fault(evs)
    if n is None or "t_s" not in evs[n].values:
        return None
    bus, t0 = evs[n].bus, evs[n].values["t_s"]
    for e in evs:
        if e.kind == "clear" and e.bus == bus and "t_s" in e.values and e.values["t_s"] > t0:
            return e.values["t_s"]
    return None


def first_event_time(sc) -> float | None:
    evs = timeline(sc)
    return evs[0].t if evs else None


def first_fault(sc):
    """(fault event, its duration s) of the scenario's first fault, or (None, None)."""
    evs = [parse_entry(d) for d in sc.events] if sc.events else shorthand(sc)
    n = _first_fault(evs)
    if n is None:
        return None, None
    if not sc.events:                 # the shorthand's own duration (not t_clear - t_fault: rounding)
        return evs[n], sc.clear_s
    tc = _first_clear(evs)
    return evs[n], (None if tc is None else tc - evs[n].values["t_s"])


def with_first_fault_duration(sc, c: float):
    """``sc`` with its first fault lasting ``c`` s: the shorthand's clear_s; on a timeline the
    clear of that fault, every event at the same instant as that clear (the lines opened with
    it) and every ``after_clear_s`` event (relative already) move with it."""
    if not sc.events:
        return sc.replace(clear_s=c)
    evs = [dict(d) for d in sc.events]
    parsed = [parse_entry(d) for d in evs]
    n = _first_fault(parsed)
    tc = _first_clear(parsed)
    if n is None or tc is None:
        raise UsageError("the scenario has no fault with a clear event at an absolute time (t_s)")
    new = parsed[n].values["t_s"] + c
    for d in evs:
        if "t_s" in d and abs(float(d["t_s"]) - tc) < _T_EPS:
            d["t_s"] = new
    return sc.replace(events=evs)


def states(sc, case, **ctx) -> list[tuple[float, GridState]]:
    """[(t, state in force from t)] starting at (0, the case as it is), one per event instant;
    every event checked against the case and its state (UsageError, one line)."""
    evs = timeline(sc)
    for e in evs:
        e.check(case, sc, ctx)
    evs = [e for e in evs if e.grid]           # attacks leave the grid as it is
    out = [(0.0, GridState())]
    i = 0
    while i < len(evs):
        t = evs[i].t
        st = out[-1][1].copy()
        seen = {}
        while i < len(evs) and evs[i].t - t < _T_EPS:
            e = evs[i]
            el = e.element()
            if el is not None and el in seen:      # two events of one element at one instant
                raise UsageError(f"events at {t:g} s contradict: {seen[el]} and {e.kind} of {el[0]} "
                                 f"{branch_text(el[1]) if el[0] == 'branch' else el[1]}")
            seen[el] = e.kind
            e.apply(st, case)
            i += 1
        if t < _T_EPS:                  # events at t = 0 change the initial network
            out[-1] = (0.0, st)
        else:
            out.append((t, st))
    return out


def describe(sc) -> list[tuple[float, str]]:
    """(time, text) of each event in time order: status lines, figure marks, reports."""
    return [(e.t, e.text()) for e in timeline(sc)]


def gen_out_times(sc, n_gen: int) -> list[float]:
    """Per generator (0-based) the time it leaves service (inf: never)."""
    out = [math.inf] * n_gen
    for e in timeline(sc):
        if e.kind == "gen_trip" and 1 <= e.gen <= n_gen:
            out[e.gen - 1] = min(out[e.gen - 1], e.t)
    return out


def field_path(sc, path: str):
    """A study axis naming an event's field: ``events.N.KEY`` (N from 1) or ``events.NAME.KEY``:
    (index, key) of the entry in ``sc.events``."""
    parts = path.split(".")
    if len(parts) != 3 or parts[0] != "events":
        raise UsageError(f"an event axis is events.N.KEY or events.NAME.KEY, got {path!r}")
    ref, key = parts[1], parts[2]
    for n, d in enumerate(sc.events):
        if (ref.isdigit() and int(ref) == n + 1) or d.get("name") == ref:
            return n, key
    raise UsageError(f"axis {path}: the scenario has no event {ref} ({len(sc.events)} events)")


def with_event_field(sc, path: str, value):
    n, key = field_path(sc, path)
    evs = [dict(d) for d in sc.events]
    if key in _TIME_KEYS:
        for k in _TIME_KEYS:
            evs[n].pop(k, None)
    evs[n][key] = value
    return sc.replace(events=evs)


def param_at(sc, name: str, default, times) -> list:
    """The value of ``name`` in force at each of ``times`` (a `set` at t acts from t on)."""
    sets = [(e.t, e.value) for e in timeline(sc) if e.kind == "set" and e.field == name]
    out = []
    for t in times:
        v = default
        for ts, val in sets:
            if ts <= t + _T_EPS:
                v = val
        out.append(v)
    return out


def fault_spans(sc) -> list[tuple[float, float | None]]:
    """(inception, clearing or None: to the end) of every fault: the figures' shading."""
    out, on = [], {}
    for e in timeline(sc):
        if e.kind == "fault":
            on[e.bus] = e.t
        elif e.kind == "clear" and e.bus in on:
            out.append((on.pop(e.bus), e.t))
    return sorted(out + [(t, None) for t in on.values()])


def attack_spans(sc) -> list[tuple[float, float, str]]:
    """(start, end, text) of every attack window: the figures' shading, the reports."""
    return [(*e.window(), e.text()) for e in timeline(sc) if not e.grid]


def timeline_text(sc) -> str:
    """The timeline in one line: 'fault at bus 16 at 0.5 s; ... at 0.6 s'."""
    evs = describe(sc)
    return "; ".join(f"{txt} at {t:g} s" for t, txt in evs) if evs else "no event"


def records(sc) -> list[dict]:
    """Each event as the plant publishes it (wire kind ``event``): kind, at_s, text, entry."""
    return [{"kind": e.kind, "at_s": float(e.t), "text": e.text(), "entry": e.as_dict()} for e in timeline(sc)]
