"""A fixed-size ring buffer of rig telemetry, written by the driver's reader thread.

``sim://?speedup=max`` delivers telemetry far faster than real time (hundreds of lines a
second), so the plot must not rebuild arrays from message objects on every tick: samples go
straight into preallocated numpy columns, and :meth:`TelemetryBuffer.window` returns the
last N seconds (rig time), thinned to at most ``max_points`` for drawing.
"""

from __future__ import annotations

import threading

import numpy as np

__all__ = ["TelemetryBuffer"]


class TelemetryBuffer:
    """Columns t (s, rig clock), target (m/s), measured (m/s), duty; oldest dropped first."""

    def __init__(self, capacity: int = 20000):
        self._data = np.zeros((4, capacity))
        self._n = 0  # samples ever appended
        self._lock = threading.Lock()
        self.version = 0  # bumps on every change, so a plot can skip redrawing

    def append(self, t_s: float, target: float, measured: float, duty: float) -> None:
        with self._lock:
            if self._n and t_s < self._data[0, (self._n - 1) % self._data.shape[1]]:
                self._n = 0  # the board restarted its clock (reset, replug): a new time axis
            self._data[:, self._n % self._data.shape[1]] = (t_s, target, measured, duty)
            self._n += 1
            self.version += 1

    def clear(self) -> None:
        with self._lock:
            self._n = 0
            self.version += 1

    def __len__(self) -> int:
        return min(self._n, self._data.shape[1])

    def columns(self) -> np.ndarray:
        """All samples held, oldest first: array of shape (4, n)."""
        with self._lock:
            cap = self._data.shape[1]
            if self._n <= cap:
                return self._data[:, :self._n].copy()
            i = self._n % cap
            return np.concatenate([self._data[:, i:], self._data[:, :i]], axis=1)

    def window(self, seconds: float, max_points: int = 1500) -> np.ndarray:
        """The samples of the last ``seconds`` of rig time, at most ``max_points`` of them
        (evenly thinned, the newest sample always kept)."""
        cols = self.columns()
        if cols.shape[1] == 0:
            return cols
        start = int(np.searchsorted(cols[0], cols[0, -1] - seconds, side="left"))
        cols = cols[:, start:]
        n = cols.shape[1]
        if n > max_points:
            idx = np.unique(np.linspace(0, n - 1, max_points).round().astype(int))
            cols = cols[:, idx]
        return cols
