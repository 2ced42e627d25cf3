"""``dess run``: one command for a whole distributed run, with a process supervisor.

The plant process is the run's Zenoh hub: the launcher starts it (``python -m dess.cli plant
... --listen tcp/127.0.0.1:PORT``, a session in router mode) on a free localhost port, waits
until it listens (its ``--ready-file``), then starts the recorder and one agent per generator
of the case (N of them) as separate OS processes, each given the run's resolved graph
(``graph.toml``, so an agent loads no case and no numpy), all Zenoh clients of the plant; the launcher itself follows the run's status as a
client too. Every measurement and every setpoint crosses one hop (plant <-> agent) instead
of two through a separate router (measured: about 1.2x the lockstep throughput, and the
router's CPU is gone). The plant waits until every agent and the recorder are present, runs
the scenario, writes ``summary.json`` / ``trajectory.npz`` / ``fig4.png``; the agents exit
when the plant's liveliness token goes; the recorder finalises ``run.mcap`` after the plant's
last status. The launcher then (:func:`dess.apps.run_finish.finish`) adds the process ids,
the MCAP path and the message count to the summary, and ``links``: the per-link statistics {"j->i": {sent, dropped, delayed, down,
stale}} merged from the agents' files (``agent<i>.links.json``, written by each agent at
exit) and the plant's setpoint links ("i->0"); null with ideal links.

Supervision (:mod:`dess.runtime.supervisor`): on Ctrl-C / SIGTERM, or when the plant or the
recorder crashes, or an agent fails before the run starts, the children are torn down in
order - plant, agents, and the recorder last so its log is finalised. An agent that dies
during the run is the plant's business (failsafe); the run goes on.
"""
from __future__ import annotations

import json
import secrets
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from dess.config.errors import UsageError
from dess.config.files import atomic_write_json, to_json
from dess.runtime import intake, wire
from dess.runtime.process import DISK_FULL, StopFlag, is_disk_full
from dess.runtime.supervisor import Child, Supervisor, wait_ready
from dess.apps.run_finish import finish
from dess.apps.run_faults import (PLANT_STOPPED_S, RECORDER_STOPPED_LOCKSTEP_S,
                                  RECORDER_STOPPED_S, RecorderWatch, failure_summary,
                                  recorder_args, stopped_for)


@dataclass
class LaunchOptions:
    """What ``dess run`` needs (built by its command handler)."""
    scenario: object                    # dess.config.scenario.Scenario
    run: str | None = None              # default: a new run id
    logs: str = "logs"
    port: int | None = None
    realtime: bool = False
    speed: float = 1.0
    deadline_ms: float | None = None
    failsafe: str = "hold"
    failsafe_after: int = 3
    wait_agents_s: float = 30.0
    json: bool = False
    quiet: bool = False
    fig: bool = True
    external: tuple = ()                # agent ids left to processes started by the user
    insecure: bool = False              # no authentication / access control (explicit)
    tls: bool = False                   # the hub on tls/, per-run certificates (mutual TLS)
    count_acl_drops: bool = True        # the plant (hub) counts ACL drops, refused sessions
    acl_detail: str = "drops"           # how much of them (acl_log.DETAILS; --count-acl-drops: identities)
    rt_priority: int | None = None      # SCHED_FIFO priority of the plant and the agents
    batch: bool = True                  # lockstep: the children under SCHED_BATCH (realtime.batch)
    live_port: int | None = None        # --live: a Foxglove view of the run (dess view) on this port
    live_host: str = "127.0.0.1"
    live_allow_remote: bool = False


def new_run_id() -> str:
    """Short, sortable, unique enough: ``YYYYmmdd-HHMMSS-xxxx``."""
    return time.strftime("%Y%m%d-%H%M%S") + "-" + secrets.token_hex(2)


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


class PlantStartError(RuntimeError):
    """The plant (the run's hub) exited or never listened."""


def _start_plant_hub(sup: Supervisor, plant_args: list[str], port: int | None,
                     timeout_s: float = 60.0, stop=None, access=None,
                     proto: str = "tcp") -> tuple[Child, str]:
    """Start the plant listening on ``port`` (default: a free one; another if that one is
    taken by the time the plant binds it); (plant child, endpoint) once it listens (its ready
    file). ``access(ep)``: writes the run's access files for hub endpoint ``ep`` and returns
    the plant's arguments for them (None: ``--insecure``). UsageError for the plant's own
    one-line usage errors (a port in use, ...), PlantStartError if it exits or does not listen
    within ``timeout_s``, KeyboardInterrupt if ``stop`` is set meanwhile."""
    from dess.runtime import transport as zconf
    ready = sup.out / "plant.ready.json"
    for _ in range(1 if port is not None else 5):
        p = port if port is not None else zconf.free_port()
        ep = f"{proto}/127.0.0.1:{p}"
        ready.unlink(missing_ok=True)
        hub = access(ep) if access is not None else ["--listen", ep, "--insecure"]
        plant = sup.start("plant", [*plant_args, *hub, "--ready-file", str(ready)])
        if wait_ready(plant, ready, timeout_s, stop):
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


def _absolute_paths(sc):
    ch = {}
    if str(sc.topology).endswith(".toml"):
        ch["topology"] = str(Path(sc.topology).resolve())
    for name in ("case", "dyr"):                    # a case file or folder, not a built-in name
        v = getattr(sc, name, None)
        if v and Path(v).exists():
            ch[name] = str(Path(v).resolve())
    if getattr(sc, "links_file", None):
        ch["links_file"] = str(Path(sc.links_file).resolve())
    return sc.replace(**ch) if ch else sc


def _plant_options(o: LaunchOptions, run: str):
    from plant_server.options import PlantOptions
    return PlantOptions(run=run, deadline_ms=o.deadline_ms, failsafe=o.failsafe,
                        failsafe_after=o.failsafe_after, realtime=o.realtime, speed=o.speed,
                        wait_agents_s=o.wait_agents_s, wait_recorder=True)


def _prepare(o: LaunchOptions):
    """Everything checked before anything starts or is written: (scenario with absolute
    paths, graph, plant options, output folder); UsageError (one line) otherwise."""
    from plant_server.options import check_options
    from topology.for_case import graph_for
    from dess.runtime.links_config import links_for_scenario
    from plant_server.case import case_for, check_event
    sc = o.scenario
    case = case_for(sc)                                      # UsageError: a bad case
    g = graph_for(sc, case)                                  # UsageError: missing topology
    check_event(case, sc)                                    # UsageError: unknown bus / line
    links_for_scenario(sc, g)                                # UsageError: bad links file
    sc = _absolute_paths(sc)     # scenario.json must not depend on the children's cwd
    check_options(o.deadline_ms, o.failsafe, o.failsafe_after, o.realtime, o.speed,
                  o.wait_agents_s)
    run = wire.run_id_arg(o.run or new_run_id())
    out = Path(o.logs) / run
    if out.exists() and any(out.iterdir()):
        raise UsageError(f"{out} already exists: choose another --run")
    bad = [i for i in o.external if i not in g.ids]
    if bad:
        raise UsageError(f"--external-agent {bad[0]}: not an agent of the case (agents 1..{g.n})")
    from dess.runtime.realtime import probe_priority
    probe_priority(o.rt_priority)                          # one line now, not in a child
    if o.tls and o.insecure:
        raise UsageError("--tls needs the access files: not with --insecure")
    if o.port is not None and not 0 < o.port < 65536:
        raise UsageError(f"--port must be 1..65535, got {o.port}")
    if o.port is not None:
        from dess.runtime.transport import check_listen_free
        check_listen_free(f"tcp/127.0.0.1:{o.port}")        # before anything is written
    if o.live_port:                 # --live PORT taken: the view failed in its child, said only without --quiet
        from dess.runtime.transport import bind_problem
        why = bind_problem(o.live_host, o.live_port)
        if why:
            raise UsageError(f"--live {o.live_port}: cannot serve the live view on {o.live_host}:{o.live_port}: {why}")
    return sc, g, _plant_options(o, run), out


def _plant_args(o: LaunchOptions, scen_path: Path, run: str, out: Path) -> list[str]:
    args = ["plant", str(scen_path), "--run", run, *(["--realtime"] if o.realtime else []),
            "--wait-recorder", "--out", str(out), "--failsafe", o.failsafe, "--failsafe-after",
            str(o.failsafe_after), "--wait-agents", str(o.wait_agents_s), "--speed",
            repr(o.speed)]
    if o.deadline_ms is not None:
        args += ["--deadline-ms", repr(o.deadline_ms)]
    if not o.fig:
        args.append("--no-fig")
    if not o.count_acl_drops:
        args.append("--no-acl-count")
    elif o.acl_detail == "identities":
        args.append("--count-acl-drops")
    if o.rt_priority is not None:
        args += ["--rt-priority", str(o.rt_priority)]
    return args


def _hub_args(o: LaunchOptions, ep: str, out: Path, role: str) -> list[str]:
    """How a child reaches the hub: its identity's access file, or ``--connect`` with
    ``--insecure``."""
    if o.insecure:
        return ["--connect", ep]
    return ["--access", str(out / "access" / f"{role}.json5")]


def _start_clients(sup: Supervisor, o: LaunchOptions, g, run: str, ep: str, out: Path,
                   scen_path: Path) -> Child:
    """The recorder and one agent per generator, clients of the hub; the recorder."""
    rec = sup.start("recorder", recorder_args(run, out, _hub_args(o, ep, out, "recorder")))
    rt = (["--realtime"] if o.realtime else []) + (
        ["--rt-priority", str(o.rt_priority)] if o.rt_priority is not None else [])
    for i in _own_agents(o, g):
        sup.start(f"agent{i}", ["agent", "--id", str(i), str(scen_path), "--run", run,
                                "--graph", str(out / "graph.toml"), *_hub_args(o, ep, out, f"agent-{i}"), *rt,
                                "--stats-out", str(out / f"agent{i}.links.json")])
    return rec


def _start_view(sup: Supervisor, o: LaunchOptions, run: str, ep: str, out: Path, progress):
    """``--live``: the observer (``dess view --run``) serving the run to Foxglove; the launcher
    waits until it listens (at most 20 s) so a viewer can connect before step 0. Not waited for
    by the plant, and never fatal: a view that fails is noted and the run goes on."""
    ready = out / "view.ready.json"
    args = ["view", "--run", run, *_hub_args(o, ep, out, "observer"),
            *(["--insecure"] if o.insecure else []), "--port", str(o.live_port),
            "--host", o.live_host, *(["--allow-remote"] if o.live_allow_remote else []),
            "--ready-file", str(ready)]
    child = sup.start("view", args)
    if wait_ready(child, ready, 20.0):
        try:
            url = json.loads(ready.read_text())["url"]
        except (OSError, ValueError, KeyError):
            url = f"port {o.live_port}"
        progress.note(f"live view {url} (Foxglove: Open connection -> Foxglove WebSocket; "
                      f"layout docs/foxglove_layout.json)")
    else:
        progress.note(f"live view did not start ({child.cause()}); the run goes on without it")


def _own_agents(o: LaunchOptions, g) -> list[int]:
    """The agent ids the launcher starts itself (``--external-agent``: the others)."""
    return [i for i in g.ids if i not in o.external]
def _access_writer(o: LaunchOptions, g, run: str, out: Path):
    """None with --insecure; else ``write(ep)``: the run's access files (fresh credentials,
    generated once; rewritten for each endpoint tried) -> the plant's arguments."""
    if o.insecure:
        return None
    from dess.runtime import access
    neighbours = {i: g.neighbours(i) for i in g.ids}
    creds = access.new_credentials(g.ids)
    # a key's rate limit at the hub: real time, 4 x its step rate; lockstep, RATE_HZ
    rate = (4.0 * o.speed / o.scenario.Ts_s) if o.realtime else access.RATE_HZ

    def write(ep: str) -> list[str]:
        paths = access.write_access_dir(out / "access", run, g.ids, neighbours, [ep], [ep],
                                        creds=creds, tls=o.tls, rate_hz=rate)
        return ["--access", str(paths["hub"])]
    return write


def _supervise(sup: Supervisor, plant: Child, recw: RecorderWatch, ids, status_sub, progress,
               stop, run: str, out: Path, realtime: bool = False,
               in_batch: bool = False) -> tuple[str | None, int]:
    """Follow the run until the plant exits or something fails: (error or None, exit code).
    A recorder that dies (or stays stopped) before the run's end is restarted (under the
    run's scheduling: ``in_batch``, as the first one); in lockstep a stopped one is waited for
    longer (the plant waits for its acks: nothing is lost)."""
    rec_limit = RECORDER_STOPPED_S if realtime else RECORDER_STOPPED_LOCKSTEP_S
    stream = intake.StatusStream(run, progress.n)      # done only from the plant's own stream
    since: dict = {}
    rec_stopped = False
    while True:
        while True:
            smp = status_sub.try_recv()
            if smp is None:
                break
            st = stream.offer(smp.payload)
            if st is not None:
                progress.status(st)
        if stop:
            return f"interrupted (signal {stop.signum})", 130
        if stopped_for(plant, since, PLANT_STOPPED_S):
            return (f"plant stopped (SIGSTOP) for more than {PLANT_STOPPED_S:g} s at step "
                    f"{progress.k + 1}, then killed", 1)
        prc = plant.poll()
        if prc is not None:
            if prc not in (0, 1) or not (out / "summary.json").exists():
                return f"plant {plant.cause()}", 2 if prc == 2 else 1
            return None, 1
        rec = recw.child
        rec_rc = rec.poll()             # once: it may exit between two looks (then its end
        #                                 is judged in the next round, "done" line first)
        if not progress.done and rec_rc == 0 and _saw_done(rec):
            progress.done = True        # the recorder saw the plant's last status: the end
            # (the launcher can miss it: paused past its session's lease, its queue full)
        if not progress.done and stopped_for(rec, since, rec_limit):
            rec_stopped = True
        if rec_rc is not None and rec.last_line().startswith(DISK_FULL):
            recw.repair()                # no space: stop the run cleanly, never a restart loop
            return f"recorder: {rec.last_line()}", 1
        if rec_rc is not None and not (progress.done and rec.rc == 0):
            if progress.done:            # after the run's end: nothing left to record
                recw.repair()
                return f"recorder {rec.cause()}", 2 if rec.rc == 2 else 1
            why = (f"stopped (SIGSTOP) for more than {rec_limit:g} s, then killed"
                   if rec_stopped else rec.cause())
            rec_stopped = False
            if rec.rc == 2 and not progress.started:
                return f"recorder {why}", 2
            from dess.runtime.realtime import batch
            with batch(in_batch):
                new = recw.restart(progress.k, why)
            if new is None:
                return f"recorder {why} (not restarted: {recw.restarts[-1]['not_restarted']})", 1
            progress.note(f"recorder {why} at step {progress.k + 1}: restarted (pid {new.pid})")
        for i, c in zip(ids, sup.agents()):
            if c.poll() is not None and not c.reported:
                c.reported = True
                if progress.done or (c.rc == 0 and _agent_why(out, i) in ("done", "plant gone")):
                    continue            # it left at the run's end: not a death
                if not progress.started:
                    failed = _plant_failed(plant)        # agents leave when the plant's token goes
                    if failed is not None:
                        return failed
                    return (f"agent {i} {c.cause()} before the run started",
                            2 if c.rc == 2 else 1)
                progress.note(f"agent {i} (pid {c.pid}) {c.cause()} at step "
                              f"{progress.k + 1}; the plant applies the failsafe")
        time.sleep(0.02)


PLANT_EXIT_GRACE_S = 5.0     # an agent that left first: how long the plant may take to exit after it


def _plant_failed(plant: Child) -> tuple[str, int] | None:
    """The plant's own error, if it exits non-zero within PLANT_EXIT_GRACE_S: an agent that exits
    before the run started ("plant gone") usually follows a plant that stopped (e.g. "not present
    after 30 s: agent 3"), and the plant's line is the cause."""
    t_end = time.monotonic() + PLANT_EXIT_GRACE_S
    while plant.poll() is None and time.monotonic() < t_end:
        time.sleep(0.02)
    if plant.poll() in (None, 0):
        return None
    return f"plant {plant.cause()}", 2 if plant.rc == 2 else 1


def _saw_done(rec: Child) -> bool:
    """The recorder's counts line says it stopped at the plant's final status."""
    from dess.apps.run_faults import _recorder_counts
    return (_recorder_counts(rec) or {}).get("stopped") == "done"


def _agent_why(out: Path, i: int) -> str:
    """Why agent i's process ended, from its statistics file ("" if it wrote none)."""
    try:
        return str(json.loads((out / f"agent{i}.links.json").read_text()).get("why", ""))
    except (OSError, ValueError, AttributeError):
        return ""


def launch(o: LaunchOptions) -> int:
    """``dess run``: the whole distributed run (see the module docstring); the exit code. No
    space for the run's own files (its folder, access files): one line, exit 1."""
    try:
        return _launch(o)
    except OSError as e:
        if not is_disk_full(e):
            raise
        where = e.filename or f"the run's files under {o.logs}/"
        sys.stderr.write(f"dess: error: {DISK_FULL}: cannot write {where} ({e.strerror})\n")
        return 1


def _launch(o: LaunchOptions) -> int:
    from plant_server.options import run_record
    from plant_server.report import one_line
    t_start = time.monotonic()
    sc, g, popts, out = _prepare(o)
    run = popts.run
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:           # an unwritable --logs (/proc/x, a file, no permission)
        raise UsageError(f"cannot create the run folder {out}: {e.strerror or e}") from None
    scen_path = out / "scenario.json"
    atomic_write_json(scen_path, sc.to_dict())
    from dess.config.files import atomic_write_text
    from topology.graph import graph_toml
    atomic_write_text(out / "graph.toml", graph_toml(g))     # the agents' graph (no case, no numpy)
    progress = Progress(run, sc.n_steps, not o.quiet)
    sup = Supervisor(out)
    stop = StopFlag()
    rc, error, summary = 1, None, None
    hub = status_sub = recw = None
    finished = False
    try:
        from dess.runtime.realtime import batch
        in_batch = o.batch and not o.realtime and o.rt_priority is None
        with batch(in_batch):
            plant, ep = _start_plant_hub(sup, _plant_args(o, scen_path, run, out), o.port,
                                         stop=stop, access=_access_writer(o, g, run, out),
                                         proto="tls" if o.tls else "tcp")
        meta = {"dess.scenario": sc.to_dict(), "dess.run": run_record(popts, ep, g.ids)}
        from agents.plugins import plugin_info
        if plugin_info(sc) is not None:         # spec, parameters, source hash of a plug-in
            meta["dess.controller"] = plugin_info(sc)
        atomic_write_json(out / "metadata.json", meta)
        import zenoh
        from dess.runtime.transport import open_session
        hub = open_session("client", [ep], [], access=None if o.insecure else
                           out / "access" / "launcher.json5")
        status_sub = hub.declare_subscriber(wire.status_key(run),
                                            zenoh.handlers.FifoChannel(4096))
        if o.live_port is not None:
            _start_view(sup, o, run, ep, out, progress)
        with batch(in_batch):
            rec = _start_clients(sup, o, g, run, ep, out, scen_path)
        recw = RecorderWatch(sup, rec, run, out, _hub_args(o, ep, out, "recorder"))
        ids = _own_agents(o, g)
        sec = ("INSECURE: no authentication" if o.insecure
               else "authentication and access control on" + (", TLS" if o.tls else ""))
        progress.note(sec)
        progress.note(f"hub {ep}; plant pid {plant.pid}, recorder pid {rec.pid}, agents "
                      + " ".join(f"{i}:{c.pid}" for i, c in zip(ids, sup.agents())))
        for i in o.external:
            how = (f"connect to {ep}" if o.insecure
                   else f"open its session with {out / 'access' / f'agent-{i}.json5'}")
            progress.note(f"agent {i} is external: the plant waits {o.wait_agents_s:g} s for "
                          f"its token {wire.alive_key(run, f'agent/{i}')} ({how})")
        error, rc = _supervise(sup, plant, recw, ids, status_sub, progress, stop, run, out,
                               o.realtime, in_batch)
        if error is None:
            summary, error, rc = finish(sup, plant, recw, ids, ep, out, t_start, o.external,
                                         o.insecure, sc.n_steps)
            finished = True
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
        if error is not None and rc != 2 and not finished and sup.children:
            failure_summary(out, error, rc, sup, recw, t_start)
    if error is not None:
        if rc == 2:
            raise UsageError(error)
        sys.stderr.write(f"dess: error: run {run}: {error} (logs in {out})\n")
        return rc
    if o.json:
        sys.stdout.write(to_json(summary, indent=2, sort_keys=True) + "\n")
    else:
        g = summary.get("graph") or {}
        derived = (f"graph {g['name']} {g['origin']}; "
                   if str(g.get("origin", "")).startswith("derived") else "")
        cov = summary.get("log_steps") or {}
        lacks = ("" if summary.get("log_complete", True) else
                 f"LOG INCOMPLETE: it lacks {cov.get('missing')} of {cov.get('steps')} steps "
                 f"{cov.get('missing_ranges')}; ")
        sys.stdout.write(one_line(summary) + f"; messages {summary['messages']}; " + lacks + derived
                         + ("INSECURE (no authentication, no access control); "
                            if o.insecure else "") +
                         f"logs {out}/ ({summary['wall_total_s']:.1f} s)\n")
    return rc
