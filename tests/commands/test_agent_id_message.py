"""``dess agent --id N`` outside the case names the case's agents, not the wire's sanity bound."""
import pytest

from dess.cli import main


@pytest.mark.parametrize("given, msg", [("0", "agent 0 is not in the case: graph 'paper' has agents 1..10"),
                                        ("-3", "agent -3 is not in the case: graph 'paper' has agents 1..10"),
                                        ("x", "unknown agent id 'x': agents are 1..10"),
                                        ("\u00b2", "unknown agent id '\u00b2': agents are 1..10")])
def test_agent_id_out_of_the_case(capsys, given, msg):
    assert main(["agent", "--id", given, "--run", "r"]) == 2
    err = capsys.readouterr().err
    assert err == f"dess: error: {msg}\n"
