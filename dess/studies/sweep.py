"""CCT against link delay or packet loss (``dess sweep delay|drop``; robustness, beyond the paper).

``pfl`` and ``local`` use no neighbour links, so their curves are flat: they show what the links buy.
The delay sweep is set beside the linear delay margin: the sampled-data loop (period Ts, ZOH) with
d periods of delay on every neighbour link, as a discrete-time system with delay states.
"""
from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor

from agents.plugins import describe, resolve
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
    if what == "delay":
        margins = linear_delay_margins(base, ctrls, vals)
        report["linear_delay_margin"] = margins
        if "coop" in margins and "periods" in margins["coop"]:      # the keys before every law had one
            c = margins["coop"]
            report["linear_delay_margin_periods"] = c["periods"]
            report["linear_delay_margin_ms"] = c["ms"]
            report["linear_spectral_radius_by_delay_periods"] = c["spectral_radius_by_delay_periods"]
            report["integrator"] = c.get("integrator", base.integrator)
    plugins = [c for c in ctrls if not resolve(c).builtin]
    if what == "delay" and plugins:
        report["controller_plugins"] = {c: {**describe(base.replace(controller=c, params=_params(base, c))),
                                            **report["linear_delay_margin"][c]} for c in plugins}
    return report, by_ctrl


def _linear_plant(base):
    """The plant's linearisation in the form plant_server.loop composes, for the scenario's model."""
    if base.model == "detailed":
        from plant_server.detailed import DetailedPlant
        from plant_server.detailed.linear import linearize, plant_form
        plant = DetailedPlant(base.replace(fault_bus=None, trip=[], tf_s=base.Ts_s))
        return plant_form(linearize(plant)), plant.case
    from plant_server.linear import linearize, plant_form
    from plant_server.plant import Plant
    plant = Plant(base)
    return plant_form(linearize(plant)), plant.case


def _plant_key(sc):
    if sc.model != "detailed":
        return "classical"
    from plant_server.detailed.plant import effective_pss
    return effective_pss(sc)


def linear_delay_margins(base, ctrls, vals) -> dict:
    """Per controller: its sampled loop's linear delay margin (d periods on every neighbour link,
    d = 0 .. the largest delay tried; plant_server.loop.delay_margin), each law in the linear form of
    its own code. ``beyond_largest_tried``: no delay tried makes the loop grow."""
    import numpy as np
    from agents.plugins import effective_params
    from plant_server import loop
    from topology.for_case import graph_for
    d_max = int(np.ceil(max(vals) / (base.Ts_s * 1e3) - 1e-9)) if vals else 0
    plants = {}                 # the detailed plant depends on the law: "pss" switches the MB-PSS on
    out = {}
    for c in ctrls:
        sc = base.replace(controller=c, params=_params(base, c))
        key = _plant_key(sc)
        if key not in plants:
            pl, case = _linear_plant(sc)
            plants[key] = pl, graph_for(sc, case).laplacian()
        pl, L = plants[key]
        r = loop.delay_margin(pl, loop.laws_for(sc, L, pl.P_m0), d_max)
        m = r["periods"]
        info = {"periods": m, "ms": None if m is None else m * base.Ts_s * 1e3,
                "beyond_largest_tried": r["beyond"], "largest_tried_periods": d_max,
                "largest_tried_ms": d_max * base.Ts_s * 1e3, "spectral_radius_by_delay_periods": r["rhos"],
                "uses_neighbours": resolve(c).uses_neighbours}
        integ = effective_params(sc).get("integrator")
        if integ:
            info["integrator"] = integ
        out[c] = info
    return out


def margin_text(c: str, info: dict) -> str:
    """One line: a law's linear delay margin as ``dess sweep delay`` prints it."""
    law = f"{c}{', ' + info['integrator'] + ' integral' if info.get('integrator') else ''}"
    m = info["periods"]
    if m is None:
        what = "none: the sampled loop grows even without delay"
    elif info["beyond_largest_tried"]:
        what = (f"beyond the largest delay tried ({info['largest_tried_periods']} periods = "
                f"{info['largest_tried_ms']:.1f} ms)")
    else:
        what = f"{m} periods = {info['ms']:.1f} ms"
    tail = "" if info["uses_neighbours"] else " (no neighbour links: delay does not enter)"
    return f"linear delay margin ({law}): {what}{tail}"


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
