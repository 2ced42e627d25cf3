"""Inverter-based units of the detailed model (REGCA1 + REECA1, plant_server/detailed/renewables.py) and the
displacement transform ``[model] ibr_share`` (plant_server/detailed/displacement.py)."""
import numpy as np
import pytest

from dess.config.errors import UsageError
from dess.config.scenario import Scenario
from plant_server.detailed.plant import DetailedPlant


def _run(**kw):
    sc = Scenario(model="detailed", controller="none", **kw).validate()
    p = DetailedPlant(sc)
    while not p.done:
        p.measure()
        p.advance(np.zeros(p.n_gen))
    return p, p.result()


def test_share_is_an_equilibrium_with_the_units_at_their_share():
    p0, r0 = _run(fault_bus=None, trip=[], tf_s=1.0)
    p, r = _run(fault_bus=None, trip=[], tf_s=1.0, ibr_share=0.3)
    assert np.max(np.abs(r.delta[-1] - r.delta[0])) < 1e-10            # no drift: the initial state is exact
    Pg = p.pf.S_gen.real
    assert np.allclose(r.detail["P_ibr"][-1], 0.3 * Pg, atol=1e-9)      # each unit carries 30 % of the dispatch
    assert np.allclose(r.detail["Q_ibr"][-1], 0.3 * p.pf.S_gen.imag, atol=1e-9)
    assert np.allclose(r.P_e[-1], 0.7 * Pg, atol=1e-9)                  # the machine the rest
    assert np.allclose(r.inertia_s, 0.7 * r0.inertia_s)                 # and 70 % of its inertia
    assert np.allclose(p.P_m0, 0.7 * p0.P_m0, atol=1e-9)
    assert np.allclose(r.limit_pu, r0.limit_pu)                         # the storage stays as big as it was


def test_per_generator_override_and_share_zero_is_the_plain_model():
    _, r0 = _run(fault_bus=None, trip=[], tf_s=0.2)
    _, r = _run(fault_bus=None, trip=[], tf_s=0.2, ibr_share_gen={"30": 0.5})
    assert np.allclose(r.inertia_s[1:], r0.inertia_s[1:]) and np.isclose(r.inertia_s[0], 0.5 * r0.inertia_s[0])
    assert np.all(r.detail["P_ibr"][-1][1:] == 0.0) and r.detail["P_ibr"][-1][0] > 1.2


def test_fault_units_inject_reactive_current_in_the_dip_and_recover():
    """Bus 17 fault (the paper's): the unit at bus 30's neighbourhood sees a dip below Vdip = 0.8 pu: REECA1's
    I_qinj raises its reactive current Q/V (rate-limited by Iqrmax), REGCA1's LVG cuts its active current below
    Lvpnt1 = 0.8 pu; 0.1 s after the clearing its P is back near the dispatch."""
    p, r = _run(fault_bus=17, trip=[[16, 17]], tf_s=3.0, ibr_share=0.3)
    vt, q = r.detail["V_t"], r.detail["Q_ibr"]
    dip = (r.t > 0.52) & (r.t < 0.6)
    k = int(np.argmin(vt[dip].min(axis=0)))              # the column with the deepest dip
    assert vt[dip, k].min() < 0.8
    iq = q[:, k] / vt[:, k]
    assert iq[dip].max() > iq[0] + 0.05                   # extra reactive current during the dip
    pi = r.detail["P_ibr"][:, k]
    assert pi[dip].max() < 0.2 * pi[0]            # at v ~ 0.51 pu: LVG ~ 0.28 and P = I_p LVG v (I_p rises to P_0/v)
    after = np.searchsorted(r.t, 0.7)
    assert abs(pi[after] - pi[0]) < 0.05 * pi[0]


@pytest.mark.parametrize("kw, msg", [
    ({"ibr_share": 1.0}, "ibr_share must be in [0, 1)"),
    ({"ibr_share": -0.1}, "ibr_share must be in [0, 1)"),
    ({"ibr_share_gen": {"30": 1.5}}, "ibr_share_gen[30] must be in [0, 1)"),
    ({"ibr_share_gen": {"x": 0.2}}, "ibr_share_gen bus must be a bus number"),
])
def test_bad_shares_one_line(kw, msg):
    with pytest.raises(UsageError, match=msg.replace("[", r"\[").replace("]", r"\]").replace("(", r"\(").replace(")", r"\)")):
        Scenario(model="detailed", **kw).validate()


def test_classical_refuses_the_share():
    with pytest.raises(UsageError, match="use --model detailed"):
        Scenario(model="classical", ibr_share=0.2).validate()


def test_share_at_a_bus_without_generator():
    sc = Scenario(model="detailed", ibr_share_gen={"5": 0.2}).validate()
    with pytest.raises(UsageError, match="no generator at bus 5"):
        DetailedPlant(sc)


def test_against_andes_ieee39_share_0p3():
    """tests/data/andes_ieee39_ibr.csv (validation/andes_ibr.py, ANDES 2.0: the same IEEE 39 GENROU + ESST1A with
    ibr_share = 0.3 on every machine, REGCA1 + REECA1 on each bus's StaticGen by gammap/gammaq, ANDES given the rate
    limits that make its REGCA1 PSS/E's; bus-17 fault cleared at 50 ms with 16-17 opened). Measured: the machines'
    angles within 0.035 deg over 5 s, the units' P within 4e-4 pu, Q within 8e-5 pu."""
    import pandas as pd
    from pathlib import Path
    ref = pd.read_csv(Path(__file__).parents[1] / "data" / "andes_ieee39_ibr.csv", comment="#")
    t = ref["t_s"].to_numpy()
    buses = range(30, 40)
    _, r = _run(tf_s=5.0, clear_s=0.05, ibr_share=0.3)
    col = lambda a: np.column_stack([np.interp(t, r.t, a[:, i]) for i in range(10)])  # noqa: E731
    dd = np.degrees(col(r.delta) - ref[[f"delta_{b}" for b in buses]].to_numpy())
    dP = col(r.detail["P_ibr"]) - ref[[f"P_{b}" for b in buses]].to_numpy()
    dQ = col(r.detail["Q_ibr"]) - ref[[f"Q_{b}" for b in buses]].to_numpy()
    assert np.max(np.abs(dd)) < 0.1
    assert np.max(np.abs(dP)) < 1e-3 and np.max(np.abs(dQ)) < 1e-3


def _ieee14_dyr(tmp_path, edit=None):
    """ieee14 with the bus-2 generator a REGCA1 + REECA1 (validation/andes_ibr.py's dyr); ``edit(lines)``."""
    import sys
    from helpers import REPO
    sys.path.insert(0, str(REPO / "validation"))
    import andes_ibr
    p = andes_ibr.ieee14_dyr(tmp_path)
    if edit:
        lines = p.read_text().splitlines()
        edit(lines)
        p.write_text("\n".join(lines) + "\n")
    return andes_ibr.AC_CASES / "ieee14" / "ieee14.raw", p


def _regca1_tg_zero(lines):
    i = next(k for k, ln in enumerate(lines) if "'REGCA1'" in ln)
    tok = lines[i].split()
    tok[4] = "0.0"                                   # Tg (after BUS 'REGCA1' ID Lvplsw)
    lines[i] = " ".join(tok)


def _reeca1_pmax_below_pmin(lines):
    from plant_server.cases.psse_dyr import MODELS
    names = MODELS["REECA1"][1]
    i = next(k for k, ln in enumerate(lines) if "'REECA1'" in ln)
    tok = lines[i].split()
    tok[3 + names.index("PMAX")] = "-1.0"
    lines[i] = " ".join(tok)


@pytest.mark.parametrize("edit, message", [
    (_regca1_tg_zero, r"ieee14_ibr\.dyr:13: REGCA1 record of the generator at bus 2: Tg = 0: the model divides by it"),
    (_reeca1_pmax_below_pmin, r"ieee14_ibr\.dyr:14: REECA1 record of the generator at bus 2: PMIN = 0 is not below "
                              r"PMAX = -1 \(limits inverted\)"),
])
def test_bad_regca1_reeca1_record_one_line_exit_2(tmp_path, edit, message):
    import os
    import re
    import subprocess
    import sys
    from helpers import REPO
    raw, dyr = _ieee14_dyr(tmp_path, edit)
    out = tmp_path / "out"
    p = subprocess.run([sys.executable, "-m", "dess.cli", "simulate", "--case", str(raw), "--dyr", str(dyr),
                        "--model", "detailed", "--controller", "none", "--topology", "none", "--fault-bus", "4",
                        "--trip", "4-5:1", "--tf", "1", "--out", str(out)], capture_output=True, text=True,
                       cwd=tmp_path, env={**os.environ, "PYTHONPATH": str(REPO)}, timeout=300)
    err = [ln for ln in p.stderr.splitlines() if ln.startswith("dess: error: ")]
    assert p.returncode == 2 and len(err) == 1 and "Traceback" not in p.stderr, p.stderr   # (the case's notes before)
    assert re.search(message, err[0]), err[0]
    assert not out.exists()


def test_dyr_unit_alone_is_an_equilibrium_and_classical_refuses_it(tmp_path):
    from plant_server.cases.registry import load_case_file
    raw, dyr = _ieee14_dyr(tmp_path)
    sc = Scenario(model="detailed", controller="none", case=str(raw), dyr=str(dyr), fault_bus=None, trip=[],
                  tf_s=1.0).validate()
    p = DetailedPlant(sc)
    while not p.done:
        p.advance(np.zeros(p.n_gen))
    r = p.result()
    assert p.init_residual < 1e-10 and np.max(np.abs(r.delta[-1] - r.delta[0])) < 1e-9
    assert np.isclose(r.detail["P_ibr"][-1, 1], p.pf.S_gen.real[1]) and np.all(r.detail["P_ibr"][-1, [0, 2, 3, 4]] == 0)
    assert r.P_e[-1, 1] == 0.0
    # the unit's column has no machine: out of service from t = 0 for the angle criterion, metrics and storage
    assert r.gen_out_s[1] == 0.0 and r.limit_pu[1] == 0.0 and np.all(r.limit_pu[[0, 2, 3, 4]] > 0)
    _, rf = _run(case=str(raw), dyr=str(dyr), fault_bus=4, trip=[[4, 5, "1"]], clear_s=0.05, tf_s=2.0)
    d = rf.delta[:, [0, 2, 3, 4]]
    assert np.isclose(rf.summary()["max_angle_spread_deg"], np.degrees(np.max(d.max(1) - d.min(1))))
    from plant_server.classical import Plant
    with pytest.raises(UsageError, match="REGCA1 at bus 2: the classical model has no inverter-based units"):
        Plant(sc.replace(model="classical"), case=load_case_file(str(raw), str(dyr)))


def test_against_andes_ieee14_dyr_unit(tmp_path):
    """tests/data/andes_ieee14_ibr.csv (validation/andes_ibr.py --case ieee14, ANDES 2.0): ieee14.raw, GENROU
    records (saturated) at buses 1, 3, 6, 8, the bus-2 generator a REGCA1 + REECA1 from the same dyr (ANDES given
    the rate limits that make its REGCA1 PSS/E's: andes_rates); fault at bus 4, 4-5 opened after 50 ms. Measured:
    the unit's Q within 2e-4 pu, P within 0.0062 pu (at the clearing instant); the machines' angles within 0.015 deg
    of each other (relative to their mean) and within 1.2 deg absolute at 5 s: 0.2 % of a common drift of 557 deg
    (no governors: every rotor accelerates after the trip). The same case without the unit (bus 2 a GENROU):
    0.005 deg absolute. The 1.2 deg is ANDES's: its REECA1 Ipmax stays at the value its Fault restored (1.0596 pu)
    for the 20 ms of dip after the clearing, against its own sqrt(Imax^2 - Iqcmd^2) (validation/andes_ibr.py, above
    run14); no guess tried gave a reference without that (so the 0.5-deg bound is not asserted)."""
    import pandas as pd
    from pathlib import Path
    raw, dyr = _ieee14_dyr(tmp_path)
    ref = pd.read_csv(Path(__file__).parents[1] / "data" / "andes_ieee14_ibr.csv", comment="#")
    t = ref["t_s"].to_numpy()
    _, r = _run(case=str(raw), dyr=str(dyr), fault_bus=4, trip=[[4, 5, "1"]], clear_s=0.05, tf_s=5.0)
    mach = [0, 2, 3, 4]                                  # buses 1, 3, 6, 8 (bus 2 is the unit)
    ours = np.column_stack([np.interp(t, r.t, r.delta[:, k]) for k in mach])
    dd = np.degrees(ours - ref[[f"delta_{b}" for b in (1, 3, 6, 8)]].to_numpy())
    assert np.max(np.abs(dd - dd.mean(axis=1, keepdims=True))) < 0.05
    assert np.max(np.abs(dd)) < 1.5
    assert np.max(np.abs(np.interp(t, r.t, r.detail["Q_ibr"][:, 1]) - ref["Q_2"])) < 1e-3
    assert np.max(np.abs(np.interp(t, r.t, r.detail["P_ibr"][:, 1]) - ref["P_2"])) < 0.01
