"""A process supervisor for ``dess run``: start dess subcommands as child processes, watch
them, tear them down.

Every child runs in its own process group (a terminal's Ctrl-C reaches only the launcher) and
gets SIGTERM if the launcher dies (``PR_SET_PDEATHSIG``); its stdout and stderr go to
``<out>/<name>.log``. :meth:`Supervisor.teardown` stops the plant first, then the agents, and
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
        cmd = [sys.executable, "-c", _WRAPPER, str(os.getpid()), *args]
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
        self.env = env

    def start(self, name: str, args: list[str]) -> Child:
        c = Child(name, args, self.out / f"{name.replace('/', '-')}.log", self.env)
        self.children[name] = c
        return c

    def agents(self) -> list[Child]:
        return [c for n, c in self.children.items() if n.startswith("agent")]

    def _stop(self, group: list[Child], grace: float, sig=signal.SIGTERM):
        for c in group:
            c.signal(sig)
        t_end = time.monotonic() + grace
        for c in group:
            c.wait(t_end - time.monotonic())

    def teardown(self, plant_grace=3.0, agent_grace=2.0, recorder_grace=5.0):
        """Plant first, then the agents, the recorder last; SIGKILL what is left."""
        plant = [c for n, c in self.children.items() if n == "plant"]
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
