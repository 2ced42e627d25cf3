"""A process supervisor for ``dess run``: start dess subcommands as child processes, watch
them, tear them down.

Every child runs in its own process group (a terminal's Ctrl-C reaches only the launcher) and
gets SIGTERM if the launcher dies (``PR_SET_PDEATHSIG``, and :func:`dess.runtime.process.
watch_parent` in the child as a second line: ``DESS_PARENT_PID`` in its environment); its stdout
and stderr go to ``<out>/<name>.log``. :meth:`Child.cause` says how a child ended ("killed by
SIGKILL", "exited with code 3") with its last lines of output. :meth:`Supervisor.teardown` stops the plant first, then the agents, and
the recorder last so its log is finalised, with SIGKILL for anything still there after a grace
period."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[2]

# Run a dess subcommand with PR_SET_PDEATHSIG = SIGTERM (survives exec), then exec it.
_WRAPPER = (
    "import ctypes,os,signal,sys\n"
    "try:\n"
    "    ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGTERM), 0, 0, 0)\n"
    "except Exception:\n"
    "    pass\n"
    "if os.getppid() != int(sys.argv[1]):\n"
    "    sys.exit(1)\n"
    "os.execv(sys.executable, [sys.executable, '-m', 'dess.cli'] + sys.argv[2:])\n"
)


class Child:
    def __init__(self, name: str, args: list[str], log_path: Path, env: dict):
        self.name, self.args, self.log_path = name, args, log_path
        self.log = open(log_path, "wb")
        # -S: the wrapper needs no site (its .pth files cost ~50 ms a child); the dess
        # process it execs has it
        cmd = [sys.executable, "-S", "-c", _WRAPPER, str(os.getpid()), *args]
        self.proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=self.log,
                                     stderr=subprocess.STDOUT, start_new_session=True,
                                     env=env, close_fds=True)
        self.pid = self.proc.pid
        self.rc: int | None = None
        self.reported = False

    def poll(self) -> int | None:
        if self.rc is None:
            self.rc = self.proc.poll()
        return self.rc

    def signal(self, sig) -> None:
        if self.poll() is None:
            try:
                os.killpg(self.pid, sig)
            except (ProcessLookupError, PermissionError):
                pass

    def wait(self, timeout: float) -> int | None:
        try:
            self.rc = self.proc.wait(timeout=max(0.0, timeout))
        except subprocess.TimeoutExpired:
            pass
        return self.rc

    def close(self):
        try:
            self.log.close()
        except Exception:
            pass

    def stopped(self) -> bool:
        """True while the child is stopped (SIGSTOP / SIGTSTP: state T in /proc)."""
        try:
            stat = Path(f"/proc/{self.pid}/stat").read_text()
        except OSError:
            return False
        return stat.rpartition(")")[2].split()[:1] == ["T"]

    def cause(self) -> str:
        """How the child ended, never empty: "killed by SIGKILL" / "exited with code 3" (or
        "running"), then its last lines of output if there are any."""
        rc = self.poll()
        if rc is None:
            what = "stopped (SIGSTOP)" if self.stopped() else "still running"
        elif rc < 0:
            try:
                what = f"killed by {signal.Signals(-rc).name}"
            except ValueError:
                what = f"killed by signal {-rc}"
        else:
            what = f"exited with code {rc}"
        tail = self.tail()
        return f"{what}; last output: {tail}" if tail else f"{what} (no output)"

    def tail(self, n: int = 3, width: int = 300) -> str:
        """The last ``n`` non-empty lines of the child's output, joined by " | " (the one-line
        error first if there is one)."""
        try:
            with open(self.log_path, "rb") as f:
                f.seek(0, 2)
                f.seek(max(0, f.tell() - 16384))
                text = f.read().decode(errors="replace")
        except OSError:
            return ""
        lines = [l.strip() for l in text.splitlines() if l.strip()]
        err = [l for l in lines if l.startswith("dess: error:")]
        pick = err[-1:] if err else lines[-n:]
        return " | ".join(l[:width] for l in pick)

    def last_line(self) -> str:
        try:
            lines = [l for l in self.log_path.read_text(errors="replace").splitlines()
                     if l.strip()]
        except OSError:
            return ""
        for l in reversed(lines):          # prefer the one-line error
            if l.startswith("dess: error:"):
                return l[len("dess: error:"):].strip()
        return lines[-1].strip() if lines else ""


class Supervisor:
    def __init__(self, out_dir: Path):
        self.out = out_dir
        self.children: dict[str, Child] = {}
        env = dict(os.environ)
        pp = env.get("PYTHONPATH", "")
        env["PYTHONPATH"] = str(REPO_ROOT) + (os.pathsep + pp if pp else "")
        env.setdefault("PYTHONUNBUFFERED", "1")
        env["DESS_PARENT_PID"] = str(os.getpid())     # the children watch it (watch_parent)
        self.env = env

    def start(self, name: str, args: list[str]) -> Child:
        c = Child(name, args, self.out / f"{name.replace('/', '-')}.log", self.env)
        self.children[name] = c
        return c

    def restart(self, name: str, args: list[str]) -> Child:
        """Start ``name`` again (the dead child's log is kept as ``<name>.<n>.log``)."""
        old = self.children.get(name)
        if old is not None:
            old.close()
            n = sum(1 for p in self.out.glob(f"{name.replace('/', '-')}.*.log")) + 1
            try:
                old.log_path.rename(old.log_path.with_suffix(f".{n}.log"))
                old.log_path = old.log_path.with_suffix(f".{n}.log")
            except OSError:
                pass
        return self.start(name, args)

    def agents(self) -> list[Child]:
        return [c for n, c in self.children.items() if n.startswith("agent")]

    def _stop(self, group: list[Child], grace: float, sig=signal.SIGTERM):
        for c in group:
            c.signal(sig)
        t_end = time.monotonic() + grace
        for c in group:
            c.wait(t_end - time.monotonic())

    def teardown(self, plant_grace=3.0, agent_grace=2.0, recorder_grace=5.0):
        """Plant (and a live view) first, then the agents, the recorder last; SIGKILL what is
        left."""
        plant = [c for n, c in self.children.items() if n in ("plant", "view")]   # view: --live
        rec = [c for n, c in self.children.items() if n == "recorder"]
        self._stop(plant, plant_grace)
        self._stop(self.agents(), agent_grace)
        self._stop(rec, recorder_grace)
        self.kill_all()

    def kill_all(self):
        for c in self.children.values():
            if c.poll() is None:
                c.signal(signal.SIGKILL)
                c.wait(2.0)
        for c in self.children.values():
            c.close()

    def wait_exit(self, group: list[Child], timeout: float) -> bool:
        t_end = time.monotonic() + timeout
        for c in group:
            c.wait(t_end - time.monotonic())
        return all(c.poll() is not None for c in group)


def wait_ready(child: "Child", ready: Path, timeout_s: float, stop=None) -> bool:
    """Until ``child`` has written its ready file (True: its session is open, so it listens -
    a TCP probe could not tell the plant from another process on the port) or exits / times
    out / ``stop`` is set (False)."""
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        if ready.exists():
            return True
        if child.poll() is not None or stop:
            return False
        time.sleep(0.01)
    return False
