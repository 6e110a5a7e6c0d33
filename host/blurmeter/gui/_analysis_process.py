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
import time
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool

__all__ = ["run", "warm_up", "shutdown", "in_process", "worker_pid", "wait_ready", "MODES",
           "MODE_WARNING"]

_lock = threading.Lock()
_pool: ProcessPoolExecutor | None = None
#: ``BM_GUI_ANALYSIS``: ``process`` (default) or ``thread``.
MODES = ("process", "thread")
_mode = os.environ.get("BM_GUI_ANALYSIS", "process").strip().lower() or "process"
#: Why the environment's choice was not taken (the window logs it), or None.
MODE_WARNING = (None if _mode in MODES else
                f"BM_GUI_ANALYSIS={_mode!r} is neither 'process' nor 'thread': analysing in worker processes")
_disabled = _mode == "thread"
#: Set by :func:`shutdown`: no pool is made after it (the application is ending).
_closed = False
#: The thread :func:`warm_up` started (joined by :func:`shutdown`).
_starter: threading.Thread | None = None
_starter_lock = threading.Lock()
#: Two: a frame's analysis need not wait behind the next shot's render.
WORKERS = 2


#: What the workers run, imported before the first job.
_PRELOAD = ("blurmeter.camera.sim", "blurmeter.gui.presenters.analysis")
_ready = threading.Event()  # every worker has started and answered
_answers: list = []
_answers_lock = threading.Lock()  # not _lock: a callback may run inside _get_pool


def _init_child() -> None:
    # Not niced: on a shared machine a niced process waits behind every other load (the
    # capture -> overlay median went from ~0.2 s to 0.56 s at load 7 on 2 cores).
    import importlib

    for name in _PRELOAD:
        importlib.import_module(name)


def _answered(future) -> None:
    with _answers_lock:
        _answers.append(future)
        if len(_answers) >= WORKERS:
            _ready.set()


def _get_pool(wait: bool = True) -> ProcessPoolExecutor | None:
    """The pool, made on first use; ``wait=False``: None while another thread is making it."""
    global _pool, _disabled
    if not _lock.acquire(blocking=wait):
        return None
    try:
        if _pool is None and not _disabled and not _closed:
            try:
                # forkserver/spawn: never fork a process that runs Qt and driver threads.
                forkserver = "forkserver" in multiprocessing.get_all_start_methods()
                ctx = multiprocessing.get_context("forkserver" if forkserver else "spawn")
                if forkserver:
                    # The server (no Qt application, no threads) imports once; the workers fork
                    # from it with everything loaded instead of importing it each.
                    ctx.set_forkserver_preload(list(_PRELOAD))
                _ready.clear()
                _pool = ProcessPoolExecutor(max_workers=WORKERS, mp_context=ctx, initializer=_init_child)
                atexit.register(_shutdown)
                for _ in range(WORKERS):  # start them now; ready once every one has answered
                    _pool.submit(_noop).add_done_callback(_answered)
            except (OSError, EOFError, ValueError, ImportError, RuntimeError):
                # RuntimeError: the interpreter began to end meanwhile (a window closed within
                # a second of opening, before :func:`shutdown` existed to wait for this).
                _disabled = True
        return _pool
    finally:
        _lock.release()


def _shutdown() -> None:
    """The last resort, at exit, for a process that never called :func:`shutdown`."""
    global _pool
    with _lock:
        pool, _pool = _pool, None
    if pool is not None:
        pool.shutdown(wait=False, cancel_futures=True)


def shutdown(timeout_s: float = 30.0) -> bool:
    """End the worker processes now, while the interpreter still runs normally; call it once
    the last window has closed. Returns False when they could not all be ended in time.

    Left to the interpreter's exit, the pool could be still starting (:func:`warm_up`'s
    thread waits seconds for the fork server when the window closes a moment after opening,
    as every ``--screenshot`` run does) while ``concurrent.futures`` joins its threads and
    ``multiprocessing`` joins its children: it raised "cannot schedule new futures after
    interpreter shutdown" from the starting thread, and a CI run hung there for 300 s. So:
    no new pool from here on, the starting thread is waited for, pending jobs are
    cancelled, every worker is joined, and one that does not end in time is terminated.
    """
    global _pool, _closed
    _closed = True
    deadline = time.monotonic() + timeout_s
    starter = _starter
    if starter is not None and starter.is_alive():
        starter.join(max(0.0, deadline - time.monotonic()))
    if not _lock.acquire(timeout=max(0.1, deadline - time.monotonic())):
        return False  # the starting thread is stuck inside the pool's start: nothing to end yet
    try:
        pool, _pool = _pool, None
    finally:
        _lock.release()
    if pool is None:
        return True
    # The executor's own list (private, but the only record of its processes): after
    # shutdown(wait=False) nothing else names them.
    workers = list(getattr(pool, "_processes", {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in workers:
        proc.join(max(0.0, deadline - time.monotonic()))
    stuck = [proc for proc in workers if proc.is_alive()]
    for proc in stuck:
        proc.terminate()
        proc.join(5.0)
    pool.shutdown(wait=True)  # the manager thread ends once its processes have
    return not stuck


def in_process() -> bool:
    """True when analyses run in the worker process."""
    return _get_pool() is not None


def warm_up() -> None:
    """Start the processes now (imports paid before the first frame), in a thread: starting
    them takes seconds on a loaded machine (the server imports the workers' modules first),
    which the caller, the GUI thread, must not wait for."""
    global _starter
    with _starter_lock:  # two windows painting at once start one thread
        if _disabled or _closed or _pool is not None or (_starter is not None and _starter.is_alive()):
            return
        _starter = threading.Thread(target=_get_pool, name="analysis-start", daemon=True)
        _starter.start()


def wait_ready(timeout: float | None = None) -> bool:
    """Wait until the worker processes have started (False: not within ``timeout`` seconds, or
    there are none)."""
    return _get_pool() is not None and _ready.wait(timeout)


def _noop() -> None:
    return None


def worker_pid() -> int:
    """The process id the next call would run in (this process's without a worker)."""
    return run(os.getpid)


def run(fn, *args):
    """``fn(*args)`` in a worker process (fn: a module-level function, args picklable); in this
    thread when there is none, or while they are still starting (the first frames of a window
    opened a moment ago are not held up by it). Blocks the calling worker thread, not the GUI."""
    global _pool
    pool = _get_pool(wait=False)
    if pool is None or not _ready.is_set():
        return fn(*args)
    try:
        return pool.submit(fn, *args).result()
    except BrokenProcessPool:  # the process died (killed, out of memory): start another next time
        with _lock:
            _pool = None
        with _answers_lock:
            _answers.clear()
        return fn(*args)
