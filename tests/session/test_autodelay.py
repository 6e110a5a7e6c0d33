"""The delay tuner against a linear model of the rig: marker x = k(v) * (delay - ideal)."""

import pytest

from blurmeter.session import AutoDelay
from blurmeter.session.autodelay import DelayTuner


def rig_offset(delay_ms, v, *, beam_to_axis_mm=15.0, latency_ms=0.0, px_per_mm=4.2, motion=-1):
    """x offset (px) of the marker from the crop centre for a delay, as the sim rig would give."""
    travel_mm = v * (delay_ms + latency_ms)            # 1 m/s = 1 mm/ms
    arc = travel_mm - beam_to_axis_mm                   # + = downstream of the axis
    if abs(arc) > 100:
        return None                                     # out of the frame
    return motion * arc * px_per_mm


def tune(tuner, v, direction="CW", **rig):
    d = tuner.begin_level(v, direction)
    tried = [d]
    for _ in range(10):
        outcome, d = tuner.observe(d, v, rig_offset(d, v, **rig))
        if outcome == "centred":
            return d, tried
        tried.append(d)
    raise AssertionError(f"did not converge: {tried}")


def test_first_level_converges_with_the_right_guess_in_two_probes():
    tuner = DelayTuner(AutoDelay(), start_ms=0.0)
    d, tried = tune(tuner, 0.1)
    assert d == pytest.approx(150.0, abs=8 / (4.2 * 0.1))
    assert len(tried) == 2


def test_wrong_direction_guess_is_learnt_by_the_secant_step():
    tuner = DelayTuner(AutoDelay(cw_motion="right", px_per_mm=2.0), start_ms=100.0)
    d, tried = tune(tuner, 0.5)
    assert abs(rig_offset(d, 0.5)) <= 2
    assert len(tried) <= 6  # one overshoot out of the frame, one search step, then the secant
    assert tuner.slope["CW"] == pytest.approx(-4.2, rel=1e-6)  # measured, carried on


def test_later_levels_are_predicted_from_the_travel_model_with_latency():
    tuner = DelayTuner(AutoDelay(), start_ms=0.0)
    rig = dict(beam_to_axis_mm=40.0, latency_ms=12.0)
    tune(tuner, 0.2, **rig)
    tune(tuner, 0.4, **rig)
    # Two tuned levels fit travel = D - L v: the third level's first guess is already centred.
    first = tuner.begin_level(0.8, "CW")
    assert abs(rig_offset(first, 0.8, **rig)) <= 2
    d, tried = tune(tuner, 0.8, **rig)
    assert tried == [first]


def test_marker_outside_the_frame_starts_a_search_around_the_last_delay():
    tuner = DelayTuner(AutoDelay(search_step_mm=120.0), start_ms=800.0)  # 385 mm downstream at 0.5 m/s
    d, tried = tune(tuner, 0.5)
    assert abs(rig_offset(d, 0.5)) <= 2
    # Steps alternate around the start: +240 ms, -240 ms, +480, -480, ...
    assert tried[1:3] == [pytest.approx(1040.0), pytest.approx(560.0)]


def test_delays_stay_in_the_firmware_range():
    tuner = DelayTuner(AutoDelay(), start_ms=0.0)
    tuner.begin_level(0.5, "CW")
    outcome, d = tuner.observe(0.0, 0.5, -300.0)  # marker far downstream at delay 0: can't go lower
    assert outcome == "adjust" and d == 0.0
