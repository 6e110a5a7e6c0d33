"""``opencv:INDEX`` or ``opencv:FILE``: a UVC/USB camera (or a video file) through OpenCV.

A webcam streams continuously and buffers a few frames, so the frame "for" a shutter event is the
first one grabbed after the event arrives: ``flush`` buffered frames are dropped first (default 2
for a device, 0 for a file). Webcams have no shutter line: the rig's SHOT event marks the
instant, and the blur is the webcam's own exposure, so set ``exposure`` where the driver allows
(``CAP_PROP_EXPOSURE``, in the driver's units).
"""

from __future__ import annotations

import time

import cv2

from .base import Camera, CameraError, Frame, register_camera, take_options

_OPTIONS = {"width": int, "height": int, "flush": int, "exposure": float, "fps": float}


class OpenCVCamera(Camera):
    """Grab one frame per shutter event from ``cv2.VideoCapture(source)``."""

    name = "opencv"

    def __init__(self, source, *, width=None, height=None, flush=None, exposure=None, fps=None, rig=None):
        super().__init__()
        self.source = source
        self.rig = rig
        self._cap = cv2.VideoCapture(source)
        if not self._cap.isOpened():
            self._cap.release()
            raise CameraError(f"OpenCV cannot open camera {source!r} (no such device, busy, or no "
                              "permission on /dev/video*)", "device")
        for prop, value in ((cv2.CAP_PROP_FRAME_WIDTH, width), (cv2.CAP_PROP_FRAME_HEIGHT, height),
                            (cv2.CAP_PROP_EXPOSURE, exposure), (cv2.CAP_PROP_FPS, fps)):
            if value is not None:
                self._cap.set(prop, float(value))
        self.flush = int(flush) if flush is not None else (2 if isinstance(source, int) else 0)
        self._frames = 0

    def describe(self) -> dict:
        return {"camera": self.name, "source": str(self.source), "flush": self.flush,
                "width": self._cap.get(cv2.CAP_PROP_FRAME_WIDTH) if self._cap else None,
                "height": self._cap.get(cv2.CAP_PROP_FRAME_HEIGHT) if self._cap else None}

    def capture(self, shot_event, timeout_s: float) -> Frame:
        if self._cap is None:
            raise CameraError("the OpenCV camera is closed", "device")
        for _ in range(self.flush):
            self._cap.grab()
        ok, bgr = self._cap.read()
        if not ok or bgr is None:
            raise CameraError(f"OpenCV camera {self.source!r} delivered no frame for shot "
                              f"{getattr(shot_event, 'seq', '?')} (unplugged, or end of the video file)",
                              "timeout")
        self._frames += 1
        image = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB) if bgr.ndim == 3 else bgr
        t_s = self.rig.clock() if self.rig is not None else time.monotonic()
        return Frame(image=image, path=None, t_s=t_s, meta={"frame_index": self._frames - 1 + self.flush},
                     data=None, suffix=".jpg")

    def close(self) -> None:
        if self._cap is not None:
            self._cap.release()
            self._cap = None


def _open(arg: str, options: dict, rig=None) -> OpenCVCamera:
    if not arg:
        raise CameraError("the opencv camera needs a device index or a file: opencv:0", "config")
    source = int(arg) if arg.isdigit() else arg
    return OpenCVCamera(source, rig=rig, **take_options(options, _OPTIONS, "opencv"))


register_camera("opencv", _open, _OPTIONS)
