"""The detailed plant on PSS/E cases: models and data from the dyr (plant_server/detailed/dyr.py), never the ieee39
tables; NPCC 140-bus (48 machines) against ANDES 2.0 (references by validation/andes_npcc.py; the case files are
read from the installed ANDES, which is in the test extras)."""
from pathlib import Path

import numpy as np
import pytest

import andes
from dess.config.errors import UsageError
from dess.config.scenario import Scenario
from plant_server.detailed import DetailedPlant
from plant_server.detailed import layout as L

DATA = Path(__file__).resolve().parents[1] / "data"
CASES = Path(andes.__file__).parent / "cases"
NPCC_RAW, NPCC_DYR = CASES / "npcc" / "npcc.raw", CASES / "npcc" / "npcc_full.dyr"
KUNDUR_RAW = CASES / "kundur" / "kundur.raw"


def run(sc):
    p = DetailedPlant(sc)
    z = np.zeros(p.n_gen)
    while not p.done:
        p.advance(z)
    return p, p.result()


def npcc(**kw):
    base = dict(case=str(NPCC_RAW), dyr=str(NPCC_DYR), model="detailed", controller="none", governor=True,
                tf_s=1.0, fault_bus=None, trip=[])
    return Scenario(**{**base, **kw})


def test_npcc_every_machine_from_the_dyr_on_the_system_base():
    p = DetailedPlant(npcc())
    assert p.models == {"machine": {"GENROU": 27, "GENCLS": 21}, "exciter": {"IEEEX1": 24}, "pss": {},
                        "governor": {"TGOV1": 29}}
    c = p.case
    k = c.gen_ids.index((21, "1"))          # GENROU 21 '1', MBASE 750: Xd 1.905, X''d 0.2327, H 4.64 (npcc_full.dyr)
    z = 100.0 / 750.0
    assert p.P[L.P_MODEL, k] == 0 and p.P[L.P_XD, k] == pytest.approx(1.905 * z)
    assert p.P[L.P_XN, k] == pytest.approx(0.2327 * z) and p.P[L.P_KAPPA, k] == 0
    assert p.P[L.P_M, k] * 2 * np.pi * 60 / 2 == pytest.approx(4.64 / z)
    assert p.P[L.P_EXC, k] == 2 and (p.P[L.P_VRMAX, k], p.P[L.P_VRMIN, k]) == (1.0, -1.0) and p.P[L.P_KA, k] == 50  # IEEEX1
    assert p.P[L.P_KGOV, k] == pytest.approx(7.5 / 0.03)                                 # TGOV1 R = 0.03 on 750 MVA
    j = c.gen_ids.index((53, "1"))           # GENCLS: x'd = the raw's ZSORCE X
    assert p.P[L.P_MODEL, j] == 2 and p.P[L.P_EXC, j] == 0
    assert p.P[L.P_XN, j] == pytest.approx(c.gen["zx_pu"][j] * 100.0 / c.gen["mBase_MVA"][j])
    assert p.init_residual < 1e-9


def test_npcc_scenario_fields_remove_the_files_models():
    p = DetailedPlant(npcc(exciter="none", governor=False))
    assert not np.any(p.P[L.P_EXC]) and not np.any(p.P[L.P_GOV])
    assert any("governor records not used" in n for n in p.notes)
    p = DetailedPlant(npcc(pss="pss4b"))
    assert np.array_equal(p.P[L.P_PSS] != 0, p.P[L.P_EXC] != 0)     # MB-PSS only where there is an exciter


def test_npcc_no_fault_stays_at_equilibrium():
    _, r = run(npcc())
    assert np.max(np.abs(r.delta - r.delta[0])) < 1e-9


def test_a_case_without_dyr_is_refused_not_given_ieee39_data():
    with pytest.raises(UsageError, match="--dyr"):
        DetailedPlant(Scenario(case=str(KUNDUR_RAW), model="detailed", fault_bus=None, trip=[]))


KUNDUR_DYR = """\
1 'GENSAL' 1  8.0 0.03 0.05 6.5 0.0 1.8 1.7 0.3 0.25 0.2 0.0 0.0 /
1 'SEXS' 1  0.1 10.0 200.0 0.05 -5.0 5.0 /
2 'GENROU' 1  8.0 0.03 0.4 0.05 6.5 0.0 1.8 1.7 0.3 0.55 0.25 0.2 0.0 0.0 /
2 'EXST1' 1  0.01 0.2 -0.2 1.0 10.0 200.0 0.02 5.0 -5.0 0.0 0.0 1.0 /
2 'IEEEST' 1  1 0  0 0 0 0 0 0  0.15 0.03 0.0 0.0 10.0 10.0  20.0 0.1 -0.08 0.0 0.0 /
3 'GENROU' 1  8.0 0.03 0.4 0.05 6.175 0.0 1.8 1.7 0.3 0.55 0.25 0.2 0.0 0.0 /
3 'ESST1A' 1  1 1 0.01 0.2 -0.2 1.0 10.0 1.0 1.0 200.0 0.02 6.0 -6.0 5.0 -5.0 0.0 0.0 1.0 0.0 0.0 /
3 'TGOV1' 1  0.05 0.49 33.0 0.4 2.1 7.0 0.0 /
4 'GENCLS' 1  6.175 0.0 /
"""


def test_gensal_sexs_exst1_esst1a_ieeest_start_in_equilibrium_and_ride_a_fault(tmp_path):
    dyr = tmp_path / "kundur_mixed.dyr"
    dyr.write_text(KUNDUR_DYR)
    sc = Scenario(case=str(KUNDUR_RAW), dyr=str(dyr), model="detailed", controller="none", pss="pss1a",
                  governor=True, fault_bus=None, trip=[], tf_s=1.0)
    p, r = run(sc)
    P = p.P
    assert p.models["machine"] == {"GENSAL": 1, "GENROU": 2, "GENCLS": 1}
    assert list(P[L.P_EXC]) == [1, 1, 1, 0] and list(P[L.P_PSS]) == [0, 2, 0, 0] and list(P[L.P_GOV]) == [0, 0, 1, 0]
    assert P[L.P_XQ1, 0] == P[L.P_XQ, 0]                                  # GENSAL: no q-axis transient circuit
    assert P[L.P_TC, 0] == pytest.approx(0.1 * 10.0) and P[L.P_ESCALE, 0] == 0       # SEXS
    assert P[L.P_VILIM, 1] == 1 and P[L.P_ESCALE, 1] == 1 and P[L.P_VRMAX, 1] > 1e8  # EXST1
    assert (P[L.P_VRMAX, 2], P[L.P_EMAX, 2]) == (6.0, 5.0)                         # ESST1A: VA and VR limits
    assert P[L.P_KS, 1] == pytest.approx(20.0) and (P[L.P_VSMAX, 1], P[L.P_VSMIN, 1]) == (0.1, -0.08)  # IEEEST
    assert p.init_residual < 1e-9 and not p.warnings
    assert np.max(np.abs(r.delta - r.delta[0])) < 1e-9
    _, r = run(sc.replace(fault_bus=7, trip=[[7, 8, "1"]], clear_s=0.05, tf_s=2.0))
    assert r.summary()["stable"] and np.all(np.isfinite(r.delta))



# NPCC against ANDES 2.0 (validation/andes_npcc.py): the linearisation at the equilibrium, per variant of the file's
# models (full; IEEEX1 removed; TGOV1 removed; both removed).
NPCC_VARIANTS = {"full": {}, "noexc": dict(exciter="none"), "nogov": dict(governor=False),
                 "bare": dict(exciter="none", governor=False)}


@pytest.mark.parametrize("variant", list(NPCC_VARIANTS))
def test_npcc_eigenvalues_match_andes(variant):
    """Every eigenvalue of ANDES's state matrix has its own dess eigenvalue within 1e-4 1/s (measured: 8e-6): the
    same states (334 with all models), couplings and equilibrium. The slowest modes include an unstable real one
    (+0.011 1/s with all models) and, without governors, a growing 0.56-Hz pair (+0.166 1/s), in ANDES too. Here
    the variants remove models through the scenario fields (exciter none, governor off), not from the file."""
    import pandas as pd
    from scipy.optimize import linear_sum_assignment
    from plant_server.detailed.linear import linearize
    ref = pd.read_csv(DATA / "andes_npcc_eig.csv", comment="#")
    ref = ref[ref["variant"] == variant]
    mu = ref["real"].to_numpy() + 1j * ref["imag"].to_numpy()
    p = DetailedPlant(npcc(**NPCC_VARIANTS[variant]))
    ev = np.linalg.eigvals(linearize(p).A)
    assert len(ev) == len(mu)
    dist = np.abs(mu[:, None] - ev[None, :])
    i, j = linear_sum_assignment(dist)          # one dess eigenvalue per ANDES eigenvalue
    worst = int(np.argmax(dist[i, j]))
    assert dist[i, j].max() < 1e-4, f"ANDES {mu[i[worst]]:.5f} vs dess {ev[j[worst]]:.5f}"
    assert ev.real.max() == pytest.approx(mu.real.max(), abs=1e-5)


# NPCC trajectories against ANDES: fault at bus 16 at 0.5 s, cleared after 0.1 s with 16-17:1 opened, 5 s. On the
# ANDES side the Newton guess after the clearing has the pre-fault bus angles (without it ANDES lands on the root
# with bus 16 at 0 V: the fault stays on); see validation/andes_npcc.py.
def _npcc_andes(variant):
    import pandas as pd
    path = DATA / f"andes_npcc_{variant}.csv"
    header = [line for line in path.read_text().splitlines() if line.startswith("#")]
    return pd.read_csv(path, comment="#"), header


def _npcc_dess(variant, **kw):
    import sys
    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "validation"))
    import andes_npcc
    return andes_npcc.dess_scenario(variant, 0.1).replace(**kw)


def _max_angle_difference_deg(ref, r, gen_ids):
    cols = [f"delta_{b}_{m}_rad" for b, m in gen_ids]
    t = ref["t_s"].to_numpy()
    ours = np.column_stack([np.interp(t, r.t, r.delta[:, i]) for i in range(r.delta.shape[1])])
    return np.abs(np.degrees(ours - ref[cols].to_numpy())).max()


# variant: (clearing of the stored trajectory, bound on the angle difference over 5 s, deg; measured)
NPCC_TRAJECTORIES = {"full": (0.1, 0.5),        # 0.340 deg (machine 26:1 at 1.58 s, its IEEEX1 on its ceiling)
                     "wide": (0.1, 0.05),       # 0.012
                     "noexc": (0.1, 0.05),      # 0.012
                     "nogov": (0.05, 0.5),      # 0.338 (machine 26:1 at 3.78 s, on its ceiling as in full)
                     "bare": (0.05, 0.05),      # 0.006
                     "ieeet1": (0.1, 0.5)}      # 0.206 (ANDES's IEEET1 and IEEEX1 differ on the same exciter)


@pytest.mark.parametrize("variant", list(NPCC_TRAJECTORIES))
def test_npcc_rotor_angles_match_andes_over_5_s(variant):
    """full: all the file's models (27 GENROU, 21 GENCLS, 24 IEEEX1, 29 TGOV1), within the issue's 0.5 deg. The
    variants without the regulator limits (wide: every IEEEX1's V_RMAX, V_RMIN at +-99 pu, reached by none; noexc;
    bare) agree 30 times closer, so full's residual comes from the regulators on their limits: there ANDES's stored
    E_fd of machine 26:1 rises at 1.70 pu/s (1.56 at h = 1/1200 s) where its own equation at the stored values
    gives 1.40; dess's follows the equation."""
    clear, bound = NPCC_TRAJECTORIES[variant]
    ref, header = _npcc_andes(variant)
    assert f"cleared after {clear:g} s" in " ".join(header)
    p, r = run(_npcc_dess(variant, clear_s=clear))
    if variant in ("full", "wide", "ieeet1"):
        exciter = "IEEET1" if variant == "ieeet1" else "IEEEX1"
        assert p.models["exciter"] == {exciter: 24} and p.models["governor"] == {"TGOV1": 29}
    if variant == "wide":
        assert np.all(p.P[L.P_VRMAX][p.P[L.P_EXC] == 2] == 99.0)
    assert r.summary()["stable"]
    assert _max_angle_difference_deg(ref, r, p.case.gen_ids) < bound


@pytest.mark.parametrize("variant", list(NPCC_TRAJECTORIES))
def test_npcc_cct_inside_andes_bracket(variant):
    """CCT, 180-deg spread over 5 s, within 1 ms of ANDES's: dess's 0.1-ms bracket against ANDES's (bisection at
    h = 1/600 s), whatever the CCTs inside them."""
    import re
    from dess.studies.experiments import cct
    _, header = _npcc_andes(variant)
    m = re.search(r"stable ([0-9.]+) s, unstable ([0-9.]+) s", " ".join(header))
    lo, hi = float(m.group(1)), float(m.group(2))
    assert hi - lo == pytest.approx(1e-4)
    c = cct(_npcc_dess(variant), tol=1e-4)
    assert c.status == "found"
    assert max(hi - c.lo_s, c.hi_s - lo) <= 1e-3, ((c.lo_s, c.hi_s), (lo, hi))


def test_ieeet1_is_ieeex1_without_its_lead_lag():
    """NPCC's 24 IEEEX1 records (all TB = TC = 0) written as IEEET1: the same parameter rows, bit for bit."""
    a, b = DetailedPlant(_npcc_dess("full")), DetailedPlant(_npcc_dess("ieeet1"))
    assert b.models["exciter"] == {"IEEET1": 24}
    assert np.array_equal(a.P, b.P)


def test_pss4b_band_limits_are_not_the_exciters_input_limits(tmp_path):
    """PSS4B's intermediate-band limit (0.15 pu) has its own parameter row: it used to share one with the exciter
    input limiter (EXST1/ESST1A VIMAX, 1e9 elsewhere) and took that value on a dyr case. Low band driven to +0.075,
    intermediate band to its negative limit: V_s = 0.075 - 0.15 on every machine with an exciter."""
    from plant_server.detailed.pss import pss_output_and_derivs
    dyr = tmp_path / "kundur_mixed.dyr"
    dyr.write_text(KUNDUR_DYR)
    p = DetailedPlant(Scenario(case=str(KUNDUR_RAW), dyr=str(dyr), model="detailed", controller="none", pss="pss4b",
                               fault_bus=None, trip=[], tf_s=0.1))
    X = np.zeros_like(p.X)
    X[L.PSS0 + 1] = 10.0                          # band L lag state: k_L s2 far beyond +V_LMAX
    X[L.PSS0 + 3] = -10.0                         # band I: far beyond -V_IMAX
    DX = np.zeros_like(X)
    vs = [pss_output_and_derivs(X, p.P, i, 0.0, DX) for i in range(3)]
    assert vs == pytest.approx([0.075 - 0.15] * 3)


def test_layout_is_derived_from_the_names():
    """Every state, parameter and kind is a name; rows and codes are their positions (no hand numbering)."""
    from dess.config.scenario import PSS_TYPES
    assert [getattr(L, "P_" + n) for n in L.PARAM_NAMES] == list(range(L.NP))
    assert [getattr(L, n) for n in L.STATE_NAMES] == list(range(L.NV))
    assert L.KINDS["PSS"][:len(PSS_TYPES)] == PSS_TYPES          # the scenario's choices first, then dyr-only kinds
    assert (L.code("EXC", "dc1a"), L.EXC_DC1A, L.kind("MODEL", L.MODEL_GENCLS)) == (2.0, 2.0, "gencls")
    with pytest.raises(ValueError, match="unknown EXC kind 'x' \\(none, static, dc1a"):
        L.code("EXC", "x")


# Single models against ANDES on Kundur (validation/andes_models.py: the four GENROU of kundur_full.dyr, no exciter,
# no governor, plus the variant's model on every machine; fault at bus 7 at 0.5 s, cleared with 7-8:1 opened).
def _andes_models():
    import sys
    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "validation"))
    import andes_models
    return andes_models


def _models_run(variant, tmp_path, **kw):
    AM = _andes_models()
    sc = Scenario(case=str(AM.RAW), dyr=str(AM.variant_dyr(variant, tmp_path)), model="detailed", controller="none",
                  governor=True, fault_bus=AM.FAULT_BUS, trip=[list(AM.TRIP)], t_fault_s=AM.T_FAULT,
                  clear_s=AM.CLEAR.get(variant, 0.1), fault_x_pu=AC_FAULT_XF, tf_s=AM.TF, **kw)
    return run(sc)


AC_FAULT_XF = 1e-8


def _models_difference_deg(variant, r):
    import pandas as pd
    ref = pd.read_csv(DATA / f"andes_kundur_{variant}.csv", comment="#")
    t = ref["t_s"].to_numpy()
    ours = np.column_stack([np.interp(t, r.t, r.delta[:, i]) for i in range(r.delta.shape[1])])
    return np.abs(np.degrees(ours - ref[[c for c in ref.columns if c.startswith("delta_")]].to_numpy()))


def test_genrou_saturation_matches_andes_on_kundur(tmp_path):
    """GENROU S(1.0) = 0.09, S(1.2) = 0.38 on Kundur's four machines: initial rotor angles within 1e-4 deg of ANDES's
    (measured 5e-5; saturation moves them by 2.6-2.8 deg), the 5-s swing within 0.05 deg (measured 0.016; without
    saturation dess is 218 deg away: the machines separate)."""
    p, r = _models_run("sat", tmp_path)
    assert p.init_residual < 1e-9 and not p.notes
    assert np.all(p.P[L.P_MSB] > 0) and np.all(p.P[L.P_GQD] > 0)
    d = _models_difference_deg("sat", r)
    assert d[0].max() < 1e-4
    assert d.max() < 0.05
    p0 = DetailedPlant(Scenario(case=str(KUNDUR_RAW), dyr=str(_plain_dyr(tmp_path)), model="detailed",
                                fault_bus=None, trip=[]))
    assert np.degrees(np.abs(p0.X[L.DELTA] - p.X[L.DELTA])).min() > 2.5


def test_gensal_matches_andes_genrou_with_xq1_equal_xq_on_kundur(tmp_path):
    """Kundur's four machines as GENSAL (PSS/E: one q-axis circuit) against ANDES's GENROU with X'q = Xq, the same
    circuit (validation/andes_models.py, variant gensal; no saturation): initial rotor angles within 1e-4 deg
    (measured 5e-5), the 5-s swing within 0.05 deg (measured 0.023; the same data as GENROU is 186 deg away)."""
    p, r = _models_run("gensal", tmp_path)
    assert p.models["machine"] == {"GENSAL": 4} and p.init_residual < 1e-9 and not p.notes
    d = _models_difference_deg("gensal", r)
    assert d[0].max() < 1e-4 and d.max() < 0.05


def test_gensal_saturation_runs_unchecked_and_is_refused_under_strict(tmp_path):
    """GENSAL's saturation (psi''_d only) has no reference here: a warning naming the machines, refused under
    --strict in one line."""
    text = _andes_models().variant_text("gensal").replace("0.60000E-01 0.0000 0.0000 /", "0.60000E-01 0.1 0.3 /")
    dyr = tmp_path / "gensal_sat.dyr"
    dyr.write_text(text)
    sc = dict(case=str(KUNDUR_RAW), dyr=str(dyr), model="detailed", fault_bus=None, trip=[], tf_s=0.1)
    p = DetailedPlant(Scenario(**sc))
    assert any("GENSAL saturation" in n and "run unchecked" in n and "1:1" in n for n in p.notes), p.notes
    with pytest.raises(UsageError, match=r"gensal_sat.dyr: GENSAL saturation .* \(--strict\)"):
        DetailedPlant(Scenario(**sc, strict=True))


def _plain_dyr(tmp_path):
    return _andes_models().variant_dyr("plain", tmp_path)


@pytest.mark.parametrize("s10,s12,msg", [(0.09, 0.0, "no quadratic"), (0.2, 0.1, "no quadratic"),
                                         (-0.1, 0.3, "must not be negative")])
def test_bad_saturation_is_one_line_naming_the_record(tmp_path, s10, s12, msg):
    dyr = tmp_path / "bad.dyr"
    dyr.write_text(KUNDUR_DYR.replace("1.8 1.7 0.3 0.55 0.25 0.2 0.0 0.0 /\n3", f"1.8 1.7 0.3 0.55 0.25 0.2 {s10} {s12} /\n3"))
    with pytest.raises(UsageError, match=rf"bad.dyr:6: GENROU of machine '1' at bus 3: .*{msg}"):
        DetailedPlant(Scenario(case=str(KUNDUR_RAW), dyr=str(dyr), model="detailed", fault_bus=None, trip=[]))


IEEE14_RAW, IEEE14_DYR = CASES / "ieee14" / "ieee14.raw", CASES / "ieee14" / "ieee14.dyr"


def _ieee14(tmp_path, **kw):
    dyr = tmp_path / "ieee14_copy.dyr"          # a fresh file name: the notes are said once per process and case
    dyr.write_text(IEEE14_DYR.read_text())
    return Scenario(case=str(IEEE14_RAW), dyr=str(dyr), model="detailed", controller="none", fault_bus=None,
                    trip=[], tf_s=0.1, **kw)


def test_startup_lines_name_each_machines_models_and_dropped_records(tmp_path, capsys):
    from plant_server.case import case_for, check_event
    sc = _ieee14(tmp_path)
    check_event(case_for(sc), sc)
    DetailedPlant(sc)
    err = capsys.readouterr().err
    assert "--model classical takes" not in err
    assert "dess:   GENROU saturated + ESST3A: 1:1, 3:1, 6:1, 8:1\n" in err
    assert "dess:   GENROU saturated + EXST1: 2:1\n" in err
    assert "dess:   record not run, ST2CUT (--pss none): 1:1, 2:1\n" in err
    assert "dess:   record not run, TGOV1 (--governor off): 1:1, 6:1, 8:1\n" in err
    assert "dess:   record not run, IEEEG1 (--governor off): 2:1, 3:1\n" in err
    DetailedPlant(sc)                             # once per process
    assert "GENROU saturated" not in capsys.readouterr().err
    (tmp_path / "classical").mkdir()
    dyr = tmp_path / "classical" / "ieee14_copy.dyr"
    dyr.write_text(IEEE14_DYR.read_text())
    sc = sc.replace(model="classical", dyr=str(dyr))
    check_event(case_for(sc), sc)
    assert "--model classical takes x'd, H and D from them" in capsys.readouterr().err


def test_mapping_notes_are_warnings_and_refused_under_strict(tmp_path, capsys):
    dyr = tmp_path / "kundur_sat.dyr"
    dyr.write_text(KUNDUR_DYR.replace("1.8 1.7 0.3 0.55 0.25 0.2 0.0 0.0 /\n2", "1.8 1.7 0.3 0.55 0.25 0.2 0.09 0.38 /\n2"))
    sc = Scenario(case=str(KUNDUR_RAW), dyr=str(dyr), model="detailed", machine="twoaxis", fault_bus=None, trip=[])
    DetailedPlant(sc)
    assert ("dess: warning: kundur_sat.dyr: machine saturation (S10, S12) under --machine twoaxis, not modelled by "
            "the detailed plant (ignored): 2:1\n") in capsys.readouterr().err
    with pytest.raises(UsageError, match=r"saturation \(S10, S12\) under --machine twoaxis.*\(--strict\): 2:1"):
        DetailedPlant(sc.replace(strict=True))


def test_ieeeg1_matches_andes_on_kundur(tmp_path):
    """IEEEG1 (ieee14.dyr's data, rate limits out of reach) on Kundur's four GENROU: 0.05 deg over 5 s (measured
    0.008; without the governors the machines separate)."""
    p, r = _models_run("ieeeg1", tmp_path)
    assert p.models["governor"] == {"IEEEG1": 4} and p.init_residual < 1e-9
    assert np.all(p.P[L.P_GK7] == 1.0) and p.P[L.P_KGOV, 0] == pytest.approx(20 * 9.0)     # K7 0.3 normalised; K x 900/100
    assert any("K1..K8 sum to 0.3: normalised to 1" in n for n in p.notes)
    assert _models_difference_deg("ieeeg1", r).max() < 0.05


@pytest.mark.parametrize("edit,msg", [(("0.2 10 -10", "0 10 -10"), "T3 = 0: must be positive"),
                                      (("0.2 10 -10", "0.2 -10 10"), "inverted limits"),
                                      (("0 0.3 0 /", "0 0 0 /"), "K1..K8 sum to 0")])
def test_bad_ieeeg1_record_is_one_line_naming_it(tmp_path, edit, msg):
    text = _andes_models().variant_text("ieeeg1").replace(*edit)
    dyr = tmp_path / "bad.dyr"
    dyr.write_text(text)
    with pytest.raises(UsageError, match=rf"^bad.dyr:2: IEEEG1 of machine '1' at bus 1: {msg}"):
        DetailedPlant(Scenario(case=str(KUNDUR_RAW), dyr=str(dyr), model="detailed", governor=True, fault_bus=None,
                               trip=[]))


def test_esst3a_matches_andes_on_kundur(tmp_path):
    """ESST3A (ieee14.dyr's data with K_I = X_L = 0, see validation/andes_models.py) on Kundur's four GENROU:
    0.05 deg over 5 s (measured 0.012; without the exciters the machines separate)."""
    p, r = _models_run("esst3a", tmp_path)
    assert p.models["exciter"] == {"ESST3A": 4} and p.init_residual < 1e-9 and not p.warnings
    assert np.all(p.P[L.P_EXC] == L.EXC_ESST3A)
    assert _models_difference_deg("esst3a", r).max() < 0.05


def test_esst3a_source_current_terms_on_the_machine_base(tmp_path):
    dyr = tmp_path / "k.dyr"
    dyr.write_text(_andes_models().variant_text("esst3a").replace("3.67 0.0 5.48 0.01 0.0", "3.67 0.435 5.48 0.01 0.0098"))
    p = DetailedPlant(Scenario(case=str(KUNDUR_RAW), dyr=str(dyr), model="detailed", fault_bus=None, trip=[]))
    assert p.P[L.P_KI3, 0] == pytest.approx(0.435 / 9) and p.P[L.P_XL3, 0] == pytest.approx(0.0098 / 9)
    assert p.P[L.P_KP3I, 0] == pytest.approx(3.67 * np.sin(np.radians(3.33)))
    assert p.init_residual < 1e-9


def test_bad_esst3a_record_is_one_line_naming_it(tmp_path):
    dyr = tmp_path / "bad.dyr"
    dyr.write_text(_andes_models().variant_text("esst3a").replace("0.02 0.2 -0.2 8.0", "0.02 -0.2 0.2 8.0"))
    with pytest.raises(UsageError, match=r"^bad.dyr:2: ESST3A of machine '1' at bus 1: inverted limits VIMAX -0.2 < VIMIN 0.2"):
        DetailedPlant(Scenario(case=str(KUNDUR_RAW), dyr=str(dyr), model="detailed", fault_bus=None, trip=[]))


def test_st2cut_matches_andes_on_kundur(tmp_path):
    """ST2CUT (ieee14.dyr's bus-2 data, speed input) with the ESST3A above on Kundur's four GENROU, --pss pss1a (the
    file's stabilisers): 0.05 deg over 5 s (measured 0.011; without it the ESST3A case is 345 deg away)."""
    p, r = _models_run("st2cut", tmp_path, pss="pss1a")
    assert p.models["pss"] == {"ST2CUT": 4} and p.init_residual < 1e-9
    assert np.all(p.P[L.P_PSS] == L.PSS_ST2CUT)
    assert _models_difference_deg("st2cut", r).max() < 0.05


@pytest.mark.parametrize("edit,msg", [(("1 0 0 0 10.0", "2 0 0 0 10.0"), "MODE 2, MODE2 0: dess feeds"),
                                      (("3.0 3.0 0.15", "3.0 0.0 0.15"), "T4 = 0: must be positive"),
                                      (("0.05 -0.05 0.0 0.0", "-0.05 0.05 0.0 0.0"), "inverted limits")])
def test_bad_st2cut_record_is_one_line_naming_it(tmp_path, edit, msg):
    dyr = tmp_path / "bad.dyr"
    dyr.write_text(_andes_models().variant_text("st2cut").replace(*edit))
    with pytest.raises(UsageError, match=rf"^bad.dyr:3: ST2CUT of machine '1' at bus 1: {msg}"):
        DetailedPlant(Scenario(case=str(KUNDUR_RAW), dyr=str(dyr), model="detailed", pss="pss1a", fault_bus=None,
                               trip=[]))


# IEEE 14 with every record of ieee14.dyr against ANDES (validation/andes_ieee14.py): fault at bus 4 at 0.5 s,
# cleared after 0.1 s with 4-5:1 opened.
def _ieee14_full(tmp_path, **kw):
    """The reference's scenario: its copy of ieee14.raw (switched shunts as fixed shunts, see the script)."""
    import sys
    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "validation"))
    import andes_ieee14 as AI
    base = dict(case=str(AI.raw_copy(tmp_path)), dyr=str(AI.DYR), model="detailed", controller="none", pss="pss1a", governor=True,
                strict=True, fault_bus=AI.FAULT_BUS, trip=[list(AI.TRIP)], t_fault_s=AI.T_FAULT, clear_s=AI.CLEAR,
                fault_x_pu=AC_FAULT_XF, tf_s=AI.TF)
    return Scenario(**{**base, **kw})


def test_ieee14_every_record_rotor_angles_match_andes_over_5_s(tmp_path):
    """5 GENROU with saturation, 4 ESST3A, 1 EXST1, 2 ST2CUT, 1 IEEEST (power input), 3 TGOV1, 2 IEEEG1, every
    record under --strict: within 0.05 deg of ANDES over 5 s (measured: 4e-6 deg at t = 0, 0.008 deg at most).
    The CCT and the eigenvalues: tests/plant_server/test_ieee14_andes.py."""
    import pandas as pd
    p, r = run(_ieee14_full(tmp_path))
    assert p.models == {"machine": {"GENROU": 5}, "exciter": {"ESST3A": 4, "EXST1": 1},
                        "pss": {"ST2CUT": 2, "IEEEST": 1}, "governor": {"TGOV1": 3, "IEEEG1": 2}}
    assert p.init_residual < 1e-9
    ref = pd.read_csv(DATA / "andes_ieee14_full.csv", comment="#")
    assert _max_angle_difference_deg(ref, r, p.case.gen_ids) < 0.05


def test_esdc2a_runs_under_strict_in_equilibrium(tmp_path):
    """ESDC2A (DC1A with V_t-scaled regulator limits) starts in equilibrium and, checked against ANDES
    (tests/plant_server/test_wecc_full.py), is accepted under --strict."""
    dyr = tmp_path / "k.dyr"
    dyr.write_text(_andes_models().variant_text("esdc2a"))
    sc = Scenario(case=str(KUNDUR_RAW), dyr=str(dyr), model="detailed", fault_bus=None, trip=[], tf_s=0.5,
                  strict=True)
    p, r = run(sc)
    assert p.models["exciter"] == {"ESDC2A": 4} and p.init_residual < 1e-9 and np.all(p.P[L.P_VRSCALE] == 1)
    assert np.max(np.abs(r.delta - r.delta[0])) < 1e-9
    assert not any("ESDC2A" in n for n in p.notes)


def test_bad_esdc2a_record_is_one_line_naming_it(tmp_path):
    dyr = tmp_path / "bad.dyr"
    dyr.write_text(_andes_models().variant_text("esdc2a").replace("5.2 -4.16", "-5.2 4.16"))
    with pytest.raises(UsageError, match=r"^bad.dyr:2: ESDC2A of machine '1' at bus 1: inverted limits VRMAX -5.2"):
        DetailedPlant(Scenario(case=str(KUNDUR_RAW), dyr=str(dyr), model="detailed", fault_bus=None, trip=[]))


def test_st2cut_power_input_matches_andes_on_kundur(tmp_path):
    """ST2CUT with the electrical-power input (MODE 3, P_e on MBASE; validation/andes_models.py st2cut3): within
    0.2 deg of ANDES over 5 s (measured 0.116; the stabiliser moves the swing by 95 deg)."""
    p, r = _models_run("st2cut3", tmp_path, pss="pss1a")
    assert p.models["pss"] == {"ST2CUT": 4} and np.all(p.P[L.P_PSSIN] == 1) and p.init_residual < 1e-9
    assert _models_difference_deg("st2cut3", r).max() < 0.2
