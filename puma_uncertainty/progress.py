"""Progress of a long job (a suite step, a campaign): a tqdm bar on a terminal, plain lines otherwise."""
from __future__ import annotations

import sys
import threading
import time
from typing import Any

from tqdm import tqdm

__all__ = ["Progress"]


class Progress:
    """A step's progress: ``total(n)``, ``advance(k)``, ``note(**values)`` (e.g. the estimate).

    On a terminal (``bar`` and stderr a TTY) a tqdm bar at line ``position`` (steps running at once
    each keep a line of their own) with the trials done, their rate and the time left; otherwise
    plain lines on stderr, one per tenth of the work (and the last), with the same figures.
    """

    def __init__(self, name: str, bar: bool = True, position: int = 0, stream: Any = None) -> None:
        self.name = name
        self.stream = stream if stream is not None else sys.stderr
        self.bar = bool(bar) and bool(getattr(self.stream, "isatty", lambda: False)())
        self.position = position
        self._bar: Any = None
        self._lock = threading.Lock()
        self.done = 0
        self.n = 0
        self.unit = "trial"
        self.notes: dict[str, Any] = {}
        self._started = time.monotonic()
        self._first = 0   # work done before the first total() (a campaign started early)
        self._reported = 0   # tenths of the work said in plain lines

    def total(self, n: int, unit: str = "trial") -> None:
        """``n`` pieces of work (``unit``: what one is); the rate counts from the first call."""
        with self._lock:
            if self.n == 0:
                self._started, self._first = time.monotonic(), self.done
            self.n = int(n)
            self.unit = unit
            if not self.bar:
                return
            if self._bar is None:
                self._bar = tqdm(total=n, initial=self.done, desc=self.name, unit=unit, file=self.stream,
                                 leave=True, dynamic_ncols=True, position=self.position)
            else:
                self._bar.total = n
                self._bar.refresh()

    def advance(self, k: int = 1) -> None:
        with self._lock:
            self.done += k
            if self._bar is not None:
                self._bar.update(k)
            elif self.n > 0 and (tenth := min(10, 10 * self.done // self.n)) > self._reported:
                self._reported = tenth
                self._line()

    def note(self, **values: Any) -> None:
        with self._lock:
            self.notes.update(values)
            if self._bar is not None:
                self._bar.set_postfix({k: (f"{v:.4g}" if isinstance(v, float) else v) for k, v in self.notes.items()})

    def _line(self) -> None:
        elapsed = time.monotonic() - self._started
        rate = (self.done - self._first) / elapsed if elapsed > 0 else 0.0
        left = f"{(self.n - self.done) / rate:.0f} s" if rate > 0 else "? s"
        notes = "".join(f", {k} {v:.4g}" if isinstance(v, float) else f", {k} {v}" for k, v in self.notes.items())
        print(f"{self.name}: {self.done}/{self.n} {self.unit}s ({100 * self.done // max(self.n, 1)} %), "
              f"{rate:.3g}/s, {left} left{notes}", file=self.stream, flush=True)

    def close(self) -> None:
        with self._lock:
            if self._bar is not None:
                self._bar.close()
                self._bar = None
