"""dess.runtime.progress: in place (tqdm, carriage returns) on a terminal, throttled whole lines otherwise."""
import io
import subprocess
import sys

import dess.runtime.progress as progress
from dess.studies.experiments import stderr_progress


class _Clock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


class _Tty(io.StringIO):
    def isatty(self):
        return True


def test_plain_stream_gets_throttled_whole_lines(monkeypatch):
    clock = _Clock()
    monkeypatch.setattr(progress.time, "monotonic", clock)
    s = io.StringIO()
    p = progress.Progress("sweep delay", total=100, stream=s, interval_s=2.0)
    for n in range(1, 101):            # 100 updates over 10 s
        p.update(n, f"value {n}")
        clock.t += 0.1
    p.close()
    p.close()
    lines = s.getvalue().splitlines()
    assert "\r" not in s.getvalue() and s.getvalue().endswith("\n")
    assert lines[0] == "sweep delay: 1/100  value 1"
    assert lines[-1] == "sweep delay: 100/100  value 100"    # the last state, written by close
    assert len(lines) == 6                                   # t = 0, 2, 4, 6, 8 s and the close


def test_terminal_gets_one_line_rewritten_in_place():
    s = _Tty()
    cb = stderr_progress("CCT coop", stream=s)
    cb(1, 0.1, True, None, None)
    cb(2, 0.15, False, 0.1, None)
    cb.close()
    out = s.getvalue()
    assert out.count("\n") == 1 and out.count("\r") >= 2
    assert "CCT coop: run  2  clear= 150.00 ms  unstable" in out


def test_cct_progress_into_a_log_file_has_no_carriage_return(tmp_path):
    log = tmp_path / "err.log"
    with open(log, "w") as fh:
        p = subprocess.run([sys.executable, "-m", "dess.cli", "cct", "--tf", "3", "--tol", "0.005"],
                           stdout=subprocess.PIPE, stderr=fh, text=True, timeout=300)
    assert p.returncode == 0
    runs = int(p.stdout.split("; ")[-1].split()[0])          # "... 8 runs]"
    text = log.read_text()
    assert "\r" not in text and "\033[" not in text
    lines = text.splitlines()
    assert 1 <= len(lines) <= runs and all(l.startswith("CCT coop: run") for l in lines)
