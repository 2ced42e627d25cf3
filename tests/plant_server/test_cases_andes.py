"""Cross-check against ANDES 2.0 on the PSS/E cases it ships: Kundur two-area and WECC 179-bus,
classical (GENCLS) machines, the same fault, circuit trip and constant-impedance loads. The
references and their CCT brackets were made by validation/andes_cases.py; the case files are
read from the installed ANDES (GPL-3: not copied here; ``andes`` is in the test extras)."""
import io
import re
from pathlib import Path

import numpy as np
import pytest

import andes
from dess.config.scenario import Scenario
from dess.studies.experiments import is_stable
from dess.studies.simulate import simulate

DATA = Path(__file__).resolve().parents[1] / "data"
CASES = Path(andes.__file__).parent / "cases"

# as validation/andes_cases.py CASES
SETUP = {
    "kundur": dict(raw="kundur/kundur.raw", dyr="kundur/kundur_gencls.dyr", fault_bus=7, trip=[7, 8, "1"]),
    "wecc": dict(raw="wecc/wecc.raw", dyr="wecc/wecc_gencls.dyr", fault_bus=75, trip=[68, 75, "1"]),
}


def load_ref(name):
    text = (DATA / f"andes_{name}_gencls.csv").read_text()
    m = re.search(r"stable ([0-9.]+) s, unstable ([0-9.]+) s", text)
    lines = [ln for ln in text.splitlines(keepends=True) if not ln.startswith("#")]
    head = lines[0].strip().split(",")
    data = np.loadtxt(io.StringIO("".join(lines[1:])), delimiter=",")
    cols = [i for i, h in enumerate(head) if h.startswith("delta_")]
    return data[:, 0], data[:, cols], (float(m.group(1)), float(m.group(2)))


def scenario(name, clear_s=0.1):
    s = SETUP[name]
    return Scenario(case=str(CASES / s["raw"]), dyr=str(CASES / s["dyr"]), fault_bus=s["fault_bus"],
                    trip=[s["trip"]], clear_s=clear_s, tf_s=5.0, controller="none", topology="none")


@pytest.mark.parametrize("name", ["kundur", "wecc"])
def test_rotor_angles_match_andes_within_half_a_degree_over_5_s(name):
    t, ref, _ = load_ref(name)
    assert t[-1] >= 5.0 - 1e-9
    r = simulate(scenario(name))
    assert r.delta.shape[1] == ref.shape[1]
    ours = np.column_stack([np.interp(t, r.t, r.delta[:, i]) for i in range(r.delta.shape[1])])
    assert np.rad2deg(np.max(np.abs(ours - ref))) < 0.5
    assert np.rad2deg(np.max(np.abs((ours - ours[:, [0]]) - (ref - ref[:, [0]])))) < 0.5


@pytest.mark.parametrize("name", ["kundur", "wecc"])
def test_cct_within_1_ms_of_the_andes_bracket(name):
    _, _, (lo, hi) = load_ref(name)
    assert 0 < lo < hi <= lo + 0.001 + 1e-9
    sc = scenario(name)
    assert is_stable(sc.replace(clear_s=lo - 0.001))
    assert not is_stable(sc.replace(clear_s=hi + 0.001))
