"""The rig as the window sees it: one driver, its commands off the GUI thread, its messages as signals.

Commands go to the ``rig`` :class:`~blurmeter.gui.workers.JobThread` in order. The
emergency :meth:`RigPresenter.halt` has a thread of its own, so STOP is never stuck behind
a slow command (a connect waits up to 10 s for a board's banner). The driver's reader
thread calls :meth:`_on_message`; telemetry only goes into a ring buffer that the plot
reads on its timer, everything else (shots, faults, link changes) becomes a signal.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

from PySide6.QtCore import QObject, Signal

from ..telemetry import TelemetryBuffer
from ..workers import JobThread

__all__ = ["RigPresenter", "RigState", "DEFAULT_SETTINGS", "CancelledByStop"]


class CancelledByStop(RuntimeError):
    """A motor or trigger command that STOP overtook: never sent after the HALT."""

#: Settings the window pushes on connect: telemetry every 100 ms feeds the live plot.
DEFAULT_SETTINGS = {"tel_ms": 100}


@dataclass
class RigState:
    """What the status bar and indicators show (last known values)."""

    connected: bool = False
    url: str = ""
    target_mps: float = float("nan")
    measured_mps: float = float("nan")
    duty: int = 0
    direction: str = "CW"
    stable: bool = False
    trigger: str = "IDLE"
    fault: str = "NONE"
    link: str = "disconnected"
    tolerance_mps: float = 0.01
    tuning: bool = False  # TUNE runs (the worker waits for its result)
    motor_model: str = ""  # the last TUNE result, for the panel


class RigPresenter(QObject):
    """Owns the :class:`blurmeter.rig.RigDriver`; the panels never call it directly.

    Signals
    -------
    connected(str)          url, after the banner was checked and settings pushed
    disconnected(str)       why ("closed by the operator", the error, ...)
    link(str, str)          LinkEvent kind and detail (lost, restored, reset, garbage)
    shot(object)            ShotEvent
    fault(str)              a rig fault or "LINK LOST"
    changed()               RigState changed (stable, trigger, fault, ...)
    log(str, str)           level, text
    command_failed(str, str) command, message
    """

    connected = Signal(str)
    disconnected = Signal(str)
    link = Signal(str, str)
    shot = Signal(object)
    fault = Signal(str)
    changed = Signal()
    log = Signal(str, str)
    command_failed = Signal(str, str)

    def __init__(self, opener=None, parent=None):
        super().__init__(parent)
        self._opener = opener
        self.driver = None
        self.state = RigState()
        self.samples = TelemetryBuffer()  # appended by the reader thread, read by the plot
        self._lock = threading.Lock()
        self._unsubscribe = None
        # STOP runs on its own thread, so a command queued in the worker before it must not go
        # out after it: each STOP starts a new epoch and such commands check theirs.
        self._stop_epoch = 0
        self.worker = JobThread("rig", self)
        self.stopper = JobThread("rig-stop", self)
        for w in (self.worker, self.stopper):
            w.done.connect(self._done)
            w.failed.connect(self._failed)

    # -- connection ---------------------------------------------------------------------
    def connect_rig(self, url: str, settings: dict | None = None) -> None:
        """Open ``url`` in the worker; ``connected`` or ``disconnected`` follows."""
        merged = dict(DEFAULT_SETTINGS)
        merged.update(settings or {})
        self.log.emit("info", f"connecting to {url} …")
        self.worker.submit("connect", self._open, url, merged)

    def _open(self, url, settings):
        if self.driver is not None:
            self._close_driver()
        opener = self._opener
        if opener is None:
            from ...rig import open_rig as opener
        drv = opener(url, settings=settings)
        self._unsubscribe = drv.subscribe(self._on_message)
        try:
            tol = float(drv.get("tol"))
        except Exception:  # an older firmware without the key: the firmware's default
            from ...rig.settings import default

            tol = float(default("tol"))
        st = drv.status()
        return drv, url, tol, st

    def disconnect_rig(self) -> None:
        self.worker.submit("disconnect", self._close_driver)

    def _close_driver(self):
        drv, self.driver = self.driver, None
        if self._unsubscribe is not None:
            self._unsubscribe()
            self._unsubscribe = None
        if drv is not None:
            drv.close()  # HALTs the motor best-effort and ends the driver's threads
        return "closed by the operator"

    # -- commands (all in the worker; errors come back as command_failed) ----------------
    def _command(self, name, fn, *args):
        if self.driver is None:
            self.command_failed.emit(name, "not connected to a rig")
            return False
        return self.worker.submit(name, fn, *args)

    def _after_stop_guard(self, fn):
        """``fn`` as a job STOP always wins against: skipped when a STOP came after it was
        queued, and followed by another HALT when a STOP came while it was being sent (the
        stop thread's HALT may then have reached the board first)."""
        epoch = self._stop_epoch

        def job():
            if self._stop_epoch != epoch:
                raise CancelledByStop("not sent: STOP was pressed after it was queued")
            result = fn()
            if self._stop_epoch != epoch:
                self.driver.halt()
                raise CancelledByStop("STOP was pressed while it was being sent: halted again")
            return result
        return job

    def set_speed(self, v_mps: float, direction: str | None = None) -> bool:
        return self._command("speed", self._after_stop_guard(
            lambda: self.driver.set_speed(v_mps, direction) or (v_mps, direction)))

    def set_delay(self, ms: float) -> bool:
        return self._command("delay", lambda: self.driver.set_delay(ms) or ms)

    def arm(self, n: int | None = None) -> bool:
        return self._command("arm", self._after_stop_guard(lambda: self.driver.arm(n)))

    def fire(self) -> bool:
        return self._command("fire", self._after_stop_guard(lambda: self.driver.fire()))

    def stop(self) -> bool:
        """Abort the trigger and ramp the motor down (also ends a TUNE: then on the stop thread,
        since the worker is waiting for the TUNE's result)."""
        if self.state.tuning and self.driver is not None:
            return self.stopper.submit("stop", self.driver.stop)
        return self._command("stop", lambda: self.driver.stop())

    def tune(self) -> bool:
        """Identify the motor (TUNE, at most 30 s, from rest) in the worker; ``changed`` follows."""
        if self.driver is None:
            self.command_failed.emit("tune", "not connected to a rig")
            return False
        self.state.tuning = True
        self.log.emit("info", "tuning the motor (at most 30 s; Ramp down or STOP ends it)")
        self.changed.emit()
        return self.worker.submit("tune", self.driver.tune)

    def clear(self) -> bool:
        return self._command("clear", lambda: self.driver.clear())

    def halt(self) -> bool:
        """Emergency stop: motor off at once, trigger aborted. Runs on its own thread."""
        self._stop_epoch += 1
        drv = self.driver
        if drv is None:
            return False
        self.log.emit("warning", "STOP: halting the motor")
        return self.stopper.submit("halt", drv.halt)

    def run_in_worker(self, tag: str, fn, *args) -> bool:
        """Run ``fn(driver, *args)`` in the rig worker (the camera presenter's shots)."""
        return self._command(tag, self._after_stop_guard(lambda: fn(self.driver, *args)))

    # -- messages from the driver's reader thread ----------------------------------------
    def _on_message(self, msg) -> None:
        kind = type(msg).__name__
        s = self.state
        if kind == "Telemetry":
            self.samples.append(msg.t_ms / 1000.0, msg.target_mps, msg.measured_mps, msg.duty)
            s.target_mps, s.measured_mps, s.duty = msg.target_mps, msg.measured_mps, msg.duty
            s.direction, s.trigger = msg.direction, msg.trigger_state
            if msg.stable != s.stable:
                s.stable = msg.stable
                self.changed.emit()
            return
        if kind == "StableEvent":
            s.stable = msg.stable
            self.changed.emit()
        elif kind == "TriggerEvent":
            s.trigger = msg.state
            self.changed.emit()
        elif kind == "ShotEvent":
            self.log.emit("info", f"shot {msg.seq}: {msg.measured_mps:.3f} m/s (target "
                                  f"{msg.target_mps:.3f}), delay {msg.actual_delay_ms:.2f} ms"
                                  + (" MANUAL" if msg.manual else ""))
            self.shot.emit(msg)
        elif kind == "FaultEvent":
            s.fault = msg.fault
            self.log.emit("fault", f"rig fault {msg.fault}")
            self.fault.emit(msg.fault)
            self.changed.emit()
        elif kind == "ButtonEvent":
            self.log.emit("info", f"button {msg.press} press on the rig")
        elif kind == "LinkEvent":
            s.link = msg.kind
            if msg.kind == "lost":
                self.log.emit("fault", f"link lost: {msg.detail}")
                self.fault.emit("LINK LOST")
            elif msg.kind in ("restored", "reset", "connected"):
                self.log.emit("warning" if msg.kind != "connected" else "info",
                              f"link {msg.kind}: {msg.detail}")
            else:
                self.log.emit("warning", f"link {msg.kind}: {msg.detail}")
            self.link.emit(msg.kind, str(msg.detail))
            self.changed.emit()
        elif kind == "Info" and msg.kind == "TUNE" and msg.args and msg.args[0] != "OK":
            self.log.emit("warning", f"the rig's motor is not tuned (#TUNE,{msg.args[0]}): its "
                                     "speed control is slower until you press Tune motor")
        elif kind == "Info":
            self.log.emit("info", f"rig {msg.kind} {','.join(msg.args)}")

    # -- results ------------------------------------------------------------------------
    def _done(self, tag, value) -> None:
        s = self.state
        if tag == "connect":
            drv, url, tol, st = value
            self.driver = drv
            self.samples.clear()
            s.connected, s.url, s.tolerance_mps, s.link = True, url, tol, "connected"
            s.target_mps, s.measured_mps, s.duty = st.target_mps, st.measured_mps, st.duty
            s.direction, s.stable, s.trigger = st.direction, st.stable, st.trigger_state
            s.fault = st.last_fault
            b = drv.banner
            self.log.emit("info", f"connected to {url}: firmware {b.firmware_version}, "
                                  f"protocol {b.protocol_version}")
            self.connected.emit(url)
        elif tag == "disconnect":
            s.connected, s.link = False, "disconnected"
            self.log.emit("info", f"disconnected from {s.url}")
            self.disconnected.emit(value)
        elif tag == "halt":
            self.log.emit("warning", "motor halted")
        elif tag == "clear":
            s.fault = "NONE"
            self.log.emit("info", "fault cleared")
        elif tag == "speed":
            v, d = value
            s.target_mps = v
            self.log.emit("info", f"target speed {v:.3f} m/s" + (f" {d}" if d else ""))
        elif tag == "arm":
            self.log.emit("info", f"armed for {value} shot(s)")
        elif tag == "tune":
            s.tuning = False
            s.motor_model = (f"gain {value.gain_mmps_per_count:.3f} mm/s/count · dead band "
                             f"{value.deadband_counts:.3f} · τ {value.tau_ms} ms")
            self.log.emit("info", f"motor tuned in {value.duration_s:.1f} s: {s.motor_model}")
        self.changed.emit()

    def _failed(self, tag, exc) -> None:
        if tag == "tune":
            self.state.tuning = False
        if tag == "connect":
            self.state.connected = False
            self.log.emit("error", f"cannot connect: {exc}")
            self.disconnected.emit(str(exc))
        elif isinstance(exc, CancelledByStop):
            self.log.emit("warning", f"{tag}: {exc}")
        else:
            self.log.emit("error", f"{tag} failed: {exc}")
        self.command_failed.emit(tag, str(exc))
        self.changed.emit()

    def shutdown(self) -> None:
        """Halt the motor, close the driver, end both threads (window closing)."""
        self.worker.shutdown()
        self.stopper.shutdown()
        drv = self.driver
        if drv is not None:
            try:
                drv.halt()
            except Exception:  # the link may already be gone; close() still ends the threads
                pass
        self._close_driver()
        self.state.connected = False
