"""The storage device (plant_server.storage, issue 23): the converter lag's step response, the
ramp, the rating, a discharge that reaches soc_min, the energy balance over a run, the limits on
every measurement, and the bad input of the [storage] section (one line, exit 2, nothing written)."""
from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

from dess.config.scenario import Scenario
from dess.studies.simulate import simulate
from helpers import subprocess_env
from plant_server.plant import make_plant
from plant_server.storage import response

QUIET = dict(fault_bus=None, trip=[], tf_s=0.5)          # no event: the grid stays near its equilibrium
H = 1.0 / 120.0                                           # the default integrator step (4 per sample)


def drive(sc, P_of_k):
    """Run the plant alone with setpoints P_of_k(k, plant) (no agents); returns (plant, result)."""
    plant = make_plant(sc)
    while not plant.done:
        plant.advance(P_of_k(plant.k, plant))
    return plant, plant.result()


def test_lag_step_response_is_the_first_order_solution():
    T, u = 0.05, 0.04
    for t in (0.01, 0.05, 0.2):
        x, I = response(0.0, u, T, math.inf, t)
        assert x == pytest.approx(u * (1 - math.exp(-t / T)), rel=1e-14)
        assert I == pytest.approx(u * (t - T * (1 - math.exp(-t / T))), rel=1e-13)
    # through the plant: every integrator step's mean delivered power is the exact lag integral
    sc = Scenario(**QUIET, storage={"t_conv_s": T})
    plant, res = drive(sc, lambda k, p: np.full(p.n_gen, u))
    t = res.t
    exact = u * (t - T * (1 - np.exp(-t / T)))            # integral of the lag output from 0
    mean = np.diff(exact) / np.diff(t)
    assert np.allclose(res.P_out[1:, 0], mean, rtol=0, atol=1e-15)
    assert res.P_out[-1, 0] == pytest.approx(u, rel=1e-4)  # settled after 10 T
    assert res.P_s[0, 0] == u and plant.clipped == 0


def test_ramp_limits_the_rate():
    r_mw = 20.0                                           # 0.2 pu/s on 100 MVA
    x, I = response(0.0, 0.05, 0.0, r_mw / 100, 0.1)
    assert x == pytest.approx(0.02) and I == pytest.approx(0.5 * 0.2 * 0.01)
    x, I = response(0.0, 0.05, 0.0, r_mw / 100, 0.5)       # reaches u at 0.25 s, then holds it
    assert x == 0.05 and I == pytest.approx(0.5 * 0.05 * 0.25 + 0.05 * 0.25)
    # with a lag: linear while |u - x| > r T, then the exponential
    x, _ = response(0.0, 0.05, 0.05, 0.2, 0.3)
    t1 = (0.05 - 0.2 * 0.05) / 0.2
    assert x == pytest.approx(0.05 - 0.2 * 0.05 * math.exp(-(0.3 - t1) / 0.05), rel=1e-12)
    sc = Scenario(**QUIET, storage={"ramp_mw_per_s": r_mw})
    _p, res = drive(sc, lambda k, p: np.full(p.n_gen, 0.05))
    slope = np.diff(res.P_out[1:12, 0]) / H                # mean powers of consecutive steps
    assert np.allclose(slope, 0.2, rtol=1e-9)


def test_rating_in_mw_clips_the_setpoint_and_is_the_measured_limit():
    sc = Scenario(**QUIET, storage={"p_max_mw": 50.0, "t_conv_s": 0.05,
                                    "units": {"39": {"p_max_mw": 80.0}}})
    plant = make_plant(sc)
    m = plant.measure()
    assert [x["P_high"] for x in m] == [0.5] * 9 + [0.8] and [x["P_low"] for x in m] == [-0.5] * 9 + [-0.8]
    plant.advance(np.full(plant.n_gen, 2.0))
    assert plant.clipped == 10 and plant.result().P_s[0].tolist() == [0.5] * 9 + [0.8]


def test_the_ideal_device_measures_todays_limit_and_has_no_states():
    plant = make_plant(Scenario())
    m = plant.measure()
    assert [x["P_high"] for x in m] == [0.1 * abs(x["P_m"]) for x in m]
    assert [x["P_low"] for x in m] == [-0.1 * abs(x["P_m"]) for x in m]
    assert not any("P_s" in x or "soc" in x for x in m) and not plant.stateful


def test_a_discharge_reaching_soc_min_stops_delivering():
    # 1 MWh from 0.5 to soc_min 0.1: 0.4 MWh = 1440 MJ; at 0.5 pu (50 MW) empty after 28.8 s
    sc = Scenario(fault_bus=None, trip=[], tf_s=40.0, storage={"energy_mwh": 1.0, "p_max_mw": 50.0})
    seen = []

    def P(k, p):
        seen.append(p.measure()[0])
        return np.full(p.n_gen, 0.5)
    plant, res = drive(sc, P)
    soc = res.soc[:, 0]
    assert soc.min() == pytest.approx(0.1, abs=1e-15) and soc[-1] == pytest.approx(0.1, abs=1e-15)
    empty = np.argmax(soc <= 0.1 + 1e-15)
    assert res.t[empty] == pytest.approx(28.8, abs=H)
    assert np.all(res.P_out[empty + 1:, 0] == 0.0) and np.all(res.P_out[1:empty, 0] == 0.5)
    after = [m for m in seen if m["t"] > 28.9]
    assert all(m["P_high"] == 0.0 and m["P_low"] == -0.5 and m["P_s"] == 0.0 for m in after)
    assert plant.clipped > 0                                # the plant refused the discharge
    assert res.energy_used_mwh[0] == pytest.approx(0.4, rel=1e-12)


@pytest.mark.parametrize("model", ["classical", "detailed"])
def test_energy_balance_over_a_run(model):
    """The integral of the delivered power equals the change of stored energy with the efficiency."""
    tf = 10.0 if model == "classical" else 1.5
    sc = Scenario(model=model, tf_s=tf, storage={"energy_mwh": 0.2, "efficiency": 0.9, "t_conv_s": 0.05,
                                                  "ramp_mw_per_s": 200.0})
    res = simulate(sc)
    dt = np.diff(res.t)[:, None]
    P = res.P_out[1:] * sc.base_mva                         # MW over each step
    dE = np.where(P > 0, P / 0.9, P * 0.9) * dt / 3600      # MWh drawn from the store
    used = res.energy_used_mwh
    assert np.all(np.abs(dE.sum(axis=0) - used) <= 1e-6 * np.abs(used)), (dE.sum(axis=0), used)
    assert np.all(np.abs(used) > 1e-5)                      # the storage did work
    s = res.summary()
    assert s["storage_energy_used_MWh_per_unit"] == pytest.approx(list(used), rel=1e-12)
    assert s["storage_soc_min_per_unit"] == pytest.approx(list(np.min(res.soc, axis=0)))


def test_trajectories_csv_has_delivered_power_and_soc(tmp_path):
    from dess.studies.trajectories import write_trajectories
    res = simulate(Scenario(tf_s=1.0, storage={"energy_mwh": 5.0}))
    write_trajectories(res, tmp_path)
    head = (tmp_path / "trajectories.csv").read_text().splitlines()[0].split(",")
    assert head[-20:] == [f"P_s_{b}_pu" for b in range(30, 40)] + [f"soc_{b}" for b in range(30, 40)]
    res0 = simulate(Scenario(tf_s=1.0))
    write_trajectories(res0, tmp_path / "ideal")
    assert "soc_30" not in (tmp_path / "ideal" / "trajectories.csv").read_text().splitlines()[0]


BAD = [
    ("[storage]\np_max_mw = -5\n", "p_max_mw must not be negative"),
    ("[storage]\nenergy_mwh = nan\n", "energy_mwh must be positive"),
    ("[storage]\nsoc_min = 1.2\n", "soc_min must be a fraction in [0, 1]"),
    ("[storage]\nsoc_min = 0.8\nsoc_max = 0.3\nsoc0 = 0.5\n", "soc_min 0.8 is above soc_max 0.3"),
    ("[storage]\nsoc0 = 0.05\n", "soc0 0.05 is outside [soc_min, soc_max]"),
    ('[storage.units]\n"12" = { energy_mwh = 20 }\n', "names bus(es) 12 with no generator"),
    ("[storage]\nt_conv_s = 0.001\n", "shorter than the integration step"),
    ("[storage]\np_max_frac = 0.2\n[control]\nlimit_frac = 0.1\n", "not both"),
]


@pytest.mark.parametrize("text,words", BAD)
def test_bad_storage_input_is_one_line_exit_2_nothing_written(tmp_path, text, words):
    (tmp_path / "s.toml").write_text(text)
    r = subprocess.run([sys.executable, "-m", "dess.cli", "simulate", "s.toml", "--tf", "1", "--out", "o"],
                       cwd=tmp_path, env=subprocess_env(), capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and words in lines[0] and "Traceback" not in r.stderr, r.stderr
    assert not (tmp_path / "o").exists()


def test_linear_analysis_includes_the_converter_lag():
    from dess.studies.experiments import eig
    from plant_server.loop import PlantLinear, with_converter
    # one machine-like state dx/dt = -a x + b p, p the lagged setpoint, u = -k x:
    # the characteristic polynomial (s + a)(T s + 1) + k b
    a, b, k, T = 2.0, 3.0, 5.0, 0.1
    pl = with_converter(PlantLinear(np.array([[-a]]), np.array([[b]]), np.array([[1.0], [0], [0]]),
                                    np.zeros((3, 1)), np.array([[1.0]]), np.zeros(1)), [T])
    Acl = pl.A - pl.B @ np.array([[k, 0.0]])
    assert np.allclose(np.sort(np.linalg.eigvals(Acl)), np.sort(np.roots([T, 1 + a * T, a + k * b])))
    assert with_converter(pl, [0.0]) is pl
    # IEEE 39: one state per unit; a lag of 1 ms changes the loop by little, 0.1 s by much (local
    # control: linearly unstable at 0.1 s, measured closed-loop max real part +0.05 1/s)
    r0, r1, r2 = (eig(Scenario(controller="local", storage={"t_conv_s": T} if T else {})) for T in (0, 1e-3, 0.1))
    assert len(r1["closed"]) == len(r0["closed"]) + 10 and len(r1["sampled_eigs"]) == len(r0["sampled_eigs"]) + 10
    assert abs(r1["closed_max_real"] - r0["closed_max_real"]) < 0.01
    assert r0["closed_max_real"] < -0.1 and r2["closed_max_real"] > 0


def test_fig4_has_a_state_of_charge_panel_when_the_energy_is_finite(tmp_path):
    from PIL import Image
    from dess.studies.plots import fig4
    sizes = []
    for st in ({}, {"t_conv_s": 0.05}, {"energy_mwh": 0.1}):
        fig4(simulate(Scenario(tf_s=1.0, storage=st)), tmp_path / "f.png")
        sizes.append(Image.open(tmp_path / "f.png").size[1])
    assert sizes[0] == sizes[1] < sizes[2]                  # a lag alone: no energy, no panel


def test_a_study_axis_over_a_storage_key():
    from dess.config.errors import UsageError
    from dess.studies.study import load_study, parse_study, points
    st = load_study("studies/storage_sizing.toml")
    pts = points(st)
    assert len(pts) == 4 * 5 * 3
    vals, sc = pts[1 * 15 + 2 * 3 + 0]                       # energy 1.0 MWh, lag 0.05 s, PFL
    assert vals == {"storage.energy_mwh": 1.0, "storage.t_conv_s": 0.05, "controller": "pfl"}
    assert sc.storage == {"energy_mwh": 1.0, "t_conv_s": 0.05} and sc.controller == "pfl"
    with pytest.raises(UsageError, match="storage.KEY"):
        parse_study({"axes": {"storage.energy": [1.0]}})
    with pytest.raises(UsageError, match="t_conv_s 0.001 s is shorter"):
        points(parse_study({"axes": {"storage.t_conv_s": [0.001]}}))


def test_device_on_a_timeline_trip_and_set_land_on_their_instants():
    from dess.config.events import entries
    ev = entries([{"kind": "fault", "t_s": 0.5, "bus": 16}, {"kind": "clear", "t_s": 0.6, "bus": 16},
                  {"kind": "open", "t_s": 0.6, "branch": [16, 17]}, {"kind": "gen_trip", "t_s": 1.01, "gen": 4},
                  {"kind": "set", "t_s": 1.51, "field": "limit_frac", "value": 0.05}])
    sc = Scenario(fault_bus=None, trip=[], events=ev, tf_s=2.0,
                  storage={"energy_mwh": 0.2, "t_conv_s": 0.05, "efficiency": 0.9})
    plant = make_plant(sc)
    from dess.studies.simulate import make_agents
    agents = make_agents(sc, n_gen=plant.n_gen)
    seen = {}
    while not plant.done:
        meas = plant.measure()
        seen[plant.k] = meas
        by = {m["i"]: m for m in meas}
        plant.advance([agents[i].step(by[i], {j: by[j] for j in agents[i].neighbours}, plant.k)[0]
                       for i in sorted(agents)])
    res = plant.result()
    assert np.any(np.isclose(res.t, 1.01, atol=1e-12)) and np.any(np.isclose(res.t, 1.51, atol=1e-12))
    after_trip = res.t > 1.01 + 1e-9
    assert np.all(res.P_out[after_trip, 3] == 0.0) and np.any(res.P_out[~after_trip, 3] != 0.0)
    k = 46                                                   # first sample after 1.51 s
    assert seen[k][3]["P_high"] == 0.0 and seen[k][3]["out"]             # no storage at a tripped machine
    on = [m for m in seen[k] if m["i"] != 4]
    new = [m["P_high"] == 0.05 * abs(m["P_m"]) for m in on]
    assert sum(new) >= 5 and all(n or m["P_high"] == 0.0 for n, m in zip(new, on))   # 0: a unit at soc_min
    assert all(m["P_high"] == 0.1 * abs(m["P_m"]) for m in seen[45] if m["i"] != 4)
    dt = np.diff(res.t)[:, None]
    P = res.P_out[1:] * sc.base_mva
    dE = (np.where(P > 0, P / 0.9, P * 0.9) * dt / 3600).sum(axis=0)
    used = res.energy_used_mwh
    assert np.all(np.abs(dE - used) <= 1e-6 * np.abs(used) + 1e-15)


def test_the_clamp_holds_the_integral_against_the_present_limit():
    from agents.controllers import ConsensusPI
    # d_omega < 0 asks for discharge (u > 0) and dz < 0 drives u further up; a unit at soc_min
    # (high = 0) is then saturated outward: its integral holds, where the rating alone (0.5) would not
    a, b = (ConsensusPI(0.1, 3.0, 0.0, 0.0, 1 / 30, "clamp") for _ in range(2))
    a.step(-0.5, [], 0.0, 0.0, 0.5, -0.5, 0.0)
    b.step(-0.5, [], 0.0, 0.0, 0.5)
    assert a.z == 0.0 and b.z == pytest.approx(-0.05)


def test_an_unlimited_key_reads_back_from_the_json_a_run_writes():
    import json
    from dess.config.files import to_json
    sc = Scenario(storage={"energy_mwh": 1.0, "units": {"39": {"energy_mwh": math.inf}}, "t_conv_s": 0.05})
    back = Scenario.from_dict(json.loads(to_json(sc.to_dict())))      # inf is written as null
    assert back == sc and back.storage["units"]["39"]["energy_mwh"] == math.inf
