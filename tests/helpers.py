"""What several test modules share (importable as ``helpers``: tests/conftest.py puts this folder
on sys.path)."""
from __future__ import annotations

import os
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def subprocess_env(**extra: str) -> dict[str, str]:
    """The environment of a child ``python -m dess.cli ...``: this checkout first on PYTHONPATH
    (it shadows an installed copy), unbuffered output (a test reads the child's lines as they come),
    plus ``extra``. MPLBACKEND=Agg comes from conftest's os.environ."""
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    env["PYTHONUNBUFFERED"] = "1"
    env.update(extra)
    return env


class DessProcess:
    """``python -m dess.cli ARGS`` in the background: stderr collected line by line (a thread),
    ``wait_for`` a line, ``finish`` with the return code and all of stdout."""

    def __init__(self, cwd, *args):
        import subprocess
        import sys
        import threading
        self.proc = subprocess.Popen([sys.executable, "-m", "dess.cli", *map(str, args)], cwd=cwd,
                                     env=subprocess_env(), stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True)
        self.lines: list[str] = []
        self._t = threading.Thread(target=self._read, daemon=True)
        self._t.start()
        self.stdout = ""

    def _read(self):
        for line in self.proc.stderr:
            self.lines.append(line.rstrip("\n"))

    def wait_for(self, pattern, timeout=30.0):
        import re
        import time
        rx = re.compile(pattern)
        t_end = time.monotonic() + timeout
        while time.monotonic() < t_end:
            for line in list(self.lines):
                m = rx.search(line)
                if m:
                    return m
            if self.proc.poll() is not None:
                break
            time.sleep(0.01)
        raise AssertionError(f"no {pattern!r} on stderr:\n" + "\n".join(self.lines))

    def finish(self, timeout=60) -> int:
        import subprocess
        import threading
        out = []
        reader = threading.Thread(target=lambda: out.append(self.proc.stdout.read()), daemon=True)
        reader.start()
        try:
            self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            raise
        reader.join(10)
        self._t.join(10)
        self.stdout = out[0] if out else ""
        return self.proc.returncode


def sigkill_after(script: str, arg, seconds: float) -> int:
    """Run ``python -c script arg``, wait for its "started" line, SIGKILL it ``seconds`` later;
    the kill time (time.time_ns()), for the tests of what a killed writer leaves behind."""
    import signal
    import subprocess
    import sys
    import time
    proc = subprocess.Popen([sys.executable, "-c", script, str(arg)], env=subprocess_env(),
                            stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "started"
        time.sleep(seconds)
        kill_ns = time.time_ns()
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=5)
    finally:
        if proc.poll() is None:
            proc.kill()
    return kill_ns


def cli(capsys, *argv) -> tuple[int, str, str]:
    """``dess ARGV`` in this process (``dess.cli.main``): (exit code, stdout, stderr). About 12
    times faster than a child interpreter, for usage errors and other quick commands."""
    from dess.cli import main
    capsys.readouterr()
    try:
        rc = main([str(a) for a in argv])
    except SystemExit as e:                 # argparse's own errors (one line, exit 2)
        rc = e.code
    out, err = capsys.readouterr()
    return rc, out, err


def run_dess(*args, cwd, timeout: float = 180):
    """``python -m dess.cli ARGS`` as a child process in ``cwd``, to its end (the contract a
    user sees, exit code and all): the CompletedProcess, stdout and stderr as text."""
    import subprocess
    import sys
    return subprocess.run([sys.executable, "-m", "dess.cli", *map(str, args)], cwd=cwd,
                          env=subprocess_env(), capture_output=True, text=True, timeout=timeout)


def popen_dess(*args, cwd, **kw):
    """``python -m dess.cli ARGS`` started in the background in ``cwd`` (pipes, text)."""
    import subprocess
    import sys
    return subprocess.Popen([sys.executable, "-m", "dess.cli", *map(str, args)], cwd=cwd,
                            env=subprocess_env(), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, **kw)
