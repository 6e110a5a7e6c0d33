"""The real window on a real X server (Xvfb, Qt's xcb platform), driven with xdotool.

What the operator does, as X events: spin the rod, open a file dialog with Ctrl+Shift+O,
then Esc in the dialog, and (again spinning, the dialog open) a mouse click on the STOP
button. The judge is the simulator's true motor state, not what the window displays.

Skipped only when Xvfb or xdotool is missing outside CI; ``BM_REQUIRE_X=1`` (scripts/test.sh)
or ``CI`` set makes a missing X server a failure (tests/gui/_xserver.py).
"""

from __future__ import annotations

import json
import os
import queue
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from ._xserver import require, xvfb

HERE = Path(__file__).resolve().parent
#: Generous: the machine is shared; the test judges states, never how fast they came.
WAIT_S = 120.0


@pytest.fixture
def display():
    require()
    with xvfb("1280x800x24") as name:
        yield name


class App:
    """The window in a child process; its state lines are read on a thread."""

    def __init__(self, display, tmp_path):
        env = dict(os.environ, DISPLAY=display, QT_QPA_PLATFORM="xcb")
        env.pop("WAYLAND_DISPLAY", None)
        self.env = env
        self.proc = subprocess.Popen([sys.executable, str(HERE / "xcb_app.py"), str(tmp_path / "gui.ini")],
                                     env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=open(tmp_path / "app.err", "w"), text=True, cwd=tmp_path)
        self.lines: queue.Queue = queue.Queue()
        self.last: dict = {}
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self):
        for line in self.proc.stdout:
            try:
                self.lines.put(json.loads(line))
            except ValueError:
                pass

    def wait(self, cond, what):
        end = time.monotonic() + WAIT_S
        while time.monotonic() < end:
            try:
                self.last = self.lines.get(timeout=1.0)
            except queue.Empty:
                if self.proc.poll() is not None:
                    break
                continue
            if cond(self.last):
                return self.last
        pytest.fail(f"{what}: last state {self.last}, rc {self.proc.poll()}")

    def send(self, line):
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()

    def xdotool(self, *args):
        subprocess.run(["xdotool", *map(str, args)], env=self.env, check=True, timeout=30)

    def close(self):
        if self.proc.poll() is None:
            try:
                self.send("quit")
                self.proc.wait(30)
            except (OSError, subprocess.TimeoutExpired):
                self.proc.kill()
                self.proc.wait(10)


def _turning(s):
    return s["duty"] and s["v_mps"] and s["v_mps"] > 0.3


def _stopped(s):
    return s["duty"] == 0


def test_stop_with_a_file_dialog_open_stops_the_motor_on_a_real_x_server(display, tmp_path):
    app = App(display, tmp_path)
    try:
        s = app.wait(lambda s: s["connected"], "the window did not connect sim://")
        assert s["platform"] == "xcb"
        app.send("spin 0.8")
        app.wait(_turning, "the rod did not spin up")
        app.xdotool("windowfocus", "--sync", s["window"])
        app.xdotool("key", "ctrl+shift+o")  # File > Open session… (a file dialog)
        s = app.wait(lambda s: s["dialog"], "Ctrl+Shift+O opened no file dialog")
        app.xdotool("windowfocus", "--sync", s["dialog"])
        app.xdotool("key", "Escape")
        s = app.wait(_stopped, "Esc in the file dialog did not stop the motor")
        assert s["dialog"], "Esc is STOP: the dialog must stay open"
        assert s["history"] == ["halt"]
        # Spinning again, the dialog still open: a click on the window's STOP button.
        app.send("spin 0.8")
        app.wait(_turning, "the rod did not spin up again")
        x, y = s["stop_xy"]
        app.xdotool("mousemove", "--sync", x, y)
        app.xdotool("click", "1")
        s = app.wait(_stopped, "a click on STOP with the dialog open did not stop the motor")
        assert s["dialog"] and s["history"] == ["halt", "halt"]
    finally:
        app.close()
    assert app.proc.returncode == 0, (tmp_path / "app.err").read_text()
