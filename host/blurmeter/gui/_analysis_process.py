"""The window's heavy work runs in worker *processes*, not in the GUI process's threads.

A frame's analysis (MAPE-ROPE-MAQ, the estimator, the overlay) and the simulated camera's
render are numpy and Python work that holds the interpreter lock for tens of milliseconds at a
time; in a thread of the GUI process they share that lock with the event loop, and on a
loaded 2-core machine a worker thread preempted while it holds the lock stalls the event loop
until it runs again (the session timer came 100+ ms late, bench/gui_latency.py). In a process
of its own the work holds another interpreter's lock: the calling worker thread only waits on
a pipe. What crosses the pipe is small: a file path rather than the decoded frame, and back
only the display copy of the frame (:func:`blurmeter.gui.presenters.analysis.analyse_frame`).

Default since the GUI thread's own cost was cut (bench/gui_latency.py --profile; figures in
docs/performance.md); ``BM_GUI_ANALYSIS=thread`` runs the same calls in the calling thread, as
does any platform where processes cannot be made. The processes serve every window of the
application (started once, warmed up at the first window, ended at exit).

:func:`run` is the one call the presenters (and the cameras' :attr:`~blurmeter.camera.base.Camera.offload`)
make; ``fn`` must be a module-level function (today
:func:`blurmeter.gui.presenters.analysis.analyse_frame` and the sim camera's render), so
changing the measurement means changing that function, not this plumbing.
"""

from __future__ import annotations

import atexit
import multiprocessing
import os
import threading
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool

__all__ = ["run", "warm_up", "in_process", "worker_pid", "MODES", "MODE_WARNING"]

_lock = threading.Lock()
_pool: ProcessPoolExecutor | None = None
#: ``BM_GUI_ANALYSIS``: ``process`` (default) or ``thread``.
MODES = ("process", "thread")
_mode = os.environ.get("BM_GUI_ANALYSIS", "process").strip().lower() or "process"
#: Why the environment's choice was not taken (the window logs it), or None.
MODE_WARNING = (None if _mode in MODES else
                f"BM_GUI_ANALYSIS={_mode!r} is neither 'process' nor 'thread': analysing in worker processes")
_disabled = _mode == "thread"
#: Two: a frame's analysis need not wait behind the next shot's render.
WORKERS = 2


def _init_child() -> None:
    # Not niced: on a shared machine a niced process waits behind every other load (the
    # capture -> overlay median went from ~0.2 s to 0.56 s at load 7 on 2 cores).
    from ..camera import sim  # noqa: F401 - imports paid once, at warm-up
    from .presenters import analysis  # noqa: F401


def _get_pool() -> ProcessPoolExecutor | None:
    global _pool, _disabled
    with _lock:
        if _pool is None and not _disabled:
            try:
                # forkserver/spawn: never fork a process that runs Qt and driver threads.
                ctx = multiprocessing.get_context("forkserver" if "forkserver" in
                                                  multiprocessing.get_all_start_methods() else "spawn")
                _pool = ProcessPoolExecutor(max_workers=WORKERS, mp_context=ctx, initializer=_init_child)
                atexit.register(_shutdown)
            except (OSError, ValueError, ImportError):
                _disabled = True
        return _pool


def _shutdown() -> None:
    global _pool
    with _lock:
        pool, _pool = _pool, None
    if pool is not None:
        pool.shutdown(wait=False, cancel_futures=True)


def in_process() -> bool:
    """True when analyses run in the worker process."""
    return _get_pool() is not None


def warm_up() -> None:
    """Start the processes now (imports paid before the first frame), without waiting for them."""
    pool = _get_pool()
    if pool is not None:
        for _ in range(WORKERS):
            pool.submit(_noop)


def _noop() -> None:
    return None


def worker_pid() -> int:
    """The process id the next call would run in (this process's without a worker)."""
    return run(os.getpid)


def run(fn, *args):
    """``fn(*args)`` in the analysis process (fn: a module-level function, args picklable);
    in this thread when there is no process. Blocks the calling worker thread, not the GUI."""
    global _pool
    pool = _get_pool()
    if pool is None:
        return fn(*args)
    try:
        return pool.submit(fn, *args).result()
    except BrokenProcessPool:  # the process died (killed, out of memory): start another next time
        with _lock:
            _pool = None
        return fn(*args)
