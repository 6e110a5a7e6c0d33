"""The one stop path of the window: every way of stopping the rod goes through :class:`StopController`.

Words, one meaning each (docs/user-guide.md, "Words"):

* **STOP** — the red button, **Esc** and **Ctrl+.** from anywhere in the app, any dialog open
  included: a running session is told to stop first (it must not spin the motor up again),
  then the rig gets the protocol's ``HALT`` (trigger aborted, motor off at once, duty 0).
  The session folder stays resumable.
* **Ramp down** — the Rig panel's button: the protocol's ``STOP`` (trigger aborted, the motor
  ramps down to 0 under speed control).
* **Stop session** — the Session panel's button: the session ends at its next safe point
  (between shots), ramps the motor down, stays resumable. Nothing is recorded as failed.
* **abort** is used only for the protocol's ``ABORT``: cancel an armed trigger, motor untouched.

Quitting while the rod turns or a session runs asks first; yes stops as STOP does.
"""

from __future__ import annotations

import math

from PySide6.QtCore import QObject, Signal

__all__ = ["StopController", "MOVING_MPS"]

#: Below this measured speed the rod counts as at rest (the tachometer's noise floor is far lower).
MOVING_MPS = 0.005


class StopController(QObject):
    """Stops for the whole window (see the module docstring for the words).

    Parameters
    ----------
    rig : RigPresenter
    session : SessionPresenter
    asker : callable, optional
        ``asker(title, text) -> bool``; asks the operator yes/no before a quit that would stop
        the rod (the window passes a dialog that keeps STOP reachable; tests pass a function).

    Signals
    -------
    said(str)
        What a stop did, for the status bar ("STOP: motor halted", "STOP: no rig connected").
    """

    said = Signal(str)

    def __init__(self, rig, session, asker=None, parent=None):
        super().__init__(parent)
        self.rig, self.session = rig, session
        self.asker = asker or (lambda title, text: True)
        self.history: list[str] = []  # what each stop did, in order (tests read the order)

    # -- state ---------------------------------------------------------------------------
    def rod_turning(self) -> bool:
        """True while the rig is connected and its motor is commanded or seen to turn."""
        s = self.rig.state
        if not s.connected:
            return False
        target = s.target_mps if math.isfinite(s.target_mps) else 0.0
        measured = s.measured_mps if math.isfinite(s.measured_mps) else 0.0
        return target > 0 or abs(measured) > MOVING_MPS or s.duty > 0

    # -- the stops -----------------------------------------------------------------------
    def stop(self, source: str = "STOP") -> bool:
        """STOP: the session first, then ``HALT`` on the rig's own stop thread. True if sent."""
        self.stop_session(f"{source} pressed")
        sent = self.rig.halt()
        self.history.append("halt" if sent else "no-rig")
        self.said.emit("STOP: motor halted" if sent else "STOP: no rig connected")
        return sent

    def ramp_down(self) -> bool:
        """Ramp down: the protocol's ``STOP`` (a running session is stopped first, as for STOP)."""
        self.stop_session("ramp down pressed")
        sent = self.rig.stop()
        self.history.append("ramp" if sent else "no-rig")
        return sent

    def stop_session(self, reason: str = "stopped by the operator") -> None:
        """Stop session: end at the next safe point, motor ramped down by the session, resumable."""
        if self.session.running:
            self.session.stop(reason)
            self.history.append("session")

    # -- quitting ------------------------------------------------------------------------
    def may_quit(self) -> bool:
        """Ask before quitting while the rod turns or a session runs; True to go on."""
        running, turning = self.session.running, self.rod_turning()
        if not (running or turning):
            return True
        what = ("A session is running" if running else "The rod is turning")
        text = (f"{what}. Quit anyway? The motor is stopped (HALT)"
                + (" and the session stays resumable from its folder." if running else "."))
        return bool(self.asker("Quit blurmeter?", text))

    def stop_for_quit(self) -> None:
        """The window is closing: stop the session at its next check and halt a moving rod now."""
        running = self.session.running
        if running:
            self.session.stop("window closing")
            self.history.append("session")
        if running or self.rod_turning():
            self.history.append("halt" if self.rig.halt() else "no-rig")
