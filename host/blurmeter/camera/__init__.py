"""Cameras: plugins that deliver the image of each shutter event (docs/sessions.md).

>>> from blurmeter.camera import open_camera
>>> cam = open_camera("folder:/tmp")          # doctest: +SKIP

Plugins: ``sim`` (renders from the simulated rig's truth), ``folder:PATH`` (hot folder of a
tethering program), ``opencv:INDEX|FILE`` (UVC camera or video file). A new plugin is a module
that calls :func:`register_camera`.
"""

from .base import Camera, CameraError, Frame, camera_names, open_camera, parse_camera_spec, register_camera

__all__ = ["Camera", "CameraError", "Frame", "camera_names", "open_camera", "parse_camera_spec",
           "register_camera"]
