"""Controller plug-ins: the registry, the loader and the parameter check (docs/controllers.md).

A controller is a class ``C(agent_id, Ts, **params)`` with ``step(own, neighbours) -> float``
(the unsaturated command, pu on the storage base) and optionally ``uses_neighbours = True`` and
``linear_form(n_neighbours) -> (A, B, C, D)`` (agents.linear; derived from step() when absent). Its parameters and their defaults are the keyword parameters
of ``__init__`` after ``agent_id`` and ``Ts``. It imports nothing of dess.

A scenario's ``controller`` names one, resolved in this order:

* a built-in (agents.controllers.BUILTINS: none, local, coop, pfl, pss);
* ``module:Class`` (the module importable from ``PYTHONPATH``);
* a name registered by an installed package under the entry-point group ``dess.controllers``
  (``[project.entry-points."dess.controllers"] mylaw = "mypkg.laws:MyLaw"``).

Every failure is a :class:`UsageError` of one line, raised before anything starts.
"""
from __future__ import annotations

import hashlib
import importlib
import inspect
import math
from dataclasses import dataclass
from pathlib import Path

from dess.config.errors import UsageError

GROUP = "dess.controllers"
_REQUIRED = inspect.Parameter.empty


@dataclass(frozen=True)
class Parameter:
    name: str
    default: object          # inspect.Parameter.empty: required (no default)

    @property
    def required(self) -> bool:
        return self.default is _REQUIRED

    def as_dict(self) -> dict:
        return {"name": self.name, "default": None if self.required else self.default,
                "required": self.required, "type": _type_name(self.default)}


@dataclass(frozen=True)
class Plugin:
    spec: str                           # as the scenario names it
    cls: type
    origin: str                         # "builtin" | "module" | "entry point <dist>"
    parameters: tuple[Parameter, ...]
    source: str | None                  # the class's source file
    sha256: str | None                  # of that file's bytes

    @property
    def builtin(self) -> bool:
        return self.origin == "builtin"

    @property
    def uses_neighbours(self) -> bool:
        return bool(getattr(self.cls, "uses_neighbours", False))

    @property
    def has_linear(self) -> bool:
        """Every law has a linear form: declared, or derived from its step() (linear_law)."""
        return True

    @property
    def declares_linear(self) -> bool:
        return callable(getattr(self.cls, "linear_form", None)) or callable(getattr(self.cls, "linear", None))

    def parameter(self, name: str) -> Parameter | None:
        return next((p for p in self.parameters if p.name == name), None)


def _type_name(default) -> str:
    if default is _REQUIRED or default is None:
        return "any"
    return {bool: "bool", int: "int", float: "float", str: "str"}.get(type(default), type(default).__name__)


def _source(cls) -> tuple[str | None, str | None]:
    try:
        path = inspect.getsourcefile(cls)
    except TypeError:
        return None, None
    if not path:
        return None, None
    try:
        return path, hashlib.sha256(Path(path).read_bytes()).hexdigest()
    except OSError:
        return path, None


def _parameters(spec: str, cls) -> tuple[Parameter, ...]:
    try:
        sig = inspect.signature(cls.__init__)
    except (TypeError, ValueError):
        raise UsageError(f"controller {spec!r}: cannot read the signature of its __init__") from None
    ps = [p for p in sig.parameters.values() if p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)]
    if ps and ps[0].name == "self":
        ps = ps[1:]
    if len(ps) < 2 or any(p.kind == p.KEYWORD_ONLY for p in ps[:2]):
        raise UsageError(f"controller {spec!r}: __init__ must take (agent_id, Ts, **parameters)")
    return tuple(Parameter(p.name, p.default) for p in ps[2:])


def _check_class(spec: str, cls) -> None:
    if not inspect.isclass(cls):
        raise UsageError(f"controller {spec!r} is not a class")
    step = getattr(cls, "step", None)
    if not callable(step):
        raise UsageError(f"controller {spec!r}: class {cls.__name__} has no step(own, neighbours) method")
    try:
        inspect.signature(step).bind(None, {}, {})
    except TypeError:
        raise UsageError(f"controller {spec!r}: {cls.__name__}.step must take (self, own, neighbours)") from None
    except ValueError:
        pass


def _entry_points() -> dict:
    from importlib.metadata import entry_points
    try:
        return {ep.name: ep for ep in entry_points(group=GROUP)}
    except Exception:           # a broken installed distribution must not stop the built-ins
        return {}


def _import_class(spec: str):
    mod_name, _, cls_name = spec.partition(":")
    if not mod_name or not cls_name:
        raise UsageError(f"controller {spec!r}: write module:Class")
    try:
        mod = importlib.import_module(mod_name)
    except ModuleNotFoundError as e:
        if e.name and (mod_name == e.name or mod_name.startswith(e.name + ".")):
            raise UsageError(f"controller {spec!r}: no module named {e.name!r} (is it on PYTHONPATH?)") from None
        raise UsageError(f"controller {spec!r}: importing {mod_name} failed: {e}") from None
    except Exception as e:
        raise UsageError(f"controller {spec!r}: importing {mod_name} failed: {type(e).__name__}: {e}") from None
    obj = mod
    for part in cls_name.split("."):
        obj = getattr(obj, part, None)
        if obj is None:
            raise UsageError(f"controller {spec!r}: module {mod_name} has no {cls_name!r}")
    return obj


_CACHE: dict[str, Plugin] = {}


def resolve(spec: str) -> Plugin:
    """The plug-in a scenario's ``controller`` names (cached per spec)."""
    p = _CACHE.get(spec)
    if p is not None:
        return p
    from agents.controllers import BUILTINS
    if spec in BUILTINS:
        cls, origin = BUILTINS[spec], "builtin"
    elif ":" in spec:
        cls, origin = _import_class(spec), "module"
    else:
        ep = _entry_points().get(spec)
        if ep is None:
            raise UsageError(f"unknown controller {spec!r} ({', '.join(BUILTINS)}, module:Class, or a name "
                             f"registered under {GROUP}; `dess controllers` lists them)")
        try:
            cls = ep.load()
        except Exception as e:
            raise UsageError(f"controller {spec!r} (entry point {ep.value}): loading failed: "
                             f"{type(e).__name__}: {e}") from None
        origin = f"entry point {ep.value}"
    _check_class(spec, cls)
    src, sha = _source(cls)
    p = Plugin(spec, cls, origin, _parameters(spec, cls), src, sha)
    _CACHE[spec] = p
    return p


def available() -> list[Plugin]:
    """Every controller that can be named: the built-ins, then the registered ones."""
    from agents.controllers import BUILTINS
    out = [resolve(n) for n in BUILTINS]
    for name in sorted(_entry_points()):
        if name not in BUILTINS:
            try:
                out.append(resolve(name))
            except UsageError:
                continue
    return out


# ------------------------------------------------------------------------------ parameters
def _value(spec: str, prm: Parameter, v):
    """v as the parameter's type (from its default), or a one-line UsageError."""
    d = prm.default
    bad = UsageError(f"controller {spec!r}: parameter {prm.name} must be {_type_name(d)}, got {v!r}")
    if isinstance(v, (dict, list, tuple)):
        raise bad
    if d is _REQUIRED or d is None:
        if isinstance(v, float) and not math.isfinite(v):
            raise bad
        return v
    if isinstance(d, bool):
        if isinstance(v, bool):
            return v
        raise bad
    if isinstance(d, (int, float)):
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise bad
        if isinstance(d, int) and not (isinstance(v, int) or float(v).is_integer()):
            raise bad
        v = type(d)(v)
        if isinstance(v, float) and not math.isfinite(v):
            raise bad
        return v
    if isinstance(d, str):
        if not isinstance(v, str):
            raise bad
        return v
    return v


def effective_params(sc, plugin: Plugin | None = None) -> dict:
    """The parameters the controller is built with: ``sc.params`` (``--param``, [control.params]),
    else - for a built-in - the scenario field of the same name, else the class default.
    UsageError on a parameter the class does not take, a bad value or a missing required one."""
    p = plugin or resolve(sc.controller)
    given = dict(getattr(sc, "params", None) or {})
    names = [q.name for q in p.parameters]
    unknown = sorted(set(given) - set(names))
    if unknown:
        takes = ", ".join(names) if names else "no parameters"
        raise UsageError(f"controller {p.spec!r} takes no parameter {unknown[0]!r} (it takes {takes})")
    fields = getattr(p.cls, "scenario_fields", ()) if p.builtin else ()
    out = {}
    for q in p.parameters:
        if q.name in given:
            out[q.name] = _value(p.spec, q, given[q.name])
            if q.name in fields:          # a built-in's scenario field: its declared range too
                from dess.config.scenario import check_field
                out[q.name] = check_field(q.name, out[q.name])
        elif q.name in fields:
            out[q.name] = getattr(sc, q.name)
        elif q.required:
            raise UsageError(f"controller {p.spec!r}: parameter {q.name} has no default: give --param {q.name}=VALUE")
        else:
            out[q.name] = q.default
    return out


def check_gain_flags(sc, given: dict, controllers=None) -> None:
    """A built-in law's gain given as its scenario flag (``given``: {field: flag}, e.g. k_cp: --k-cp)
    is refused, as ``--param`` is, when no law of ``controllers`` (default: the scenario's) takes
    it: UsageError with one line naming the flag."""
    from agents.controllers import BUILTINS
    gains = {f for c in BUILTINS.values() for f in getattr(c, "scenario_fields", ())}
    plugins = [resolve(c) for c in (controllers or [sc.controller])]
    for name, flag in given.items():
        if name not in gains or any(p.builtin and name in p.cls.scenario_fields for p in plugins):
            continue
        p = plugins[0]
        if len(plugins) > 1:
            raise UsageError(f"{flag} is a gain of none of the controllers {', '.join(q.spec for q in plugins)}")
        if p.parameter(name) is not None:
            raise UsageError(f"controller {p.spec!r}: {flag} sets a built-in law's {name}; give it to this "
                             f"law as --param {name}=VALUE")
        takes = ", ".join(q.name for q in p.parameters) or "no parameters"
        raise UsageError(f"controller {p.spec!r} takes no parameter {name!r} (given as {flag}; it takes {takes})")


def build(sc, agent_id: int):
    """A fresh controller instance for agent ``agent_id`` (UsageError with one line if
    ``__init__`` refuses its parameters)."""
    p = resolve(sc.controller)
    kw = effective_params(sc, p)
    try:
        return p.cls(agent_id, sc.Ts_s, **kw)
    except Exception as e:
        raise UsageError(f"controller {p.spec!r}: {p.cls.__name__}({agent_id}, Ts, ...) failed: "
                         f"{type(e).__name__}: {e}") from None


def make_controller(sc, agent_id: int = 1):
    """Controller for scenario ``sc`` (one instance per agent): a built-in or a plug-in."""
    return build(sc, agent_id)


def uses_neighbours(name: str) -> bool:
    return resolve(name).uses_neighbours


def check(sc) -> Plugin:
    """Everything that can be known before a run starts: the class loads, has step, takes the
    parameters and accepts them (one instance is built)."""
    p = resolve(sc.controller)
    build(sc, 1)
    return p


def describe(sc) -> dict:
    """Spec, origin, effective parameters and source hash: what labels a plug-in's outputs."""
    p = resolve(sc.controller)
    return {"spec": p.spec, "origin": p.origin, "params": effective_params(sc, p),
            "source_file": p.source, "source_sha256": p.sha256,
            "uses_neighbours": p.uses_neighbours, "linear": p.has_linear}


def label(sc) -> str:
    """One short label: the spec, with the parameters given and a short source hash for a plug-in."""
    p = resolve(sc.controller)
    if p.builtin and not getattr(sc, "params", None):
        return p.spec
    given = sc.params or {}
    args = ", ".join(f"{k}={given[k]!r}" for k in sorted(given))
    tail = "" if p.builtin or not p.sha256 else f" [{p.sha256[:12]}]"
    return f"{p.spec}{f'({args})' if args else ''}{tail}"


def plugin_info(sc) -> dict | None:
    """describe(sc) for a plug-in or for a built-in given --param; None for a plain built-in (its
    outputs carry the scenario's gain fields, as before)."""
    p = resolve(sc.controller)
    if p.builtin and not getattr(sc, "params", None):
        return None
    return describe(sc)


# ------------------------------------------------------------------------------ linear form
MAX_DERIVED_ORDER = 12        # states a law's derived form may have (its memory in samples)
CHECK_SAMPLES = 60            # samples of step()'s response every form is checked on (2 s at Ts = 2/60)


def _declared(p: Plugin, law, n: int, Ts: float):
    """The LinearLaw a law declares (linear_form, or the older gain dict linear()), or None."""
    from agents.linear import GAIN_KEYS, from_gains, from_matrices
    m = 3 * (1 + n)
    if callable(getattr(law, "linear_form", None)):
        try:
            A, B, C, D = law.linear_form(n)
            return from_matrices(A, B, C, D, m, Ts)
        except Exception as e:
            raise UsageError(f"controller {p.spec!r}: linear_form({n}) must give (A, B, C, D) over {m} inputs "
                             f"(docs/controllers.md): {type(e).__name__}: {e}") from None
    if callable(getattr(law, "linear", None)):
        try:
            g = law.linear(n)
        except Exception as e:
            raise UsageError(f"controller {p.spec!r}: linear({n}) failed: {type(e).__name__}: {e}") from None
        if not isinstance(g, dict):
            raise UsageError(f"controller {p.spec!r}: linear() must return a dict of gains, got {type(g).__name__}")
        bad = sorted(set(g) - set(GAIN_KEYS))
        if bad:
            raise UsageError(f"controller {p.spec!r}: linear() returned unknown gain {bad[0]!r} "
                             f"({', '.join(GAIN_KEYS)})")
        for k, v in g.items():
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise UsageError(f"controller {p.spec!r}: linear() gain {k} must be a finite number, got {v!r}")
        return from_gains({k: float(v) for k, v in g.items()}, n, Ts)
    return None


def linear_law(sc, agent_id: int, neighbour_ids=(), P_m: dict | None = None, check: bool = True):
    """The discrete-time linear form (agents.linear.LinearLaw) of agent ``agent_id``'s law with the
    parameters that run (effective_params), over its own and its neighbours' measurements.

    A declared form is checked against the finite-difference linearisation of the law's own
    ``step()`` at the operating point (d_omega = 0, P_e = P_m = ``P_m[id]`` storage pu, default 1);
    a law that declares none gets the minimal realisation of that linearisation. UsageError (one
    line) when they disagree, when step() fails, or when the law's memory is too long to derive."""
    from agents.linear import disagreement, input_names, realise, step_markov
    p = resolve(sc.controller)
    nb = tuple(int(j) for j in neighbour_ids) if p.uses_neighbours else ()
    n = len(nb)
    pm = P_m or {}
    y0 = [0.0, pm.get(agent_id, 1.0), pm.get(agent_id, 1.0)]
    for j in nb:
        y0 += [0.0, pm.get(j, 1.0), pm.get(j, 1.0)]
    declared = _declared(p, build(sc, agent_id), n, sc.Ts_s)
    if declared is not None and not check:
        return declared
    N = max(CHECK_SAMPLES, 2 * (declared.n_states if declared is not None else 0) + 4)
    try:
        H = step_markov(lambda: build(sc, agent_id), y0, n, sc.Ts_s, N, sc.limit_frac, agent_id, nb)
    except UsageError:
        raise
    except Exception as e:
        raise UsageError(f"controller {p.spec!r}: step() failed while it was linearised: "
                         f"{type(e).__name__}: {e}") from None
    if declared is not None:
        err, k, c = disagreement(declared, H)
        if err > 1e-6:
            raise UsageError(f"controller {p.spec!r}: its declared linear form disagrees with its step() "
                             f"(agent {agent_id}, sample {k}, input {input_names(n)[c]}: relative difference "
                             f"{err:.2g}); fix the form or drop it to have it derived")
        return declared
    try:
        law = realise(H[:2 * MAX_DERIVED_ORDER + 2], sc.Ts_s)
    except ValueError as e:
        raise UsageError(f"controller {p.spec!r}: no linear form can be derived from step() ({e}); "
                         "declare linear_form(n_neighbours) (docs/controllers.md)") from None
    err, k, c = disagreement(law, H)        # the samples after those it was realised from
    if err > 1e-6:
        raise UsageError(f"controller {p.spec!r}: no linear form can be derived from step() (its response "
                         f"at sample {k} to input {input_names(n)[c]} is not that of a linear law with at most "
                         f"{MAX_DERIVED_ORDER} states); declare linear_form(n_neighbours) (docs/controllers.md)")
    return law


def linear_origin(sc) -> str:
    """Where the analysed form comes from: "declared", "gains" (linear()) or "step()" (derived)."""
    p = resolve(sc.controller)
    law = _declared(p, build(sc, 1), 0, sc.Ts_s)
    return "step()" if law is None else law.origin
