"""Play a recorded run back onto Zenoh (``dess replay``), like ``ros2 bag play``:
Each recorded payload is put, unchanged, on its recorded key, paced by the recorded
``log_time`` (receive wall time) divided by ``rate`` (or by the simulated time with
``clock="sim"``), or as fast as possible. ``start``/``end`` select by *simulated* time (the
message's ``t``, stored as MCAP publish_time); a message without a simulated time takes that of
the message before it in the log.
"""
from __future__ import annotations

import fnmatch
import sys
import time

import msgpack

from dess.config.errors import UsageError
from dess.log.index import _unpack, runs_in
from dess.log.reader import LogData
from dess.runtime import wire


def topic_matcher(globs):
    """A predicate over topics: any glob (fnmatch; ``*`` also matches '/') matching the full
    topic or the part after ``dess/<run>/``. None/empty: everything."""
    globs = [g for g in (globs or []) if g]
    if not globs:
        return lambda topic: True

    def match(topic: str) -> bool:
        parts = topic.split("/", 2)
        short = parts[2] if len(parts) == 3 and parts[0] == "dess" else None
        return any(fnmatch.fnmatchcase(topic, g) or (short is not None and fnmatch.fnmatchcase(short, g))
                   for g in globs)
    return match


def select(log: LogData, topics=None, start_s: float | None = None, end_s: float | None = None
           ) -> list[tuple[str, int, float, bytes]]:
    """(topic, log_ns, sim_s, payload) of the messages to replay, in log order."""
    match = topic_matcher(topics)
    out = []
    sim = 0.0
    for topic, log_ns, pub_ns, payload in log.messages:
        if pub_ns != log_ns:                 # the recorder's fallback: no simulated time
            sim = pub_ns / 1e9
        if not match(topic):
            continue
        if start_s is not None and sim < start_s - 1e-9:
            continue
        if end_s is not None and sim > end_s + 1e-9:
            continue
        out.append((topic, log_ns, sim, payload))
    return out


def _rerun(topic: str, payload: bytes, old: str, new: str) -> tuple[str, bytes]:
    pre = f"dess/{old}/"
    if topic.startswith(pre):
        topic = f"dess/{new}/" + topic[len(pre):]
    obj = _unpack(payload)
    if isinstance(obj, dict) and obj.get("run") == old:
        obj["run"] = new
        payload = msgpack.packb(obj, use_bin_type=True)
    return topic, payload


def publish(log: LogData, session, *, rate: float = 1.0, as_fast: bool = False,
            clock: str = "log", topics=None, start_s=None, end_s=None, as_run: str | None = None,
            wait_subscribers_s: float = 0.0, stop=None, progress: bool = True) -> dict:
    """Re-publish the selected messages of ``log`` on ``session`` (see the module docstring).
    ``stop``: anything truthy when the replay must stop (e.g. :class:`dess.runtime.process.StopFlag`).
    Returns counts; ``interrupted`` is True if ``stop`` ended it."""
    import zenoh
    if clock not in ("log", "sim"):
        raise UsageError(f"clock must be log or sim, got {clock!r}")
    msgs = select(log, topics, start_s, end_s)
    if not msgs:
        raise UsageError(f"nothing to replay: no message of {log.path} matches the selection")
    old_run = None
    if as_run is not None:
        wire.run_id_arg(as_run)
        runs = runs_in(log)
        if len(runs) != 1:
            raise UsageError(f"--as-run needs a log of one run (this one has {len(runs)})")
        old_run = runs[0]
    pubs = {}
    for topic in dict.fromkeys(m[0] for m in msgs):
        key = _rerun(topic, b"", old_run, as_run)[0] if old_run else topic
        try:
            pubs[topic] = session.declare_publisher(
                key, congestion_control=zenoh.CongestionControl.BLOCK)
        except zenoh.ZError as e:
            raise UsageError(f"cannot publish on {key!r}: {e}") from None
    waited = 0.0
    matched = None
    try:
        if wait_subscribers_s > 0:
            t_w = time.monotonic()
            while True:
                matched = any(p.matching_status.matching for p in pubs.values())
                if matched or time.monotonic() - t_w >= wait_subscribers_s or stop:
                    break
                time.sleep(0.01)
            waited = time.monotonic() - t_w
            if not matched and progress:
                sys.stderr.write(f"dess replay: warning: no subscriber after "
                                 f"{wait_subscribers_s:g} s; publishing anyway\n")
        from dess.runtime.progress import Progress
        prog = Progress("dess replay", total=len(msgs), enabled=progress)
        t_first = msgs[0][1] / 1e9 if clock == "log" else msgs[0][2]
        wall0 = time.monotonic()
        target = 0.0
        n = 0
        interrupted = False
        evt = getattr(stop, "event", None)
        for topic, log_ns, sim_s, payload in msgs:
            if stop:
                interrupted = True
                break
            if not as_fast:
                rel = ((log_ns / 1e9) if clock == "log" else sim_s) - t_first
                target = max(target, rel / rate)        # never backwards
                delay = wall0 + target - time.monotonic()
                if delay > 0:
                    if evt is not None:
                        if evt.wait(delay):
                            interrupted = True
                            break
                    else:
                        time.sleep(delay)
            if old_run is not None:
                _t, payload = _rerun(topic, payload, old_run, as_run)
            pubs[topic].put(payload)
            n += 1
            prog.update(n, f"messages  t={sim_s:7.3f} s")
        prog.update(n, f"messages  t={msgs[n - 1][2] if n else 0.0:7.3f} s")
        prog.close()
        wall = time.monotonic() - wall0
        time.sleep(0.05)             # let the last batches leave before the session closes
    finally:
        for p in pubs.values():
            try:
                p.undeclare()
            except Exception:
                pass
    span = (msgs[-1][1] - msgs[0][1]) / 1e9
    return {"log": log.path, "published": n, "selected": len(msgs), "topics": len(pubs),
            "wall_s": wall, "log_span_s": span,
            "sim_span_s": [msgs[0][2], msgs[-1][2]],
            "rate": None if as_fast else rate, "clock": clock, "max": bool(as_fast),
            "subscriber_matched": matched, "waited_s": waited,
            "messages_per_s": n / wall if wall > 0 else None,
            "interrupted": interrupted, "complete": log.complete, "lost": log.lost}
