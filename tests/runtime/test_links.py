"""Link impairments: seeded, drop 1.0 = local-only, delay shifts neighbour inputs, bad config;
scheduled changes ([[change]], ImpairedBus.schedule) and their validation."""
import os
import tempfile
from dataclasses import replace as _replace

import numpy as np
import pytest

from agents.core import AgentCore
from dess.runtime.links import ALL, PLANT, LinksConfig, LinkSpec, Receiver
from dess.runtime.links_config import (change_from_dict, changes_from_wire, links_for_scenario,
                                       links_from_dict, load_links, parse_link)
from dess.config.errors import UsageError
from dess.config.scenario import Scenario
from dess.studies.simulate import simulate
from topology.graph import load_graph


def test_same_seed_same_run_and_other_seed_differs():
    a = simulate(Scenario(drop=0.3, jitter_ms=20, delay_ms=10, seed=5, tf_s=3))
    b = simulate(Scenario(drop=0.3, jitter_ms=20, delay_ms=10, seed=5, tf_s=3))
    c = simulate(Scenario(drop=0.3, jitter_ms=20, delay_ms=10, seed=6, tf_s=3))
    assert np.array_equal(a.delta, b.delta) and a.link_stats == b.link_stats
    assert not np.array_equal(a.delta, c.delta)


def test_drop_all_neighbour_links_equals_local_only():
    coop = simulate(Scenario(controller="coop", drop=1.0))
    local = simulate(Scenario(controller="local"))
    assert np.array_equal(coop.delta, local.delta)
    assert all(s["dropped"] == s["sent"] for k, s in coop.link_stats.items()
               if k.split("->")[0] != k.split("->")[1] and not k.endswith("->0"))


def test_delay_of_d_periods_shifts_neighbour_inputs_by_d_steps():
    sc = Scenario(delay_ms=3 * 1000 * Scenario().Ts_s)          # exactly 3 periods
    cfg = links_from_dict({"default": {"delay_ms": sc.delay_ms}})
    rx = Receiver(cfg, 1, [1, 8])
    core = AgentCore(1, sc, [8])
    used_hist = []
    for k in range(10):
        t = k * sc.Ts_s
        m = {"k": k, "t": t, "d_omega": 0.01 * k, "P_e": 1.0, "P_m": 1.0}
        rx.offer(1, t, {**m, "i": 1})
        rx.offer(8, t, {**m, "i": 8})
        got = rx.release(t)
        _, _, used = core.step(got[1], {8: got.get(8)}, k)
        used_hist.append(used[8])
    assert used_hist[:3] == [None, None, None]
    assert used_hist[3:] == [k - 3 for k in range(3, 10)]


def test_gilbert_elliott_bursts_and_partition():
    cfg = links_from_dict({"seed": 1, "link": [
        {"from": 8, "to": 1, "ge": {"p": 0.1, "r": 0.2, "loss_bad": 1.0}},
        {"from": 9, "to": 1, "down": [[1.0, 2.0]]}]}, load_graph("paper"))
    rx = Receiver(cfg, 1, [1, 8, 9])
    lost8 = []
    for k in range(300):
        t = k / 30
        for j in (1, 8, 9):
            rx.offer(j, t, {"k": k, "d_omega": 0.0})
        got = rx.release(t)
        lost8.append(8 not in got)
        assert (9 in got) == (not 1.0 <= t < 2.0)
    runs = np.diff(np.flatnonzero(np.diff(np.r_[0, np.array(lost8, int), 0])))
    assert 0.2 < np.mean(lost8) < 0.5 and runs.max() >= 3            # bursts, not independent drops
    st = rx.stats()
    assert st["9->1"]["down"] == 30


@pytest.mark.parametrize("d,msg", [
    ({"default": {"delay_ms": -1}}, "must not be negative"),
    ({"default": {"drop": 1.5}}, r"probability in \[0, 1\]"),
    ({"default": {"jitter_dist": "cauchy"}}, "unknown jitter distribution"),
    ({"link": [{"from": 3, "to": 4, "drop": 0.1}]}, "not in the graph"),
    ({"link": [{"from": 3, "drop": 0.1}]}, "needs from and to"),
    ({"default": {"colour": 1}}, "unknown link setting"),
])
def test_bad_link_config(d, msg):
    with pytest.raises(UsageError, match=msg):
        links_from_dict(d, load_graph("paper"))


def test_links_file_and_setpoint_link(tmp_path):
    p = tmp_path / "l.toml"
    p.write_text('seed = 2\n[default]\ndrop = 0.0\n[[link]]\nfrom = 1\nto = "plant"\ndelay_ms = 100\n')
    cfg = load_links(p, load_graph("paper"))
    assert cfg.spec(1, PLANT).delay_ms == 100 and cfg.spec(2, PLANT) == LinkSpec()
    r = simulate(Scenario(links_file=str(p), tf_s=2))
    assert r.link_stats["1->0"]["delayed"] == r.link_stats["1->0"]["sent"] > 0
    assert isinstance(cfg, LinksConfig)


def test_cli_bad_link_options(capfd):
    from dess.cli import main
    assert main(["simulate", "--drop", "2"]) == 2
    assert main(["simulate", "--delay-ms", "-5"]) == 2
    assert main(["simulate", "--jitter-dist", "cauchy"]) == 2
    err = capfd.readouterr().err
    assert "probability" in err and "negative" in err and "jitter distribution" in err


# ------------------------------------------------------------------ changes while a run goes
def _feed(rx, senders, n=90, Ts=1 / 30):
    out = []
    for k in range(n):
        t = k * Ts
        for j in senders:
            rx.offer(j, t, {"k": k, "d_omega": 0.0})
        out.append(sorted((j, m["k"]) for j, m in rx.release(t).items()))
    return out


def test_change_applies_at_first_step_with_t_ge_at_s_and_rng_continues():
    g = load_graph("paper")
    base = {"seed": 3, "default": {"drop": 0.2, "delay_ms": 10, "jitter_ms": 30}}
    cfg = links_from_dict({**base, "change": [
        {"at_s": 0.99, "link": "8->1", "drop": 0.6, "jitter_dist": "exponential"},
        {"at_s": 2.0, "link": "all", "reset": True, "delay_ms": 40}]}, g)
    rx = Receiver(cfg, 1, [1, 8, 9, 10])
    got = _feed(rx, [1, 8, 9, 10])
    # the same by hand: swap the specs at step 30 (t = 1.0 >= 0.99) and 60 (t = 2.0)
    ref = Receiver(links_from_dict(base, g), 1, [1, 8, 9, 10])
    exp = []
    for k in range(90):
        if k == 30:
            ref.links[8].spec = _replace(ref.links[8].spec, drop=0.6, jitter_dist="exponential")
        if k == 60:
            for j in (8, 9, 10):
                ref.links[j].spec = LinkSpec(delay_ms=40)
        t = k / 30
        for j in (1, 8, 9, 10):
            ref.offer(j, t, {"k": k, "d_omega": 0.0})
        exp.append(sorted((j, m["k"]) for j, m in ref.release(t).items()))
    assert got == exp and rx.stats() == ref.stats()
    assert [a["link"] for a in rx.applied] == ["8->1", "all"]
    assert rx.links[1].spec == LinkSpec()                      # own link: not in "all"
    assert all(rx.links[j].spec == LinkSpec(delay_ms=40) for j in (8, 9, 10))


def test_change_at_zero_equals_static_config_and_in_process_schedule():
    a = simulate(Scenario(drop=0.4, seed=2, tf_s=2))
    with tempfile.NamedTemporaryFile("w", suffix=".toml", delete=False) as f:
        f.write('seed = 2\n[[change]]\nat_s = 0.0\nlink = "all"\ndrop = 0.4\n')
    try:
        b = simulate(Scenario(links_file=f.name, tf_s=2))
    finally:
        os.unlink(f.name)
    assert np.array_equal(a.delta, b.delta) and a.link_stats == b.link_stats
    # ImpairedBus.schedule (run-time changes) = the same [[change]] from the file
    from dess.studies.simulate import ImpairedBus
    g = load_graph("paper")
    ch = change_from_dict({"link": "9<->8", "drop": 1.0, "at_s": 0.5}, g)
    buses = [ImpairedBus(g, g.ids, links_from_dict({"seed": 1, "change": [ch.to_dict()]}, g), 10),
             ImpairedBus(g, g.ids, links_from_dict({"seed": 1}, g), 10)]
    buses[1].schedule([ch])
    outs = [[], []]
    for k in range(40):
        meas = [{"i": i, "k": k, "t": k / 30, "d_omega": 0.0, "P_e": 1, "P_m": 1} for i in g.ids]
        for b, o in zip(buses, outs):
            o.append({i: sorted(j for j, m in nb.items() if m) for i, (_, nb) in
                      b.deliver(meas, k).items()})
    assert outs[0] == outs[1]
    assert 9 in outs[0][14][8] and 9 not in outs[0][15][8] and 8 not in outs[0][20][9]


def test_parse_link_forms():
    g = load_graph("paper")
    assert parse_link("5-4", g) == (((5, 4),), "5->4")
    assert parse_link(" 5 -> 4 ", g) == (((5, 4),), "5->4")
    assert parse_link("5<->4", g) == (((5, 4), (4, 5)), "5<->4")
    assert parse_link("5->plant", g) == (((5, PLANT),), "5->plant")
    assert parse_link("4->4", g) == (((4, 4),), "4->4")
    assert parse_link("all", g) == (None, ALL)
    c = change_from_dict({"link": "all", "drop": 0.5}, g)
    assert c.targets(5, 4) and not c.targets(4, 4) and not c.targets(4, PLANT)
    c = change_from_dict({"from": 5, "to": "plant", "delay_ms": 5, "at_s": 1}, g)
    assert c.link == "5->plant" and c.at_s == 1.0 and c.targets(5, PLANT)
    assert change_from_dict(c.to_dict(), g) == c                 # round trip (wire form)


@pytest.mark.parametrize("d,msg", [
    ({"link": "3->4", "drop": 0.1, "at_s": 1}, "not in the graph"),
    ({"link": "3<->plant", "drop": 0.1, "at_s": 1}, "one way"),
    ({"link": "3=>2", "drop": 0.1, "at_s": 1}, "bad link"),
    ({"link": "5->4", "drop": 0.1}, "needs at_s"),
    ({"link": "5->4", "drop": 0.1, "at_s": -1}, "at_s must be"),
    ({"link": "5->4", "at_s": 1}, "changes nothing"),
    ({"link": "5->4", "drop": -0.1, "at_s": 1}, r"probability in \[0, 1\]"),
    ({"link": "5->4", "delay_ms": -1, "at_s": 1}, "must not be negative"),
    ({"link": "5->4", "jitter_dist": "cauchy", "at_s": 1}, "unknown jitter distribution"),
    ({"link": "5->4", "colour": 1, "at_s": 1}, "unknown link setting"),
    ({"drop": 0.1, "at_s": 1}, "needs link"),
])
def test_bad_scheduled_change(d, msg):
    with pytest.raises(UsageError, match=msg):
        links_from_dict({"change": [d]}, load_graph("paper"))


@pytest.mark.parametrize("ch", [
    None, [], [1], [{"link": 5}], [{"link": "5->4", "down": 5}], [{"link": "5->4", "ge": "x"}],
    [{"link": "5->4", "ge": {"p": "a", "r": 1, "loss_bad": 1}}], [{"link": "5->4", "drop": "x"}],
    [{"link": "5->4", "down": [[1]]}], [{"link": "5->4", "down": [["a", 2]]}],
    [{"link": "5->4", "jitter_dist": [1]}], [{"link": "5->4", "drop": 0.1, "reset": 1}],
    [{"link": "5->4", "drop": 0.1, "at_s": float("nan")}], [{"from": True, "to": 4, "drop": 0}],
])
def test_bad_wire_changes_are_usage_errors(ch):
    """Whatever a links message carries: UsageError (rejected and counted), never a crash."""
    with pytest.raises(UsageError):
        changes_from_wire({"changes": ch}, load_graph("paper"))


def test_shorthands_leave_changes_alone():
    with tempfile.NamedTemporaryFile("w", suffix=".toml", delete=False) as f:
        f.write('[[change]]\nat_s = 1.0\nlink = "5->4"\ndelay_ms = 30\n')
    try:
        cfg = links_for_scenario(Scenario(links_file=f.name, drop=0.2), load_graph("paper"))
    finally:
        os.unlink(f.name)
    assert cfg.default.drop == 0.2 and cfg.changes[0].settings == {"delay_ms": 30.0}
    assert cfg.impaired and cfg.touches(4, [5]) and not cfg.touches(PLANT, [5])
