"""The plant's setpoint gate: which agent's setpoint of step k is used, and what happens to an
agent that does not send one. Pure: no Zenoh and no clock of its own (the caller passes the
step and the wall time of every call).

* :meth:`SetpointGate.begin` opens step k; :meth:`offer` takes a decoded setpoint: the first of
  step k is kept, a second one is a duplicate, one of an older step is late (counted), one of
  a later step is refused (``"future"``).
* :meth:`pending`: the agents still waited for (alive, not in failsafe, no setpoint yet).
* :meth:`apply`: the setpoints to apply over step k. An agent without one is a miss and keeps
  its last value; after ``failsafe_after`` consecutive misses it is in failsafe (``hold``:
  the last value, ``zero``: 0) and no longer waited for, until its next setpoint. With
  impaired setpoint links (``rx``, a :class:`dess.runtime.links.Receiver`) the value that
  has *arrived* through the link is the one held.
* :meth:`presence`: an agent's liveliness token appeared or went away.
* :meth:`retire`: agent i's generator is out of service (a gen_trip event): it is no longer
  waited for, its setpoint is 0 and nothing it does is a miss.
"""
from __future__ import annotations

import numpy as np

FAILSAFES = ("hold", "zero")
DEFAULT_FAILSAFE_AFTER = 3


class SetpointGate:
    def __init__(self, ids, Ts_s: float, failsafe: str = "hold",
                 failsafe_after: int = DEFAULT_FAILSAFE_AFTER, warn=None):
        self.ids = list(ids)
        self.Ts_s = Ts_s
        self.failsafe, self.failsafe_after = failsafe, failsafe_after
        self.warn = warn or (lambda kind, msg: None)
        self.rx = None                       # impaired setpoint links: a Receiver
        self.alive: set[int] = set()
        self.failsafe_set: set[int] = set()
        self.streak = {i: 0 for i in self.ids}
        self.P_last = np.zeros(len(self.ids))
        self.k = -1
        self.got: dict[int, dict] = {}
        # counters
        self.misses = 0
        self.miss_by = {i: 0 for i in self.ids}
        self.late = 0
        self.late_by = {i: 0 for i in self.ids}
        self.duplicates = 0
        self.used = 0
        self.events: list[dict] = []         # presence / failsafe events
        self.out: set[int] = set()           # agents whose generator is out of service

    def knows(self, i) -> bool:
        return i in self.streak

    def begin(self, k: int) -> None:
        self.k = k
        self.got = {}

    def complete(self) -> bool:
        return len(self.got) == len(self.ids) - len(self.out)

    def pending(self) -> list[int]:
        got, fs, alive, out = self.got, self.failsafe_set, self.alive, self.out
        return [i for i in self.ids if i in alive and i not in fs and i not in got and i not in out]

    def retire(self, i: int, wall_s: float) -> None:
        """Agent i's generator is out of service from the current step on."""
        if i not in self.out:
            self.out.add(i)
            self.P_last[i - 1] = 0.0
            self._event("out", i, wall_s)

    def offer(self, i: int, msg: dict, wall_s: float) -> str:
        """A decoded setpoint of agent i: ``"ok"``, ``"duplicate"``, ``"late"``, ``"out"`` (its
        generator is out of service: ignored) or ``"future"`` (refused: the caller rejects it)."""
        k = msg["k"]
        if i in self.out:                    # its generator is out: whatever it sends is not used
            return "out"
        if k == self.k:
            if i in self.got:
                self.duplicates += 1
                return "duplicate"
            self.got[i] = msg
            return "ok"
        if k > self.k:
            return "future"
        self.late += 1
        self.late_by[i] += 1
        self.warn("late", f"late setpoint from agent {i}: step {k} at step {self.k}")
        if i in self.failsafe_set and i in self.alive:     # it is back: wait for it again
            self._recover(i, "responding", wall_s)
        return "late"

    def presence(self, i: int, up: bool, wall_s: float) -> None:
        if up and i not in self.alive:
            self.alive.add(i)
            if self.k >= 0:
                self._recover(i, "rejoined", wall_s)
        elif not up and i in self.alive:
            self.alive.discard(i)
            self._event("died", i, wall_s)
            self.warn("died", f"agent {i} is gone (liveliness token dropped) at step "
                              f"{max(self.k, 0)}")

    def apply(self, wall_s: float) -> np.ndarray:
        """The setpoints (index i - 1) to apply over the current step."""
        got = self.got
        if self.rx is not None:                 # impaired setpoint links: what arrives
            t = self.k * self.Ts_s
            for i in self.ids:
                if i in got:
                    self.rx.offer(i, t, {"k": self.k, "P_s": got[i]["P_s"]})
            for i, m in self.rx.release(t).items():
                self.P_last[i - 1] = m["P_s"]
        P = self.P_last.copy()
        for i in self.ids:
            if i in self.out:
                P[i - 1] = 0.0
                continue
            m = got.get(i)
            if m is not None:
                if self.rx is None:
                    P[i - 1] = m["P_s"]
                    self.P_last[i - 1] = m["P_s"]
                self.used += 1
                self.streak[i] = 0
                if i in self.failsafe_set:
                    self.failsafe_set.discard(i)
                    self._event("responding", i, wall_s)
                continue
            self.misses += 1
            self.miss_by[i] += 1
            self.streak[i] += 1
            if self.streak[i] >= self.failsafe_after and i not in self.failsafe_set:
                self.failsafe_set.add(i)
                self._event(f"failsafe-{self.failsafe}", i, wall_s)
                self.warn("failsafe", f"agent {i}: {self.streak[i]} missed periods, failsafe "
                                      f"{self.failsafe} from step {self.k}")
            if i in self.failsafe_set and self.failsafe == "zero":
                P[i - 1] = 0.0
                self.P_last[i - 1] = 0.0        # held until the agent sends a new value
        return P

    def dead(self) -> list[int]:
        return [i for i in self.ids if i not in self.alive]

    def _recover(self, i: int, what: str, wall_s: float) -> None:
        self.failsafe_set.discard(i)
        self.streak[i] = 0
        self._event(what, i, wall_s)

    def _event(self, what: str, i: int, wall_s: float) -> None:
        k = max(self.k, 0)
        self.events.append({"event": what, "i": i, "k": k, "t": k * self.Ts_s,
                            "wall_s": round(wall_s, 6)})
