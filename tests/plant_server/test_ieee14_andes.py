"""IEEE 14 with every record of ANDES's ieee14.dyr against stored ANDES 2.0 references (validation/andes_ieee14.py):
the critical clearing time of its fault (bus 4, 4-5 opened) and the eigenvalues of the linearised detailed model."""
import re
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from dess.config.scenario import Scenario
from plant_server.detailed import DetailedPlant

DATA = Path(__file__).resolve().parents[1] / "data"
sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "validation"))
import andes_ieee14 as AI  # noqa: E402


def _scenario(tmp_path, dyr=None, **kw):
    base = dict(case=str(AI.raw_copy(tmp_path)), dyr=str(dyr or AI.DYR), model="detailed", controller="none",
                pss="pss1a", governor=True, strict=True, fault_bus=AI.FAULT_BUS, trip=[list(AI.TRIP)],
                t_fault_s=AI.T_FAULT, clear_s=AI.CLEAR, fault_x_pu=1e-8, tf_s=AI.TF)
    return Scenario(**{**base, **kw})


def _stable(sc) -> bool:
    p = DetailedPlant(sc)
    z = np.zeros(p.n_gen)
    while not p.done:
        p.advance(z)
    return bool(p.result().summary()["stable"])


def test_cct_matches_andes_to_the_0_1_ms_bracket(tmp_path):
    """ANDES (h = 1/600 s, 0.1-ms grid): stable at 0.5250 s, unstable at 0.5251 s of fault; dess the same on both
    sides of that bracket, so the CCTs agree within 0.1 ms. ANDES decides it with the fault end's bus angles as the
    post-fault Newton guess (the pre-fault ones made its Newton fail at the clearing near the CCT, last round)."""
    head = (DATA / "andes_ieee14_full.csv").read_text()
    m = re.search(r"0\.1-ms grid\): stable ([0-9.]+) s, unstable ([0-9.]+) s", head)
    lo, hi = float(m.group(1)), float(m.group(2))
    assert hi - lo == pytest.approx(1e-4)
    assert _stable(_scenario(tmp_path, clear_s=lo))
    assert not _stable(_scenario(tmp_path, clear_s=hi))


def _eig_match(variant, tmp_path):
    """(ANDES eigenvalues left unmatched, distances of the matched pairs, ANDES's matched) of ``variant``."""
    from scipy.optimize import linear_sum_assignment
    from plant_server.detailed.linear import linearize
    ref = pd.read_csv(DATA / "andes_ieee14_eig.csv", comment="#")
    ref = ref[ref["variant"] == variant]
    mu = ref["real"].to_numpy() + 1j * ref["imag"].to_numpy()
    bus_freq = np.isclose(mu, -10.0, atol=1e-9) | np.isclose(mu, -50.0, atol=1e-9)   # ANDES's BusFreq (unused)
    mu = mu[~bus_freq]
    sc = _scenario(tmp_path, dyr=AI.variant_dyr(variant, tmp_path), fault_bus=None, trip=[], tf_s=0.1)
    ev = np.linalg.eigvals(linearize(DetailedPlant(sc)).A)
    dist = np.abs(mu[:, None] - ev[None, :])
    i, j = linear_sum_assignment(dist)
    return np.delete(mu, i), dist[i, j], mu[i]


def test_eigenvalues_with_a_governor_on_its_limit_match_andes(tmp_path):
    """Every record but the ESST3A exciters and the stabilisers that feed them (variant no_esst3a): each ANDES
    eigenvalue has its own dess eigenvalue within 1e-4 1/s (measured 1e-6). The bus-6 machine's TGOV1 sits on its
    V_MIN (P_m0 = 0.3 pu) at the equilibrium: linearised on the free side, as ANDES does (before: the mean of the
    two sides' slopes, the 1-Hz modes 0.24 1/s off)."""
    left, d, _ = _eig_match("no_esst3a", tmp_path)
    assert d.max() < 1e-4
    assert np.all(np.abs(left) < 1e-9)          # at most ANDES's second zero eigenvalue left over


def test_eigenvalues_with_every_record_against_andes(tmp_path):
    """Every record: each ANDES eigenvalue within 0.05 1/s of its own dess eigenvalue (measured 0.043, the fast
    exciter modes) and the least-damped ones (real part above -1 1/s) within 0.03 (measured 0.023). Not 1e-3:
    ANDES 2.0's ESST3A holds V_E (a VarService) constant in its Jacobian, so its EIG leaves out V_E's dependence on
    the terminal voltage and current that its TDS (and dess) have (validation/andes_ieee14.py), and its EIG reduction
    of IEEEST's zero-constant filter differs (the reference within 1e-6: tests/plant_server/test_fd_eig.py)."""
    left, d, mu = _eig_match("full", tmp_path)
    assert np.all(np.abs(left) < 1e-9)
    assert d.max() < 0.05
    assert d[mu.real > -1.0].max() < 0.03
