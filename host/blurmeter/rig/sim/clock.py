"""Lock-step clock of the simulated rig: simulated time never outruns the host.

``speedup=N`` paces simulated time at N× the wall clock; ``speedup=max`` (``speedup=None`` here)
runs as fast as the CPU allows, but only while a host thread *waits for the rig*: a request
waiting for its reply, ``wait_stable``, ``sleep``, a plain ``read()`` of the port. While the host
computes (analyses an image, say), simulated time stands still. Background waiters that only
keep the link alive (the driver's reader and heartbeat) register with ``drives=False``: they do
not make time pass on their own. In both modes time stops at the earliest deadline of any waiter
(the heartbeat's next PING, a request timeout) until that thread has woken, and while a waiter's
condition is met but it has not run yet. So the board's host-silence watchdog only fires when the
host really is silent *in simulated time*, however loaded the machine is.
"""

from __future__ import annotations

import itertools
import math
import threading
import time
from typing import Callable

__all__ = ["SimClock"]

_US = 1_000_000


class SimClock:
    def __init__(self, speedup: float | None, start_us: int = 1_000_000):
        self.cond = threading.Condition()
        self.speedup = speedup
        self.t_us = start_us
        self._start_us = start_us
        self._waiters: dict[int, tuple[Callable[[], bool], int | None, bool]] = {}
        self._ids = itertools.count()
        self.failure: str | None = None  # the simulation loop died: waits end at once
        # Threads that keep pace (the driver's heartbeat): between two of their waits time is
        # held where their last wait ended, so it can never run past their next beat unseen,
        # however long the thread waits for the CPU.
        self._pacers: set[int] = set()
        self._holds: dict[int, int] = {}
        self._anchor()

    # ---- host side --------------------------------------------------------------------------
    def now(self) -> float:
        return self.t_us / _US

    def elapsed(self) -> float:
        """Simulated seconds since the simulation started."""
        return (self.t_us - self._start_us) / _US

    def wait_until(self, predicate: Callable[[], bool], timeout_s: float | None,
                   drives: bool = True) -> bool:
        me = threading.get_ident()
        with self.cond:
            self._holds.pop(me, None)
            # Rounded up: a positive timeout always lets at least a microsecond pass.
            deadline = None if timeout_s is None else self.t_us + max(0, math.ceil(timeout_s * _US))
            token = next(self._ids)
            self._waiters[token] = (predicate, deadline, drives)
            self.cond.notify_all()
            try:
                while True:
                    if predicate():
                        return True
                    if (deadline is not None and self.t_us >= deadline) or self.failure:
                        return False
                    self.cond.wait(0.05)
            finally:
                del self._waiters[token]
                if me in self._pacers:
                    self._holds[me] = self.t_us
                self.cond.notify_all()

    def sleep(self, seconds: float) -> None:
        self.wait_until(lambda: False, seconds)

    def notify(self) -> None:
        with self.cond:
            self.cond.notify_all()

    def keep_pace(self, on: bool = True) -> None:
        """The calling thread keeps pace with the rig (see ``_pacers``); ``on=False`` ends it."""
        me = threading.get_ident()
        with self.cond:
            if on:
                self._pacers.add(me)
            else:
                self._pacers.discard(me)
                self._holds.pop(me, None)
            self.cond.notify_all()

    # ---- simulation side (called with self.cond held) ----------------------------------------
    def fail(self, why: str) -> None:
        self.failure = why
        self.cond.notify_all()

    def _anchor(self) -> None:
        self._anchor_us = self.t_us
        self._anchor_wall = time.monotonic()

    def blocked(self) -> bool:
        """A waiter is due to wake (condition met or deadline reached) but has not run yet, or a
        pacing thread is between two waits."""
        if self._holds:
            return True
        for pred, deadline, _drives in self._waiters.values():
            if (deadline is not None and self.t_us >= deadline) or pred():
                return True
        return False

    def target_us(self, chunk_us: int) -> int | None:
        """How far the simulation may advance now, or None to wait."""
        if self.blocked():
            return None
        limit = self.t_us + chunk_us
        driven = False
        for _pred, deadline, drives in self._waiters.values():
            driven = driven or drives
            if deadline is not None:
                limit = min(limit, deadline)
        if self.speedup is None:
            if not driven:
                return None
        else:
            paced = self._anchor_us + int((time.monotonic() - self._anchor_wall) * self.speedup * _US)
            if paced > self.t_us + max(40 * chunk_us, int(0.02 * self.speedup * _US)):
                # Fell behind (a loaded machine, a slow host thread): drop the lost time rather
                # than burst through it.
                self._anchor()
                paced = self.t_us
            limit = min(limit, paced)
        return limit if limit > self.t_us else None
