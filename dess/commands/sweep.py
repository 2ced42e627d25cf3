"""``dess sweep delay|drop``: CCT against link delay or packet loss (robustness study, beyond the paper).

``pfl`` and ``local`` use no neighbour links, so their curves are flat: they show what the links buy.
The delay sweep is set beside the linear delay margin: the sampled-data loop (period Ts, ZOH) with
d periods of delay on every neighbour link, as a discrete-time system with delay states.
"""
from __future__ import annotations

import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from dess.commands.physics import _check_out, _prepare
from dess.config.errors import UsageError
from dess.config.files import atomic_write_json, atomic_write_text

DEFAULTS = {"delay": "0:300:25", "drop": "0:0.5:0.05"}


def _values(spec: str, what: str) -> list[float]:
    import numpy as np
    try:
        if ":" in spec:
            a, b, s = (float(x) for x in spec.split(":"))
            if s <= 0 or b < a:
                raise ValueError
            return [round(v, 10) for v in np.arange(a, b + s / 2, s)]
        return [float(x) for x in spec.split(",")]
    except ValueError:
        raise UsageError(f"--values for {what} is START:STOP:STEP or a comma list, got {spec!r}") from None


def _one(job):
    from dess.studies.experiments import cct
    sc, tol = job
    return cct(sc, tol=tol)


def _cell(r) -> str:
    """A table cell: the CCT, or what the search found instead."""
    if r.status == "found":
        return f"{r.cct_s:.3f}"
    return {"stable_to_limit": f"stable to {r.t_max_s:g} s", "islanded": "islanded"}.get(r.status, "none")


def cmd_sweep(args):
    import numpy as np
    from dess.studies.plots import _save, plt
    from plant_server.linear import delay_margin, linearize
    from plant_server.plant import Plant
    from topology.graph import load_graph
    out = _check_out(args, default=Path("logs") / f"sweep-{args.what}")
    base = _prepare(args)
    vals = _values(args.values or DEFAULTS[args.what], args.what)
    if args.what == "drop" and any(not 0 <= v <= 1 for v in vals):
        raise UsageError("drop values must be probabilities in [0, 1]")
    if args.what == "delay" and any(v < 0 for v in vals):
        raise UsageError("delay values must not be negative")
    try:
        jobs = int(args.jobs)
        tol = float(args.tol)
    except ValueError:
        raise UsageError("--jobs is an integer and --tol a number") from None
    ctrls = [c.strip() for c in args.controllers.split(",")]
    grid = []
    for c in ctrls:
        for v in vals:
            kw = {"delay_ms": v} if args.what == "delay" else {"drop": v}
            grid.append((base.replace(controller=c, **kw), tol))
    from dess.studies.experiments import islanding_message, post_fault_islands
    from dess.runtime.progress import Progress
    parts = post_fault_islands(base)
    if parts is not None:
        sys.stderr.write(f"dess sweep: {islanding_message(base, parts)}; no CCT in any cell\n")
    results = []
    with Progress(f"sweep {args.what}", total=len(grid)) as prog:
        if jobs > 1:
            with ProcessPoolExecutor(max_workers=jobs) as ex:
                for n, r in enumerate(ex.map(_one, grid)):
                    results.append(r)
                    prog.update(n + 1)
        else:
            for n, job in enumerate(grid):
                results.append(_one(job))
                prog.update(n + 1)
    by_ctrl = {c: results[i * len(vals):(i + 1) * len(vals)] for i, c in enumerate(ctrls)}
    table = {c: [r.cct_s for r in rs] for c, rs in by_ctrl.items()}
    unit = "ms" if args.what == "delay" else ""
    # cct_s is a number only where a CCT was found; status says what each other cell found
    report = {"what": args.what, "values": vals, "unit": unit or "probability", "cct_s": table,
              "status": {c: [r.status for r in rs] for c, rs in by_ctrl.items()},
              "t_max_s": results[0].t_max_s if results else None,
              "tol_s": tol, "horizon_s": base.tf_s, "seed": base.seed or 0,
              "criterion": f"max rotor-angle spread < {base.max_angle_deg:g} deg over {base.tf_s:g} s"}
    if parts is not None:
        report["islands"] = parts
    if args.what == "delay" and "coop" in ctrls:
        lm = linearize(Plant(base))
        L = load_graph(base.topology).laplacian()
        sc = base.replace(controller="coop")
        d_max = int(np.ceil(max(vals) / (base.Ts_s * 1e3)))
        m, rhos, _ = delay_margin(lm, sc, L, d_max)
        report["linear_delay_margin_periods"] = m
        report["linear_delay_margin_ms"] = None if m is None else m * base.Ts_s * 1e3
        report["linear_spectral_radius_by_delay_periods"] = rhos
        report["integrator"] = base.integrator
    fig, ax = plt.subplots(figsize=(6.5, 4))
    x = vals if args.what == "delay" else [v * 100 for v in vals]
    for c in ctrls:
        y = [np.nan if v is None else v for v in table[c]]
        line, = ax.plot(x, y, "o-", ms=3, label=c)
        up = [(xv, r.t_max_s) for xv, r in zip(x, by_ctrl[c]) if r.status == "stable_to_limit"]
        if up:                                 # stable up to t_max: a lower bound, not a CCT
            ax.plot(*zip(*up), "^", mfc="none", c=line.get_color(), ms=5)
    if report.get("linear_delay_margin_ms") is not None:
        ax.axvline(report["linear_delay_margin_ms"], ls="--", c="k", lw=0.8, label="linear delay margin (coop)")
    ax.set_xlabel("constant delay on neighbour links (ms)" if args.what == "delay" else "drop probability on neighbour links (%)")
    ax.set_ylabel("CCT (s)"); ax.grid(alpha=0.3); ax.legend(fontsize=8)
    ax.set_title(f"CCT, fault bus {base.fault_bus}, {report['criterion']}", fontsize=9)
    out.mkdir(parents=True, exist_ok=True)
    _save(fig, out / f"sweep_{args.what}.png")
    atomic_write_json(out / f"sweep_{args.what}.json", report)
    hdr = f"{args.what} ({unit or 'p'})"
    lines = [f"| {hdr} | " + " | ".join(ctrls) + " |", "|---|" + "---|" * len(ctrls)]
    for n, v in enumerate(vals):
        lines.append(f"| {v:g} | " + " | ".join(_cell(by_ctrl[c][n]) for c in ctrls) + " |")
    atomic_write_text(out / f"sweep_{args.what}.md", "\n".join(lines) + "\n")
    if args.json:
        import json
        print(json.dumps(report))
    else:
        print("\n".join(lines))
        if "linear_delay_margin_periods" in report:
            m = report["linear_delay_margin_periods"]
            print(f"linear delay margin (coop, {base.integrator} integral): "
                  + ("none: unstable even without delay" if m is None else f"{m} periods = {m * base.Ts_s * 1e3:.1f} ms"))
        print(f"wrote {out}/sweep_{args.what}.{{md,json,png}}")
    return 0


def register(sub):
    from dess.config.scenario import add_scenario_arguments
    p = sub.add_parser("sweep", help="CCT against link delay or drop rate (coop, local, pfl)")
    p.add_argument("what", choices=["delay", "drop"])
    add_scenario_arguments(p)
    p.add_argument("--values", help="START:STOP:STEP or a comma list (ms for delay, probability for drop)")
    p.add_argument("--controllers", default="coop,local,pfl")
    p.add_argument("--jobs", default="1", help="worker processes (2 uses both cores)")
    p.add_argument("--tol", default="0.001")
    p.add_argument("--out", metavar="DIR", help="default logs/sweep-<what>")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_sweep)
