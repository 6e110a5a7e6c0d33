"""Does the window stay responsive during a full simulated session?

Runs ``blurmeter gui``'s window offscreen against ``sim://?speedup=max`` with the simulated
camera, runs a whole calibration session from the session panel, and measures in that one run:

* event-loop lateness: how late a 10 ms timer fires (actual interval − 10 ms), p50/p99/max;
* capture → overlay: from the session reporting a capture (its thread) to the frame and its
  overlay being drawn by the camera panel, median/p99 (only frames that reached the screen:
  the panel shows the newest capture per display tick).

Targets (issues 8 and 16): lateness p99 <= 50 ms, capture → overlay median <= 150 ms, also with
``--hog``: a busy-looping process occupies one core for the whole run (what a 2-core lab PC
running anything else looks like). ``BM_GUI_ANALYSIS=process`` runs the frame analysis in a
worker process (``blurmeter.gui._analysis_process``) instead of a thread, for comparison.

    .venv/bin/python bench/gui_latency.py [--levels 0.2:1.0:0.2] [--per-level 4] [--hog]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")

import numpy as np  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--levels", default="0.2:1.0:0.2", help="plan levels (m/s)")
    ap.add_argument("--per-level", type=int, default=4)
    ap.add_argument("--baseline", type=float, default=4.0, help="seconds of idle-window timer baseline")
    ap.add_argument("--timeout", type=float, default=900.0, help="give up after this many wall seconds")
    ap.add_argument("--hog", action="store_true", help="keep one core busy with another process meanwhile")
    args = ap.parse_args(argv)
    hog = None
    if args.hog:
        import subprocess

        hog = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        return _run(args)
    finally:
        if hog is not None:
            hog.kill()
            hog.wait()


def _run(args) -> int:

    from PySide6 import QtCore

    from blurmeter.gui.app import make_app

    app = make_app(offscreen=True)
    from blurmeter.gui.main_window import MainWindow

    work = Path(tempfile.mkdtemp(prefix="bm-gui-latency-"))
    settings = QtCore.QSettings(str(work / "gui.ini"), QtCore.QSettings.IniFormat)
    plan = work / "plan.toml"
    plan.write_text(f'name = "latency"\nlevels = "{args.levels}"\nper_level = {args.per_level}\n'
                    "\n[rig]\nfocus_ms = 50\nrelease_ms = 20\n", encoding="utf-8")
    win = MainWindow(settings=settings)
    win.show()
    win.session.root = str(work / "runs")
    if not win.session_panel.load_plan(plan):
        print(f"plan rejected: {win.session_panel.message.text()}", file=sys.stderr)
        return 2
    win.camera_panel.source.setEditText("sim")

    ticks: list[float] = []
    timer = QtCore.QTimer()
    timer.setTimerType(QtCore.Qt.PreciseTimer)
    timer.setInterval(10)
    timer.timeout.connect(lambda: ticks.append(time.perf_counter()))

    def spin(cond, limit):
        """Run the real event loop (as app.exec() does) until cond() or limit seconds."""
        loop = QtCore.QEventLoop()
        check = QtCore.QTimer()
        check.setInterval(50)
        check.timeout.connect(lambda: loop.quit() if cond() else None)
        QtCore.QTimer.singleShot(int(limit * 1000), loop.quit)
        check.start()
        if not cond():
            loop.exec()
        check.stop()
        return cond()

    win.rig.connect_rig("sim://?speedup=max&seed=1")
    if not spin(lambda: win.rig.driver is not None and win.camera.camera is not None, 60):
        print("could not connect the simulated rig and camera", file=sys.stderr)
        return 2
    # Baseline: the same timer with the window idle (rig connected, nothing running), measured
    # in this run, so the session's figures can be read against the machine's current load.
    timer.start()
    spin(lambda: False, args.baseline)
    timer.stop()
    idle = _lateness(ticks)
    ticks.clear()
    before = len(win.camera_panel.latencies)
    t0 = time.perf_counter()
    timer.start()
    win.session_panel.run()
    done = spin(lambda: win.session.current_state in ("finished", "failed", "stopped"), args.timeout)
    timer.stop()
    wall = time.perf_counter() - t0
    spin(lambda: False, 0.3)  # let the last frame be drawn
    latencies = np.array(win.camera_panel.latencies[before:]) * 1000.0
    captures = len(win.session.rows)
    win.close_without_asking()

    late = _lateness(ticks)
    from blurmeter.gui import _analysis_process

    print(f"machine load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores; CPU hog: "
          f"{'yes' if args.hog else 'no'}; analysis in "
          f"{'a worker process' if _analysis_process.in_process() else 'a thread'}")
    if idle.size:
        print(f"idle window, same timer over {idle.size} ticks: p50 {np.percentile(idle, 50):.1f} ms, "
              f"p99 {np.percentile(idle, 99):.1f} ms, max {idle.max():.1f} ms")
    print(f"session: {win.session.current_state if done else 'timed out'}, {captures} captures "
          f"in {wall:.1f} s wall ({args.levels} m/s × {args.per_level})")
    if late.size:
        p50, p99, mx = np.percentile(late, 50), np.percentile(late, 99), late.max()
        print(f"event-loop lateness of a 10 ms timer over {late.size} ticks: p50 {p50:.1f} ms, "
              f"p99 {p99:.1f} ms, max {mx:.1f} ms  (target p99 <= 50 ms: "
              f"{'met' if p99 <= 50 else 'NOT met'})")
        if idle.size:
            print(f"  p99 during the session / p99 idle: {p99 / max(np.percentile(idle, 99), 0.1):.1f}")
    else:
        p99 = float("inf")
        print("event loop: no timer ticks recorded")
    if latencies.size:
        med = float(np.median(latencies))
        print(f"capture -> overlay on screen over {latencies.size} drawn frames: median {med:.0f} ms, "
              f"p99 {np.percentile(latencies, 99):.0f} ms, max {latencies.max():.0f} ms  "
              f"(target median <= 150 ms: {'met' if med <= 150 else 'NOT met'})")
    else:
        med = float("inf")
        print("capture -> overlay: no frame was drawn")
    print(f"work folder: {work}")
    return 0 if (done and p99 <= 50 and med <= 150) else 1


def _lateness(ticks) -> np.ndarray:
    """How late each tick of the 10 ms timer came (ms, >= 0)."""
    gaps = np.diff(np.array(ticks)) * 1000.0
    return np.clip(gaps - 10.0, 0.0, None)


if __name__ == "__main__":
    sys.exit(main())
