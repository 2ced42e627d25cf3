"""A finite storage device in a distributed (lockstep) run (issue 23): bit for bit the in-process
``simulate``, the plant's limits, delivered power and state of charge on every measurement, the
agents saturating to them, replay --verify, report and export of the log."""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from dess.config.scenario import Scenario
from dess.log.reader import decoded, read_log
from dess.studies.simulate import simulate
from helpers import subprocess_env

# small energy (unit 2 reaches soc_min within the run), a converter lag, a ramp and an efficiency
STORAGE = """
[event]
tf_s = 2.0
[storage]
energy_mwh = 0.05
soc0 = 0.2
t_conv_s = 0.05
ramp_mw_per_s = 500.0
efficiency = 0.95
[storage.units]
"39" = { energy_mwh = 2.0, p_max_mw = 60.0 }
"""


def dess(*args, cwd, timeout=120):
    return subprocess.run([sys.executable, "-m", "dess.cli", *map(str, args)], cwd=cwd,
                          env=subprocess_env(), capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    cwd = tmp_path_factory.mktemp("st")
    (cwd / "st.toml").write_text(STORAGE)
    r = dess("run", "st.toml", "--run", "st1", "--json", "--no-fig", "--quiet", cwd=cwd)
    assert r.returncode == 0, r.stderr
    return cwd, json.loads(r.stdout)


def test_finite_storage_lockstep_equals_in_process(run):
    cwd, s = run
    out = cwd / "logs" / "st1"
    assert s["complete"] and s["deadline_misses"] == 0 and s["rejected_messages"] == 0
    sc = Scenario.from_dict(json.loads((out / "scenario.json").read_text()))
    assert sc.storage["units"] == {"39": {"energy_mwh": 2.0, "p_max_mw": 60.0}}
    ref = simulate(sc)
    tr = np.load(out / "trajectory.npz")
    assert np.array_equal(tr["delta"], ref.delta) and np.array_equal(tr["P_s"], ref.P_s)
    assert s["storage_soc_min_per_unit"] == ref.summary()["storage_soc_min_per_unit"]
    assert s["storage_soc_min_per_unit"][1] == pytest.approx(0.1, abs=1e-12)   # unit 2 ran empty


def test_measurements_carry_the_plants_limits_and_the_agents_obey(run):
    cwd, _s = run
    msgs = list(decoded(read_log(cwd / "logs" / "st1" / "run.mcap")))
    meas = {(m["i"], m["k"]): m for _t, kind, m in msgs if kind == "meas"}
    sp = {(m["i"], m["k"]): m for _t, kind, m in msgs if kind == "setpoint"}
    assert all({"P_low", "P_high", "P_s", "soc"} <= set(m) for m in meas.values())
    assert meas[(10, 0)]["P_high"] == 0.6 and meas[(10, 0)]["soc"] == 0.2
    empty = [k for (i, k), m in meas.items() if i == 2 and m["P_high"] == 0.0]
    assert empty                                            # unit 2 at soc_min: no more discharge
    for k in empty:
        assert sp[(2, k)]["P_s"] <= 0.0 and meas[(2, k)]["P_low"] < 0
    assert all(meas[key]["P_low"] <= p["P_s"] <= meas[key]["P_high"] for key, p in sp.items())


def test_finite_storage_replay_verify_report_export(run):
    cwd, s = run
    log = cwd / "logs" / "st1" / "run.mcap"
    v = dess("replay", log, "--verify", "--json", cwd=cwd)
    assert v.returncode == 0 and json.loads(v.stdout)["ok"], v.stdout + v.stderr
    r = dess("report", log, "--json", "--out", cwd / "rep", cwd=cwd)
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout)
    assert rep["storage_soc_min_per_unit"][1] == pytest.approx(0.1, abs=1e-12)
    # the log's last sample is one period before the plant's end: within one period at the largest
    # rating (~100 MW) through the efficiency, 100 MW * 2/60 s / 0.95 < 1e-3 MWh
    assert rep["storage_energy_used_MWh_per_unit"] == pytest.approx(s["storage_energy_used_MWh_per_unit"],
                                                                     abs=1e-3)
    e = dess("export", log, "--out", cwd / "exp", cwd=cwd)
    assert e.returncode == 0, e.stderr
    head = (cwd / "exp" / "run-csv" / "gen_2_meas.csv").read_text().splitlines()[0].split(",")
    assert head[-4:] == ["P_low", "P_high", "P_s", "soc"]
