"""Scenario configuration: one dataclass, loaded from TOML, overridable from the CLI.

Defaults are the paper's scenario: a solid three-phase fault at bus 17 at 0.5 s, cleared 0.1 s
later by opening line 16-17, 10 s horizon, cooperative controller on the paper's graph with the
paper's gains, sampled every 2/60 s, |P_s,i| <= 10 % of P_m,i.

Units: times in seconds (``_s``), powers in pu on ``base_mva`` (storage base; default the
100 MVA system base), speeds in rad/s. Controller gains (eq. 15) act on d_omega in rad/s and
give P_s in pu on ``base_mva``: k_p, k_cp in pu/(rad/s); k_i, k_ci in pu/rad.
"""
from __future__ import annotations

import copy
import dataclasses
import json
import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from dess.config.errors import UsageError
from dess.config.events import entries as event_entries, parse_flag, timeline
from dess.config.numbers import NONNEG, POSITIVE, PROBABILITY, count_text, fraction, integer, number
from dess.config.storage import checked as storage_checked
from dess.config.values import controller_params as _params, line_pair as _pair, shares as _shares

CONTROLLERS = ("none", "local", "coop", "pfl", "pss")     # built-ins; pss: MB-PSS, no storage (detailed model)
# a plug-in: module:Class (module importable from PYTHONPATH) or a name registered under the
# entry-point group dess.controllers; agents.plugins loads and checks it (this layer cannot)
_CONTROLLER_RE = re.compile(r"^[A-Za-z_][\w.]*(:[A-Za-z_][\w.]*)?$")
MODELS = ("classical", "detailed")
STORAGE_MODELS = ("terminal", "swing")
ANTI_WINDUP = ("none", "clamp")
INTEGRATORS = ("forward", "backward")
# detailed model (plant_server.detailed): the names its registries use, in their order
MACHINES = ("genrou", "twoaxis")
EXCITERS = ("sexs", "dc1a", "none")
PSS_TYPES = ("none", "pss4b", "pss1a")          # order = the PSS code in the parameter table


# Run-length limits. The plant keeps every integrator step in memory (classical model: 31
# floats = 248 B a step, 4 steps a sample by default). Measured for 990,000 samples (tf 33,000 s
# at Ts = 1/30 s): 2.3 GB peak, 150 s; with --out (CSVs, Fig. 4) 4.1 GB, 300 s. 10^6 samples
# is 9.3 h of simulated time at the default Ts.
MAX_SAMPLES = 1_000_000
MAX_INTEGRATOR_STEPS = 4_000_000

JITTER_DISTS = ("uniform", "normal", "exponential")
ANGLE_RANGE = (lambda v: 0 < v <= 360, "be in (0, 360]")
SHARE_RANGE = (lambda v: 0 <= v < 1, "be in [0, 1)")           # ibr_share
_GROUPS = {"links": "communication links (default: ideal)"}    # argparse group of a section
_SCENARIO_GROUP = "scenario (defaults: the paper's)"


# ---------------------------------------------------------------------------------- declaration
@dataclass(frozen=True)
class Param:
    """How one scenario field is read, checked and offered on the command line.

    kind: float | int | str | bool | bus (a bus number, 'none' on the command line = None) |
    lines (pairs of buses with an optional circuit id, ``--trip A-B[:CKT]`` repeatable). The TOML section is where the field is
    documented and grouped; a file may put any key at the top level or in any section."""
    section: str
    help: str
    unit: str = ""
    flag: str | None = None              # command-line flag; None: file only
    kind: str = "float"
    choices: tuple = ()
    range: tuple | None = None           # (test, the words after "must"), see dess.config.numbers
    label: str = ""                      # the name in messages (default: the field's)
    optional: bool = False               # None allowed: "not set"
    metavar: str | None = None
    default_text: str = ""               # the default as --help shows it (default: the value)
    fraction: bool = False               # float that may be written P/Q ("2/60"), file and flag


def param(default, section: str, help: str, **kw):
    """A dataclass field declared once: its default and its :class:`Param`."""
    meta = {"param": Param(section, help, **kw)}
    if isinstance(default, (list, dict)):
        return field(default_factory=lambda: copy.deepcopy(default), metadata=meta)
    return field(default=default, metadata=meta)


@dataclass
class Scenario:
    # --- event (perturbations as data with a time) ---
    fault_bus: int | None = param(17, "event", "faulted bus; 'none' for no fault", flag="--fault-bus", kind="bus",
                                  label="fault bus")
    t_fault_s: float = param(0.5, "event", "fault inception time", unit="s", flag="--t-fault", metavar="S",
                             range=NONNEG, label="fault time")
    clear_s: float = param(0.1, "event", "fault duration until clearing", unit="s", flag="--clear", metavar="S")
    trip: list = param([[16, 17]], "event", "line opened at clearing, A-B or A-B:CKT where parallel circuits "
                       "exist (repeatable; 'none')", flag="--trip", kind="lines", metavar="A-B[:CKT]",
                       default_text="16-17")
    fault_r_pu: float = param(0.0, "event", "fault resistance (0: solid)", unit="pu", flag="--fault-r", metavar="PU",
                              range=NONNEG, label="fault resistance")
    fault_x_pu: float = param(0.0, "event", "fault reactance (0: solid)", unit="pu", flag="--fault-x", metavar="PU")
    # the timeline ([[events]], --event): when given, the scenario's events are exactly these and the
    # shorthand above adds none (dess.config.events owns the kinds)
    events: list = param([], "events", 'a timeline event "KIND key=value ..." (kinds: fault, clear, open, close, '
                         'gen_trip, load, set, link_attack, sensor_attack, agent_attack; repeatable; replaces the --fault-bus/--trip shorthand; '
                         'docs/scenarios.md)', flag="--event", kind="events", metavar='"KIND k=v ..."',
                         default_text="none")
    tf_s: float = param(10.0, "event", "horizon (the stability criterion and the stabilisation time are judged "
                        "over it)", unit="s", flag="--tf", metavar="S", range=POSITIVE,
                        label="horizon tf")
    # --- control ---
    controller: str = param("coop", "control", " | ".join(CONTROLLERS) + " (pss: MB-PSS, no storage, --model "
                            "detailed) | module:Class | a registered name (dess controllers)", flag="--controller",
                            kind="controller", metavar="NAME")
    params: dict = param({}, "control", "controller parameters ([control.params]; --param NAME=VALUE, "
                         "repeatable); a built-in's default is its scenario field (k_p, alpha, ...)",
                         flag="--param", kind="params", metavar="NAME=VALUE", default_text="none")
    topology: str = param("paper", "control", "graph name (paper, paper-connected, ring, complete, none) or .toml path",
                          flag="--topology", kind="str")
    Ts_s: float = param(2.0 / 60.0, "control", "sample period (zero-order hold; a number or a fraction P/Q)",
                        unit="s", flag="--Ts", metavar="S", range=POSITIVE, label="sample period Ts",
                        default_text="2/60", fraction=True)
    limit_frac: float = param(0.10, "control", "storage limit |P_s,i| <= limit_frac * P_m,i (= [storage] "
                              "p_max_frac)", flag="--limit-frac", range=NONNEG)
    # the storage device ([storage], dess.config.storage; plant_server.storage): {} is the paper's ideal device
    storage: dict = param({}, "storage", "the storage device: energy_mwh, soc0, soc_min, soc_max, efficiency, "
                          "t_conv_s, ramp_mw_per_s, p_max_mw, [storage.units] (docs/scenarios.md)", kind="storage",
                          default_text="ideal")
    k_p: float = param(100.0 / (2 * math.pi * 60), "control", "gain k_p, eq. (15)", unit="pu/(rad/s)", flag="--k-p",
                       range=NONNEG)
    k_i: float = param(3.0, "control", "gain k_i", unit="pu/rad", flag="--k-i", range=NONNEG)
    k_cp: float = param(30.0 / (2 * math.pi * 60), "control", "gain k_cp", unit="pu/(rad/s)", flag="--k-cp",
                        range=NONNEG)
    k_ci: float = param(15.0, "control", "gain k_ci", unit="pu/rad", flag="--k-ci", range=NONNEG)
    alpha: float = param(1.0, "control", "PFL damping gain", unit="pu/(rad/s)", flag="--alpha", range=NONNEG)
    beta: float = param(0.0, "control", "PFL cancellation parameter (agents/controllers.py)", flag="--beta")
    # clamp by default: a PI whose output saturates needs an anti-windup, or its integral winds up
    # while the storage sits at its limit (Astrom & Hagglund, Advanced PID Control, ISA 2006, "Integrator windup");
    # the paper states none, so "none" stays one flag away (the choices study reports both)
    anti_windup: str = param("clamp", "control", "clamp (conditional integration: the integral holds while the "
                             "output is saturated outward) | none (the paper states no anti-windup)",
                             flag="--anti-windup", kind="str", choices=ANTI_WINDUP)
    # forward by default: Simulink's discrete-time integrator default (the paper's tool; it states none)
    integrator: str = param("forward", "control", "discretisation of the PI integral: forward (Simulink's default) "
                            "| backward", flag="--integrator", kind="str", choices=INTEGRATORS)
    base_mva: float = param(100.0, "control", "storage and controller power base", unit="MVA", flag="--base-mva",
                            range=POSITIVE)
    # --- communication links (dess.runtime.links); None = not set ---
    links_file: str | None = param(None, "links", "per-link impairments (TOML)", flag="--links", kind="str",
                                   optional=True, metavar="FILE")
    drop: float | None = param(None, "links", "drop probability on every neighbour link", flag="--drop",
                               optional=True, range=PROBABILITY, metavar="P")
    delay_ms: float | None = param(None, "links", "constant delay on every neighbour link", unit="ms",
                                   flag="--delay-ms", optional=True, range=NONNEG, metavar="D")
    jitter_ms: float | None = param(None, "links", "jitter on every neighbour link", unit="ms", flag="--jitter-ms",
                                    optional=True, range=NONNEG, metavar="J")
    jitter_dist: str | None = param(None, "links", "jitter distribution", flag="--jitter-dist", kind="str",
                                    optional=True, choices=JITTER_DISTS, label="jitter distribution")
    seed: int | None = param(None, "links", "impairment random seed", flag="--seed", kind="int", optional=True,
                             metavar="N", range=NONNEG)
    stale_limit_s: float = param(0.5, "links", "a neighbour value older than this leaves the consensus terms",
                                 unit="s", flag="--stale-limit-s", range=POSITIVE, metavar="S")
    # --- model ---
    case: str = param("ieee39", "model", "grid case: ieee39 (built in) or a file: PSS/E .raw (v32/33, dynamics from "
                      "--dyr) or MATPOWER .m", flag="--case", kind="str", metavar="NAME|FILE")
    dyr: str | None = param(None, "model", "PSS/E dynamic data for a .raw case", flag="--dyr", kind="str",
                            optional=True, metavar="FILE")
    strict: bool = param(False, "model", "refuse a dyr record dess does not model (default: ignore it, with one "
                         "warning listing them)", flag="--strict", kind="bool")
    model: str = param("classical", "model", "classical (eqs. 1-4) | detailed (sub-transient machines, exciters)",
                       flag="--model", kind="str", choices=MODELS)
    machine: str = param("genrou", "model", "detailed model: genrou (6th order) | twoaxis; a --dyr case: genrou = the file's machines, "
                         "twoaxis = its GENROU/GENSAL as two-axis", flag="--machine",
                         kind="str", choices=MACHINES, label="machine model")
    exciter: str = param("sexs", "model", "detailed model: sexs (static, SimPowerSystems 39-bus) | dc1a | none; a --dyr case: "
                         "its own exciters unless none",
                         flag="--exciter", kind="str", choices=EXCITERS)
    pss: str = param("none", "model", "detailed model: none | pss4b (MB-PSS) | pss1a; combines with any controller; "
                     "a --dyr case: pss1a = its stabiliser records (IEEEST, ST2CUT), none drops them",
                     flag="--pss", kind="str", choices=PSS_TYPES)
    # off by default: the SimPowerSystems 39-bus data script the paper's model is (machines_detailed.csv,
    # exciters_sexs.csv) has machines, exciters and MB-PSS but no turbine-governor data
    governor: bool = param(False, "model", "detailed model: TGOV1 governors on all machines, with PSS/E example "
                           "settings (plant_server/detailed/governor.py; the paper's Simulink data have none); "
                           "a --dyr case: its TGOV1 records (off: none)", flag="--governor", kind="bool")
    # the displacement transform (plant_server/detailed/displacement.py; ibr branch)
    ibr_share: float = param(0.0, "model", "detailed model: this share of every machine's dispatch becomes an "
                             "inverter-based unit (REGCA1 + REECA1) at its bus; rating, inertia and P_m of the "
                             "machine scaled by 1 - share", flag="--ibr-share", metavar="S", range=SHARE_RANGE,
                             label="ibr_share")
    ibr_share_gen: dict = param({}, "model", "per-generator overrides of ibr_share: {bus = share} "
                                "([model.ibr_share_gen])", kind="shares", label="ibr_share_gen")
    storage_model: str = param("terminal", "model", "terminal (paper, Kirchhoff at the bus) | swing (older)",
                               flag="--storage-model", kind="str", choices=STORAGE_MODELS, label="storage model")
    D_pu: float = param(0.0, "model", "machine damping, all machines", unit="pu/pu", flag="--D", range=NONNEG,
                        label="damping D")
    dt_max_s: float = param(1.0 / 120.0, "model", "largest RK4 step; steps land on events and samples", unit="s",
                            range=POSITIVE, label="step dt_max_s")
    v_floor_pu: float = param(0.1, "model", "storage current limit below this terminal voltage", unit="pu")
    # --- stability criterion and metrics ---
    # the paper states no criterion; 180 deg counts recoverable swings (peaks of 190-224 deg on the
    # detailed model) as losses, 270 or 360 deg is a loss-of-synchronism criterion (the choices study has both)
    max_angle_deg: float = param(180.0, "criterion", "stability criterion, judged over the horizon tf: unstable once "
                                 "max |delta_i - delta_j| exceeds this (180: the default; 270 or 360: loss of "
                                 "synchronism)", unit="deg", flag="--max-angle-deg", metavar="DEG", range=ANGLE_RANGE)
    freq_band_hz: float = param(0.05, "criterion", "stabilisation band around 60 Hz (the paper's, after NERC's "
                                "frequency trigger level)", unit="Hz", range=POSITIVE)
    # a stabilisation time counts only when the data show the band held this long before the horizon:
    # 2 s is longer than one period of the slowest electromechanical mode of IEEE 39 (0.62 Hz, 1.6 s),
    # so a swing passing through the band between two peaks is not taken for settling
    settle_dwell_s: float = param(2.0, "criterion", "stabilisation counts only if every machine then stays in the "
                                  "band at least this long before tf (else: not settled by tf)", unit="s",
                                  flag="--settle-dwell", metavar="S", range=NONNEG, label="settle dwell")

    # ----------------------------------------------------------------------------------
    @property
    def n_steps(self) -> int:
        return int(round(self.tf_s / self.Ts_s))

    @property
    def t_clear_s(self) -> float:
        return self.t_fault_s + self.clear_s

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["trip"] = [[int(l[0]), int(l[1]), *map(str, l[2:])] for l in self.trip]   # [a, b] as before
        if not d["params"]:
            del d["params"]          # a built-in with its scenario fields: as before
        if not d["storage"]:
            del d["storage"]         # the ideal device: as before
        if not d["events"]:
            del d["events"]          # the shorthand: as before
        else:                        # a timeline: the shorthand's fields mean nothing
            for k in SHORTHAND:
                d.pop(k, None)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "Scenario":
        """From a flat dict (``to_dict``, JSON) or a TOML document whose sections are flattened."""
        flat, alias = {}, {}
        for k, v in d.items():
            if k == "storage" and isinstance(v, dict):     # [storage]: its p_max_frac is limit_frac
                flat["storage"] = {kk: vv for kk, vv in v.items() if kk != "p_max_frac"}
                alias.update({kk: vv for kk, vv in v.items() if kk == "p_max_frac"})
            elif k == "p_max_frac":
                alias[k] = v
            elif k == "params" or (k == "control" and isinstance(v, dict) and "params" in v):
                if k == "control":
                    flat.update({kk: vv for kk, vv in v.items() if kk != "params"})
                    v = v["params"]
                flat["params"] = v
            elif isinstance(v, dict):          # TOML sections [event], [control], ... are flattened
                flat.update(v)
            else:
                flat[k] = v
        if alias:
            if flat.setdefault("limit_frac", alias["p_max_frac"]) != alias["p_max_frac"]:
                raise UsageError("give either limit_frac or p_max_frac (the same rating), not both")
            flat["limit_frac"] = alias["p_max_frac"]
        unknown = sorted(set(flat) - set(PARAMS))
        if unknown:
            raise UsageError(f"unknown scenario key(s): {', '.join(unknown)}")
        if flat.get("events"):
            _no_shorthand(flat, "[[events]]")
        return cls(**flat).validate()

    def replace(self, **changes) -> "Scenario":
        return dataclasses.replace(self, **changes).validate()

    def validate(self) -> "Scenario":
        """Each field read and checked as declared, then the rules between fields. Bus and line
        checks need the case: plant_server.case.check_event."""
        for name, p in PARAMS.items():
            setattr(self, name, _checked(name, p, getattr(self, name)))
        if self.controller == "pss" and self.model != "detailed":
            raise UsageError("controller 'pss' acts through the excitation system: it needs --model detailed")
        if self.pss != "none" and self.model != "detailed":
            raise UsageError("a PSS acts through the excitation system: it needs --model detailed")
        if (self.ibr_share > 0 or any(v > 0 for v in self.ibr_share_gen.values())) and self.model != "detailed":
            raise UsageError("ibr_share: the classical model has no inverter-based units: use --model detailed")
        if self.events and (self.fault_bus is not None or self.trip):
            raise UsageError("give either the [event] shorthand (fault_bus, trip, ...) or [[events]], not both")
        if self.fault_bus is not None:
            if self.clear_s <= 0:
                raise UsageError(f"clearing must come after the fault (clear = {self.clear_s} s)")
            if self.t_fault_s >= self.tf_s:
                raise UsageError(f"fault at {self.t_fault_s} s is not inside the horizon {self.tf_s} s")
        if self.Ts_s > self.tf_s:
            # round(tf/Ts) = 0 control steps: nothing after t = 0 was simulated, and the summary
            # said "stable", max |delta f| 0.000 Hz, for a fault it never saw
            raise UsageError(f"sample period Ts = {self.Ts_s:g} s is longer than the horizon tf = {self.tf_s:g} s: "
                             f"the run would hold no control step")
        samples = self.tf_s / self.Ts_s
        if samples > MAX_SAMPLES:
            raise UsageError(f"tf/Ts = {self.tf_s:g} s / {self.Ts_s:g} s = {count_text(samples)} samples is over the "
                             f"limit of {MAX_SAMPLES:,} (~2.3 GB of memory per million): shorten --tf "
                             f"or lengthen --Ts")
        steps = self.n_steps * max(1, math.ceil(self.Ts_s / self.dt_max_s - 1e-9))
        if steps > MAX_INTEGRATOR_STEPS:
            raise UsageError(f"tf/dt_max = {self.tf_s:g} s / {self.dt_max_s:g} s = {count_text(steps)} integrator steps "
                             f"is over the limit of {MAX_INTEGRATOR_STEPS:,} (248 B each in memory): shorten "
                             f"--tf or raise dt_max_s")
        self.storage = storage_checked(self.storage, self.limit_frac, self.dt_max_s)
        timeline(self)               # times resolved and inside the horizon (the case: plant_server.case)
        return self


_FIELDS = {f.name: f for f in dataclasses.fields(Scenario)}
PARAMS: dict[str, Param] = {name: f.metadata["param"] for name, f in _FIELDS.items()}
# the [event] shorthand: one fault, its clearing and the lines opened with it
SHORTHAND = ("fault_bus", "t_fault_s", "clear_s", "trip", "fault_r_pu", "fault_x_pu")


def _no_shorthand(flat: dict, what: str) -> None:
    """With a timeline the shorthand adds nothing: its fields absent (or none), else one line."""
    given = [k for k in SHORTHAND if k in flat and flat[k] not in (None, [])]
    if given:
        raise UsageError(f"give either the [event] shorthand ({', '.join(given)}) or {what}, not both")
    flat["fault_bus"], flat["trip"] = None, []


def _alternatives(names) -> str:
    names = list(names)
    return names[0] if len(names) == 1 else ", ".join(names[:-1]) + " or " + names[-1]


_FRACTION = {"cast": fraction, "kind": "a number or a fraction P/Q"}


def _checked(name: str, p: Param, v):
    """The value of field ``name`` as its kind, or UsageError with one line."""
    label = p.label or name
    if v is None and (p.optional or p.kind == "bus"):
        return None
    if p.kind == "float":
        v = number(name, v, **_FRACTION) if p.fraction else number(name, v)
    elif p.kind == "int":
        v = number(name, v, cast=integer, kind="an integer")
    elif p.kind == "bus":
        v = number(label, v, cast=integer, kind="a bus number")
    elif p.kind == "bool":
        if not isinstance(v, bool):
            raise UsageError(f"{name} must be true or false, got {v!r}")
    elif p.kind == "lines":
        v = [_pair(l) for l in (v or [])]
    elif p.kind == "controller":
        if not isinstance(v, str) or not _CONTROLLER_RE.match(v):
            raise UsageError(f"unknown controller {v!r} ({_alternatives(CONTROLLERS)}, module:Class or a "
                             f"registered name)")
    elif p.kind == "params":
        v = _params(v)
    elif p.kind == "storage":
        if not isinstance(v, dict):
            raise UsageError(f"[storage] must be a table of name = value, got {v!r}")
    elif p.kind == "shares":
        v = _shares(label, v)
    elif p.kind == "events":
        if not isinstance(v, list):
            raise UsageError(f"events must be a list of tables ([[events]]), got {v!r}")
        v = event_entries(v)
    elif p.choices:
        if v not in p.choices:
            raise UsageError(f"unknown {label} {v!r} ({_alternatives(p.choices)})")
    elif not isinstance(v, str):
        raise UsageError(f"{label} must be text, got {v!r}")
    if p.range is not None:
        ok, must = p.range
        if not ok(v):
            raise UsageError(f"{label} must {must}, got {v}")
    return v


def check_field(name: str, v):
    """``v`` checked as scenario field ``name`` is declared (kind and range), or UsageError: a
    built-in law's --param k_cp=-1 meets the same check as --k-cp -1 (agents.plugins)."""
    return _checked(name, PARAMS[name], v)


def check_detailed_options(sc) -> None:
    """UsageError unless machine, exciter and pss name known models (Scenario.validate and the
    detailed plant, which may get a Scenario built without validate)."""
    for name in ("machine", "exciter", "pss"):
        _checked(name, PARAMS[name], getattr(sc, name))


def load_scenario(path: str | Path) -> Scenario:
    """A scenario file: TOML (sections optional), or the JSON that ``dess run`` writes (.json)."""
    p = Path(path)
    from dess.config.files import read_input
    raw = read_input(p, "scenario file")
    if p.suffix == ".json":
        try:
            d = json.loads(raw.decode("utf-8"))
        except (json.JSONDecodeError, UnicodeDecodeError) as e:
            raise UsageError(f"scenario file {p} is not valid JSON: {getattr(e, 'msg', e)}") from None
        if not isinstance(d, dict):
            raise UsageError(f"scenario file {p}: expected a JSON object")
        return Scenario.from_dict(d)
    try:
        d = tomllib.loads(raw.decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise UsageError(f"scenario file {p} is not valid TOML: {e}") from None
    return Scenario.from_dict(d)


# ---------------------------------------------------------------------------------- CLI
def _help(name: str, p: Param) -> str:
    default = _FIELDS[name].default
    if p.default_text:
        shown = p.default_text
    elif p.kind == "bool":
        shown = "on" if default else "off"
    elif isinstance(default, float):
        shown = f"{default:.4g}"
    else:
        shown = str(default)
    choices = (" | ".join(p.choices) + "; ") if p.choices and not p.help.count("|") else ""
    unit = f", {p.unit}" if p.unit else ""
    tail = "" if p.optional else f" (default {shown})"
    return f"{choices}{p.help}{unit}{tail}"


def add_scenario_arguments(p, scenario_option: bool = True):
    """The scenario options of simulate, cct, eig, paper, sweep, run, plant and agent, one per
    declared field with a flag. Unset options keep the file's value or the default."""
    groups = {}

    def group(section):
        title = _GROUPS.get(section, _SCENARIO_GROUP)
        if title not in groups:
            groups[title] = p.add_argument_group(title)
        return groups[title]

    if scenario_option:             # the file, either way on every command: SCENARIO or --scenario FILE
        p.add_argument("scenario_file", nargs="?", metavar="SCENARIO",
                       help="scenario TOML (or the scenario.json a run wrote; = --scenario FILE); default the paper's")
        group("event").add_argument("--scenario", metavar="FILE", help="scenario TOML file (= SCENARIO)")
    for name, prm in PARAMS.items():
        if prm.flag is None:
            continue
        kw = {"dest": name, "help": _help(name, prm)}
        if prm.kind == "bool":
            kw.update(action="store_const", const=True, default=None)
        elif prm.kind in ("lines", "params", "events"):
            kw.update(action="append", metavar=prm.metavar)
        elif prm.metavar:
            kw["metavar"] = prm.metavar
        group(prm.section).add_argument(prm.flag, **kw)
    return p


def _line(s: str):
    """--trip A-B or A-B:CKT (the older A:B still means A-B)."""
    if s.lower() in ("none", ""):
        return None
    try:
        if "-" not in s and s.count(":") == 1:
            a, b = s.split(":")
            return [int(a), int(b)]
        ab, _, ckt = s.partition(":")
        a, b = ab.split("-")
        return [int(a), int(b)] + ([ckt.strip()] if ckt.strip() else [])
    except ValueError:
        raise UsageError(f"a line is written A-B or A-B:CKT (e.g. 16-17, 7-8:2), got {s!r}") from None


def _from_text(p: Param, s):
    """A value given on the command line, as its field's kind (UsageError names the flag)."""
    if p.kind == "float":
        return number(p.flag, s, **_FRACTION) if p.fraction else number(p.flag, s)
    if p.kind == "int":
        return number(p.flag, s, cast=integer, kind="an integer")
    if p.kind == "bus":
        return None if str(s).lower() == "none" else number(p.flag, s, cast=int, kind="a bus number")
    if p.kind == "lines":
        return [l for l in (_line(x) for x in s) if l is not None]
    if p.kind == "events":
        return [parse_flag(x) for x in s]
    if p.kind == "params":
        out = {}
        for x in s:
            name, eq, text = x.partition("=")
            if not eq or not name.strip():
                raise UsageError(f"--param is written NAME=VALUE (e.g. k_cp=0), got {x!r}")
            out[name.strip()] = _param_text(text)
        return out
    return s


def _param_text(text: str):
    """A --param value: true/false, an integer, a number, else text (agents.plugins converts it
    to the type of the parameter's default)."""
    t = text.strip()
    if t.lower() in ("true", "false"):
        return t.lower() == "true"
    for cast in (int, float):
        try:
            return cast(t)
        except ValueError:
            pass
    return text


def flags_given(args) -> dict[str, str]:
    """{field: flag} of the scenario options given on the command line (not the file's values)."""
    return {name: p.flag for name, p in PARAMS.items()
            if p.flag and getattr(args, name, None) not in (None, [])}


def scenario_from_args(args, path: str | None = None) -> Scenario:
    """The scenario file (``path``, else ``args.scenario_file``, else ``--scenario``; TOML or
    JSON) or the defaults, with the options given on the command line on top."""
    pos, opt = getattr(args, "scenario_file", None), getattr(args, "scenario", None)
    if path is None and pos and opt and pos != opt:
        raise UsageError(f"two scenario files, {pos} and --scenario {opt}: give one")
    path = path or pos or opt
    sc = load_scenario(path) if path else Scenario()
    ch = {}
    for name, p in PARAMS.items():
        v = getattr(args, name, None) if p.flag else None
        if v is not None and v != []:
            ch[name] = _from_text(p, v)
    if "params" in ch:                   # --param on top of the file's [control.params]
        ch["params"] = {**sc.params, **ch["params"]}
    if ch.get("events"):                 # --event: the timeline (replaces the file's)
        _no_shorthand({k: ch[k] for k in SHORTHAND if k in ch}, "--event")
        if not sc.events and any(getattr(sc, k) != getattr(Scenario(), k) for k in ("fault_bus", "trip")):
            raise UsageError("give either the [event] shorthand of the scenario file or --event, not both")
        ch["fault_bus"], ch["trip"] = None, []
    return sc.replace(**ch) if ch else sc
