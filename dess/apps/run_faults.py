"""The fault handling of ``dess run`` (:mod:`dess.apps.run`): the recorder restarted when
it dies or stays stopped (:class:`RecorderWatch`: the segment it left open rebuilt, the gap
recorded in the log and the summary), a plant or recorder frozen by SIGSTOP found and killed
(:func:`stopped_for`), the summary's log part over every segment and every recorder
(:func:`log_part`) and the summary written with the cause after a failure
(:func:`failure_summary`)."""
from __future__ import annotations

import json
import signal
import time
from pathlib import Path

from dess.config.errors import UsageError
from dess.config.files import atomic_write_json
from dess.runtime import wire
from dess.runtime.supervisor import Child, Supervisor


def _recorder_counts(child: Child) -> dict | None:
    """The recorder's one-line JSON counts (its last line of output starting with "{")."""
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


def recorder_args(run: str, out: Path, hub: list[str], metadata: Path | None = None) -> list[str]:
    return ["record", "--run", run, "--out", str(out / "run.mcap"), *hub, "--metadata-json",
            str(metadata or out / "metadata.json"), "--print-counts"]


class RecorderWatch:
    """The run's recorder, restarted when it dies before the run's end (at most
    ``MAX_RESTARTS`` times): the segment the dead one left open is rebuilt in place
    (:func:`dess.log.recover.recover`), and the new recorder gets the launcher's metadata plus
    ``dess.recording.restart`` (the cause, the step the launcher had seen, the last step in the
    log) and writes new segments after the old ones. ``restarts`` (in the summary) completes
    each gap with the first step the new recorder logged."""
    MAX_RESTARTS = 5

    def __init__(self, sup: Supervisor, child: Child, run: str, out: Path, hub: list[str]):
        self.sup, self.child, self.run, self.out, self.hub = sup, child, run, out, hub
        self.restarts: list[dict] = []
        self.recovered: list[dict] = []

    def repair(self, files=None) -> None:
        """Rebuild (in place) every segment a dead recorder left without its summary: among
        ``files`` (default: the last two on disk, once no recorder writes)."""
        from dess.log.recover import is_complete, recover
        from dess.log.writer import segment_files
        for f in (segment_files(self.out / "run.mcap")[-2:] if files is None else files):
            if not is_complete(f):
                try:
                    r = recover(f, in_place=True)
                except UsageError as e:
                    r = {"src": str(f), "error": str(e)}
                self.recovered.append(r)

    def _last_step(self, files) -> int | None:
        """The newest plant status step in ``files`` (the dead recorder's last segments)."""
        from dess.log.reader import read_log
        key = wire.status_key(self.run)
        for f in reversed(files):
            try:
                ks = [m["k"] for t, _k, m in _decoded(read_log(f), self.run) if t == key]
            except UsageError:
                continue
            if ks:
                return max(ks)
        return None

    def restart(self, at_step: int, why: str) -> Child | None:
        """A new recorder after ``self.child`` died (None: too many restarts); started first
        (the gap is the restart's time), then the dead one's open segment is rebuilt."""
        from dess.log.writer import segment_files
        n = len(self.restarts) + 1
        gap = {"restart": n, "cause": why, "launcher_step": at_step,
               "at_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
        self.restarts.append(gap)
        old = segment_files(self.out / "run.mcap")[-2:]       # the dead recorder's last files
        if n <= self.MAX_RESTARTS:
            meta = json.loads((self.out / "metadata.json").read_text())
            meta["dess.recording.restart"] = {k: v if isinstance(v, str) else json.dumps(v)
                                              for k, v in gap.items()}
            mpath = self.out / f"metadata.restart-{n}.json"
            atomic_write_json(mpath, meta)
            self.child = self.sup.restart("recorder", recorder_args(self.run, self.out,
                                                                    self.hub, mpath))
        self.repair(old)
        gap["last_step"] = self._last_step(old)
        if n > self.MAX_RESTARTS:
            gap["not_restarted"] = f"more than {self.MAX_RESTARTS} restarts"
            return None
        return self.child

    def gaps(self, counts: dict | None) -> list[dict]:
        """``restarts`` for the summary: each gap with the steps the log misses, from the last
        step logged before to the first one logged after, and the simulated time between."""
        from dess.log.reader import read_log
        t_of: dict[int, float] = {}
        key = wire.status_key(self.run)
        try:
            t_of = {m["k"]: m["t"] for t, _k, m in
                    _decoded(read_log(self.out / "run.mcap"), self.run) if t == key}
        except UsageError:
            pass
        out = []
        for g in self.restarts:
            g = dict(g)
            last = g.get("last_step")
            after = min((k for k in t_of if last is None or k > last), default=None)
            g["first_step_after"] = after
            if after is not None:
                g["missing_steps"] = after - (-1 if last is None else last) - 1
                g["gap_s"] = round(t_of[after] - t_of.get(last, 0.0), 6)  # simulated
            out.append(g)
        return out


def _decoded(log, run):
    from dess.log.reader import decoded
    return decoded(log, run=run)


RECORDER_STOPPED_S = 2.0      # real time: a recorder stopped (SIGSTOP) this long is replaced
# lockstep: the plant waits for a stalled recorder (its acks), so nothing is lost while it is
# stopped; it is replaced (losing what it had not flushed) only after this long
RECORDER_STOPPED_LOCKSTEP_S = 20.0
PLANT_STOPPED_S = 5.0         # a plant stopped this long ends the run (the hub is frozen)


def stopped_for(child: Child, since: dict, limit_s: float) -> bool:
    """True once ``child`` has been stopped (SIGSTOP) for ``limit_s``; then it is killed."""
    if child.poll() is None and child.stopped():
        t0 = since.setdefault(child.name, time.monotonic())
        if time.monotonic() - t0 > limit_s:
            child.signal(signal.SIGKILL)
            child.wait(2.0)
            return True
    else:
        since.pop(child.name, None)
    return False


def _log_counts(out: Path) -> dict:
    """Message counts read back from the log (every segment, every recorder's)."""
    from collections import Counter
    from dess.log.reader import read_log
    try:
        log = read_log(out / "run.mcap")
    except UsageError:
        return {}
    by_kind: Counter = Counter()
    for topic, *_ in log.messages:
        try:
            by_kind[wire.kind_of(topic)] += 1
        except wire.WireError:
            by_kind["unknown"] += 1
    return {"messages": log.count(), "by_kind": dict(sorted(by_kind.items()))}


def _ranges(ks) -> list[list[int]]:
    """Sorted ints as [first, last] runs: [1, 2, 3, 7] -> [[1, 3], [7, 7]]."""
    out: list[list[int]] = []
    for k in sorted(ks):
        if out and k == out[-1][1] + 1:
            out[-1][1] = k
        else:
            out.append([k, k])
    return out


def log_coverage(out: Path, run: str, n_steps: int, ids) -> dict:
    """Which of the plant's steps 0..n_steps-1 the log lacks: a step is in the log when its
    status and every generator's measurement are there (the setpoints of a step can be
    missing for other reasons: a dead agent). {"steps", "missing", "missing_ranges"}; with
    ``error`` if the log cannot be read (then every step counts as missing)."""
    from dess.log.reader import read_log
    want = {wire.status_key(run), *(wire.meas_key(run, i) for i in ids)}
    seen: dict[str, set] = {k: set() for k in want}
    res: dict = {"steps": n_steps}
    try:
        log = read_log(out / "run.mcap")
        for topic, kind, m in _decoded(log, run):
            if topic in seen and kind in ("status", "meas") and 0 <= m["k"] < n_steps:
                seen[topic].add(m["k"])
    except UsageError as e:
        res["error"] = str(e)
    full = set.intersection(*seen.values()) if seen else set()
    missing = [k for k in range(n_steps) if k not in full]
    res["missing"] = len(missing)
    res["missing_ranges"] = _ranges(missing)[:50]
    return res


def log_part(out: Path, recw: RecorderWatch | None) -> dict:
    """The summary's log keys: ``mcap`` (every file of the run), the recorder's counts (all
    recorders' when it was restarted) and ``recorder_restarts`` (the gaps)."""
    from dess.log.writer import segment_files
    if recw is not None:
        recw.repair()
    counts = (_recorder_counts(recw.child) if recw is not None else None) or {}
    if recw is None or recw.restarts or not counts:
        counts = {**counts, **_log_counts(out)}
    files = [str(f) for f in segment_files(out / "run.mcap")]
    part = {
        "mcap": files,
        "messages": counts.get("messages"),
        "messages_by_kind": counts.get("by_kind"),
        "recorder_rejections": counts.get("rejected"),
        "recorder_lost": counts.get("lost"),
        "recorder_not_written": counts.get("not_written"),
        "recorder_unread": counts.get("unread"),
        "recorder_oversized": counts.get("oversized"),   # payloads logged as a stub
        "recorder_join_error": counts.get("join_error"),
        "recorder_disk_full": counts.get("disk_full"),
        "recorder_not_written_by_kind": counts.get("not_written_by_kind"),
        "recorder_unread_by_kind": counts.get("unread_by_kind"),
    }
    if recw is not None:
        part["recorder_restarts"] = recw.gaps(counts)
        if recw.recovered:
            part["recorder_recovered"] = recw.recovered
    return part


def failure_summary(out: Path, error: str, rc: int, sup: Supervisor, recw, t_start: float):
    """After a failure: ``summary.json`` with the cause (the plant's summary completed if it
    wrote one, else the launcher's own), the children's causes of exit, the log's files."""
    try:
        summary = json.loads((out / "summary.json").read_text())
    except (OSError, ValueError):
        summary = {"complete": False}
    summary.update({"error": error, "exit_code": rc,
                    "processes": {n: c.cause() for n, c in sup.children.items()},
                    "logs": str(out), "wall_total_s": round(time.monotonic() - t_start, 3)})
    try:
        summary.update(log_part(out, recw))
        summary.setdefault("files", {})["mcap"] = summary["mcap"]
    except Exception as e:       # noqa: BLE001 - the cause must be written whatever the log
        summary["log_error"] = f"{type(e).__name__}: {e}"
    try:
        atomic_write_json(out / "summary.json", summary)
    except OSError:
        pass
