"""The window at QT_SCALE_FACTOR=2 on a 2560x1600 X screen (Xvfb, Qt's xcb platform): it opens
inside the screen, its minimum size is a laptop's, and a capture, a model load and a session's
long labels leave its size alone. At scale 1 the same is asserted offscreen after a capture
(test_rig_panel) and after a whole session and a model load (test_session_panel), with
fits_1280x720."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from ._xserver import require, xvfb

HERE = Path(__file__).resolve().parent


def test_scale_2_on_a_2560x1600_screen_fits_and_keeps_its_size(tmp_path):
    require(("Xvfb",))
    with xvfb("2560x1600x24") as display:
        env = dict(os.environ, DISPLAY=display, QT_QPA_PLATFORM="xcb", QT_SCALE_FACTOR="2")
        env.pop("WAYLAND_DISPLAY", None)
        r = subprocess.run([sys.executable, str(HERE / "scale_app.py"), str(tmp_path)], env=env,
                           capture_output=True, text=True, timeout=600, cwd=tmp_path)
    lines = [json.loads(line) for line in r.stdout.splitlines() if line.startswith("{")]
    assert r.returncode == 0 and lines and lines[-1] == {"done": True}, (r.stdout, r.stderr[-3000:])
    steps = {s["step"]: s for s in lines[:-1]}
    assert list(steps) == ["shown", "capture", "model", "session labels"]
    first = steps["shown"]
    assert first["platform"] == "xcb" and first["scale"] == 2.0
    assert first["screen"] == [0, 0, 1280, 800]  # 2560x1600 device px at scale 2
    for s in steps.values():
        x, y, w, h = s["frame"]
        # Inside the screen, in device pixels: 2 * logical <= 2560 x 1600.
        assert x >= 0 and y >= 0 and 2 * (x + w) <= 2560 and 2 * (y + h) <= 1600, s
        assert s["min_hint"][0] <= 1280 and s["min_hint"][1] <= 720, s
        assert s["size"] == first["size"], s  # nothing widened or heightened it
