"""``dess paper --model detailed``: the paper's five-way comparison (open loop, MB-PSS, PFL, local, coop) on the
detailed model, beside the paper's numbers. Called by dess.paper.run_paper when the scenario's model is
"detailed" (see /tmp/detailed_requests.md); writes report.md, results.json, fig4.png, fig5.png, fig6.png."""
from __future__ import annotations

from dess.rtutil import atomic_write_text

import sys
import time
from pathlib import Path

import numpy as np

PAPER_CCT_S = {"pss": 0.235, "pfl": 0.26, "coop": 0.27}      # Sec. IV of the paper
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
    ("reference (same bisection as the rows below; ±1 ms)", {}, {}),
    ("exciter ceiling E_fd in [-10, 10] instead of [-5, 5]", {}, {"param_overrides": {"VRMAX": 10.0, "VRMIN": -10.0}}),
    ("PSS4B output limits removed", {}, {"pss_settings": {"VLMAX": 9.0, "VIMAX": 9.0, "VHMAX": 9.0, "VSMAX": 9.0}}),
    ("two-axis machines instead of GENROU", {"machine": "twoaxis"}, {}),
    ("TGOV1 governors on", {"governor": True}, {}),
    ("instability criterion 360 deg instead of 180 deg", {"max_angle_deg": 360.0}, {}),
]


def plant_cct(sc, tol=1e-3, lo=0.0, hi=0.5, **plant_kw) -> float | None:
    """CCT by bisection with DetailedPlant keyword arguments (no storage control: controller none/pss)."""
    from .plant import DetailedPlant

    def stable(c):
        p = DetailedPlant(sc.replace(clear_s=c), stop_when_unstable=True, **plant_kw)
        z = np.zeros(p.n_gen)
        while not p.done:
            p.advance(z)
        return p.result().summary()["stable"]
    lo = max(lo, tol)
    if not stable(lo):
        return None
    if stable(hi):
        return hi
    while hi - lo > tol:
        m = 0.5 * (lo + hi)
        if stable(m):
            lo = m
        else:
            hi = m
    return round(lo, 3)


def _fmt(x, nd=3):
    return "—" if x is None else f"{x:.{nd}f} s"


def run_paper_detailed(base, out: Path, tol: float = 1e-3, quiet: bool = False) -> dict:
    from dess.cmd_physics import write_json
    from dess.experiments import cct, clearing_sweep, stderr_progress
    from dess.plots import fig4, fig5, fig6
    from dess.sim import simulate
    from .linear import eig_detailed
    t0 = time.time()
    log = (lambda *a: None) if quiet else (lambda *a: sys.stderr.write(" ".join(map(str, a)) + "\n"))
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    base = base.replace(model="detailed")
    rows = []
    for label, ctrl, pss, integ in CONFIGS:
        sc = base.replace(controller=ctrl, pss=pss, integrator=integ)
        prog = None if quiet else stderr_progress(f"CCT detailed {label:34s}")
        r = cct(sc, tol=tol, progress=prog)
        if prog:
            prog.close()
        s = simulate(sc).summary()
        ev = eig_detailed(sc)
        rows.append({"label": label, "controller": ctrl, "pss": "pss4b" if ctrl == "pss" and pss == "none" else pss,
                     "integrator": integ, **r.to_dict(), "stable_at_clear": s["stable"],
                     "stabilization_time_s": s["stabilization_time_s"], "max_freq_dev_hz": s["max_freq_dev_hz"],
                     "final_freq_dev_hz": s["final_freq_dev_hz"], "saturated_time_s": s["saturated_time_s"],
                     "continuous_max_real": ev["closed_max_real"],
                     "sampled_spectral_radius": ev["sampled_spectral_radius"]})
    ccts = [r["cct_s"] for r in rows if r["cct_s"] is not None]
    hi = max(ccts + [base.clear_s]) + 0.02
    clear_times = np.round(np.arange(0.05, hi + 1e-9, 0.005), 4)
    sweeps = {}
    for name, ctrl, pss in FIG5:
        sc = base.replace(controller=ctrl, pss=pss)
        prog = None if quiet else stderr_progress(f"Fig. 5 sweep {name:8s}")
        sweeps[name] = clearing_sweep(sc, clear_times, progress=prog)
        if prog:
            prog.close()
    fig5(sweeps, out / "fig5.png", note="detailed model (GENROU, static exciters, storage at the terminal buses); "
                                        "runs that never settle within ±0.05 Hz are omitted")
    sens = []
    for label, changes, kw in SENSITIVITY:
        sens.append({"label": label, "cct_s": plant_cct(base.replace(controller="pss", pss="none", **changes),
                                                          tol=tol, **kw)})
        log(f"MB-PSS CCT, {label}: {sens[-1]['cct_s']}")
    res = simulate(base)
    fig4(res, out / "fig4.png")
    e = eig_detailed(base)
    fig6(e["open"], e["closed"], out / "fig6.png", label=f"{base.controller}, {base.topology} graph, detailed")
    from .plant import DetailedPlant
    p0 = DetailedPlant(base.replace(fault_bus=None, trip=[], tf_s=base.Ts_s))
    report = {"model": "detailed", "cct": rows, "mbpss_sensitivity": sens,
              "efd0_pu": [float(x) for x in p0.efd0], "gen_buses": [int(b) for b in p0.case.gen_buses],
              "eig": {k: e[k] for k in ("open_max_real", "closed_max_real", "closed_asymptotically_stable",
                                        "sampled_spectral_radius", "n_states")},
              "fig5": {c: [{"clear_s": r["clear_s"], "stable": r["stable"],
                            "stabilization_time_s": r["stabilization_time_s"]} for r in v] for c, v in sweeps.items()},
              "scenario": base.to_dict(), "paper_cct_s": PAPER_CCT_S, "wall_time_s": round(time.time() - t0, 2)}
    write_json(out / "results.json", report)
    atomic_write_text(out / "report.md", markdown(rows, report, base))
    log(f"wrote {out}/report.md, results.json, fig4.png, fig5.png, fig6.png")
    return report


def markdown(rows, report, base) -> str:
    def get(label):
        return next(r for r in rows if r["label"] == label)
    paper = {"open loop": "unstable at 0.1 s", "MB-PSS (PSS4B)": "0.235 s", "PFL": "0.260 s", "coop (eq. 15)": "0.270 s"}
    lines = [
        "# dess paper --model detailed — the paper's comparison on the detailed model",
        "",
        f"Machines: {base.machine.upper()} (plant_server/data/machines_detailed.csv), exciter {base.exciter} on all ten "
        f"machines, governors {'on' if base.governor else 'off'}, D = {base.D_pu:g}. Fault: solid three-phase at bus "
        f"{base.fault_bus} at {base.t_fault_s} s, cleared by opening line(s) "
        f"{', '.join('-'.join(map(str, l)) for l in base.trip)}. CCT criterion: max rotor-angle spread < "
        f"{base.max_angle_deg:g} deg over {base.tf_s:g} s, resolution {rows[0]['tol_s'] * 1e3:g} ms. Storage: "
        f"terminal-bus current injection, limit {base.limit_frac * 100:g} % of P_m, Ts = {base.Ts_s:.4f} s, the paper's "
        "gains. As in the paper, the MB-PSS is off in the storage rows unless the row says + MB-PSS.",
        "",
        "## Critical clearing time",
        "",
        "| controller | paper (Simulink) | ours, detailed model | stable at 100 ms | stabilisation time at 100 ms | "
        "sampled-data spectral radius |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        st = r["stabilization_time_s"]
        rho = r["sampled_spectral_radius"]
        lines.append(f"| {r['label']} | {paper.get(r['label'], '—')} | {_fmt(r['cct_s'])} | {r['stable_at_clear']} | "
                     f"{'never within ±0.05 Hz' if st is None else f'{st:.2f} s'} | "
                     f"{rho:.4f}{' (unstable)' if rho > 1 + 1e-9 else ''} |")
    pss, pfl, coop, op = get("MB-PSS (PSS4B)"), get("PFL"), get("coop (eq. 15)"), get("open loop")
    p1a, loc = get("conventional PSS (PSS1A)"), get("local PI")

    def c(r):
        return -1.0 if r["cct_s"] is None else r["cct_s"]
    storage = sorted([("PFL", pfl), ("local PI", loc), ("coop", coop)], key=lambda x: -c(x[1]))
    order = " > ".join(f"{n} ({_fmt(r['cct_s'])})" for n, r in storage)
    paper_order = c(coop) > c(pfl) > c(pss)
    same_1a = abs(c(p1a) - c(pss)) <= 2 * rows[0]["tol_s"]
    lines += [
        "",
        "## Notes on each difference",
        "",
        f"- **Open loop.** {'Unstable' if not op['stable_at_clear'] else 'Stable'} at {base.clear_s * 1e3:.0f} ms "
        f"(the paper: unstable). On our model the reason is small-signal: with the high-gain static exciters "
        f"(K_a = 200) and no stabiliser the pre-fault equilibrium has growing electromechanical modes (max Re of the "
        f"open loop {op['continuous_max_real']:.3f} 1/s), so any disturbance grows and the CCT over {base.tf_s:g} s is "
        f"only {_fmt(op['cct_s'])}: the limit is the horizon, not a first swing.",
        f"- **MB-PSS.** Ours {_fmt(pss['cct_s'])} vs 0.235 s (difference {(c(pss) - 0.235) * 1e3:+.0f} ms). The PSS4B "
        f"damps every mode and the CCT becomes a first-swing limit; the conventional PSS1A gives {_fmt(p1a['cct_s'])}"
        f"{' (the same: the stabiliser type hardly matters for the first swing)' if same_1a else ''}. Causes of the "
        "difference we know of: our machine data are the Athay/Pai transient data with sub-transient data of our "
        "choosing (the SimPowerSystems benchmark script's x'' and T'' are non-physical, see "
        "plant_server/data/machines_detailed.csv), loads are constant admittances, and the PSS4B output limits are "
        "ours (±0.15 pu total; the paper states none).",
        f"- **Storage controllers without a PSS.** Ours: {order}; the paper: coop 0.27 s > PFL 0.26 s > MB-PSS "
        f"0.235 s — the paper's ordering is {'reproduced' if paper_order else 'not reproduced'} here. Without a PSS the "
        "storage (10 % of P_m) must also damp the exciter-driven modes. Sampled-data spectral radii (ZOH, controller "
        f"as implemented): PFL {pfl['sampled_spectral_radius']:.4f}, coop forward-Euler "
        f"{coop['sampled_spectral_radius']:.4f}, coop backward-Euler "
        f"{get('coop, backward-Euler integral')['sampled_spectral_radius']:.4f} (> 1: small-signal unstable once "
        "sampled; saturation bounds it in the runs).",
        f"- **Storage controllers with the MB-PSS on.** PFL {_fmt(get('PFL + MB-PSS')['cct_s'])}, local "
        f"{_fmt(get('local PI + MB-PSS')['cct_s'])}, coop {_fmt(get('coop + MB-PSS')['cct_s'])} (backward integral "
        f"{_fmt(get('coop + MB-PSS, backward integral')['cct_s'])}): a few ms to tens of ms above the MB-PSS alone.",
        "",
        "## What moves the MB-PSS CCT (measured, one change at a time; not used to tune anything)",
        "",
        "| change | MB-PSS CCT |",
        "|---|---|",
    ]
    lines += [f"| {r['label']} | {_fmt(r['cct_s'])} |" for r in report.get("mbpss_sensitivity", [])]
    ref = sens[0]["cct_s"] if (sens := report.get("mbpss_sensitivity")) else None
    if sens and ref is not None:
        big = max(sens[1:], key=lambda r: abs((r["cct_s"] or 0.0) - ref))
        efd = np.array(report["efd0_pu"])
        k = int(np.argmax(efd))
        lines += ["", f"Largest effect: {big['label']} ({_fmt(big['cct_s'])} against {_fmt(ref)}). The static "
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
        f"Produced in {report['wall_time_s']:.1f} s. Figures: fig4.png (angles and speeds, {base.controller} at "
        f"{base.clear_s * 1e3:.0f} ms), fig5.png (stabilisation vs clearing time), fig6.png (eigenvalues).",
        "",
    ]
    return "\n".join(lines)
