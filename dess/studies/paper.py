"""``dess paper``: the paper's whole comparison, on our model, beside the paper's numbers."""
from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from dess.config.files import atomic_write_json, atomic_write_text
from dess.config.scenario import Scenario
from dess.studies.experiments import cct, eig, stderr_progress
from dess.studies.kron import kron_data
from dess.studies.paper_common import (PAPER_CCT_S, cct_cell, fig5_sweeps, fmt_s as _fmt,
                                       paper_scenario_differences, params_for)
from dess.studies.plots import control_text, fig2, fig4, fig6, model_text
from dess.studies.simulate import simulate
from plant_server.metrics import controller_fields, stabilisation_text
CONFIGS = [("none", "paper", "forward"), ("local", "paper", "forward"), ("pfl", "paper", "forward"),
           ("coop", "paper", "forward"), ("coop", "paper-connected", "forward"), ("coop", "paper", "backward")]


def featured_text(sc: Scenario) -> str:
    from agents.plugins import label
    return (f"controller {label(sc)}, topology {sc.topology}, storage model {sc.storage_model}, "
            f"{sc.integrator} integral")


def run_paper(base: Scenario, out: Path, tol: float = 1e-3, quiet: bool = False, choices=None) -> dict:
    """Every configuration of CONFIGS (both storage models) for the CCT tables. The scenario's
    controller, topology, storage model and integrator choose the featured run: Fig. 4 and Fig. 6
    show it, Fig. 5 sweeps every controller on its topology, storage model and integrator, and it
    is added to the tables when CONFIGS does not contain it. ``choices``: (executor, study file
    or None for the shipped one) to add the section of the paper's unstated choices
    (dess.studies.paper_choices); None skips it."""
    if base.model == "detailed":
        from dess.studies.paper_detailed import run_paper_detailed
        return run_paper_detailed(base, out, tol=tol, quiet=quiet, choices=choices)
    from agents.plugins import resolve
    if not resolve(base.controller).has_linear:
        from dess.config.errors import UsageError
        raise UsageError(f"controller {base.controller!r} has no linear form (linear(n_neighbours); "
                         "docs/controllers.md): dess paper needs it for its eigenvalue table")
    t0 = time.time()
    log = (lambda *a: None) if quiet else (lambda *a: sys.stderr.write(" ".join(map(str, a)) + "\n"))
    log(f"dess paper: tables run every configuration; featured run (Fig. 4-6): {featured_text(base)}")
    out.mkdir(parents=True, exist_ok=True)
    configs = list(CONFIGS)
    feat = (base.controller, base.topology if base.controller == "coop" else "paper",
            base.integrator if base.controller in ("coop", "local") else "forward")
    if feat not in configs:
        configs.append(feat)
    rows = []
    for model in ("terminal", "swing"):
        for ctrl, topo, integ in configs:
            sc = base.replace(controller=ctrl, params=params_for(base, ctrl), topology=topo, storage_model=model, integrator=integ)
            prog = None if quiet else stderr_progress(f"CCT {model:8s} {ctrl:5s} {topo:15s} {integ:8s}")
            r = cct(sc, tol=tol, progress=prog)
            if prog:
                prog.close()
            s = simulate(sc).summary()
            ev = eig(sc)
            rows.append({"storage_model": model, "controller": ctrl, "topology": topo, "integrator": integ,
                         **r.to_dict(), "describe": r.describe(),
                         "sampled_spectral_radius": ev["sampled_spectral_radius"],
                         "continuous_max_real": ev["closed_max_real"],
                         "at_clear_s": base.clear_s,
                         "stable_at_clear": s["stable"], "stabilization_time_s": s["stabilization_time_s"],
                         "max_freq_dev_hz": s["max_freq_dev_hz"], "final_freq_dev_hz": s["final_freq_dev_hz"],
                         "saturated_time_s": s["saturated_time_s"]})
    # the horizon matters (D = 0: late loss of synchronism): the same CCTs over a shorter horizon
    short_tf = min(5.0, base.tf_s / 2)
    short = {}
    if short_tf > base.t_fault_s + tol:
        for ctrl, topo, integ in configs:
            sc = base.replace(controller=ctrl, params=params_for(base, ctrl), topology=topo, storage_model="terminal", integrator=integ,
                              tf_s=short_tf)
            short[(ctrl, topo, integ)] = cct(sc, tol=tol).to_dict()
    for r in rows:
        if r["storage_model"] == "terminal" and short:
            r["cct_short_horizon"] = short[(r["controller"], r["topology"], r["integrator"])]
    # Fig. 5: stabilisation time vs clearing time, every controller on the featured run's settings
    ccts = [r["cct_s"] for r in rows if r["cct_s"] is not None]
    hi = max(ccts + [base.clear_s]) + 0.02
    clear_times = np.round(np.arange(0.05, hi + 1e-9, 0.005), 4)
    sweeps = fig5_sweeps(base, [(c, c, {}) for c in ("none", "local", "pfl", "coop")], clear_times,
                         out, quiet)
    res = simulate(base)
    fig4(res, out / "fig4.png")
    buses, B = kron_data()
    fig2(B, buses, out / "fig2.png")
    e = eig(base)
    fig6(e["open"], e["closed"], out / "fig6.png", label=f"{base.controller}, {base.topology} graph",
         sampled=e["sampled_eigs"], Ts_s=base.Ts_s,
         title=f"Eigenvalues of the linearised IEEE 39-bus system: {model_text(base)}; {control_text(base)}")
    diffs = paper_scenario_differences(base)
    from dess.studies.paper_choices import section
    ch = section(base, out, choices, quiet)
    report = {"cct": rows, "featured": {"controller": base.controller, **controller_fields(base), "topology": base.topology,
                                        "storage_model": base.storage_model, "integrator": base.integrator},
              "eig": {k: e[k] for k in ("open_max_real", "closed_max_real", "closed_asymptotically_stable",
                                        "sampled_spectral_radius")},
              "short_horizon_s": short_tf if short else None,
              "fig5": {c: [{"clear_s": r["clear_s"], "stable": r["stable"],
                            "stabilization_time_s": r["stabilization_time_s"]} for r in v] for c, v in sweeps.items()},
              "scenario": base.to_dict(), "paper_scenario": not diffs, "differs_from_paper": diffs,
              "wall_time_s": round(time.time() - t0, 2)}
    if not diffs:
        report["paper_cct_s"] = PAPER_CCT_S
    if ch is not None:
        from dess.studies.paper_choices import to_json
        report["choices"] = to_json(ch)
    atomic_write_json(out / "results.json", report)
    atomic_write_text(out / "report.md", _markdown(rows, report, base, configs, ch))
    log(f"wrote {out}/report.md, results.json, fig2.png, fig4.png, fig5.png, fig6.png"
        + (", choices.png" if ch is not None else ""))
    return report


def _markdown(rows, report, base: Scenario, configs=CONFIGS, choices=None) -> str:
    from dess.studies.plots import fault_text, lines_text

    def get(model, ctrl, topo, integ="forward"):
        return next(r for r in rows if r["storage_model"] == model and r["controller"] == ctrl
                    and r["topology"] == topo and r["integrator"] == integ)
    paper = report.get("paper_scenario", False)
    short_tf = report.get("short_horizon_s")
    ft = fault_text(base, clear=False)
    lines = [
        "# dess paper — the comparison of the paper on our model",
        "",
        f"Fault: {ft}. CCT criterion: max rotor-angle spread < "
        f"{base.max_angle_deg:g} deg over a {base.tf_s:g}-s horizon; search resolution {rows[0]['tol_s'] * 1e3:g} ms. "
        f"Storage limit {base.limit_frac * 100:g} % of P_m, sample period {base.Ts_s:.4f} s, gains k_p = {base.k_p:.4f}, "
        f"k_i = {base.k_i:g}, k_cp = {base.k_cp:.4f}, k_ci = {base.k_ci:g} (P_s in pu on {base.base_mva:g} MVA, Δω in rad/s); "
        f"PFL α = {base.alpha:g}, β = {base.beta:g}. Machines: classical, D = {base.D_pu:g}.",
        "",
        f"The tables run every configuration below. Featured run ({featured_text(base)}; set with --controller, "
        "--topology, --storage-model, --integrator): Fig. 4 and Fig. 6 show it; Fig. 5 sweeps every controller on "
        "its topology, storage model and integrator.",
        "",
    ]
    if paper:
        lines += ["This is the paper's scenario: the paper's CCTs (Sec. IV) are shown beside ours.", ""]
    else:
        lines += [f"Not the paper's scenario ({'; '.join(report.get('differs_from_paper', []))}): the paper's "
                  "numbers are not shown (they are for the paper's scenario: the fault at bus 17 at 0.5 s cleared by "
                  "opening line 16-17, a 10-s horizon, the paper's gains, ideal links).", ""]
    short_h = f"ours: terminal, paper graph, {short_tf:g}-s horizon" if short_tf else None
    head = ["controller"] + (["paper (Simulink, detailed machines)"] if paper else []) + \
        ["ours: storage at terminal bus, paper graph", "ours: terminal, connected graph",
         "ours: older swing-equation storage model"] + ([short_h] if short_h else [])
    lines += ["## Critical clearing time", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]

    def row(label, paper_cell, cells):
        return "| " + " | ".join([label] + ([paper_cell] if paper else []) + cells[:len(head) - 1 - paper]) + " |"
    for ctrl, label in (("none", "open loop"), ("local", "local PI (no links)"), ("pfl", "PFL"), ("coop", "cooperative (eq. 15)")):
        pc = PAPER_CCT_S.get(ctrl)
        t = get("terminal", ctrl, "paper")
        lines.append(row(label, _fmt(pc) if pc else ("unstable at 0.1 s" if ctrl == "none" else "not reported"),
                         [cct_cell(t), cct_cell(get("terminal", ctrl, "paper-connected")) if ctrl == "coop" else "(no links)",
                          cct_cell(get("swing", ctrl, "paper")), cct_cell(t.get("cct_short_horizon"))]))
    t = get("terminal", "coop", "paper", "backward")
    lines.append(row("cooperative, backward-Euler integral", _fmt(PAPER_CCT_S["coop"]),
                     [cct_cell(t), "—", cct_cell(get("swing", "coop", "paper", "backward")),
                      cct_cell(t.get("cct_short_horizon"))]))
    for ctrl, topo, integ in configs:
        if (ctrl, topo, integ) in CONFIGS:
            continue
        t = get("terminal", ctrl, topo, integ)
        lines.append(row(f"featured: {ctrl}, {topo} graph, {integ} integral", "—",
                         [cct_cell(t) + f" ({topo} graph)", "—", cct_cell(get("swing", ctrl, topo, integ)),
                          cct_cell(t.get("cct_short_horizon"))]))
    lines.append(row("MB-PSS", _fmt(PAPER_CCT_S["pss"]), ["needs excitation dynamics (`dess paper --model detailed`)",
                                                          "", "", ""]))
    if any(r.get("status") != "found" for r in rows):
        lines += ["", "A cell without a number: the search found no CCT in its range (stable up to the largest "
                  "clearing time tried, or unstable at every one)."]
    if choices is not None:
        from dess.studies.paper_choices import markdown as choices_markdown
        lines += choices_markdown(choices)
    lines += ["", f"## At the clearing time of the scenario ({base.clear_s * 1e3:.0f} ms), storage at the terminal bus", "",
              "| controller | stable | stabilisation time | max abs Δf | final COI Δf | storage saturated (agent-s) |", "|---|---|---|---|---|---|"]
    for ctrl, topo, integ in configs:
        r = get("terminal", ctrl, topo, integ)
        lines.append(f"| {ctrl} ({topo}{', ' + integ + ' integral' if ctrl in ('coop', 'local') else ''}) | {r['stable_at_clear']} | "
                     f"{stabilisation_text(r['stabilization_time_s'], base)} | "
                     f"{r['max_freq_dev_hz']:.3f} Hz | {r['final_freq_dev_hz']:+.3f} Hz | {r['saturated_time_s']:.1f} |")
    e = report["eig"]
    lines += ["", "## Eigenvalues (Fig. 6) and the sampled-data loop", "",
              f"Open loop: max Re = {e['open_max_real']:.2e} 1/s (a double eigenvalue at 0 with D = 0, as the paper says). "
              f"Closed loop ({base.controller}, {base.topology} graph, continuous time as in eqs. 17-20, no saturation): max Re = "
              f"{e['closed_max_real']:.4f} 1/s → {'asymptotically stable' if e['closed_asymptotically_stable'] else 'not asymptotically stable'}; "
              f"sampled-data spectral radius {e['sampled_spectral_radius']:.4f} (Fig. 6, right: the z-plane with the unit circle).",
              "", f"The paper checks the continuous-time A_c. The controller is sampled every {base.Ts_s:.4f} s with zero-order hold, so "
              "we also check the sampled-data loop exactly as implemented (spectral radius of the one-period map; > 1 grows):", "",
              "| controller | continuous max Re (1/s) | sampled-data spectral radius |", "|---|---|---|"]
    for ctrl, topo, integ in configs:
        r = get("terminal", ctrl, topo, integ)
        lines.append(f"| {ctrl} ({topo}{', ' + integ if ctrl in ('coop', 'local') else ''}) | {r['continuous_max_real']:.4f} | "
                     f"{r['sampled_spectral_radius']:.4f}{' (unstable)' if r['sampled_spectral_radius'] > 1 + 1e-9 else ''} |")
    fw, bw = get("terminal", "coop", "paper", "forward"), get("terminal", "coop", "paper", "backward")
    unstable = lambda r: r["sampled_spectral_radius"] > 1 + 1e-9   # noqa: E731
    lines += ["", "A spectral radius of exactly 1 is a neutral mode (the common rotor angle with D = 0; for the PI "
              "controllers also the redundant pair integral/angle), not growth. With the forward-Euler integral "
              f"(Simulink's default) the cooperative loop at these gains is small-signal "
              f"{'*unstable* once sampled' if unstable(fw) else 'stable once sampled'} (ρ = {fw['sampled_spectral_radius']:.4f})"
              f"{', although its continuous-time eigenvalues are all in the left half-plane' if unstable(fw) and fw['continuous_max_real'] < 0 else ''}; "
              f"with the backward-Euler integral it is {'unstable too' if unstable(bw) else 'not'} "
              f"(ρ = {bw['sampled_spectral_radius']:.4f}). The paper does not say which it used.",
              "", "## Where our model differs from the paper's Simulink model (read before comparing numbers)", "",
              "- **Machines.** Ours are classical (constant E' behind x'_d, eqs. 1-4), with no exciter, AVR, PSS or "
              "governor; the paper's Simulink 39-bus model has detailed machines with excitation systems. Field "
              "dynamics and AVRs add synchronising torque, so classical CCTs are expected to be shorter; the MB-PSS "
              "baseline cannot exist without them (`--model detailed` adds them).",
              f"- **Damping.** D = {base.D_pu:g}"
              f"{': swings do not decay by themselves and loss of synchronism can come late' if base.D_pu == 0 else ''}, "
              "so every CCT here names its horizon; a longer horizon can only lower it.",
              "- **Frequency drift.** With no governors and constant-admittance loads nothing restores the "
              "generation-load balance after the fault, so the centre-of-inertia frequency drifts (final COI Δf in "
              f"the table). Runs that are angle-stable may then never enter the ±{base.freq_band_hz:g} Hz band: their "
              "stabilisation time is reported as not settled by tf (Fig. 5 marks them in the row above the curves, apart from "
              "the runs that lose synchronism). The integral terms of local/coop fight "
              "this drift and sit at their limits much of the time (saturated agent-seconds; Fig. 4, bottom).",
              f"- **Storage base.** The paper gives its gains in pu without naming the power base; we use "
              f"{base.base_mva:g} MVA (settable: `--base-mva`). On a per-machine base the same gains are up to ten "
              "times stronger in MW and would saturate even more.",
              "- **Communication graph.** Fig. 3 is missing from our copy; the rule as written (two strongest "
              "Kron couplings per agent) splits the agents into two unconnected groups ({1,2,3,8,9,10} and {4,5,6,7}, "
              "agent i at bus 29+i; Fig. 2, right). We report both the literal graph and a connected variant (adds 3-6, the "
              "strongest link between the groups).",
              f"- **Discretisation.** Controllers are sampled every {base.Ts_s:.4f} s with zero-order hold; the integral of "
              "eq. (15) is forward Euler unless a row says backward; anti-windup "
              f"{base.anti_windup} (the paper states none; the default clamps, since a saturated PI needs an "
              "anti-windup; `--anti-windup none` is the alternative, and the section on the paper's unstated "
              "choices reports both).",
              "- **Integral terms and the post-fault equilibrium.** ∫k_ci e_d = k_ci L Δδ holds the *relative* rotor "
              "angles at their pre-fault values, and ∫k_i e_l = k_i Δδ the absolute angles. "
              + (f"After line{'s' if len(base.trip) > 1 else ''} {lines_text(base.trip)} "
                 f"{'are' if len(base.trip) > 1 else 'is'} opened the post-fault equilibrium needs different angle "
                 "differences, so the storage must keep injecting a steady power to hold them. "
                 if base.trip else "") +
              "This keeps the storage working long after the swings (`dess simulate --tf 30 --integrator backward "
              "--out DIR`, setpoints.csv, shows the steady storage power); that coop does not settle by tf with the "
              "default forward-Euler integral at 2/60 s is the sampled loop's (spectral radius above 1, below): "
              "with the backward-Euler integral or a shorter sampling period it settles (the section on the "
              "unstated choices has every combination).",
              "- **Loads and network** are MATPOWER case39 with loads as constant admittances at their power-flow "
              "voltage; the Simulink model's load and network representation may differ.",
              "", f"Produced by `dess paper` in {report['wall_time_s']:.1f} s. Figures: fig2.png (Kron |B| and the "
              f"derived communication graph), fig4.png (angles, speeds and storage power: {featured_text(base)}, "
              f"cleared after {base.clear_s * 1e3:.0f} ms), fig5.png (stabilisation vs clearing time), "
              "fig6.png (eigenvalues: s-plane and the sampled-data loop in the z-plane).", ""]
    return "\n".join(lines)
