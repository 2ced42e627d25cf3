"""``dess run``: one command for a whole distributed run, with a process supervisor.

The plant process is the run's Zenoh hub: the launcher starts it (``python -m dess.cli plant
... --listen tcp/127.0.0.1:PORT``, a session in router mode) on a free localhost port, waits
until it listens (its ``--ready-file``), then starts the recorder and ten agents as separate OS
processes, all Zenoh clients of the plant; the launcher itself follows the run's status as a
client too. Every measurement and every setpoint crosses one hop (plant <-> agent) instead
of two through a separate router (measured: about 1.2x the lockstep throughput, and the
router's CPU is gone). The plant waits until every agent and the recorder are present, runs
the scenario, writes ``summary.json`` / ``trajectory.npz`` / ``fig4.png``; the agents exit
when the plant's liveliness token goes; the recorder finalises ``run.mcap`` after the plant's
last status. The launcher then adds the process ids, the MCAP path and the message count to
the summary, and ``links``: the per-link statistics {"j->i": {sent, dropped, delayed, down,
stale}} merged from the agents' files (``agent<i>.links.json``, written by each agent at
exit) and the plant's setpoint links ("i->0"); null with ideal links.

Supervision: every child runs in its own process group (a terminal's Ctrl-C reaches only the
launcher) and gets SIGTERM if the launcher dies (``PR_SET_PDEATHSIG``). On Ctrl-C / SIGTERM,
or when the plant or the recorder crashes, or an agent fails before the run starts, the
children are torn down in order - plant, agents, and the recorder last so its log is
finalised - with SIGKILL for anything still there after a grace period. An agent that dies
during the run is the plant's business (failsafe); the run goes on.
"""
from __future__ import annotations

import json
import os
import secrets
import signal
import subprocess
import sys
import time
from pathlib import Path

from dess.runtime import wire
from dess.config.errors import UsageError
from dess.config.files import atomic_write_json, to_json
from dess.runtime.process import StopFlag

REPO_ROOT = Path(__file__).resolve().parent.parent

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


def new_run_id() -> str:
    """Short, sortable, unique enough: ``YYYYmmdd-HHMMSS-xxxx``."""
    return time.strftime("%Y%m%d-%H%M%S") + "-" + secrets.token_hex(2)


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


class Progress:
    def __init__(self, run: str, n_steps: int, enabled: bool):
        self.run, self.n, self.enabled = run, n_steps, enabled
        self.tty = enabled and sys.stderr.isatty()
        self.t_last = 0.0
        self.last_frac = -1.0
        self.k = -1
        self.misses = 0
        self.dead: list = []
        self.started = False
        self.done = False

    def note(self, msg: str):
        if self.enabled:
            if self.tty:
                sys.stderr.write("\r\033[K")
            sys.stderr.write(f"dess run {self.run}: {msg}\n")
            sys.stderr.flush()

    def status(self, st: dict):
        self.started = True
        self.k = st["k"]
        self.misses = st["misses"]
        self.dead = st.get("dead", [])
        self.done = self.done or bool(st.get("done"))
        if not self.enabled:
            return
        now = time.monotonic()
        frac = (self.k + 1) / max(1, self.n)
        line = (f"dess run {self.run}: step {self.k + 1}/{self.n}  t={st['t'] + 0:6.2f} s  "
                f"misses {self.misses}" + (f"  dead {self.dead}" if self.dead else ""))
        if self.tty:
            if now - self.t_last > 0.1 or st.get("done"):
                sys.stderr.write("\r\033[K" + line)
                if st.get("done"):
                    sys.stderr.write("\n")
                sys.stderr.flush()
                self.t_last = now
        elif frac - self.last_frac >= 0.25 or st.get("done"):
            sys.stderr.write(line + "\n")
            sys.stderr.flush()
            self.last_frac = frac


def _wait_ready(child: "Child", ready: Path, timeout_s: float, stop=None) -> bool:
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


class PlantStartError(RuntimeError):
    """The plant (the run's hub) exited or never listened."""


def _start_plant_hub(sup: "Supervisor", plant_args: list[str], port: int | None,
                     timeout_s: float = 60.0, stop=None) -> tuple["Child", str]:
    """Start the plant listening on ``port`` (default: a free one; another if that one is
    taken by the time the plant binds it); (plant child, endpoint) once it listens (its ready
    file). UsageError for the plant's own one-line usage errors (a port in use, ...),
    PlantStartError if it exits or does not listen within ``timeout_s``, KeyboardInterrupt if
    ``stop`` is set meanwhile."""
    from dess.runtime import transport as zconf
    ready = sup.out / "plant.ready.json"
    for _ in range(1 if port is not None else 5):
        p = port if port is not None else zconf.free_port()
        ep = f"tcp/127.0.0.1:{p}"
        ready.unlink(missing_ok=True)
        plant = sup.start("plant", [*plant_args, "--listen", ep, "--ready-file", str(ready)])
        if _wait_ready(plant, ready, timeout_s, stop):
            ready.unlink(missing_ok=True)        # served its purpose
            return plant, ep
        if stop:
            raise KeyboardInterrupt
        rc = plant.wait(5.0)
        why = plant.last_line()
        sup.children.pop("plant", None)
        plant.close()
        if rc == 2 and zconf.PORT_IN_USE in why and port is None:
            continue                            # lost the race for the port: another one
        if rc == 2:
            raise UsageError(why)
        raise PlantStartError(f"plant did not start listening on {ep} (exit code {rc}): {why}")
    raise UsageError("no free localhost port for the plant after 5 tries")


def _recorder_counts(child: Child) -> dict | None:
    try:
        text = child.log_path.read_text(errors="replace")
    except OSError:
        return None
    for line in reversed(text.splitlines()):
        line = line.strip()
        if line.startswith("{"):
            try:
                return json.loads(line)
            except json.JSONDecodeError:
                continue
    return None


def _check_case(sc) -> None:
    """The scenario's buses and lines exist (what Plant checks), before anything starts."""
    from plant_server.case import load_case
    c = load_case()
    if sc.fault_bus is not None:
        c.bus_index(sc.fault_bus)
    for a, b in sc.trip:
        c.branch_index(a, b)


def _absolute_paths(sc):
    ch = {}
    if str(sc.topology).endswith(".toml"):
        ch["topology"] = str(Path(sc.topology).resolve())
    if getattr(sc, "links_file", None):
        ch["links_file"] = str(Path(sc.links_file).resolve())
    return sc.replace(**ch) if ch else sc


def _link_key(name: str):
    try:
        return tuple(int(x) for x in name.split("->"))
    except ValueError:
        return (1 << 30, name)


def _merge_link_stats(out: Path, ids, setpoint_links) -> dict:
    """``links``: every agent's Receiver statistics and the plant's setpoint links, one map."""
    links, missing = {}, []
    for i in ids:
        try:
            d = json.loads((out / f"agent{i}.links.json").read_text())
        except (OSError, json.JSONDecodeError):
            missing.append(i)
            continue
        if isinstance(d, dict) and isinstance(d.get("links"), dict):
            links.update(d["links"])
    if setpoint_links:
        links.update(setpoint_links)
    res = {"links": {k: links[k] for k in sorted(links, key=_link_key)} or None}
    if missing:
        res["link_stats_missing"] = missing
    return res


def launch(args) -> int:
    """The ``dess run`` handler."""
    from dess.commands.runtime import scenario_from_cli
    from plant_server.server import check_options, one_line
    from topology.graph import load_graph

    t_start = time.monotonic()
    sc = scenario_from_cli(args)
    g = load_graph(sc.topology)                              # UsageError: missing topology
    _check_case(sc)                                          # UsageError: unknown bus / line
    from dess.runtime.links_config import links_for_scenario
    links_for_scenario(sc, g)                                # UsageError: bad links file
    sc = _absolute_paths(sc)     # scenario.json must not depend on the children's cwd
    check_options(args.deadline_ms, args.failsafe, args.failsafe_after, args.realtime,
                  args.speed, args.wait_agents)
    run = args.run or new_run_id()
    try:
        wire.check_run_id(run)
    except wire.WireError as e:
        raise UsageError(str(e)) from None
    out = Path(args.logs) / run
    if out.exists() and any(out.iterdir()):
        raise UsageError(f"{out} already exists: choose another --run")
    if args.port is not None and not 0 < args.port < 65536:
        raise UsageError(f"--port must be 1..65535, got {args.port}")
    if args.port is not None:
        from dess.runtime.transport import check_listen_free
        check_listen_free(f"tcp/127.0.0.1:{args.port}")        # before anything is written
    out.mkdir(parents=True, exist_ok=True)
    scen_path = out / "scenario.json"
    atomic_write_json(scen_path, sc.to_dict())
    progress = Progress(run, sc.n_steps, not args.quiet)
    sup = Supervisor(out)
    stop = StopFlag()
    rt = ["--realtime"] if args.realtime else []
    rc = 1
    error = None
    summary = None
    hub = status_sub = None
    ep = None
    try:
        plant_args = ["plant", str(scen_path), "--run", run, *rt, "--wait-recorder", "--out",
                      str(out), "--failsafe", args.failsafe, "--failsafe-after",
                      str(args.failsafe_after), "--wait-agents", str(args.wait_agents),
                      "--speed", repr(args.speed)]
        if args.deadline_ms is not None:
            plant_args += ["--deadline-ms", repr(args.deadline_ms)]
        if args.no_fig:
            plant_args.append("--no-fig")
        plant, ep = _start_plant_hub(sup, plant_args, args.port, stop=stop)   # the hub
        runtime_opts = {"run": run, "mode": "realtime" if args.realtime else "lockstep",
                        "speed": args.speed, "deadline_ms": args.deadline_ms,
                        "failsafe": args.failsafe, "failsafe_after": args.failsafe_after,
                        "hub": ep, "agents": list(g.ids)}
        atomic_write_json(out / "metadata.json", {"dess.scenario": sc.to_dict(),
                                                  "dess.run": runtime_opts})
        import zenoh
        from dess.runtime.transport import open_session
        hub = open_session("client", [ep], [])
        status_sub = hub.declare_subscriber(wire.status_key(run),
                                            zenoh.handlers.FifoChannel(4096))
        common = ["--run", run, "--connect", ep]
        rec = sup.start("recorder", ["record", "--run", run, "--out", str(out / "run.mcap"),
                                     "--connect", ep, "--metadata-json",
                                     str(out / "metadata.json"), "--print-counts"])
        for i in g.ids:
            sup.start(f"agent{i}", ["agent", "--id", str(i), str(scen_path), *common, *rt,
                                    "--stats-out", str(out / f"agent{i}.links.json")])
        progress.note(f"hub {ep}; plant pid {plant.pid}, recorder pid {rec.pid}, agents "
                      + " ".join(f"{i}:{c.pid}" for i, c in zip(g.ids, sup.agents())))
        # ---------------------------------------------------------------- supervise
        while True:
            while True:
                smp = status_sub.try_recv()
                if smp is None:
                    break
                try:
                    progress.status(wire.decode("status", smp.payload.to_bytes(), run=run))
                except wire.WireError:
                    pass
            if stop:
                error = f"interrupted (signal {stop.signum})"
                rc = 130
                break
            prc = plant.poll()
            if prc is not None:
                if prc not in (0, 1) or not (out / "summary.json").exists():
                    error = f"plant exited with code {prc}: {plant.last_line()}"
                    rc = 2 if prc == 2 else 1
                break
            if rec.poll() is not None and not (progress.done and rec.rc == 0):
                error = f"recorder exited with code {rec.rc}: {rec.last_line()}"
                rc = 2 if rec.rc == 2 else 1
                break
            bad = None
            for i, c in zip(g.ids, sup.agents()):
                if c.poll() is not None and not c.reported:
                    c.reported = True
                    if progress.done:
                        continue
                    if not progress.started:
                        bad = (i, c)
                        break
                    progress.note(f"agent {i} (pid {c.pid}) exited with code {c.rc} at step "
                                  f"{progress.k + 1}; the plant applies the failsafe")
            if bad is not None:
                i, c = bad
                error = f"agent {i} exited with code {c.rc} before the run started: " \
                        f"{c.last_line()}"
                rc = 2 if c.rc == 2 else 1
                break
            time.sleep(0.02)
        # ---------------------------------------------------------------- finish
        if error is None:
            sup.wait_exit([rec], 10.0)          # stops by itself after the final status
            sup.wait_exit(sup.agents(), 3.0)    # exit when the plant's token goes
            sup.teardown(plant_grace=1.0, agent_grace=2.0, recorder_grace=5.0)
            summary = json.loads((out / "summary.json").read_text())
            counts = _recorder_counts(rec)
            if counts is None:
                try:
                    from dess.log.reader import read_log
                    counts = {"messages": read_log(out / "run.mcap").count()}
                except Exception:
                    counts = {}
            summary.update({
                "mcap": str(out / "run.mcap"),
                "messages": counts.get("messages"),
                "messages_by_kind": counts.get("by_kind"),
                "agents": {str(i): c.pid for i, c in zip(g.ids, sup.agents())},
                "agent_exit_codes": {str(i): c.rc for i, c in zip(g.ids, sup.agents())},
                "pids": {"launcher": os.getpid(), "plant": plant.pid, "recorder": rec.pid},
                "recorder_exit_code": rec.rc,
                "hub": ep,
                "logs": str(out),
                "wall_total_s": round(time.monotonic() - t_start, 3),
            })
            summary.update(_merge_link_stats(out, g.ids, summary.get("setpoint_links")))
            summary.setdefault("files", {})["mcap"] = str(out / "run.mcap")
            atomic_write_json(out / "summary.json", summary)
            rc = 0 if summary.get("complete") else 1
            if rec.rc not in (0, None):
                rc = 1
                error = f"recorder exited with code {rec.rc}: {rec.last_line()}"
    except KeyboardInterrupt:
        error, rc = "interrupted", 130
    except PlantStartError as e:
        error, rc = str(e), 1
    except UsageError as e:
        error, rc = str(e), 2
    finally:
        sup.teardown()
        stop.restore()
        if status_sub is not None:
            try:
                status_sub.undeclare()
            except Exception:
                pass
        if hub is not None:
            from dess.runtime.transport import close_session
            close_session(hub)
    if error is not None:
        if rc == 2:
            raise UsageError(error)
        sys.stderr.write(f"dess: error: run {run}: {error} (logs in {out})\n")
        return rc
    if args.json:
        sys.stdout.write(to_json(summary, indent=2, sort_keys=True) + "\n")
    else:
        sys.stdout.write(one_line(summary) + f"; messages {summary['messages']}; "
                         f"logs {out}/ ({summary['wall_total_s']:.1f} s)\n")
    return rc
