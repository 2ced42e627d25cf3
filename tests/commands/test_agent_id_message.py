"""``dess agent --id N`` outside the case names the case's agents, not the wire's sanity bound."""
import pytest

from dess.cli import main


@pytest.mark.parametrize("given, msg", [("0", "agent 0 is not in the case: graph 'paper' has agents 1..10"),
                                        ("-3", "agent -3 is not in the case: graph 'paper' has agents 1..10"),
                                        ("x", "unknown agent id 'x': agent ids are whole numbers, 1..N of the case"),
                                        ("\u00b2", "unknown agent id '\u00b2': agent ids are whole numbers")])
def test_agent_id_out_of_the_case(capsys, given, msg):
    assert main(["agent", "--id", given, "--run", "r"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"dess: error: {msg}") and err.count("\n") == 1


@pytest.mark.parametrize("argv, msg", [
    (["agent-check", "--id", "0"], "agent 0 is not in the case: graph 'paper' has agents 1..10"),
    (["run", "--external-agent", "0"], "--external-agent 0: not an agent of the case (agents 1..10)"),
    (["run", "--external-agent", "3,x"], "unknown agent id 'x': agent ids are whole numbers"),
])
def test_agent_check_and_external_agent_name_the_case(tmp_path, monkeypatch, capsys, argv, msg):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"dess: error: {msg}") and err.count("\n") == 1 and "10000" not in err
    assert not (tmp_path / "logs").exists() or not any((tmp_path / "logs").iterdir())
