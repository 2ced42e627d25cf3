"""The recorder process behind ``dess record``: :func:`record_main` subscribes to every key of a
run and writes what it hears with :class:`dess.log.writer.McapRecorder` (the file layout is
described there). Without a ``dess.scenario`` record from the caller (processes started by hand),
the recorder takes the run's configuration from the plant (:func:`dess.log.writer.config_metadata`:
the ``plant/config`` message, heard or asked for) and writes the same ``dess.scenario`` and
``dess.run`` records ``dess run`` hands over, plus ``dess.plant.versions``. At a clean close it
adds ``dess.recording.end`` (message counts, stop reason, rejected messages per reason and
sender, and what it could not keep: ``lost``, steps of the plant's streams that never arrived,
``not_written``, rejected messages left out during a flood, and ``unread``, messages still
queued when it had to stop). A payload larger than any receiver accepts (``wire.MAX_PAYLOAD``)
is written as a stub saying what was dropped (:func:`oversized_stub`; ``oversized`` counts).

Every sample is decoded with :func:`dess.runtime.wire.decode_key` (counted when rejected, and
still written as received unless a flood is being shed). The run ends for the recorder at a
``done`` status that continues the plant's status stream (:class:`dess.runtime.intake.StatusStream`),
never at a stray ``{"done": true}``.
"""
from __future__ import annotations

import json
import os
import queue
import sys
import threading
import time
from collections import Counter
from pathlib import Path
from typing import Any, Mapping

from dess.config.errors import UsageError
from dess.runtime import intake
from dess.runtime.process import DISK_FULL, DiskFull, is_disk_full
from dess.log.writer import (SEGMENT_S, McapRecorder, SCENARIO_RECORD, SegmentedRecorder,
                             config_metadata, normalize_metadata)

RESTART_RECORD = "dess.recording.restart"    # written by dess run into a restarted recorder's log
DONE_GRACE_S = 0.3
SHED_BACKLOG = 20_000              # queued samples beyond which rejected ones are not written
FINAL_DRAIN_S = 3.0                # at the stop: time to record what is still queued
CONFIG_QUERY_EVERY_S = 0.5         # ask the plant for its config until it answers
IDLE_WAIT_S = 0.02                 # nothing queued: the longest wait for a sample between the
                                   # stop, flush and end-of-run checks


def _wire():
    from dess.runtime import wire
    return wire


# --------------------------------------------------------------------------------------------
# the recorder process

def _kind(wire, key: str) -> str:
    """The kind of a key (``meas``, ``setpoint``...), "unknown" if it has none."""
    try:
        return wire.kind_of(key)
    except wire.WireError:
        return "unknown"


def _n_steps(meta: dict) -> int | None:
    """The run's number of steps from the ``dess.scenario`` record given, else None."""
    rec = meta.get(SCENARIO_RECORD)
    if not rec:
        return None
    try:
        from dess.config.scenario import Scenario
        return Scenario.from_dict(json.loads(rec["json"])).n_steps
    except Exception:                   # noqa: BLE001 - then done is taken at any step
        return None


def _n_agents(recs: dict) -> int | None:
    """The run's number of agents from a ``dess.run`` record (its ``agents`` list), else None
    (then the decoder checks ids against its sanity bound only)."""
    from dess.log.writer import RUN_RECORD
    try:
        agents = json.loads(recs[RUN_RECORD]["json"])["agents"]
        return max(int(a) for a in agents) if agents else None
    except Exception:                   # noqa: BLE001 - no record, or not of this shape
        return None


STUB_FIELD = "dess_dropped"        # the one key of an oversized payload's stub


def oversized_stub(payload: bytes) -> bytes:
    """What the log keeps of a payload larger than any receiver accepts (wire.MAX_PAYLOAD):
    a msgpack map saying what was dropped - its size, the limit and its SHA-256 - in its
    place on the same channel (a 10-MB flood no longer fills the log)."""
    import hashlib
    import msgpack
    return msgpack.packb({STUB_FIELD: {"reason": "size", "bytes": len(payload),
                                       "limit": _wire().MAX_PAYLOAD,
                                       "sha256": hashlib.sha256(payload).hexdigest()}})


def default_out_path(run_id: str) -> Path:
    return Path("logs") / run_id / "run.mcap"


from dataclasses import dataclass  # noqa: E402  (the process part of this module)


@dataclass
class RecorderOptions:
    """What the recorder process (``dess record``) needs."""
    run: str
    transport: Any = None               # dess.runtime.transport.TransportOptions
    out: str | os.PathLike | None = None              # default logs/<run>/run.mcap
    metadata: Mapping[str, Any] | None = None
    ready_file: str | os.PathLike | None = None
    stop_after_done: bool = True
    print_counts: bool = False
    max_duration_s: float | None = None
    flush_interval_s: float = 0.5
    flush_every_steps: int | None = 10  # also flush after this many plant steps (a killed recorder loses fewer)
    chunk_size: int = 64 * 1024
    batch_s: float = 0.02           # woken by a sample: wait this long, then record the batch
                                    # (a lockstep plant runs at most RECORDER_WINDOW = 30 steps
                                    # ahead of the acks: 50 ms at 600 steps/s)
    segment_s: float | None = SEGMENT_S  # segment files closed this often (None: one file)

    @property
    def out_path(self) -> Path:
        return Path(self.out) if self.out is not None else default_out_path(self.run)


class _Recorder:
    """The recorder's role on its session (see :func:`record_main`)."""

    def __init__(self, opts: RecorderOptions, meta: dict, session, stop):
        import zenoh
        wire = _wire()
        self.wire, self.opts, self.meta, self.session, self.stop = wire, opts, meta, session, stop
        run = opts.run
        self.out = opts.out_path
        if opts.segment_s:
            self.rec = SegmentedRecorder(self.out, meta, chunk_size=opts.chunk_size,
                                         flush_interval_s=opts.flush_interval_s,
                                         segment_s=opts.segment_s)
        else:
            self.rec = McapRecorder(self.out, meta, chunk_size=opts.chunk_size,
                                    flush_interval_s=opts.flush_interval_s)
        self.status_key = wire.status_key(run)
        self.config_key = wire.config_key(run)
        self.steps_unflushed = 0
        # no scenario from the caller: take the plant's configuration (heard on the
        # subscription, or asked for: a recorder started after the plant's put)
        self.want_config = SCENARIO_RECORD not in meta
        self.config_from = ""
        self.asked_at = -1e9
        self.replies: queue.SimpleQueue = queue.SimpleQueue()
        self.done_seen_at: float | None = None
        self.n_bad_t = 0
        self.why = ""
        self.counts: dict = {}
        self.rejections = intake.Rejections()
        self.status = intake.StatusStream(run, _n_steps(meta), self.rejections)
        restart = meta.get(RESTART_RECORD) or {}
        # a restarted recorder: the plant's stream goes on at its first status after the last
        # step logged (the gap: however long the restart took), not after three in a row
        self.resume_after = None
        last = str(restart.get("last_step", ""))
        if restart:
            self.resume_after = int(last) if last.isdecimal() and last.isascii() else -1
        self.n = _n_agents(meta)               # agent ids 1..n (None until the config says)
        self._prep: dict[str, tuple] = {}      # key -> (kind, its decoder): see _prepare
        self.seen: dict[str, set] = {}         # meas / status key -> steps heard (gaps: lost)
        # every sample into an unbounded queue by Zenoh's thread (the queue's C put: no
        # Python there), so a flood never backs up into the hub, where real messages would
        # be dropped unseen; under a backlog, messages the decoder rejects are not written
        # (counted), and nothing real is dropped without being counted
        self.q: queue.SimpleQueue = queue.SimpleQueue()
        self.shed = 0
        self.disk_full = ""                    # set when a write found no space: it stops
        self.access = None                     # the plant's final status: what was refused
        self.oversized = self.oversized_bytes = 0   # payloads over MAX_PAYLOAD: stubs written
        self.shed_by: Counter[str] = Counter()     # kind of key -> rejected messages shed
        self.sub = session.declare_subscriber(
            wire.all_keys(run), zenoh.handlers.Callback(self.q.put, indirect=False),
            allowed_origin=zenoh.Locality.REMOTE)       # not its own acks
        # after each flush: the newest plant step on disk (a lockstep plant with
        # --wait-recorder runs at most RECORDER_WINDOW steps ahead of it)
        self.pub_ack = session.declare_publisher(wire.ack_key(run))
        self.k_written, self.t_written = -1, 0.0   # the newest plant status step written
        self.k_acked = -1
        self.ack_due = False              # a flush of flush_every_steps to acknowledge (_serve)

    def wake(self) -> None:
        pass                            # the loop polls the stop flag

    def _take_config(self, payload, how: str) -> None:
        wire = self.wire
        try:
            recs = config_metadata(wire.decode("config", payload, run=self.opts.run))
        except (wire.WireError, UsageError):
            return
        for name, r in recs.items():
            if name not in self.meta:
                self.rec.add_metadata(name, r)
        if self.status.n_steps is None:
            self.status.n_steps = _n_steps(recs)
        if self.n is None:
            self.n = _n_agents(recs)
            self._prep.clear()                  # the keys' decoders: ids 1..n from now on
        self.want_config = False
        self.config_from = how

    def _ask_config(self, now: float) -> None:
        while not self.replies.empty():
            r = self.replies.get_nowait()
            if self.want_config and r.ok is not None:
                self._take_config(r.ok.payload.to_bytes(), "query")
        if self.want_config and now - self.asked_at >= CONFIG_QUERY_EVERY_S:
            self.asked_at = now
            try:
                self.session.get(self.config_key, self.replies.put, timeout=CONFIG_QUERY_EVERY_S)
            except Exception:           # a closing session: try again next time
                pass

    def _drain(self, limit: int = 1000) -> int:
        """Record up to ``limit`` queued samples (bounded, so a flood cannot starve the flush
        timer and the stop checks)."""
        n = 0
        q, wire = self.q, self.wire
        while n < limit:
            try:
                sample = q.get_nowait()
            except queue.Empty:
                return n
            n += 1
            self._record(sample, wire, q.qsize() > SHED_BACKLOG)
        return n

    def _record(self, sample, wire, shed: bool) -> None:
        """One sample into the log; a full disk stops the recorder (DiskFull), any other
        failure is counted as an internal rejection (a sample never stops the recorder)."""
        try:
            self._one(sample, wire, shed)
        except OSError as e:
            if is_disk_full(e):          # the one thing that stops it: nowhere to write
                raise DiskFull(f"cannot write {self.out.parent}", e) from None
            self.rejections.add("internal", "unknown", f"{type(e).__name__}: {e}")
        except Exception as e:  # noqa: BLE001 - a sample never stops the recorder
            self.rejections.add("internal", "unknown", f"{type(e).__name__}: {e}")

    def _prepare(self, key: str) -> tuple:
        """(kind, decode) of a data key of the run (:func:`dess.runtime.wire.key_decoder`),
        kept once accepted (a run has a few dozen keys; a forged key is parsed every time it
        comes, never kept); WireError for a key that is not the run's."""
        kind, _i, dec = self.wire.key_decoder(key, self.opts.run, self.n)
        prep = (kind, dec)
        if len(self._prep) < 4096:
            self._prep[key] = prep
        return prep

    def _one(self, sample, wire, shedding: bool) -> None:
        log_ns = time.time_ns()
        key = str(sample.key_expr)
        payload = sample.payload.to_bytes()
        try:                                    # every payload checked: the key's decoder
            kind, dec = self._prep.get(key) or self._prepare(key)
            m = dec(payload)
        except wire.WireError as e:
            self.rejections.add(e.reason, intake.sender_of(key, self.n), str(e))
            if shedding:                        # a flood: what the decoder rejects is not kept
                self.shed += 1
                self.shed_by[_kind(wire, key)] += 1
                return
            self.n_bad_t += 1
            if len(payload) > wire.MAX_PAYLOAD:     # what no receiver accepts: a stub says it
                self.oversized += 1
                self.oversized_bytes += len(payload)
                payload = oversized_stub(payload)
            self.rec.write(key, payload, log_ns, log_ns)
            return
        self.rec.write(key, payload, log_ns, round(m["t"] * 1e9))
        if kind == "setpoint":                  # the most frequent: nothing more to note
            return
        if kind == "meas":
            if m["k"] <= self.status.newest + intake.MAX_AHEAD:    # not forged far ahead
                self.seen.setdefault(key, set()).add(m["k"])
            return
        if kind == "status":
            self._on_status(key, m, payload)
        elif kind == "config" and self.want_config:
            self._take_config(payload, "message")

    def _on_status(self, key: str, m: dict, payload: bytes) -> None:
        """A status of the run (written): the plant's stream, the flush and ack every
        ``flush_every_steps`` of its steps, and the end of the run."""
        if self.resume_after is not None and m["k"] > self.resume_after \
                and key == self.status_key:
            self.status.newest = m["k"] - 1     # resume the plant's stream here
            self.resume_after = None
        if m["k"] <= self.status.newest + intake.MAX_AHEAD:     # not forged far ahead
            self.seen.setdefault(key, set()).add(m["k"])
            if key == self.status_key and m["k"] > self.k_written:
                self.k_written, self.t_written = m["k"], m["t"]
        if key == self.status_key and m["done"] and "access" in m:
            self.access = m["access"]           # what the hub refused: into the log's end
        if key == self.status_key and self.opts.flush_every_steps:
            self.steps_unflushed += 1
            if self.steps_unflushed >= self.opts.flush_every_steps:
                self.rec.flush()                # the step's meas, setpoints and status: on disk
                self.steps_unflushed = 0
                self.ack_due = True             # sent once per loop (_serve): two acks back to
                                                # back, the hub's rate limit drops the second
        if self.status.offer(payload, msg=m) is not None \
                and self.status.done and self.done_seen_at is None:
            self.done_seen_at = time.monotonic()
            self.why = self.why or self.stop.name or "done"

    def _ack(self) -> None:
        """Tell the plant every step up to the newest status written is on disk."""
        k = self.k_written
        if k <= self.k_acked:
            return
        self.k_acked = k
        try:
            self.pub_ack.put(self.wire.encode("ack", {"run": self.opts.run, "k": k,
                                                      "t": self.t_written,
                                                      "messages": self.rec.n_messages}))
        except Exception:               # noqa: BLE001 - a closing session: nothing to tell
            pass

    def lost(self) -> dict:
        """Steps of the plant's streams (status, each generator's meas) missing in the log
        between the first and the newest status of the plant's stream: messages the recorder
        never received (steps outside that range, e.g. forged ones far ahead, do not count)."""
        st = self.seen.get(self.status_key) or set()
        top = self.status.newest
        lo = max(0, min((k for k in st if k <= top), default=0))   # a recorder started late
        out = {}
        for key, ks in self.seen.items():
            miss = (top - lo + 1) - sum(1 for k in ks if lo <= k <= top)
            if miss > 0:
                out[key] = miss
        return out

    def _wait(self, batch_s: float) -> None:
        """Nothing queued: block until a sample arrives (at most IDLE_WAIT_S), then sleep
        ``batch_s`` before recording it, so that it and what arrives meanwhile (the rest of
        its step, the next steps in a fast lockstep run) are recorded in one wake-up: each
        wake-up costs the process far more than a message on warm caches (measured, one
        lockstep run recorded by two recorders at once, load 24-27: 20 ms instead of 2 ms
        took 15-19 % less process CPU per message, 25-31 % less in its main thread)."""
        try:
            sample = self.q.get(timeout=IDLE_WAIT_S)
        except queue.Empty:
            return
        time.sleep(batch_s)
        self._record(sample, self.wire, False)       # (a full disk stops it here too)

    def serve(self) -> None:
        try:
            self._serve()
        except OSError as e:
            if not is_disk_full(e):
                raise
            self.disk_full = str(DiskFull(f"cannot write {self.out.parent}", e))
        except DiskFull as e:
            self.disk_full = str(e)
        if self.disk_full:
            self.why = DISK_FULL

    def _serve(self) -> None:
        o, stop = self.opts, self.stop
        t_start = time.monotonic()
        while not stop:
            got = self._drain()
            if self.rec.maybe_flush() or self.ack_due:
                self.ack_due = False
                self._ack()
            now = time.monotonic()
            if self.want_config:
                self._ask_config(now)
            if (o.stop_after_done and self.done_seen_at is not None
                    and now - self.done_seen_at >= DONE_GRACE_S):
                break
            if o.max_duration_s is not None and now - t_start >= o.max_duration_s:
                self.why = self.why or self.stop.name or "max_duration"
                break
            if not got:
                self._wait(o.batch_s)
        t_end = time.monotonic() + FINAL_DRAIN_S  # whatever already arrived (bounded in time;
        while time.monotonic() < t_end and self._drain():     # what is left is counted)
            pass
        if self.want_config:                     # a reply still on its way
            self._ask_config(time.monotonic())

    def close(self) -> None:
        """Undeclare, then finish the file with the counts (``dess.recording.end``)."""
        wire = self.wire
        for obj in (self.sub, self.pub_ack):
            try:
                obj.undeclare()
            except Exception:
                pass
        why = self.why or self.stop.name or "error"
        counts = {"messages": self.rec.n_messages, "keys": len(self.rec.counts),
                  "no_sim_time": self.n_bad_t, "stopped": why}
        by_kind: Counter[str] = Counter()
        for key, c in self.rec.counts.items():
            try:
                by_kind[wire.kind_of(key)] += c
            except wire.WireError:
                by_kind["unknown"] += c
        counts["by_kind"] = dict(sorted(by_kind.items()))
        counts["config"] = ("given" if SCENARIO_RECORD in self.meta
                            else self.config_from or "not received")
        lost = self.lost()
        if self.disk_full:
            counts["disk_full"] = self.disk_full
        counts["access"] = self.access          # the hub's ACL drops, refused sessions
        counts["rejected"] = self.rejections.as_dict()
        counts["not_written"] = self.shed          # rejected during a flood: counted only
        counts["oversized"] = {"messages": self.oversized, "bytes": self.oversized_bytes}
        unread_by: Counter[str] = Counter()          # still queued at the stop: not recorded
        for _ in range(self.q.qsize()):         # bounded: a sample arriving now cannot keep it here
            try:
                unread_by[_kind(wire, str(self.q.get_nowait().key_expr))] += 1
            except queue.Empty:
                break
            except Exception:                   # noqa: BLE001 - a sample without a key
                unread_by["unknown"] += 1
        counts["unread"] = unread = sum(unread_by.values())
        counts["not_written_by_kind"] = dict(sorted(self.shed_by.items()))
        counts["unread_by_kind"] = dict(sorted(unread_by.items()))
        counts["lost"] = {"total": sum(lost.values()), "by_key": lost}
        steps = self.seen.get(self.status_key) or set()
        counts["first_step"] = min(steps, default=None)   # the plant's steps this recorder
        counts["last_step"] = max(steps, default=None)    # logged (a restart's gap: before)
        if lost or self.shed or unread:
            sys.stderr.write(f"dess record: warning: {sum(lost.values())} messages of the "
                             f"plant's streams missing, {unread} messages still queued at the "
                             f"stop (not recorded), {self.shed} rejected messages not written "
                             f"(a flood)\n")
        if self.want_config:
            sys.stderr.write(f"dess record: warning: no configuration from the plant of "
                             f"run {self.opts.run}: {self.out} holds no scenario (give it with "
                             f"--metadata-json)\n")
        from dess.log.segments import join_segments
        end = {k: v if isinstance(v, str) else json.dumps(v) for k, v in counts.items()}
        try:
            if self.disk_full:                  # no space to finish a file: the closed
                self.rec.abandon()              # segments stay (dess recover joins them)
            elif isinstance(self.rec, SegmentedRecorder):     # one file after a clean close
                self.rec.close(end_metadata=end, join=join_segments)
            else:
                self.rec.close(end_metadata=end)
        except OSError as e:
            if not is_disk_full(e):
                raise
            self.disk_full = self.disk_full or str(DiskFull(f"cannot finish {self.out}", e))
            counts["disk_full"] = self.disk_full
            self.rec.abandon()
        counts["files"] = [str(f) for f in getattr(self.rec, "files", [self.out])]
        if getattr(self.rec, "join_error", ""):      # the segments stay: dess recover joins them
            counts["join_error"] = self.rec.join_error
            sys.stderr.write(f"dess record: warning: could not join the segments into "
                             f"{self.out}: {self.rec.join_error}\n")
        self.counts = counts


def record_main(opts: RecorderOptions, stop_event: threading.Event | None = None) -> int:
    """Record every sample under ``dess/<run>/**`` to ``opts.out`` until SIGINT/SIGTERM,
    ``stop_event``, ``max_duration_s`` or (``stop_after_done``) the plant's status with
    ``done=True`` plus a 0.3 s grace. Returns 0. The ready file (JSON: pid, out, key) is written
    once the subscriber and the liveliness token ``alive/recorder`` are declared.

    ``metadata``: name -> record; str->str maps are stored as they are, anything else (e.g.
    the resolved run configuration) as ``{"json": ...}``. Signal handlers are installed only
    when called from the main thread (and restored afterwards).
    """
    from dess.runtime.process import run_process
    from dess.runtime.transport import TransportOptions
    from dess.runtime.wire import run_id_arg
    run_id_arg(opts.run)
    t = opts.transport or TransportOptions(listening_mode="peer")
    meta = normalize_metadata(opts.metadata)
    meta.setdefault("dess.recording", {
        "run": opts.run, "mode": t.session_mode, "connect": json.dumps(list(t.connect)),
        "listen": json.dumps(list(t.listen)),
        "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    })
    wire = _wire()
    role = None

    def build(session, stop):
        nonlocal role
        role = _Recorder(opts, meta, session, stop)
        return role

    run_process(t, build, alive=wire.alive_key(opts.run, "recorder"),
                ready_file=opts.ready_file,
                ready_info={"out": str(opts.out_path), "key": wire.all_keys(opts.run)},
                stop_event=stop_event)
    if opts.print_counts:
        sys.stdout.write(json.dumps({"out": str(opts.out_path), **role.counts},
                                    sort_keys=True) + "\n")
        sys.stdout.flush()
    if role.disk_full:                  # stopped, cleanly: one line, exit 1, never a restart
        sys.stderr.write(f"dess: error: {role.disk_full}\n")
        return 1
    return 0
