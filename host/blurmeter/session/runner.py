"""Running a calibration session: levels, shots, captures, faults (docs/sessions.md).

:class:`Session` is driven from one thread (the CLI's main thread or a Qt worker): :meth:`run`
blocks until the session finishes, fails or is stopped, and reports everything through the
``on_event`` callback (:class:`SessionEvent`); it never prints. :meth:`pause`,
:meth:`resume_run` and :meth:`abort` may be called from any other thread.

Every wait uses the rig's timebase (``rig.clock()`` / ``rig.sleep()``), so a simulated rig at
``speedup=max`` runs a whole sweep in seconds with the same timeouts as a real one (for a real
port that timebase is the monotonic wall clock).
"""

from __future__ import annotations

import json
import math
import os
import threading
import time
from datetime import datetime, timezone
from pathlib import Path
from types import SimpleNamespace
from typing import Callable

from . import _rig
from ._json import to_json_text
from ._rig import BoardReset as _BoardReset
from ._rig import LevelFailed as _LevelFailed
from ._rig import LinkLost as _LinkLost
from ._rig import RigRefused as _RigRefused
from ._rig import RigTimedOut as _RigTimeout
from .autodelay import DelayTuner, marker_offset_px
from .events import CaptureRecord, SessionError, SessionEvent
from .plan import Plan, load_plan
from .store import PLAN_NAME, SessionStore, StoreError

__all__ = ["Session", "default_folder"]

_LOCK_NAME = "session.lock"
#: Board resets tolerated within one level before the level is given up.
MAX_LEVEL_RESTARTS = 3
_POLL_S = 0.02


class _Stop(Exception):
    pass


class _ShotFailed(Exception):
    def __init__(self, kind: str, detail: str, seq=None):
        super().__init__(detail)
        self.kind = kind
        self.seq = seq


def default_folder(plan: Plan, root="runs") -> Path:
    """``runs/<name>-<UTC time>/`` (seconds resolution; a suffix makes it unique)."""
    stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%SZ")
    base = Path(root) / f"{plan.name}-{stamp}"
    folder, k = base, 1
    while folder.exists():
        k += 1
        folder = base.with_name(f"{base.name}-{k}")
    return folder


class _FolderLock:
    """An exclusive ``flock`` on ``session.lock``: one runner per session, and a crashed runner's
    lock vanishes with its process (that is how ``interrupted`` is told from ``running``)."""

    def __init__(self, folder: Path):
        self.path = Path(folder) / _LOCK_NAME
        self.fd = None

    def acquire(self) -> None:
        import fcntl

        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            raise SessionError(f"session {self.path.parent} is being run by another process", "busy") from None
        os.ftruncate(fd, 0)
        os.write(fd, str(os.getpid()).encode())
        self.fd = fd

    def release(self) -> None:
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None


def folder_is_locked(folder) -> bool:
    """True while some process runs the session in ``folder``."""
    import fcntl

    path = Path(folder) / _LOCK_NAME
    if not path.exists():
        return False
    fd = os.open(path, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except OSError:
        return True
    finally:
        os.close(fd)
    return False


class Session:
    """One session folder being run against a rig and a camera."""

    def __init__(self, store: SessionStore, plan: Plan, rig, camera, *, rig_url: str = "",
                 camera_spec: str = ""):
        self.store = store
        self.plan = plan
        self.rig = rig
        self.camera = camera
        self.rig_url = rig_url
        self.camera_spec = camera_spec
        self.options = plan.pipeline_options()
        self.estimator = plan.make_estimator(self.options)
        self._pause = threading.Event()
        self._stop = threading.Event()
        self._queue: list = []
        self._qlock = threading.Lock()
        self._emit: Callable[[SessionEvent], None] = lambda e: None
        self._tuner: DelayTuner | None = None
        self._t0 = 0.0
        self._done_this_run = 0
        self._resume_notes: list[str] = []
        self._resumed_from = ""
        #: The level whose stable speed readings are being collected, ``(index, m/s)``, and them.
        self._reading_level: tuple[int, float] | None = None
        self._readings: list[list[float]] = []

    # -- construction ---------------------------------------------------------------------
    @classmethod
    def create(cls, plan: Plan, rig, camera, out=None, *, root="runs", rig_url: str = "",
               camera_spec: str = "") -> "Session":
        """A new session folder (``out``, or ``runs/<name>-<UTC>/``) with the plan as run."""
        from ..sim import level_folder_names

        # Judged before anything moves or is written: a plan the board cannot run, or a [rig]
        # setting it refuses, leaves no folder behind.
        problem = _rig.limits_problem(plan, rig)
        if problem is not None:
            raise SessionError(f"plan {plan.name}: {problem}", "plan")
        try:
            _rig.push_plan_settings(plan, rig)
        except (_RigRefused, _LinkLost, _BoardReset, _LevelFailed) as exc:
            raise SessionError(str(exc), "plan") from None
        folder = Path(out) if out is not None else default_folder(plan, root)
        # The plan as run: the estimator's exposure from the camera unless the plan sets it.
        planned = plan
        plan, exposure_note = plan.as_run().with_camera_exposure(
            camera.describe() if hasattr(camera, "describe") else {})
        directions = [plan.direction_for(i) for i in range(len(plan.levels))]
        try:
            store = SessionStore.create(
                folder, name=plan.name, plan_toml=plan.to_toml(), levels=plan.levels,
                folders=level_folder_names(list(plan.levels)), directions=directions,
                per_level=plan.per_level, rig_url=rig_url, camera_spec=camera_spec,
                camera_info=_camera_info(camera, plan), banner=_banner(rig))
            store.log("info", f"session created: rig {rig_url or '-'}, camera {camera_spec or '-'}, "
                              f"{len(plan.levels)} level(s) x {plan.per_level}")
        except StoreError as exc:
            raise SessionError(str(exc), exc.kind) from None
        if exposure_note:
            try:
                store.log("info" if plan.estimator_params != planned.estimator_params else "warning",
                          exposure_note)
            except StoreError as exc:
                raise SessionError(str(exc), exc.kind) from None
        return cls(store, plan, rig, camera, rig_url=rig_url, camera_spec=camera_spec)

    @classmethod
    def resume(cls, folder, rig, camera, *, rig_url: str = "", camera_spec: str = "") -> "Session":
        """Reopen an interrupted or failed session; it continues after its last committed capture."""
        folder = Path(folder)
        # Judged read-only first: opening read-write migrates an older database, which must not
        # happen under another runner nor to a session that is refused anyway.
        try:
            probe = SessionStore(folder, readonly=True)
        except StoreError as exc:
            raise SessionError(str(exc), "state") from None
        try:
            row = probe.session_row()
            state, old_reason = row["state"], row["reason"]
            old_rig, old_camera = row["rig_url"], row["camera_spec"]
            n_kept = len(probe.captures())
        finally:
            probe.close()
        if state == "finished":
            raise SessionError(f"session {folder} is finished; nothing to resume "
                               "(start a new one with 'blurmeter session run')", "state")
        if folder_is_locked(folder):
            raise SessionError(f"session {folder} is being run by another process", "busy")
        plan = load_plan(folder / PLAN_NAME).as_recorded()
        installed = plan.as_run().estimator_revision
        if plan.estimator_revision != installed:
            # The new captures would be on another scale than the committed ones.
            raise SessionError(
                f"session {folder} was measured with {plan.estimator} revision {plan.estimator_revision}; "
                f"this blurmeter's {plan.estimator} is revision {installed}, whose values are on another "
                "scale: the session cannot be continued with it; start a new session", "state")
        try:
            store = SessionStore(folder)
        except StoreError as exc:
            raise SessionError(str(exc), exc.kind) from None
        session = cls(store, plan, rig, camera, rig_url=rig_url, camera_spec=camera_spec)
        try:
            from .measure import backfill_captures

            notes = list(store.migrated)
            notes += backfill_captures(store, session.options, session.estimator)
            notes += store.reconcile()
            for level in store.levels():
                # Resuming is the operator's "the cause is fixed": failed levels get another go.
                if level["status"] == "failed":
                    # Kept in the level's reason until it is done, and in the log for good.
                    store.set_level(level["level_index"], status="pending",
                                    reason=f"failed before: {level['reason']}; trying again")
                    notes.append(f"level {level['velocity']:g} m/s failed before ({level['reason']}); "
                                 "trying it again")
            for note in notes:
                store.log("warning", note)
            was = f"{state}" + (f" ({old_reason})" if old_reason else "")
            changed = "".join(
                f"; {what} {new} (before: {old})" for what, new, old in
                (("rig", rig_url, old_rig), ("camera", camera_spec, old_camera)) if new != old)
            store.log("info", f"resumed: the session was {was}; {n_kept} capture(s) kept{changed}")
            store.set_connection(rig_url, camera_spec, _camera_info(camera, plan), _banner(rig),
                                 action="resume")
            session._resumed_from = was
        except StoreError as exc:
            raise SessionError(str(exc), exc.kind) from None
        session._resume_notes = notes
        return session

    @property
    def folder(self) -> Path:
        return self.store.folder

    # -- control (any thread) -------------------------------------------------------------
    def pause(self) -> None:
        """Hold before the next shot (the motor keeps its speed)."""
        self._pause.set()

    def resume_run(self) -> None:
        """Continue after :meth:`pause`."""
        self._pause.clear()

    def abort(self) -> None:
        """Stop as soon as possible; the session stays resumable."""
        self._stop.set()
        self._pause.clear()

    # -- running --------------------------------------------------------------------------
    def run(self, on_event: Callable[[SessionEvent], None] | None = None,
            stop: threading.Event | None = None) -> dict | None:
        """Run the remaining levels, then fit and store the calibration.

        Returns the ``summary.json`` document of the calibration, or None when stopped.

        Raises
        ------
        SessionError
            The session cannot go on (disk full, port gone for good, a level failed with
            ``on_unstable = "stop"``); it is recorded and the folder can be resumed.
        """
        self._emit = on_event or (lambda e: None)
        if stop is not None:
            self._stop = stop
        lock = _FolderLock(self.folder)
        lock.acquire()
        unsubscribe = self.rig.subscribe(self._on_rig)
        self.camera.on_log = lambda level, text: self._log(level, text)
        self._t0 = time.monotonic()
        self._done_this_run = 0
        try:
            self._set_state("running", f"resumed; before: {self._resumed_from}" if self._resumed_from else "")
            for note in self._resume_notes:
                self._emit(SessionEvent("log", ("warning", note)))
            self._safe_call(self.rig.clear)  # a latched fault from before: resuming is the operator's call
            self._push_rig_settings()
            problem = _rig.limits_problem(self.plan, self.rig)
            if problem is not None:  # checked at creation; a resume may meet another board
                raise SessionError(f"plan {self.plan.name}: {problem}", "plan")
            self._motor_model()
            self._tuner = self._make_tuner()
            self._progress()
            for level in self.store.levels():
                if level["status"] in ("done", "failed"):
                    continue
                self._run_level(level["level_index"])
            return self._finish()
        except _Stop:
            self._safe_motor_stop()
            self._set_state("interrupted", "stopped by the operator")
            self._emit(SessionEvent("stopped", "stopped by the operator"))
            return None
        except SessionError as exc:
            self._safe_motor_stop()
            try:
                self.store.set_state("failed", str(exc))
            except StoreError:
                pass  # the disk is full: the state stays 'running', shown as interrupted
            self._emit(SessionEvent("failed", str(exc)))
            raise
        finally:
            unsubscribe()
            lock.release()

    # -- levels ---------------------------------------------------------------------------
    def _run_level(self, i: int) -> None:
        restarts = 0
        while True:
            try:
                self._level_body(i)
                return
            except _LinkLost as exc:
                self._wait_for_port(str(exc))
            except _BoardReset as exc:
                restarts += 1
                self._log("warning", f"level {self._v(i):g} m/s: {exc}; spinning up again "
                                     f"({restarts}/{MAX_LEVEL_RESTARTS})")
                if restarts > MAX_LEVEL_RESTARTS:
                    return self._level_failed(i, f"the board reset {restarts} times during the level")
            except (_LevelFailed, _RigRefused) as exc:
                return self._level_failed(i, str(exc))

    def _v(self, i: int) -> float:
        return float(self.plan.levels[i])

    def _level_failed(self, i: int, reason: str) -> None:
        self._check_stop()  # a failure caused by the operator's stop is the stop, never recorded
        self._safe_call(self.rig.abort)
        self._db(self.store.set_level, i, status="failed", reason=reason)
        self._log("error", f"level {self._v(i):g} m/s failed: {reason}")
        self._emit(SessionEvent("level_failed", {"level_index": i, "velocity": self._v(i), "reason": reason}))
        self._progress()
        if self.plan.on_unstable == "stop":
            raise SessionError(f"level {self._v(i):g} m/s failed: {reason} (plan: on_unstable = \"stop\"); "
                               "fix the cause, then 'blurmeter session resume' tries it again (what is "
                               "captured is kept)", "unstable")

    def _level_body(self, i: int) -> None:
        self._check_stop()  # no "level started" after a stop
        v = self._v(i)
        direction = self.plan.direction_for(i)
        self._reading_level, self._readings = None, []
        self._drain()
        self._db(self.store.set_level, i, status="running")
        self._emit(SessionEvent("level_started", {"level_index": i, "velocity": v, "direction": direction,
                                                  "planned": self.plan.per_level,
                                                  "captured": self.store.captured_count(i)}))
        manual = v <= 0
        if manual:
            self._spin_down()
        else:
            self._rig(self.rig.set_speed, v, direction)
            try:
                status = self._settle(v)
            except _RigTimeout:
                st = self._safe_call(self.rig.status)
                last = f"; last measured {st.measured_mps:.3f} m/s" if st is not None else ""
                self._drain()
                raise _LevelFailed(f"not stable within {self.plan.settle_timeout_s:g} s at {v:g} m/s "
                                   f"(tolerance {_rig.setting_value(self.rig, 'tol'):g} m/s){last}") from None
            self._drain()
            self._db(self.store.set_level, i, stable_mps=status.measured_mps)
            self._begin_readings(i, v, status)
        delay = self._delay_for(i, v, direction, manual)
        self._db(self.store.set_level, i, delay_ms=delay)
        while self.store.captured_count(i) < self.plan.per_level:
            self._control()
            delay = self._capture(i, self.store.next_n(i), delay, manual, direction)
        self._db(self.store.set_level, i, status="done", reason="")
        captured = self.store.captures(i)
        maqs = [c["maq"] for c in captured if not c["error"] and c["maq"] is not None and math.isfinite(c["maq"])]
        values = [c["value"] for c in captured if not c["error"] and c["value"] is not None]
        self._emit(SessionEvent("level_finished", {
            "level_index": i, "velocity": v, "captured": len(captured), "delay_ms": delay,
            "maq_mean": sum(maqs) / len(maqs) if maqs else math.nan,
            "estimator": self.estimator.name, "unit": self.estimator.unit,
            "value_mean": sum(values) / len(values) if values else math.nan}))

    def _settle(self, v: float):
        """``wait_stable``, and a STATUS that agrees: the right target, measured within ``tol``.

        A stable flag read just after a new SPEED can still belong to the previous level.
        """
        tol = _rig.setting_value(self.rig, "tol")
        end = self.rig.clock() + self.plan.settle_timeout_s
        while True:
            left = end - self.rig.clock()
            if left <= 0:
                raise _RigTimeout("not stable")
            status = self._rig(self.rig.wait_stable, left, timeout=_RigTimeout)
            if abs(status.target_mps - v) < 5e-4 and abs(status.measured_mps - v) <= tol + 5e-4:
                return status
            self._wait(0.1)

    def _spin_down(self) -> None:
        """Level 0: motor off, wait until the tachometer reads 0 (the shots are manual FIREs)."""
        self._rig(self.rig.set_speed, 0.0)
        end = self.rig.clock() + self.plan.settle_timeout_s
        while True:
            st = self._rig(self.rig.status)
            if st.measured_mps == 0.0:
                return
            if self.rig.clock() > end:
                raise _LevelFailed(f"the rod did not stop within {self.plan.settle_timeout_s:g} s "
                                   f"(measured {st.measured_mps:.3f} m/s)")
            self._wait(0.25)

    def _delay_for(self, i: int, v: float, direction: str, manual: bool) -> float:
        fixed = self.plan.fixed_delay_for(v)
        if manual:
            # FIRE ignores the delay; record the setting the board has.
            return fixed if fixed is not None else self._current_delay()
        if fixed is not None:
            self._rig(self.rig.set_delay, fixed)
            return fixed
        return self._tune_delay(i, v, direction)

    def _current_delay(self) -> float:
        try:
            return float(self._rig(self.rig.get, "delay_ms"))
        except (ValueError, TypeError):
            return 0.0

    def _make_tuner(self) -> DelayTuner:
        tuner = DelayTuner(self.plan.auto_delay, start_ms=self._current_delay())
        for level in self.store.levels():  # levels tuned before a resume still inform the model
            if level["status"] == "done" and level["velocity"] > 0 and level["delay_ms"] is not None:
                tuner.tuned.append((level["stable_mps"] or level["velocity"], level["delay_ms"]))
        return tuner

    def _tune_delay(self, i: int, v: float, direction: str, start_ms: float | None = None) -> float:
        settings = self.plan.auto_delay
        delay = self._tuner.begin_level(v, direction, start_ms=start_ms)
        last = "no probe"
        for _ in range(settings.max_tries):
            self._control()
            self._rig(self.rig.set_delay, delay)
            try:
                shot, frame = self._shot(manual=False)
            except _ShotFailed as exc:
                self._db(self.store.add_delay_trial, i, delay, exc.seq, None, None, "no-image")
                last = str(exc)
                continue
            offset, _ = marker_offset_px(frame.image, self.options)
            outcome, nxt = self._tuner.observe(delay, shot.measured_mps, offset)
            self._db(self.store.add_delay_trial, i, delay, shot.seq, shot.measured_mps, offset, outcome)
            self._emit(SessionEvent("delay_trial", {"level_index": i, "velocity": v, "delay_ms": delay,
                                                    "marker_offset_px": offset, "outcome": outcome}))
            if outcome == "centred":
                self._log("info", f"level {v:g} m/s: delay {delay:.3f} ms centres the marker "
                                  f"({offset:+.1f} px)")
                return delay
            last = "marker not in the frame" if offset is None else f"marker {offset:+.1f} px off centre"
            delay = nxt
        if self._tuner.below_zero:
            # No delay can help then: the marker passes the camera before a shot at 0 ms opens.
            raise _LevelFailed(
                f"automatic delay did not centre the marker in {settings.max_tries} probe shots "
                f"(last: {last}); the probes reached 0 ms, so at {v:g} m/s the marker likely needs a "
                "negative delay: it passes the camera's axis sooner after the beam break than the "
                "shutter opens, and no delay_ms or max_tries can fix that: move the camera further "
                "downstream of the beam (sim://: camera_mm), use a camera with less shutter "
                "latency, or leave this level out")
        raise _LevelFailed(f"automatic delay did not centre the marker in {settings.max_tries} probe shots "
                           f"(last: {last}); set delay_ms by hand or raise [auto_delay] max_tries")

    # -- shots ----------------------------------------------------------------------------
    def _capture(self, i: int, n: int, delay: float, manual: bool, direction: str) -> float:
        """Take image ``n`` of level ``i``; returns the delay in use afterwards."""
        last = ""
        check = self.plan.marker_check_px
        retune = not manual and self.plan.delay_ms == "auto" and check > 0
        for attempt in range(self.plan.retries + 1):
            try:
                shot, frame = self._shot(manual=manual)
            except _ShotFailed as exc:
                last = str(exc)
                self._db(self.store.add_attempt, i, n, exc.seq, exc.kind, last)
                self._log("warning", f"level {self._v(i):g} m/s image {n}: {last} "
                                     f"(attempt {attempt + 1}/{self.plan.retries + 1})")
                continue
            marker = marker_offset_px(frame.image, self.options)
            offset = marker[0]
            if retune and (offset is None or abs(offset) > check):
                # The marker drifted (the camera was bumped, the latency changed): with the
                # automatic delay, tune again and retake rather than store an unusable image.
                last = ("marker not in the frame" if offset is None else
                        f"marker {offset:+.0f} px from the crop centre")
                self._db(self.store.add_attempt, i, n, shot.seq, "off-centre", last)
                self._log("warning", f"level {self._v(i):g} m/s image {n}: {last}; tuning the delay again")
                self._tuner.forget(self._v(i))
                delay = self._tune_delay(i, self._v(i), direction, start_ms=delay)
                self._db(self.store.set_level, i, delay_ms=delay)
                continue
            self._commit(i, n, shot, frame, direction, marker)
            return delay
        raise _LevelFailed(f"image {n}: no usable image after {self.plan.retries + 1} attempts (last: {last})")

    def _shot(self, *, manual: bool):
        """Arm (or FIRE at level 0), wait for the SHOT event, get its frame."""
        from ..camera import CameraError
        from ..rig import FaultEvent, ShotEvent

        self._drain()
        self._wait_trigger_idle()
        self.camera.expect()
        try:
            self._rig(self.rig.fire if manual else (lambda: self.rig.arm(1)))
        except _RigRefused as exc:
            raise _ShotFailed("rig-error", str(exc)) from None
        budget = self.plan.settle_timeout_s + 5.0 + sum(
            _rig.setting_s(self.rig, k) for k in ("focus_ms", "delay_ms", "pulse_ms", "edge_to_ms"))
        end = self.rig.clock() + budget
        shot = None
        while shot is None:
            self._check_stop()
            for msg in self._take():
                self._handle_link(msg)
                if isinstance(msg, ShotEvent):
                    shot = msg
                    break
                if isinstance(msg, FaultEvent):
                    self._fault(msg)
            if shot is None:
                if self.rig.clock() > end:
                    self._safe_call(self.rig.abort)
                    raise _ShotFailed("no-shot", f"no shutter event within {budget:.0f} s")
                self._wait(_POLL_S)
        try:
            frame = self.camera.capture(shot, self.plan.shot_timeout_s)
        except CameraError as exc:
            raise _ShotFailed("no-image" if exc.kind == "timeout" else exc.kind, str(exc), shot.seq) from None
        return shot, frame

    def _wait_trigger_idle(self) -> None:
        """The previous shot's pulse and focus release must end before the next ARM (else ERR 7)."""
        end = self.rig.clock() + _rig.setting_s(self.rig, "pulse_ms") + _rig.setting_s(self.rig, "release_ms") + 2.0
        while True:
            st = self._rig(self.rig.status)
            self._note_reading(st)
            if st.trigger_state == "IDLE" or self.rig.clock() > end:
                return
            self._wait(_POLL_S)

    def _fault(self, msg) -> None:
        name = msg.fault
        if name in ("STABLE_TIMEOUT", "EDGE_TIMEOUT", "NO_SHUTTER"):
            raise _ShotFailed("no-shot", f"the rig gave up the shot: {name}")
        if name in ("STALL", "OVERSPEED"):
            # A mechanical problem: going on would drive the motor into it again.
            raise SessionError(f"rig fault {name}: the board switched the motor off and latched the "
                               "fault; check the rod and motor, then 'blurmeter session resume' "
                               "(it clears the latch)", "rig")
        if name == "WATCHDOG":
            raise _BoardReset("the board's host-silence watchdog stopped the motor")
        self._log("warning", f"rig fault {name}")

    def _commit(self, i: int, n: int, shot, frame, direction: str, marker) -> None:
        from ..sim import encode_jpeg
        from .measure import measure_capture

        m = measure_capture(frame.image, self.options, self.estimator)
        error = m["error"]
        offset, centre = marker
        check = self.plan.marker_check_px
        if not error and check > 0:
            if centre is None:
                error = "marker not found in the frame"
            elif abs(offset) > check:
                error = (f"marker {offset:+.0f} px from the crop centre (limit +-{check:g} px): wrong "
                         "trigger delay?")
        data = frame.data if frame.data is not None else encode_jpeg(frame.image, 95)
        suffix = frame.suffix if frame.data is not None else ".jpg"
        level = self.store.levels()[i]
        row = {
            "level_index": i, "n": n, "velocity": self._v(i), "set_mps": float(shot.target_mps),
            "measured_mps": float(shot.measured_mps), "slot_mps": _opt_float(_slot_speed(shot)),
            "delay_ms": float(shot.delay_ms), "actual_delay_ms": _opt_float(shot.actual_delay_ms),
            "manual": int(bool(shot.manual)), "direction": direction, "seq": int(shot.seq),
            "t_rig_s": _opt_float(frame.t_s), "file": self.store.image_relpath(level["folder"], n, suffix),
            **{k: m[k] for k in ("maq", "maq_std", "valid_mape", "valid_rope", "valid_maq", "reason",
                                 "crop_marker_offset_px", "estimator", "value", "unit", "measurable",
                                 "estimator_reason")},
            "marker_x": centre[0] if centre else None, "marker_y": centre[1] if centre else None,
            "marker_offset_px": offset, "error": error,
            "meta_json": json.dumps(_jsonable({**frame.meta, "marker_contrast": m["marker_contrast"],
                                               "marker_clutter": m["marker_clutter"]})),
        }
        try:
            cid = self.store.commit_capture(row, data)
        except StoreError as exc:
            raise SessionError(str(exc), exc.kind) from None
        self._store_readings(i)
        record = CaptureRecord.from_row(self.store.conn.execute("SELECT * FROM captures WHERE id = ?",
                                                                (cid,)).fetchone())
        self._done_this_run += 1
        self._emit(SessionEvent("capture", record))
        if error:
            self._log("warning", f"{row['file']}: {error}")
        self._progress()

    # -- rig plumbing ---------------------------------------------------------------------
    def _on_rig(self, msg) -> None:  # reader thread: never block
        with self._qlock:
            self._queue.append(msg)

    def _take(self) -> list:
        from ..rig import Telemetry

        with self._qlock:
            out, self._queue = self._queue, []
        for msg in out:
            if isinstance(msg, Telemetry):
                self._note_reading(msg)
        return out

    # -- the level's speed readings while stable (docs/reference.md) ------------------------
    def _begin_readings(self, i: int, v: float, status) -> None:
        """Start collecting level ``i``'s readings (after a resume or a re-spin, on top of the
        ones it stored before: the same level, the same set speed)."""
        try:
            before = json.loads(self.store.levels()[i]["stable_readings_json"] or "[]")
        except (KeyError, IndexError, TypeError, ValueError):
            before = []
        self._reading_level, self._readings = (i, v), list(before)
        self._note_reading(status)

    def _note_reading(self, st) -> None:
        """Keep a STATUS or TEL reading of the current level taken while the board says stable
        at the level's target; others (spin-up, another level, level 0) say nothing about it.

        At most one per slot period: the board's average only changes at a beam break, so the
        20 ms polls before a shot would repeat one value and fake a zero spread."""
        from ..calibration.reference import slot_arc_from_banner

        if self._reading_level is None or not getattr(st, "stable", False):
            return
        v = self._reading_level[1]
        if abs(float(st.target_mps) - v) >= 5e-4:
            return
        now = float(self.rig.clock())
        if self._readings and now - self._readings[-1][0] < slot_arc_from_banner(_banner(self.rig)) / v:
            return
        self._readings.append([round(now, 6), float(st.measured_mps)])

    def _store_readings(self, i: int) -> None:
        from ..calibration.reference import stability_spread

        if self._reading_level is None or self._reading_level[0] != i or not self._readings:
            return
        n, mean, sd = stability_spread([r[1] for r in self._readings])
        times = [r[0] for r in self._readings]
        self._db(self.store.set_level, i, stable_readings_json=json.dumps(self._readings), stable_n=n,
                 stable_mean_mps=mean, stable_sd_mps=None if math.isnan(sd) else sd,
                 stable_window_s=max(times) - min(times))

    def _handle_link(self, msg) -> None:
        from ..rig import Info, LinkEvent

        if isinstance(msg, LinkEvent):
            if msg.kind == "garbage":
                self._log("warning", f"rig sent a malformed line, ignored: {msg.detail}")
            elif msg.kind == "lost":
                raise _LinkLost(msg.detail or "port lost")
            elif msg.kind in ("reset", "restored"):
                raise _BoardReset(f"the board reset ({msg.detail or msg.kind}); its settings were re-sent")
        elif isinstance(msg, Info) and str(getattr(msg, "kind", "")).upper() == "RESET":
            raise _BoardReset(f"the board reported #RESET ({','.join(getattr(msg, 'args', ()) or ())})")

    def _drain(self) -> None:
        """Act on queued link events (raise for lost/reset); drop the rest."""
        for msg in self._take():
            self._handle_link(msg)
        if not getattr(self.rig, "connected", True):
            raise _LinkLost("the rig is not connected")

    def _rig(self, fn, *args, timeout=None):
        """``fn(*args)`` on the rig, its errors as the session's (:func:`_rig.call`): a STALL or
        OVERSPEED fault ends the session, a wait that may run out raises ``timeout``."""
        self._check_stop()

        def on_fault(name: str) -> None:
            if name in ("STALL", "OVERSPEED"):
                self._fault(SimpleNamespace(fault=name))

        try:
            return _rig.call(self.rig, fn, *args, timeout=timeout, on_fault=on_fault)
        except _LevelFailed:
            self._check_stop()  # the operator's STOP (HALT) failing a pending wait is the stop
            self._drain()  # a reset or a lost port behind the failure is the story to tell
            raise
        except Exception:
            # e.g. a timeout of a wait the HALT cut short: the stop arriving, not a fault
            self._check_stop()
            raise

    def _safe_call(self, fn, *args):
        from ..rig import RigError

        try:
            return fn(*args)
        except RigError:
            return None

    def _safe_motor_stop(self) -> None:
        self._safe_call(self.rig.stop)

    def _push_rig_settings(self) -> None:
        try:
            _rig.push_plan_settings(self.plan, self.rig)
        except _RigRefused as exc:
            raise SessionError(str(exc), "plan") from None

    def _motor_model(self) -> None:
        """TUNE if the plan says ``[rig] tune = "auto"`` and the board has no valid record, then
        the motor model in use into the session's log (docs/sessions.md)."""
        from ..rig import RigError

        banner = getattr(self.rig, "banner", None)
        if banner is None or banner.protocol_version < 3:
            return  # no TUNE before protocol 3: the firmware's built-in controller
        record = getattr(self.rig, "tune_record", None)
        source = {"OK": "the board's TUNE record", "BAD": "the board's defaults (its TUNE record "
                  "is damaged)", "NONE": "the board's defaults (never tuned)"}.get(record, "the board")
        try:
            if self.plan.rig_tune == "auto" and record in ("NONE", "BAD"):
                self._log("info", f"rig: no valid TUNE record ({record}): tuning the motor "
                                  "(at most 30 s)")
                r = self.rig.tune()
                source = f"TUNE run now, in {r.duration_s:.1f} s"
            model = [self.rig.get(k) for k in ("motor_gain", "motor_deadband", "motor_tau_ms")]
        except RigError as exc:
            raise SessionError(f"rig: {exc}", "rig") from None
        tau = "not known" if model[2] == "0" else f"{model[2]} ms"
        self._log("info", f"rig: motor model from {source}: gain {model[0]} mm/s per count, "
                          f"dead band {model[1]} counts, tau {tau}")

    def _wait(self, seconds: float) -> None:
        try:
            self.rig.sleep(seconds)
        except Exception:  # noqa: BLE001 - a disconnected sim clock must not end the session here
            time.sleep(min(seconds, 0.05))

    def _wait_for_port(self, detail: str) -> None:
        timeout = self.plan.reconnect_timeout_s
        text = f"rig port lost ({detail}); waiting up to {timeout:g} s for it to come back"
        self._log("warning", text)
        self._emit(SessionEvent("paused", text))
        # Rig time, like every other wait (a simulated unplug lasts simulated seconds); the wall
        # clock only backs it up in case a simulated clock stands still.
        t_end = self.rig.clock() + timeout
        wall_end = time.monotonic() + timeout + 60.0
        while not getattr(self.rig, "connected", False):
            self._check_stop()
            if self.rig.clock() > t_end or time.monotonic() > wall_end:
                raise SessionError(f"the rig port did not come back within {timeout:g} s ({detail}); "
                                   "everything captured is saved: reconnect, then run "
                                   f"'blurmeter session resume {self.folder}'", "rig")
            self._wait(0.05)
        self._take()
        self._log("info", "rig port is back; the level spins up again")
        self._emit(SessionEvent("resumed", "rig port is back"))

    # -- control --------------------------------------------------------------------------
    def _check_stop(self) -> None:
        if self._stop.is_set():
            raise _Stop()

    def _control(self) -> None:
        self._check_stop()
        if self._pause.is_set():
            self._emit(SessionEvent("paused", "paused by the operator"))
            while self._pause.is_set():
                self._check_stop()
                self._wait(0.1)
            self._emit(SessionEvent("resumed", "resumed by the operator"))

    # -- bookkeeping ----------------------------------------------------------------------
    def _db(self, fn, *args, **kw):
        try:
            return fn(*args, **kw)
        except StoreError as exc:
            raise SessionError(str(exc), exc.kind) from None

    def _set_state(self, state: str, reason: str = "") -> None:
        self._db(self.store.set_state, state, reason)

    def _log(self, level: str, text: str) -> None:
        try:
            self.store.log(level, text)
        except StoreError:
            pass  # a full disk must not hide the message itself
        self._emit(SessionEvent("log", (level, text)))

    def _progress(self) -> None:
        # Images, not attempts: a failed level counts what it captured, and its missing images
        # leave the total (they will not be taken).
        total = done = 0
        for level in self.store.levels():
            captured = self.store.captured_count(level["level_index"])
            done += captured
            total += captured if level["status"] == "failed" else self.plan.per_level
        elapsed = time.monotonic() - self._t0
        rate = self._done_this_run / elapsed if elapsed > 0 and self._done_this_run else 0.0
        eta = (total - done) / rate if rate > 0 else math.nan
        self._emit(SessionEvent("progress", {"done": done, "total": total, "eta_s": eta}))

    def _finish(self) -> dict:
        from .results import fit_model, reference_context, summarize_captures

        self._safe_motor_stop()
        captures = self.store.captures()
        p = self.plan
        estimator = p.estimator_record(self.options)
        fit = {"degree": p.degree, "max_velocity": p.max_velocity, "estimator": estimator,
               "velocity": p.velocity, **reference_context(self.store)}
        summary = summarize_captures(self.folder, captures, self.options, **fit)
        model, error = fit_model(self.folder, captures, self.options, **fit)
        self._db(self.store.add_calibration, len(captures), summary,
                 model.to_dict() if model is not None else None, error or summary.get("calibration_error", ""))
        failed = [lv for lv in self.store.levels() if lv["status"] == "failed"]
        self._set_state("finished", f"{len(failed)} level(s) failed" if failed else "")
        self._emit(SessionEvent("finished", summary))
        return summary


def _slot_speed(shot):
    """Protocol 2's extra SHOT field (speed over the last slot interval), when the board sends it."""
    for name in ("slot_mps",):
        value = getattr(shot, name, None)
        if value is not None:
            return value
    return None


def _opt_float(value):
    return None if value is None else float(value)


def _jsonable(meta: dict) -> dict:
    return json.loads(to_json_text(meta or {}))


def _banner(rig) -> str:
    b = getattr(rig, "banner", None)
    if b is None:
        return ""
    try:
        return (f"#BLURMETER,{b.firmware_version},PROTO,{b.protocol_version},SLOTS,{b.slots_per_rev},"
                f"RADIUS_MM,{b.radius_mm}")
    except AttributeError:
        return str(b)


def _camera_info(camera, plan: Plan) -> dict:
    info = dict(camera.describe()) if hasattr(camera, "describe") else {}
    info["plan"] = dict(plan.camera)
    return info
