"""MATPOWER .m reader and our Newton-Raphson on the cases ANDES ships (andes/cases/matpower),
against MATPOWER's published solution (case14) and ANDES's power flow of the same files
(tests/data/andes_cases_pflow.csv, made by validation/andes_cases.py --pflow)."""
import io
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import andes
from dess.config.errors import UsageError
from dess.config.scenario import Scenario
from plant_server.case import case_for, check_event
from plant_server.cases.matpower import parse_m, read_m
from plant_server.cases.psse_raw import read_raw
from plant_server.powerflow import solve_power_flow

CASES = Path(andes.__file__).parent / "cases"
PFLOW = Path(__file__).resolve().parents[1] / "data" / "andes_cases_pflow.csv"


def andes_pflow(name):
    lines = [ln for ln in PFLOW.read_text().splitlines(keepends=True) if not ln.startswith("#")]
    df = pd.read_csv(io.StringIO("".join(lines)))
    return df[df["case"] == name]


def test_case14_matches_matpowers_published_solution():
    """case14.m carries the solved Vm (3 decimals) and Va (2 decimals) of the IEEE CDF."""
    c = read_m(CASES / "matpower" / "case14.m")
    pf = solve_power_flow(c)
    assert pf.mismatch < 1e-9
    assert np.max(np.abs(pf.Vm - c.bus["Vm_pu"])) < 2e-3
    assert np.max(np.abs(pf.Va_deg - c.bus["Va_deg"])) < 0.02


@pytest.mark.parametrize("name", ["matpower/case5.m", "matpower/case14.m", "matpower/case118.m",
                                  "matpower/case300.m", "ieee39/ieee39.raw", "npcc/npcc.raw"])
def test_newton_raphson_matches_andes(name):
    """case118 and case300's stored voltages were solved with generator Q limits (11 of case300's
    machines are outside them without); ANDES's NR without Q limits is the independent check."""
    c = read_m(CASES / name) if name.endswith(".m") else read_raw(CASES / name)
    pf = solve_power_flow(c)
    ref = andes_pflow(name)
    idx = [c.bus_index(int(b)) for b in ref["bus"]]
    assert np.max(np.abs(pf.Vm[idx] - ref["Vm_pu"].to_numpy())) < 1e-6
    assert np.max(np.abs(pf.Va_deg[idx] - ref["Va_deg"].to_numpy())) < 1e-3


def test_several_generators_on_a_bus_are_separate():
    c = read_m(CASES / "matpower" / "case5.m")
    assert c.gen_ids[:2] == [(1, "1"), (1, "2")]
    pf = solve_power_flow(c)
    assert pf.S_gen[0].real * 100 == pytest.approx(40.0) and pf.S_gen[1].real * 100 == pytest.approx(170.0)


def test_matpower_case_has_no_dynamics_and_bad_files_name_the_line(tmp_path):
    sc = Scenario(case=str(CASES / "matpower" / "case14.m"), fault_bus=4, trip=[[4, 5]])
    with pytest.raises(UsageError, match="no machine dynamics"):
        check_event(case_for(sc), sc)
    with pytest.raises(UsageError, match="--dyr goes with a PSS/E .raw"):
        case_for(sc.replace(dyr="x.dyr"))
    text = (CASES / "matpower" / "case5.m").read_text().replace("\t2\t1\t300\t98.61", "\t2\t1\t3x0\t98.61", 1)
    with pytest.raises(UsageError, match=r"x.m:2\d: mpc.bus value is not a number: '3x0'"):
        parse_m(text, "x.m")
