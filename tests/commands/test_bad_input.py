"""Bad input found by trying dess as a careless user would (issue 20's spirit): each case is one
line on stderr, exit code 2, no traceback, and nothing written."""
import pytest

from tests.helpers import cli


def _refused(capsys, tmp_path, *argv, says: str, out: bool = True):
    """``dess ARGV [--out OUT]`` (OUT not created): exit 2, one line naming ``says``, OUT absent."""
    d = tmp_path / "out"
    rc, _, err = cli(capsys, *argv, *(["--out", d] if out else []))
    assert rc == 2, err
    assert err.count("\n") == 1 and err.startswith("dess: error: ") and says in err, err
    assert not d.exists()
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


@pytest.mark.parametrize("cmd", ["simulate", "eig"])
def test_a_sample_period_longer_than_the_horizon_is_refused(capsys, tmp_path, cmd):
    """--tf 1 --Ts 100 ran round(1/100) = 0 control steps: "stable", max |delta f| 0.000 Hz, for a
    fault at 0.5 s it never simulated (t_end_s 0.0)."""
    _refused(capsys, tmp_path, cmd, "--tf", "1", "--Ts", "100", says="longer than the horizon tf = 1 s",
             out=cmd == "simulate")


def test_a_huge_count_in_a_message_is_not_300_digits(capsys, tmp_path):
    f = tmp_path / "dt.toml"
    f.write_text("dt_max_s = 1e-300\n")
    err = _refused(capsys, tmp_path, "simulate", f, says="1e+301 integrator steps is over the limit")
    assert len(err) < 200, err


@pytest.mark.parametrize("values,says", [
    ("0:1e9:1", "gives 1,000,000,001 values, over the limit of 1,000"),   # was 10^9 floats built (32 GB)
    ("0:1e300:1", "gives 1e+300 values"),
    ("", "START:STOP:STEP or a comma list, got ''"),                     # was the default sweep, 39 cells
])
def test_sweep_values_beyond_reason_are_refused_before_any_work(capsys, tmp_path, values, says):
    _refused(capsys, tmp_path, "sweep", "delay", "--tf", "1", "--values", values, says=says)


def test_sweep_the_largest_range_allowed_is_counted_right():
    from dess.commands.sweep import MAX_VALUES, _values
    assert len(_values(f"0:{MAX_VALUES - 1}:1", "delay")) == MAX_VALUES
    assert _values("0:300:25", "delay")[-1] == 300.0


@pytest.mark.parametrize("argv,says", [
    (["--tol", "10"], "--tol 10 s is not below the search limit 1 s"),
    (["--tf", "0.8", "--tol", "0.5"], "--tol 0.5 s is not below the search limit 0.3 s (cut by the horizon tf)"),
])
def test_cct_tolerance_not_below_the_search_limit_is_refused(capsys, tmp_path, argv, says):
    """With --tol 10 the search tried 1 s alone and said "none found (unstable at every clearing
    time tried)" of a fault coop clears in about 0.2 s."""
    _refused(capsys, tmp_path, "cct", "--quiet", *argv, says=says, out=False)


def test_cct_none_found_says_how_far_down_it_looked(capsys):
    rc, out, err = cli(capsys, "cct", "--quiet", "--tf", "1.5", "--tol", "0.4")
    assert rc == 0, err
    assert "none found (unstable at every clearing time tried, down to 0.400 s)" in out, out


def test_study_tolerance_not_below_t_max_is_refused_before_any_point(capsys, tmp_path):
    f = tmp_path / "st.toml"
    f.write_text('[base]\ntf_s = 1.5\n[axes]\ncontroller = ["coop"]\n[compute]\ntol = 2\n')
    _refused(capsys, tmp_path, "study", f, says="tol 2 s is not below the search limit t_max 1 s")


@pytest.mark.parametrize("extra", [[], ["--generators", "--with-fault"]])
def test_screen_tolerance_not_below_t_max_is_refused_before_any_output(capsys, tmp_path, extra):
    _refused(capsys, tmp_path, "screen", "--tol", "2", "--tf", "1.5", *extra,
             *(["--branches", "16-17"] if not extra else []), says="tol 2 s is not below the search limit t_max 1 s")


def test_an_agent_given_an_empty_graph_file_is_told_it_names_no_agent(capsys, tmp_path):
    """It said "agent 1 is not in the case: graph 'empty.toml' has agents 1..0"."""
    g = tmp_path / "empty.toml"
    g.write_text("")
    rc, _, err = cli(capsys, "agent", "--id", "1", "--run", "r1", "--insecure", "--graph", g)
    assert rc == 2 and err.count("\n") == 1, err
    assert "empty.toml: names no agent: give agents = N" in err, err


@pytest.mark.parametrize("host,says", [("192.0.2.1", "192.0.2.1 is not an address of this machine"),
                                       ("nosuchhost.invalid", "unknown host 'nosuchhost.invalid'")])
def test_listening_on_an_address_not_this_machines_says_so(capsys, host, says):
    """Every bind error read "port 17447 already in use" (a TEST-NET address, an unknown name)."""
    rc, _, err = cli(capsys, "router", "--insecure", "--listen", f"tcp/{host}:17447", "--duration", "1")
    assert rc == 2 and err.count("\n") == 1, err
    assert f"cannot listen on tcp/{host}:17447: {says}" in err, err


def test_a_port_taken_is_still_said_to_be_in_use(capsys):
    import socket
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        rc, _, err = cli(capsys, "router", "--insecure", "--listen", f"tcp/127.0.0.1:{port}", "--duration", "1")
    assert rc == 2 and f"port {port} already in use" in err, err


def test_a_link_change_too_late_is_told_the_range(capsys):
    """--at 1e8 was refused as "at_s must be a time >= 0 s" (it is >= 0): the bound is said."""
    rc, _, err = cli(capsys, "links", "set", "--all", "--drop", "0.1", "--at", "1e8", "--run", "r1",
                     "--insecure", "--connect", "tcp/127.0.0.1:1", "--connect-timeout", "1")
    assert rc == 2 and err.count("\n") == 1, err
    assert "at_s must be a simulated time in [0, 1e+07] s, got 100000000.0" in err, err


def test_schemas_check_of_a_folder_that_is_not_there(capsys, tmp_path):
    """It said "differs from the wire module" of each of the 8 files and exited 1."""
    rc, _, err = cli(capsys, "schemas", "--check", "--out", tmp_path / "nope")
    assert rc == 2 and err.count("\n") == 1 and "no such folder" in err, err
    (tmp_path / "f").write_text("")
    rc, _, err = cli(capsys, "schemas", "--check", "--out", tmp_path / "f")
    assert rc == 2 and err.count("\n") == 1 and "not a folder" in err, err


def test_schemas_check_says_missing_apart_from_differs(capsys, tmp_path):
    assert cli(capsys, "schemas", "--out", tmp_path)[0] == 0
    (tmp_path / "meas.schema.json").unlink()
    (tmp_path / "ack.schema.json").write_text("{}")
    rc, _, err = cli(capsys, "schemas", "--check", "--out", tmp_path)
    assert rc == 1, err
    assert f"{tmp_path}/meas.schema.json is missing; it is in the wire module" in err, err
    assert f"{tmp_path}/ack.schema.json differs from the wire module" in err, err
    assert err.count("\n") == 2, err


@pytest.mark.parametrize("cmd", [["run", "--logs"], ["plant", "--run", "p1", "--insecure", "--connect", "tcp/127.0.0.1:1", "--out"]])
def test_speed_without_realtime_is_refused_not_ignored(capsys, tmp_path, cmd):
    """A lockstep run took --speed 2 without a word and ran as fast as ever (as a gain flag the
    law does not take, issue 20)."""
    d = tmp_path / "d"
    rc, _, err = cli(capsys, *cmd, d, "--tf", "0.3", "--t-fault", "0.1", "--speed", "2")
    assert rc == 2 and err.count("\n") == 1, err
    assert "--speed 2 paces a real-time run: give --realtime too" in err, err
    assert not d.exists()


@pytest.mark.parametrize("text", ["", "[axes]\nTs_s = [0.02]\n"])
def test_paper_choices_study_without_a_controller_axis_is_refused_before_any_work(capsys, tmp_path, text):
    """An empty --choices file ran the whole paper (its tables and figures written), then failed
    with a KeyError: 'controller' traceback in the choices section."""
    f = tmp_path / "ch.toml"
    f.write_text(text)
    _refused(capsys, tmp_path, "paper", "--choices", f, says="the study needs a controller axis")


def test_plant_out_that_cannot_be_written_is_refused_before_the_session(capsys, tmp_path):
    """dess plant wrote summary.json into --out only after the whole run; an unwritable --out was
    not looked at before (here the plant waited for its agents and failed on them, exit 1)."""
    f = tmp_path / "file"
    f.write_text("")
    for out, says in (("/proc/x", "cannot write in /proc"), (f, "exists and is not a directory")):
        rc, _, err = cli(capsys, "plant", "--run", "p1", "--insecure", "--listen", "tcp/127.0.0.1:0",
                         "--wait-agents", "1", "--tf", "0.3", "--t-fault", "0.1", "--out", out)
        assert rc == 2 and err.count("\n") == 1 and says in err, err


@pytest.mark.parametrize("order", [["--foxglove", "--format", "csv"], ["--format", "csv", "--foxglove"]])
def test_export_foxglove_and_format_together_are_refused(capsys, tmp_path, order):
    """--foxglove --format csv wrote the CSV files only (the last of the two won), without a word."""
    rc, _, err = cli(capsys, "export", tmp_path / "run.mcap", *order, "--out", tmp_path / "o")
    assert rc == 2 and err.count("\n") == 1 and "not allowed with argument" in err, err
    assert not (tmp_path / "o").exists()


def test_view_of_a_log_at_rate_zero_says_as_fast_as_possible_not_0x(capsys, tmp_path):
    """--rate 0 (as fast as possible) was announced as "serving LOG (run R) at 0x"."""
    from tests.log.test_replay import synth_log
    log = tmp_path / "run.mcap"
    synth_log(log, tf_s=0.6)
    rc, _, err = cli(capsys, "view", log, "--port", "0", "--rate", "0", "--no-linger")
    assert rc == 0, err
    assert "(run syn) as fast as possible (--rate 0)" in err and " at 0x" not in err, err


def test_a_negative_value_with_an_exponent_is_a_value_not_an_option(capsys):
    """argparse took "-1e-3" for an option: "argument --beta: expected one argument"."""
    rc, _, err = cli(capsys, "eig", "--controller", "pfl", "--beta", "-1e-3", "--json")
    assert rc == 0, err
    rc, _, err = cli(capsys, "simulate", "--controller", "pfl", "--beta", "-inf")
    assert rc == 2 and err == "dess: error: --beta must be finite, got '-inf'\n", err


@pytest.mark.parametrize("argv,says", [(["--param", "k_cp=-1"], "k_cp must not be negative, got -1.0"),
                                       (["--controller", "pfl", "--param", "alpha=-1"], "alpha must not be negative"),
                                       (["--param", "anti_windup=bogus"], "unknown anti_windup 'bogus' (none or clamp)")])
def test_a_builtin_param_meets_its_flags_range(capsys, argv, says):
    """--k-cp -1 was refused, --param k_cp=-1 ran (a negative gain): the same field, one check."""
    rc, _, err = cli(capsys, "eig", *argv)
    assert rc == 2 and err.count("\n") == 1 and says in err, err


def test_an_unwritable_ready_file_is_refused_before_the_process_starts(capsys):
    """os.access says yes to root in /proc: the router listened, then failed on the ready file
    (a recorder had its log written by then)."""
    rc, _, err = cli(capsys, "router", "--insecure", "--listen", "tcp/127.0.0.1:0", "--duration", "1",
                     "--ready-file", "/proc/x")
    assert rc == 2 and err.count("\n") == 1 and err.startswith("dess: error: cannot write ready file /proc/x"), err


def test_record_out_that_is_a_folder_is_refused_at_once(capsys, tmp_path):
    """It recorded segments beside the folder and said "could not join the segments into DIR"
    only at the end."""
    rc, _, err = cli(capsys, "record", "--run", "r1", "--insecure", "--connect", "tcp/127.0.0.1:1",
                     "--connect-timeout", "1", "--out", tmp_path)
    assert rc == 2 and err.count("\n") == 1 and f"--out {tmp_path} is a folder" in err, err
    assert list(tmp_path.parent.glob(f"{tmp_path.name}-*.mcap")) == []


@pytest.mark.parametrize("argv,says", [
    (["--branches", ""], "--branches is a comma list of A-B or A-B:CKT"),      # ran all 46 branches
    (["--branches", "16-17", "--rank", "freq"], "--rank goes with --generators"),   # was ignored
    (["--generators", "--branches", ""], "--branches and --reclose are for branches"),
])
def test_screen_options_that_did_nothing_are_refused(capsys, tmp_path, argv, says):
    _refused(capsys, tmp_path, "screen", "--tf", "1.5", *argv, says=says)


@pytest.mark.parametrize("value,says", [("-1", "set of 'k_cp': k_cp must not be negative"),
                                        ("x", "set of 'k_cp': controller 'coop': parameter k_cp must be float")])
def test_a_set_event_takes_a_parameter_as_param_does(capsys, tmp_path, value, says):
    """set field=k_cp value=-1 ran a negative gain from t_s on; --param k_cp=-1 is refused."""
    _refused(capsys, tmp_path, "simulate", "--tf", "1", "--event", f"set field=k_cp value={value} t_s=0.5",
             says=says)


def test_a_set_event_with_a_good_value_still_runs(capsys):
    rc, _, err = cli(capsys, "simulate", "--tf", "0.6", "--event", "set field=k_cp value=0.5 t_s=0.3")
    assert rc == 0, err


@pytest.mark.parametrize("argv", [["run", "--deadline-ms", "1e300"],          # the plant: OverflowError
                                  ["agent", "--id", "1", "--run", "r1", "--insecure", "--connect",
                                   "tcp/127.0.0.1:1", "--connect-timeout", "1e300"],   # Zenoh's Json5Err
                                  ["links", "set", "--all", "--drop", "0.1", "--run", "r1", "--timeout", "1e300"]])
def test_option_values_beyond_any_meaning_are_refused(capsys, argv):
    rc, _, err = cli(capsys, *argv)
    assert rc == 2 and err.count("\n") == 1 and "at most 1e+09, got '1e300'" in err, err


def test_jobs_beyond_the_cores_are_refused(capsys):
    """A fork-based pool starts all its workers at once: --jobs 100000 forked 100,000 interpreters."""
    from dess.config.numbers import max_jobs
    for cmd in (["sweep", "drop"], ["screen"], ["paper"], ["study", "x.toml"]):
        rc, _, err = cli(capsys, *cmd, "--jobs", str(max_jobs() + 1))
        assert rc == 2 and err.count("\n") == 1 and f"--jobs must be 1..{max_jobs()}" in err, (cmd, err)


def test_a_diverged_integration_is_said_not_printed_as_nan(capsys):
    """--D 1e6 (far stiffer than the RK4 step integrates) went to nan: the text said "max angle
    spread nan deg" (or 1e300 deg just before) and --json was a ValueError traceback (NaN is not
    JSON)."""
    import json
    rc, out, err = cli(capsys, "simulate", "--tf", "1", "--D", "1e6", "--json")
    assert rc == 0, err
    s = json.loads(out)
    assert s["stable"] is False and 0.5 < s["diverged_at_s"] < 1.0
    assert s["max_angle_spread_deg"] is None and s["max_freq_dev_hz"] is None
    rc, out, err = cli(capsys, "simulate", "--tf", "1", "--D", "1e6")
    assert rc == 0 and "UNSTABLE: the integration diverged at t = " in out and "nan" not in out, out


def test_a_run_that_does_not_diverge_has_no_diverged_field(capsys):
    import json
    rc, out, err = cli(capsys, "simulate", "--tf", "1", "--D", "1e4", "--json")
    assert rc == 0 and "diverged_at_s" not in json.loads(out), err


@pytest.mark.parametrize("argv,says", [
    (["eig", "--D", "1e150"], "--D must be at most 1e+09 in magnitude"),          # was LinAlgError
    (["eig", "--k-p", "1e300"], "--k-p must be at most 1e+09 in magnitude"),      # a 300-digit radius
    (["simulate", "--tf", "1", "--event", "load bus=17 p_mw=1e300 t_s=0.5"], "p_mw must be at most 1e+09"),
])
def test_a_real_number_beyond_1e9_is_refused(capsys, argv, says):
    rc, _, err = cli(capsys, *argv)
    assert rc == 2 and err.count("\n") == 1 and says in err, err


def test_a_large_seed_is_still_a_seed(capsys):
    """Integers are not bounded by the magnitude limit (SeedSequence takes any whole number >= 0)."""
    rc, _, err = cli(capsys, "simulate", "--tf", "0.6", "--t-fault", "0.1", "--drop", "0.1", "--seed", str(2**40))
    assert rc == 0, err


def test_run_live_on_a_taken_port_is_refused_before_the_run(capsys, tmp_path):
    """The view failed in its child process; with --quiet the run said nothing and exited 0."""
    import socket
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        rc, _, err = cli(capsys, "run", "--tf", "0.3", "--t-fault", "0.1", "--quiet", "--no-fig",
                         "--logs", tmp_path / "logs", "--live", str(port))
    assert rc == 2 and err.count("\n") == 1 and f"port {port} already in use" in err, err
    assert not (tmp_path / "logs").exists()


def test_agent_stats_out_that_cannot_be_written_is_refused_before_the_session(capsys, tmp_path):
    """The agent wrote --stats-out only at exit: an unwritable one was a warning after the whole run."""
    f = tmp_path / "file"
    f.write_text("")
    for out, says in (("/proc/x", "cannot write --stats-out /proc/x"), (tmp_path, "it is a folder"),
                      (f / "s.json", "is a file, not a folder")):
        rc, _, err = cli(capsys, "agent", "--id", "1", "--run", "r1", "--insecure", "--stats-out", out)
        assert rc == 2 and err.count("\n") == 1 and says in err, err


@pytest.mark.parametrize("content,seg,says", [
    (b"notes I keep\n", [], "exists and is not an MCAP log: not overwritten"),
    (b"\x89MCAP0\r\n" + b"\0" * 20, ["--segment-s", "0"], "--segment-s 0 would overwrite it"),
])
def test_record_does_not_overwrite_an_existing_file(capsys, tmp_path, content, seg, says):
    """``dess record --out FILE`` over a file that is not a log (or, writing one file, over any
    file) opened it for writing: lost (noticed by the bad-input hunt)."""
    f = tmp_path / "keep.mcap"
    f.write_bytes(content)
    rc, _, err = cli(capsys, "record", "--run", "r1", "--insecure", "--connect", "tcp/127.0.0.1:1",
                     "--connect-timeout", "1", "--out", f, *seg)
    assert rc == 2 and err.count("\n") == 1 and says in err, err
    assert f.read_bytes() == content and sorted(p.name for p in tmp_path.iterdir()) == ["keep.mcap"]


def test_a_study_too_large_to_finish_is_refused(capsys, tmp_path):
    """A grid of 10^12 points was validated point by point before any work (it never ended)."""
    f = tmp_path / "big.toml"
    vals = ", ".join(str(1.0 + 0.001 * k) for k in range(1000))
    f.write_text(f"[axes]\ntf_s = [{vals}]\nk_cp = [{vals}]\nk_ci = [{vals}]\nk_p = [{vals}]\n")
    rc, _, err = cli(capsys, "study", f, "--out", tmp_path / "o")
    assert rc == 2 and err.count("\n") == 1, err
    assert "1,000,000,000,000 points (tf_s 1000 x k_cp 1000 x k_ci 1000 x k_p 1000); at most 100,000" in err, err
    assert not (tmp_path / "o").exists()
