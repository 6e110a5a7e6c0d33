"""The cycle collector runs in the GUI thread's event loop (blurmeter.gui._gc)."""

from __future__ import annotations

import gc
import threading

from PySide6 import QtCore, QtWidgets

from blurmeter.gui._gc import collect_between_events


class _Cycle:
    """A Python-owned Qt widget kept alive by a reference cycle, like pyqtgraph's plot menus."""

    def __init__(self, where: list):
        self.menu = QtWidgets.QMenu()
        self.menu.destroyed.connect(lambda *_: where.append(threading.current_thread().name))
        self.me = self


def test_a_cycle_holding_a_qt_widget_is_freed_in_the_gui_thread_not_in_a_worker(qtbot):
    freed: list = []
    with collect_between_events(interval_s=0.05):
        assert not gc.isenabled()
        _Cycle(freed)

        def worker():  # allocates well past every threshold: automatic collection would run here
            junk = [[i] for i in range(200000)]
            for j in junk:
                j.append(j)

        t = threading.Thread(target=worker, name="worker")
        t.start()
        t.join()
        assert freed == []  # nothing collected in the worker
        qtbot.waitUntil(lambda: bool(freed), timeout=60000)  # the timer collects, between events
    assert freed == [threading.main_thread().name]


def test_leaving_collects_once_and_restores_automatic_collection(qapp):
    freed: list = []
    was = gc.isenabled()
    with collect_between_events(interval_s=3600):
        _Cycle(freed)
        assert freed == []
    assert freed == [threading.main_thread().name] and gc.isenabled() == was
