"""Hot-folder camera: pairing shots with new complete files, orphans, corrupt and late files.

The camera's clock and sleep are injected: "time" advances only when the camera sleeps, so
the tests judge order and counts, not the wall clock.
"""

from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from blurmeter.camera import CameraError, open_camera
from blurmeter.camera.folder import FolderCamera


class FakeTime:
    def __init__(self):
        self.t = 0.0
        self.hooks = []  # (time, callable): run once when the clock passes time

    def clock(self):
        return self.t

    def sleep(self, s):
        self.t += s
        for hook in [h for h in self.hooks if h[0] <= self.t]:
            self.hooks.remove(hook)
            hook[1]()


def jpeg_bytes(value=200, shape=(40, 60)):
    img = np.full(shape + (3,), value, np.uint8)
    img[10:20, 20:30] = 20
    ok, buf = cv2.imencode(".jpg", img)
    assert ok
    return buf.tobytes()


SHOT = SimpleNamespace(seq=7)


def make(tmp_path, **kw):
    ft = FakeTime()
    cam = FolderCamera(tmp_path, settle_s=0.2, poll_s=0.05, clock=ft.clock, sleep=ft.sleep, **kw)
    logs = []
    cam.on_log = lambda level, text: logs.append((level, text))
    return cam, ft, logs


def test_pairs_the_new_complete_file_and_ignores_old_ones(tmp_path):
    (tmp_path / "old.jpg").write_bytes(jpeg_bytes(100))
    cam, ft, logs = make(tmp_path)
    cam.expect()
    ft.hooks.append((0.5, lambda: (tmp_path / "IMG_0002.jpg").write_bytes(jpeg_bytes(180))))
    frame = cam.capture(SHOT, timeout_s=5)
    assert frame.path.name == "IMG_0002.jpg"
    assert frame.data == (tmp_path / "IMG_0002.jpg").read_bytes()
    assert frame.image.shape == (40, 60, 3)
    assert abs(int(frame.image[0, 0, 0]) - 180) <= 2
    # Taken only after it stayed unchanged for settle_s.
    assert ft.t >= 0.5 + 0.2 - 1e-9
    assert logs == []


def test_a_file_still_being_written_is_not_taken_early(tmp_path):
    cam, ft, _ = make(tmp_path)
    data = jpeg_bytes(150)
    path = tmp_path / "a.jpg"
    cam.expect()
    path.write_bytes(data[: len(data) // 2])  # first half: no end-of-image marker yet
    ft.hooks.append((1.0, lambda: path.write_bytes(data)))
    frame = cam.capture(SHOT, timeout_s=5)
    assert frame.data == data
    assert ft.t >= 1.0


def test_partial_file_part_suffix_is_ignored_until_renamed(tmp_path):
    cam, ft, _ = make(tmp_path)
    part = tmp_path / "b.jpg.part"
    cam.expect()
    part.write_bytes(jpeg_bytes())
    ft.hooks.append((0.6, lambda: part.rename(tmp_path / "b.jpg")))
    frame = cam.capture(SHOT, timeout_s=5)
    assert frame.path.name == "b.jpg"


def test_image_with_no_shutter_event_is_ignored_and_logged(tmp_path):
    cam, ft, logs = make(tmp_path)
    (tmp_path / "stray.jpg").write_bytes(jpeg_bytes(90))  # nobody expected a shot
    cam.expect()
    ft.hooks.append((0.3, lambda: (tmp_path / "real.jpg").write_bytes(jpeg_bytes(210))))
    frame = cam.capture(SHOT, timeout_s=5)
    assert frame.path.name == "real.jpg"
    assert [p.name for p in cam.orphans] == ["stray.jpg"]
    assert len(logs) == 1 and "stray.jpg" in logs[0][1] and "no shutter event" in logs[0][1]
    # The stray file is never paired with a later shot either.
    cam.expect()
    with pytest.raises(CameraError) as err:
        cam.capture(SHOT, timeout_s=1)
    assert err.value.kind == "timeout"


def test_shot_with_no_image_times_out_with_a_clear_message(tmp_path):
    cam, ft, _ = make(tmp_path)
    cam.expect()
    with pytest.raises(CameraError) as err:
        cam.capture(SHOT, timeout_s=2)
    assert err.value.kind == "timeout"
    assert "within 2 s of shot 7" in str(err.value)
    assert ft.t >= 2.0


def test_corrupt_file_is_a_corrupt_error_naming_the_file(tmp_path):
    cam, ft, _ = make(tmp_path)
    cam.expect()
    data = bytearray(jpeg_bytes())
    # Keep the JPEG framing (SOI ... SOS ... EOI) but wreck the headers' tables.
    data[20:200] = b"\x00" * 180
    (tmp_path / "bad.jpg").write_bytes(bytes(data))
    with pytest.raises(CameraError) as err:
        cam.capture(SHOT, timeout_s=5)
    assert err.value.kind == "corrupt"
    assert "bad.jpg" in str(err.value)


def test_spec_options_and_errors(tmp_path):
    cam = open_camera(f"folder:{tmp_path}?settle_s=0.5")
    assert cam.settle_s == 0.5 and cam.folder == tmp_path
    with pytest.raises(CameraError, match="unknown option"):
        open_camera(f"folder:{tmp_path}?speed=3")
    with pytest.raises(CameraError, match="does not exist"):
        open_camera(f"folder:{tmp_path}/missing")
    with pytest.raises(CameraError, match="unknown camera 'nikon'"):
        open_camera("nikon")
