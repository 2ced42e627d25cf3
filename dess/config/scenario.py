"""Scenario configuration: one dataclass, loaded from TOML, overridable from the CLI.

Defaults are the paper's scenario: a solid three-phase fault at bus 17 at 0.5 s, cleared 0.1 s
later by opening line 16-17, 10 s horizon, cooperative controller on the paper's graph with the
paper's gains, sampled every 2/60 s, |P_s,i| <= 10 % of P_m,i.

Units: times in seconds (``_s``), powers in pu on ``base_mva`` (storage base; default the
100 MVA system base), speeds in rad/s. Controller gains (eq. 15) act on d_omega in rad/s and
give P_s in pu on ``base_mva``: k_p, k_cp in pu/(rad/s); k_i, k_ci in pu/rad.
"""
from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from dess.config.errors import UsageError

CONTROLLERS = ("none", "local", "coop", "pfl", "pss")     # pss: MB-PSS, no storage (detailed model)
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


def check_detailed_options(sc) -> None:
    """UsageError unless machine, exciter and pss name known models (Scenario.validate and the
    detailed plant, which may get a Scenario built without validate)."""
    for what, value, names in (("machine model", sc.machine, MACHINES), ("exciter", sc.exciter, EXCITERS),
                               ("pss", sc.pss, PSS_TYPES)):
        if value not in names:
            raise UsageError(f"unknown {what} {value!r} ({', '.join(names)})")


@dataclass
class Scenario:
    # --- event (perturbations as data with a time) ---
    fault_bus: int | None = 17          # bus of the three-phase fault; None = no fault
    t_fault_s: float = 0.5              # fault inception
    clear_s: float = 0.1                # fault duration: cleared at t_fault_s + clear_s
    trip: list = field(default_factory=lambda: [[16, 17]])   # lines opened at clearing
    fault_r_pu: float = 0.0             # fault impedance (0 + j0 = solid)
    fault_x_pu: float = 0.0
    tf_s: float = 10.0                  # horizon
    # --- control ---
    controller: str = "coop"            # none | local | coop | pfl
    topology: str = "paper"             # graph name in topology/ or a path to a .toml
    Ts_s: float = 2.0 / 60.0            # sample period (zero-order hold)
    limit_frac: float = 0.10            # |P_s,i| <= limit_frac * P_m,i
    k_p: float = 100.0 / (2 * math.pi * 60)    # pu/(rad/s)   eq. (15)
    k_i: float = 3.0                           # pu/rad
    k_cp: float = 30.0 / (2 * math.pi * 60)    # pu/(rad/s)
    k_ci: float = 15.0                         # pu/rad
    alpha: float = 1.0                  # PFL damping gain, pu/(rad/s)
    beta: float = 0.0                   # PFL cancellation parameter (see agents/controllers.py)
    anti_windup: str = "none"           # none (paper: not stated) | clamp (conditional integration)
    integrator: str = "forward"         # discretisation of eq. (15)'s integral: forward | backward
    base_mva: float = 100.0             # storage/controller power base (MVA)
    # --- communication links (agents/links.py); None = not set ---
    links_file: str | None = None       # per-link TOML configuration
    drop: float | None = None           # shorthand: drop probability on every neighbour link
    delay_ms: float | None = None       # shorthand: constant delay on every neighbour link
    jitter_ms: float | None = None
    jitter_dist: str | None = None      # uniform | normal | exponential
    seed: int | None = None
    stale_limit_s: float = 0.5          # a neighbour value older than this leaves the consensus terms
    # --- model ---
    model: str = "classical"            # classical (eqs. 1-4) | detailed (issue 5: sub-transient machines, exciters)
    machine: str = "genrou"             # detailed model: genrou (6th order) | twoaxis
    exciter: str = "sexs"               # detailed model: sexs (static, SimPowerSystems 39-bus) | dc1a | none
    pss: str = "none"                   # detailed model: none | pss4b (MB-PSS) | pss1a; on with any controller
    governor: bool = False              # detailed model: TGOV1 on all machines
    storage_model: str = "terminal"     # terminal (paper, Kirchhoff at the bus) | swing (older)
    D_pu: float = 0.0                   # damping, pu power per pu speed, all machines
    dt_max_s: float = 1.0 / 120.0       # largest RK4 step (s); steps land on events and samples
    v_floor_pu: float = 0.1             # storage current limit below this terminal voltage
    # --- stability criterion and metrics ---
    max_angle_deg: float = 180.0        # unstable once max |delta_i - delta_j| exceeds this
    freq_band_hz: float = 0.05          # stabilisation band around 60 Hz

    # ----------------------------------------------------------------------------------
    @property
    def n_steps(self) -> int:
        return int(round(self.tf_s / self.Ts_s))

    @property
    def t_clear_s(self) -> float:
        return self.t_fault_s + self.clear_s

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["trip"] = [list(map(int, l)) for l in self.trip]
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "Scenario":
        flat = {}
        for k, v in d.items():
            if isinstance(v, dict):          # TOML sections [event], [control], ... are flattened
                flat.update(v)
            else:
                flat[k] = v
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(flat) - names)
        if unknown:
            raise UsageError(f"unknown scenario key(s): {', '.join(unknown)}")
        sc = cls(**flat)
        sc.trip = [list(l) for l in (sc.trip or [])]
        sc.validate()
        return sc

    def replace(self, **changes) -> "Scenario":
        sc = dataclasses.replace(self, **changes)
        sc.validate()
        return sc

    def validate(self) -> "Scenario":
        """Type and range checks that need no case data (bus/line checks: Plant)."""
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if v is None:
                continue
            if f.type in ("float",) or isinstance(v, float):
                try:
                    x = float(v)
                except (TypeError, ValueError):
                    raise UsageError(f"{f.name} must be a number, got {v!r}") from None
                if not math.isfinite(x):
                    raise UsageError(f"{f.name} must be finite, got {v!r}")
                setattr(self, f.name, x)
        if self.controller not in CONTROLLERS:
            raise UsageError(f"unknown controller {self.controller!r} (choose from {', '.join(CONTROLLERS)})")
        if self.model not in MODELS:
            raise UsageError(f"unknown model {self.model!r} (classical or detailed)")
        if self.controller == "pss" and self.model != "detailed":
            raise UsageError("controller 'pss' acts through the excitation system: it needs --model detailed")
        check_detailed_options(self)
        if self.pss != "none" and self.model != "detailed":
            raise UsageError("a PSS acts through the excitation system: it needs --model detailed")
        if not isinstance(self.governor, bool):
            raise UsageError(f"governor must be true or false, got {self.governor!r}")
        if self.storage_model not in STORAGE_MODELS:
            raise UsageError(f"unknown storage model {self.storage_model!r} (terminal or swing)")
        if self.anti_windup not in ANTI_WINDUP:
            raise UsageError(f"unknown anti_windup {self.anti_windup!r} (none or clamp)")
        if self.integrator not in INTEGRATORS:
            raise UsageError(f"unknown integrator {self.integrator!r} (forward or backward)")
        if self.tf_s <= 0:
            raise UsageError(f"horizon tf must be positive, got {self.tf_s}")
        if self.t_fault_s < 0:
            raise UsageError(f"fault time must not be negative, got {self.t_fault_s}")
        if self.fault_bus is not None:
            if self.clear_s <= 0:
                raise UsageError(f"clearing must come after the fault (clear = {self.clear_s} s)")
            if self.t_fault_s >= self.tf_s:
                raise UsageError(f"fault at {self.t_fault_s} s is not inside the horizon {self.tf_s} s")
        if self.fault_r_pu < 0:
            raise UsageError(f"fault resistance must not be negative, got {self.fault_r_pu}")
        if self.Ts_s <= 0 or self.dt_max_s <= 0:
            raise UsageError("sample period and step must be positive")
        samples = self.tf_s / self.Ts_s
        if samples > MAX_SAMPLES:
            raise UsageError(f"tf/Ts = {self.tf_s:g} s / {self.Ts_s:g} s = {samples:,.0f} samples is over the "
                             f"limit of {MAX_SAMPLES:,} (~2.3 GB of memory per million): shorten --tf "
                             f"or lengthen --Ts")
        steps = self.n_steps * max(1, math.ceil(self.Ts_s / self.dt_max_s - 1e-9))
        if steps > MAX_INTEGRATOR_STEPS:
            raise UsageError(f"tf/dt_max = {self.tf_s:g} s / {self.dt_max_s:g} s = {steps:,} integrator steps "
                             f"is over the limit of {MAX_INTEGRATOR_STEPS:,} (248 B each in memory): shorten "
                             f"--tf or raise dt_max_s")
        if self.limit_frac < 0:
            raise UsageError(f"limit_frac must not be negative, got {self.limit_frac}")
        if self.base_mva <= 0:
            raise UsageError(f"base_mva must be positive, got {self.base_mva}")
        for name in ("k_p", "k_i", "k_cp", "k_ci", "alpha"):
            if getattr(self, name) < 0:
                raise UsageError(f"{name} must not be negative, got {getattr(self, name)}")
        if self.drop is not None and not 0 <= self.drop <= 1:
            raise UsageError(f"drop must be a probability in [0, 1], got {self.drop}")
        for name in ("delay_ms", "jitter_ms"):
            if getattr(self, name) is not None and getattr(self, name) < 0:
                raise UsageError(f"{name} must not be negative, got {getattr(self, name)}")
        if self.jitter_dist is not None and self.jitter_dist not in ("uniform", "normal", "exponential"):
            raise UsageError(f"unknown jitter distribution {self.jitter_dist!r} (uniform, normal or exponential)")
        if self.stale_limit_s <= 0:
            raise UsageError(f"stale_limit_s must be positive, got {self.stale_limit_s}")
        if not 0 < self.max_angle_deg <= 360 or self.freq_band_hz <= 0:
            raise UsageError("criterion out of range (0 < max_angle_deg <= 360, freq_band_hz > 0)")
        trips = []
        for l in self.trip or []:
            if not (isinstance(l, (list, tuple)) and len(l) == 2):
                raise UsageError(f"a tripped line is a pair of buses, got {l!r}")
            try:
                trips.append([int(l[0]), int(l[1])])
            except (TypeError, ValueError):
                raise UsageError(f"a tripped line is a pair of buses, got {l!r}") from None
        self.trip = trips
        if self.fault_bus is not None:
            try:
                self.fault_bus = int(self.fault_bus)
            except (TypeError, ValueError):
                raise UsageError(f"fault bus must be a bus number, got {self.fault_bus!r}") from None
        return self


def load_scenario(path: str | Path) -> Scenario:
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as e:
        raise UsageError(f"cannot read scenario file {p}: {e.strerror or e}") from None
    try:
        d = tomllib.loads(raw.decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise UsageError(f"scenario file {p} is not valid TOML: {e}") from None
    return Scenario.from_dict(d)


# ---------------------------------------------------------------------------------- CLI
def _line(s: str):
    if s.lower() in ("none", ""):
        return None
    try:
        a, b = s.replace(":", "-").split("-")
        return [int(a), int(b)]
    except ValueError:
        raise UsageError(f"a line is written A-B (e.g. 16-17), got {s!r}") from None


def add_scenario_arguments(p, scenario_option: bool = True):
    """Options shared by simulate, cct, eig, paper, run. Unset options keep the file/default."""
    g = p.add_argument_group("scenario (defaults: the paper's)")
    if scenario_option:
        g.add_argument("--scenario", metavar="FILE", help="scenario TOML file")
    g.add_argument("--controller", help="none | local | pfl | coop | pss (MB-PSS, no storage; --model detailed) (default coop)")
    g.add_argument("--topology", help="graph name (paper, paper-connected, ring, complete, none) or .toml path")
    g.add_argument("--fault-bus", help="faulted bus (default 17); 'none' for no fault")
    g.add_argument("--trip", action="append", metavar="A-B", help="line opened at clearing (default 16-17; repeatable; 'none')")
    g.add_argument("--t-fault", type=str, metavar="S", help="fault inception time, s (default 0.5)")
    g.add_argument("--clear", type=str, metavar="S", help="fault duration until clearing, s (default 0.1)")
    g.add_argument("--tf", type=str, metavar="S", help="horizon, s (default 10)")
    g.add_argument("--fault-r", dest="fault_r", type=str, metavar="PU", help="fault resistance, pu (default 0: solid)")
    g.add_argument("--fault-x", dest="fault_x", type=str, metavar="PU", help="fault reactance, pu (default 0: solid)")
    g.add_argument("--Ts", type=str, metavar="S", help="sample period, s (default 2/60)")
    g.add_argument("--limit-frac", type=str, help="storage limit as a fraction of P_m (default 0.1)")
    for name in ("k_p", "k_i", "k_cp", "k_ci", "alpha", "beta"):
        g.add_argument("--" + name.replace("_", "-"), dest=name, type=str, help=f"gain {name}")
    g.add_argument("--storage-model", help="terminal (paper) | swing (older approximation)")
    g.add_argument("--model", help="classical (default) | detailed")
    g.add_argument("--machine", help="detailed model: genrou (default) | twoaxis")
    g.add_argument("--exciter", help="detailed model: sexs (static, default) | dc1a | none")
    g.add_argument("--pss", help="detailed model: none (default) | pss4b (MB-PSS) | pss1a; combines with any controller")
    g.add_argument("--governor", action="store_const", const=True, default=None,
                   help="detailed model: TGOV1 governors on all machines (default off)")
    g.add_argument("--anti-windup", help="none | clamp")
    g.add_argument("--integrator", help="discretisation of the PI integral: forward (default) | backward")
    g.add_argument("--D", dest="D_pu", type=str, help="machine damping, pu/pu (default 0)")
    g.add_argument("--base-mva", type=str, help="storage power base, MVA (default 100)")
    g.add_argument("--max-angle-deg", type=str, help="instability threshold on angle spread (default 180)")
    g = p.add_argument_group("communication links (default: ideal)")
    g.add_argument("--links", dest="links_file", metavar="FILE", help="per-link impairments (TOML)")
    g.add_argument("--drop", type=str, metavar="P", help="drop probability on every neighbour link")
    g.add_argument("--delay-ms", type=str, metavar="D", help="constant delay on every neighbour link, ms")
    g.add_argument("--jitter-ms", type=str, metavar="J", help="jitter on every neighbour link, ms")
    g.add_argument("--jitter-dist", help="uniform | normal | exponential")
    g.add_argument("--seed", type=str, metavar="N", help="impairment random seed")
    g.add_argument("--stale-limit-s", type=str, metavar="S", help="drop neighbour values older than this (default 0.5)")
    return p


def _num(name, s):
    try:
        v = float(s)
    except (TypeError, ValueError):
        raise UsageError(f"--{name} must be a number, got {s!r}") from None
    if not math.isfinite(v):
        raise UsageError(f"--{name} must be finite, got {s!r}")
    return v


def scenario_from_args(args, path: str | None = None) -> Scenario:
    path = path or getattr(args, "scenario", None)
    sc = load_scenario(path) if path else Scenario()
    ch = {}
    for opt, field_ in (("controller", "controller"), ("topology", "topology"),
                        ("storage_model", "storage_model"), ("anti_windup", "anti_windup"),
                        ("integrator", "integrator"), ("model", "model"), ("links_file", "links_file"),
                        ("machine", "machine"), ("exciter", "exciter"), ("pss", "pss"),
                        ("jitter_dist", "jitter_dist")):
        v = getattr(args, opt, None)
        if v is not None:
            ch[field_] = v
    if getattr(args, "governor", None):
        ch["governor"] = True
    fb = getattr(args, "fault_bus", None)
    if fb is not None:
        if str(fb).lower() == "none":
            ch["fault_bus"] = None
        else:
            try:
                ch["fault_bus"] = int(fb)
            except ValueError:
                raise UsageError(f"--fault-bus must be a bus number, got {fb!r}") from None
    if getattr(args, "trip", None):
        ch["trip"] = [l for l in (_line(s) for s in args.trip) if l is not None]
    for opt, field_ in (("t_fault", "t_fault_s"), ("clear", "clear_s"), ("tf", "tf_s"), ("Ts", "Ts_s"),
                        ("fault_r", "fault_r_pu"), ("fault_x", "fault_x_pu"),
                        ("limit_frac", "limit_frac"), ("k_p", "k_p"), ("k_i", "k_i"), ("k_cp", "k_cp"),
                        ("k_ci", "k_ci"), ("alpha", "alpha"), ("beta", "beta"), ("D_pu", "D_pu"),
                        ("base_mva", "base_mva"), ("max_angle_deg", "max_angle_deg"), ("drop", "drop"),
                        ("delay_ms", "delay_ms"), ("jitter_ms", "jitter_ms"), ("stale_limit_s", "stale_limit_s")):
        v = getattr(args, opt, None)
        if v is not None:
            ch[field_] = _num(opt.replace("_", "-"), v)
    seed = getattr(args, "seed", None)
    if seed is not None:
        try:
            ch["seed"] = int(seed)
        except ValueError:
            raise UsageError(f"--seed must be an integer, got {seed!r}") from None
    return sc.replace(**ch) if ch else sc
