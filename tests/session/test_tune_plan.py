"""``[rig] tune = "auto"|"never"``: the plan key, TUNE before the first level when the board has
no record, and the motor model in use recorded in the session's log."""

import pytest

from blurmeter.session import PlanError, parse_plan

from .conftest import FAST_RIG

PLAN = '''
name = "tune"
levels = [0.0, 0.4]
per_level = 1
delay_ms = 0
degree = 1
'''


def _log(run):
    return [row["text"] for row in run.view().store.table("log")]


def test_the_plan_key():
    assert parse_plan(PLAN).rig_tune == "auto"
    plan = parse_plan(PLAN + '[rig]\ntune = "never"\ntol = 0.02\n')
    assert plan.rig_tune == "never" and plan.rig == {"tol": 0.02}, "tune is no firmware setting"
    with pytest.raises(PlanError, match='tune must be "auto" or "never"'):
        parse_plan(PLAN + '[rig]\ntune = "always"\n')


UNTUNED = "sim://?speedup=max&seed=1&record=none"


def test_auto_tunes_a_board_without_a_record_and_logs_the_model(run_session):
    # The default (auto) on a board that was never tuned.
    run = run_session(PLAN, url=UNTUNED).start()
    assert run.error is None
    log = _log(run)
    assert any("no valid TUNE record (NONE): tuning the motor" in t for t in log), log
    model = next(t for t in log if t.startswith("rig: motor model from TUNE run now"))
    gain = float(model.split("gain ")[1].split(" ")[0])
    assert abs(gain / (5000 / (255 * 0.97)) - 1) <= 0.05
    assert run.view().state == "finished"


def test_never_leaves_the_board_untuned_and_logs_its_defaults(run_session):
    run = run_session(PLAN, url=UNTUNED, rig_settings=FAST_RIG + 'tune = "never"\n').start()
    assert run.error is None
    log = _log(run)
    assert not any("tuning the motor" in t for t in log)
    assert ("rig: motor model from the board's defaults (never tuned): gain 30.000 mm/s per count, "
            "dead band 0.000 counts, tau not known") in log


def test_a_tuned_board_is_not_tuned_again_and_its_record_is_logged(run_session):
    # sim:// boards come tuned (their EEPROM holds the plant's model): auto leaves them alone.
    run = run_session(PLAN).start()
    assert run.error is None
    log = _log(run)
    assert not any("tuning the motor" in t for t in log)
    model = next(t for t in log if t.startswith("rig: motor model from the board's TUNE record"))
    assert "tau 300 ms" in model, model
