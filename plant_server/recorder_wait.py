"""What a lockstep plant started with ``--wait-recorder`` knows and does about the run's recorder
(:class:`RecorderWait`): whether one is there (its liveliness token), the newest step it
acknowledged as written (``recorder/ack``), and the waits: a step waits while no recorder is
there (one died and the launcher starts another) and while the plant is more than
``RECORDER_WINDOW`` steps ahead of the last ack (a stalled recorder: SIGSTOP, a slow disk), so
the log loses only what was in flight, never the run's middle. After ``RECORDER_WAIT_S`` the run
goes on without waiting again (said, and in the summary). Real time cannot wait: there the
launcher counts the steps the log lacks."""
from __future__ import annotations

import time

RECORDER_WAIT_S = 30.0           # how long a step waits for a recorder (to come back, to ack)
RECORDER_WINDOW = 30             # steps the plant may run ahead of the recorder's newest ack
                                 # (the recorder flushes and acks every 10 steps)


class RecorderWait:
    def __init__(self, Ts_s: float, warn, get_item, handle, stop):
        self.Ts_s, self.warn, self._get, self._handle, self.stop = Ts_s, warn, get_item, handle, stop
        self.alive = False
        self.acked = -1                 # the newest step the recorder says it has written
        self.pauses: list[dict] = []    # steps that waited for a new recorder
        self.ack_waits: list[dict] = []  # steps that waited for the recorder's ack
        self._ack_given_up = False

    def presence(self, up: bool, k: int) -> None:
        """The recorder's token appeared (``up``) or went, the plant at step ``k``."""
        if up and not self.alive:       # a new recorder: it logs from the next step on
            self.acked = max(self.acked, k - 1)
        self.alive = up

    def ack(self, k: int) -> None:
        self.acked = max(self.acked, k)

    def _until(self, done, limit_s: float) -> float:
        t0 = time.monotonic()
        while not done() and not self.stop and time.monotonic() - t0 < limit_s:
            item = self._get(0.05)
            if item is not None:
                self._handle(item)
        return round(time.monotonic() - t0, 3)

    def before_step(self, k: int) -> None:
        """Lockstep: wait for a recorder to be there, then for its ack of step k - WINDOW."""
        self._wait_present(k)
        if self._ack_given_up or k - self.acked <= RECORDER_WINDOW:
            return
        t0 = time.monotonic()
        while k - self.acked > RECORDER_WINDOW and not self.stop \
                and time.monotonic() - t0 < RECORDER_WAIT_S:
            if not self.alive:          # it went away meanwhile: wait for the new one
                self._wait_present(k)
                if not self.alive:
                    break
            self._until(lambda: k - self.acked <= RECORDER_WINDOW or not self.alive,
                        RECORDER_WAIT_S - (time.monotonic() - t0))
        ok = k - self.acked <= RECORDER_WINDOW
        self.ack_waits.append({"k": k, "t": round(k * self.Ts_s, 6),
                               "wall_s": round(time.monotonic() - t0, 3), "acked": self.acked,
                               "resumed": ok})
        if not ok and not self.stop:
            self._ack_given_up = True
            self.warn("no-ack", f"the recorder acknowledged no step for {RECORDER_WAIT_S:g} s "
                                f"at step {k} (newest {self.acked}): going on without waiting "
                                f"for it")

    def _wait_present(self, k: int) -> None:
        if self.alive or (self.pauses and not self.pauses[-1]["resumed"]):
            return
        wall = self._until(lambda: self.alive, RECORDER_WAIT_S)
        self.pauses.append({"k": k, "t": round(k * self.Ts_s, 6), "wall_s": wall,
                            "resumed": self.alive})
        if not self.alive and not self.stop:
            self.warn("no-recorder", f"no recorder for {RECORDER_WAIT_S:g} s at step {k}: "
                                     f"going on without one")
