"""dess paper's section of the paper's unstated choices: the ordering and its margins from the
study's rows, the section and its figures, the cache (a second run computes nothing)."""
import json

from dess.config.scenario import Scenario
from dess.studies.executors import InProcess
from dess.studies.paper_choices import closest, combinations, markdown, prepare, run_choices, tallies

AXES = {"controller": ["none", "pss", "pfl", "coop"], "anti_windup": ["none", "clamp"], "governor": [False, True]}


def _row(ctrl, aw, gov, ms, status="found"):
    return {"controller": ctrl, "anti_windup": aw, "governor": gov, "status": status,
            "cct_s": ms / 1e3 if status == "found" else None, "t_max_s": 1.0}


def test_ordering_and_margins_from_the_rows():
    cct = {("none", False): (30, 183, 217, 106), ("clamp", False): (30, 183, 230, 236),
           ("none", True): (48, 202, 240, 200), ("clamp", True): (48, 202, 240, 243)}
    rows = [_row(c, aw, gov, v[k]) for (aw, gov), v in cct.items() for k, c in enumerate(AXES["controller"])]
    combos = combinations(rows, AXES)
    by = {(c["values"]["anti_windup"], c["values"]["governor"]): c for c in combos}
    assert [by[k]["holds"] for k in cct] == [False, True, False, True]
    assert by[("clamp", False)]["coop_minus_pfl_ms"] == 6 and by[("clamp", False)]["pfl_minus_pss_ms"] == 47
    assert by[("none", False)]["coop_minus_pfl_ms"] == -111
    t = {(x["axis"], x["value"]): x for x in tallies(combos, AXES)}
    assert (t[("anti_windup", "clamp")]["holds"], t[("anti_windup", "clamp")]["of"]) == (2, 2)
    assert t[("anti_windup", "clamp")]["coop_minus_pfl_ms"] == [3, 6]
    assert t[("anti_windup", "clamp")]["pfl_minus_pss_ms_where_it_holds"] == [38, 47]
    assert t[("anti_windup", "none")]["holds"] == 0
    # the paper's setting has no governors; anti-windup is not stated: both
    assert [c["values"] for c in closest(combos, Scenario())] == [
        {"anti_windup": "none", "governor": False}, {"anti_windup": "clamp", "governor": False}]
    # a search stable to its limit is above every CCT; one without a stable time below all
    rows[3] = _row("coop", "none", False, 0, status="stable_to_limit")
    assert combinations(rows, AXES)[0]["holds"] and combinations(rows, AXES)[0]["coop_minus_pfl_ms"] is None


STUDY = """
[base]
tf_s = 1.5
[axes]
controller = ["pfl", "coop"]
anti_windup = ["none", "clamp"]
[compute]
tol = 0.02
"""


def test_section_figures_and_cache(tmp_path):
    f = tmp_path / "small.toml"
    f.write_text(STUDY)
    base = Scenario(tf_s=1.5)
    out = tmp_path / "p"
    ch = run_choices(base, out, InProcess(), prepare(base, f), quiet=True, clear_step_s=0.04)
    assert ch["points"] == 4 and ch["computed"] == 4 and ch["fig5_runs"] == ch["fig5_computed"] > 0
    for name in ("choices.png", "choices_fig5_anti_windup-none.png", "choices_fig5_anti_windup-clamp.png"):
        assert (out / name).stat().st_size > 1000
    md = "\n".join(markdown(ch))
    holds = sum(c["holds"] for c in ch["combinations"])
    assert f"The paper's ordering coop > PFL holds in {holds} of 2 combinations" in md
    for r in ch["rows"]:                     # every CCT of the study is in the table, in ms
        line = next(l for l in md.splitlines() if l.startswith(f"| {r['anti_windup']} |"))
        assert f"| {r['cct_s'] * 1e3:.0f} |" in line
    assert "At the scenario's clearing time (100 ms)" in md and "anti_windup none" in md
    json.dumps(ch["rows"])                   # results.json takes it
    again = run_choices(base, out, InProcess(), prepare(base, f), quiet=True, clear_step_s=0.04)
    assert (again["computed"], again["fig5_computed"]) == (0, 0) and again["rows"] == ch["rows"]


def test_settles_faster_and_spectral_radius_from_the_rows():
    axes = {"controller": ["pss", "pfl", "coop"], "Ts_s": [2 / 60, 1 / 120]}

    def row(ctrl, ts, st, stable=True, rho=1.0):
        return {"controller": ctrl, "Ts_s": ts, "status": "found", "cct_s": 0.2, "stable": stable,
                "stabilization_time_s": st, "sampled_spectral_radius": rho}
    rows = [row("pss", 2 / 60, 4.9), row("pfl", 2 / 60, 2.6), row("coop", 2 / 60, None, rho=1.0632),
            row("pss", 1 / 120, None, stable=False), row("pfl", 1 / 120, None), row("coop", 1 / 120, 4.1)]
    by = {c["values"]["Ts_s"]: c for c in combinations(rows, axes)}
    assert not by[2 / 60]["settles_faster"] and by[2 / 60]["coop_spectral_radius"] == 1.0632
    assert by[1 / 120]["settles_faster"]           # the rivals did not settle (one lost synchronism)
    assert by[1 / 120]["settle_s"] == {"pss": None, "pfl": None, "coop": 4.1}
    t = {(x["axis"], x["value"]): x for x in tallies(list(by.values()), axes)}
    assert (t[("Ts_s", 1 / 120)]["settles_faster"], t[("Ts_s", 2 / 60)]["coop_settles"]) == (1, 0)
    # choices.png shows the paper's stated sampling period only, one row per other combination
    from dess.studies.paper_choices import figure_slice
    shown, shown_axes, at = figure_slice(list(by.values()), axes, Scenario())
    assert [c["values"] for c in shown] == [{}] and shown_axes == {"controller": axes["controller"]}
    assert at == "Ts_s 1/30 s" and shown[0]["by"]["coop"]["stabilization_time_s"] is None
    # a study without simulate: no such entries
    assert "settles_faster" not in combinations([{k: v for k, v in r.items() if k != "stabilization_time_s"}
                                                 for r in rows], axes)[0]


SETTLE_STUDY = """
[axes]
controller = ["pfl", "coop"]
integrator = ["forward", "backward"]
[compute]
what = ["cct", "simulate", "eig"]
tol = 0.05
t_max = 0.3
"""


def test_section_stabilisation_and_spectral_radius_measured(tmp_path):
    """A tiny study with the measured outputs: coop's forward-Euler integral has ρ = 1.063 and
    does not settle by tf 10; its backward-Euler integral has ρ = 1.000 and settles in about 4.3 s,
    after PFL (about 2.6 s): coop stabilises faster in neither combination."""
    f = tmp_path / "settle.toml"
    f.write_text(SETTLE_STUDY)
    base = Scenario()
    ch = run_choices(base, tmp_path / "p", InProcess(), prepare(base, f), quiet=True, clear_step_s=0.1)
    by = {c["values"]["integrator"]: c for c in ch["combinations"]}
    assert abs(by["forward"]["coop_spectral_radius"] - 1.0632) < 1e-3
    assert abs(by["backward"]["coop_spectral_radius"] - 1.0) < 1e-6
    assert by["forward"]["settle_s"]["coop"] is None and 4.0 < by["backward"]["settle_s"]["coop"] < 4.5
    assert 2.3 < by["forward"]["settle_s"]["pfl"] < 2.9
    assert not by["forward"]["settles_faster"] and not by["backward"]["settles_faster"]
    md = "\n".join(markdown(ch))
    assert "**Coop stabilises faster than PFL in 0 of 2 combinations** (it settles at all in 1)" in md
    assert "| forward | " in md and "| not settled by tf | 1.0632 | no |" in md
    assert "- integrator = backward: faster in 0 of 1; coop settles in 1; ρ from 1.0000 to 1.0000" in md
    assert "not settled by tf = 10 s (±0.05 Hz, 2-s dwell)" in md      # Fig. 5 table, the one wording
