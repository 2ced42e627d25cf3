"""The paper's unstated choices, as a section of ``dess paper``'s report: the shipped study
(studies/paper_choices.toml, or paper_choices_detailed.toml on the detailed model) run over the
report's scenario, where the paper's ordering coop > PFL (> MB-PSS) holds and by how many ms;
where its "coop stabilises faster" holds (the stabilisation time at the scenario's clearing time,
a study point's ``simulate`` output) beside the sampled loop's spectral radius (its ``eig``
output); and the stabilisation times (Fig. 5) of the combinations closest to the paper's setting.

Every point goes through dess.studies.study (same cache, ``OUT/choices/points``): a second
``dess paper`` into the same folder computes nothing again, and an interrupted one keeps what
finished. Nothing here chooses a default or tunes a value; every combination is reported.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from dess.config.scenario import Scenario
from plant_server.metrics import stabilisation_definition, stabilisation_text

STUDY_FILES = {"classical": "paper_choices.toml", "detailed": "paper_choices_detailed.toml"}
# the shipped study files: in a checkout a link to the top-level studies/, in a wheel (or image) a copy
# (package data, pyproject.toml)
STUDY_DIR = Path(__file__).resolve().parent / "shipped"
NAMES = {"none": "open loop", "pss": "MB-PSS", "pfl": "PFL", "local": "local PI", "coop": "coop"}
# The paper's setting, where it is known or implied: its 10-s horizon (the scenario's), storage
# at the terminal bus (the paper's model), forward-Euler integral (Simulink's discrete-time
# integrator default), no governors (the SimPowerSystems 39-bus data script, which the paper's
# model is, lists machines, exciters and MB-PSS but no turbine-governor data), its sampling
# period (2/60 s) and storage limit (10 % of P_m), both the scenario's. Anti-windup and the
# stability criterion are not stated: the closest combinations are all of them.
STATED = ("Ts_s", "limit_frac")      # the axes whose value the paper states (the scenario's)
CLEAR_STEP_S = 0.01                  # the Fig. 5 sweeps of this section (the report's own: 5 ms)


def default_study(model: str) -> Path | None:
    p = STUDY_DIR / STUDY_FILES.get(model, "")
    return p if p.is_file() else None


def paper_setting(base: Scenario) -> dict:
    return {"tf_s": base.tf_s, "storage_model": "terminal", "integrator": "forward", "governor": False,
            **{k: getattr(base, k) for k in STATED}}


def _key(r: dict, names) -> tuple:
    return tuple(str(r[n]) for n in names)


def _cct_ms(r):
    return None if r is None or r.get("status") != "found" else round(r["cct_s"] * 1e3, 3)


def _ahead(a, b) -> bool:
    """CCT a > CCT b (a search stable to its limit is above every CCT, none below)."""
    from dess.studies.paper_common import cct_sort_key
    return a is not None and b is not None and cct_sort_key(a) > cct_sort_key(b)


def _settle_s(r):
    """A row's stabilisation time at the scenario's clearing time (its ``simulate`` output); None
    when it did not settle by tf, lost synchronism or was not simulated."""
    return None if r is None or not r.get("stable") else r.get("stabilization_time_s")


def _settles_faster(a, b) -> bool:
    """Run a settles and b does not, or a settles sooner (b missing: nothing to beat)."""
    sa = _settle_s(a)
    return sa is not None and (b is None or _settle_s(b) is None or sa < _settle_s(b))


def combinations(rows: list[dict], axes: dict) -> list[dict]:
    """One entry per combination of the axes other than the controller: its values, the row of
    each controller, whether coop > PFL (> MB-PSS) holds, and the margins in ms; whether coop
    stabilises faster than PFL (and MB-PSS), where the rows were simulated, and coop's sampled
    spectral radius, where the rows have it."""
    others = [n for n in axes if n != "controller"]
    ctrls = [str(c) for c in axes.get("controller", [])]
    out = {}
    for r in rows:
        c = out.setdefault(_key(r, others), {"values": {n: r[n] for n in others}, "by": {}})
        c["by"][str(r["controller"])] = r
    for c in out.values():
        by = c["by"]
        coop, pfl, pss = by.get("coop"), by.get("pfl"), by.get("pss")
        c["holds"] = _ahead(coop, pfl) and (pss is None or _ahead(pfl, pss)) if "pss" in ctrls else _ahead(coop, pfl)
        c["coop_minus_pfl_ms"] = (None if _cct_ms(coop) is None or _cct_ms(pfl) is None
                                  else round(_cct_ms(coop) - _cct_ms(pfl), 3))
        c["pfl_minus_pss_ms"] = (None if _cct_ms(pfl) is None or _cct_ms(pss) is None
                                 else round(_cct_ms(pfl) - _cct_ms(pss), 3))
        if coop is not None and "stabilization_time_s" in coop:
            c["settle_s"] = {k: _settle_s(v) for k, v in by.items()}
            c["settles_faster"] = _settles_faster(coop, pfl) and ("pss" not in ctrls or _settles_faster(coop, pss))
        if coop is not None and "sampled_spectral_radius" in coop:
            c["coop_spectral_radius"] = coop["sampled_spectral_radius"]
    return list(out.values())


def tallies(combos: list[dict], axes: dict) -> list[dict]:
    """Per value of each non-controller axis: in how many combinations the ordering holds, and
    the range of coop - PFL (and PFL - MB-PSS where it holds)."""
    out = []
    for n in (a for a in axes if a != "controller"):
        for v in axes[n]:
            sel = [c for c in combos if str(c["values"][n]) == str(v)]
            held = [c for c in sel if c["holds"]]
            d = [c["coop_minus_pfl_ms"] for c in sel if c["coop_minus_pfl_ms"] is not None]
            dp = [c["pfl_minus_pss_ms"] for c in held if c["pfl_minus_pss_ms"] is not None]
            t = {"axis": n, "value": v, "holds": len(held), "of": len(sel),
                 "coop_minus_pfl_ms": [min(d), max(d)] if d else None,
                 "pfl_minus_pss_ms_where_it_holds": [min(dp), max(dp)] if dp else None}
            if any("settles_faster" in c for c in sel):
                t["settles_faster"] = sum(bool(c.get("settles_faster")) for c in sel)
                t["coop_settles"] = sum(c.get("settle_s", {}).get("coop") is not None for c in sel)
            rho = [c["coop_spectral_radius"] for c in sel if c.get("coop_spectral_radius") is not None]
            if rho:
                t["coop_spectral_radius"] = [min(rho), max(rho)]
            out.append(t)
    return out


def closest(combos: list[dict], base: Scenario) -> list[dict]:
    """The combinations that match the paper's setting on every axis the study has."""
    want = paper_setting(base)
    return [c for c in combos if all(str(c["values"][n]) == str(v) for n, v in want.items() if n in c["values"])]


def prepare(base: Scenario, path=None):
    """The study (``path``, default the shipped file of the scenario's model) over ``base``: the
    study's [base] fields on top of the report's scenario, its axes over it; every point checked
    now, before any work (UsageError: one line). None when there is no file to run (a wheel
    install has no studies/ folder): the caller says so."""
    from dess.studies.study import load_study, points
    path = Path(path) if path else default_study(base.model)
    if path is None:
        return None
    study = load_study(path)
    if "controller" not in study.axes:
        # the section compares the controllers per combination: without the axis it ran the
        # whole paper first, then failed on a KeyError: 'controller' traceback
        from dess.config.errors import UsageError
        raise UsageError(f"--choices {path}: the study needs a controller axis (e.g. controller = "
                         f"[\"coop\", \"pfl\"]): the section compares the controllers")
    study.base = base.replace(**study.base_fields)
    study.path = str(path)
    points(study)
    return study


def section(base: Scenario, out, choices, quiet: bool):
    """The section's data for both paper reports: ``choices`` is (executor, study from
    :func:`prepare`), or None (left out: None)."""
    if choices is None:
        return None
    executor, study = choices
    return run_choices(base, out, executor, study, quiet)


def run_choices(base: Scenario, out: Path, executor, study, quiet: bool = False,
                clear_step_s: float = CLEAR_STEP_S) -> dict:
    """Run ``study`` (from :func:`prepare`), then Fig. 5 sweeps of its combinations closest to the
    paper's setting; write ``choices.png`` and ``choices_fig5_<values>.png``; the section's data
    (for results.json and the markdown)."""
    from dess.runtime.progress import Progress
    from dess.studies.paper_common import fig5_note
    from dess.studies.plots import fig5
    from dess.studies.study import Compute, Study, points, run_points
    from dess.studies.study_plots import fig_choices
    t0 = time.monotonic()
    path = study.path
    cache = out / "choices"
    computed = {}

    def run(pts, compute, label, kind):
        prog = Progress(f"dess paper: {label}", total=None, enabled=not quiet)
        with prog:
            def progress(done, total, text):
                prog.total = total
                prog.update(done, text)
            rows, n = run_points(pts, compute, cache, executor, progress=progress)
        got = computed.setdefault(kind, [0, 0])
        got[0] += len(rows)
        got[1] += n
        return rows

    pts = points(study)
    rows = run(pts, study.compute, f"study {study.name} ({len(pts)} points)", "study")
    combos = combinations(rows, study.axes)
    near = closest(combos, base)
    ccts = [r["cct_s"] for r in rows if r.get("cct_s") is not None]
    hi = max(ccts + [base.clear_s]) + 0.02
    grid = sorted({*np.round(np.arange(0.05, hi + 1e-9, clear_step_s), 4).tolist(), round(base.clear_s, 4)})
    ctrls = list(study.axes.get("controller", [base.controller]))
    sweeps = []
    fixed = paper_setting(base)
    for c in near:
        sc = study.base.replace(**c["values"])
        free = {k: v for k, v in c["values"].items() if k not in fixed}       # what the paper leaves open
        sweep = Study(f"{study.name}-fig5", sc, {"controller": ctrls, "clear_s": grid},
                      Compute(("simulate",), study.compute.tol, study.compute.t_max))
        srows = run(points(sweep), sweep.compute, "Fig. 5 sweep " + _label(free), "fig5")
        by = {str(k): [r for r in srows if str(r["controller"]) == str(k)] for k in ctrls}
        name = "choices_fig5" + "".join(f"_{k}-{_file(k, v)}" for k, v in free.items()) + ".png"
        fig5(by, out / name, sc=sc, note=f"{fig5_note(sc)}\n(closest to the paper's setting; clearing times every "
                                          f"{clear_step_s * 1e3:g} ms)")
        at = {str(k): next((r for r in v if abs(r["clear_s"] - base.clear_s) < 1e-9), None) for k, v in by.items()}
        sweeps.append({"values": c["values"], "free": free, "figure": name, "at_clear": at, "rows": srows})
    from dess.studies.paper_common import PAPER_CCT_S, paper_scenario_differences
    paper_ms = None if paper_scenario_differences(base) else {k: v * 1e3 for k, v in PAPER_CCT_S.items()}
    shown, axes_shown, at = figure_slice(combos, study.axes, base)
    fig_choices(shown, axes_shown, out / "choices.png", near=[c["values"] for c in near], paper_ms=paper_ms,
                title=f"The paper's unstated choices: CCT per controller ({base.model} model, "
                      f"{study.name}, {len(rows)} points)" + (f"\nshown: {at} (the paper's; every value in "
                                                              "report.md)" if at else ""))
    n_study, n_fig5 = computed.get("study", [0, 0]), computed.get("fig5", [0, 0])
    return {"study": _shown(path), "name": study.name, "axes": study.axes, "compute": study.compute.to_dict(),
            "points": len(rows), "computed": n_study[1], "fig5_runs": n_fig5[0], "fig5_computed": n_fig5[1],
            "wall_time_s": round(time.monotonic() - t0, 2), "executor": executor.name, "clear_step_s": clear_step_s,
            "rows": rows, "tallies": tallies(combos, study.axes),
            "combinations": [{k: v for k, v in c.items() if k != "by"} for c in combos],
            "closest": [{k: v for k, v in s.items() if k != "rows"} for s in sweeps],
            "fig5": {s["figure"]: s["rows"] for s in sweeps}, "base": base}


def figure_slice(combos: list[dict], axes: dict, base: Scenario):
    """The combinations choices.png shows, its axes, and what it fixes: on the axes whose value
    the paper states (its sampling period and storage limit) only the paper's value, so the
    figure keeps one readable row per combination of the choices it leaves open."""
    stated = {k: getattr(base, k) for k in STATED}
    fix = {k: v for k, v in stated.items() if k in axes and len(axes[k]) > 1 and any(str(x) == str(v) for x in axes[k])}
    shown = [{**c, "values": {k: v for k, v in c["values"].items() if k not in fix}} for c in combos
             if all(str(c["values"][k]) == str(v) for k, v in fix.items())]
    keep = {k: vals for k, vals in axes.items() if k not in fix}
    return shown, keep, ", ".join(f"{k} {_unit(k, v)}" for k, v in fix.items())


def _shown(path) -> str:
    """A study file as a command line would name it: relative to here when it is below."""
    p = Path(path).resolve()
    try:
        return str(p.relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


def _label(values: dict) -> str:
    return ", ".join(f"{k} {_unit(k, v)}" for k, v in values.items())


def _unit(k, v):
    if k == "Ts_s" and abs(1 / v - round(1 / v)) < 1e-6:
        return f"1/{round(1 / v)} s"                 # 2/60 s = 1/30 s
    if k == "max_angle_deg":
        return f"{v:g} deg"
    if k == "limit_frac":
        return f"{v * 100:g} % of P_m"
    return f"{v:g} s" if k == "tf_s" else ("on" if v is True else "off" if v is False else str(v))


def _file(k, v) -> str:
    if isinstance(v, bool):
        return "on" if v else "off"
    if k == "Ts_s" and abs(1 / v - round(1 / v)) < 1e-6:
        return f"1_{round(1 / v)}s"
    return (f"{v:g}s" if k.endswith("_s") else f"{v:g}") if isinstance(v, float) else str(v)


# ------------------------------------------------------------------------------ the report's section
def markdown(ch: dict) -> list[str]:
    """The section of report.md."""
    from dess.studies.paper_common import cct_cell
    base: Scenario = ch["base"]
    axes = ch["axes"]
    others = [n for n in axes if n != "controller"]
    ctrls = [str(c) for c in axes.get("controller", [])]
    has_pss = "pss" in ctrls
    order = "coop > PFL > MB-PSS" if has_pss else "coop > PFL"
    combos = ch["combinations"]
    held = sum(c["holds"] for c in combos)
    rows = {(_key(r, others), str(r["controller"])): r for r in ch["rows"]}
    lines = ["", "## The paper's unstated choices", "",
             f"`{Path(ch['study']).name}` ({ch['points']} CCT searches and {ch['fig5_runs']} Fig. 5 runs; "
             f"{ch['computed']} and {ch['fig5_computed']} of them computed here, the rest read from "
             f"`choices/points/`; {ch['wall_time_s']:.1f} s on {ch['executor']}) over this report's scenario: "
             "every combination of the choices the paper does not state, for every controller; nothing is tuned. "
             f"CCT in ms (resolution {ch['compute']['tol'] * 1e3:g} ms, search to {ch['compute']['t_max']:g} s). "
             f"`dess study {ch['study']}` runs the same searches on the study's own base scenario. Figure: "
             "choices.png.", "",
             f"**The paper's ordering {order} holds in {held} of {len(combos)} combinations.**", ""]
    for t in ch["tallies"]:
        d = t["coop_minus_pfl_ms"]
        dp = t["pfl_minus_pss_ms_where_it_holds"]
        lines.append(f"- {t['axis']} = {_unit(t['axis'], t['value'])}: holds in {t['holds']} of {t['of']}"
                     + (f"; coop - PFL from {d[0]:+.0f} to {d[1]:+.0f} ms" if d else "")
                     + (f"; where it holds, PFL - MB-PSS from {dp[0]:+.0f} to {dp[1]:+.0f} ms" if dp and has_pss else ""))
    head = others + [NAMES.get(c, c) for c in ctrls] + ["coop - PFL"] + (["PFL - MB-PSS"] if has_pss else []) + \
        [f"{order}?"]
    lines += ["", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]

    def ms(r):
        return f"{r['cct_s'] * 1e3:.0f}" if r and r.get("status") == "found" else cct_cell(r)
    for c in combos:
        k = tuple(str(c["values"][n]) for n in others)
        cells = [_unit(n, c["values"][n]) for n in others] + [ms(rows.get((k, x))) for x in ctrls]
        cells.append("—" if c["coop_minus_pfl_ms"] is None else f"{c['coop_minus_pfl_ms']:+.0f}")
        if has_pss:
            cells.append("—" if c["pfl_minus_pss_ms"] is None else f"{c['pfl_minus_pss_ms']:+.0f}")
        cells.append("yes" if c["holds"] else "no")
        lines.append("| " + " | ".join(cells) + " |")
    lines += settle_markdown(ch, base, others, ctrls, rows)
    ms_clear = f"{base.clear_s * 1e3:.0f} ms"
    lines += ["", f"### Stabilisation times (Fig. 5) closest to the paper's setting", "",
              f"The paper's setting where it is known or implied: {base.tf_s:g}-s horizon, storage at the terminal bus, "
              "forward-Euler integral (Simulink's default), no governors (the SimPowerSystems 39-bus data script "
              "the paper's model comes from lists machines, exciters and the MB-PSS, no turbine-governor data), "
              f"sampled every {_unit('Ts_s', base.Ts_s)}, storage limit {_unit('limit_frac', base.limit_frac)}; "
              "anti-windup and the stability criterion are not stated, so every value the study has. Clearing times every "
              f"{ch['clear_step_s'] * 1e3:g} ms; figures " + ", ".join(s["figure"] for s in ch["closest"]) + ".", ""]
    if not ch["closest"]:
        lines += ["(the study has no combination at the paper's setting)"]
        return lines
    head = ["controller"] + [_label(s["free"]) or "(the study's only one)" for s in ch["closest"]]
    lines += [f"At the scenario's clearing time ({ms_clear}):", "", "| " + " | ".join(head) + " |",
              "|" + "---|" * len(head)]
    for x in ctrls:
        cells = []
        for s in ch["closest"]:
            r = s["at_clear"].get(x)
            cells.append("—" if r is None else "lost synchronism" if not r["stable"] else
                         stabilisation_text(r["stabilization_time_s"], base))
        lines.append(f"| {NAMES.get(x, x)} | " + " | ".join(cells) + " |")
    sw = ch["fig5"]
    settled = {f: sum(1 for r in rows if r["stable"] and r["stabilization_time_s"] is not None) for f, rows in sw.items()}
    lines += ["", "Runs that settled in the band, of each sweep (every controller, every clearing time): " +
              "; ".join(f"{_label(s['free'])}: {settled[s['figure']]} of {len(sw[s['figure']])}"
                        for s in ch["closest"]) + "."]
    return lines


def settle_markdown(ch: dict, base: Scenario, others, ctrls, rows) -> list[str]:
    """Where the paper's "coop stabilises faster" holds: each combination's stabilisation times
    at the scenario's clearing time and coop's sampled spectral radius (nothing when the study
    computes no ``simulate``)."""
    combos = [c for c in ch["combinations"] if "settles_faster" in c]
    if not combos:
        return []
    has_pss = "pss" in ctrls
    rivals = "PFL and the MB-PSS" if has_pss else "PFL"
    n = sum(c["settles_faster"] for c in combos)
    lines = ["", f"### Where \"coop stabilises faster\" holds ({base.clear_s * 1e3:.0f}-ms clearing)", "",
             f"Stabilisation time ({stabilisation_definition(base)}), each point simulated at the scenario's "
             f"clearing time; a run not settled by tf or out of synchronism is slower than one that settles. "
             "ρ: coop's sampled-loop spectral radius (`dess eig`: above 1, small-signal unstable; 1, a neutral "
             "common-angle mode).", "",
             f"**Coop stabilises faster than {rivals} in {n} of {len(combos)} combinations** "
             f"(it settles at all in {sum(c['settle_s'].get('coop') is not None for c in combos)}).", ""]
    for t in ch["tallies"]:
        if "settles_faster" not in t:
            continue
        rho = t.get("coop_spectral_radius")
        lines.append(f"- {t['axis']} = {_unit(t['axis'], t['value'])}: faster in {t['settles_faster']} of {t['of']}; "
                     f"coop settles in {t['coop_settles']}" + (f"; ρ from {rho[0]:.4f} to {rho[1]:.4f}" if rho else ""))

    def cell(r):
        if r is None:
            return "—"
        if not r.get("stable"):
            return "lost synchronism"
        st = r.get("stabilization_time_s")
        return "not settled by tf" if st is None else f"{st:.2f}"
    head = others + [f"{NAMES.get(c, c)} (s)" for c in ctrls] + ["ρ (coop)", "coop faster?"]
    lines += ["", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for c in combos:
        k = tuple(str(c["values"][n]) for n in others)
        rho = c.get("coop_spectral_radius")
        lines.append("| " + " | ".join([_unit(n, c["values"][n]) for n in others]
                                       + [cell(rows.get((k, x))) for x in ctrls]
                                       + ["—" if rho is None else f"{rho:.4f}", "yes" if c["settles_faster"] else "no"])
                     + " |")
    return lines


def to_json(ch: dict) -> dict:
    """The section for results.json (the scenario as a dict, the sweeps' rows kept)."""
    return {**{k: v for k, v in ch.items() if k != "base"}}
