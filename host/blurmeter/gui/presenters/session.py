"""Sessions as the window sees them: run one in a worker thread, browse finished ones.

:meth:`SessionPresenter.start` runs ``Session.run`` on a :class:`CallbackThread`; the
session's events arrive on that thread and are re-emitted as Qt signals, which Qt queues to
the GUI thread. Closing the window sets the run's stop event and joins the thread: the
session stops between shots and stays resumable (``Session.resume``).
"""

from __future__ import annotations

import math
import threading
import time
from pathlib import Path

from PySide6.QtCore import QObject, Signal

from ..workers import CallbackThread, JobThread

__all__ = ["SessionPresenter", "CaptureRow", "capture_row"]

#: How long closing the window waits for a running session to reach a safe point.
STOP_WAIT_MS = 30000


class CaptureRow(dict):
    """One capture as the session table shows it (keys: level, n, velocity, measured, delay,
    maq, valid, error, path, seq, estimator, value, unit, measurable, estimator_reason;
    m/s, ms, px, 0-1, the estimator's unit)."""


def _num(value) -> float:
    return math.nan if value is None else float(value)


def capture_row(rec, folder: Path) -> CaptureRow:
    """A :class:`~blurmeter.session.CaptureRecord` (live or stored) as a table row."""
    return CaptureRow(level=rec.level_index, n=rec.n, velocity=_num(rec.velocity),
                      measured=_num(rec.measured_mps), delay=_num(rec.delay_ms), maq=_num(rec.maq),
                      valid=_num(rec.valid_maq), error=rec.error or "", path=folder / rec.file,
                      seq=rec.seq, estimator=rec.estimator, value=_num(rec.value), unit=rec.unit,
                      measurable=rec.measurable, estimator_reason=rec.estimator_reason or "")


class SessionPresenter(QObject):
    """Signals
    -------
    state(str)          idle | running | paused | finished | failed | stopped | browsing
    progress(int, int, float)  done, total, eta_s (NaN unknown)
    capture(object)     CaptureRow, as captures arrive (or all of them when a folder is opened)
    captures_reset()    the table must be emptied (new run, other folder)
    opened(str)         a session folder was opened or created
    calibration_data(folder, pipeline, estimator)
        the session folder has new captures to fit: its pipeline options and its estimator's
        ``{"name", "unit", "params"}`` (the calibration panel reads the captures itself)
    finished(object)    the session's calibration report
    log(str, str)       level, text
    """

    state = Signal(str)
    progress = Signal(int, int, float)
    capture = Signal(object)
    captures_reset = Signal()
    opened = Signal(str)
    calibration_data = Signal(str, object, object)
    finished = Signal(object)
    log = Signal(str, str)
    _event = Signal(object)

    def __init__(self, rig, camera, analysis, parent=None):
        super().__init__(parent)
        self.rig, self.camera, self.analysis = rig, camera, analysis
        self.session = None
        self.folder: Path | None = None
        self.view = None
        self.rows: list[CaptureRow] = []
        self.current_state = "idle"
        self.pipeline = None
        self.estimator = None  # the session's {"name", "unit", "params"}
        self.root = "runs"  # where new session folders go (runs/<name>-<UTC>/)
        self.refusal: str | None = None  # why the last start/resume did not start
        self.outcome = ""  # how the last run ended, in words (finished, failed: why, stopped)
        self._level_times: list[tuple[float, int]] = []  # (wall s, images) of levels run to the end
        self._level_start = None  # (perf_counter, images already captured) of the current level
        self._stop = threading.Event()
        self._thread: CallbackThread | None = None
        self.browser = JobThread("session-browse", self)
        self.browser.done.connect(self._browsed)
        self.browser.failed.connect(lambda tag, exc: self._fail_browse(exc))
        self._event.connect(self._handle)

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.isRunning()

    # -- running ------------------------------------------------------------------------
    def start(self, plan, *, out=None) -> bool:
        """Create a session from ``plan`` and run it; False (with a log line) when it cannot start."""
        return self._launch(lambda S: S.create(plan, self.rig.driver, self.camera.camera, out=out,
                                               root=self.root, rig_url=self.rig.state.url,
                                               camera_spec=self.camera.spec), plan)

    def resume(self, folder) -> bool:
        """Resume an interrupted session folder with the connected rig and open camera."""
        folder = Path(folder)
        return self._launch(lambda S: S.resume(folder, self.rig.driver, self.camera.camera,
                                               rig_url=self.rig.state.url, camera_spec=self.camera.spec),
                            None)

    def _launch(self, make, plan) -> bool:
        refusal = ("a session is already running" if self.running else
                   "connect a rig before running a session" if self.rig.driver is None else
                   "open a camera before running a session" if self.camera.camera is None else None)
        self.refusal = refusal
        if refusal is not None:
            self.log.emit("error", refusal)
            return False
        self._level_times = []
        self._level_start = None
        from ...session import Session

        self._stop = threading.Event()
        self.rows = []
        self.captures_reset.emit()
        self.pipeline = plan.pipeline_options() if plan is not None else None
        self.estimator = plan.estimator_record(self.pipeline) if plan is not None else None
        self.camera.session_active = True
        stop = self._stop

        def run():
            if plan is not None and plan.camera:
                self.camera.reopen_for_session(plan.camera)
            session = make(Session)
            self.session = session
            self.pipeline = session.options
            self.estimator = session.plan.estimator_record(session.options)
            self._event.emit((("opened", session), time.perf_counter()))
            try:
                return session.run(on_event=self._on_event, stop=stop)
            finally:
                session.store.close()

        self._thread = CallbackThread("session", run, self)
        self._thread.ended.connect(self._ended)
        self._thread.crashed.connect(self._crashed)
        self._set_state("running")
        self._thread.start()
        return True

    def pause(self, reason: str = "paused by the operator") -> None:
        if self.session is not None and self.running:
            self.session.pause()
            self.log.emit("warning", f"pausing: {reason}")

    def resume_run(self) -> None:
        if self.session is not None and self.running:
            self.session.resume_run()

    def stop(self, reason: str = "stopped by the operator") -> None:
        """Stop at the next safe point (between shots), without waiting; the folder stays
        resumable. Called by the window's :class:`~blurmeter.gui.stop.StopController` only."""
        if self.running and not self._stop.is_set():
            self._stop.set()
            if self.session is not None:
                self.session.abort()  # the runner's name for "stop as soon as possible"
            self.log.emit("warning", f"session stopping: {reason} (resumable)")

    def _on_event(self, ev) -> None:
        # Session thread: stamp (capture -> overlay latency starts here), hand over, return.
        self._event.emit((ev, time.perf_counter()))

    def _handle(self, item) -> None:
        ev, t_event = item
        if isinstance(ev, tuple) and ev[0] == "opened":
            self.folder = Path(getattr(ev[1], "folder", "") or "")
            self.opened.emit(str(self.folder))
            self.log.emit("info", f"session folder {self.folder}")
            return
        kind, data = ev.kind, ev.data
        if kind == "capture":
            row = capture_row(data, self.folder)
            row["t_frame"] = t_event
            self.rows.append(row)
            self.capture.emit(row)
            self._emit_calibration(str(self.folder))
        elif kind == "progress":
            done, total = int(data["done"]), int(data["total"])
            self.progress.emit(done, total, self.eta_s(total - done))
        elif kind == "paused":
            self._set_state("paused")
            self.log.emit("warning", f"session paused: {data}")
        elif kind == "resumed":
            self._set_state("running")
            self.log.emit("info", "session resumed")
        elif kind == "log":
            level, text = data if isinstance(data, (tuple, list)) else ("info", str(data))
            self.log.emit(level, text)
        elif kind in ("level_started", "level_finished", "level_failed", "delay_trial"):
            self._time_level(kind, data, t_event)
            self.log.emit("error" if kind == "level_failed" else "debug" if kind == "delay_trial"
                          else "info", describe_level_event(kind, data))
        elif kind == "finished":
            self.outcome = f"Finished: {sum(1 for r in self.rows if not r['error'])} images."
            self._set_state("finished")
            self.log.emit("info", "session finished")
            self.finished.emit(data)
        elif kind == "failed":
            self.outcome = f"Failed: {data}"
            self._set_state("failed")
            self.log.emit("error", f"session failed: {data}")
        elif kind == "stopped":
            self.outcome = f"Stopped ({data}); resume it from its folder."
            self._set_state("stopped")
            self.log.emit("warning", f"session {data}; resume it from its folder")

    def _time_level(self, kind, data, t_event) -> None:
        if not isinstance(data, dict):
            return
        if kind == "level_started":
            self._level_start = (t_event, int(data.get("captured") or 0))
        elif kind == "level_finished" and self._level_start is not None:
            t0, before = self._level_start
            taken = int(data.get("captured") or 0) - before
            if taken > 0:
                self._level_times.append((t_event - t0, taken))
            self._level_start = None
        elif kind == "level_failed":
            self._level_start = None

    def eta_s(self, images_left: int) -> float:
        """Seconds left: the images still to take at the pace of the levels run to their end in
        this run (spin-up, settling and delay trials included); NaN before the first one ended."""
        if images_left <= 0:
            return 0.0
        seconds = sum(t for t, _ in self._level_times)
        images = sum(n for _, n in self._level_times)
        return images_left * seconds / images if images else math.nan

    def _emit_calibration(self, folder) -> None:
        if any(not r["error"] for r in self.rows):
            est = self.estimator or {"name": "maq", "unit": "px", "params": {}}
            self.calibration_data.emit(folder, self.pipeline, est)

    def _ended(self, result) -> None:
        self.camera.session_active = False
        if self.current_state in ("running", "paused"):
            self.outcome = "Stopped; it can be resumed from its folder."
            self._set_state("stopped")
            self.log.emit("warning", "session stopped; it can be resumed from its folder")

    def _crashed(self, exc) -> None:
        self.camera.session_active = False
        if self.current_state != "failed":  # a SessionError was already reported as "failed"
            self.outcome = f"Could not run: {exc}"
            self._set_state("failed")
            self.log.emit("error", f"session could not run: {exc}")

    def _set_state(self, state: str) -> None:
        self.current_state = state
        self.state.emit(state)

    # -- browsing -----------------------------------------------------------------------
    def open_finished(self, folder) -> None:
        """Open a session folder read-only (no rig needed): captures, frames, calibration."""
        if self.running:
            self.log.emit("error", "a session is running: stop it before opening another folder")
            return
        self.browser.submit("open", _read_session, Path(folder))

    def _browsed(self, tag, info) -> None:
        self.view, self.folder, self.pipeline = info, info["folder"], info["pipeline"]
        self.estimator = info["estimator"]
        self.rows = info["rows"]
        self.captures_reset.emit()
        for row in self.rows:
            self.capture.emit(row)
        self.log.emit("info", f"opened session {self.folder} ({len(self.rows)} captures, "
                              f"state {info['state']})")
        self.opened.emit(str(self.folder))
        self._set_state("browsing")
        self._emit_calibration(str(self.folder))
        done = sum(1 for r in self.rows if not r["error"])
        self.progress.emit(done, int(info["planned"]), math.nan)
        shown = next((r for r in reversed(self.rows) if r["path"] and not r["error"]), None)
        if shown is not None:  # something to look at straight away: the last good capture
            self.analysis.open_image(shown["path"], label=folder_label(shown))

    def _fail_browse(self, exc) -> None:
        self.log.emit("error", f"cannot open the session: {exc}")

    def shutdown(self) -> None:
        """Stop a running session at its next safe point and join every thread."""
        if self.running:
            self._stop.set()
            self.log.emit("warning", "window closing: stopping the session (resumable)")
            if not self._thread.wait(STOP_WAIT_MS):
                # Still blocked in rig I/O: abort makes the driver calls return.
                if self.session is not None:
                    self.session.abort()
                self._thread.wait(STOP_WAIT_MS)
        self.camera.session_active = False
        self.browser.shutdown()


def folder_label(row) -> str:
    """How a stored capture is named on screen."""
    m = row["measured"]
    return (f"level {row['velocity']:.3f} m/s, image {row['n']}"
            + (f" (measured {m:.3f} m/s)" if math.isfinite(m) else ""))


def describe_level_event(kind: str, data) -> str:
    """One readable log line for a level or delay-trial event (units written out)."""
    if not isinstance(data, dict):
        return f"{kind.replace('_', ' ')}: {data}"
    d = dict(data)
    v = d.get("velocity")
    level = f"level {v:.3f} m/s" if isinstance(v, (int, float)) else "level"
    if kind == "level_started":
        return f"{level} started ({d.get('direction', '?')}, {d.get('planned', '?')} images)"
    if kind == "level_finished":
        parts = [f"{d.get('captured', '?')} captured"]
        if isinstance(d.get("maq_mean"), (int, float)) and math.isfinite(d["maq_mean"]):
            parts.append(f"mean MAQ {d['maq_mean']:.2f} px")
        if isinstance(d.get("delay_ms"), (int, float)):
            parts.append(f"delay {d['delay_ms']:.2f} ms")
        return f"{level} done: " + ", ".join(parts)
    if kind == "level_failed":
        return f"{level} failed: {d.get('reason', '?')}"
    offset = d.get("marker_offset_px")
    where = "marker not in frame" if offset is None else f"marker {offset:+.1f} px from the crop centre"
    return (f"delay trial at {level}: {d.get('delay_ms', math.nan):.2f} ms -> {where}"
            f" ({d.get('outcome', '?')})")


def _read_session(folder: Path) -> dict:
    # The view's SQLite connection belongs to this worker thread: read everything here.
    from ...session import open_session

    view = open_session(folder)
    try:
        plan = view.plan
        return {"folder": folder, "state": view.state, "plan": plan, "planned": plan.total_images,
                "rows": [capture_row(c, folder) for c in view.captures()],
                "pipeline": plan.pipeline_options(), "model": view.model(),
                "estimator": view.estimator(),
                "levels": view.levels()}
    finally:
        view.close()
