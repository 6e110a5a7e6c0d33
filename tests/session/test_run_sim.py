"""A whole session against sim:// with the sim camera: storage, auto delay, calibration."""

import json
import math

import pytest

from blurmeter.datasets import load_dataset
from blurmeter.session import SessionEvent

from .conftest import check_folder

PLAN = '''
name = "e2e"
levels = [0.0, 0.3, 0.6, 0.9]
per_level = 2
'''


def test_session_captures_every_level_centred_and_calibrates(run_session):
    run = run_session(PLAN).start()
    assert run.error is None
    view = run.view()
    assert view.state == "finished"
    caps = check_folder(view)
    assert len(caps) == 8
    levels = view.levels()
    assert [lv["captured"] for lv in levels] == [2, 2, 2, 2]
    assert not any(lv["failed"] for lv in levels)
    for c in caps:
        # Labelled with what the rig measured at the shot, within the stability gate.
        assert abs(c["measured_mps"] - c["velocity"]) <= 0.01 + 1e-9
        assert c["set_mps"] == pytest.approx(c["velocity"])
        meta = json.loads(c["meta_json"])
        assert meta["truth"] == "simulator"
        if c["velocity"] > 0:
            # The automatic delay put the smear's centre on the crop centre: within 0.5 mm.
            assert abs(meta["marker_mid_exposure_arc_mm"]) < 0.5
            assert abs(c["marker_offset_px"]) < 3
        assert c["error"] == ""
    maq = [lv["maq_mean"] for lv in levels]
    assert maq == sorted(maq) and maq[-1] > maq[0] + 25
    # Every delay tried is recorded, the last one of each moving level being the one used.
    trials = view.delay_trials()
    for lv_index, lv in enumerate(levels[1:], start=1):
        mine = [t for t in trials if t["level_index"] == lv_index]
        assert mine and mine[-1]["outcome"] == "centred"
        assert mine[-1]["delay_ms"] == pytest.approx(lv["delay_ms"])
    # The delay scales like 1/v (a fixed arc from beam to camera, less half the exposure).
    d = {lv["velocity"]: lv["delay_ms"] for lv in levels[1:]}
    assert d[0.3] > d[0.6] > d[0.9]
    # The calibration was fitted and stored; the finished event carried the same document.
    cal = view.calibration()
    assert cal["calibration"]["full"]["n_levels"] == 4
    assert view.model() is not None
    sent = run.kinds("finished")[0]["calibration"]
    for key in ("restricted", "full"):
        assert sent[key]["coefficients"] == cal["calibration"][key]["coefficients"]
    # blurmeter batch reads the session folder as a dataset with the same velocities.
    ds = load_dataset(view.folder / "images")
    assert ds.layout == "manifest" and len(ds) == 8
    assert ds.velocities == [0.0, 0.3, 0.6, 0.9]


def test_events_arrive_in_order_and_progress_counts_to_the_total(run_session):
    run = run_session(PLAN.replace("[0.0, 0.3, 0.6, 0.9]", "[0.0, 0.5]") + "degree = 1\n").start()
    kinds = [e.kind for e in run.events if e.kind not in ("log", "progress", "delay_trial")]
    assert kinds == ["level_started", "capture", "capture", "level_finished",
                     "level_started", "capture", "capture", "level_finished", "finished"]
    progress = run.kinds("progress")
    assert [p["done"] for p in progress] == sorted(p["done"] for p in progress)
    assert progress[-1]["done"] == progress[-1]["total"] == 4
    assert all(isinstance(e, SessionEvent) for e in run.events)


def test_fixed_delay_table_is_used_and_a_wrong_one_is_flagged(run_session):
    plan = PLAN.replace("[0.0, 0.3, 0.6, 0.9]", "[0.5]") + 'delay_ms = {"0.5" = 60.0}\ndegree = 0\n'
    run = run_session(plan).start()
    view = run.view()
    caps = view.store.captures()
    assert [c["delay_ms"] for c in caps] == [60.0, 60.0]
    assert view.delay_trials() == []
    # 60 ms at 0.5 m/s puts the marker ~20 mm (~80 px) past the axis: flagged, kept out of the fit.
    for c in caps:
        assert "from the crop centre" in c["error"]
        assert abs(c["marker_offset_px"]) > 40
    assert view.levels()[0]["unusable"] == 2


def test_stop_leaves_a_resumable_session(run_session):
    def stop_after_first(run, event):
        if event.kind == "capture":
            run.session.abort()

    run = run_session(PLAN, on_event=stop_after_first).start()
    view = run.view()
    assert view.state == "interrupted"
    assert len(check_folder(view)) == 1
    again = run_session(PLAN)
    again.folder = run.folder
    again.start(resume=True)
    view = again.view()
    assert view.state == "finished"
    assert len(check_folder(view)) == 8
    assert not math.isnan(view.levels()[0]["maq_mean"])


def test_alternate_direction_reverses_the_rod_and_still_centres_the_marker(run_session):
    run = run_session('name = "alt"\nlevels = [0.4, 0.6, 0.8]\nper_level = 1\ndirection = "alternate"\n').start()
    assert run.error is None
    caps = run.view().store.captures()
    assert [c["direction"] for c in caps] == ["CW", "CCW", "CW"]
    truth = [json.loads(c["meta_json"])["direction"] for c in caps]
    assert truth == ["CW", "CCW", "CW"]          # the rod really turned the other way
    for c in caps:
        assert abs(json.loads(c["meta_json"])["marker_mid_exposure_arc_mm"]) < 0.5
        assert c["error"] == ""
