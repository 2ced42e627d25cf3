"""dess study and dess screen: rows, files, resuming, bad input, and the same rows on a Dask
cluster (a scheduler and two workers started here on loopback) as in local processes."""
import json
import re
import signal
import socket
import subprocess
import sys
import time

import pytest

from dess.cli import main

STUDY = """
[base]
tf_s = 2.0
[axes]
controller = ["pfl", "coop"]
anti_windup = ["none", "clamp"]
[compute]
what = ["cct"]
tol = 0.01
"""


def _study(tmp_path, text=STUDY, name="s"):
    f = tmp_path / f"{name}.toml"
    f.write_text(text)
    return f


def _rows(capsys):
    return json.loads(capsys.readouterr().out)["rows"]


def test_study_rows_files_and_resume(tmp_path, capsys):
    f, out = _study(tmp_path), tmp_path / "o"
    assert main(["study", str(f), "--out", str(out), "--json", "--jobs", "2"]) == 0
    rows = _rows(capsys)
    assert [(r["controller"], r["anti_windup"]) for r in rows] == [
        ("pfl", "none"), ("pfl", "clamp"), ("coop", "none"), ("coop", "clamp")]
    assert all(r["status"] == "found" and 0.1 < r["cct_s"] < 0.4 for r in rows)
    for name in ("study.csv", "study.json", "study.md", "study.png"):
        assert (out / name).stat().st_size > 0
    assert json.loads((out / "study.json").read_text())["rows"] == json.loads(json.dumps(rows))
    csv = (out / "study.csv").read_text()
    assert csv.splitlines()[0] == "controller,anti_windup,cct_s,runs,status,scenario_hash"
    assert len(list((out / "points").glob("*.json"))) == 4
    # in process: the same rows; all cached, nothing computed; the CSV byte for byte (columns included)
    assert main(["study", str(f), "--out", str(out), "--json"]) == 0
    io = capsys.readouterr()
    assert json.loads(io.out)["rows"] == rows and "(0 computed, 4 cached)" in io.err
    assert (out / "study.csv").read_text() == csv
    # one point lost: only that one is computed again, to the same result
    next((out / "points").glob("*.json")).unlink()
    assert main(["study", str(f), "--out", str(out), "--json"]) == 0
    io = capsys.readouterr()
    assert json.loads(io.out)["rows"] == rows and "(1 computed, 3 cached)" in io.err
    assert (out / "study.csv").read_text() == csv


def test_corrupted_cache_points_are_computed_again_with_a_warning(tmp_path, capsys):
    """A cached point that is not UTF-8 JSON, or JSON but not an object, is said and recomputed."""
    f, out = _study(tmp_path, '[base]\ntf_s = 2.0\n[axes]\ncontroller = ["none", "pfl", "local", "coop"]\n'
                              'anti_windup = ["none", "clamp"]\n[compute]\nwhat = ["eig"]\n'), tmp_path / "o"
    assert main(["study", str(f), "--out", str(out), "--json"]) == 0
    rows = _rows(capsys)
    csv = (out / "study.csv").read_text()
    files = sorted((out / "points").glob("*.json"))
    for p, bad in zip(files, (b"\xff\xfe", b"[]", b"null", b'"x"', b'{"cct_s": ')):
        p.write_bytes(bad)
    assert main(["study", str(f), "--out", str(out), "--json"]) == 0
    io = capsys.readouterr()
    assert json.loads(io.out)["rows"] == rows and "(5 computed, 3 cached)" in io.err
    assert re.search(r"cached\) in \d+\.\d s on this process\n", io.err)        # not "on in process"
    assert io.err.count("dess study: warning: cached point") == 5 and "Traceback" not in io.err
    assert "a JSON list, not an object" in io.err and "not JSON (UnicodeDecodeError)" in io.err
    assert (out / "study.csv").read_text() == csv
    assert all(isinstance(json.loads(p.read_text()), dict) for p in files)


def test_study_simulate_and_eig(tmp_path, capsys):
    f = _study(tmp_path, '[base]\ntf_s = 2.0\n[axes]\ncontroller = ["local", "coop"]\n'
                         '[compute]\nwhat = ["simulate", "eig"]\n')
    assert main(["study", str(f), "--out", str(tmp_path / "o"), "--json"]) == 0
    rows = _rows(capsys)
    assert [r["controller"] for r in rows] == ["local", "coop"]
    assert all(isinstance(r["stable"], bool) and "max_angle_spread_deg" in r and "sampled_spectral_radius" in r
               for r in rows)


def test_interrupted_study_keeps_every_finished_point(tmp_path):
    from dess.studies.study import load_study, points, run_points

    class Interrupted:                      # two points finish, then Ctrl-C
        name, workers = "test", 1

        def run(self, fn, jobs):
            for i, job in enumerate(jobs[:2]):
                yield i, fn(job)
            raise KeyboardInterrupt

    study = load_study(_study(tmp_path))
    out = tmp_path / "o"
    seen = []
    with pytest.raises(KeyboardInterrupt):
        run_points(points(study), study.compute, out, Interrupted(), on_row=seen.append)
    assert len(list((out / "points").glob("*.json"))) == 2 and len(seen[-1]) == 2
    assert not list(out.rglob(".*tmp*"))


@pytest.mark.parametrize("text, msg", [
    ("[base]\ntff_s = 2\n", "unknown scenario field 'tff_s' in [base]"),
    ("[axes]\nkp = [1, 2]\n", "unknown scenario field 'kp' in [axes]"),
    ("[axes]\ncontroller = []\n", "axis controller is empty"),
    ("[axes]\ntf_s = ['5']\n", "tf_s must be a number, got '5'"),
    ("[axes]\ngovernor = [1]\n", "governor must be true or false"),
    ("[axes]\nanti_windup = ['none', 'wind']\n", "unknown anti_windup 'wind'"),
    ("[compute]\nwhat = ['cct', 'bode']\n", "what must be cct, simulate or eig"),
    ("[compute]\ntol = 0\n", "tol must be a positive number"),
    ("[extra]\n", "unknown section(s) extra"),
])
def test_study_bad_input(tmp_path, capsys, text, msg):
    out = tmp_path / "o"
    assert main(["study", str(_study(tmp_path, text)), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and msg in err and not out.exists()


def test_unreachable_scheduler(tmp_path, capsys):
    out = tmp_path / "o"
    t0 = time.monotonic()
    assert main(["study", str(_study(tmp_path)), "--out", str(out), "--scheduler", "tcp://127.0.0.1:9"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "cannot reach the Dask scheduler at tcp://127.0.0.1:9" in err
    assert time.monotonic() - t0 < 30 and not (out / "points").exists()


def test_screen_ranked_with_islands(tmp_path, capsys):
    out = tmp_path / "sc"
    assert main(["screen", "--tf", "2", "--tol", "0.01", "--branches", "16-17,2-30", "--controller", "none",
                 "coop", "--out", str(out), "--json", "--jobs", "2"]) == 0
    rows = _rows(capsys)
    assert len(rows) == 8                 # 2 branches x 2 end buses x 2 controllers
    found = [r for r in rows if r["status"] == "found"]
    assert [r["trip"] for r in found] == ["16-17"] * 4
    assert [r["cct_s"] for r in found] == sorted(r["cct_s"] for r in found)       # weakest first
    isl = [r for r in rows if r["status"] == "islanded"]
    assert {r["fault_bus"] for r in isl} == {2, 30} and rows[-4:] == isl
    assert all([30] in r["islands"] for r in isl) and all(r["cct_s"] is None for r in isl)
    for name in ("screen.csv", "screen.json", "screen.md", "screen.png"):
        assert (out / name).stat().st_size > 0


@pytest.mark.parametrize("args, msg", [
    (["--branches", "1-3"], "no line 1-3"),
    (["--branches", "1-x"], "--branches is a comma list of A-B"),
    (["--controller", "nosuch"], "unknown controller 'nosuch'"),
    (["--tf", "abc"], "--tf must be a number"),
    (["--jobs", "0"], "--jobs must be 1.."),
    (["--scheduler", "localhost"], "--scheduler is an address like tcp://HOST:8786"),
    (["--scheduler", "tcp://127.0.0.1:9"], "cannot reach the Dask scheduler at tcp://127.0.0.1:9"),
])
def test_screen_bad_input(tmp_path, capsys, args, msg):
    out = tmp_path / "sc"
    try:
        rc = main(["screen", *args, "--out", str(out)])
    except SystemExit as e:             # argparse's own one-line error
        rc = e.code
    err = capsys.readouterr().err
    assert rc == 2 and msg in err and err.count("\n") == 1 and not out.exists()


# ------------------------------------------------------------------------------ Dask
def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def dask_cluster(dess_env):
    pytest.importorskip("distributed")
    port = _free_port()
    addr = f"tcp://127.0.0.1:{port}"
    py = [sys.executable, "-m"]
    procs = [subprocess.Popen(py + ["distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port", str(port),
                                    "--no-dashboard"], env=dess_env, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)]
    workers = [subprocess.Popen(py + ["distributed.cli.dask_worker", addr, "--nthreads", "1", "--no-dashboard",
                                      "--no-nanny"], env=dess_env, stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL) for _ in range(2)]
    procs += workers
    from distributed import Client
    try:
        with Client(addr, timeout=30) as c:
            c.wait_for_workers(2, timeout=60)
        yield addr, workers
    finally:
        for p in reversed(procs):         # nothing of theirs to keep: no graceful shutdown
            p.kill()
        for p in procs:
            p.wait(10)


def test_dask_rows_identical_to_local(tmp_path, capsys, dask_cluster):
    addr, _ = dask_cluster
    f = _study(tmp_path)
    assert main(["study", str(f), "--out", str(tmp_path / "local"), "--json", "--jobs", "2"]) == 0
    local = _rows(capsys)
    assert main(["study", str(f), "--out", str(tmp_path / "dask"), "--json", "--scheduler", addr]) == 0
    io = capsys.readouterr()
    assert json.loads(io.out)["rows"] == local and "Dask scheduler" in io.err and "(2 workers)" in io.err
    # workers on other code than this process's: refused before any work (os.getpid differs per process)
    import os
    from dess.config.errors import UsageError
    from dess.studies.executors import DaskCluster
    with pytest.raises(UsageError, match="2 of 2 Dask workers run other dess code"):
        DaskCluster(addr).check_code(os.getpid)


def test_plugin_missing_on_a_dask_worker_names_the_worker(tmp_path, capsys, monkeypatch, dask_cluster):
    """The plug-in imports here (examples/controllers on this process's path) but not on the workers."""
    from pathlib import Path
    addr, _ = dask_cluster
    monkeypatch.syspath_prepend(str(Path(__file__).resolve().parents[2] / "examples" / "controllers"))
    f = _study(tmp_path, '[base]\ntf_s = 2.0\ncontroller = "mylaws:PConsensus"\n[axes]\nclear_s = [0.05, 0.1]\n'
                         '[compute]\nwhat = ["simulate"]\n')
    assert main(["study", str(f), "--out", str(tmp_path / "d"), "--scheduler", addr]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith("dess: error: on Dask worker tcp://127.0.0.1:") and "no module named 'mylaws'" in err
    assert "plug-ins must be importable on every worker" in err


def test_scheduler_without_workers(tmp_path, capsys, dess_env):
    pytest.importorskip("distributed")
    port = _free_port()
    sched = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
                              "--port", str(port), "--no-dashboard"], env=dess_env, stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL)
    try:
        from distributed import Client
        Client(f"tcp://127.0.0.1:{port}", timeout=30).close()         # up
        out = tmp_path / "o"
        t0 = time.monotonic()
        assert main(["study", str(_study(tmp_path)), "--out", str(out), "--scheduler",
                     f"tcp://127.0.0.1:{port}"]) == 2
        err = capsys.readouterr().err
        assert time.monotonic() - t0 < 10 and err.count("\n") == 1 and "has no workers" in err
        assert not out.exists()
    finally:
        sched.kill()
        sched.wait(10)


def test_dask_worker_killed_mid_study(tmp_path, capsys, dess_env, dask_cluster):
    addr, workers = dask_cluster
    f = _study(tmp_path, '[base]\ntf_s = 2.0\n[axes]\ncontroller = ["none", "local", "pfl", "coop"]\n'
                         'clear_s = [0.05, 0.1, 0.15, 0.2]\n[compute]\ntol = 0.001\n')
    out = tmp_path / "d"
    p = subprocess.Popen([sys.executable, "-m", "dess.cli", "study", str(f), "--out", str(out), "--json",
                          "--scheduler", addr], env=dess_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True)
    while p.poll() is None and not list((out / "points").glob("*.json")):
        time.sleep(0.05)
    workers[0].send_signal(signal.SIGKILL)            # one worker dies with points in hand
    stdout, stderr = p.communicate(timeout=120)
    assert p.returncode == 0, stderr
    rows = json.loads(stdout)["rows"]
    assert len(rows) == 16 and len(list((out / "points").glob("*.json"))) == 16
    assert main(["study", str(f), "--out", str(tmp_path / "local"), "--json", "--jobs", "2"]) == 0
    assert rows == _rows(capsys)


@pytest.mark.parametrize("name, n", [("paper_choices", 768), ("paper_choices_detailed", 1920),
                                     ("paper_choices_detailed_reduced", 960)])
def test_shipped_paper_choices_studies_load(name, n):
    """Both measure the CCT, the stabilisation time and the spectral radius at every point."""
    from helpers import REPO
    from dess.studies.study import load_study, points
    study = load_study(REPO / "studies" / f"{name}.toml")
    assert len(points(study)) == n and study.compute.what == ("cct", "simulate", "eig")


def test_reduced_detailed_map_is_part_of_the_full_one():
    """Every point of the reduced map (the README's detailed findings) is a point of the full
    map, same cache key: the full map run into the same --out resumes from it."""
    from helpers import REPO
    from dess.studies.study import load_study, point_key, points
    keys = {}
    for name in ("paper_choices_detailed", "paper_choices_detailed_reduced"):
        st = load_study(REPO / "studies" / f"{name}.toml")
        keys[name] = {point_key(sc, st.compute, "v") for _, sc in points(st)}
    assert len(keys["paper_choices_detailed_reduced"]) == 960
    assert keys["paper_choices_detailed_reduced"] <= keys["paper_choices_detailed"]


def test_study_figure_lines_look_different_past_ten(tmp_path):
    """No two of a study figure's first 80 lines share colour, marker and dash (matplotlib's
    colour cycle repeats after ten)."""
    from dess.studies.study_plots import fig_study, line_style
    looks = [tuple(str(v) for v in line_style(n).values()) for n in range(80)]
    assert len(set(looks)) == 80
    rows = [{"a": a, "b": b, "c": c, "cct_s": 0.1 + 0.01 * b + 0.001 * c} for a in range(2) for b in range(4)
            for c in range(4)]
    fig_study(rows, {"a": [0, 1], "b": [0, 1, 2, 3], "c": [0, 1, 2, 3]}, tmp_path / "s.png")
    assert (tmp_path / "s.png").stat().st_size > 1000
