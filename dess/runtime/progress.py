"""Progress on stderr: one line rewritten in place on a terminal (tqdm), plain lines otherwise.

A log file or a pipe gets whole lines, never a carriage return: the first update, then at most
one line per ``interval_s``, and the last state on :meth:`Progress.close`. So a log of an
hour-long sweep holds a few lines per minute, not one per run.
"""
from __future__ import annotations

import sys
import time

INTERVAL_S = 2.0        # plain-line mode: at most one line per this many seconds


def _isatty(stream) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


class Progress:
    """``update(n, text)`` as work goes, ``close()`` at the end (idempotent)."""

    def __init__(self, label: str, total: int | None = None, stream=None, interval_s: float = INTERVAL_S,
                 enabled: bool = True):
        self.label, self.total, self.interval_s = label, total, interval_s
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = enabled
        self.tty = enabled and _isatty(self.stream)
        self._bar = None
        self._t_last: float | None = None
        self._pending: str | None = None     # plain mode: the latest line not written yet
        self._closed = False
        if self.tty:
            from tqdm import tqdm
            fmt = ("{desc}  {n_fmt}/{total_fmt} |{bar}| [{elapsed}<{remaining}]" if total
                   else "{desc}  [{elapsed}]")
            self._bar = tqdm(total=total, desc=label, file=self.stream, bar_format=fmt, mininterval=0.1,
                             dynamic_ncols=True, leave=True)

    def _line(self, n, text: str) -> str:
        count = "" if n is None else (f"{n}/{self.total}" if self.total else f"{n}")
        return f"{self.label}: " + "  ".join(x for x in (count, text) if x)

    def update(self, n: int | None = None, text: str = "") -> None:
        """Progress is at ``n`` (of ``total``), described by ``text``."""
        if not self.enabled or self._closed:
            return
        if self._bar is not None:
            self._bar.set_description_str(f"{self.label}: {text}" if text else self.label, refresh=False)
            if n is not None and n != self._bar.n:
                self._bar.update(n - self._bar.n)
            else:
                self._bar.refresh()
            return
        line = self._line(n, text)
        now = time.monotonic()
        if self._t_last is None or now - self._t_last >= self.interval_s:
            self._write(line)
            self._t_last = now
        else:
            self._pending = line

    def note(self, msg: str) -> None:
        """A line of its own that does not break the progress line."""
        if self._bar is not None:
            self._bar.write(msg, file=self.stream)
        else:
            self.stream.write(msg + "\n")
            self.stream.flush()

    def _write(self, line: str) -> None:
        self.stream.write(line + "\n")
        self.stream.flush()
        self._pending = None

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        if self._bar is not None:
            self._bar.close()
        elif self._pending is not None:
            self._write(self._pending)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
