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

__all__ = ["run", "warm_up", "in_process", "worker_pid", "wait_ready", "MODES", "MODE_WARNING"]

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
        if _pool is None and not _disabled:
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
            except (OSError, ValueError, ImportError):
                _disabled = True
        return _pool
    finally:
        _lock.release()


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
    """Start the processes now (imports paid before the first frame), in a thread: starting
    them takes seconds on a loaded machine (the server imports the workers' modules first),
    which the caller, the GUI thread, must not wait for."""
    if not _disabled and _pool is None:
        threading.Thread(target=_get_pool, name="analysis-start", daemon=True).start()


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
