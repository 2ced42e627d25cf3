"""Attack events (issue 25): each mode's effect on what a receiver delivers, exactly; seeds;
an agent attack on the setpoint; in-process runs; bad input (one line, exit 2, nothing written)."""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from dess.config.errors import UsageError
from dess.config.scenario import Scenario
from dess.runtime.attacks import Attack, from_scenario, setpoint
from dess.runtime.links import LinksConfig, Receiver
from dess.studies.simulate import simulate
from helpers import subprocess_env

TS = 0.1
X = [0.01 * (k + 1) for k in range(12)]          # generator 5's speed at steps 0..11


def delivered(mode, value=0.0, seed=0, t0=0.5, t1=0.9, j=5, i=4):
    """What agent i gets of j's speed at each step 0..11 (None: nothing new) through a
    receiver with one attack on link j -> i (sensor: j == i)."""
    kind = "sensor_attack" if j == i else "link_attack"
    a = Attack(1, kind, j, i, mode, value, t0, t1, seed)
    rx = Receiver(LinksConfig(attacks=[a], Ts=TS), i, sorted({i, j}))
    out = []
    for k, x in enumerate(X):
        for s in rx.links:
            rx.offer(s, k * TS, {"k": k, "t": k * TS, "d_omega": x if s == j else 0.0})
        m = rx.release(k * TS).get(j)
        out.append(None if m is None else (m["k"], m["d_omega"]))
    return out


def test_value_modes_change_the_messages_sent_inside_the_window_only():
    win = range(5, 9)                           # steps sent at t in [0.5, 0.9)
    for mode, v, f in [("bias", 0.05, lambda k, x: x + 0.05),
                       ("scale", -2.0, lambda k, x: -2.0 * x),
                       ("ramp", 0.1, lambda k, x: x + 0.1 * (k * TS - 0.5)),
                       ("freeze", 0.0, lambda k, x: X[4]),                         # the last before
                       ("replay", 0.2, lambda k, x: X[3 + (k - 5) % 2])]:         # steps 3, 4 looped
        got = delivered(mode, v)
        want = [(k, f(k, x) if k in win else x) for k, x in enumerate(X)]
        assert got == want, mode
    # a sensor attack: the same on the own link i -> i
    assert delivered("bias", 0.05, j=4, i=4)[6] == (6, X[6] + 0.05)


def test_noise_is_seeded_gaussian():
    a, b, c = delivered("noise", 0.02, seed=1), delivered("noise", 0.02, seed=1), delivered("noise", 0.02, seed=2)
    assert a == b and a != c
    assert [m for k, m in enumerate(a) if k not in range(5, 9)] == [(k, X[k]) for k in range(12) if k not in range(5, 9)]
    z = np.array([a[k][1] - X[k] for k in range(5, 9)]) / 0.02
    assert np.all(z != 0) and np.all(np.abs(z) < 5)
    # the same step's draw whatever else happened: a function of (seed, event, j, i, step)
    d = np.random.Generator(np.random.PCG64(np.random.SeedSequence([1, 1, 5, 4, 6]))).standard_normal()
    assert a[6][1] == X[6] + 0.02 * float(d)


def test_delay_and_jam_act_on_delivery():
    got = delivered("delay", 0.2)              # sent at 0.5..0.8: arrive 0.2 s later
    assert got[5:9] == [None, None, (5, X[5]), (6, X[6])] and got[9] == (9, X[9])
    assert got[10] == (10, X[10])              # steps 7 and 8 arrive at 0.9 and 1.0, superseded
    jam = delivered("jam")
    assert jam[5:9] == [None] * 4 and jam[4] == (4, X[4]) and jam[9] == (9, X[9])


def test_agent_attack_replaces_the_setpoint_within_the_limit():
    mk = lambda mode, v=0.0: [Attack(1, "agent_attack", 3, 3, mode, v, 1.0, 2.0)]   # noqa: E731
    L = 0.5
    assert setpoint(mk("max"), 0.1, False, L, 1.0) == (L, True)
    assert setpoint(mk("min"), 0.1, False, L, 1.5) == (-L, True)
    assert setpoint(mk("negate"), 0.1, False, L, 1.5) == (-0.1, False)
    assert setpoint(mk("constant", 0.2), 0.1, False, L, 1.5) == (0.2, False)
    assert setpoint(mk("constant", 2.0), 0.1, False, L, 1.5) == (L, True)
    assert setpoint(mk("scale", 3.0), 0.1, False, L, 1.5) == (pytest.approx(0.3), False)
    assert setpoint(mk("max"), 0.1, False, L, 2.0) == (0.1, False)        # the window is [1, 2)


BASE = [{"kind": "fault", "t_s": 0.2, "bus": 16}, {"kind": "clear", "t_s": 0.3, "bus": 16},
        {"kind": "open", "t_s": 0.3, "branch": "16-17"}]


def sc_with(*attacks, **kw):
    return Scenario.from_dict({"tf_s": 1.5, "events": BASE + list(attacks), **kw})


def test_in_process_an_attack_changes_the_run_from_its_window_on_only():
    ref = simulate(sc_with())
    for att in [{"kind": "link_attack", "link": "5-4", "mode": "bias", "value": 0.05},
                {"kind": "sensor_attack", "agent": 4, "mode": "freeze"},
                {"kind": "link_attack", "link": "*-4", "mode": "jam"},
                {"kind": "agent_attack", "agent": 4, "mode": "max"}]:
        r = simulate(sc_with({**att, "t_s": 0.5, "until_s": 1.0}))
        first = int(np.argmax(np.any(r.P_s != ref.P_s, axis=1)))
        assert np.array_equal(r.P_s[:15], ref.P_s[:15]) and first == 15, att   # t = 0.5 s: step 15
        if att["kind"] == "agent_attack":       # the compromised agent sends its limit
            assert np.all(r.P_s[15:30, 3] == r.limit_pu[3]) and r.P_s[30, 3] != r.limit_pu[3]


def test_seeds_reproduce_in_process():
    mk = lambda s: sc_with({"kind": "link_attack", "t_s": 0.5, "until_s": 1.0, "link": "4-5",   # noqa: E731
                            "mode": "noise", "value": 0.05, "seed": s})
    a, b, c = simulate(mk(7)), simulate(mk(7)), simulate(mk(8))
    assert np.array_equal(a.P_s, b.P_s) and not np.array_equal(a.P_s, c.P_s)


def test_attacks_leave_the_grid_state_alone():
    from dess.config.events import attack_spans, states
    from plant_server.case import case_for
    sc = sc_with({"kind": "link_attack", "t_s": 0.5, "until_s": 1.0, "link": "5-4", "mode": "jam"})
    assert [t for t, _ in states(sc, case_for(sc))] == [0.0, 0.2, 0.3]
    assert attack_spans(sc) == [(0.5, 1.0, "link 5->4 attacked (jam) until 1 s")]
    assert [a.kind for a in from_scenario(sc)] == ["link_attack"]


BAD = [
    ("link_attack t_s=0.4 until_s=1 link=5-9 mode=bias value=0.1", "link_attack: link 5-9 is not in the graph"),
    ("link_attack t_s=0.4 until_s=1 link=5-4 mode=wobble", "unknown mode 'wobble'"),
    ("link_attack t_s=0.4 until_s=0.3 link=5-4 mode=bias", "until_s (0.3 s) must be after t_s"),
    ("sensor_attack t_s=0.4 until_s=1 agent=3 mode=noise value=-0.1", "must not be negative"),
    ("link_attack t_s=0.4 until_s=1 link=5-4 mode=replay value=0.5", "no longer than the time before"),
    ("agent_attack t_s=0.4 until_s=1 agent=3 mode=freeze", "unknown mode 'freeze'"),
]


def _argv(cmd, ev):
    return [cmd, "--tf", "1.5", "--event", "fault t_s=0.2 bus=16", "--event", "clear t_s=0.3 bus=16",
            "--event", ev] + {"simulate": ["--out", "o"], "cct": ["--quiet"],
                              "run": ["--run", "bad", "--no-fig"]}[cmd]


@pytest.mark.parametrize("ev,msg", BAD)
def test_bad_attacks_one_line_exit_2_nothing_written(tmp_path, monkeypatch, capsys, ev, msg):
    from dess.cli import main
    monkeypatch.chdir(tmp_path)
    for cmd in ("simulate", "cct", "run"):
        rc = main(_argv(cmd, ev))
        out, err = capsys.readouterr()
        assert rc == 2 and msg in err and err.count("\n") == 1 and "Traceback" not in err, (cmd, err)
        assert not list(tmp_path.iterdir()), (cmd, ev)


def test_a_bad_attack_in_a_child_process_exits_2(tmp_path):
    r = subprocess.run([sys.executable, "-m", "dess.cli", *_argv("run", BAD[0][0])], cwd=tmp_path,
                       env=subprocess_env(), capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and BAD[0][1] in r.stderr and r.stderr.count("\n") == 1
    assert not list(tmp_path.iterdir())


def test_a_bad_attack_is_a_usage_error_in_process():
    with pytest.raises(UsageError, match="unknown mode"):
        simulate(sc_with({"kind": "sensor_attack", "t_s": 0.5, "until_s": 1.0, "agent": 2, "mode": "max"}))


def test_simulate_and_cct_give_the_attack_cost(tmp_path, monkeypatch, capsys):
    """The attacked run against the same run without it: agent 4 held at its limit from the fault
    on costs stability margin (CCT 184 ms against 216 ms at tf 3 s, tol 5 ms, measured)."""
    import json
    from dess.cli import main
    monkeypatch.chdir(tmp_path)
    ev = ["--event", "fault t_s=0.5 bus=17", "--event", "clear t_s=0.6 bus=17", "--event", "open t_s=0.6 branch=16-17",
          "--event", "agent_attack t_s=0.5 until_s=3 agent=4 mode=max"]
    assert main(["simulate", "--tf", "3", *ev, "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    a = s["attack"]
    ref = simulate(Scenario.from_dict({"tf_s": 3.0, "events": [
        {"kind": "fault", "t_s": 0.5, "bus": 17}, {"kind": "clear", "t_s": 0.6, "bus": 17},
        {"kind": "open", "t_s": 0.6, "branch": "16-17"}]})).summary()
    assert a["max_angle_spread_deg_without"] == ref["max_angle_spread_deg"]
    assert a["storage_energy_cost_MJ"] == pytest.approx(s["storage_energy_MJ"] - ref["storage_energy_MJ"])
    assert a["max_angle_spread_deg"] == s["max_angle_spread_deg"] > ref["max_angle_spread_deg"]
    assert a["attacks"] == [{"from_s": 0.5, "until_s": 3.0, "attack": "agent 4 compromised (setpoint max) until 3 s"}]
    assert main(["cct", "--tf", "3", "--tol", "0.005", "--quiet", *ev, "--json"]) == 0
    c = json.loads(capsys.readouterr().out)
    assert c["cct_s"] == pytest.approx(0.184, abs=0.006) and c["cct_without_attacks_s"] == pytest.approx(0.216, abs=0.006)


def test_figures_shade_each_attack_window():
    """Fig. 4 of an attacked run: the fault shaded red, each attack window orange, hatched."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import to_rgba
    from dess.studies.plots import _event_marks
    sc = sc_with({"kind": "link_attack", "t_s": 0.5, "until_s": 1.0, "link": "5-4", "mode": "jam"},
                 {"kind": "agent_attack", "t_s": 0.7, "until_s": 2.5, "agent": 3, "mode": "max"})
    fig, ax = plt.subplots()
    _event_marks(sc, [ax])
    spans = [(p.get_x(), p.get_x() + p.get_width(), p.get_facecolor()[:3], p.get_hatch()) for p in ax.patches]
    plt.close(fig)
    orange = to_rgba("tab:orange")[:3]
    assert [(a, b) for a, b, c, h in spans if c == pytest.approx(orange) and h == "//"] == [(0.5, 1.0), (0.7, 1.5)]
    assert [(a, b) for a, b, c, _h in spans if c == pytest.approx(to_rgba("tab:red")[:3])] == [(0.2, 0.3)]


def test_link_patterns_resolve_on_the_graph():
    """"J-I", "*-I" (every link into I), "J-*" (every link out of J) name links of the graph."""
    from dess.runtime.attacks import check_graph
    from topology.for_case import graph_for
    g = graph_for(Scenario())
    mk = lambda link: from_scenario(sc_with({"kind": "link_attack", "t_s": 0.5, "until_s": 1.0,   # noqa: E731
                                             "link": link, "mode": "jam"}))
    hits = lambda a: sorted((j, i) for i in g.ids for j in g.neighbours(i) if a.targets(j, i))   # noqa: E731
    assert hits(mk("6-4")[0]) == [(6, 4)]
    assert hits(mk("*-4")[0]) == [(5, 4), (6, 4), (7, 4)]
    assert hits(mk("4-*")[0]) == [(4, 5), (4, 6), (4, 7)]
    assert not mk("4-*")[0].targets(4, 0)              # never the setpoint link 4 -> plant
    r = simulate(sc_with({"kind": "link_attack", "t_s": 0.5, "until_s": 1.0, "link": "4-*", "mode": "bias", "value": 1.0}))
    assert not np.array_equal(r.P_s[:, 4], simulate(sc_with()).P_s[:, 4])     # agent 5 hears the lie
    with pytest.raises(UsageError, match="written J-I"):
        mk("4-4")
    with pytest.raises(UsageError, match="not in the graph"):
        check_graph(mk("2-4"), g)
