"""nordic44 (ANDES's andes/cases/nordic44: N44_BC.raw + N44_BC.dyr) in the detailed model: the records with an ANDES
reference run (GENROU, GENSAL, SEXS, IEESGO, HYGOV); IEEET2, SCRX, STAB2A have none and are never guessed."""
from pathlib import Path

import andes
import numpy as np
import pytest

from dess.config.errors import UsageError
from dess.config.scenario import Scenario
from plant_server.cases.registry import load_case_file
from plant_server.detailed import DetailedPlant

N44 = Path(andes.__file__).parent / "cases" / "nordic44"
RAW, DYR = N44 / "N44_BC.raw", N44 / "N44_BC.dyr"


def test_records_without_a_reference_are_dropped_with_why_or_refused_under_strict():
    c = load_case_file(str(RAW), str(DYR))
    note = next(n for n in c.notes if "does not model" in n)
    assert note == ("N44_BC.dyr: records dess does not model, ignored: IEEET2 (12), SCRX (54), STAB2A (53) (no "
                    "reference is available to check them, so dess does not guess them; IEEET2: ANDES 2.0 has no "
                    "IEEET2; SCRX: ANDES 2.0 reads SCRX as a SEXS with default data; STAB2A: ANDES 2.0 has no STAB2A)")
    with pytest.raises(UsageError, match=r"^.*N44_BC.dyr: records dess does not model \(--strict\): IEEET2 \(12\), "
                                         r"SCRX \(54\), STAB2A \(53\) \(no reference is available"):
        load_case_file(str(RAW), str(DYR), strict=True)


def test_every_referenced_record_runs(tmp_path):
    dyr = tmp_path / "n44.dyr"                      # a fresh name: the startup lines are said once per file
    dyr.write_text(DYR.read_text())
    p = DetailedPlant(Scenario(case=str(RAW), dyr=str(dyr), model="detailed", governor=True, fault_bus=None,
                               trip=[], tf_s=0.1))
    assert p.models["machine"] == {"GENROU": 30, "GENSAL": 50} and p.models["exciter"] == {"SEXS": 14}
    assert p.models["governor"] == {"IEESGO": 30, "HYGOV": 50} and p.models["pss"] == {}
    assert p.init_residual < 1e-8
    assert any(s.startswith("  record not run, SCRX (not modelled: no reference): 3115:1") for s in p.summary)
    assert np.all(np.isfinite(p.X))


def _andes_nordic44():
    import sys
    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "validation"))
    import andes_nordic44
    return andes_nordic44


def _run(N, dyr):
    sc = Scenario(case=str(N.RAW), dyr=str(dyr), model="detailed", controller="none", governor=True,
                  fault_bus=N.FAULT_BUS, trip=[list(N.TRIP)], t_fault_s=N.T_FAULT, clear_s=N.CLEAR, fault_x_pu=1e-8,
                  tf_s=N.TF)
    p = DetailedPlant(sc)
    z = np.zeros(p.n_gen)
    while not p.done:
        p.advance(z)
    return p, p.result()


def test_matches_andes_with_every_referenced_record(tmp_path):
    """Fault at bus 6500 at 0.5 s, cleared after 0.1 s with 6500-6700:1 opened, 5 s, governors on, the 174 records
    with an ANDES reference (validation/andes_nordic44.py: GENSAL as the GENROU ANDES builds from it, HYGOV on data
    where ANDES's implementation is PSS/E's): every rotor angle within 0.05 deg of ANDES (the issue's bound 0.5;
    measured 0.0039). dess's PSS/E GENSAL instead is 6.4 deg away (ANDES has no GENSAL)."""
    import pandas as pd
    N = _andes_nordic44()
    ref = pd.read_csv(Path(__file__).resolve().parents[1] / "data" / "andes_nordic44.csv", comment="#")
    t = ref["t_s"].to_numpy()
    R = ref[[c for c in ref.columns if c.startswith("delta_")]].to_numpy()
    p, r = _run(N, N.write_dyr(tmp_path, "dess", "genrou"))
    assert p.models["machine"] == {"GENROU": 80} and p.models["governor"] == {"IEESGO": 30, "HYGOV": 50}
    assert p.models["exciter"] == {"SEXS": 14} and p.init_residual < 1e-8
    ours = np.column_stack([np.interp(t, r.t, r.delta[:, i]) for i in range(r.delta.shape[1])])
    assert np.degrees(np.abs(ours - R)).max() < 0.05
    assert r.summary()["stable"]


def test_cct_within_a_millisecond_of_andes(tmp_path):
    """ANDES is stable at a 0.5895-s clearing (its rotor-angle spread peaks at 179.2 deg) and unstable at 0.5913 s
    (tests/data/andes_nordic44_cct.csv); so is dess at both, and dess's own CCT, 0.5903 s (its search to 0.1 ms:
    bracket 0.59033-0.59043 s), is inside ANDES's bracket, less than 1 ms from either end."""
    import pandas as pd
    from dess.studies.experiments import is_stable
    N = _andes_nordic44()
    ref = pd.read_csv(Path(__file__).resolve().parents[1] / "data" / "andes_nordic44_cct.csv", comment="#")
    sc = Scenario(case=str(N.RAW), dyr=str(N.write_dyr(tmp_path, "dess", "genrou")), model="detailed",
                  controller="none", governor=True, fault_bus=N.FAULT_BUS, trip=[list(N.TRIP)], t_fault_s=N.T_FAULT,
                  fault_x_pu=1e-8, tf_s=N.TF)
    for clear, andes_stable in zip(ref["clear"], ref["stable"]):
        assert is_stable(sc.replace(clear_s=float(clear))) == bool(andes_stable)
    assert list(ref["stable"]) == [True, False] and ref["clear"].iloc[1] - ref["clear"].iloc[0] < 0.002
    assert ref["clear"].iloc[0] > 0.59043 - 1e-3 and ref["clear"].iloc[1] < 0.59033 + 1e-3
