"""The PSS/E governors IEESGO, HYGOV, GAST (plant_server/detailed/governor_psse.py): each alone on Kundur's four
GENROU against ANDES 2.0 (validation/andes_models.py, tests/data/andes_kundur_<variant>.csv), their records'
checks, and the linearisation with their states."""
import numpy as np
import pytest

from dess.config.errors import UsageError
from dess.config.scenario import Scenario
from plant_server.detailed import DetailedPlant
from plant_server.detailed import layout as L

from test_detailed_cases import KUNDUR_RAW, _andes_models, _models_difference_deg, _models_run, run

# measured 2026-12-21 (max over the four machines and 5 s): ieesgo 0.012, hygov 0.016, gast 0.008 deg
MEASURED = {"ieesgo": 0.012, "hygov": 0.016, "gast": 0.008}
KIND = {"ieesgo": L.GOV_IEESGO, "hygov": L.GOV_HYGOV, "gast": L.GOV_GAST}


@pytest.mark.parametrize("variant", list(MEASURED))
def test_governor_matches_andes_on_kundur(variant, tmp_path):
    """Rotor angles within 0.05 deg of ANDES over 5 s (the issue's bound is 0.5; measured in MEASURED, the size of
    the other single-model checks), from an exact equilibrium; without the governor the same fault moves the
    angles by degrees from the reference (so the check sees the governor)."""
    p, r = _models_run(variant, tmp_path)
    model = variant.upper()
    assert p.models["governor"] == {model: 4} and p.init_residual < 1e-9 and not p.warnings
    assert np.all(p.P[L.P_GOV] == KIND[variant])
    d = _models_difference_deg(variant, r)
    assert d.max() < 0.05
    _, r0 = run(p.sc.replace(governor=False))
    assert _models_difference_deg(variant, r0).max() > 1.0


def test_governor_rows_on_the_system_base(tmp_path):
    """Kundur's MBASE 900 on S_b 100: IEESGO K1 20 and PMAX 1 x 9; GAST 1/R = 20 x 9, AT x 9; HYGOV on its machine
    base with M_B/S_b = 9, its gate at P_m/(9 A_t) + q_NL."""
    AM = _andes_models()

    def plant(v):
        return DetailedPlant(Scenario(case=str(KUNDUR_RAW), dyr=str(AM.variant_dyr(v, tmp_path)), model="detailed",
                                      governor=True, fault_bus=None, trip=[]))
    p = plant("ieesgo")
    assert p.P[L.P_KGOV, 0] == pytest.approx(180.0) and p.P[L.P_GVMAX, 0] == pytest.approx(9.0)
    p = plant("gast")
    assert p.P[L.P_KGOV, 0] == pytest.approx(180.0) and p.P[L.P_GLIM, 0] == pytest.approx(9.0)
    p = plant("hygov")
    assert p.P[L.P_GZI, 0] == pytest.approx(9.0) and p.P[L.P_GVMAX, 0] == 1.0
    assert p.X[L.GOV3] == pytest.approx(p.P_m0 / (9.0 * 1.0577) + 0.1)


BAD = [("ieesgo", ("0.01 0.0 0.15", "0.01 0.0 0.0"), "IEESGO", "T3 = 0: must be positive"),
       ("ieesgo", ("0.43 1.0 0.0", "0.43 0.0 1.0"), "IEESGO", "inverted limits PMAX 0 < PMIN 1"),
       ("ieesgo", ("0.3 8.0", "-0.3 8.0"), "IEESGO", "T4 = -0.3: must not be negative"),
       ("hygov", ("0.06 0.4 22.5 0.05", "0.06 0.4 22.5 0.0"), "HYGOV", "Tf = 0: must be positive"),
       ("hygov", ("1.0577 0.5 0.1", "0.0 0.5 0.1"), "HYGOV", "At = 0: must be positive"),
       ("hygov", ("1.0 1.0 0.0 1.0", "1.0 0.0 1.0 1.0"), "HYGOV", "inverted limits GMAX 0 < GMIN 1"),
       ("gast", ("0.05 0.4 0.1 3.0", "0.05 0.4 0.1 0.0"), "GAST", "T3 = 0: must be positive"),
       ("gast", ("1.0 -0.05 0.0", "-0.05 1.0 0.0"), "GAST", "inverted limits VMAX -0.05 < VMIN 1")]


@pytest.mark.parametrize("variant,edit,model,msg", BAD)
def test_bad_governor_record_is_one_line_naming_it(tmp_path, variant, edit, model, msg):
    text = _andes_models().variant_text(variant)
    assert edit[0] in text
    dyr = tmp_path / "bad.dyr"
    dyr.write_text(text.replace(*edit))
    with pytest.raises(UsageError, match=rf"^bad.dyr:2: {model} of machine '1' at bus 1: {msg}"):
        DetailedPlant(Scenario(case=str(KUNDUR_RAW), dyr=str(dyr), model="detailed", governor=True, fault_bus=None,
                               trip=[]))


@pytest.mark.parametrize("variant", list(MEASURED))
def test_linearisation_takes_the_governor_states(variant, tmp_path):
    """dess eig's Jacobian has the governor's states, and a 1e-5 rad kick of machine 1 follows expm(A t) x0 over
    2 s within 1e-3 of the nonlinear run's swing (as test_detailed.py's check of the other models; measured with
    HYGOV 1.0e-4, and 1.0e-3 for a 1e-4 kick: the error scales with the kick squared, HYGOV's q^2/g^2, not a
    Jacobian error)."""
    from scipy.linalg import expm
    from plant_server.detailed.linear import linearize
    AM = _andes_models()
    p = DetailedPlant(Scenario(case=str(AM.RAW), dyr=str(AM.variant_dyr(variant, tmp_path)), model="detailed",
                               controller="none", governor=True, fault_bus=None, trip=[], tf_s=2.0))
    lm = linearize(p)
    rows = {"ieesgo": {L.GOV1, L.GOV2, L.GOV3, L.GOV4, L.GOV5}, "hygov": {L.GOV1, L.GOV2, L.GOV3, L.GOV4},
            "gast": {L.GOV1, L.GOV2, L.GOV3}}[variant]
    assert {r for r, i in lm.states if i == 0} >= rows
    d0 = p.X[L.DELTA].copy()
    x0 = np.zeros(lm.A.shape[0])
    x0[lm.states.index((L.DELTA, 0))] = 1e-5
    p.X[L.DELTA, 0] += 1e-5
    while not p.done:
        p.advance(np.zeros(p.n_gen))
    lin = lm.C_d @ (expm(lm.A * 2.0) @ x0)
    nl = p.X[L.DELTA] - d0
    assert np.max(np.abs(nl - lin)) < 1e-3 * np.max(np.abs(nl))


def test_hygov_gate_velocity_limit_holds(tmp_path):
    """With VELM = 0.02 pu/s (the Kundur check keeps it out of reach: 1 pu/s) the desired gate c moves at most
    VELM over each sampling period through the fault, and does reach it (ANDES bounds another quantity: not
    compared; with VELM 1 the same fault moves it at 0.106 pu/s)."""
    text = _andes_models().variant_text("hygov").replace("0.05 0.2 1.0 1.0 0.0", "0.05 0.2 0.02 1.0 0.0")
    dyr = tmp_path / "k.dyr"
    dyr.write_text(text)
    AM = _andes_models()
    p = DetailedPlant(Scenario(case=str(KUNDUR_RAW), dyr=str(dyr), model="detailed", controller="none",
                               governor=True, fault_bus=AM.FAULT_BUS, trip=[list(AM.TRIP)], t_fault_s=0.5,
                               clear_s=0.1, fault_x_pu=1e-8, tf_s=2.0))
    assert np.all(p.P[L.P_GVELM] == 0.02)
    c = [p.X[L.GOV2].copy()]
    while not p.done:
        p.advance(np.zeros(p.n_gen))
        c.append(p.X[L.GOV2].copy())
    rate = np.abs(np.diff(np.array(c), axis=0)) / p.sc.Ts_s
    assert rate.max() <= 0.02 * (1 + 1e-9) and rate.max() > 0.019


def test_gast_low_value_gate_takes_the_load_limit():
    """GAST's valve follows min(speed-governor demand, A_T + K_T (A_T - x_3)) (PSS/E's low-value gate), and P_m is
    x_2 - D_turb d_omega: at x_3 = 1.2 above A_T = 1 the load limit 1 - 2 x 0.2 = 0.6 wins over the demand 1.0."""
    from plant_server.detailed.governor_psse import gast_pm
    P = np.zeros((L.NP, 1))
    X = np.zeros((L.NV, 1))
    DX = np.zeros_like(X)
    P[L.P_GOV] = L.GOV_GAST
    P[L.P_GREF], P[L.P_KGOV], P[L.P_GLIM], P[L.P_GKT] = 1.0, 20.0, 1.0, 2.0
    P[L.P_GT1], P[L.P_GT2], P[L.P_GT3], P[L.P_GVMAX], P[L.P_GVMIN], P[L.P_GDT] = 0.4, 0.1, 3.0, 1.5, 0.0, 0.5
    X[L.GOV1], X[L.GOV2], X[L.GOV3] = 0.9, 0.8, 1.2
    pm = gast_pm(X, P, 0, 0.0, DX)
    assert pm == pytest.approx(0.8) and DX[L.GOV1, 0] == pytest.approx((0.6 - 0.9) / 0.4)
    X[L.GOV3] = 0.5                                  # limit 2.0: the demand 1 - 20 x 0.01 = 0.8 wins
    pm = gast_pm(X, P, 0, 0.01, DX)
    assert pm == pytest.approx(0.8 - 0.005) and DX[L.GOV1, 0] == pytest.approx((0.8 - 0.9) / 0.4)
    assert DX[L.GOV2, 0] == pytest.approx((0.9 - 0.8) / 0.1) and DX[L.GOV3, 0] == pytest.approx((0.8 - 0.5) / 3.0)
