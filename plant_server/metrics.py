"""Run metrics: stability, stabilisation time, extremes, storage use.

Stability criterion (settable in the scenario): the run is stable when the largest rotor-angle
difference between any two machines stays below ``max_angle_deg`` over the whole horizon tf.

Stabilisation time, measured from the first event of the timeline (fault inception). The paper
(Sec. IV): "the time between fault inception and the time when
the speed of all generators is returned to the synchronous frequency of 60 Hz within a tolerance
of 0.05 Hz". Read on a finite record, "returned" needs a rule for the end of the data; ours: the
instant T after which every machine's speed stays within 60 +/- ``freq_band_hz`` Hz up to tf,
counted only if the data show it held there for at least ``settle_dwell_s`` (T + dwell <= tf);
otherwise the run is "not settled by tf" (None). So an answer never rests on data beyond the
horizon: a longer horizon can only confirm it (same T) or, if the speeds leave the band again
after tf, replace it. (Before, "settled" meant inside the band at the last sample: a speed
passing through the band just before tf counted, and one run gave 9.47 s at tf 10, never at tf
15 and 19.35 s at tf 20.) None too when the run is unstable. With classical machines and no
governors the post-fault frequency of the whole system can drift (loads are constant
admittances, nothing restores P_m = P_load), so a run can be stable by the angle criterion and
still never enter the band: ``final_freq_dev_hz`` shows the drift.
"""
from __future__ import annotations

import math

import numpy as np

from plant_server.case import case_name

TWO_PI = 2 * np.pi


def stabilization_time(t: np.ndarray, d_omega: np.ndarray, t_fault: float, band_hz: float,
                       dwell_s: float = 0.0):
    """Seconds from ``t_fault`` to the instant after which every machine stays within ``band_hz``
    up to t[-1], if it stayed there at least ``dwell_s`` (else None: not settled by t[-1])."""
    dev = np.max(np.abs(d_omega), axis=1) / TWO_PI          # Hz, worst machine, per row
    out = dev > band_hz
    after = t >= t_fault - 1e-12
    idx = np.nonzero(out & after)[0]
    if len(idx) == 0:
        t_in = float(t_fault)                               # never left the band after the fault
    elif idx[-1] == len(t) - 1:
        return None                                          # outside at the last sample
    else:
        r = idx[-1]                                          # last row outside the band
        # linear interpolation of the crossing back into the band between rows r and r+1
        d0, d1 = dev[r], dev[r + 1]
        frac = (d0 - band_hz) / (d0 - d1) if d0 != d1 else 1.0
        t_in = float(t[r] + frac * (t[r + 1] - t[r]))
    if t[-1] - t_in < dwell_s - 1e-9:
        return None                                          # inside, but not for the dwell yet
    return t_in - t_fault


def stabilisation_text(st, of) -> str:
    """The one wording of a stabilisation time, in every output: the time, or "not settled by
    tf". ``of``: the run's scenario, or its summary (:func:`summarize`)."""
    if st is not None:
        return f"{st:.2f} s"
    if isinstance(of, dict):                                 # a summary (an older one may lack these)
        tf, band, dwell = of.get("horizon_s"), of.get("stabilisation_band_hz"), of.get("stabilisation_dwell_s")
        if None in (tf, band, dwell):
            return "not settled by tf"
    else:
        tf, band, dwell = of.tf_s, of.freq_band_hz, of.settle_dwell_s
    return f"not settled by tf = {tf:g} s (±{band:g} Hz, {dwell:g}-s dwell)"


def stabilisation_definition(sc) -> str:
    return (f"from fault inception until every speed stays within 60 ± {sc.freq_band_hz:g} Hz up to tf, "
            f"held for at least {sc.settle_dwell_s:g} s before tf = {sc.tf_s:g} s")


def in_service(res) -> np.ndarray | None:
    """(n_rows, n_gen) bool: the machine is in service at that row; None when all are always."""
    out = getattr(res, "gen_out_s", None)
    if out is None or not np.isfinite(out).any():
        return None
    return res.t[:, None] < out[None, :] - 1e-12


def diverged_row(res, on=None) -> int | None:
    """The first row at which an in-service machine's angle or speed is not finite (the explicit
    integrator diverged: e.g. --D 1e6 is far stiffer than the RK4 step dt_max_s integrates), else
    None. The angle and frequency metrics are then nan (null in JSON: dess.config.files.to_json),
    not numbers of the rows before it, which are already the blow-up (1e300 deg); the run is not
    stable, and ``diverged_at_s`` says when."""
    bad = ~(np.isfinite(res.delta) & np.isfinite(res.d_omega))
    if on is not None:
        bad &= on
    rows = bad.any(axis=1)
    return int(np.argmax(rows)) if rows.any() else None


def summarize(res) -> dict:
    from dess.config.events import first_event_time
    sc = res.scenario
    on = in_service(res)                        # a tripped machine leaves the metrics with the grid
    bad = diverged_row(res, on)
    n = len(res.t) if bad is None else max(bad, 1)      # the rows the metrics are taken over
    t, d_omega = res.t[:n], res.d_omega[:n]
    delta = res.delta[:n] if on is None else np.where(on[:n], res.delta[:n], np.nan)
    spread = np.nanmax(delta, axis=1) - np.nanmin(delta, axis=1)
    max_spread_deg = float(np.rad2deg(np.max(spread)))
    stable = bool(bad is None and res.unstable_time_s is None and max_spread_deg < sc.max_angle_deg)
    t_first = first_event_time(sc)
    t_ref = t_first if t_first is not None else 0.0
    st = stabilization_time(t, d_omega, t_ref, sc.freq_band_hz, sc.settle_dwell_s) if stable else None
    Ps = res.P_s                                # (n_steps, n_gen) storage pu, as applied
    lim_k = getattr(res, "limit_k", None)         # a timeline that changed the limit: each step's
    lim = res.limit_pu[None, :] if lim_k is None else lim_k
    sat = np.abs(Ps) >= lim * (1 - 1e-9)
    if on is not None:                          # no storage at a machine out of service
        sat &= res.t_k[:, None] < res.gen_out_s[None, :] - 1e-12
    Ts = sc.Ts_s
    H = res.inertia_s
    Hon = H if on is None else H * on[-1]                # the centre of inertia of the machines in service
    coi = (d_omega[-1] @ Hon) / Hon.sum()
    if bad is not None:
        max_spread_deg = coi = math.nan
    return {
        **storage_fields(res),
        **({} if bad is None else {"diverged_at_s": float(res.t[bad])}),
        "stable": stable,
        "stabilization_time_s": st,
        "max_angle_spread_deg": max_spread_deg,
        "max_freq_dev_hz": math.nan if bad is not None else float(np.max(np.abs(d_omega)) / TWO_PI),
        "final_freq_dev_hz": float(coi / TWO_PI),
        "unstable_at_s": res.unstable_time_s,
        "t_end_s": float(res.t[-1]),
        "storage_energy_MJ": float(np.sum(np.abs(Ps)) * Ts * sc.base_mva),
        "storage_energy_MJ_per_agent": [float(x) for x in np.sum(np.abs(Ps), axis=0) * Ts * sc.base_mva],
        "saturated_time_s": float(np.sum(sat) * Ts),
        "saturated_time_s_per_agent": [float(x) for x in np.sum(sat, axis=0) * Ts],
        "clipped": int(res.clipped),
        "criterion": f"max rotor-angle spread < {sc.max_angle_deg:g} deg over {sc.tf_s:g} s",
        "stabilisation": stabilisation_definition(sc),
        "stabilisation_band_hz": sc.freq_band_hz,
        "stabilisation_dwell_s": sc.settle_dwell_s,
        "horizon_s": sc.tf_s,
        "controller": sc.controller,
        **controller_fields(sc),
        "topology": sc.topology,
        "storage_model": sc.storage_model,
        "model": sc.model,
        "case": case_name(getattr(sc, "case", "ieee39")),
    }


def storage_fields(res) -> dict:
    """A storage device with states (plant_server.storage): per unit, the energy it gave
    (E(0) - E(end), MWh; negative: it charged) and its lowest state of charge; null for a unit
    with unlimited energy. Nothing for the paper's ideal device (its summary as before)."""
    if getattr(res, "soc", None) is None:
        return {}
    used = [None if not np.isfinite(x) else float(x) for x in res.energy_used_mwh]
    soc = res.soc
    low = [None if not np.isfinite(soc[:, i]).any() else float(np.nanmin(soc[:, i])) for i in range(soc.shape[1])]
    return {"storage_energy_used_MWh_per_unit": used, "storage_soc_min_per_unit": low}


def controller_fields(sc) -> dict:
    """``controller_plugin`` (spec, parameters, source hash) for a plug-in controller or a
    built-in given --param; nothing for a plain built-in (its outputs as before)."""
    from agents.plugins import plugin_info
    info = plugin_info(sc)
    return {} if info is None else {"controller_plugin": info}
