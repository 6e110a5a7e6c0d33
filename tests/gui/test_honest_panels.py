"""Issue 16 item 7: a panel says what is true - a waiting camera waits visibly with no stale frame,
the ETA comes from measured level times, a run that cannot start or has ended says so."""

from __future__ import annotations

import os
import shutil
from types import SimpleNamespace

from .conftest import WAIT_MS
from .test_analysis_panels import _open


def test_a_folder_camera_waiting_for_its_image_says_so_and_clears_the_old_frame(make_window, qtbot,
                                                                                  frames, tmp_path):
    win = make_window()
    panel = win.camera_panel
    _open(qtbot, win, frames[0.4][0])  # an earlier frame on screen
    assert panel.frame_item.image is not None
    hot = tmp_path / "hot"
    hot.mkdir()
    win.rig_panel.set_port("sim://?speedup=20&seed=5")
    with qtbot.waitSignal(win.rig.connected, timeout=WAIT_MS):
        win.rig_panel.connect_button.click()
    spec = f"folder:{hot}?settle_s=0&poll_s=0.02"
    with qtbot.waitSignal(win.camera.opened, timeout=WAIT_MS):
        win.camera.open(spec)
    win.camera_panel.capture_button.click()  # at rest: a manual FIRE, then the folder is watched
    qtbot.waitUntil(lambda: panel.camera_state.text() == "WAITING", timeout=WAIT_MS)
    assert "waiting for the camera's image of shot" in panel.label.text()
    # The frame of the earlier shot and its numbers are gone, not shown as if they were this one's.
    assert panel.frame_item.image is None and panel.overlay_item.image is None
    assert panel.shown is None and panel.maq.text() == "MAQ —" and panel.velocity.text() == "velocity —"
    # The tethering software delivers it, whole at once (settle_s=0: a file still being copied
    # could be read half-written).
    shutil.copy(frames[0.8][0], hot / ".IMG_0001.png.part")
    os.replace(hot / ".IMG_0001.png.part", hot / "IMG_0001.png")
    qtbot.waitUntil(lambda: panel.shown is not None, timeout=WAIT_MS)
    assert panel.camera_state.text() == "CAMERA" and panel.shown.meta["path"] == str(hot / "IMG_0001.png")
    assert panel.label.text().startswith("shot 1 ")


def _event(kind, **data):
    return SimpleNamespace(kind=kind, data=data)


def test_the_eta_comes_from_the_levels_measured_so_far(make_window, monkeypatch):
    """Events with chosen times (no clock read): no guess before a level has ended, then the
    pace of the levels run to their end, spin-up and settling included."""
    win = make_window()
    session, panel = win.session, win.session_panel
    session.current_state = "running"
    monkeypatch.setattr(type(session), "running", property(lambda self: True))
    etas = []
    session.progress.connect(lambda d, t, e: etas.append(e))
    session._handle((_event("level_started", captured=0), 100.0))
    session._handle((_event("progress", done=5, total=40), 110.0))
    panel.refresh()
    assert etas[-1] != etas[-1] and panel.eta.text() == "ETA —"  # NaN: nothing measured yet
    session._handle((_event("level_finished", captured=10), 130.0))  # 10 images in 30 s
    session._handle((_event("progress", done=10, total=40), 130.0))
    panel.refresh()
    assert etas[-1] == 90.0 and panel.eta.text() == "ETA 1:30"
    session._handle((_event("level_started", captured=10), 131.0))
    session._handle((_event("level_finished", captured=20), 181.0))  # 10 more in 50 s
    session._handle((_event("progress", done=20, total=40), 181.0))
    panel.refresh()
    assert etas[-1] == 20 * 80.0 / 20 and panel.eta.text() == "ETA 1:20"
    session._handle((_event("finished"), 182.0))
    panel.refresh()
    assert panel.eta.text() == "ETA —" and panel.message.text().startswith("Finished")
    monkeypatch.undo()


def test_run_with_no_rig_says_why_and_stays_idle(make_window):
    win = make_window()
    assert not win.session_panel.run()
    panel = win.session_panel
    assert panel.message.text() == "Cannot run: connect a rig before running a session."
    assert panel.state_pill.text() == "IDLE" and "Running" not in panel.message.text()
    win.log_panel.refresh()
    assert win.log_panel.count(level="error", contains="connect a rig before running a session") == 1
