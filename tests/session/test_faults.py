"""The faults a session must survive (issue 7), each against the simulated rig (sim://)."""

import errno
import threading

import cv2
import numpy as np
import pytest

from blurmeter.session import SessionError
from blurmeter.session import store as store_module

from .conftest import check_folder

TWO_LEVELS = '''
name = "faults"
levels = [0.4, 0.8]
per_level = 2
degree = 1
'''


# ---- the port vanishes ------------------------------------------------------------------------

def test_port_vanishing_pauses_and_resumes_when_it_is_back(run_session):
    def unplug_mid_level(run, event):
        if event.kind == "capture" and event.data.n == 1 and event.data.level_index == 0:
            run.drv.simulator.unplug(2.0)   # the cable is out for 2 s of rig time

    run = run_session(TWO_LEVELS, on_event=unplug_mid_level).start()
    assert run.error is None
    paused = run.kinds("paused")
    assert len(paused) == 1 and "rig port lost" in paused[0]
    assert len(run.kinds("resumed")) == 1
    view = run.view()
    assert view.state == "finished"
    caps = check_folder(view)
    assert [(c["level_index"], c["n"]) for c in caps] == [(0, 1), (0, 2), (1, 1), (1, 2)]
    # The board rebooted with the cable: the level was spun up and tuned again, then went on
    # with its second image.
    assert all(abs(c["measured_mps"] - c["velocity"]) <= 0.01 + 1e-9 for c in caps)
    assert all(abs(c["marker_offset_px"]) < 3 for c in caps)
    started = [d["level_index"] for d in run.kinds("level_started")]
    assert started == [0, 0, 1]


def test_port_that_stays_away_stops_cleanly_and_resume_finishes(run_session):
    plan = TWO_LEVELS + "reconnect_timeout_s = 0.5\n"

    def unplug_for_good(run, event):
        if event.kind == "capture" and event.data.level_index == 0 and event.data.n == 1:
            run.drv.simulator.unplug(3600.0)

    run = run_session(plan, on_event=unplug_for_good).start()
    assert run.error is not None and run.error.kind == "rig"
    assert "did not come back" in str(run.error) and "session resume" in str(run.error)
    view = run.view()
    assert view.state == "failed"
    assert len(check_folder(view)) == 1       # the committed capture is kept
    again = run_session(plan)
    again.folder = run.folder
    again.start(resume=True)
    view = again.view()
    assert view.state == "finished"
    assert [(c["level_index"], c["n"]) for c in check_folder(view)] == [(0, 1), (0, 2), (1, 1), (1, 2)]


# ---- a level never becomes stable -------------------------------------------------------------

UNREACHABLE = '''
name = "unstable"
levels = [0.6, 1.5, 0.8]
per_level = 1
settle_timeout_s = 15
ON_UNSTABLE
[rig]
max_duty = 60
'''   # 60/255 duty drives the simulated rod to ~1.06 m/s at most


def test_level_never_stable_is_failed_with_reason_and_skipped(run_session):
    run = run_session(UNREACHABLE.replace("ON_UNSTABLE", ""), rig_settings="").start()
    assert run.error is None
    view = run.view()
    levels = view.levels()
    assert [lv["status"] for lv in levels] == ["done", "failed", "done"]
    assert "not stable within 15 s at 1.5 m/s" in levels[1]["reason"]
    assert "last measured 1.0" in levels[1]["reason"]
    assert [lv["captured"] for lv in levels] == [1, 0, 1]
    assert view.state == "finished" and "1 level(s) failed" in view.info["reason"]
    failed = run.kinds("level_failed")
    assert len(failed) == 1 and failed[0]["velocity"] == 1.5


def test_level_never_stable_stops_the_session_when_the_plan_says_so(run_session):
    run = run_session(UNREACHABLE.replace("ON_UNSTABLE", 'on_unstable = "stop"'), rig_settings="").start()
    assert run.error is not None and run.error.kind == "unstable"
    view = run.view()
    assert view.state == "failed"
    assert [lv["status"] for lv in view.levels()] == ["done", "failed", "pending"]
    # Resuming tries the failed level again (still unreachable here) and keeps what was captured.
    again = run_session(UNREACHABLE.replace("ON_UNSTABLE", 'on_unstable = "stop"'), rig_settings="")
    again.folder = run.folder
    again.start(resume=True)
    assert again.error is not None and again.error.kind == "unstable"
    view = again.view()
    assert any("trying it again" in e["text"] for e in view.log())
    assert [lv["captured"] for lv in view.levels()] == [1, 0, 0]


# ---- what the board sends ---------------------------------------------------------------------

def test_garbage_truncated_and_overlong_lines_are_logged_and_survived(run_session):
    run = run_session(TWO_LEVELS, url="sim://?speedup=max&seed=3&garbage=0.05").start()
    assert run.error is None
    view = run.view()
    assert view.state == "finished" and len(check_folder(view)) == 4
    assert run.drv.garbage_lines > 0
    logged = [t for lv, t in run.kinds("log") if "malformed line" in t]
    assert len(logged) >= 1


def test_board_reset_mid_level_respins_and_loses_nothing(run_session):
    fired = []

    def reset_once(run, event):
        if event.kind == "capture" and event.data.level_index == 1 and not fired:
            fired.append(event.data.n)
            run.drv.simulator.reset("BROWNOUT")

    run = run_session(TWO_LEVELS, on_event=reset_once).start()
    assert run.error is None and fired == [1]
    assert any("board reset" in t or "#RESET" in t for _, t in run.kinds("log"))
    view = run.view()
    caps = check_folder(view)
    assert [(c["level_index"], c["n"]) for c in caps] == [(0, 1), (0, 2), (1, 1), (1, 2)]
    # After the reboot (settings back to defaults, then re-sent) the level was spun up and the
    # delay tuned again: the image after it is as good as the one before.
    assert abs(caps[3]["marker_offset_px"]) < 3
    assert abs(caps[3]["measured_mps"] - 0.8) <= 0.01 + 1e-9


def test_err_reply_to_a_plan_setting_is_a_clear_error(run_session):
    run = run_session(TWO_LEVELS + "[rig]\nno_such_key = 1\n", rig_settings="")
    with pytest.raises(SessionError) as err:  # at creation: before a folder exists
        run.start()
    assert err.value.kind == "plan"
    assert "no_such_key" in str(err.value) and "ERR 9" in str(err.value)
    assert not run.folder.exists()
    run.drv.close()
    run.cam.close()


# ---- shots and images -------------------------------------------------------------------------

def test_shot_without_image_times_out_and_is_retried(run_session):
    plan = TWO_LEVELS + "shot_timeout_s = 1\ndelay_ms = {\"0.4\" = 26.7, \"0.8\" = 8.4}\nmarker_check_px = 0\n"
    run = run_session(plan, camera="sim?drop_every=2").start()   # every other shot: no image
    view = run.view()
    assert view.state == "finished"
    assert len(check_folder(view)) == 4
    attempts = view.attempts()
    assert len(attempts) == 3 and {a["kind"] for a in attempts} == {"no-image"}
    assert [a["n"] for a in attempts] == [2, 1, 2]   # each retried under the same image number
    assert "no image for shot" in attempts[0]["detail"]


def test_shot_never_giving_an_image_fails_the_level_with_reason(run_session):
    plan = TWO_LEVELS + "shot_timeout_s = 1\nretries = 1\ndelay_ms = 20\n"
    run = run_session(plan, camera="sim?drop_every=1").start()
    levels = run.view().levels()
    assert [lv["status"] for lv in levels] == ["failed", "failed"]
    assert "image 1: no usable image after 2 attempts" in levels[0]["reason"]


def _jpeg(value):
    img = np.full((1600, 900, 3), 225, np.uint8)
    cv2.circle(img, (449, 719), 63, (value, value, value), -1)
    ok, buf = cv2.imencode(".jpg", img)
    return buf.tobytes()


def test_hot_folder_session_with_corrupt_and_stray_images(run_session, tmp_path):
    hot = tmp_path / "tether"
    hot.mkdir()
    good = _jpeg(40)
    bad = bytearray(good)
    bad[30:400] = b"\x00" * 370              # the JPEG framing stays, the tables are wrecked
    shots = []

    def tether(msg):
        # What tethering software does some time after the shutter: save the camera's file.
        if getattr(msg, "name", None) == "SHOT":
            shots.append(msg.seq)
            data = bytes(bad) if len(shots) == 2 else good
            path = hot / f"IMG_{len(shots):04d}.jpg"
            threading.Timer(0.05, path.write_bytes, (data,)).start()

    def hook(run, event):
        if event.kind == "level_started" and not getattr(run, "tethered", False):
            run.tethered = True
            run.drv.subscribe(tether)
        if event.kind == "capture" and event.data.n == 1:
            (hot / "stray.jpg").write_bytes(good)   # between two shots: belongs to none

    plan = '''
name = "tether"
levels = [0.5]
per_level = 3
degree = 0
delay_ms = 21.6
marker_check_px = 0
'''
    run = run_session(plan, camera=f"folder:{hot}?settle_s=0.1&poll_s=0.02", on_event=hook).start()
    assert run.error is None
    view = run.view()
    caps = check_folder(view)
    assert len(caps) == 3
    assert [a["kind"] for a in view.attempts()] == ["corrupt"]
    assert "IMG_0002.jpg" in view.attempts()[0]["detail"]
    assert {(view.folder / c["file"]).read_bytes() for c in caps} == {good}
    assert any("stray.jpg" in t and "no shutter event" in t for _, t in run.kinds("log"))


# ---- the disk fills up ------------------------------------------------------------------------

def test_full_disk_is_a_clear_error_and_resume_works_after(run_session, monkeypatch):
    real = store_module._write_all
    images = []

    def filling_disk(fd, data):
        if len(data) > 20000:                 # an image, not the manifest
            images.append(len(data))
            if len(images) == 3:
                real(fd, data[: len(data) // 2])  # half of it fits, then the disk is full
                raise OSError(errno.ENOSPC, "No space left on device")
        real(fd, data)

    monkeypatch.setattr(store_module, "_write_all", filling_disk)
    plan = TWO_LEVELS + 'delay_ms = {"0.4" = 26.7, "0.8" = 8.4}\n'
    run = run_session(plan).start()
    assert run.error is not None and run.error.kind == "disk-full"
    assert "disk full while writing images/0.8/1.jpg" in str(run.error)
    view = run.view()
    assert view.state == "failed"
    assert len(check_folder(view)) == 2       # consistent: no half image, no row without file

    monkeypatch.setattr(store_module, "_write_all", real)   # space is back
    again = run_session(plan)
    again.folder = run.folder
    again.start(resume=True)
    view = again.view()
    assert view.state == "finished"
    assert [(c["level_index"], c["n"]) for c in check_folder(view)] == [(0, 1), (0, 2), (1, 1), (1, 2)]


class _FullDatabase:
    """The session's SQLite connection on a disk that fills up at the next capture's INSERT."""

    def __init__(self, conn):
        self._conn = conn

    def execute(self, sql, *args):
        import sqlite3

        if sql.startswith("INSERT INTO captures"):
            raise sqlite3.OperationalError("database or disk is full")
        return self._conn.execute(sql, *args)

    def __enter__(self):
        return self._conn.__enter__()

    def __exit__(self, *exc):
        return self._conn.__exit__(*exc)

    def __getattr__(self, name):
        return getattr(self._conn, name)


def test_database_full_removes_the_uncommitted_image(run_session):
    def fill_after_first(run, event):
        if event.kind == "capture" and event.data.n == 1:
            run.session.store.conn = _FullDatabase(run.session.store.conn)

    plan = TWO_LEVELS + 'delay_ms = {"0.4" = 26.7, "0.8" = 8.4}\n'
    run = run_session(plan, on_event=fill_after_first).start()
    assert run.error is not None and run.error.kind == "disk-full"
    assert "committing images/0.4/2.jpg" in str(run.error)
    view = run.view()
    assert len(check_folder(view)) == 1     # the image written before the failed INSERT is gone
    again = run_session(plan)
    again.folder = run.folder
    again.start(resume=True)
    assert len(check_folder(again.view())) == 4


def test_marker_drifting_off_centre_retunes_the_delay_and_retakes(run_session):
    def bump_camera(run, event):
        if event.kind == "capture" and event.data.level_index == 0 and event.data.n == 1:
            run.drv.simulator.options.camera_mm += 8.0   # the camera was knocked 8 mm downstream

    run = run_session(TWO_LEVELS, on_event=bump_camera).start()
    assert run.error is None
    view = run.view()
    caps = check_folder(view)
    assert len(caps) == 4 and all(c["error"] == "" for c in caps)
    assert all(abs(c["marker_offset_px"]) < 3 for c in caps)
    attempts = view.attempts()
    assert [a["kind"] for a in attempts] == ["off-centre"]
    # 8 mm at 0.4 m/s is 20 ms more delay; the second tuning found it.
    assert caps[1]["delay_ms"] - caps[0]["delay_ms"] == pytest.approx(20.0, abs=1.5)
