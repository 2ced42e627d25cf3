"""What a receiver does with the messages :func:`dess.runtime.wire.decode` hands it: count the
rejected ones per reason and sender (:class:`Rejections`), reject steps far ahead
(:func:`check_step`), and follow the plant's status stream (:class:`StatusStream`: where
``done`` may come from). Without authentication the sender is what the key claims; the
identity of a sender is the access control's to check.
"""
from __future__ import annotations

from collections import Counter

from dess.runtime.wire import MAX_AHEAD, WireError, decode, parse_key


class Rejections:
    """Rejected messages of one process, counted per reason and per sender. Without
    authenticated identities the sender is what the key claims (:func:`sender_of`)."""

    def __init__(self):
        self.total = 0
        self.by_reason: Counter = Counter()
        self.by_sender: Counter = Counter()
        self.last = ""

    def add(self, reason: str, sender: str, detail: str = "") -> None:
        self.total += 1
        self.by_reason[reason] += 1
        self.by_sender[sender] += 1
        self.last = detail

    def as_dict(self) -> dict:
        return {"total": self.total, "by_reason": dict(sorted(self.by_reason.items())),
                "by_sender": dict(sorted(self.by_sender.items()))}


def sender_of(key, n: int | None = None) -> str:
    """Who a key claims to come from: ``plant``, ``agent/<i>`` (i in 1..n, the run's agents),
    ``links`` or ``unknown``."""
    try:
        _run, kind, i = parse_key(key, n)
    except WireError:
        return "unknown"
    if kind in ("setpoint", "used"):
        return f"agent/{i}"
    if kind == "links":                  # requests from links; ctl/links/* the plant's
        return "links" if str(key).endswith("/ctl/links") else "plant"
    return "plant"


def check_step(msg: dict, newest: int, n_steps: int | None, Ts_s: float | None = None,
               ahead: int = MAX_AHEAD) -> dict:
    """``msg`` if its step is plausible for a receiver whose newest step is ``newest``
    (-1: none yet): inside the run's horizon ``0 <= k < n_steps`` and at most ``ahead`` steps
    past ``newest``; with ``Ts_s``, its ``t`` within half a period of ``k * Ts_s``. WireError
    ("ahead", "time") else: a step far ahead is rejected, never taken as the latest."""
    k = msg["k"]
    if n_steps is not None and k >= n_steps:
        raise WireError(f"step {k} beyond the run's {n_steps} steps", "ahead")
    if newest >= 0 and k > newest + ahead:
        raise WireError(f"step {k} is {k - newest} steps ahead of {newest}", "ahead")
    if Ts_s is not None and not abs(msg["t"] - k * Ts_s) <= 0.5 * Ts_s:
        raise WireError(f"t={msg['t']!r} is not the time of step {k}", "time")
    return msg


# --------------------------------------------------------------------------- the status stream

class StatusStream:
    """The plant's ``status`` messages followed as one stream (the launcher and the
    recorder): a status counts only if it decodes and its step continues the stream - after
    the newest one, at most :data:`MAX_AHEAD` past it (the first: from step 0..MAX_AHEAD), inside
    the horizon ``n_steps`` when known; three consecutive steps further ahead resynchronise
    (a follower that started late). ``done`` counts only from such a status at the last step
    (``n_steps - 1``) or one marked ``aborted``. Anything else is rejected and counted in
    ``rejections``; :meth:`offer` never raises.

    Without authentication this is what the wire can check: a forger who sends the plant's
    next step first is not caught here (the identity check is the access control's)."""

    def __init__(self, run: str, n_steps: int | None = None, rejections: Rejections | None = None):
        self.run, self.n_steps = run, n_steps
        self.rejections = rejections if rejections is not None else Rejections()
        self.newest = -1
        self.done = False
        self.accepted = 0
        self._ahead = (-2, 0)

    def offer(self, payload, sender: str = "plant", msg: dict | None = None) -> dict | None:
        """The decoded status if it continues the stream, else None (counted). ``msg``: the
        payload already decoded (:func:`decode` with this run), not decoded again."""
        try:
            if msg is None:
                msg = decode("status", payload, run=self.run)
            k, n = msg["k"], self.n_steps
            if n is not None and k >= n:
                raise WireError(f"status step {k} beyond the run's {n} steps", "ahead")
            if k <= self.newest:
                raise WireError(f"status step {k} after step {self.newest}", "sequence")
            if k > self.newest + MAX_AHEAD:
                prev, run_len = self._ahead
                self._ahead = (k, run_len + 1 if k == prev + 1 else 1)
                if self._ahead[1] < 3:
                    raise WireError(f"status step {k} far ahead of {self.newest}", "ahead")
            if msg["done"] and not (n is None or k == n - 1 or "aborted" in msg["events"]):
                raise WireError(f"done at step {k} of {n}", "sequence")
        except WireError as e:
            self.rejections.add(e.reason, sender, str(e))
            return None
        self._ahead = (-2, 0)
        self.newest = k
        self.accepted += 1
        self.done = self.done or msg["done"]
        return msg
