"""The sim camera: blur from the shot's speed, marker placed by its arc position."""

from types import SimpleNamespace

import pytest

from blurmeter.camera import CameraError, open_camera
from blurmeter.camera.sim import _place_marker
from blurmeter.pipeline import analyze
from blurmeter.pipeline.crop import find_marker
from blurmeter.sim import DEFAULT_SCENE


def test_without_simulator_truth_the_frame_uses_the_shot_speed_centred():
    cam = open_camera("sim?seed=3")
    fast = cam.capture(SimpleNamespace(seq=1, measured_mps=0.8), 1)
    slow = cam.capture(SimpleNamespace(seq=2, measured_mps=0.2), 1)
    assert fast.meta["truth"] == "shot event"
    assert fast.data[:3] == b"\xff\xd8\xff" and fast.suffix == ".jpg"
    assert fast.meta["blur_px"] == pytest.approx(0.8 / 60 * 4200)
    x, y = find_marker(fast.image)
    assert abs(x - 450) < 3 and abs(y - 720) < 3  # 1-based centre of the rig crop
    assert analyze(fast.image).maq > analyze(slow.image).maq + 10


@pytest.mark.parametrize("motion,sign", [("left", -1), ("right", 1)])
def test_arc_offset_moves_the_marker_downstream(motion, sign):
    scene = DEFAULT_SCENE.replace(direction=motion)
    placed, visible = _place_marker(scene, 10.0)  # 10 mm downstream = 42 px
    assert visible
    x, y = placed.marker_center_px
    assert x - 449 == pytest.approx(sign * 42.0, abs=0.05)
    assert y - 719 == pytest.approx(42.0 ** 2 / (2 * 2100), abs=0.02)  # it drops along the circle


def test_marker_far_off_axis_is_not_in_the_frame():
    placed, visible = _place_marker(DEFAULT_SCENE, 300.0)
    assert not visible
    assert placed.ink_reflectance_rgb == placed.paper_reflectance_rgb


def test_drop_every_delivers_no_frame_for_that_shot():
    cam = open_camera("sim?drop_every=2")
    cam.capture(SimpleNamespace(seq=1, measured_mps=0.5), 1)
    with pytest.raises(CameraError) as err:
        cam.capture(SimpleNamespace(seq=2, measured_mps=0.5), 1)
    assert err.value.kind == "timeout"


def test_bad_options_are_refused_by_name():
    with pytest.raises(CameraError, match="cw_motion"):
        open_camera("sim?cw_motion=up")
    with pytest.raises(CameraError, match="not a float"):
        open_camera("sim?exposure_s=fast")


def test_plan_camera_settings_apply_where_the_plugin_knows_them():
    cam = open_camera("sim", settings={"exposure_s": 0.01, "iso": 560, "aperture": 1.8})
    assert cam.scene.exposure_s == 0.01          # applied
    assert "iso" not in cam.describe()           # recorded by the session only
    # The spec is more specific than the plan.
    assert open_camera("sim?exposure_s=0.02", settings={"exposure_s": 0.01}).scene.exposure_s == 0.02
    frame = cam.capture(SimpleNamespace(seq=1, measured_mps=0.6), 1)
    assert frame.meta["blur_px"] == pytest.approx(0.6 * 0.01 * 4200)
