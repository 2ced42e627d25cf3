"""Cross-check against an independent tool: ANDES 2.0, GENCLS machines with our machine data,
the same fault and line trip (reference stored by validation/andes_ieee39.py)."""
import io
from pathlib import Path

import numpy as np

from dess.config.scenario import Scenario
from dess.studies.simulate import simulate

REF = Path(__file__).resolve().parents[1] / "data" / "andes_ieee39_gencls_bus17.csv"


def load_ref():
    lines = [ln for ln in REF.read_text().splitlines(keepends=True) if not ln.startswith("#")]
    head = lines[0].strip().split(",")
    data = np.loadtxt(io.StringIO("".join(lines[1:])), delimiter=",")
    col = {h: i for i, h in enumerate(head)}
    t = data[:, col["t_s"]]
    delta = np.column_stack([data[:, col[f"delta_{b}_rad"]] for b in range(30, 40)])
    return t, delta


def test_rotor_angles_match_andes_within_1_deg_over_5_s():
    t, ref = load_ref()
    assert t[-1] >= 5.0 - 1e-9
    r = simulate(Scenario(controller="none", tf_s=5.0))
    ours = np.column_stack([np.interp(t, r.t, r.delta[:, i]) for i in range(10)])
    assert np.rad2deg(np.max(np.abs(ours - ref))) < 1.0
    # and relative angles, independent of the reference frame
    assert np.rad2deg(np.max(np.abs((ours - ours[:, [9]]) - (ref - ref[:, [9]])))) < 1.0


def test_cct_inside_the_andes_bracket():
    """ANDES (validation/README.md, h = 1/600 s, 5-s window): stable at 0.156 s, unstable at 0.158 s."""
    from dess.studies.experiments import is_stable
    sc = Scenario(controller="none", tf_s=5.0)
    assert is_stable(sc.replace(clear_s=0.156))
    assert not is_stable(sc.replace(clear_s=0.158))
