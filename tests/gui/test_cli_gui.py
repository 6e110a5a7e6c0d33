"""`blurmeter gui` as a user runs it: a separate process, offscreen, with --screenshot."""

from __future__ import annotations

import os
import subprocess
import sys

import cv2

from blurmeter.session import open_session

# Far more than can be taken before the picture: the window must close mid-session.
PLAN = 'name = "cli"\nlevels = "0.3:1.0:0.1"\nper_level = 30\n\n[rig]\nfocus_ms = 50\nrelease_ms = 20\n'


def _gui(args, cwd, timeout=300):
    env = dict(os.environ, QT_QPA_PLATFORM="offscreen")
    return subprocess.run([sys.executable, "-m", "blurmeter.cli", "gui", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=timeout)


def test_screenshot_mid_session_exits_cleanly_and_leaves_it_resumable(tmp_path):
    (tmp_path / "plan.toml").write_text(PLAN, encoding="utf-8")
    out = tmp_path / "window.png"
    r = _gui(["--rig", "sim://?speedup=max&seed=1", "--camera", "sim", "--session", "plan.toml",
              "--screenshot", str(out), "--after-captures", "1", "--after", "240",
              "--settings", str(tmp_path / "g.ini")], tmp_path)
    assert r.returncode == 0, r.stderr
    assert "QThread: Destroyed" not in r.stderr and "Traceback" not in r.stderr
    image = cv2.imread(str(out))
    assert image is not None and image.shape[0] > 600 and image.shape[1] > 1000
    # The session was running when the picture was taken and the window closed: resumable.
    folders = list((tmp_path / "runs").iterdir())
    assert len(folders) == 1
    view = open_session(folders[0])
    assert view.state == "interrupted"
    assert 0 < len(view.captures()) < 240
    view.close()


def test_missing_plan_is_a_clear_error(tmp_path):
    r = _gui(["--session", "nope.toml", "--screenshot", "x.png"], tmp_path, timeout=120)
    assert r.returncode == 2
    assert "blurmeter: error: --session nope.toml: no such file or folder" in r.stderr
    assert "Traceback" not in r.stderr and not (tmp_path / "x.png").exists()


def test_panel_screenshot_keeps_the_saved_layout(qapp, tmp_path):
    out = tmp_path / "calibration.png"
    r = _gui(["--panel", "calibration", "--screenshot", str(out), "--after", "0.5",
              "--settings", str(tmp_path / "g.ini")], tmp_path, timeout=120)
    assert r.returncode == 0, r.stderr
    image = cv2.imread(str(out))
    h, w = image.shape[:2]
    assert (w, h) == (1280, 520)  # the floated panel alone, not the window
    # ... and the saved layout is the one from before the picture: Calibration docked, tabbed
    # with the Log as before, not floating the next time the window opens.
    from PySide6 import QtCore

    st = QtCore.QSettings(str(tmp_path / "g.ini"), QtCore.QSettings.IniFormat)
    from blurmeter.gui.main_window import MainWindow

    win = MainWindow(settings=st)
    try:
        assert not any(d.isFloating() for d in win.docks.values())
        assert win.docks["log"] in win.tabifiedDockWidgets(win.docks["calibration"])
    finally:
        win.close_without_asking()


def test_after_captures_gives_up_clearly_when_the_session_ends_first(tmp_path):
    # Two images in all: waiting for five must end with a reason, not hang or save a picture.
    rig = '\n[rig]\nfocus_ms = 50\nrelease_ms = 20\n'
    (tmp_path / "two.toml").write_text('name = "two"\nlevels = [0.4]\nper_level = 2\ndegree = 0\n' + rig,
                                       encoding="utf-8")
    (tmp_path / "bad.toml").write_text('name = "bad"\nlevels = [0.4]\nper_level = 2\n' + rig,
                                       encoding="utf-8")
    out = tmp_path / "window.png"

    def shot(plan):
        return _gui(["--rig", "sim://?speedup=max&seed=1", "--camera", "sim", "--session", plan,
                     "--screenshot", str(out), "--after-captures", "5", "--after", "240",
                     "--settings", str(tmp_path / "g.ini")], tmp_path)

    r = shot("two.toml")
    assert r.returncode == 2, r.stderr
    assert "--after-captures 5: the session finished after 2 image(s); no screenshot taken" in r.stderr
    assert "Traceback" not in r.stderr and not out.exists()
    # A plan that cannot run is said at once (no wait for captures that cannot come).
    r = shot("bad.toml")
    assert r.returncode == 2, r.stderr
    assert "--after-captures 5: the plan bad.toml cannot be run: " in r.stderr
    assert "needs at least 3 levels" in r.stderr and "only 0 image(s)" not in r.stderr
    assert not out.exists()
    # Without a session to wait for, the option is refused before the window opens.
    r = _gui(["--screenshot", str(out), "--after-captures", "1"], tmp_path, timeout=120)
    assert r.returncode == 2
    assert "--after-captures needs --screenshot, --session and --rig" in r.stderr
