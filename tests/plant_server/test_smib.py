"""Single machine against an infinite bus: CCT equals the equal-area critical clearing time."""
from pathlib import Path

import numpy as np

from dess.studies.experiments import cct
from dess.config.scenario import Scenario
from plant_server.case import load_case
from plant_server.plant import Plant

DATA = Path(__file__).resolve().parents[1] / "data" / "smib"


def test_equal_area_cct_within_1ms():
    case = load_case(DATA, prefix="smib", machines="smib_machines.csv")
    sc = Scenario(controller="none", topology="none", fault_bus=1, trip=[[1, 2, "1"]], t_fault_s=0.1,
                  tf_s=5.0)                         # one of the two parallel lines 1-2
    p = Plant(sc, case=case).params
    E1, E2 = p.Emag
    Pm, H = p.Pm[0], 5.0
    X_post = 0.3 + 0.5 + 1e-4                        # x'_d + one line + infinite bus's x'_d
    P2 = E1 * E2 / X_post
    d0 = p.delta0[0] - p.delta0[1]
    d_max = np.pi - np.arcsin(Pm / P2)
    # equal areas with P_e = 0 during the bolted terminal fault
    d_cr = np.arccos((Pm * (d_max - d0) + P2 * np.cos(d_max)) / P2)
    M = 2 * H / (2 * np.pi * 60)
    t_cr = np.sqrt(2 * M * (d_cr - d0) / Pm)
    r = cct(sc, tol=1e-4, case=case)
    assert r.lo_s <= t_cr + 1e-3 and r.hi_s >= t_cr - 1e-3
    assert abs(r.cct_s - t_cr) < 1e-3
