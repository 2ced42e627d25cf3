"""The CLI contract of the in-process commands (acceptance checks call exactly these)."""
import json
import subprocess
import sys

import pytest

from dess.cli import main
from dess.config.scenario import Scenario
from dess.studies.experiments import cct


def run_cli(*args):
    """The command as a separate process (the contract acceptance checks use)."""
    p = subprocess.run([sys.executable, "-m", "dess.cli", *args], capture_output=True, text=True, timeout=300)
    return p.returncode, p.stdout, p.stderr


def run_main(capsys, *args):
    """The command in this process: exit code, stdout, stderr (argparse's exit included)."""
    try:
        rc = main(list(args))
    except SystemExit as e:
        rc = e.code
    io = capsys.readouterr()
    return rc, io.out, io.err


def test_simulate_json_contract():
    rc, out, err = run_cli("simulate", "--controller", "coop", "--fault-bus", "17", "--trip", "16-17",
                           "--t-fault", "0.5", "--clear", "0.1", "--tf", "10", "--json")
    assert rc == 0, err
    d = json.loads(out)
    for k in ("stable", "stabilization_time_s", "max_angle_spread_deg", "max_freq_dev_hz"):
        assert k in d
    assert d["stable"] is True and 0 < d["max_angle_spread_deg"] < 180


def test_simulate_out_writes_csv_and_fig4(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["simulate", "--controller", "pfl", "--tf", "3", "--json", "--out", str(out)]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["out"] == str(out)
    head = (out / "trajectories.csv").read_text().splitlines()
    assert head[0].startswith("t_s,delta_30_rad") and len(head) > 300
    assert (out / "setpoints.csv").exists() and (out / "fig4.png").stat().st_size > 10_000
    assert json.loads((out / "summary.json").read_text())["scenario"]["controller"] == "pfl"


def test_cct_eig_kron_json(capsys):
    assert main(["cct", "--controller", "none", "--tol", "0.005", "--json", "--quiet"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert 0.05 < d["cct_s"] < 0.5 and d["horizon_s"] == 10 and "180 deg" in d["criterion"]
    assert main(["eig", "--controller", "coop", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert len(d["open"]) == 20 and len(d["closed"]) == 20 and all(len(e) == 2 for e in d["open"])
    assert max(e[0] for e in d["closed"]) < 0
    assert main(["kron", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["buses"] == list(range(30, 40)) and len(d["abs_B"]) == 10 and len(d["abs_B"][0]) == 10


@pytest.mark.parametrize("args,msg", [
    (["simulate", "--fault-bus", "99"], "unknown bus 99"),
    (["simulate", "--trip", "1-5"], "no line 1-5"),
    (["simulate", "--clear", "-0.05"], "clearing must come after the fault"),
    (["simulate", "--t-fault", "-1"], "must not be negative"),
    (["simulate", "--tf", "-3"], "horizon"),
    (["simulate", "--k-p", "nan"], "finite"),
    (["simulate", "--controller", "magic"], "unknown controller"),
    (["simulate", "--topology", "nope"], "unknown topology"),
    (["simulate", "--scenario", "/nonexistent/x.toml"], "cannot read scenario"),
    (["cct", "--trip", "banana"], "a line is written A-B"),
    (["cct", "--tol", "-1"], "--tol"),
    (["cct", "--t-max", "abc"], "--t-max must be a number"),
    (["paper", "--tol", "x"], "--tol must be a number"),
    (["sweep", "delay", "--jobs", "0"], "--jobs must be 1.."),
    (["sweep", "delay", "--tol", "nan"], "--tol must be > 0"),
])
def test_bad_input_one_line_exit_2_writes_nothing(tmp_path, capsys, args, msg):
    out = tmp_path / "o"
    extra = ["--out", str(out)] if args[0] == "simulate" else []
    rc, stdout, err = run_main(capsys, *args, *extra)
    assert rc == 2
    assert msg in err and err.count("\n") == 1 and "Traceback" not in err
    assert not out.exists()


def test_bad_scenario_file(tmp_path, capsys):
    p = tmp_path / "s.toml"
    p.write_text("controller = \n")
    rc, _, err = run_main(capsys, "simulate", "--scenario", str(p))
    assert rc == 2 and "not valid TOML" in err
    p.write_text("[control]\ncontroller = \"coop\"\nk_p = 0.3\nwibble = 2\n")
    rc, _, err = run_main(capsys, "simulate", "--scenario", str(p))
    assert rc == 2 and "unknown scenario key(s): wibble" in err


def test_scenario_toml_sections(tmp_path, capsys):
    p = tmp_path / "s.toml"
    p.write_text("[event]\nclear_s = 0.05\n[control]\ncontroller = \"local\"\n")
    assert main(["simulate", "--scenario", str(p), "--tf", "2", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["controller"] == "local"


def test_paper_writes_report_and_figures(tmp_path, capsys):
    out = tmp_path / "paper"
    assert main(["paper", "--out", str(out), "--tol", "0.01", "--quiet", "--json", "--no-choices"]) == 0   # choices: test_paper_choices
    d = json.loads(capsys.readouterr().out)
    for f in ("report.md", "results.json", "fig2.png", "fig4.png", "fig5.png", "fig6.png"):
        assert (out / f).stat().st_size > 1000, f
    md = (out / "report.md").read_text()
    assert "swing-equation" in md and "differs" in md
    # our CCTs are what a direct search finds, and the table prints them beside the paper's (Sec. IV)
    for ctrl, label, paper_s in (("coop", "| cooperative (eq. 15) |", "0.270 s"), ("pfl", "| PFL |", "0.260 s")):
        r = cct(Scenario(controller=ctrl), tol=0.01)
        row = next(x for x in d["cct"] if (x["storage_model"], x["controller"], x["topology"], x["integrator"])
                   == ("terminal", ctrl, "paper", "forward"))
        assert r.status == "found" and row["cct_s"] == r.cct_s
        line = next(l for l in md.splitlines() if l.startswith(label))
        assert line.split(" | ")[1:3] == [paper_s, f"{r.cct_s:.3f} s"]
    models = {(r["storage_model"], r["controller"]) for r in d["cct"]}
    assert ("swing", "coop") in models and ("terminal", "pfl") in models
    assert all(r["horizon_s"] == 10 for r in d["cct"])


def test_cct_says_when_the_horizon_is_too_short_to_judge(capsys):
    """--tf 1: the search limit (1 s) is cut to the 0.5 s the horizon leaves after the fault, and
    the CCT found is judged a fraction of a second after its clearing: two warnings, one line each."""
    rc, out, err = run_main(capsys, "cct", "--tf", "1.0", "--tol", "0.01", "--quiet", "--json")
    assert rc == 0
    d = json.loads(out)
    lines = err.strip().splitlines()
    assert len(lines) == 2 and all(l.startswith("dess cct: warning: ") for l in lines)
    assert "the search limit is cut from 1 s to 0.5 s" in lines[0] and d["t_max_s"] == 0.5
    assert d["judged_after_clearing_s"] == pytest.approx(0.5 - d["cct_s"]) and d["judged_after_clearing_s"] < 2
    assert "give --tf of at least 3.5 s" in lines[1] and d["warnings"] == [l[len("dess cct: warning: "):] for l in lines]
    rc, out, err = run_main(capsys, "cct", "--controller", "none", "--tol", "0.01", "--quiet", "--json")
    assert rc == 0 and err == "" and "warnings" not in json.loads(out)


@pytest.mark.parametrize("args,msg", [
    (["cct", "--D", "-1"], "damping D must not be negative, got -1"),
    (["simulate", "--settle-dwell", "-1"], "settle dwell must not be negative"),
    (["cct", "--max-angle-deg", "400"], "max_angle_deg must be in (0, 360]"),
])
def test_refused_scenario_values(capsys, args, msg):
    rc, _, err = run_main(capsys, *args)
    assert rc == 2 and msg in err and err.count("\n") == 1
