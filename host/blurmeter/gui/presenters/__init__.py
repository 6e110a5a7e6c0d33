"""Presenters: the GUI's only link to the rig, camera, session and pipeline objects.

Each owns its core object and the worker thread(s) that call it, and reports through Qt
signals; panels hold a presenter and never the core object.
"""

from .analysis import AnalysisPresenter, FrameResult
from .camera import CameraPresenter
from .rig import RigPresenter, RigState
from .session import SessionPresenter

__all__ = ["AnalysisPresenter", "FrameResult", "CameraPresenter", "RigPresenter", "RigState",
           "SessionPresenter"]
