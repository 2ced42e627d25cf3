"""``dess paper``: the paper's whole comparison, on our model, beside the paper's numbers."""
from __future__ import annotations

from dess.rtutil import atomic_write_text

import sys
import time
from pathlib import Path

import numpy as np

from .cmd_physics import kron_data, write_json
from .experiments import cct, clearing_sweep, eig, stderr_progress
from .plots import fig2, fig4, fig5, fig6
from .scenario import Scenario
from .sim import simulate

PAPER_CCT_S = {"pss": 0.235, "pfl": 0.26, "coop": 0.27}      # Sec. IV of the paper
CONFIGS = [("none", "paper", "forward"), ("local", "paper", "forward"), ("pfl", "paper", "forward"),
           ("coop", "paper", "forward"), ("coop", "paper-connected", "forward"), ("coop", "paper", "backward")]


def _fmt(x, unit="s", nd=3):
    return "—" if x is None else f"{x:.{nd}f} {unit}".strip()


def run_paper(base: Scenario, out: Path, tol: float = 1e-3, quiet: bool = False) -> dict:
    if base.model == "detailed":
        from plant_server.detailed.report import run_paper_detailed
        return run_paper_detailed(base, out, tol=tol, quiet=quiet)
    t0 = time.time()
    log = (lambda *a: None) if quiet else (lambda *a: sys.stderr.write(" ".join(map(str, a)) + "\n"))
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for model in ("terminal", "swing"):
        for ctrl, topo, integ in CONFIGS:
            sc = base.replace(controller=ctrl, topology=topo, storage_model=model, integrator=integ)
            prog = None if quiet else stderr_progress(f"CCT {model:8s} {ctrl:5s} {topo:15s} {integ:8s}")
            r = cct(sc, tol=tol, progress=prog)
            if prog:
                prog.close()
            s = simulate(sc).summary()
            ev = eig(sc)
            rows.append({"storage_model": model, "controller": ctrl, "topology": topo, "integrator": integ,
                         **r.to_dict(), "sampled_spectral_radius": ev["sampled_spectral_radius"],
                         "continuous_max_real": ev["closed_max_real"],
                         "at_clear_s": base.clear_s,
                         "stable_at_clear": s["stable"], "stabilization_time_s": s["stabilization_time_s"],
                         "max_freq_dev_hz": s["max_freq_dev_hz"], "final_freq_dev_hz": s["final_freq_dev_hz"],
                         "saturated_time_s": s["saturated_time_s"]})
    # the horizon matters (D = 0: late loss of synchronism): the same CCTs over 5 s
    short = {}
    for ctrl, topo, integ in CONFIGS:
        sc = base.replace(controller=ctrl, topology=topo, storage_model="terminal", integrator=integ,
                          tf_s=min(5.0, base.tf_s))
        short[(ctrl, topo, integ)] = cct(sc, tol=tol).cct_s
    for r in rows:
        if r["storage_model"] == "terminal":
            r["cct_s_5s_horizon"] = short[(r["controller"], r["topology"], r["integrator"])]
    # Fig. 5: stabilisation time vs clearing time (terminal model, paper graph)
    ccts = [r["cct_s"] for r in rows if r["cct_s"] is not None]
    hi = max(ccts + [base.clear_s]) + 0.02
    clear_times = np.round(np.arange(0.05, hi + 1e-9, 0.005), 4)
    sweeps = {}
    for ctrl in ("none", "local", "pfl", "coop"):
        sc = base.replace(controller=ctrl, topology="paper", storage_model="terminal")
        prog = None if quiet else stderr_progress(f"Fig. 5 sweep {ctrl:5s}")
        sweeps[ctrl] = clearing_sweep(sc, clear_times, progress=prog)
        if prog:
            prog.close()
    fig5(sweeps, out / "fig5.png", note="classical machines, storage at the terminal buses; runs that never "
                                        "settle within ±0.05 Hz are omitted")
    res = simulate(base)
    fig4(res, out / "fig4.png")
    buses, B = kron_data()
    fig2(B, buses, out / "fig2.png")
    e = eig(base)
    fig6(e["open"], e["closed"], out / "fig6.png", label=f"{base.controller}, {base.topology} graph")
    report = {"cct": rows, "eig": {k: e[k] for k in ("open_max_real", "closed_max_real", "closed_asymptotically_stable")},
              "fig5": {c: [{"clear_s": r["clear_s"], "stable": r["stable"],
                            "stabilization_time_s": r["stabilization_time_s"]} for r in v] for c, v in sweeps.items()},
              "scenario": base.to_dict(), "paper_cct_s": PAPER_CCT_S, "wall_time_s": round(time.time() - t0, 2)}
    write_json(out / "results.json", report)
    atomic_write_text(out / "report.md", _markdown(rows, report, base))
    log(f"wrote {out}/report.md, results.json, fig2.png, fig4.png, fig5.png, fig6.png")
    return report


def _markdown(rows, report, base: Scenario) -> str:
    def get(model, ctrl, topo, integ="forward"):
        return next(r for r in rows if r["storage_model"] == model and r["controller"] == ctrl
                    and r["topology"] == topo and r["integrator"] == integ)
    lines = [
        "# dess paper — the comparison of the paper on our model",
        "",
        f"Fault: solid three-phase at bus {base.fault_bus} at {base.t_fault_s} s, cleared by opening line(s) "
        f"{', '.join('-'.join(map(str, l)) for l in base.trip)}. CCT criterion: max rotor-angle spread < "
        f"{base.max_angle_deg:g} deg over a {base.tf_s:g}-s horizon; search resolution {rows[0]['tol_s'] * 1e3:g} ms. "
        f"Storage limit {base.limit_frac * 100:g} % of P_m, sample period {base.Ts_s:.4f} s, gains k_p = {base.k_p:.4f}, "
        f"k_i = {base.k_i:g}, k_cp = {base.k_cp:.4f}, k_ci = {base.k_ci:g} (P_s in pu on {base.base_mva:g} MVA, Δω in rad/s); "
        f"PFL α = {base.alpha:g}, β = {base.beta:g}. Machines: classical, D = {base.D_pu:g}.",
        "",
        "## Critical clearing time",
        "",
        "| controller | paper (Simulink, detailed machines) | ours: storage at terminal bus, paper graph | ours: terminal, connected graph | ours: older swing-equation storage model | ours: terminal, paper graph, 5-s horizon |",
        "|---|---|---|---|---|---|",
    ]
    for ctrl, label in (("none", "open loop"), ("local", "local PI (no links)"), ("pfl", "PFL"), ("coop", "cooperative (eq. 15)")):
        paper = PAPER_CCT_S.get(ctrl)
        t_p = get("terminal", ctrl, "paper")["cct_s"]
        t_c = get("terminal", ctrl, "paper-connected")["cct_s"] if ctrl == "coop" else None
        s_p = get("swing", ctrl, "paper")["cct_s"]
        lines.append(f"| {label} | {_fmt(paper) if paper else ('unstable at 0.1 s' if ctrl == 'none' else 'not reported')} | "
                     f"{_fmt(t_p)} | {_fmt(t_c) if ctrl == 'coop' else '(no links)'} | {_fmt(s_p)} | "
                     f"{_fmt(get('terminal', ctrl, 'paper').get('cct_s_5s_horizon'))} |")
    lines.append(f"| cooperative, backward-Euler integral | {_fmt(PAPER_CCT_S['coop'])} | {_fmt(get('terminal', 'coop', 'paper', 'backward')['cct_s'])} | "
                 f"— | {_fmt(get('swing', 'coop', 'paper', 'backward')['cct_s'])} | "
                 f"{_fmt(get('terminal', 'coop', 'paper', 'backward').get('cct_s_5s_horizon'))} |")
    lines.append(f"| MB-PSS | {_fmt(PAPER_CCT_S['pss'])} | needs excitation dynamics (`dess paper --model detailed`) | | | |")
    lines += ["", f"## At the paper's clearing time ({base.clear_s * 1e3:.0f} ms), storage at the terminal bus, paper graph", "",
              "| controller | stable | stabilisation time | max abs Δf | final COI Δf | storage saturated (agent-s) |", "|---|---|---|---|---|---|"]
    for ctrl, topo, integ in CONFIGS:
        r = get("terminal", ctrl, topo, integ)
        lines.append(f"| {ctrl} ({topo}{', ' + integ + ' integral' if ctrl in ('coop', 'local') else ''}) | {r['stable_at_clear']} | "
                     f"{_fmt(r['stabilization_time_s']) if r['stabilization_time_s'] is not None else 'never within ±0.05 Hz'} | "
                     f"{r['max_freq_dev_hz']:.3f} Hz | {r['final_freq_dev_hz']:+.3f} Hz | {r['saturated_time_s']:.1f} |")
    e = report["eig"]
    lines += ["", "## Eigenvalues (Fig. 6) and the sampled-data loop", "",
              f"Open loop: max Re = {e['open_max_real']:.2e} 1/s (a double eigenvalue at 0 with D = 0, as the paper says). "
              f"Closed loop ({base.controller}, {base.topology} graph, continuous time as in eqs. 17-20, no saturation): max Re = "
              f"{e['closed_max_real']:.4f} 1/s → {'asymptotically stable' if e['closed_asymptotically_stable'] else 'not asymptotically stable'}.",
              "", "The paper checks the continuous-time A_c. The controller is sampled every 2/60 s with zero-order hold, so "
              "we also check the sampled-data loop exactly as implemented (spectral radius of the one-period map; > 1 grows):", "",
              "| controller | continuous max Re (1/s) | sampled-data spectral radius |", "|---|---|---|"]
    for ctrl, topo, integ in CONFIGS:
        r = get("terminal", ctrl, topo, integ)
        lines.append(f"| {ctrl} ({topo}{', ' + integ if ctrl in ('coop', 'local') else ''}) | {r['continuous_max_real']:.4f} | "
                     f"{r['sampled_spectral_radius']:.4f}{' (unstable)' if r['sampled_spectral_radius'] > 1 + 1e-9 else ''} |")
    lines += ["", "A spectral radius of exactly 1 is a neutral mode (the common rotor angle with D = 0; for the PI "
              "controllers also the redundant pair integral/angle), not growth. With the forward-Euler integral "
              "(Simulink's default) the cooperative loop at the paper's gains is small-signal *unstable* once sampled, "
              "although its continuous-time eigenvalues are all in the left half-plane; with the backward-Euler "
              "integral it is not. The paper does not say which it used.",
              "", "## Where our model differs from the paper's Simulink model (read before comparing numbers)", "",
              "- **Machines.** Ours are classical (constant E' behind x'_d, eqs. 1-4), with no exciter, AVR, PSS or "
              "governor; the paper's Simulink 39-bus model has detailed machines with excitation systems. Field "
              "dynamics and AVRs add synchronising torque, so classical CCTs are expected to be shorter; the MB-PSS "
              "baseline cannot exist without them (issue 5 adds them).",
              "- **Damping.** D = 0 by default: swings do not decay by themselves and loss of synchronism can "
              "come late, so every CCT here names its horizon; a longer horizon can only lower it.",
              "- **Frequency drift.** With no governors and constant-admittance loads nothing restores the "
              "generation-load balance after the fault, so the centre-of-inertia frequency drifts (final COI Δf in "
              "the table). Runs that are angle-stable may then never enter the ±0.05 Hz band: their stabilisation "
              "time is reported as never (and they are missing from Fig. 5). The integral terms of local/coop fight "
              "this drift and sit at their limits much of the time (saturated agent-seconds).",
              "- **Storage base.** The paper gives its gains in pu without naming the power base; we use the "
              "100 MVA system base (settable: `--base-mva`). On a per-machine base the same gains are up to ten "
              "times stronger in MW and would saturate even more.",
              "- **Communication graph.** Fig. 3 is missing from our copy; the rule as written (two strongest "
              "Kron couplings per agent) splits the agents into two unconnected groups ({1,2,3,8,9,10} and {4,5,6,7}, "
              "agent i at bus 29+i). We report both the literal graph and a connected variant (adds 3-6, the "
              "strongest link between the groups).",
              "- **Discretisation.** Controllers are sampled every 2/60 s with zero-order hold; the integral of "
              "eq. (15) is forward Euler; no anti-windup (the paper states none; `anti_windup = \"clamp\"` is an option).",
              "- **Integral terms and the post-fault equilibrium.** ∫k_ci e_d = k_ci L Δδ holds the *relative* rotor "
              "angles at their pre-fault values, and ∫k_i e_l = k_i Δδ the absolute angles. After line 16-17 is opened "
              "the post-fault equilibrium needs different angle differences, so the storage must keep injecting a steady "
              "power to hold them: in a 30-s run of coop (backward integral) the storage settles at up to ~80 % of its "
              "limit (`dess simulate --tf 30 --integrator backward --out DIR`, setpoints.csv). This, and the drift, "
              "is why coop rarely settles inside the 10-s horizon here.",
              "- **Loads and network** are MATPOWER case39 with loads as constant admittances at their power-flow "
              "voltage; the Simulink model's load and network representation may differ.",
              "", f"Produced by `dess paper` in {report['wall_time_s']:.1f} s. Figures: fig2.png (Kron |B|), "
              "fig4.png (angles and speeds, coop at 100 ms), fig5.png (stabilisation vs clearing time), fig6.png (eigenvalues).", ""]
    return "\n".join(lines)
