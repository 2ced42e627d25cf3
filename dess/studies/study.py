"""Parameter studies (``dess study FILE``): a base scenario, axes whose cartesian product gives
the points, and what to compute at each point (CCT, the simulation's summary metrics, the
eigenvalues), on any executor (dess.studies.executors).

The study file (TOML; the format, outputs and resuming for users: docs/studies.md)::

    [base]            # any scenario field, by its name in dess.config.scenario.Scenario
    model = "classical"
    [axes]            # cartesian product of the listed values (first axis varies slowest)
    controller = ["pfl", "coop"]
    anti_windup = ["none", "clamp"]
    # "events.N.KEY" or "events.NAME.KEY": a field of the base's N-th [[base.events]] (from 1), or
    # of the one with name = NAME (e.g. "events.reclose.after_clear_s" = [0.3, 0.5])
    [compute]
    what = ["cct"]    # cct | simulate | eig (or a list of them): the CCT search; the run at the
                      # point's clearing time (its summary: stable, stabilization_time_s, ...);
                      # the linearisation (sampled_spectral_radius, closed_max_real, ...)
    tol = 1e-3        # CCT resolution, s
    t_max = 1.0       # top of the CCT search, s

Resumable: each finished point is written at once (atomically) to ``OUT/points/<key>.json``,
where the key hashes the point's whole scenario, the compute options and the code version (a
hash of the model, controller and study sources). A point whose file exists is not computed
again; Ctrl-C loses nothing finished; an unreadable point file is said and computed again.
"""
from __future__ import annotations

import hashlib
import itertools
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

from dess.config.errors import UsageError
from dess.config.numbers import fraction
from dess.config.events import field_path, with_event_field
from dess.config.files import atomic_write_json, atomic_write_text, to_json
from dess.config.scenario import PARAMS, Scenario

WHAT = ("cct", "simulate", "eig")
_COMPUTE_KEYS = {"what", "tol", "t_max"}
# the sources a result depends on (the code version of a cached point)
_SOURCES = ("dess/config", "dess/studies", "plant_server", "agents", "topology")


@dataclass
class Compute:
    what: tuple = ("cct",)
    tol: float = 1e-3
    t_max: float = 1.0

    def __post_init__(self):
        # as dess cct --tol (dess.studies.experiments.cct): refused before any point is computed
        # or any output written (a study's [compute], screen's --tol / --t-max)
        if "cct" in self.what and self.tol >= self.t_max:
            raise UsageError(f"the CCT resolution tol {self.tol:g} s is not below the search limit t_max "
                             f"{self.t_max:g} s: give a finer tol")

    def to_dict(self) -> dict:
        return {"what": list(self.what), "tol": self.tol, "t_max": self.t_max}


@dataclass
class Study:
    name: str
    base: Scenario
    axes: dict = field(default_factory=dict)        # field name -> list of values
    compute: Compute = field(default_factory=Compute)
    base_fields: dict = field(default_factory=dict)  # the fields [base] sets (the rest are defaults)
    path: str = ""                                   # the file it was read from


# ------------------------------------------------------------------------------ the file
STORAGE_AXIS = "storage."       # an axis over one key of the [storage] table: storage.energy_mwh, ...


def _storage_key(name: str) -> str | None:
    """The [storage] key of an axis named storage.KEY (dess.config.storage), else None."""
    from dess.config.storage import SECTION_KEYS
    key = name[len(STORAGE_AXIS):] if name.startswith(STORAGE_AXIS) else None
    return key if key in SECTION_KEYS and key != "units" else None


def _typed(name: str, v, where: str):
    """``v`` of the kind field ``name`` declares (TOML types; no text for a number), else one line."""
    if _storage_key(name):
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise UsageError(f"{where}: {name} must be a number, got {v!r}")
        return float(v)
    p = PARAMS[name]
    bad = None
    if p.optional and v is None:
        return v
    if p.kind in ("float",):
        if p.fraction and isinstance(v, str):          # "2/60", as --Ts takes it
            try:
                v = fraction(v)
            except ValueError:
                raise UsageError(f"{where}: {name} must be a number or a fraction P/Q, got {v!r}") from None
        bad = isinstance(v, bool) or not isinstance(v, (int, float))
    elif p.kind in ("int", "bus"):
        bad = isinstance(v, bool) or not isinstance(v, int)
    elif p.kind == "bool":
        bad = not isinstance(v, bool)
    elif p.kind == "lines":
        bad = not isinstance(v, list)
    elif p.kind in ("params", "storage"):
        bad = not isinstance(v, dict)
    elif p.kind == "events":                # a timeline: checked by Scenario.from_dict
        bad = not (isinstance(v, list) and all(isinstance(e, dict) for e in v))
    else:
        bad = not isinstance(v, str)
    if bad:
        want = {"float": "a number", "int": "an integer", "bus": "a bus number", "bool": "true or false",
                "lines": "a list of [A, B] pairs", "params": "a table",
                "events": "a list of event tables"}.get(p.kind, "text")
        raise UsageError(f"{where}: {name} must be {want}, got {v!r}")
    return v


def parse_study(d: dict, name: str = "study") -> Study:
    """A study from its TOML document; every point's scenario is checked before any work."""
    unknown = sorted(set(d) - {"base", "axes", "compute"})
    if unknown:
        raise UsageError(f"study {name}: unknown section(s) {', '.join(unknown)} (base, axes, compute)")
    base_d = d.get("base", {})
    if not isinstance(base_d, dict):
        raise UsageError(f"study {name}: [base] must be a table of scenario fields")
    for k, v in base_d.items():
        if k not in PARAMS:
            raise UsageError(f"study {name}: unknown scenario field {k!r} in [base]")
        _typed(k, v, f"study {name} [base]")
    base = Scenario.from_dict(base_d)
    axes_d = d.get("axes", {})
    if not isinstance(axes_d, dict):
        raise UsageError(f"study {name}: [axes] must be a table of field = [values]")
    axes = {}
    for k, vals in axes_d.items():
        if k.startswith("events.") and isinstance(vals, list) and vals:
            if k.count(".") == 2:
                field_path(base, k)          # events.N.KEY / events.NAME.KEY: the base has that event
            axes[k] = [_event_axis_value(k, v, f"study {name} axis {k}") for v in vals]
            continue
        if k not in PARAMS and not _storage_key(k):
            raise UsageError(f"study {name}: unknown scenario field {k!r} in [axes] (a [storage] key: "
                             f"storage.KEY)")
        if not isinstance(vals, list):
            raise UsageError(f"study {name}: axis {k} must be a list of values, got {vals!r}")
        if not vals:
            raise UsageError(f"study {name}: axis {k} is empty")
        axes[k] = [_typed(k, v, f"study {name} axis {k}") for v in vals]
    c = d.get("compute", {})
    if not isinstance(c, dict):
        raise UsageError(f"study {name}: [compute] must be a table")
    bad = sorted(set(c) - _COMPUTE_KEYS)
    if bad:
        raise UsageError(f"study {name}: unknown [compute] key(s) {', '.join(bad)} (what, tol, t_max)")
    what = c.get("what", ["cct"])
    what = [what] if isinstance(what, str) else what
    if not isinstance(what, list) or not what or any(w not in WHAT for w in what):
        raise UsageError(f"study {name}: [compute] what must be cct, simulate or eig (or a list), got {what!r}")
    opts = {}
    for k, dflt in (("tol", 1e-3), ("t_max", 1.0)):
        v = c.get(k, dflt)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
            raise UsageError(f"study {name}: [compute] {k} must be a positive number, got {v!r}")
        opts[k] = float(v)
    n = math.prod(len(v) for v in axes.values())
    if n > MAX_POINTS:              # each point is validated up front: 10^12 of them never end
        from dess.config.numbers import count_text
        raise UsageError(f"study {name}: {count_text(n)} points ("
                         + " x ".join(f"{k} {len(v)}" for k, v in axes.items())
                         + f"); at most {MAX_POINTS:,}: split it into studies")
    return Study(name, base, axes, Compute(tuple(dict.fromkeys(what)), **opts), dict(base_d))


MAX_POINTS = 100_000    # a study's points (the paper-choices study has 768)


def _event_axis_value(axis: str, v, where: str):
    """An event axis's value: ``events.NAME`` takes whole event tables (each with its own
    ``name``: the point's label), ``events.NAME.KEY`` a number or text for that key."""
    whole = axis.count(".") == 1
    if whole and not (isinstance(v, dict) and isinstance(v.get("name"), str) and v["name"]):
        raise UsageError(f"{where}: each value is an event table with a name (its label), got {v!r}")
    if not whole and (isinstance(v, (bool, dict, list)) or not isinstance(v, (int, float, str))):
        raise UsageError(f"{where}: each value is a number or text, got {v!r}")
    return v


def _with_event_axis(sc, axis: str, v):
    """``sc`` with its event named in ``axis`` replaced (``events.NAME``) or one key of it set
    (``events.NAME.KEY``: dess.config.events.with_event_field)."""
    from dess.config.events import with_event_field
    if axis.count(".") != 1:
        return with_event_field(sc, axis, v)
    ref = axis.split(".", 1)[1]
    n = next((n for n, d in enumerate(sc.events) if d.get("name") == ref), None)
    if n is None:
        raise UsageError(f"axis {axis}: the base has no event named {ref!r} (give it name = \"{ref}\")")
    evs = [dict(d) for d in sc.events]
    evs[n] = dict(v)
    return sc.replace(events=evs)


def load_study(path) -> Study:
    p = Path(path)
    from dess.config.files import read_toml
    d = read_toml(p, "study file")
    st = parse_study(d, p.stem)
    st.path = str(p)
    return st


def points(study: Study) -> list[tuple[dict, Scenario]]:
    """(axis values, scenario) per point of the cartesian product, each scenario validated and
    checked against the case; the base's --param values stay with the base's controller."""
    from plant_server.case import case_for, check_event
    names = list(study.axes)
    out = []
    for combo in itertools.product(*(study.axes[n] for n in names)):
        ch = dict(zip(names, combo))
        ev = {k: ch.pop(k) for k in list(ch) if k.startswith("events.")}
        if "controller" in ch and "params" not in ch and ch["controller"] != study.base.controller:
            ch["params"] = {}
        labels = {k: (v["name"] if isinstance(v, dict) else v) for k, v in zip(names, combo)}
        dev = {_storage_key(n): ch.pop(n) for n in list(ch) if _storage_key(n)}
        if dev:
            ch["storage"] = {**study.base.storage, **dev}
        try:
            sc = study.base.replace(**ch)
            for k, v in ev.items():
                sc = _with_event_axis(sc, k, v)
        except UsageError as e:
            raise UsageError(f"study {study.name}, point {_label(labels)}: {e}") from None
        check_event(case_for(sc), sc)
        if ev:                          # an attack's link is checked against the graph
            from dess.runtime.links_config import links_for_scenario
            from topology.for_case import graph_for
            links_for_scenario(sc, graph_for(sc))
        out.append((labels, sc))
    return out


def _label(values: dict) -> str:
    return ", ".join(f"{k}={_text(v)}" for k, v in values.items())


def _text(v) -> str:
    if isinstance(v, list) and all(isinstance(x, list) for x in v):
        return ",".join("-".join(map(str, x)) for x in v) or "none"
    return str(v)


# ------------------------------------------------------------------------------ one point
_CODE_VERSION: str | None = None


def code_version() -> str:
    """A hash of the sources a result depends on (the model, the controllers, the studies)."""
    global _CODE_VERSION
    if _CODE_VERSION is None:
        root = Path(__file__).resolve().parents[2]
        h = hashlib.sha256()
        for d in _SOURCES:
            for f in sorted((root / d).rglob("*")):
                # not dess/studies/shipped (the study files: a link in a checkout, a copy in a wheel)
                if f.suffix in (".py", ".csv", ".toml") and "__pycache__" not in f.parts and "shipped" not in f.parts:
                    h.update(str(f.relative_to(root)).encode())
                    h.update(f.read_bytes())
        _CODE_VERSION = h.hexdigest()[:16]
    return _CODE_VERSION


def point_key(sc: Scenario, compute: Compute, version: str) -> str:
    text = to_json({"scenario": sc.to_dict(), "compute": compute.to_dict(), "code": version}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:20]


def _scalars(d: dict) -> dict:
    """The number / true-false / empty entries of a result that are not scenario fields."""
    return {k: v for k, v in d.items()
            if k not in PARAMS and k != "horizon_s" and (v is None or isinstance(v, (bool, int, float)))}


def compute_point(job) -> dict:
    """The results at one point: ``job`` = (scenario dict, what, tol, t_max). Runs in a worker
    process (local pool or Dask), so it takes and returns plain data."""
    sc_d, what, tol, t_max = job
    sc = Scenario.from_dict(sc_d)
    row = {}
    if "cct" in what:
        from dess.studies.experiments import cct
        r = cct(sc, tol=tol, t_max=t_max)
        row.update(cct_s=r.cct_s, status=r.status, runs=r.runs)
        if r.islands is not None:
            row["islands"] = r.islands
    if "simulate" in what:
        from dess.studies.simulate import simulate
        row.update(_scalars(simulate(sc).summary()))
    if "eig" in what:
        from dess.studies.experiments import eig
        row.update(_scalars(eig(sc)))
    return row


# ------------------------------------------------------------------------------ many points
def run_points(pts: list[tuple[dict, Scenario]], compute: Compute, out: Path, executor, progress=None,
               on_row=None) -> tuple[list[dict], int]:
    """(rows in point order, number computed now). Points cached under ``out/points`` are read,
    not computed; each finished one is written there at once and handed to ``on_row(rows)``
    (the finished rows so far, in point order). ``progress(done, total, text)``."""
    version = code_version()
    cache = out / "points"
    keys = [point_key(sc, compute, version) for _, sc in pts]
    rows: list[dict | None] = [None] * len(pts)
    todo = []
    for i, ((vals, _), key) in enumerate(zip(pts, keys)):
        cached = _read_point(cache / f"{key}.json", vals)
        if cached is not None:
            rows[i] = {**_row_values(vals), **cached}
        else:
            todo.append(i)
    done, total, t0 = 0, len(todo), time.monotonic()
    if progress:
        progress(0, total, f"{len(pts) - total} of {len(pts)} cached")
    if todo:
        jobs = [(pts[i][1].to_dict(), compute.what, compute.tol, compute.t_max) for i in todo]
        try:
            for j, res in executor.run(compute_point, jobs):
                i = todo[j]
                row = {**_row_values(pts[i][0]), **res, "scenario_hash": keys[i]}
                atomic_write_json(cache / f"{keys[i]}.json", row)
                rows[i] = row
                done += 1
                if on_row:
                    on_row([r for r in rows if r is not None])
                if progress:
                    el = time.monotonic() - t0
                    eta = el / done * (total - done)
                    progress(done, total, f"{el:.0f} s, ETA {eta:.0f} s")
        finally:
            if on_row:
                on_row([r for r in rows if r is not None])
    return [r for r in rows if r is not None], total


def _read_point(f: Path, vals: dict) -> dict | None:
    """A cached point's row, or None (compute it): absent, or unreadable - not UTF-8 JSON, not an
    object (``[]``, ``null``, ``"x"``) - which is said once on stderr and then overwritten."""
    try:
        text = f.read_bytes()
    except FileNotFoundError:
        return None
    except OSError as e:
        why = e.strerror or str(e)
    else:
        try:
            d = json.loads(text.decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as e:
            why = f"not JSON ({e.__class__.__name__})"
        else:
            if isinstance(d, dict):
                return d
            why = f"a JSON {type(d).__name__ if d is not None else 'null'}, not an object"
    import sys
    sys.stderr.write(f"dess study: warning: cached point {f} ({_label(vals)}) is unreadable ({why}): "
                     f"computing it again\n")
    return None


def _row_values(vals: dict) -> dict:
    return {k: (_text(v) if k == "trip" else v) for k, v in vals.items()}


# ------------------------------------------------------------------------------ outputs
def columns(rows: list[dict], lead=()) -> list[str]:
    """The CSV's columns, fixed whatever order the rows' keys came in (a resumed study reads its
    points back from JSON written with sorted keys): ``lead`` (the axes, in the file's order), then
    every other key in alphabetical order, ``scenario_hash`` last."""
    keys = set().union(*rows) if rows else set()
    rest = sorted(keys - set(lead) - {"scenario_hash"})
    return [c for c in lead if c in keys] + rest + (["scenario_hash"] if "scenario_hash" in keys else [])


def write_csv(path: Path, rows: list[dict], lead=()) -> None:
    import csv
    import io
    buf = io.StringIO()
    cols = columns(rows, lead)
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for r in rows:
        w.writerow(["" if r.get(c) is None else (json.dumps(r[c]) if isinstance(r[c], (list, dict)) else r[c])
                    for c in cols])
    atomic_write_text(path, buf.getvalue())


def write_outputs(out: Path, name: str, rows: list[dict], meta: dict, lead=()) -> None:
    """``name``.json ({rows, ...meta}) and ``name``.csv (columns: ``lead``, the rest sorted), each
    written whole."""
    atomic_write_json(out / f"{name}.json", {**meta, "rows": rows})
    write_csv(out / f"{name}.csv", rows, lead)


def table(rows: list[dict], cols: list[str]) -> list[str]:
    """A markdown table of ``cols``."""
    def cell(v):
        if v is None:
            return "—"
        if isinstance(v, float):
            return f"{v:.4g}"
        if isinstance(v, list):
            return f"{len(v)} islands"
        return str(v)
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    lines += ["| " + " | ".join(cell(r.get(c)) for c in cols) + " |" for r in rows]
    return lines
