"""The window only presents: frames are decoded, rendered and analysed off the GUI thread (in a
worker process by default, in worker threads with ``BM_GUI_ANALYSIS=thread``), the GUI thread
only wraps a display-ready copy, and the speed plot draws a staircase by its corners.

Judged by who did the work (process ids, thread names, call counts), never by how long it took.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
import threading

import cv2
import numpy as np
import pytest

from blurmeter.gui import _analysis_process
from blurmeter.gui.presenters.analysis import DISPLAY_PX, analyse_frame, display_image
from blurmeter.gui.rig_panel import staircase_corners
from blurmeter.pipeline import PRESETS

from .conftest import WAIT_MS


def _record_decodes(monkeypatch) -> list:
    """Every image decode of *this* process, by thread name (cv2 is what read_image and the sim
    camera decode with; a worker process has its own cv2, which this does not see)."""
    from PySide6.QtCore import QThread

    calls = []
    for name in ("imdecode", "imread"):
        original = getattr(cv2, name)

        def recorder(*a, _original=original, **k):
            main = threading.current_thread() is threading.main_thread()
            calls.append("main" if main else QThread.currentThread().objectName())
            return _original(*a, **k)

        monkeypatch.setattr(cv2, name, recorder)
    return calls


def _capture(qtbot, win):
    win.rig_panel.set_port("sim://?speedup=20&seed=5")
    with qtbot.waitSignal(win.rig.connected, timeout=WAIT_MS):
        win.rig_panel.connect_button.click()
    win.camera_panel.source.setEditText("sim")
    qtbot.waitUntil(lambda: win.camera.camera is not None, timeout=WAIT_MS)
    win.rig.set_speed(0.4, "CW")
    qtbot.waitUntil(lambda: win.rig.state.stable, timeout=WAIT_MS)
    win.camera_panel.capture_button.click()
    qtbot.waitUntil(lambda: win.camera_panel.shown is not None, timeout=WAIT_MS)
    return win.camera_panel.shown


def test_analysis_runs_in_another_process_by_default():
    assert os.environ.get("BM_GUI_ANALYSIS", "process") == "process"
    assert _analysis_process.in_process()
    assert _analysis_process.wait_ready(120)
    assert _analysis_process.worker_pid() != os.getpid()


def test_capture_and_file_are_decoded_and_analysed_outside_the_gui_process(make_window, qtbot, frames,
                                                                          monkeypatch):
    win = make_window()
    assert _analysis_process.wait_ready(120)  # before that, the first frames run in the threads
    decodes = _record_decodes(monkeypatch)
    fr = _capture(qtbot, win)  # rendered, encoded and decoded by the sim camera, then analysed
    assert np.isfinite(fr.result.maq) and fr.result.maq > 1.0
    assert fr.meta["marker_in_frame"] is True  # the render's truth came back with the frame
    shown = fr
    win.analysis.open_image(frames[0.6][0])
    qtbot.waitUntil(lambda: win.camera_panel.shown is not shown, timeout=WAIT_MS)
    assert win.camera_panel.shown.label == frames[0.6][0].name
    assert decodes == []  # not one decode in the GUI process, let alone its main thread
    # Only the display copy travelled back for the file: no full frame in the GUI process.
    assert win.camera_panel.shown.image is None
    assert win.camera_panel.shown.frame_shape == (1600, 900)


def test_thread_fallback_never_decodes_on_the_main_thread(make_window, qtbot, frames, monkeypatch):
    monkeypatch.setattr(_analysis_process, "_disabled", True)
    monkeypatch.setattr(_analysis_process, "_pool", None)
    assert not _analysis_process.in_process()
    assert _analysis_process.worker_pid() == os.getpid()
    decodes = _record_decodes(monkeypatch)
    win = make_window()
    _capture(qtbot, win)
    shown = win.camera_panel.shown
    win.analysis.open_image(frames[0.2][1])
    qtbot.waitUntil(lambda: win.camera_panel.shown is not shown, timeout=WAIT_MS)
    # The capture's frame decoded by the camera worker, the file by the analysis worker.
    assert sorted(set(decodes)) == ["analysis", "camera"]  # never "main"


def test_the_panel_draws_the_display_copy_as_it_is(make_window, qtbot, frames):
    win = make_window()
    win.analysis.open_image(frames[0.4][0])
    qtbot.waitUntil(lambda: win.camera_panel.shown is not None, timeout=WAIT_MS)
    fr = win.camera_panel.shown
    item = win.camera_panel.frame_item
    # The array the worker made is what the item holds: no copy, no level mapping (levels None:
    # pyqtgraph wraps uint8 in a QImage directly) on the GUI thread.
    assert np.shares_memory(item.image, fr.display) and item.levels is None
    assert win.camera_panel.overlay_item.levels is None
    assert max(fr.display.shape[:2]) <= DISPLAY_PX and fr.display.flags.c_contiguous
    # Drawn in full-frame coordinates, so the crop rectangle lands on the frame's pixels.
    rect = item.mapRectToParent(item.boundingRect())
    assert (rect.width(), rect.height()) == pytest.approx((900, 1600))


def test_display_image_thins_converts_and_keeps_grey():
    rgb = np.random.default_rng(3).integers(0, 256, (900, 1600, 3), dtype=np.uint8)
    d = display_image(rgb)
    assert d.shape == (450, 800, 3) and d.dtype == np.uint8 and d.flags.c_contiguous
    assert np.array_equal(d, rgb[::2, ::2])
    grey16 = np.full((100, 120), 1000, np.uint16)
    grey16[0, 0] = 4000
    d16 = display_image(grey16)
    assert d16.dtype == np.uint8 and d16.shape == (100, 120)
    assert d16[0, 0] == 255 and d16[1, 1] == round(1000 * 255 / 4000)  # scaled by its own maximum
    assert display_image(np.zeros((10, 10), np.uint16)).max() == 0


def test_analyse_frame_from_a_path_returns_no_full_frame(frames):
    path = frames[0.8][0]
    fr = analyse_frame(None, "x", PRESETS["reference"], None, 0.0, {}, path=str(path))
    assert fr.image is None and fr.frame_shape == (1600, 900)
    assert np.array_equal(fr.display, display_image(cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2RGB)))
    in_memory = cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2RGB)
    fr2 = analyse_frame(in_memory, "x", PRESETS["reference"], None, 0.0, {})
    assert fr2.image is in_memory and fr2.result.maq == pytest.approx(fr.result.maq)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_staircase_corners_draw_the_same_line(seed):
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.01, 0.05, 900))
    y = np.repeat(rng.choice([0.0, 0.2, 0.4, 0.8], 9), 100)
    tc, yc = staircase_corners(t, y)
    assert len(tc) <= 2 + 2 * 8 < len(t)
    assert np.allclose(np.interp(t, tc, yc), y)  # straight lines between corners = every sample
    assert tc[0] == t[0] and tc[-1] == t[-1]
    flat_t, flat_y = staircase_corners(t[:2], y[:2])
    assert len(flat_t) == 2


def test_unknown_mode_is_said_and_the_process_is_used():
    code = textwrap.dedent("""
        from blurmeter.gui import _analysis_process as a
        print(a._disabled, a.MODE_WARNING)
    """)
    out = {}
    for value in ("thread", "proces", "process"):
        r = subprocess.run([sys.executable, "-c", code], env=dict(os.environ, BM_GUI_ANALYSIS=value),
                           capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, r.stderr
        out[value] = r.stdout.strip()
    assert out["thread"] == "True None" and out["process"] == "False None"
    assert out["proces"].startswith("False BM_GUI_ANALYSIS='proces' is neither 'process' nor 'thread'")


def test_window_appears_before_scipy_and_matplotlib_are_imported(tmp_path):
    # A fresh interpreter: the window is built and painted without them; preload_soon() then
    # imports them in a thread once the window has been painted (blurmeter gui does this).
    code = textwrap.dedent(f"""
        import sys
        from blurmeter.gui.app import make_app
        app = make_app(offscreen=True)
        from PySide6 import QtCore
        from blurmeter.gui.main_window import MainWindow
        win = MainWindow(settings=QtCore.QSettings({str(tmp_path / "g.ini")!r}, QtCore.QSettings.IniFormat))
        win.preload_soon()
        heavy = ("scipy.stats", "matplotlib.figure")
        before = [m in sys.modules for m in heavy]
        painted = []
        win.first_painted.connect(lambda: painted.append([m in sys.modules for m in heavy]))
        win.show()
        for _ in range(200):
            app.processEvents()
            if painted and not win._preload.is_alive():
                break
            win._preload.join(0.05) if painted else None
        win._preload.join(120)
        print(before, painted[0] if painted else None, [m in sys.modules for m in heavy])
        win.close_without_asking()
    """)
    env = dict(os.environ, QT_QPA_PLATFORM="offscreen", BM_GUI_ANALYSIS="thread")
    r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip().splitlines()[-1] == "[False, False] [False, False] [True, True]"


def test_folder_camera_decodes_through_offload_and_keeps_its_errors(tmp_path, frames):
    from types import SimpleNamespace

    from blurmeter.camera import CameraError, open_camera

    assert _analysis_process.wait_ready(120)
    cam = open_camera(f"folder:{tmp_path}")
    pids = []

    def offload(fn, *args):
        pids.append(_analysis_process.worker_pid())
        return _analysis_process.run(fn, *args)

    cam.offload = offload
    shot = SimpleNamespace(seq=7)
    frame = cam._read(frames[0.2][0], shot)
    assert frame.image.shape == (1600, 900, 3) and frame.path == frames[0.2][0]
    bad = tmp_path / "broken.jpg"
    bad.write_bytes(b"\xff\xd8\xff\xe0 not a jpeg at all")
    with pytest.raises(CameraError) as err:  # the reader's error crossed the process boundary
        cam._read(bad, shot)
    assert err.value.kind == "corrupt" and "broken.jpg for shot 7 is unusable" in str(err.value)
    assert len(pids) == 2 and os.getpid() not in pids
    cam.close()


def test_a_window_closed_while_its_processes_start_ends_cleanly(tmp_path):
    # Every --screenshot run closes its window a moment after it opened, while warm_up()'s
    # thread is still starting the pool. Here the fork server's imports take 3 s more (a
    # module of the preload that sleeps), so the window has certainly closed first. Before
    # shutdown() the interpreter's exit raced that thread: "cannot schedule new futures after
    # interpreter shutdown" printed from it, and a CI run hung at exit for 300 s.
    (tmp_path / "slow_preload.py").write_text("import time\ntime.sleep(3)\n")
    code = textwrap.dedent(f"""
        import json, multiprocessing, sys
        if __name__ == "__main__":
            from blurmeter.gui import _analysis_process as a
            a._PRELOAD = a._PRELOAD + ("slow_preload",)
            from blurmeter.gui.app import run
            rc = run(screenshot={str(tmp_path / "shot.png")!r}, after=0,
                     settings={str(tmp_path / "g.ini")!r})
            print(json.dumps(dict(rc=rc, started=a._starter is not None,
                                  starter_alive=a._starter is not None and a._starter.is_alive(),
                                  pool=a._pool is not None,
                                  children=len(multiprocessing.active_children()))))
    """)
    script = tmp_path / "shoot.py"
    script.write_text(code)
    env = dict(os.environ, QT_QPA_PLATFORM="offscreen",
               PYTHONPATH=os.pathsep.join([str(tmp_path), os.environ.get("PYTHONPATH", "")]))
    env.pop("BM_GUI_ANALYSIS", None)
    r = subprocess.run([sys.executable, str(script)], env=env, capture_output=True, text=True,
                       timeout=240, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "Traceback" not in r.stderr and "cannot schedule" not in r.stderr, r.stderr
    out = json.loads(r.stdout.strip().splitlines()[-1])
    # the pool was being started when the window closed, and run() ended it before returning
    assert out == dict(rc=0, started=True, starter_alive=False, pool=False, children=0), out
