"""The window's analysis can run in a worker *process*, not only a worker thread (opt-in).

A frame's analysis (MAPE-ROPE-MAQ, the estimator, the overlay) is numpy and Python work that
holds the interpreter lock for tens of milliseconds at a time; in a thread it shares that lock
with the event loop, so on a busy 2-core machine the session timer came up to 100+ ms late
(bench/gui_latency.py). In a process of its own it holds another interpreter's lock: the GUI
thread only waits on a pipe. One process serves every window of the application (started once,
warmed up at the first window, ended at exit); where processes cannot be made, the work runs
in the calling thread as before.

:func:`run` is the one call the presenters make; what it runs is the module-level function
named there (today :func:`blurmeter.gui.presenters.analysis.analyse_frame`), so changing the
measurement means changing that function, not this plumbing.
"""

from __future__ import annotations

import atexit
import multiprocessing
import os
import threading
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool

__all__ = ["run", "warm_up", "in_process"]

_lock = threading.Lock()
_pool: ProcessPoolExecutor | None = None
# Opt-in for now (BM_GUI_ANALYSIS=process): at load 7-10 on 2 cores with a CPU hog it did not
# beat the thread (bench/gui_latency.py --hog: p99 165 vs 122 ms, capture -> overlay median 591
# vs 534 ms; neither meets the targets), so the default stays the measured thread path.
_disabled = os.environ.get("BM_GUI_ANALYSIS", "thread") != "process"


def _init_child() -> None:
    # Not niced: on a shared machine a niced process waits behind every other load (the
    # capture -> overlay median went from ~0.2 s to 0.56 s at load 7 on 2 cores).
    from .presenters import analysis  # noqa: F401 - imports paid once, at warm-up


def _get_pool() -> ProcessPoolExecutor | None:
    global _pool, _disabled
    with _lock:
        if _pool is None and not _disabled:
            try:
                # forkserver/spawn: never fork a process that runs Qt and driver threads.
                ctx = multiprocessing.get_context("forkserver" if "forkserver" in
                                                  multiprocessing.get_all_start_methods() else "spawn")
                _pool = ProcessPoolExecutor(max_workers=1, mp_context=ctx, initializer=_init_child)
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
    """Start the process now (imports paid before the first frame), without waiting for it."""
    pool = _get_pool()
    if pool is not None:
        pool.submit(_noop)


def _noop() -> None:
    return None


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
