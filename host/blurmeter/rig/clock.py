"""The rig's timebase as the driver sees it.

A driver never waits on the wall clock directly: it asks the port's clock, so a simulated rig
(``sim://``), whose time may run 50× faster than real time or as fast as the CPU allows, keeps
every timeout, heartbeat and ``wait_stable`` on *its* time. A clock has three methods:

``now()``                       seconds on the rig's timebase
``wait_until(predicate, timeout_s, drives=True)``  block until ``predicate()`` is true (→ True)
                                or ``timeout_s`` of rig time passed (→ False); ``timeout_s=None``
                                waits for ever; ``drives=False`` marks a background wait (a
                                heartbeat) that does not by itself make simulated time pass
``notify()``                    wake waiters so they re-check their predicates (call it after
                                changing what a predicate looks at)

Real ports use :class:`WallClock`; the simulated rig provides its own lock-step clock
(:class:`blurmeter.rig.sim.clock.SimClock`) through the port's ``rig_clock`` attribute.
"""

from __future__ import annotations

import threading
import time
from typing import Callable

__all__ = ["WallClock"]


class WallClock:
    """``time.monotonic()``; waits wake on :meth:`notify` or every 50 ms to re-check."""

    def __init__(self):
        self._cond = threading.Condition()

    def now(self) -> float:
        return time.monotonic()

    def wait_until(self, predicate: Callable[[], bool], timeout_s: float | None,
                   drives: bool = True) -> bool:
        end = None if timeout_s is None else time.monotonic() + timeout_s
        with self._cond:
            while True:
                if predicate():
                    return True
                left = None if end is None else end - time.monotonic()
                if left is not None and left <= 0:
                    return False
                self._cond.wait(0.05 if left is None else min(0.05, left))

    def notify(self) -> None:
        with self._cond:
            self._cond.notify_all()
