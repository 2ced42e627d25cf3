"""Studies and screening with a timeline: a study axis naming an event's field, dess screen's
reclosing option and its N-1 of generators (issue 22)."""
from __future__ import annotations

import json

import pytest

from dess.cli import main
from dess.config.errors import UsageError
from dess.config.events import parse_flag
from dess.config.scenario import Scenario
from dess.studies.experiments import cct
from dess.studies.study import parse_study, points

RECLOSE = ["fault t_s=0.5 bus=17", "clear t_s=0.6 bus=17", "open t_s=0.6 branch=16-17",
           "close after_clear_s=0.5 branch=16-17"]


def _base(**kw):
    d = {"tf_s": 3.0, "controller": "none", "events": [parse_flag(f) for f in RECLOSE], **kw}
    d["events"][3]["name"] = "reclose"
    return d


def test_a_study_axis_names_an_event_field_by_number_or_name():
    st = parse_study({"base": _base(), "axes": {"events.reclose.after_clear_s": [0.3, 0.8],
                                                "events.1.bus": [17]}})
    pts = points(st)
    assert [p[0]["events.reclose.after_clear_s"] for p in pts] == [0.3, 0.8]
    assert [p[1].events[3]["after_clear_s"] for p in pts] == [0.3, 0.8]
    with pytest.raises(UsageError, match="no event 9"):
        parse_study({"base": _base(), "axes": {"events.9.t_s": [1.0]}})


def test_screen_reclose_is_the_timeline_of_each_contingency(tmp_path, capsys):
    assert main(["screen", "--branches", "16-17", "--reclose", "0.5", "--tf", "3", "--controller", "none",
                 "--out", str(tmp_path / "s"), "--json"]) == 0
    rows = {r["fault_bus"]: r for r in json.loads(capsys.readouterr().out)["rows"]}
    # the same as dess cct of the timeline written out by hand
    sc = Scenario(fault_bus=None, trip=[], controller="none", tf_s=3.0,
                  events=[parse_flag(f) for f in RECLOSE]).validate()
    assert rows[17]["cct_s"] == cct(sc).cct_s and rows[17]["status"] == "found"
    assert rows[17]["cct_s"] != cct(Scenario(controller="none", tf_s=3.0)).cct_s   # the reclose matters


def test_screen_generators_trips_each_and_ranks(tmp_path, capsys):
    assert main(["screen", "--generators", "--tf", "2", "--controller", "none", "--out", str(tmp_path / "g"),
                 "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)["rows"]
    assert sorted(r["gen"] for r in rows) == list(range(1, 11))
    spread = [r["max_angle_spread_deg"] for r in rows]
    assert spread == sorted(spread, reverse=True) and all(r["stable"] for r in rows)
    png = tmp_path / "g" / "screen.png"                 # the figure beside the table
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    assert main(["screen", "--generators", "--reclose", "0.5", "--out", str(tmp_path / "x")]) == 2
