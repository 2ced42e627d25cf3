"""simulate / cct: islanding trips, run-length limits and --out checks (in process via main)."""
import json

import pytest

from dess.cli import main
from dess.studies.experiments import cct
from dess.config.scenario import Scenario

ISLANDING = ["--fault-bus", "16", "--trip", "16-19"]       # cuts buses 19, 20, 33, 34 (gens 4, 5) off
REST = sorted(set(range(1, 40)) - {19, 20, 33, 34})


def test_cct_on_an_islanding_trip_says_so_without_searching(capsys):
    assert main(["cct", *ISLANDING, "--json"]) == 0
    io = capsys.readouterr()
    d = json.loads(io.out)
    assert d["status"] == "islanded" and d["cct_s"] is None and d["runs"] == 0
    assert d["islands"] == [REST, [19, 20, 33, 34]]
    assert d["island_generators"] == [[1, 2, 3, 6, 7, 8, 9, 10], [4, 5]]
    err = io.err.splitlines()
    assert len(err) == 1 and "islands the network" in err[0] and "buses 19 20 33 34 (generators 4, 5)" in err[0]
    assert main(["cct", *ISLANDING, "--quiet"]) == 0
    io = capsys.readouterr()
    assert "none: the trip islands the network into 2 parts" in io.out and io.err.count("\n") == 1


def test_cct_on_a_connected_trip_still_searches():
    r = cct(Scenario(fault_bus=16, trip=[[16, 17]], tf_s=3.0), tol=0.005)
    assert r.status == "found" and r.islands is None and r.runs > 3 and 0.05 < r.cct_s < 0.5
    # an island of loads only does not split the machines: the search runs
    r = cct(Scenario(fault_bus=12, trip=[[11, 12], [12, 13]], tf_s=2.0, controller="none"), tol=0.01)
    assert r.status != "islanded" and r.runs > 0


def test_simulate_warns_once_on_an_islanding_trip(capsys):
    assert main(["simulate", *ISLANDING, "--tf", "2", "--json"]) == 0
    io = capsys.readouterr()
    assert json.loads(io.out)["islands"] == [REST, [19, 20, 33, 34]]
    err = io.err.splitlines()
    assert len(err) == 1 and err[0].startswith("dess simulate: warning: the trip of 16-19 islands the network")
    assert main(["simulate", "--tf", "1", "--json"]) == 0
    assert capsys.readouterr().err == ""


@pytest.mark.parametrize("args,msg", [
    (["--tf", "1e9"], "30,000,000,000 samples is over the limit of 1,000,000"),
    (["--tf", "1e5"], "3,000,000 samples is over the limit of 1,000,000"),
    (["--Ts", "1e-9"], "10,000,000,000 samples is over the limit"),
])
def test_run_length_over_the_limit_one_line_exit_2_nothing_written(tmp_path, capsys, args, msg):
    out = tmp_path / "o"
    assert main(["simulate", *args, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert msg in err and err.count("\n") == 1 and "--tf" in err
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_integrator_steps_over_the_limit(tmp_path, capsys):
    p = tmp_path / "s.toml"
    p.write_text("dt_max_s = 1e-6\n")
    assert main(["simulate", "--scenario", str(p)]) == 2
    err = capsys.readouterr().err
    assert "10,000,200 integrator steps is over the limit of 4,000,000" in err and err.count("\n") == 1


@pytest.mark.parametrize("where", ["proc", "file", "under_file"])
def test_simulate_out_unwritable_one_line_exit_2_before_running(tmp_path, capsys, monkeypatch, where):
    import dess.studies.simulate
    monkeypatch.setattr(dess.studies.simulate, "simulate", lambda *a, **k: pytest.fail("simulated before checking --out"))
    f = tmp_path / "afile"
    f.write_text("x")
    out = {"proc": "/proc/dess-x", "file": str(f), "under_file": str(f / "sub")}[where]
    assert main(["simulate", "--tf", "1", "--out", out]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"dess: error: --out {out}") and err.count("\n") == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"] and f.read_text() == "x"


@pytest.mark.parametrize("cmd", ["paper", "eig", "kron"])
def test_other_commands_out_unwritable_one_line_exit_2(tmp_path, capsys, cmd):
    f = tmp_path / "afile"
    f.write_text("x")
    assert main([cmd, "--out", str(f / "sub")]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"dess: error: --out {f / 'sub'}") and err.count("\n") == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"]


def test_out_check_leaves_no_probe_and_accepts_new_nested_dir(tmp_path, capsys):
    out = tmp_path / "a" / "b"
    assert main(["simulate", "--tf", "0.5", "--fault-bus", "none", "--out", str(out), "--json"]) == 0
    assert (out / "summary.json").exists()
    assert [p.name for p in tmp_path.iterdir()] == ["a"]


@pytest.mark.parametrize("argv", [["simulate", "--tf", "0.1"], ["cct", "--D", "-1"],
                                  ["eig", "--D", "-1"]])
def test_bad_input_is_refused_before_the_studies_load(argv):
    """A bad scenario is refused (one line, exit 2) before the study, its plots (matplotlib)
    and the integrator are imported: a fresh process, so nothing is loaded yet (before: the
    refusal came after about 2 s of imports)."""
    import subprocess
    import sys
    from helpers import REPO, subprocess_env
    code = ("import sys\nfrom dess.cli import main\nrc = main(sys.argv[1:])\n"
            "print(rc, 'matplotlib.pyplot' in sys.modules, 'dess.studies.simulate' in sys.modules)")
    r = subprocess.run([sys.executable, "-c", code, *argv], cwd=REPO, env=subprocess_env(),
                       capture_output=True, text=True, timeout=120)
    assert r.stdout.split() == ["2", "False", "False"], r.stdout + r.stderr
    assert r.stderr.count("\n") == 1 and r.stderr.startswith("dess: error:"), r.stderr
