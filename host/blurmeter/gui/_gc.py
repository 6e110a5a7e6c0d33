"""Python's cycle collector runs in the GUI thread's event loop, never where it happens to be.

The collector runs in whichever thread allocates past its threshold, in the middle of whatever
that thread is doing. Some of what it frees are Qt objects Python owns: pyqtgraph's plot menus
(a parentless QMenu per ViewBox and PlotItem, with combo boxes inside QWidgetActions) outlive
the window that showed them in a reference cycle. Freed from a worker thread (the rig's, the
camera's) they are destroyed beside the GUI thread's own use of Qt; freed inside a Qt call
(a signal's disconnect, a widget's construction) they re-enter Qt's signal-slot locks. Both
were seen in the GUI tests: glibc's ``malloc_consolidate(): unaligned fastbin chunk detected``
abort while the collector ran inside pyqtgraph's SpinBox construction, and a hang in
``QObject::disconnect`` under ``QComboBox::~QComboBox`` inside a collection.

So automatic collection is off while the window runs, and pyqtgraph's
:class:`~pyqtgraph.util.garbage_collector.GarbageCollector` collects from a timer: in the GUI
thread, between events, with nothing of Qt's on the stack.
"""

from __future__ import annotations

import gc
from contextlib import contextmanager

__all__ = ["collect_between_events"]

#: How often the timer looks at the collector's counts (it collects only past the thresholds
#: automatic collection would have used).
INTERVAL_S = 0.5


@contextmanager
def collect_between_events(interval_s: float = INTERVAL_S):
    """Within: no automatic collection; a timer of the GUI thread collects instead. On the
    way out one full collection, here, and automatic collection as it was before."""
    from pyqtgraph.util.garbage_collector import GarbageCollector

    was_enabled = gc.isenabled()
    collector = GarbageCollector(interval=interval_s)  # disables automatic collection
    try:
        yield collector
    finally:
        collector.timer.stop()
        gc.collect()
        if was_enabled:
            gc.enable()
