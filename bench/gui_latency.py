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
    ap.add_argument("--cprofile", metavar="OUT", help="cProfile the GUI thread during the session into OUT "
                    "(pstats file; prints the top functions)")
    ap.add_argument("--profile", action="store_true",
                    help="also print the CPU time of every thread and the GUI thread's time per stage "
                         "(load-independent: CPU ms per capture)")
    args = ap.parse_args(argv)
    hog = None
    if args.hog:
        import subprocess

        hog = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        import contextlib

        from blurmeter.gui import app as gui_app

        gui_app.make_app(offscreen=True)  # the collector's timer needs the application
        # As `blurmeter gui` runs its window (a --before tree may predate it: then without)
        with getattr(gui_app, "windows_running", contextlib.nullcontext)():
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
    preload = getattr(win, "preload_soon", None)  # (absent before it existed: a before/after run)
    if preload is not None:
        preload()  # as `blurmeter gui` does: scipy/matplotlib imported once the window shows
    win.show()
    win.session.root = str(work / "runs")
    if not win.session_panel.load_plan(plan):
        print(f"plan rejected: {win.session_panel.message.text()}", file=sys.stderr)
        return 2
    win.camera_panel.source.setEditText("sim")

    ticks: list[float] = []
    cpu_ticks: list[float] = []  # the GUI thread's own CPU time at each tick
    timer = QtCore.QTimer()
    timer.setTimerType(QtCore.Qt.PreciseTimer)
    timer.setInterval(10)

    queue_ticks: list[float] = []  # ... and its time waiting for a CPU (--profile)

    def tick():
        ticks.append(time.perf_counter())
        cpu_ticks.append(time.thread_time())
        if args.profile:
            queue_ticks.append(_run_delay())

    timer.timeout.connect(tick)
    stages = _instrument(win) if args.profile else None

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

    if preload is not None:  # started and done
        spin(lambda: win._preload.ident is not None and not win._preload.is_alive(), 120)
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
    cpu_ticks.clear()
    queue_ticks.clear()
    before = len(win.camera_panel.latencies)
    if stages is not None:
        for k in stages:
            stages[k] = [0.0, 0]
    threads0 = _thread_cpu()
    main0 = time.thread_time()
    process0 = time.process_time()
    queued0 = _run_delay()
    prof = None
    if args.cprofile:
        import cProfile

        prof = cProfile.Profile()  # sys.setprofile is per thread: this profiles the GUI thread only
        prof.enable()
    t0 = time.perf_counter()
    timer.start()
    win.session_panel.run()
    done = spin(lambda: win.session.current_state in ("finished", "failed", "stopped"), args.timeout)
    timer.stop()
    wall = time.perf_counter() - t0
    main_cpu = time.thread_time() - main0
    queued = _run_delay() - queued0
    process_cpu = time.process_time() - process0
    if prof is not None:
        prof.disable()
        prof.dump_stats(args.cprofile)
        import pstats

        pstats.Stats(prof).sort_stats("cumulative").print_stats(45)
    threads1 = _thread_cpu()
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
    if args.profile:
        _print_profile(captures, wall, main_cpu, threads0, threads1, stages, ticks, cpu_ticks, queued,
                       process_cpu, queue_ticks)
    print(f"work folder: {work}")
    return 0 if (done and p99 <= 50 and med <= 150) else 1


def _instrument(win) -> dict:
    """Wrap what the GUI thread runs per frame with CPU-time counters: {stage: [cpu s, calls]}."""
    stages: dict = {}

    def wrap(obj, name, label):
        fn = getattr(obj, name)
        stages[label] = [0.0, 0]

        def timed(*a, **k):
            c0 = time.thread_time()
            try:
                return fn(*a, **k)
            finally:
                st = stages[label]
                st[0] += time.thread_time() - c0
                st[1] += 1

        setattr(obj, name, timed)

    # Instance attributes shadow the methods; signal connections made before this still call
    # the bound originals, so wrap only what is called by name (the display timer's refresh).
    for panel, label in ((win.camera_panel, "camera panel refresh (frame + overlay images)"),
                         (win.rig_panel, "rig panel refresh (speed plot)"),
                         (win.session_panel, "session panel refresh (table)"),
                         (win.calibration_panel, "calibration panel refresh (fit plot)"),
                         (win.log_panel, "log panel refresh")):
        wrap(panel, "refresh", label)
    # Painting happens later, on the event loop: time every plot/image view's paint by panel.
    import pyqtgraph as pg

    panels = {win.camera_panel: "camera", win.rig_panel: "rig", win.session_panel: "session",
              win.calibration_panel: "calibration", win.log_panel: "log"}
    paint = pg.GraphicsView.paintEvent

    def timed_paint(view, ev):
        c0 = time.thread_time()
        try:
            return paint(view, ev)
        finally:
            w, name = view, "other"
            while w is not None:
                if w in panels:
                    name = panels[w]
                    break
                w = w.parentWidget()
            st = stages.setdefault(f"{name} panel: painting its plot/image views", [0.0, 0])
            st[0] += time.thread_time() - c0
            st[1] += 1

    pg.GraphicsView.paintEvent = timed_paint
    return stages


def _thread_cpu() -> dict:
    """CPU seconds of every thread of this process, by name ({name: s}); Python threads by their
    threading name, QThreads by the name Qt gives the OS thread."""
    import threading

    names = {t.native_id: t.name for t in threading.enumerate() if t.native_id is not None}
    tick = os.sysconf("SC_CLK_TCK")
    out: dict = {}
    for tid in os.listdir("/proc/self/task"):
        try:
            with open(f"/proc/self/task/{tid}/stat") as fh:
                stat = fh.read()
        except OSError:
            continue
        comm = stat[stat.index("(") + 1:stat.rindex(")")]
        fields = stat[stat.rindex(")") + 2:].split()
        cpu = (int(fields[11]) + int(fields[12])) / tick
        name = names.get(int(tid), comm)
        if name.startswith("Dummy"):  # a thread Python did not start: the OS name says more
            name = comm
        if int(tid) == os.getpid():
            name = "GUI (main thread)"
        out[name] = out.get(name, 0.0) + cpu
    return out


def _run_delay() -> float:
    """Seconds the GUI thread has spent runnable but waiting for a CPU (Linux schedstat; NaN
    elsewhere): waiting that is the machine's load, not this process's interpreter lock."""
    try:
        with open(f"/proc/self/task/{os.getpid()}/schedstat") as fh:
            return int(fh.read().split()[1]) / 1e9
    except (OSError, IndexError, ValueError):
        return float("nan")


def _print_profile(captures, wall, main_cpu, threads0, threads1, stages, ticks, cpu_ticks, queued,
                   process_cpu, queue_ticks) -> None:
    n = max(captures, 1)
    print(f"profile: CPU time per thread during the session ({captures} captures, {wall:.1f} s wall; "
          "/proc, 10 ms resolution)")
    for name in sorted(threads1, key=lambda k: -(threads1[k] - threads0.get(k, 0.0))):
        d = threads1[name] - threads0.get(name, 0.0)
        if d >= 0.01:
            print(f"  {name:<34s} {d:7.2f} s  {1000 * d / n:7.1f} ms/capture")
    print(f"  (threads that ended before the session did are missing above; the whole process, "
          f"GUI thread included: {process_cpu:.2f} s, {1000 * process_cpu / n:.1f} ms/capture)")
    print(f"GUI thread CPU per capture (time.thread_time): {1000 * main_cpu / n:.1f} ms "
          f"({100 * main_cpu / wall:.0f} % of a core; the display timer's work grows with the wall "
          "time, so compare the per-call costs), of which")
    for label, (cpu, calls) in sorted(stages.items(), key=lambda kv: -kv[1][0]):
        print(f"  {label:<48s} {1000 * cpu / n:6.1f} ms/capture ({calls} calls, "
              f"{1000 * cpu / max(calls, 1):.2f} ms each)")
    if len(ticks) > 1:
        gaps = np.diff(np.array(ticks)) * 1000.0
        busy = np.diff(np.array(cpu_ticks)) * 1000.0
        waits = np.diff(np.array(queue_ticks)) * 1000.0
        late = gaps > 30.0
        if late.any():
            g, b, q = gaps[late].sum(), busy[late].sum(), waits[late].sum()
            print(f"late ticks (> 30 ms apart): {int(late.sum())}, {g:.0f} ms in all; in those gaps the "
                  f"GUI thread ran {b:.0f} ms ({100 * b / g:.0f} %), waited for a CPU {q:.0f} ms "
                  f"({100 * q / g:.0f} %: the machine's load), and was off the run queue "
                  f"{g - b - q:.0f} ms ({100 * (g - b - q) / g:.0f} %: waiting for the interpreter "
                  "lock, or idle before the timer was due)")
    print(f"GUI thread over the session: ran {main_cpu:.2f} s, waited {queued:.2f} s for a CPU "
          f"(machine load), of {wall:.1f} s wall")


def _lateness(ticks) -> np.ndarray:
    """How late each tick of the 10 ms timer came (ms, >= 0)."""
    gaps = np.diff(np.array(ticks)) * 1000.0
    return np.clip(gaps - 10.0, 0.0, None)


if __name__ == "__main__":
    sys.exit(main())
