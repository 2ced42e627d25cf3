"""Bad input found by trying dess as a careless user would (issue 20's spirit): each case is one
line on stderr, exit code 2, no traceback, and nothing written."""
import pytest

from tests.helpers import cli


def _refused(capsys, tmp_path, *argv, says: str):
    """``dess ARGV --out OUT`` (OUT not created): exit 2, one line naming ``says``, OUT absent."""
    out = tmp_path / "out"
    rc, _, err = cli(capsys, *argv, "--out", out)
    assert rc == 2, err
    assert err.count("\n") == 1 and err.startswith("dess: error: ") and says in err, err
    assert not out.exists()
    return err


@pytest.mark.parametrize("how", ["flag", "links file", "attack event"])
def test_a_negative_seed_is_refused_not_a_numpy_traceback(capsys, tmp_path, how):
    """numpy's SeedSequence takes no negative entropy: a seed of -1 was a ValueError traceback
    (exit 1) from the scenario's --seed, a links file's seed and an attack event's seed alike."""
    links = tmp_path / "links.toml"
    links.write_text("seed = -1\n[default]\ndrop = 0.1\n")
    argv = {"flag": ["--drop", "0.1", "--seed", "-1"],
            "links file": ["--links", links],
            "attack event": ["--event", "sensor_attack t_s=0.5 until_s=0.8 agent=1 mode=noise value=0.1 seed=-1"],
            }[how]
    _refused(capsys, tmp_path, "simulate", "--tf", "1", *argv, says="seed")


def test_a_seed_of_zero_still_runs(capsys):
    rc, out, err = cli(capsys, "simulate", "--tf", "0.6", "--t-fault", "0.1", "--drop", "0.1", "--seed", "0")
    assert rc == 0, err


@pytest.mark.parametrize("text,says", [("tf_s = true\n", "tf_s must be a number, got True"),
                                       ("[control]\nk_p = false\n", "k_p must be a number, got False")])
def test_a_bool_is_no_number_in_a_scenario_file(capsys, tmp_path, text, says):
    """float(True) is 1.0: ``tf_s = true`` ran a 1-s horizon and ``k_p = false`` a zero gain."""
    f = tmp_path / "sc.toml"
    f.write_text(text)
    _refused(capsys, tmp_path, "simulate", f, says=says)


@pytest.mark.parametrize("text,says", [
    ("seed = true\n", "seed must be a whole number >= 0, got True"),
    ("[default]\ndrop = true\n", "drop must be a number, got True"),
    ("link = 5\n", "link must be an array of tables ([[link]])"),          # was TypeError: not iterable
    ("link = [5]\n", "[[link]] #1 must be a table"),                       # was TypeError: not iterable
    ("[[link]]\nfrom = true\nto = 2\ndrop = 0.1\n", "from/to are agent ids"),
])
def test_ill_typed_links_files(capsys, tmp_path, text, says):
    f = tmp_path / "links.toml"
    f.write_text(text)
    _refused(capsys, tmp_path, "simulate", "--tf", "1", "--links", f, says=says)
