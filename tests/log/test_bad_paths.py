"""Output folders that cannot be written: one line on stderr, exit 2, nothing written."""
from __future__ import annotations

import pytest

from dess.cli import main


@pytest.mark.parametrize("argv", [
    ["schemas", "--out", "/proc/x"],
    ["run", "--tf", "0.7", "--quiet", "--no-fig", "--logs", "/proc/x"],
])
def test_unwritable_output_folder_is_one_line(argv, capsys):
    rc = main(argv)
    out, err = capsys.readouterr()
    assert rc == 2 and out == "", err
    assert err.startswith("dess: error: cannot ") and "/proc/x" in err
    assert err.count("\n") == 1 and "Traceback" not in err


def test_output_folder_that_is_a_file(tmp_path, capsys):
    f = tmp_path / "afile"
    f.write_text("x")
    for argv in (["schemas", "--out", f], ["run", "--tf", "0.7", "--quiet", "--logs", f]):
        rc = main([str(a) for a in argv])
        out, err = capsys.readouterr()
        assert rc == 2 and err.count("\n") == 1 and str(f) in err, err
    assert f.read_text() == "x"
