"""``dess paper --model detailed``: the paper's five-way comparison (open loop, MB-PSS, PFL, local, coop) on the
detailed model, beside the paper's numbers when the scenario is the paper's. Called by dess.studies.paper.run_paper when the scenario's model is
"detailed"; writes report.md, results.json, fig4.png, fig5.png, fig6.png."""
from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from dess.config.files import atomic_write_json, atomic_write_text
from plant_server.metrics import stabilisation_text
from dess.studies.paper_common import (PAPER_CCT_S, cct_cell, cct_sort_key, fig5_sweeps, fmt_s,
                                       paper_scenario_differences, params_for)
# (label, controller, pss in service with a storage controller, integrator)
CONFIGS = [("open loop", "none", "none", "forward"), ("MB-PSS (PSS4B)", "pss", "none", "forward"),
           ("conventional PSS (PSS1A)", "none", "pss1a", "forward"),
           ("PFL", "pfl", "none", "forward"), ("local PI", "local", "none", "forward"),
           ("coop (eq. 15)", "coop", "none", "forward"), ("coop, backward-Euler integral", "coop", "none", "backward"),
           ("PFL + MB-PSS", "pfl", "pss4b", "forward"), ("local PI + MB-PSS", "local", "pss4b", "forward"),
           ("coop + MB-PSS", "coop", "pss4b", "forward"),
           ("coop + MB-PSS, backward integral", "coop", "pss4b", "backward")]
FIG5 = [("open loop", "none", "none"), ("MB-PSS", "pss", "none"), ("PFL", "pfl", "none"),
        ("local", "local", "none"), ("coop", "coop", "none")]


SENSITIVITY = [  # (label, scenario changes, DetailedPlant keyword arguments) for the MB-PSS CCT
    ("reference (same bisection as the rows below)", {}, {}),
    ("exciter ceiling E_fd in [-10, 10] instead of [-5, 5]", {}, {"param_overrides": {"VRMAX": 10.0, "VRMIN": -10.0}}),
    ("PSS4B output limits removed", {}, {"pss_settings": {"VLMAX": 9.0, "VIMAX": 9.0, "VHMAX": 9.0, "VSMAX": 9.0}}),
    ("two-axis machines instead of GENROU", {"machine": "twoaxis"}, {}),
    ("TGOV1 governors on", {"governor": True}, {}),
    ("instability criterion 360 deg instead of 180 deg", {"max_angle_deg": 360.0}, {}),
]


def plant_cct(sc, tol=1e-3, hi=0.5, **plant_kw):
    """CCT in [tol, hi] of a DetailedPlant built with ``plant_kw`` (no storage control: controller
    none/pss): the ends are tried first, then :func:`dess.studies.experiments.bisect`. A
    CCTResult, so a run stable up to hi is reported as "stable up to hi", never as a CCT of hi."""
    from dess.studies.experiments import bisect, cct_result
    from plant_server.detailed.plant import DetailedPlant
    runs = 0

    def stable(c):
        nonlocal runs
        runs += 1
        p = DetailedPlant(sc.replace(clear_s=c), stop_when_unstable=True, **plant_kw)
        z = np.zeros(p.n_gen)
        while not p.done:
            p.advance(z)
        return p.result().summary()["stable"]
    lo = tol
    if not stable(lo):
        return cct_result(sc, None, lo, runs, tol, hi)
    if stable(hi):
        return cct_result(sc, hi, None, runs, tol, hi)
    lo, top = bisect(stable, lo, hi, tol)
    return cct_result(sc, lo, top, runs, tol, hi)


def run_paper_detailed(base, out: Path, tol: float = 1e-3, quiet: bool = False, choices=None) -> dict:
    from dess.studies.experiments import cct, stderr_progress
    from dess.studies.plots import control_text, fig4, fig6, model_text
    from dess.studies.simulate import simulate
    from plant_server.detailed.linear import eig_detailed
    t0 = time.time()
    log = (lambda *a: None) if quiet else (lambda *a: sys.stderr.write(" ".join(map(str, a)) + "\n"))
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    base = base.replace(model="detailed")
    rows = []
    for label, ctrl, pss, integ in CONFIGS:
        sc = base.replace(controller=ctrl, params=params_for(base, ctrl), pss=pss, integrator=integ)
        prog = None if quiet else stderr_progress(f"CCT detailed {label:34s}")
        r = cct(sc, tol=tol, progress=prog)
        if prog:
            prog.close()
        s = simulate(sc).summary()
        ev = eig_detailed(sc)
        rows.append({"label": label, "controller": ctrl, "pss": "pss4b" if ctrl == "pss" and pss == "none" else pss,
                     "integrator": integ, **r.to_dict(), "describe": r.describe(), "stable_at_clear": s["stable"],
                     "stabilization_time_s": s["stabilization_time_s"], "max_freq_dev_hz": s["max_freq_dev_hz"],
                     "final_freq_dev_hz": s["final_freq_dev_hz"], "saturated_time_s": s["saturated_time_s"],
                     "continuous_max_real": ev["closed_max_real"],
                     "sampled_spectral_radius": ev["sampled_spectral_radius"]})
    ccts = [r["cct_s"] for r in rows if r["cct_s"] is not None]
    hi = max(ccts + [base.clear_s]) + 0.02
    clear_times = np.round(np.arange(0.05, hi + 1e-9, 0.005), 4)
    sweeps = fig5_sweeps(base, [(name, ctrl, {"pss": pss}) for name, ctrl, pss in FIG5], clear_times,
                         out, quiet)
    sens = []
    for label, changes, kw in SENSITIVITY:
        r = plant_cct(base.replace(controller="pss", params=params_for(base, "pss"), pss="none", **changes), tol=tol, **kw)
        sens.append({"label": label, **r.to_dict(), "describe": r.describe()})
        log(f"MB-PSS CCT, {label}: {r.describe()}")
    res = simulate(base)
    fig4(res, out / "fig4.png")
    e = eig_detailed(base)
    fig6(e["open"], e["closed"], out / "fig6.png", label=f"{base.controller}, {base.topology} graph",
         sampled=e["sampled_eigs"], Ts_s=base.Ts_s, detailed=True,
         title=f"Eigenvalues of the linearised IEEE 39-bus system: {model_text(base)}; {control_text(base)}")
    from plant_server.detailed.plant import DetailedPlant
    p0 = DetailedPlant(base.replace(fault_bus=None, trip=[], events=[], tf_s=base.Ts_s))
    from dess.studies.paper_choices import section
    ch = section(base, out, choices, quiet)
    report = {"model": "detailed", "cct": rows, "mbpss_sensitivity": sens,
              "efd0_pu": [float(x) for x in p0.efd0], "gen_buses": [int(b) for b in p0.case.gen_buses],
              "eig": {k: e[k] for k in ("open_max_real", "closed_max_real", "closed_asymptotically_stable",
                                        "sampled_spectral_radius", "n_states")},
              "fig5": {c: [{"clear_s": r["clear_s"], "stable": r["stable"],
                            "stabilization_time_s": r["stabilization_time_s"]} for r in v] for c, v in sweeps.items()},
              "scenario": base.to_dict(), "wall_time_s": round(time.time() - t0, 2)}
    diffs = paper_scenario_differences(base)
    report.update({"paper_scenario": not diffs, "differs_from_paper": diffs})
    if not diffs:
        report["paper_cct_s"] = PAPER_CCT_S
    if ch is not None:
        from dess.studies.paper_choices import to_json
        report["choices"] = to_json(ch)
    atomic_write_json(out / "results.json", report)
    atomic_write_text(out / "report.md", markdown(rows, report, base, ch))
    log(f"wrote {out}/report.md, results.json, fig4.png, fig5.png, fig6.png"
        + (", choices.png" if ch is not None else ""))
    return report


def markdown(rows, report, base, choices=None) -> str:
    from dess.studies.plots import fault_text

    def get(label):
        return next(r for r in rows if r["label"] == label)
    is_paper = report.get("paper_scenario", False)
    P = PAPER_CCT_S
    paper = {"open loop": "unstable at 0.1 s", "MB-PSS (PSS4B)": fmt_s(P["pss"]), "PFL": fmt_s(P["pfl"]),
             "coop (eq. 15)": fmt_s(P["coop"])}
    ms = f"{base.clear_s * 1e3:.0f} ms"
    lines = [
        "# dess paper --model detailed — the paper's comparison on the detailed model",
        "",
        f"Machines: {base.machine.upper()} (plant_server/data/machines_detailed.csv), exciter {base.exciter} on all ten "
        f"machines, governors {'on' if base.governor else 'off'}, D = {base.D_pu:g}. Fault: {fault_text(base, clear=False)}. "
        f"CCT criterion: max rotor-angle spread < "
        f"{base.max_angle_deg:g} deg over {base.tf_s:g} s, resolution {rows[0]['tol_s'] * 1e3:g} ms. Storage: "
        f"{'terminal-bus current injection' if base.storage_model == 'terminal' else 'swing-equation storage model'}, "
        f"limit {base.limit_frac * 100:g} % of P_m, Ts = {base.Ts_s:.4f} s, gains k_p = {base.k_p:.4f}, k_i = {base.k_i:g}, "
        f"k_cp = {base.k_cp:.4f}, k_ci = {base.k_ci:g}, {base.topology} graph, anti-windup {base.anti_windup}. "
        "As in the paper, the MB-PSS is off in the storage rows unless the row says + MB-PSS.",
        "",
        f"The table runs every configuration below (each row sets controller, PSS and integrator). Featured run "
        f"(controller {base.controller}, PSS {base.pss}, {base.integrator} integral; set with --controller, --pss, "
        "--integrator): Fig. 4 and Fig. 6 show it; Fig. 5 sweeps every controller on its settings.",
        "",
        ("This is the paper's scenario: the paper's CCTs (Sec. IV) are shown beside ours." if is_paper else
         f"Not the paper's scenario ({'; '.join(report.get('differs_from_paper', []))}): the paper's numbers are not "
         "shown (they are for the fault at bus 17 at 0.5 s cleared by opening line 16-17, a 10-s horizon, the "
         "paper's gains)."),
        "",
        "## Critical clearing time",
        "",
        "| controller | " + ("paper (Simulink) | " if is_paper else "") + f"ours, detailed model | stable at {ms} | "
        f"stabilisation time at {ms} | sampled-data spectral radius |",
        "|---|" + ("---|" if is_paper else "") + "---|---|---|---|",
    ]
    for r in rows:
        st = r["stabilization_time_s"]
        rho = r["sampled_spectral_radius"]
        lines.append(f"| {r['label']} | " + (f"{paper.get(r['label'], '—')} | " if is_paper else "") +
                     f"{cct_cell(r)} | {r['stable_at_clear']} | "
                     f"{stabilisation_text(st, base)} | "
                     f"{rho:.4f}{' (unstable)' if rho > 1 + 1e-9 else ''} |")
    pss, pfl, coop, op = get("MB-PSS (PSS4B)"), get("PFL"), get("coop (eq. 15)"), get("open loop")
    p1a, loc = get("conventional PSS (PSS1A)"), get("local PI")
    c = cct_sort_key
    storage = sorted([("PFL", pfl), ("local PI", loc), ("coop", coop)], key=lambda x: -c(x[1]))
    order = " > ".join(f"{n} ({cct_cell(r)})" for n, r in storage)
    paper_order = c(coop) > c(pfl) > c(pss)
    same_1a = pss["status"] == p1a["status"] == "found" and abs(c(p1a) - c(pss)) <= 2 * rows[0]["tol_s"]
    if choices is not None:
        from dess.studies.paper_choices import markdown as choices_markdown
        lines += choices_markdown(choices)
    lines += [
        "",
        "## Notes on each difference",
        "",
        f"- **Open loop.** {'Unstable' if not op['stable_at_clear'] else 'Stable'} at {ms}"
        f"{' (the paper: unstable)' if is_paper else ''}. Max Re of the open loop {op['continuous_max_real']:.3f} 1/s"
        + ((": with the high-gain static exciters and no stabiliser the pre-fault equilibrium has growing "
            "electromechanical modes (Fig. 6, middle), so any disturbance grows and the CCT over "
            f"{base.tf_s:g} s is {cct_cell(op)}: the limit is the horizon, not a first swing.")
           if op["continuous_max_real"] > 1e-7 else f"; CCT {cct_cell(op)}."),
        f"- **MB-PSS.** Ours {cct_cell(pss)}"
        + (f" vs {P['pss']:g} s (difference {(pss['cct_s'] - P['pss']) * 1e3:+.0f} ms)"
           if is_paper and pss["status"] == "found" else "")
        + f". The conventional PSS1A gives {cct_cell(p1a)}"
        f"{' (the same: the stabiliser type hardly matters for the first swing)' if same_1a else ''}. Causes of "
        "differences from the paper we know of: our machine data are the Athay/Pai transient data with sub-transient "
        "data of our choosing (the SimPowerSystems benchmark script's x'' and T'' are non-physical, see "
        "plant_server/data/machines_detailed.csv), loads are constant admittances, and the PSS4B output limits are "
        "ours (±0.15 pu total; the paper states none).",
        f"- **Storage controllers without a PSS.** Ours: {order}"
        + (f"; the paper: coop {P['coop']:g} s > PFL {P['pfl']:g} s > MB-PSS {P['pss']:g} s — the paper's ordering is "
           f"{'reproduced' if paper_order else 'not reproduced'} here" if is_paper else "")
        + f". Without a PSS the storage ({base.limit_frac * 100:g} % of P_m) must also damp the exciter-driven modes. "
        "Sampled-data spectral radii (ZOH, controller "
        f"as implemented): PFL {pfl['sampled_spectral_radius']:.4f}, coop forward-Euler "
        f"{coop['sampled_spectral_radius']:.4f}, coop backward-Euler "
        f"{get('coop, backward-Euler integral')['sampled_spectral_radius']:.4f} (> 1: small-signal unstable once "
        "sampled; saturation bounds it in the runs; Fig. 6, right).",
        f"- **Storage controllers with the MB-PSS on.** PFL {cct_cell(get('PFL + MB-PSS'))}, local "
        f"{cct_cell(get('local PI + MB-PSS'))}, coop {cct_cell(get('coop + MB-PSS'))} (backward integral "
        f"{cct_cell(get('coop + MB-PSS, backward integral'))}); the MB-PSS alone: {cct_cell(pss)}.",
        "",
        f"## What moves the MB-PSS CCT (measured, one change at a time, resolution {rows[0]['tol_s'] * 1e3:g} ms; "
        "not used to tune anything)",
        "",
        "| change | MB-PSS CCT |",
        "|---|---|",
    ]
    sens = report.get("mbpss_sensitivity") or []
    lines += [f"| {r['label']} | {cct_cell(r)} |" for r in sens]
    if sens and sens[0].get("status") == "found" and len(sens) > 1:
        ref = sens[0]
        big = max(sens[1:], key=lambda r: abs(c(r) - c(ref)))
        efd = np.array(report["efd0_pu"])
        k = int(np.argmax(efd))
        lines += ["", f"Largest effect: {big['label']} ({cct_cell(big)} against {cct_cell(ref)}). The static "
                  f"exciters start at E_fd = {efd.min():.1f}-{efd.max():.1f} pu (the most loaded field: unit at bus "
                  f"{report['gen_buses'][k]}, {efd[k]:.2f} pu), so a ±5 pu ceiling leaves little field forcing on some "
                  "units; the paper does not give its machines' initial E_fd or ceilings beyond the block's ±5 pu.", ""]
    lines += [
        "## What is not the Simulink model",
        "",
        "Phasor (RMS) simulation, network as in the classical model "
        "(MATPOWER case39, constant-admittance loads), no saturation, R_a = 0; the Simulink machines are "
        "6th-order with their own data and the loads/network representation of that model may differ.",
        "",
        f"Produced in {report['wall_time_s']:.1f} s. Figures: fig4.png (angles, speeds and storage power, "
        f"{base.controller} cleared after {ms}), fig5.png (stabilisation vs clearing time), fig6.png (eigenvalues: "
        "all modes, the electromechanical modes, the sampled-data loop in the z-plane).",
        "",
    ]
    return "\n".join(lines)
