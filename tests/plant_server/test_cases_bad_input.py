"""Bad case input through the command line: one line on stderr, exit 2, nothing written."""
from pathlib import Path

import pytest

import andes

from helpers import cli

KUNDUR = Path(andes.__file__).parent / "cases" / "kundur"


def _raw(tmp_path, edit=None, name="k.raw"):
    lines = (KUNDUR / "kundur.raw").read_text().splitlines()
    if edit:
        edit(lines)
    p = tmp_path / name
    p.write_text("\n".join(lines) + "\n")
    return p


def _dyr(tmp_path, extra=""):
    p = tmp_path / "k.dyr"
    p.write_text((KUNDUR / "kundur_gencls.dyr").read_text() + extra)
    return p


def _version31(lines):
    lines[0] = lines[0].replace("  32,", "  31,", 1)


def _broken_bus(lines):
    lines[4] = "     2,'2           ',  abc,2,   1,   1,   1,1.00000,  21.6548"


def _heavy_loads(lines):
    for i in (14, 15):                    # the two load records, 30 times their MW and MVAr
        f = lines[i].split(",")
        f[5], f[6] = str(float(f[5]) * 30), str(float(f[6]) * 30)
        lines[i] = ",".join(f)


CASES = {
    "unsupported version": (lambda t: [_raw(t, _version31), _dyr(t)], [],
                            r"k.raw:1: PSS/E raw version 31 is not supported"),
    "broken line": (lambda t: [_raw(t, _broken_bus), _dyr(t)], [],
                    r"k.raw:5: bus field 3 is not a number: 'abc'"),
    "dyr unknown bus": (lambda t: [_raw(t), _dyr(t, "     99 'GENCLS' 1    13.0000  0.000000  /\n")], [],
                        r"k.dyr:6: bus 99 has no generator in the raw case"),
    "dyr unknown machine": (lambda t: [_raw(t), _dyr(t, "      1 'GENCLS' 2    13.0000  0.000000  /\n")], [],
                            r"k.dyr:6: no machine '2' at bus 1 in the raw case \(it has 1\)"),
    "no convergence": (lambda t: [_raw(t, _heavy_loads), _dyr(t)], [],
                       r"power flow of case k did not converge: mismatch [0-9.e+]+ pu after \d+ Newton-Raphson"),
    "unknown fault bus": (lambda t: [_raw(t), _dyr(t)], ["--fault-bus", "99"], r"unknown bus 99 \(case k has 10 buses"),
    "unknown trip bus": (lambda t: [_raw(t), _dyr(t)], ["--trip", "7-99"], r"no line 7-99 in the case k"),
    "ambiguous trip": (lambda t: [_raw(t), _dyr(t)], ["--trip", "7-8"],
                       r"line 7-8 of case k has 3 parallel circuits \(1, 2, 3\): name one as 7-8:CKT"),
}


@pytest.mark.parametrize("what", list(CASES))
def test_bad_case_input_is_one_line_exit_2_nothing_written(tmp_path, what, capsys, monkeypatch):
    make, extra, message = CASES[what]
    raw, dyr = make(tmp_path)
    out = tmp_path / "out"
    args = ["--fault-bus", "7", "--trip", "7-8:1", *extra] if extra and extra[0] == "--trip" else \
        (extra + ["--trip", "7-8:1"] if extra else ["--fault-bus", "7", "--trip", "7-8:1"])
    monkeypatch.chdir(tmp_path)
    rc, stdout, stderr = cli(capsys, "simulate", "--case", raw, "--dyr", dyr, "--controller", "none",
                             "--topology", "none", "--tf", "1", *args, "--out", out)
    err = [ln for ln in stderr.splitlines() if ln.strip()]
    assert rc == 2, stderr
    assert len(err) == 1 and err[0].startswith("dess: error: "), stderr
    import re
    assert re.search(message, err[0]), err[0]
    assert not out.exists()
    assert stdout == ""
