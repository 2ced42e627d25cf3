"""REPCA1, the plant controller of an inverter-based unit (plant_server/detailed/plant_control.py), read from a dyr
record on the REGCA1 + REECA1 unit of ieee14's bus-2 generator (validation/andes_repca1.py builds the file)."""
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from dess.config.errors import UsageError
from helpers import cli

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "validation"))
andes = pytest.importorskip("andes")          # the case files are ANDES's (GPL-3; not copied here)
import andes_repca1 as R  # noqa: E402

REF = REPO / "tests" / "data" / "andes_ieee14_repca1.csv"


def _dyr(tmp_path, **change) -> Path:
    """The validation's dyr with REPCA1 values changed (PSS/E names)."""
    old = dict(R.REPCA1_DATA)
    R.REPCA1_DATA.update(change)
    try:
        return R.write_dyr(tmp_path, for_andes=False)
    finally:
        R.REPCA1_DATA.clear()
        R.REPCA1_DATA.update(old)


def _plant(dyr: Path, tf=1.0, events=()):
    from dess.config.events import parse_flag
    from dess.config.scenario import Scenario
    from plant_server.detailed.plant import DetailedPlant
    sc = Scenario(model="detailed", controller="none", case=str(R.IB.AC_CASES / "ieee14" / "ieee14.raw"),
                  dyr=str(dyr), fault_bus=None, trip=[], tf_s=tf, strict=True,
                  events=[parse_flag(e) for e in events]).validate()
    return DetailedPlant(sc, param_overrides=R.DESS_OVERRIDES)


@pytest.mark.parametrize("flags", [{}, {"RefFlag": 0, "dbd1": -0.01, "dbd2": 0.01},
                                   {"VCFlag": 1, "Rc": 0.01, "Xc": 0.05, "Fflag": 0}])
def test_rests_at_the_power_flow_equilibrium(tmp_path, flags):
    """No event: REPCA1's references are its measurements at the power flow, its outputs 0; nothing moves (V control
    with the Q droop, Q control of the branch, line-drop compensation without the frequency path)."""
    from plant_server.detailed import layout as L
    p = _plant(_dyr(tmp_path, **flags), tf=2.0)
    k = list(p.case.gen_buses).index(R.UNIT_BUS)
    assert p.P[L.P_PC, k] == L.PC_REPCA1
    x0 = p.X.copy()
    assert p.init_residual < 1e-10
    while not p.done:
        p.advance(np.zeros(p.n_gen))
    r = p.result()
    assert np.max(np.abs(p.X - x0)) < 1e-10                       # every state, REPCA1's included, at rest
    assert np.max(np.abs(r.detail["P_ibr"][:, k] - r.detail["P_ibr"][0, k])) < 1e-12
    assert abs(r.detail["P_ibr"][0, k] - 0.40) < 1e-9             # the raw's 40 MW
    # the branch 1-2 flow it measures: at the equilibrium P_line0 is the formula's value (ANDES's I_sign -1: V_1 conj)
    V = p.V
    c1 = list(p.case.gen_buses).index(1)
    j = p.case.branch_index(1, 2)
    il = -(V[c1] - V[k]) / (p.case.branch["r_pu"][j] + 1j * p.case.branch["x_pu"][j])
    assert np.isclose(p.P[L.P_PC_PREF0, k], (V[c1] * np.conj(il)).real, atol=1e-12)


def test_against_andes_load_step(tmp_path):
    """The stored ANDES 2.0 reference (validation/andes_repca1.py): 25 MW + 10 Mvar at bus 4, REPCA1 in voltage
    control with the branch-1-2 droop and in frequency control: machines' angles, the unit's P and Q over 5 s, with
    REPCA1 acting (its P PI reaching Pmax, Q_ext up to 0.088 pu)."""
    ref = pd.read_csv(REF, comment="#")
    p = _plant(_dyr(tmp_path), tf=5.0, events=[R.load_event()])
    while not p.done:
        p.advance(np.zeros(p.n_gen))
    d = R.compare(ref, p.result())
    assert d["delta_deg"] < 0.05                       # measured 0.0063 deg (issue 24's target: 0.5)
    assert d["P_pu"] < 1e-4 and d["Q_pu"] < 1e-4       # measured 4.3e-6, 7.5e-6 pu
    assert abs(ref["Pext"].max() - 0.2) < 1e-9 and ref["Qext"].max() > 0.05     # REPCA1 acts, its P PI at Pmax


def test_strict_cli_runs_and_the_summary_names_repca1(tmp_path, capsys):
    raw = R.IB.AC_CASES / "ieee14" / "ieee14.raw"
    rc, _, err = cli(capsys, "simulate", "--case", raw, "--dyr", _dyr(tmp_path), "--model", "detailed", "--strict",
                     "--tf", "0.2", "--fault-bus", "none", "--trip", "none", "--controller", "none")
    assert rc == 0, err
    assert "REGCA1 + REECA1 + REPCA1 (V control at bus 2, branch 1-2, frequency droop): 2:1" in err


@pytest.mark.parametrize("change, msg", [
    ({"Tfltr": 0.0}, "Tfltr = 0: the model divides by it"),
    ({"Tfv": -1.0}, "Tfv = -1: the model divides by it"),
    ({"Qmin": 0.5}, "Qmin = 0.5 is above Qmax = 0.4 (limits inverted)"),
    ({"Pmin": 0.1}, "[Pmin, Pmax] = [0.1, 0.2] does not hold 0"),
    ({"RefFlag": 2}, "RefFlag = 2: must be 0 or 1"),
    ({"BUSR": 4}, "BUSR = 4 carries no generator"),
    ({"BUS1": 4, "BUS2": 5}, "branch 4-5 does not end at the unit's bus"),
])
def test_bad_records_name_file_line_and_record(tmp_path, change, msg):
    dyr = _dyr(tmp_path, **change)
    line = dyr.read_text().splitlines().index(next(s for s in dyr.read_text().splitlines() if "'REPCA1'" in s)) + 1
    with pytest.raises(UsageError) as e:
        _plant(dyr)
    text = str(e.value)
    assert text.startswith(f"{dyr.name}:{line}: REPCA1 of the unit at bus 2: ") and msg in text and "\n" not in text


def test_bad_record_exits_2_in_one_line(tmp_path, capsys):
    raw = R.IB.AC_CASES / "ieee14" / "ieee14.raw"
    rc, _, err = cli(capsys, "simulate", "--case", raw, "--dyr", _dyr(tmp_path, Tp=0.0), "--model", "detailed",
                     "--strict", "--tf", "0.2", "--fault-bus", "none", "--trip", "none", "--out", tmp_path / "o")
    assert rc == 2
    lines = [ln for ln in err.splitlines() if "REPCA1" in ln]
    assert len(lines) == 1 and "Tp = 0: the model divides by it" in lines[0] and "Traceback" not in err
    assert not (tmp_path / "o").exists()


def test_repca1_on_a_machine_is_refused(tmp_path):
    dyr = _dyr(tmp_path)
    text = dyr.read_text().replace(f"{R.UNIT_BUS} 'REPCA1' 1", "3 'REPCA1' 1")
    dyr.write_text(text)
    with pytest.raises(UsageError, match=r"REPCA1 on machine '1' at bus 3, which has no REGCA1 \+ REECA1 unit"):
        _plant(dyr)


def test_pi_frozen_below_vfrz(tmp_path):
    """A bus-4 fault pulls bus 2 below Vfrz = 0.9 pu: the V PI's integrator s2 stands still over every control period
    spent below Vfrz (PSS/E's freeze), and moves before the fault is over."""
    from plant_server.detailed import layout as L
    from dess.config.scenario import Scenario
    from plant_server.detailed.plant import DetailedPlant
    sc = Scenario(model="detailed", controller="none", case=str(R.IB.AC_CASES / "ieee14" / "ieee14.raw"),
                  dyr=str(_dyr(tmp_path, Vfrz=0.9)), fault_bus=4, trip=[[4, 5]], clear_s=0.1, tf_s=1.0,
                  strict=True).validate()
    p = DetailedPlant(sc, param_overrides=R.DESS_OVERRIDES)
    k = list(p.case.gen_buses).index(R.UNIT_BUS)
    s2, low = [p.X[L.PC_S2, k]], []
    while not p.done:
        p.advance(np.zeros(p.n_gen))
        s2.append(p.X[L.PC_S2, k])
        r = p.result()
        seg = r.detail["V_t"][-int(round(p.sc.Ts_s / p.h_max)) - 1:, k]
        low.append(bool(np.all(seg < 0.9)))
    s2 = np.array(s2)
    frozen = np.nonzero(low)[0]
    assert len(frozen) >= 2                                     # the dip lasts a few control periods
    assert np.all(s2[frozen + 1] == s2[frozen])                 # not one step of s2 while below Vfrz
    assert np.max(np.abs(np.diff(s2))) > 1e-4                   # and it does integrate otherwise


def test_parameters_declared_once_in_the_record_order():
    """plant_control.PARAMS (units, rules) names the dyr reader's REPCA1 parameters, in PSS/E order."""
    from plant_server.cases.psse_dyr import MODELS
    from plant_server.detailed.plant_control import PARAMS
    assert tuple(PARAMS) == MODELS["REPCA1"][1]
