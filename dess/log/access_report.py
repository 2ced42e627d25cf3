"""What the hub refused during a run, as a log holds it (the plant's final status ``access``, in
the log's end record) and as ``dess report`` says it."""
from __future__ import annotations

import json

from dess.log.reader import LogData


def recorded_access(log: LogData) -> dict | None:
    """What the hub refused during the run as the log's end record holds it (the plant's final
    status ``access``: ACL drops, ``oversized`` and ``rate_limited`` payloads per identity and
    key, refused sessions; or ``counted: false`` and why), else why the log cannot say; None when
    the final status had nothing to say (an insecure run) or the log has no final status."""
    end = log.metadata.get("dess.recording.end")
    if not isinstance(end, dict) or "access" not in end:
        return {"counted": False, "in_log": False, "why": "the log has no end record (the hub's counts are in it)"}
    try:
        acc = json.loads(end["access"]) if isinstance(end["access"], str) else end["access"]
    except json.JSONDecodeError:
        acc = None
    if acc is None:               # an insecure run (nothing enforced), or no final status
        return None
    return acc if isinstance(acc, dict) else {"counted": False, "why": f"unreadable: {acc!r}"[:200]}


def access_text(acc: dict | None) -> str:
    """'; hub dropped ...' for the report's line ('' if it refused nothing or nothing is said)."""
    if acc is None or acc.get("in_log") is False:      # a log without its end: said apart
        return ""
    if acc.get("counted") is False:
        return f"; hub's refusals: {acc.get('why')}"
    parts = []
    who = "senders not traced: --count-acl-drops traces them"     # detail "drops"
    if acc.get("total"):
        by = acc.get("by_identity")
        parts.append(f"{acc['total']} ACL drops (" + (", ".join(
            f"{w} {n}" for w, n in by.items()) if by is not None else who) + ")")
    for name, what in (("oversized", "payloads over the size limit"), ("rate_limited", "puts over the rate limit")):
        d = acc.get(name) or {}
        if d.get("total"):
            by = d.get("by_identity") or {}
            told = sum(sum(keys.values()) for w, keys in by.items() if w != "unknown")
            parts.append(f"{d['total']} {what} (" + ", ".join(
                [("" if w == "unknown" else f"{w}: ") + ", ".join(f"{k} {n}" for k, n in keys.items())
                 for w, keys in by.items()]
                + ([who if not told else f"{d['total'] - told} of them {who}"]
                   if told < d["total"] else [])) + ")")
    if acc.get("refused_sessions"):
        parts.append(f"{acc['refused_sessions']} refused sessions")
    return "; hub dropped " + "; ".join(parts) if parts else ""
