"""The recorder process behind ``dess record``: :func:`record_main` subscribes to every key of a
run and writes what it hears with :class:`dess.log.writer.McapRecorder` (the file layout is
described there). Without a ``dess.scenario`` record from the caller (processes started by hand),
the recorder takes the run's configuration from the plant (:func:`dess.log.writer.config_metadata`:
the ``plant/config`` message, heard or asked for) and writes the same ``dess.scenario`` and
``dess.run`` records ``dess run`` hands over, plus ``dess.plant.versions``. At a clean close it
adds ``dess.recording.end`` (message counts, stop reason).
"""
from __future__ import annotations

import json
import os
import signal
import sys
import threading
import time
from collections import Counter
from pathlib import Path
from typing import Any, Mapping, Sequence

from dess.config.errors import UsageError
from dess.log.writer import (McapRecorder, SCENARIO_RECORD, config_metadata,  # noqa: F401 (re-exported)
                             git_revision, normalize_metadata, publish_time_ns,
                             versions_metadata)

DONE_GRACE_S = 0.3
CONFIG_QUERY_EVERY_S = 0.5         # ask the plant for its config until it answers


def _wire():
    from dess.runtime import wire
    return wire


# --------------------------------------------------------------------------------------------
# the recorder process

def check_run_id(run_id: str) -> str:
    """The run id if valid (``dess.runtime.wire.check_run_id``), else UsageError."""
    wire = _wire()
    try:
        return wire.check_run_id(run_id)
    except wire.WireError as e:
        raise UsageError(str(e)) from None


def default_out_path(run_id: str) -> Path:
    return Path("logs") / run_id / "run.mcap"


def record_main(run_id: str, out_path: str | os.PathLike | None = None, mode: str = "client",
                connect: Sequence[str] = (), listen: Sequence[str] = (),
                metadata: Mapping[str, Any] | None = None, ready_file: str | os.PathLike | None = None,
                stop_after_done: bool = True, *, print_counts: bool = False,
                stop_event: threading.Event | None = None, max_duration_s: float | None = None,
                flush_interval_s: float = 0.5, chunk_size: int = 64 * 1024,
                poll_s: float = 0.002, connect_timeout_s: float = 3.0) -> int:
    """Record every sample under ``dess/<run>/**`` to ``out_path`` until SIGINT/SIGTERM,
    ``stop_event``, ``max_duration_s`` or (``stop_after_done``) the plant's status with
    ``done=True`` plus a 0.3 s grace. Returns 0. The ready file (JSON: pid, out, key) is written
    once the subscriber and the liveliness token ``alive/recorder`` are declared.

    ``metadata``: name -> record; str->str maps are stored as they are, anything else (e.g.
    the resolved run configuration) as ``{"json": ...}``. Signal handlers are installed only
    when called from the main thread (and restored afterwards).
    """
    check_run_id(run_id)
    if mode not in ("client", "peer", "router"):
        raise UsageError(f"bad zenoh mode {mode!r} (client, peer or router)")
    out = Path(out_path) if out_path is not None else default_out_path(run_id)
    meta = normalize_metadata(metadata)
    meta.setdefault("dess.recording", {
        "run": run_id, "mode": mode, "connect": json.dumps(list(connect)),
        "listen": json.dumps(list(listen)),
        "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    })
    wire = _wire()
    from dess.runtime.transport import open_session
    import zenoh

    stop = stop_event if stop_event is not None else threading.Event()
    reason = {"why": ""}

    def _on_signal(signum, _frame):
        reason["why"] = reason["why"] or signal.Signals(signum).name
        stop.set()

    old_handlers = {}
    if threading.current_thread() is threading.main_thread():
        for s in (signal.SIGINT, signal.SIGTERM):
            old_handlers[s] = signal.signal(s, _on_signal)
    try:
        session = open_session(mode, list(connect), list(listen),   # UsageError if bad
                               timeout_s=connect_timeout_s)
        try:
            rec = McapRecorder(out, meta, chunk_size=chunk_size, flush_interval_s=flush_interval_s)
            sub = token = None
            status_key = wire.status_key(run_id)
            config_key = wire.config_key(run_id)
            # no scenario from the caller: take the plant's configuration (heard on the
            # subscription, or asked for: a recorder started after the plant's put)
            config = {"want": SCENARIO_RECORD not in meta, "from": "", "asked_at": -1e9,
                      "bad": 0}
            import queue as _queue
            replies: _queue.SimpleQueue = _queue.SimpleQueue()

            def _take_config(payload, how: str) -> None:
                try:
                    msg = wire.decode("config", payload, run=run_id)
                    recs = config_metadata(msg)
                except (wire.WireError, UsageError):
                    config["bad"] += 1
                    return
                for name, r in recs.items():
                    if name not in meta:
                        rec.add_metadata(name, r)
                config["want"] = False
                config["from"] = how

            def _ask_config(now: float) -> None:
                while not replies.empty():
                    r = replies.get_nowait()
                    if config["want"] and r.ok is not None:
                        _take_config(r.ok.payload.to_bytes(), "query")
                if config["want"] and now - config["asked_at"] >= CONFIG_QUERY_EVERY_S:
                    config["asked_at"] = now
                    try:
                        session.get(config_key, replies.put, timeout=CONFIG_QUERY_EVERY_S)
                    except Exception:           # a closing session: try again next time
                        pass
            done_seen_at: float | None = None
            n_bad_t = 0
            t_start = time.monotonic()
            try:
                sub = session.declare_subscriber(wire.all_keys(run_id), zenoh.handlers.FifoChannel(16384))
                from dess.runtime.process import quiet_gc, write_ready_file
                quiet_gc()                # setup objects out of the collector's way
                token = session.liveliness().declare_token(wire.alive_key(run_id, "recorder"))
                if ready_file is not None:
                    write_ready_file(ready_file, {"pid": os.getpid(), "out": str(out),
                                                   "key": wire.all_keys(run_id)})

                def _drain(limit: int = 1000) -> int:
                    """Record up to ``limit`` queued samples (bounded, so a flood cannot
                    starve the flush timer and the stop checks)."""
                    nonlocal done_seen_at, n_bad_t
                    n = 0
                    while n < limit:
                        sample = sub.try_recv()
                        if sample is None:
                            return n
                        log_ns = time.time_ns()
                        key = str(sample.key_expr)
                        payload = sample.payload.to_bytes()
                        pub_ns, m, has_t = publish_time_ns(payload, log_ns)
                        if not has_t:
                            n_bad_t += 1
                        rec.write(key, payload, log_ns, pub_ns)
                        if key == config_key and config["want"]:
                            _take_config(payload, "message")
                        if (key == status_key and done_seen_at is None and isinstance(m, dict)
                                and m.get("done") is True):
                            done_seen_at = time.monotonic()
                            if not reason["why"]:
                                reason["why"] = "done"
                        n += 1
                    return n

                while not stop.is_set():
                    got = _drain()
                    rec.maybe_flush()
                    now = time.monotonic()
                    if config["want"]:
                        _ask_config(now)
                    if stop_after_done and done_seen_at is not None and now - done_seen_at >= DONE_GRACE_S:
                        break
                    if max_duration_s is not None and now - t_start >= max_duration_s:
                        reason["why"] = reason["why"] or "max_duration"
                        break
                    if not got:
                        time.sleep(poll_s)
                _drain(limit=100_000)               # whatever already arrived (bounded)
                if config["want"]:                  # a reply still on its way
                    _ask_config(time.monotonic())
            finally:
                for obj in (token, sub):
                    if obj is not None:
                        try:
                            obj.undeclare()
                        except Exception:
                            pass
                counts = {"messages": rec.n_messages, "keys": len(rec.counts),
                          "no_sim_time": n_bad_t, "stopped": reason["why"] or "error"}
                by_kind: Counter[str] = Counter()
                for key, c in rec.counts.items():
                    try:
                        by_kind[wire.kind_of(key)] += c
                    except wire.WireError:
                        by_kind["unknown"] += c
                counts["by_kind"] = dict(sorted(by_kind.items()))
                counts["config"] = ("given" if SCENARIO_RECORD in meta
                                    else config["from"] or "not received")
                if config["want"]:
                    sys.stderr.write(f"dess record: warning: no configuration from the plant of "
                                     f"run {run_id}: {out} holds no scenario (give it with "
                                     f"--metadata-json)\n")
                rec.close(end_metadata={k: v if isinstance(v, str) else json.dumps(v)
                                        for k, v in counts.items()})
        finally:
            from dess.runtime.transport import close_session
            close_session(session)
    finally:
        for s, h in old_handlers.items():
            signal.signal(s, h)
    if print_counts:
        sys.stdout.write(json.dumps({"out": str(out), **counts}, sort_keys=True) + "\n")
        sys.stdout.flush()
    return 0
