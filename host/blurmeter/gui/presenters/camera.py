"""The camera as the window sees it: open a source, take a shot, hand the frame to analysis.

Outside a session the operator's shots (``Capture``: one beam-timed shot while the rod
spins, a manual FIRE at rest; or shots the rig fires while armed)
are fetched here on the ``camera`` worker: ``cam.expect()`` before the shutter, then
``cam.capture(shot, timeout)`` once the rig reports the shot. During a session the session
owns the camera and this presenter stays out of the way.
"""

from __future__ import annotations

import threading
import time

from PySide6.QtCore import QObject, Signal

from .. import _analysis_process
from ..workers import JobThread

__all__ = ["CameraPresenter"]

CAPTURE_TIMEOUT_S = 10.0
#: How long a capture on a spinning rod waits for the speed to settle (rig time).
STABLE_TIMEOUT_S = 30.0


class CameraPresenter(QObject):
    """Signals: ``opened(str)``, ``closed()``, ``frame(object, str, float, dict)``
    (image, label, t_frame, meta), ``log(level, text)``."""

    opened = Signal(str)
    closed = Signal()
    waiting = Signal(str)  # the camera is waiting for its image (text), "" when it is no longer
    frame = Signal(object, str, float, dict)
    log = Signal(str, str)

    def __init__(self, rig, parent=None):
        super().__init__(parent)
        self.rig = rig
        self.camera = None
        self.spec = ""
        self.session_active = False  # a running session owns the camera
        self.worker = JobThread("camera", self)
        self.worker.done.connect(self._done)
        self.worker.failed.connect(self._failed)
        rig.shot.connect(self._rig_shot)

    def open(self, spec: str) -> None:
        self.worker.submit("open", self._open, spec)

    def _open(self, spec, settings=None):
        from ...camera import open_camera

        if self.camera is not None:
            self.camera.close()
            self.camera = None
        cam = open_camera(spec, rig=self.rig.driver, settings=settings or None)
        cam.on_log = lambda level, text: self.log.emit(level, text)
        # Renders and decodes run in the analysis processes, not under this process's lock.
        cam.offload = _analysis_process.run
        # Set here, in the worker, so a capture queued right behind this job finds it.
        self.camera, self.spec = cam, spec
        return cam, spec

    def reopen_for_session(self, settings: dict):
        """Reopen the current source with a plan's ``[camera]`` settings (called by the session
        thread while the session owns the camera, so no shot of ours can be using it)."""
        cam, _ = self._open(self.spec, settings)
        self.log.emit("info", f"camera {self.spec} reopened with the plan's settings "
                              + ", ".join(f"{k}={v}" for k, v in settings.items()))
        return cam

    def close(self) -> None:
        self.worker.submit("close", self._close)

    def _close(self):
        cam, self.camera = self.camera, None
        if cam is not None:
            cam.close()

    def capture(self) -> bool:
        """Take one shot and fetch its frame: beam-timed while the rod spins, manual at rest."""
        if self.camera is None:
            self.log.emit("error", "open a camera first")
            return False
        if self.rig.driver is None:
            self.log.emit("error", "connect a rig first: the camera is triggered by the rig")
            return False
        return self.worker.submit("capture", self._one_shot)

    def _one_shot(self):
        # A manual FIRE opens the shutter wherever the marker happens to be: on a spinning rod
        # the frame would show it anywhere or nowhere. While the rod spins, one armed shot is
        # timed from the beam break with the trigger delay, as a session's shots are, so the
        # marker is where the delay puts it; FIRE is kept for a rod at rest.
        drv, cam = self.rig.driver, self.camera
        got = threading.Event()
        box, faults = [], []

        def on_msg(msg):
            kind = type(msg).__name__
            if kind == "ShotEvent" and not got.is_set():
                box.append(msg)
                got.set()
            elif kind == "FaultEvent":
                faults.append(msg.fault)
                got.set()

        spinning = drv.status().target_mps > 0
        if spinning:
            drv.wait_stable(STABLE_TIMEOUT_S)
        unsubscribe = drv.subscribe(on_msg)
        try:
            cam.expect()
            if spinning:
                drv.arm(1)
            else:
                drv.fire()
            # Wait on the rig's clock: simulated time only passes while someone waits for the rig.
            if not drv.wait_until(got.is_set, CAPTURE_TIMEOUT_S):
                raise TimeoutError(f"the rig reported no shot within {CAPTURE_TIMEOUT_S:.0f} s of "
                                   + ("ARM,1" if spinning else "FIRE"))
        finally:
            unsubscribe()
        if not box:
            raise RuntimeError(f"the rig faulted before the shot: {faults[0]}")
        return self._fetch(box[0])

    def _rig_shot(self, shot) -> None:
        # Shots the rig fires by itself while armed (ARM, the rig's button) are shown too,
        # unless a session is taking them or this is the manual shot being fetched already.
        if self.session_active or self.camera is None or self.worker.pending():
            return
        self.worker.submit("shot", self._fetch, shot)

    def _fetch(self, shot):
        self.waiting.emit(f"waiting for the camera's image of shot {shot.seq} (up to "
                          f"{CAPTURE_TIMEOUT_S:.0f} s)…")
        try:
            frame = self.camera.capture(shot, CAPTURE_TIMEOUT_S)
        finally:
            self.waiting.emit("")
        t_frame = time.perf_counter()
        meta = dict(frame.meta)
        sim = getattr(self.rig.driver, "simulator", None)
        truth = sim.shot_truth(shot.seq) if sim is not None else None
        text = f"shot {shot.seq} at {shot.measured_mps:.3f} m/s (rig)"
        if truth is not None:
            meta["truth"] = (f"simulated truth {truth.true_speed_mps:.3f} m/s, marker "
                             f"{truth.marker_arc_mm:+.1f} mm from the axis")
        if frame.path is not None:
            meta["path"] = str(frame.path)
        return frame.image, text, t_frame, meta

    def _done(self, tag, value) -> None:
        if tag == "open":
            self.log.emit("info", f"camera {self.spec} open")
            self.opened.emit(self.spec)
        elif tag == "close":
            self.closed.emit()
        elif tag in ("capture", "shot"):
            image, label, t_frame, meta = value
            self.frame.emit(image, label, t_frame, meta)

    def _failed(self, tag, exc) -> None:
        what = {"open": "cannot open the camera", "capture": "capture failed",
                "shot": "capture failed", "close": "camera close failed"}.get(tag, tag)
        self.log.emit("error", f"{what}: {exc}")
        if tag == "open":
            self.closed.emit()

    def shutdown(self) -> None:
        self.worker.shutdown()
        cam, self.camera = self.camera, None
        if cam is not None:
            cam.close()
