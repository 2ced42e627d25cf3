"""ESDC2A against ANDES 2.0 on Kundur (validation/andes_models.py esdc2a0, esdc2aw) and WECC 179-bus with every record
of wecc_full.dyr against ANDES (validation/andes_wecc.py). The case files are read from the installed ANDES (test
extras); the references are stored in tests/data, ANDES does not run here."""
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from dess.config.scenario import Scenario
from plant_server.detailed import DetailedPlant
from plant_server.detailed import layout as L

DATA = Path(__file__).resolve().parents[1] / "data"
sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "validation"))


def _run(sc):
    p = DetailedPlant(sc)
    z = np.zeros(p.n_gen)
    while not p.done:
        p.advance(z)
    return p, p.result()


def _difference_deg(ref, r, gen_ids):
    t = ref["t_s"].to_numpy()
    ours = np.column_stack([np.interp(t, r.t, r.delta[:, i]) for i in range(r.delta.shape[1])])
    return np.degrees(ours - ref[[f"delta_{b}_{m}_rad" for b, m in gen_ids]].to_numpy())


def _kundur(variant, tmp_path, **kw):
    import andes_models as AM
    return Scenario(case=str(AM.RAW), dyr=str(AM.variant_dyr(variant, tmp_path)), model="detailed", controller="none",
                    strict=True, fault_bus=AM.FAULT_BUS, trip=[list(AM.TRIP)], t_fault_s=AM.T_FAULT,
                    clear_s=AM.CLEAR[variant], fault_x_pu=1e-8, tf_s=AM.TF, **kw)


def test_esdc2a_matches_andes_on_kundur_with_limits_out_of_reach(tmp_path):
    """ESDC2A on Kundur's four machines, TR = 0 (ANDES 2.0's ESDC2A has none) and VRMAX/VRMIN +-99 (times V_t):
    within 0.05 deg of ANDES over 5 s (measured 0.010), under --strict."""
    p, r = _run(_kundur("esdc2aw", tmp_path))
    assert p.models["exciter"] == {"ESDC2A": 4} and np.all(p.P[L.P_VRSCALE] == 1) and p.init_residual < 1e-9
    d = _difference_deg(pd.read_csv(DATA / "andes_kundur_esdc2aw.csv", comment="#"), r, p.case.gen_ids)
    assert np.abs(d).max() < 0.05


def test_esdc2a_on_its_vt_scaled_limits_differs_from_andes_only_in_common_mode(tmp_path):
    """The same with the record's limits (5.2, -4.16 times V_t), reached during the fault: the machines' angles
    relative to each other within 0.1 deg of ANDES (measured 0.063), all four drifting together by up to 2.44 deg
    by 5 s. The drift is ANDES's: on its limit ANDES's E_fd rises faster than its own equation at its stored values
    (machine 2 over the fault: +0.0581 pu stored, +0.0457 from T_E dE_fd/dt = V_R - K_E E_fd on the stored V_R and
    E_fd; machine 4, never on its limit: equal), and the extra field energy stays in the free-running frequency
    (no governor)."""
    p, r = _run(_kundur("esdc2a0", tmp_path))
    d = _difference_deg(pd.read_csv(DATA / "andes_kundur_esdc2a0.csv", comment="#"), r, p.case.gen_ids)
    assert np.abs(d - d.mean(axis=1, keepdims=True)).max() < 0.1
    assert np.abs(d).max() < 3.0


def test_esdc2a_regulator_state_follows_its_falling_vt_limit(tmp_path):
    """Non-windup limit (IEEE 421.5 Annex E, PSS/E): while V_t sags in the fault the regulator state V_R is held at
    V_t VRMAX, not left where it was when it reached the limit (then the output would jump back up at the clearing
    instead of rising from the limit). Machine 1 at 1/30 s after the fault: V_R 3.419 = 5.2 V_t (3.741 before)."""
    p = DetailedPlant(_kundur("esdc2a0", tmp_path).replace(tf_s=0.6))
    z = np.zeros(p.n_gen)
    seen = 0
    while not p.done:
        p.advance(z)
        if 0.52 < p.t < 0.6:
            vt = p._aux_now()[L.A_VT]
            assert np.all(p.X[L.VR] <= 5.2 * vt + 1e-3), (p.t, p.X[L.VR], 5.2 * vt)
            seen += int(np.any(p.X[L.VR] >= 5.2 * vt - 1e-3))
    assert seen > 0                               # a regulator did sit on its limit
