"""Plan files: the issue's example, round trip through to_toml, and specific errors."""

import pytest

from blurmeter.session import Plan, PlanError, load_plan, parse_plan

ISSUE_EXAMPLE = '''
name = "sweep"
levels = "0:1:0.1"        # m/s: start:stop:step inclusive, or a list [0.0, 0.25, 0.5]
per_level = 10
direction = "CW"          # CW, CCW or "alternate"
delay_ms = "auto"         # or a number, or a table {"0.5" = 12.0, ...}
settle_timeout_s = 60
on_unstable = "skip"      # or "stop"
[rig]       # any firmware setting (tol, hold_n, kp, ...)
tol = 0.01
hold_n = 20
[camera]    # exposure_s, iso, aperture, white_balance, ... recorded with the data
exposure_s = 0.0166
iso = 560
[pipeline]  # preset and options
preset = "reference"
'''


def test_issue_example_reads_as_written():
    plan = parse_plan(ISSUE_EXAMPLE)
    assert plan.levels == pytest.approx([0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0])
    assert plan.levels[3] == 0.3  # decimal arithmetic: no 0.30000000000000004
    assert plan.per_level == 10 and plan.total_images == 110
    assert plan.delay_ms == "auto" and plan.fixed_delay_for(0.5) is None
    assert plan.rig == {"tol": 0.01, "hold_n": 20}
    assert plan.camera["iso"] == 560
    assert plan.settle_timeout_s == 60.0


def test_round_trip_through_toml_is_equal(tmp_path):
    plan = parse_plan(ISSUE_EXAMPLE.replace('delay_ms = "auto"', 'direction = "alternate"\n' if False else
                                            'delay_ms = {"0" = 0, "0.1" = 150.5, "0.2" = 75, "0.3" = 50,'
                                            ' "0.4" = 37.5, "0.5" = 30, "0.6" = 25, "0.7" = 21.4,'
                                            ' "0.8" = 18.75, "0.9" = 16.7, "1" = 15}'))
    assert plan.fixed_delay_for(0.1) == 150.5
    path = tmp_path / "plan.toml"
    path.write_text(plan.to_toml())
    assert load_plan(path) == plan


def test_alternate_direction_starts_clockwise():
    plan = Plan(direction="alternate")
    assert [plan.direction_for(i) for i in range(4)] == ["CW", "CCW", "CW", "CCW"]


@pytest.mark.parametrize("text,words", [
    ("per_levle = 3", "unknown key(s) per_levle"),
    ("per_level = 0", "per_level must be >= 1"),
    ("per_level = 2.5", "per_level must be an integer"),
    ('levels = "1:0:0.1"', "levels:"),
    ("levels = [0.1, 0.1]", "duplicates"),
    ('direction = "up"', "direction must be one of"),
    ('on_unstable = "retry"', "on_unstable must be skip or stop"),
    ("delay_ms = -1", "delay_ms must be 0..60000"),
    ('levels = [0, 0.5]\ndelay_ms = {"0" = 1}', "no entry for level 0.5"),
    ('[rig]\ntol = "tight"', "[rig] tol must be a number"),
    ('[pipeline]\npreset = "fast"', "[pipeline]"),
    ("[auto_delay]\nmax_tries = 0", "max_tries must be >= 1"),
    ("name = ", "not valid TOML"),
    ('estimator = "sharpness"', "unknown estimator 'sharpness'; choose from maq, blur-length"),
    ('estimator = 3', "estimator must be an estimator's name"),
    ('estimator = "blur-length"\n[estimator_params]\nmargin = 3', "estimator 'blur-length' has no parameter 'margin'; it takes tone_curve"),
    ('estimator = "blur-length"\n[estimator_params]\ntone_curve = "log"', "tone_curve must be one of"),
    ("[estimator_params]\nksize = 3", "the maq estimator takes no parameters"),
])
def test_bad_plans_name_the_problem(text, words):
    with pytest.raises(PlanError) as err:
        parse_plan(text, source="p.toml")
    assert words in str(err.value) and str(err.value).startswith("p.toml: ")


def test_missing_file(tmp_path):
    with pytest.raises(PlanError, match="plan file not found"):
        load_plan(tmp_path / "none.toml")


def test_estimator_and_its_params_round_trip_and_default_to_maq():
    assert parse_plan("").estimator == "maq"          # old plans: the paper's pipeline
    assert parse_plan("").estimator_record()["params"] == {"preset": "reference"}
    plan = parse_plan('estimator = "blur-length"\n[estimator_params]\nmargin_px = 20\n')
    again = parse_plan(plan.to_toml())
    assert again == plan
    rec = again.estimator_record()
    assert rec["name"] == "blur-length" and rec["unit"] == "px" and rec["params"]["margin_px"] == 20
    assert "[estimator_params]" not in parse_plan("").to_toml()


def test_the_estimators_exposure_comes_from_the_camera_unless_the_plan_sets_it():
    plan = parse_plan('estimator = "blur-length"\n[estimator_params]\nmargin_px = 20\n')
    run, note = plan.with_camera_exposure({"camera": "sim", "exposure_s": 0.01})
    assert run.estimator_params == {"margin_px": 20, "exposure_s": 0.01} and "from the camera" in note
    assert run.estimator_record()["params"]["exposure_s"] == 0.01
    assert parse_plan(run.to_toml()) == run                      # the plan as run reads back
    same, note = plan.with_camera_exposure({"camera": "opencv"})  # no exposure reported
    assert same is plan and "does not report its exposure time" in note and "0.0166667 s" in note
    fixed = parse_plan('estimator = "blur-length"\n[estimator_params]\nexposure_s = 0.02\n')
    assert fixed.with_camera_exposure({"exposure_s": 0.01}) == (fixed, None)   # a plan value wins
    maq = parse_plan("")
    assert maq.with_camera_exposure({"exposure_s": 0.01}) == (maq, None)
    lap = parse_plan('estimator = "laplacian"')                  # takes no exposure
    assert lap.with_camera_exposure({"exposure_s": 0.01}) == (lap, None)


def test_the_velocity_key_defaults_to_the_reference_and_round_trips():
    assert parse_plan("").velocity == "reference"
    plan = parse_plan('velocity = "nominal"')
    assert plan.velocity == "nominal" and parse_plan(plan.to_toml()) == plan
    with pytest.raises(PlanError, match='velocity must be "reference"'):
        parse_plan('velocity = "label"')
