"""The shipped attack study (studies/attacks.toml, issue 25): event axes (``events.NAME``: whole
event tables, labelled by their name; ``events.NAME.KEY``: one key), every point checked before
work starts, bad axes one line."""
from __future__ import annotations


import pytest

from agents import plugins
from dess.config.errors import UsageError
from dess.studies.study import load_study, parse_study, points

from helpers import REPO


@pytest.fixture(autouse=True)
def plugin_path(monkeypatch):
    monkeypatch.syspath_prepend(str(REPO / "examples" / "controllers"))
    monkeypatch.setattr(plugins, "_CACHE", {})


def test_shipped_attack_study_points():
    st = load_study(REPO / "studies" / "attacks.toml")
    pts = points(st)
    assert len(pts) == 4 * 15
    vals, sc = pts[3]
    assert vals == {"controller": "coop", "events.attack": "link bias 10"}
    att = [e for e in sc.events if e["kind"].endswith("_attack")]
    assert len(att) == 1 and {k: att[0][k] for k in ("name", "t_s", "until_s", "link", "mode", "value")} == {
        "name": "link bias 10", "t_s": 0.5, "until_s": 5.0, "link": "6-4", "mode": "bias", "value": 10.0}
    assert [v["events.attack"] for v, _ in pts[:15]][-3:] == ["agent max", "agent min", "agent negate"]


BASE = {"tf_s": 2.0, "events": [{"kind": "fault", "t_s": 0.5, "bus": 17}, {"kind": "clear", "t_s": 0.6, "bus": 17},
                                {"kind": "link_attack", "name": "a", "t_s": 0.5, "until_s": 1.0, "link": "6-4",
                                 "mode": "bias", "value": 0.0}]}


def test_an_event_key_axis():
    pts = points(parse_study({"base": BASE, "axes": {"events.a.value": [0.1, 0.2]}}, "s"))
    assert [v for v, _ in pts] == [{"events.a.value": 0.1}, {"events.a.value": 0.2}]
    assert pts[1][1].events[2]["value"] == 0.2


@pytest.mark.parametrize("axes,msg", [
    ({"events.b": [{"name": "x", "kind": "link_attack", "t_s": 0.5, "until_s": 1.0, "link": "6-4", "mode": "jam"}]},
     "no event named 'b'"),
    ({"events.a": [{"kind": "link_attack"}]}, "each value is an event table with a name"),
    ({"events.a": [{"name": "x", "kind": "link_attack", "t_s": 0.5, "until_s": 1.0, "link": "6-9", "mode": "jam"}]},
     "link 6-9 is not in the graph"),
    ({"events.a.mode": ["wobble"]}, "unknown mode 'wobble'"),
])
def test_bad_event_axes_are_one_line(axes, msg):
    with pytest.raises(UsageError, match=msg) as e:
        points(parse_study({"base": BASE, "axes": axes}, "s"))
    assert "\n" not in str(e.value)
