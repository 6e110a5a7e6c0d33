"""A dependency-free progress bar for long CLI work, drawn on stderr.

It redraws at most every ``min_interval`` seconds, so it costs nothing in a
tight loop, and prints a plain final line when stderr is not a terminal (CI
logs, pipes) instead of carriage-return animation.
"""

from __future__ import annotations

import sys
import time


class Progress:
    """Context manager: ``with Progress(total, "batch") as bar: bar.advance()``."""

    def __init__(self, total: int, label: str, *, stream=None, min_interval: float = 0.1,
                 enabled: bool = True):
        self.total = max(int(total), 0)
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        self.min_interval = min_interval
        self.enabled = enabled
        self.done = 0
        self.failed = 0
        self._start = 0.0
        self._last = 0.0
        self._tty = bool(getattr(self.stream, "isatty", lambda: False)())

    def __enter__(self) -> "Progress":
        self._start = self._last = time.monotonic()
        return self

    def advance(self, n: int = 1, *, failed: bool = False) -> None:
        self.done += n
        if failed:
            self.failed += n
        now = time.monotonic()
        if self.enabled and self._tty and (now - self._last >= self.min_interval or self.done >= self.total):
            self._last = now
            self.stream.write("\r" + self._line(now))
            self.stream.flush()

    def _line(self, now: float) -> str:
        elapsed = now - self._start
        width = 30
        frac = self.done / self.total if self.total else 1.0
        filled = int(round(width * min(frac, 1.0)))
        rate = self.done / elapsed if elapsed > 0 else 0.0
        remaining = (self.total - self.done) / rate if rate > 0 else float("nan")
        eta = f"{remaining:5.1f}s" if remaining == remaining else "  ?  "
        failed = f" {self.failed} failed" if self.failed else ""
        return (f"{self.label} [{'#' * filled}{'.' * (width - filled)}] "
                f"{self.done}/{self.total} {rate:6.1f}/s ETA {eta}{failed}")

    def __exit__(self, *exc) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        if self._tty:
            self.stream.write("\r" + self._line(now) + "\n")
        else:
            elapsed = now - self._start
            failed = f", {self.failed} failed" if self.failed else ""
            self.stream.write(f"{self.label}: {self.done}/{self.total} in {elapsed:.1f} s{failed}\n")
        self.stream.flush()
