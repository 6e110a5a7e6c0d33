"""Worker threads: everything that can block (rig I/O, capture, analysis, sessions) runs here.

The window only presents. Work goes to a :class:`JobThread` — one QThread per kind of
work, running callables in submission order — and results come back through Qt signals,
which Qt delivers on the GUI thread. A job submitted with ``coalesce=True`` replaces any
pending job with the same tag, so a burst of option changes re-analyses the frame once,
with the latest options, instead of queueing a backlog.

:meth:`JobThread.shutdown` drops pending jobs, lets the running one finish and joins the
thread, so closing the window never destroys a running QThread.
"""

from __future__ import annotations

import os
import threading
import traceback
from collections import deque
from typing import Any, Callable

from PySide6.QtCore import QThread, Signal

__all__ = ["JobThread", "CallbackThread", "WORKER_NICENESS"]

#: Workers run this much "nicer" than the GUI thread (Linux, per thread), so on a busy
#: machine the scheduler serves the event loop first and the window stays responsive;
#: the work itself still gets most of the CPU the GUI does not need.
WORKER_NICENESS = 5


def _be_nice() -> None:
    try:
        tid = threading.get_native_id()
        os.setpriority(os.PRIO_PROCESS, tid, os.getpriority(os.PRIO_PROCESS, tid) + WORKER_NICENESS)
    except (AttributeError, OSError):  # not Linux, or not permitted: priorities stay equal
        pass


class JobThread(QThread):
    """Run submitted callables one at a time, in order, off the GUI thread.

    Signals
    -------
    done(tag, result)
        A job returned ``result``.
    failed(tag, exception)
        A job raised; the exception object is passed (its ``str`` is the message).
    """

    done = Signal(str, object)
    failed = Signal(str, object)

    def __init__(self, name: str, parent=None):
        super().__init__(parent)
        self.setObjectName(name)
        self._jobs: deque = deque()
        self._cv = threading.Condition()
        self._closing = False
        self._busy = False

    def submit(self, tag: str, fn: Callable[..., Any], *args, coalesce: bool = False, **kwargs) -> bool:
        """Queue ``fn(*args, **kwargs)``; returns False when the thread is shutting down."""
        with self._cv:
            if self._closing:
                return False
            if coalesce:
                self._jobs = deque(j for j in self._jobs if j[0] != tag)
            self._jobs.append((tag, fn, args, kwargs))
            self._cv.notify()
        if not self.isRunning():
            self.start()
        return True

    def pending(self) -> int:
        """Jobs queued or running."""
        with self._cv:
            return len(self._jobs) + (1 if self._busy else 0)

    def run(self) -> None:  # noqa: D401 - QThread entry point
        _be_nice()
        while True:
            with self._cv:
                while not self._jobs and not self._closing:
                    self._cv.wait()
                if self._closing:
                    return
                tag, fn, args, kwargs = self._jobs.popleft()
                self._busy = True
            try:
                result = fn(*args, **kwargs)
            except Exception as exc:  # reported to the UI, never swallowed
                exc.gui_traceback = traceback.format_exc()
                self.failed.emit(tag, exc)
            else:
                self.done.emit(tag, result)
            finally:
                with self._cv:
                    self._busy = False

    def shutdown(self, timeout_ms: int = 60000) -> bool:
        """Drop pending jobs, wait for the running one, join the thread. Idempotent.

        Every blocking call a job makes has its own timeout (rig requests 2 s, a connect 10 s,
        a capture 10 s), so the generous default only matters for a stuck device; returning
        while the thread still runs would let Qt destroy a running QThread."""
        with self._cv:
            self._closing = True
            self._jobs.clear()
            self._cv.notify_all()
        if self.isRunning():
            return bool(self.wait(timeout_ms))
        return True


class CallbackThread(QThread):
    """Run one long blocking call (e.g. ``Session.run``) and report how it ended.

    Signals
    -------
    ended(result)
        The call returned.
    crashed(exception)
        The call raised.
    """

    ended = Signal(object)
    crashed = Signal(object)

    def __init__(self, name: str, fn: Callable[[], Any], parent=None):
        super().__init__(parent)
        self.setObjectName(name)
        self._fn = fn

    def run(self) -> None:
        _be_nice()
        try:
            result = self._fn()
        except Exception as exc:
            exc.gui_traceback = traceback.format_exc()
            self.crashed.emit(exc)
        else:
            self.ended.emit(result)
