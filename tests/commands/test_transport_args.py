"""Every process command declares its transport options in one place
(dess.runtime.transport.add_zenoh_arguments): the same names, the same checks, the same
one-line messages (exit 2)."""
import pytest
from helpers import cli


@pytest.mark.parametrize("argv", [
    ["links", "set", "2-3", "--drop", "0.1", "--run", "r1", "--insecure"],
    ["plant", "--run", "r1", "--insecure"],
    ["agent", "--id", "1", "--run", "r1", "--insecure"],
    ["router", "--insecure"],
    ["record", "--run", "r1", "--insecure"],
    ["replay", "nothing.mcap", "--insecure"],
])
@pytest.mark.parametrize("bad", ["0", "-1", "nan"])
def test_connect_timeout_is_checked_alike(capsys, argv, bad):
    rc, _out, err = cli(capsys, *argv, "--connect-timeout", bad)
    assert rc == 2 and err.count("\n") == 1 and "--connect-timeout" in err and "be > 0" in err, err


@pytest.mark.parametrize("argv", [
    ["links", "set", "2-3", "--drop", "0.1", "--run", "r1", "--insecure"],
    ["plant", "--run", "r1", "--insecure", "--connect-timeout", "0.2"],
    ["router", "--insecure", "--duration", "0.1"],
])
def test_a_bad_endpoint_is_one_line_everywhere(capsys, argv):
    rc, _out, err = cli(capsys, *argv, "--connect", "tcp/127.0.0.1:1,nonsense")
    assert rc == 2 and err.count("\n") == 1 and "nonsense" in err, err


def test_links_set_takes_no_listen(capsys):
    rc, _out, err = cli(capsys, "links", "set", "2-3", "--run", "r1", "--listen", "tcp/0.0.0.0:1")
    assert rc == 2 and "--listen" in err


def test_access_init_checks_its_endpoints_as_the_processes_do(tmp_path, capsys):
    # the hub's endpoints written into the access files: the same split and check
    rc, _out, err = cli(capsys, "access", "init", "--run", "r1", "--agents", "2", "--topology",
                        "ring", "--out", tmp_path / "a", "--connect", "tcp/127.0.0.1:1,nonsense")
    assert rc == 2 and err.count("\n") == 1 and "nonsense" in err, err
    assert not (tmp_path / "a").exists()
