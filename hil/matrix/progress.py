"""Progress of a matrix: a tqdm bar with a time estimate on a terminal, plain lines
(`matrix: 120/600 runs, 1m20s elapsed, ~5m20s left`) otherwise, on stderr."""

from __future__ import annotations

import sys
import time
from typing import TextIO


def _clock(seconds: float) -> str:
    s = int(round(seconds))
    if s >= 3600:
        return f"{s // 3600}h{s % 3600 // 60:02d}m"
    return f"{s // 60}m{s % 60:02d}s" if s >= 60 else f"{s}s"


class Progress:
    """Counts finished runs out of `total`. Plain lines every `every_s` seconds (and
    at the end) when `stream` is not a terminal."""

    def __init__(
        self, total: int, label: str, stream: TextIO | None = None, every_s: float = 10.0
    ) -> None:
        self.total = total
        self.label = label
        self.stream = stream or sys.stderr
        self.every_s = every_s
        self.done = 0
        self.t0 = time.monotonic()
        self._last = self.t0
        self._bar = None
        if self.stream.isatty():
            from tqdm import tqdm

            self._bar = tqdm(total=total, desc=label, unit="run", file=self.stream)

    def update(self, n: int = 1) -> None:
        self.done += n
        if self._bar is not None:
            self._bar.update(n)
            return
        now = time.monotonic()
        if now - self._last >= self.every_s or self.done == self.total:
            self._last = now
            self.stream.write(self.line(now) + "\n")
            self.stream.flush()

    def line(self, now: float) -> str:
        elapsed = now - self.t0
        text = f"{self.label}: {self.done}/{self.total} runs, {_clock(elapsed)} elapsed"
        if 0 < self.done < self.total:
            text += f", ~{_clock(elapsed / self.done * (self.total - self.done))} left"
        return text

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
