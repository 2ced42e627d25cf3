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
