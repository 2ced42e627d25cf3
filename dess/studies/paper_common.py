"""What both paper reports (:mod:`dess.studies.paper`, :mod:`dess.studies.paper_detailed`)
share: the paper's scenario and its CCTs, and how a CCT is written in a table."""
from __future__ import annotations

from dess.config.scenario import Scenario
from plant_server.case import line_text

PAPER_CCT_S = {"pss": 0.235, "pfl": 0.26, "coop": 0.27}      # Sec. IV of the paper

PAPER_SCENARIO_FIELDS = ("fault_bus", "trip", "t_fault_s", "fault_r_pu", "fault_x_pu", "tf_s", "Ts_s", "limit_frac",
                         "k_p", "k_i", "k_cp", "k_ci", "alpha", "beta", "base_mva", "D_pu", "max_angle_deg",
                         "freq_band_hz", "links_file", "drop", "delay_ms", "jitter_ms")
# not here: what the paper does not state (anti-windup, integrator, storage model: the choices study)


def paper_scenario_differences(sc: Scenario) -> list[str]:
    """The fields in which sc is not the paper's scenario (Scenario() defaults: fault at bus 17 at
    0.5 s, line 16-17 opened, 10-s horizon, the paper's gains, ideal links); [] when it is."""
    ref = Scenario()
    out = []
    for f in PAPER_SCENARIO_FIELDS:
        a, b = getattr(sc, f), getattr(ref, f)
        if f == "trip":
            a, b = sorted(_line_key(l) for l in a), sorted(_line_key(l) for l in b)
        if a != b:
            out.append(f"trip = {', '.join(line_text(l) for l in sc.trip) or 'none'}" if f == "trip"
                       else f"{f} = {getattr(sc, f)}")
    return out


def _line_key(item) -> tuple:
    """A trip item as a sortable key, the two buses in order (A-B is B-A), then the circuit."""
    return (*sorted(int(x) for x in item[:2]), *(str(x) for x in item[2:]))


def fmt_s(x, unit="s", nd=3):
    """A time for a table cell ("—" for none)."""
    return "—" if x is None else f"{x:.{nd}f} {unit}".strip()


def cct_cell(r: dict | None) -> str:
    """A CCT for a table cell from CCTResult.to_dict(): a number only when the search found one."""
    if r is None:
        return "—"
    st = r.get("status", "found" if r.get("cct_s") is not None else "unstable_everywhere")
    if st == "found":
        return fmt_s(r["cct_s"])
    if st == "stable_to_limit":
        return f"stable up to {r.get('stable_up_to_s', r.get('t_max_s')):.3f} s (no CCT)"
    if st == "islanded":
        return "none (trip islands the network)"
    return "none (unstable at every clearing time)"


def cct_sort_key(r: dict) -> float:
    """Order rows by CCT: stable to the search limit above every CCT, no stable time below all."""
    st = r.get("status")
    if st == "found":
        return r["cct_s"]
    if st == "stable_to_limit":
        return r.get("t_max_s", 1.0) + 1.0
    return -1.0


def params_for(base: Scenario, ctrl: str) -> dict:
    """--param / [control.params] belong to the scenario's own controller, not to the others."""
    return base.params if ctrl == base.controller else {}


def fig5_sweeps(base: Scenario, runs, clear_times, out, quiet: bool) -> dict:
    """Fig. 5: a clearing-time sweep per (name, controller, changes) of ``runs``, plus the scenario's own
    controller (named ``spec(params) [hash12]``) when it is none of theirs, and the figure
    (``out``/fig5.png); the sweeps by name."""
    from dess.studies.experiments import clearing_sweep, stderr_progress
    from dess.studies.plots import fig5
    from agents.plugins import label
    if all(ctrl != base.controller for _, ctrl, _ in runs):     # the featured plug-in gets its line too
        runs = [*runs, (label(base), base.controller, {})]
    sweeps = {}
    for name, ctrl, changes in runs:
        sc = base.replace(controller=ctrl, params=params_for(base, ctrl), **changes)
        prog = None if quiet else stderr_progress(f"Fig. 5 sweep {name:8s}")
        sweeps[name] = clearing_sweep(sc, clear_times, progress=prog)
        if prog:
            prog.close()
    fig5(sweeps, out / "fig5.png", sc=base, note=fig5_note(base))
    return sweeps


def fig5_note(sc: Scenario) -> str:
    """The settings a Fig. 5 is drawn on, under its title."""
    return (f"storage at the {'terminal bus' if sc.storage_model == 'terminal' else 'swing equation'}, "
            f"{sc.topology} graph, {sc.integrator}-Euler integral, anti-windup {sc.anti_windup}")


