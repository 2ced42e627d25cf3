"""dess sweep: cells that have no CCT say what the search found instead of posing as a number."""
import json

from dess.cli import main


def test_sweep_cell_stable_to_t_max_is_not_a_number(tmp_path, capsys):
    out = tmp_path / "sw"
    assert main(["sweep", "drop", "--values", "0", "--controllers", "coop", "--fault-r", "1", "--tf", "2",
                 "--out", str(out), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["cct_s"] == {"coop": [None]} and d["status"] == {"coop": ["stable_to_limit"]}
    assert d["t_max_s"] == 1.0
    assert "| 0 | stable to 1 s |" in (out / "sweep_drop.md").read_text()
    assert json.loads((out / "sweep_drop.json").read_text())["status"] == d["status"]


def test_sweep_on_an_islanding_trip(tmp_path, capsys):
    out = tmp_path / "sw"
    assert main(["sweep", "drop", "--values", "0,0.1", "--controllers", "coop", "--fault-bus", "16",
                 "--trip", "16-19", "--tf", "2", "--out", str(out)]) == 0
    io = capsys.readouterr()
    assert [l for l in io.err.splitlines() if "islands" in l] == [
        "dess sweep: the trip of 16-19 islands the network: buses 19 20 33 34 (generators 4, 5) cut off "
        "from the rest (generators 1, 2, 3, 6, 7, 8, 9, 10); no CCT in any cell"]
    md = (out / "sweep_drop.md").read_text()
    assert "| 0 | islanded |" in md and "| 0.1 | islanded |" in md
    d = json.loads((out / "sweep_drop.json").read_text())
    assert d["status"]["coop"] == ["islanded", "islanded"] and d["islands"][1] == [19, 20, 33, 34]


def test_sweep_unwritable_out(capsys):
    assert main(["sweep", "drop", "--values", "0", "--out", "/proc/dess-x"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--out /proc/dess-x" in err


def test_sweep_delay_prints_every_laws_delay_margin(tmp_path, capsys, monkeypatch):
    """Issue 21: each law's linear delay margin, not coop's only, and "beyond the largest delay
    tried" where no delay tried makes the sampled loop grow (a plug-in's included)."""
    from pathlib import Path
    monkeypatch.syspath_prepend(str(Path(__file__).resolve().parents[2] / "examples" / "controllers"))
    out = tmp_path / "sw"
    assert main(["sweep", "delay", "--values", "100", "--controllers", "coop,local,mylaws:FilteredDroop",
                 "--integrator", "backward", "--fault-r", "1", "--tf", "2", "--out", str(out)]) == 0
    lines = [l for l in capsys.readouterr().out.splitlines() if l.startswith("linear delay margin")]
    assert lines[0].startswith("linear delay margin (coop, backward integral): ")
    assert lines[1] == ("linear delay margin (local, backward integral): beyond the largest delay tried "
                        "(3 periods = 100.0 ms) (no neighbour links: delay does not enter)")
    assert lines[2].startswith("linear delay margin (mylaws:FilteredDroop): beyond the largest delay tried")
    d = json.loads((out / "sweep_delay.json").read_text())
    assert set(d["linear_delay_margin"]) == {"coop", "local", "mylaws:FilteredDroop"}
    assert d["linear_delay_margin_periods"] == d["linear_delay_margin"]["coop"]["periods"]
    assert d["controller_plugins"]["mylaws:FilteredDroop"]["beyond_largest_tried"] is True
