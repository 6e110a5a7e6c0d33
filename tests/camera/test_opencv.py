"""OpenCV camera on a video file: one frame per shutter event, in order, then a clear error."""

from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from blurmeter.camera import CameraError, open_camera


def test_frames_follow_shots_and_end_of_stream_is_an_error(tmp_path):
    path = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, (64, 48))
    if not writer.isOpened():
        pytest.skip("this OpenCV build cannot write MJPG")
    levels = [40, 120, 220]
    for v in levels:
        writer.write(np.full((48, 64, 3), v, np.uint8))
    writer.release()
    cam = open_camera(f"opencv:{path}")
    got = [float(cam.capture(SimpleNamespace(seq=i), 1).image.mean()) for i in range(3)]
    assert [abs(g - v) < 6 for g, v in zip(got, levels)] == [True] * 3
    with pytest.raises(CameraError) as err:
        cam.capture(SimpleNamespace(seq=4), 1)
    assert err.value.kind == "timeout" and "shot 4" in str(err.value)
    cam.close()


def test_missing_device_is_a_device_error(tmp_path):
    with pytest.raises(CameraError) as err:
        open_camera(f"opencv:{tmp_path}/nope.avi")
    assert err.value.kind == "device"
