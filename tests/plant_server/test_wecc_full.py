"""ESDC2A against ANDES 2.0 on Kundur (validation/andes_models.py esdc2a0, esdc2aw) and WECC 179-bus with every record
of wecc_full.dyr against ANDES (validation/andes_wecc.py). The case files are read from the installed ANDES (test
extras); the references are stored in tests/data, ANDES does not run here."""
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from dess.config.scenario import Scenario
from plant_server.detailed import DetailedPlant
from plant_server.detailed import layout as L
from plant_server.detailed.linear import linearize

DATA = Path(__file__).resolve().parents[1] / "data"
sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "validation"))


def _run(sc):
    p = DetailedPlant(sc)
    z = np.zeros(p.n_gen)
    while not p.done:
        p.advance(z)
    return p, p.result()


def _difference_deg(ref, r, gen_ids):
    t = ref["t_s"].to_numpy()
    ours = np.column_stack([np.interp(t, r.t, r.delta[:, i]) for i in range(r.delta.shape[1])])
    return np.degrees(ours - ref[[f"delta_{b}_{m}_rad" for b, m in gen_ids]].to_numpy())


def _kundur(variant, tmp_path, **kw):
    import andes_models as AM
    return Scenario(case=str(AM.RAW), dyr=str(AM.variant_dyr(variant, tmp_path)), model="detailed", controller="none",
                    strict=True, fault_bus=AM.FAULT_BUS, trip=[list(AM.TRIP)], t_fault_s=AM.T_FAULT,
                    clear_s=AM.CLEAR[variant], fault_x_pu=1e-8, tf_s=AM.TF, **kw)


def test_esdc2a_matches_andes_on_kundur_with_limits_out_of_reach(tmp_path):
    """ESDC2A on Kundur's four machines, TR = 0 (ANDES 2.0's ESDC2A has none) and VRMAX/VRMIN +-99 (times V_t):
    within 0.05 deg of ANDES over 5 s (measured 0.010), under --strict."""
    p, r = _run(_kundur("esdc2aw", tmp_path))
    assert p.models["exciter"] == {"ESDC2A": 4} and np.all(p.P[L.P_VRSCALE] == 1) and p.init_residual < 1e-9
    d = _difference_deg(pd.read_csv(DATA / "andes_kundur_esdc2aw.csv", comment="#"), r, p.case.gen_ids)
    assert np.abs(d).max() < 0.05


def test_esdc2a_on_its_vt_scaled_limits_differs_from_andes_only_in_common_mode(tmp_path):
    """The same with the record's limits (5.2, -4.16 times V_t), reached during the fault: the machines' angles
    relative to each other within 0.1 deg of ANDES (measured 0.063), all four drifting together by up to 2.44 deg
    by 5 s. The drift is ANDES's: on its limit ANDES's E_fd rises faster than its own equation at its stored values
    (machine 2 over the fault: +0.0581 pu stored, +0.0457 from T_E dE_fd/dt = V_R - K_E E_fd on the stored V_R and
    E_fd; machine 4, never on its limit: equal), and the extra field energy stays in the free-running frequency
    (no governor)."""
    p, r = _run(_kundur("esdc2a0", tmp_path))
    d = _difference_deg(pd.read_csv(DATA / "andes_kundur_esdc2a0.csv", comment="#"), r, p.case.gen_ids)
    assert np.abs(d - d.mean(axis=1, keepdims=True)).max() < 0.1
    assert np.abs(d).max() < 3.0


def test_ieeest_of_wecc_matches_andes_on_kundur(tmp_path):
    """WECC's IEEEST record (power input, one 0.75-s lag, washout 1/4.2 s, KS -2, +-0.1) on Kundur's four machines with
    ESST3A (validation/andes_models.py ieeest): within 0.05 deg of ANDES's TDS over 5 s (measured 0.011; the
    stabiliser moves the swing by 143 deg). The evidence that ANDES's EIG, 0.040 1/s from dess's eigenvalues on
    this case, is what differs on IEEEST."""
    p, r = _run(_kundur("ieeest", tmp_path, pss="pss1a"))
    assert p.models["pss"] == {"IEEEST": 4} and np.all(p.P[L.P_PSSIN] == 1)
    d = _difference_deg(pd.read_csv(DATA / "andes_kundur_ieeest.csv", comment="#"), r, p.case.gen_ids)
    assert np.abs(d).max() < 0.05


def test_esdc2a_regulator_state_follows_its_falling_vt_limit(tmp_path):
    """Non-windup limit (IEEE 421.5 Annex E, PSS/E): while V_t sags in the fault the regulator state V_R is held at
    V_t VRMAX, not left where it was when it reached the limit (then the output would jump back up at the clearing
    instead of rising from the limit). Machine 1 at 1/30 s after the fault: V_R 3.419 = 5.2 V_t (3.741 before)."""
    p = DetailedPlant(_kundur("esdc2a0", tmp_path).replace(tf_s=0.6))
    z = np.zeros(p.n_gen)
    seen = 0
    while not p.done:
        p.advance(z)
        if 0.52 < p.t < 0.6:
            vt = p._aux_now()[L.A_VT]
            assert np.all(p.X[L.VR] <= 5.2 * vt + 1e-3), (p.t, p.X[L.VR], 5.2 * vt)
            seen += int(np.any(p.X[L.VR] >= 5.2 * vt - 1e-3))
    assert seen > 0                               # a regulator did sit on its limit


# WECC 179-bus with every record of wecc_full.dyr (29 GENROU with saturation, 17 EXST1, 8 ESDC2A, 4 ESST3A, 25 ST2CUT,
# 4 IEEEST, 29 IEEEG1) against ANDES (validation/andes_wecc.py): both read one copy of the file with the ESDC2A TR
# at 0 (ANDES has none) and the IEEEG1 valve rate limits UO/UC at +-99 pu/s (ANDES applies them to its system-base
# valve, PSS/E and dess on the machine base); fault at bus 75 at 0.5 s, cleared after 0.1 s with 68-75:1 opened.
def _wecc(tmp_path, variant="full", **kw):
    import andes_wecc as AW
    return AW.dess_scenario(tmp_path).replace(dyr=str(AW.variant_dyr(tmp_path, variant)), **kw)


def test_wecc_every_record_under_strict_rotor_angles_match_andes_over_5_s(tmp_path):
    """Every record, --strict: the 29 rotor angles within 0.1 deg of ANDES over 5 s (measured 0.037 deg, machine
    139:1 at 4.76 s; 6e-4 deg at t = 0). With the file's UO/UC = +-1 pu/s ANDES is 62 deg away: on its system-base
    valve that is 1/12 to 1/69 of the machine-base rate PSS/E defines, which dess never reaches in this event."""
    import andes_wecc as AW
    p, r = _run(_wecc(tmp_path))
    assert p.models == AW.MODELS
    assert p.init_residual < 1e-9
    assert p.init_iterations < 10        # stops at round-off (5 passes; it ran all 50 at ~2e-13 before)
    d = _difference_deg(pd.read_csv(DATA / "andes_wecc_full.csv", comment="#"), r, p.case.gen_ids)
    assert np.abs(d).max() < 0.1


def test_wecc_every_record_matches_andes_with_its_esst3a_on_the_psse_base(tmp_path):
    """The same run against ANDES with ESST3A's K_I, X_L times S_b/MBASE (validation/andes_wecc.py --esst3a-psse:
    ANDES 2.0 feeds them the system-base current), where its ESST3A is PSS/E's as dess's is: within 0.02 deg over 5 s
    (measured 0.012; 0.037 against the file as ANDES reads it, that base being the rest of the difference)."""
    p, r = _run(_wecc(tmp_path))
    d = _difference_deg(pd.read_csv(DATA / "andes_wecc_full_psse.csv", comment="#"), r, p.case.gen_ids)
    assert np.abs(d).max() < 0.02
    d0 = _difference_deg(pd.read_csv(DATA / "andes_wecc_full.csv", comment="#"), r, p.case.gen_ids)
    assert np.abs(d0).max() > 0.03


def _least_damped(mu, n=10):
    osc = mu[mu.imag > 0.1]
    return osc[np.argsort(-osc.real / np.abs(osc))][:n]


def _eig_distance(tmp_path, variant):
    from plant_server.detailed.linear import linearize
    ref = pd.read_csv(DATA / "andes_wecc_full_eig.csv", comment="#")
    ref = ref[ref["variant"] == variant]
    mu = _least_damped(ref["real"].to_numpy() + 1j * ref["imag"].to_numpy())
    ev = np.linalg.eigvals(linearize(DetailedPlant(_wecc(tmp_path, variant, fault_bus=None, trip=[]))).A)
    return np.array([np.abs(ev - z).min() for z in mu])


@pytest.mark.parametrize("variant", ["nopss", "noesdc2a"])
def test_wecc_least_damped_modes_match_andes_without_stabilisers(tmp_path, variant):
    """The ten least-damped oscillatory modes of ANDES's state matrix (EIG), each within 1e-3 1/s of a dess
    eigenvalue (measured: 4.4e-4 for nopss, 9.8e-4 for noesdc2a, the -0.080+5.915j mode), without the
    stabilisers (nopss: ST2CUT and IEEEST removed; noesdc2a: ESDC2A too). Both have growing modes (+0.317 1/s at
    8.08 rad/s) in ANDES and in dess alike. ANDES's EIG holds ESST3A's V_E constant; with PSS/E's (machine-base)
    current V_E moves little, hence the 1e-3 here; the reference from ANDES's residual is 1e-5 away (below)."""
    assert _eig_distance(tmp_path, variant).max() < 1e-3


def _fd_reference(variant, source="fd"):
    """validation/andes_fd_eig.py: the eigenvalues from ANDES's own residual (central differences at its initialised
    equilibrium, the linearised DAE's pencil), ANDES's BusFreq modes (-10, -50 1/s; IEEEST's unused frequency
    measurement) left out; source eig: ANDES's EIG of the same build."""
    ref = pd.read_csv(DATA / "andes_fd_eig.csv", comment="#")
    ref = ref[(ref["case"] == "wecc") & (ref["variant"] == variant) & (ref["source"] == source)]
    mu = ref["real"].to_numpy() + 1j * ref["imag"].to_numpy()
    return mu[~(np.isclose(mu, -10.0, atol=1e-7) | np.isclose(mu, -50.0, atol=1e-7))]


def _nearest(ref, ev):
    return np.array([np.abs(ev - z).min() for z in ref])


def test_wecc_least_damped_modes_match_the_andes_residual_every_record(tmp_path):
    """Every record: the ten least-damped oscillatory modes of the linearisation of ANDES's own residual, each within
    1e-3 1/s of a dess eigenvalue (measured 7.5e-6; every reference eigenvalue within 2e-4, measured 8.5e-5). The
    reference's ANDES side has ESST3A on the PSS/E base (variant full_psse; andes_fd_eig.esst3a_psse: ANDES 2.0's
    V_E takes its machine's current on the system base, 16-53 times PSS/E's on these machines). ANDES's EIG of
    that build is 0.076 1/s off on those ten (the old xfail): it holds V_E constant, and its reduction of
    IEEEST's zero-constant filter (0 = u - y, y a state) regularises that row's unknown with a 1 on the diagonal
    (validation/andes_fd_eig.py --explain; the same on ieee14, tests/plant_server/test_fd_eig.py)."""
    fd, eig = _fd_reference("full_psse"), _fd_reference("full_psse", "eig")
    mu = _least_damped(fd)
    ev = np.linalg.eigvals(linearize_wecc(tmp_path, "full"))
    assert _nearest(mu, ev).max() < 1e-3
    assert _nearest(fd, ev).max() < 2e-4
    assert _nearest(mu, eig).max() > 0.05                    # ANDES's EIG: another linearisation (0.076)


def test_wecc_without_stabilisers_matches_the_andes_residual_and_the_base_is_the_cause(tmp_path):
    """Without ST2CUT and IEEEST (nopss): dess within 1e-5 of the reference with ESST3A on the PSS/E base (measured
    4.9e-6, the ten least-damped); against ANDES's file as it is (variant nopss) 2.8e-3, and dess with K_I and X_L
    of its ESST3A records times MBASE/S_b (ANDES's system-base current put into dess's data) within 1e-5 again
    (measured 4.9e-6): the base of the current is the whole difference."""
    import re
    import andes_wecc as AW
    from plant_server.cases.psse_raw import read_raw
    ev = np.linalg.eigvals(linearize_wecc(tmp_path, "nopss"))
    assert _nearest(_least_damped(_fd_reference("nopss_psse")), ev).max() < 1e-5
    as_is = _least_damped(_fd_reference("nopss"))
    assert _nearest(as_is, ev).max() > 2e-3
    c = read_raw(AW.RAW)
    z = {g: float(m) / float(c.base_mva) for g, m in zip(c.gen_ids, c.gen["mBase_MVA"])}
    out = []
    for r in AW.variant_text("nopss").split("/"):
        if re.search(r"'\s*ESST3A\s*'", r):
            tok = r.split()         # bus 'ESST3A' id TR VIMAX VIMIN KM TC TB KA TA VRMAX VRMIN KG KP KI VBMAX KC XL
            k = z[(int(tok[0]), tok[2].strip("'").strip())]
            tok[15], tok[18] = repr(float(tok[15]) * k), repr(float(tok[18]) * k)
            r = "\n " + " ".join(tok) + " "
        out.append(r)
    dyr = tmp_path / "wecc_nopss_esst3a_system_base.dyr"
    dyr.write_text("/".join(out))
    sc = AW.dess_scenario(tmp_path).replace(dyr=str(dyr), fault_bus=None, trip=[])
    ev_andes_base = np.linalg.eigvals(linearize(DetailedPlant(sc)).A)
    assert _nearest(as_is, ev_andes_base).max() < 1e-5


def linearize_wecc(tmp_path, variant):
    return linearize(DetailedPlant(_wecc(tmp_path, variant, fault_bus=None, trip=[]))).A


def test_wecc_every_record_cct_inside_andes_bracket(tmp_path):
    """CCT (180-deg spread over 5 s) within 1 ms of ANDES's: dess's 0.1-ms bracket (0.21318-0.21328 s) against
    ANDES's (0.2133-0.2134 s, stored in the reference's header, h = 1/600 s), whatever the CCTs inside them: at most
    0.22 ms apart."""
    import re
    from dess.studies.experiments import cct
    header = " ".join(ln for ln in (DATA / "andes_wecc_full.csv").read_text().splitlines() if ln.startswith("#"))
    m = re.search(r"stable ([0-9.]+) s, unstable ([0-9.]+) s", header)
    lo, hi = float(m.group(1)), float(m.group(2))
    assert hi - lo == pytest.approx(1e-4)
    c = cct(_wecc(tmp_path), tol=1e-4)
    assert c.status == "found"
    assert max(hi - c.lo_s, c.hi_s - lo) <= 1e-3, ((c.lo_s, c.hi_s), (lo, hi))
