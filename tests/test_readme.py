"""Every ``dess`` command line in the README's code blocks either runs here as written (those that
finish in seconds) or is named below with the reason it does not; a new README line must be added
to one of the two, so the README stays true."""
from __future__ import annotations

import json
import re
import shlex
import subprocess
import sys
from pathlib import Path
from helpers import subprocess_env

ROOT = Path(__file__).resolve().parents[1]

# README lines not run here (a prefix of the line), with the reason
NOT_RUN = {
    "dess paper": "minutes of CCT searches; tests/commands/test_cli_physics.py runs it on a short horizon",
    "dess sweep": "tens of CCT searches; tests/commands/test_cli_physics.py runs a small sweep",
    "dess run [scenario.toml]": "a usage pattern, not a command line",
    "dess study": "64 CCT searches and more; tests/studies/test_study.py runs small studies, local and on Dask",
    "dess screen": "about 90 contingencies per controller; tests/studies/test_study.py screens a few branches",
    "dess run --links links.toml": "the README gives no links.toml; tests/studies/test_run_links.py runs one",
    "dess router": "runs until stopped (a hub for several machines); tests/studies/test_run.py",
    "dess plant --run R --access": "hand launch on several machines; tests/log/test_record.py",
    "dess agent --id 3 --run R --access": "hand launch; tests/log/test_record.py",
    "dess record --run R --access": "hand launch; tests/log/test_record.py",
    "dess replay logs/R/run.mcap --rate": "re-publishes for the run's own duration",
    "dess run --external-agent": "waits for an agent you start; tests/studies/test_external_agent.py",
    "dess agent-check": "needs your agent; tests/studies/test_external_agent.py runs it on examples/agents",
    "dess run --live": "serves until the run ends, for a viewer; tests/log/test_live.py runs it with viewers",
    "dess view --run R": "joins a run you start by hand; tests/log/test_live.py",
    "dess view logs/R/run.mcap": "serves until Ctrl-C; tests/log/test_live.py serves a log to a viewer",
}


def readme_commands() -> list[str]:
    """The ``dess ...`` lines of the README's indented code blocks, without trailing comments."""
    out = []
    for line in (ROOT / "README.md").read_text().splitlines():
        if line.startswith("    dess "):
            out.append(re.sub(r"\s+#.*$", "", line.strip()))
    return out


def _is_not_run(cmd: str) -> bool:
    return any(cmd.startswith(p) for p in NOT_RUN)


def _andes_cases() -> str:
    """The README's ``$A``: the case folder of the installed ANDES (a test dependency)."""
    import andes
    return str(Path(andes.__file__).parent / "cases")


def _argv(cmd: str, **subst) -> list[str]:
    words = shlex.split(cmd.replace("$A/", _andes_cases() + "/"))
    assert words[0] == "dess"
    out = []
    for w in words[1:]:
        for k, v in subst.items():
            w = re.sub(rf"\b{k}\b", str(v), w)
        out.append(w)
    return out


def _dess(argv, cwd, timeout=120):
    return subprocess.run([sys.executable, "-m", "dess.cli", *argv], cwd=cwd, env=subprocess_env(),
                          capture_output=True, text=True, timeout=timeout)


def test_readme_has_commands_and_every_not_run_entry_is_used():
    cmds = readme_commands()
    assert len(cmds) >= 15
    unused = [p for p in NOT_RUN if not any(c.startswith(p) for c in cmds)]
    assert not unused, f"NOT_RUN entries no README line uses: {unused}"


def test_every_fast_readme_command_runs_as_written(tmp_path, monkeypatch, capsys):
    cmds = [c for c in readme_commands() if not _is_not_run(c)]
    # the main job first (the set-up line's `dess run`, with --json to learn the run id): the log
    # commands below read the log it writes (logs/R/run.mcap)
    assert "python3 -m pip install -e . && dess run\n" in (ROOT / "README.md").read_text()
    assert not [c for c in cmds if c.startswith("dess run")]
    r = _dess(["run", "--json"], tmp_path)
    assert r.returncode == 0, r.stderr
    run_id = json.loads(r.stdout)["run"]
    from dess.log.writer import segment_files          # logs/R/run.mcap: its segment files
    assert segment_files(tmp_path / "logs" / run_id / "run.mcap")

    live = [c for c in cmds if c.startswith("dess links set")]
    done = set(live)
    for cmd in cmds:
        if cmd in done:
            continue
        if "{" in cmd:          # a choice list: run each choice
            head, choices, tail = re.match(r"(.*)\{([^}]*)\}(.*)", cmd).groups()
            variants = [head + c + tail for c in choices.split(",")]
        else:
            variants = [cmd]
        for v in variants:      # in this process (the same `main` the console script calls)
            monkeypatch.chdir(tmp_path)
            from dess.cli import main
            rc = main(_argv(v, R=run_id, DIR="export"))
            assert rc == 0, f"{v}: {capsys.readouterr().err}"
        done.add(cmd)

    # `dess links set` while a run goes: the README's line against a live lockstep run
    from dess.runtime.transport import free_port
    for cmd in live:
        port = free_port()
        run = "readme-links"
        # the README's line first, waiting for the hub (a lockstep run of 4 s is over in well
        # under a second: a client that starts after it would find no plant)
        client = subprocess.Popen([sys.executable, "-m", "dess.cli",
                                   *_argv(cmd, R=run, PORT=port), "--timeout", "60",
                                   "--connect-timeout", "60"],
                                  cwd=tmp_path, env=subprocess_env(), stdout=subprocess.PIPE,
                                  stderr=subprocess.PIPE, text=True)
        r = _dess(["run", "--tf", "4", "--run", run, "--port", str(port), "--no-fig", "--quiet",
                   "--json"], tmp_path)
        assert r.returncode == 0, r.stderr
        out, err = client.communicate(timeout=90)
        assert client.returncode == 0, f"{cmd}: {err}"
        assert "dess links: run readme-links" in out
    missing = [c for c in cmds if c not in done and not c.startswith("dess links set")]
    assert not missing, missing
