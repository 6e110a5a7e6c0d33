"""Calibration sessions: plans, the runner, the session folder (docs/sessions.md).

>>> from blurmeter.session import load_plan, Session, open_session
"""

from .events import EVENT_KINDS, CaptureRecord, SessionError, SessionEvent
from .plan import AutoDelay, Plan, PlanError, load_plan, parse_plan
from .runner import Session, default_folder
from .view import SessionView, list_sessions, open_session

__all__ = ["AutoDelay", "CaptureRecord", "EVENT_KINDS", "Plan", "PlanError", "Session", "SessionError",
           "SessionEvent", "SessionView", "default_folder", "list_sessions", "load_plan", "open_session",
           "parse_plan"]
