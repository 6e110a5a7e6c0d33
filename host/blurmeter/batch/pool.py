"""The batch's worker pool: every image read and measured in a worker, records in input order.

A task is a file path and its velocity (never the image); a worker reads and measures each
image once (the pipeline, the marker finder, the contrast and the clutter all run inside
``measure``) and sends back small records. The parent only collects them: the verdicts that
need the whole batch are made once every record is in (:mod:`.verdicts`).
"""

from __future__ import annotations

import multiprocessing
import os
import time
from concurrent.futures import ProcessPoolExecutor
from typing import Iterable, Iterator

from .measure import estimator_instances, estimator_specs, measure_file
from .records import ImageRecord
from .reference import attach_references
from .timing import BatchTiming

__all__ = ["run_batch", "run_batch_multi"]

# The worker's options and estimators are set once per process rather than pickled per image.
_WORKER_OPTIONS = None
_WORKER_ESTIMATORS: tuple = ()

#: Most images a worker takes at a time: few enough that the two workers finish together
#: (the tail is at most one chunk), enough that the queue costs nothing per image.
MAX_CHUNK = 4


def _init_worker(options_dict: dict, estimators=("maq",)) -> None:
    global _WORKER_OPTIONS, _WORKER_ESTIMATORS
    import cv2

    from ..pipeline import PipelineOptions

    # One thread per process: the pool already uses every core, and OpenCV's own pool or a
    # BLAS one would only fight the other workers for them.
    cv2.setNumThreads(1)
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    _WORKER_OPTIONS = PipelineOptions.from_dict(options_dict)
    _WORKER_ESTIMATORS = estimator_instances(estimators, _WORKER_OPTIONS)


def _analyze_task(task: tuple[str, float]) -> tuple[float, list[ImageRecord]]:
    started = time.monotonic()
    return started, measure_file(task[0], task[1], _WORKER_OPTIONS, _WORKER_ESTIMATORS)


def _worker_context():
    # Fork is the cheapest start (the children inherit the imported pipeline), but a
    # child forked while OpenCV's thread pool exists inherits the pool's state without
    # its threads and deadlocks on its first parallel call. Shrinking the parent's pool
    # to one thread first joins those threads, so the fork is clean; the children then
    # run single-threaded, which is what a process pool wants anyway.
    import cv2
    # Imported on first use by the analysis, so before the fork, once, rather than in every
    # worker (~0.1 s each): np.unique asks numpy.ma whether its array is masked.
    import numpy.ma  # noqa: F401

    previous = cv2.getNumThreads()
    cv2.setNumThreads(1)
    if "fork" not in multiprocessing.get_all_start_methods():
        return multiprocessing.get_context("spawn"), previous
    return multiprocessing.get_context("fork"), previous


def chunk_size(tasks: int, workers: int) -> int:
    """Images per task message for ``tasks`` images over ``workers`` processes."""
    return max(1, min(MAX_CHUNK, tasks // (workers * 4)))


def run_batch(items: Iterable, options, *, workers: int = 1, estimator="maq",
              timing: BatchTiming | None = None) -> Iterator[ImageRecord]:
    """Analyse dataset items with one estimator (default the MAQ pipeline), records in input order.

    ``estimator``: a name, a spec or a ``(name, params)`` pair (see :func:`run_batch_multi`)."""
    for records in run_batch_multi(items, options, workers=workers, estimators=(estimator,),
                                   timing=timing):
        yield records[0]


def run_batch_multi(items: Iterable, options, *, workers: int = 1, estimators=("maq",),
                    timing: BatchTiming | None = None) -> Iterator[list[ImageRecord]]:
    """Analyse dataset items, yielding per item one record per estimator, in input order.

    Parameters
    ----------
    items : iterable of DatasetItem
        Anything with ``.path`` and ``.velocity``.
    options : PipelineOptions
        Resolved pipeline options, used for every image.
    workers : int
        Worker processes; 1 analyses in this process (no pool start-up cost).
    estimators : sequence of str or (str, dict)
        Registry names, specs (``"blur-length:exposure_s=0.01"``) or ``(name, params)``
        pairs (``blurmeter.estimators``); each image is read once. The worker
        processes measure with the same parameters.
    timing : BatchTiming, optional
        Filled in as images are read and records arrive (start-up and analysis spans).

    Yields
    ------
    list of ImageRecord
    """
    estimators = estimator_specs(estimators)
    instances = estimator_instances(estimators, options)   # an unknown name or bad parameter fails here
    items = list(items)
    tasks = [(str(item.path), float(item.velocity)) for item in items]
    timing = timing if timing is not None else BatchTiming()
    if workers <= 1 or len(tasks) <= 1:
        import cv2

        # One worker is one core: OpenCV's own thread pool would take the other ones.
        cv_threads = cv2.getNumThreads()
        cv2.setNumThreads(1)
        try:
            for item, (path, velocity) in zip(items, tasks):
                timing.image_started(time.monotonic())
                records = measure_file(path, velocity, options, instances)
                timing.image_done()
                yield attach_references(records, item)
        finally:
            cv2.setNumThreads(cv_threads)
        return
    context, cv_threads = _worker_context()
    try:
        with ProcessPoolExecutor(max_workers=min(workers, len(tasks)), mp_context=context,
                                 initializer=_init_worker, initargs=(options.to_dict(), estimators)) as pool:
            for item, (started, records) in zip(items, pool.map(_analyze_task, tasks,
                                                                chunksize=chunk_size(len(tasks), workers))):
                timing.image_started(started)
                timing.image_done()
                yield attach_references(records, item)
    finally:
        import cv2

        cv2.setNumThreads(cv_threads)
