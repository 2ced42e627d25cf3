"""CCT against link delay or packet loss (``dess sweep delay|drop``; robustness, beyond the paper).

``pfl`` and ``local`` use no neighbour links, so their curves are flat: they show what the links buy.
The delay sweep is set beside the linear delay margin: the sampled-data loop (period Ts, ZOH) with
d periods of delay on every neighbour link, as a discrete-time system with delay states.
"""
from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor

from dess.config.scenario import Scenario
from dess.studies.experiments import cct, post_fault_islands


def _one(job):
    sc, tol = job
    return cct(sc, tol=tol)


def sweep(base: Scenario, what: str, vals: list[float], ctrls: list[str], tol: float, jobs: int = 1,
          progress=None) -> tuple[dict, dict]:
    """(report, results): the CCT of every controller at every value of ``what`` ("delay": ms of
    constant delay, "drop": probability, on every neighbour link), in ``jobs`` processes.
    ``results``: controller -> CCTResult per value; ``progress(n)`` after each cell."""
    import numpy as np
    grid = []
    for c in ctrls:
        for v in vals:
            kw = {"delay_ms": v} if what == "delay" else {"drop": v}
            grid.append((base.replace(controller=c, params=_params(base, c), **kw), tol))
    results = []
    if jobs > 1:
        with ProcessPoolExecutor(max_workers=jobs) as ex:
            for n, r in enumerate(ex.map(_one, grid)):
                results.append(r)
                if progress:
                    progress(n + 1)
    else:
        for n, job in enumerate(grid):
            results.append(_one(job))
            if progress:
                progress(n + 1)
    by_ctrl = {c: results[i * len(vals):(i + 1) * len(vals)] for i, c in enumerate(ctrls)}
    unit = "ms" if what == "delay" else ""
    # cct_s is a number only where a CCT was found; status says what each other cell found
    report = {"what": what, "values": vals, "unit": unit or "probability",
              "cct_s": {c: [r.cct_s for r in rs] for c, rs in by_ctrl.items()},
              "status": {c: [r.status for r in rs] for c, rs in by_ctrl.items()},
              "t_max_s": results[0].t_max_s if results else None,
              "tol_s": tol, "horizon_s": base.tf_s, "seed": base.seed or 0,
              "criterion": f"max rotor-angle spread < {base.max_angle_deg:g} deg over {base.tf_s:g} s"}
    parts = post_fault_islands(base)
    if parts is not None:
        report["islands"] = parts
    if what == "delay" and "coop" in ctrls:
        from plant_server.linear import delay_margin, linearize
        from plant_server.plant import Plant
        from topology.for_case import graph_for
        lm = linearize(Plant(base))
        L = graph_for(base).laplacian()
        sc = base.replace(controller="coop", params=_params(base, "coop"))
        d_max = int(np.ceil(max(vals) / (base.Ts_s * 1e3)))
        m, rhos, _ = delay_margin(lm, sc, L, d_max)
        report["linear_delay_margin_periods"] = m
        report["linear_delay_margin_ms"] = None if m is None else m * base.Ts_s * 1e3
        report["linear_spectral_radius_by_delay_periods"] = rhos
        report["integrator"] = base.integrator
    plugins = [c for c in ctrls if c not in ("none", "local", "coop", "pfl", "pss")]
    if what == "delay" and plugins:
        report["controller_plugins"] = _plugin_margins(base, plugins, vals)
    return report, by_ctrl


def _plugin_margins(base, plugins, vals) -> dict:
    """Per plug-in: spec, parameters, source hash, and its linear delay margin (or why not)."""
    import numpy as np
    from agents.plugins import describe, resolve
    from plant_server.linear import delay_margin, linearize
    from plant_server.plant import Plant
    from topology.for_case import graph_for
    lm = linearize(Plant(base))
    L = graph_for(base).laplacian()
    d_max = int(np.ceil(max(vals) / (base.Ts_s * 1e3)))
    out = {}
    for c in plugins:
        sc = base.replace(controller=c, params=_params(base, c))
        info = describe(sc)
        if resolve(c).has_linear:
            m, rhos, _ = delay_margin(lm, sc, L, d_max)
            info.update(linear_delay_margin_periods=m, linear_spectral_radius_by_delay_periods=rhos,
                        linear_delay_margin_ms=None if m is None else m * base.Ts_s * 1e3)
        else:
            info["linear_delay_margin_periods"] = None
            info["linear_note"] = f"controller {c!r} has no linear form"
        out[c] = info
    return out


def cell(r) -> str:
    """A table cell: the CCT, or what the search found instead."""
    if r.status == "found":
        return f"{r.cct_s:.3f}"
    return {"stable_to_limit": f"stable to {r.t_max_s:g} s", "islanded": "islanded"}.get(r.status, "none")


def table(report: dict, by_ctrl: dict) -> list[str]:
    """The markdown table of a sweep, one line per value."""
    ctrls = list(by_ctrl)
    hdr = f"{report['what']} ({report['unit'] if report['what'] == 'delay' else 'p'})"
    lines = [f"| {hdr} | " + " | ".join(ctrls) + " |", "|---|" + "---|" * len(ctrls)]
    for n, v in enumerate(report["values"]):
        lines.append(f"| {v:g} | " + " | ".join(cell(by_ctrl[c][n]) for c in ctrls) + " |")
    return lines


def _params(base, ctrl) -> dict:
    """--param / [control.params] belong to the scenario's own controller, not to the others."""
    return base.params if ctrl == base.controller else {}
