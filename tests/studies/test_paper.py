"""dess paper: scenario options honoured (the featured run), the paper's numbers only beside the
paper's scenario, every fault sentence from the scenario, CCTs printed by their status."""
import json

import pytest

import dess.studies.paper as paper
from dess.cli import main
from dess.studies.paper import CONFIGS, PAPER_CCT_S, _markdown, cct_cell, paper_scenario_differences
from dess.config.scenario import Scenario


def test_paper_scenario_is_the_defaults():
    assert paper_scenario_differences(Scenario()) == []
    # per-row and featured settings do not make it another scenario
    assert paper_scenario_differences(Scenario(controller="pfl", topology="ring", integrator="backward",
                                               storage_model="swing", clear_s=0.2)) == []
    # nor do the choices the paper does not state (the paper-choices study runs them all)
    assert paper_scenario_differences(Scenario(anti_windup="none")) == []
    d = paper_scenario_differences(Scenario(fault_bus=4, trip=[[4, 5]]))
    assert d == ["fault_bus = 4", "trip = 4-5"]
    assert paper_scenario_differences(Scenario(tf_s=5.0)) == ["tf_s = 5.0"]


def test_cct_cell_never_prints_a_limit_as_cct():
    assert cct_cell({"status": "found", "cct_s": 0.213}) == "0.213 s"
    s = cct_cell({"status": "stable_to_limit", "cct_s": None, "t_max_s": 0.5, "stable_up_to_s": 0.5})
    assert s.startswith("stable up to 0.500 s") and "no CCT" in s
    assert "islands" in cct_cell({"status": "islanded", "cct_s": None})
    assert "unstable at every" in cct_cell({"status": "unstable_everywhere", "cct_s": None})


def _rows(statuses=None):
    statuses = statuses or {}
    rows = []
    for model in ("terminal", "swing"):
        for k, (ctrl, topo, integ) in enumerate(CONFIGS):
            st = statuses.get((model, ctrl, topo, integ), "found")
            r = {"storage_model": model, "controller": ctrl, "topology": topo, "integrator": integ,
                 "status": st, "cct_s": 0.111 + 0.01 * k if st == "found" else None, "tol_s": 0.001,
                 "t_max_s": 0.9, "sampled_spectral_radius": 1.0632 if ctrl == "coop" else 1.0,
                 "continuous_max_real": -0.2, "stable_at_clear": True, "stabilization_time_s": None,
                 "max_freq_dev_hz": 0.4, "final_freq_dev_hz": 0.1, "saturated_time_s": 3.0}
            if st == "stable_to_limit":
                r["stable_up_to_s"] = 0.9
            if model == "terminal":
                r["cct_short_horizon"] = {"status": "found", "cct_s": 0.3}
            rows.append(r)
    return rows


def _report(sc):
    diffs = paper_scenario_differences(sc)
    return {"eig": {"open_max_real": 0.0, "closed_max_real": -0.2, "closed_asymptotically_stable": True,
                    "sampled_spectral_radius": 1.0632},
            "short_horizon_s": 5.0, "paper_scenario": not diffs, "differs_from_paper": diffs, "wall_time_s": 1.0}


def test_markdown_paper_numbers_only_for_the_papers_scenario():
    sc = Scenario()
    md = _markdown(_rows(), _report(sc), sc)
    # the paper's figures (Sec. IV), written here, not read from the module that prints them
    assert "paper (Simulink" in md and "0.270 s" in md and "0.260 s" in md and "0.235 s" in md
    assert PAPER_CCT_S == {"pss": 0.235, "pfl": 0.26, "coop": 0.27}
    assert "line 16-17" in md and "bus 17" in md
    other = Scenario(fault_bus=4, trip=[[4, 5]])
    md = _markdown(_rows(), _report(other), other)
    assert "paper (Simulink" not in md and "0.270" not in md and "0.235" not in md
    assert "Not the paper's scenario (fault_bus = 4; trip = 4-5)" in md
    assert "fault at bus 4 at 0.5 s" in md and "line 4-5" in md
    # 16-17 appears only in the sentence that says what the paper's scenario is
    assert [l for l in md.splitlines() if "16-17" in l] == [l for l in md.splitlines() if "Not the paper's" in l]
    assert "bus 17" not in md.replace("fault at bus 17 at 0.5 s cleared by opening line 16-17", "")


def test_markdown_stable_to_limit_is_not_a_cct():
    sc = Scenario()
    rows = _rows({("terminal", "coop", "paper", "forward"): "stable_to_limit"})
    md = _markdown(rows, _report(sc), sc)
    coop = next(l for l in md.splitlines() if l.startswith("| cooperative (eq. 15)"))
    assert "stable up to 0.900 s (no CCT)" in coop and "0.900 s |" not in coop.replace("(no CCT)", "")


@pytest.fixture
def drawn(monkeypatch):
    """The scenarios dess paper draws Fig. 4, 5 and 6 from."""
    got = {}
    from dess.studies import plots
    real4, real5 = paper.fig4, plots.fig5

    def fig4(res, path, **kw):
        got["fig4"] = res.scenario
        return real4(res, path, **kw)

    def fig5(sweeps, path, sc=None, **kw):
        got["fig5"] = sc
        got["fig5_controllers"] = list(sweeps)
        return real5(sweeps, path, sc=sc, **kw)
    monkeypatch.setattr(paper, "fig4", fig4)
    monkeypatch.setattr(plots, "fig5", fig5)          # drawn by paper_common.fig5_sweeps
    return got


SMALL = ["--tf", "1.5", "--tol", "0.05", "--quiet", "--json", "--no-choices"]   # the choices: test_paper_choices


@pytest.mark.parametrize("opt,value,field", [("--controller", "pfl", "controller"), ("--topology", "ring", "topology"),
                                             ("--storage-model", "swing", "storage_model"),
                                             ("--integrator", "backward", "integrator")])
def test_paper_honours_each_scenario_option(tmp_path, capsys, drawn, opt, value, field):
    out = tmp_path / "p"
    assert main(["paper", "--out", str(out), opt, value, *SMALL]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["featured"][field] == value
    assert getattr(drawn["fig4"], field) == value            # Fig. 4 is the featured run
    if field != "controller":                                # Fig. 5 sweeps every controller on its settings
        assert getattr(drawn["fig5"], field) == value
    assert drawn["fig5_controllers"] == ["none", "local", "pfl", "coop"]
    md = (out / "report.md").read_text()
    assert f"{field.replace('_', ' ')} {value}" in md
    if field == "topology":                                 # not among CONFIGS: added to the tables
        assert any(r["topology"] == "ring" and r["controller"] == "coop" for r in d["cct"])
        assert "featured: coop, ring graph" in md
    for f in ("fig2.png", "fig4.png", "fig5.png", "fig6.png", "results.json"):
        assert (out / f).stat().st_size > 1000


def test_paper_other_fault_says_so(tmp_path, capsys, drawn):
    out = tmp_path / "p"
    assert main(["paper", "--out", str(out), "--fault-bus", "4", "--trip", "4-5", *SMALL]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["paper_scenario"] is False and "paper_cct_s" not in d
    assert drawn["fig4"].fault_bus == 4 and drawn["fig5"].trip == [[4, 5]]
    md = (out / "report.md").read_text()
    assert "fault at bus 4" in md and "0.270" not in md and "paper (Simulink" not in md
    assert all("Not the paper's" in l for l in md.splitlines() if "16-17" in l)
    for r in d["cct"]:                                       # a number only where the search found one
        assert (r["cct_s"] is not None) == (r["status"] == "found")


@pytest.mark.parametrize("args,msg", [(["--tol", "x"], "--tol must be a number"),
                                      (["--tol", "-1"], "--tol must be > 0"),
                                      (["--fault-bus", "none"], "needs a fault"),
                                      (["--choices", "no-such.toml"], "cannot read study file no-such.toml"),
                                      (["--scheduler", "tcp://127.0.0.1:9"], "cannot reach the Dask scheduler")])
def test_paper_bad_input(tmp_path, capsys, args, msg):
    out = tmp_path / "p"
    try:
        rc = main(["paper", "--out", str(out), *args, "--quiet"])
    except SystemExit as e:         # argparse's own one-line error
        rc = e.code
    assert rc == 2
    err = capsys.readouterr().err
    assert msg in err and err.count("\n") == 1
    assert not out.exists()
