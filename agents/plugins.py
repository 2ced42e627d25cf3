"""Controller plug-ins: the registry, the loader and the parameter check (docs/controllers.md).

A controller is a class ``C(agent_id, Ts, **params)`` with ``step(own, neighbours) -> float``
(the unsaturated command, pu on the storage base) and optionally ``uses_neighbours = True`` and
``linear(n_neighbours) -> dict``. Its parameters and their defaults are the keyword parameters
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
LINEAR_KEYS = ("d_omega", "d_delta", "P_e", "nb_d_omega", "nb_d_delta", "nb_P_e")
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
        return callable(getattr(self.cls, "linear", None))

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
        elif q.name in fields:
            out[q.name] = getattr(sc, q.name)
        elif q.required:
            raise UsageError(f"controller {p.spec!r}: parameter {q.name} has no default: give --param {q.name}=VALUE")
        else:
            out[q.name] = q.default
    return out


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
def linear_gains(sc, agent_id: int, n_neighbours: int) -> dict:
    """The controller's ``linear(n_neighbours)`` gains of agent ``agent_id`` (keys LINEAR_KEYS,
    missing = 0). UsageError (one line) if the law has no linear form."""
    p = resolve(sc.controller)
    if not p.has_linear:
        raise UsageError(f"controller {p.spec!r} has no linear form (define linear(n_neighbours) on "
                         f"{p.cls.__name__}; docs/controllers.md): no linear analysis")
    ctrl = build(sc, agent_id)
    try:
        g = ctrl.linear(n_neighbours)
    except Exception as e:
        raise UsageError(f"controller {p.spec!r}: linear({n_neighbours}) failed: {type(e).__name__}: {e}") from None
    if not isinstance(g, dict):
        raise UsageError(f"controller {p.spec!r}: linear() must return a dict of gains, got {type(g).__name__}")
    bad = sorted(set(g) - set(LINEAR_KEYS))
    if bad:
        raise UsageError(f"controller {p.spec!r}: linear() returned unknown gain {bad[0]!r} "
                         f"({', '.join(LINEAR_KEYS)})")
    out = {}
    for k in LINEAR_KEYS:
        v = g.get(k, 0.0)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise UsageError(f"controller {p.spec!r}: linear() gain {k} must be a finite number, got {v!r}")
        out[k] = float(v)
    return out
