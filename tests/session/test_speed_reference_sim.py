"""Issue 14 on sim://: a session across 0.05-1.0 m/s with the tight tolerance finishes, and the rod's
TRUE speed at every shot (the simulator's truth, not the tachometer) is within 2 mm/s of the level.
The motor is drawn from the family (``motor=random``) and the board starts untuned, so the plan's
default ``[rig] tune = "auto"`` runs the firmware's TUNE first."""

from .conftest import FAST_RIG

PLAN = '''
name = "reference"
levels = [0.05, 0.1, 0.2, 0.5, 1.0]
per_level = 1
degree = 1
delay_ms = 0
# Stable means hold_n (20) readings of the one-revolution mean within 3 mm/s: after a step that is
# two revolutions, 126 s at 0.05 m/s, beyond the default 60 s.
settle_timeout_s = 200
'''


def test_tight_tolerance_session_on_a_random_untuned_motor(run_session):
    run = run_session(PLAN, url="sim://?speedup=max&seed=41&motor=random&record=none",
                      rig_settings=FAST_RIG + "tol = 0.003\n").start()
    assert run.error is None
    view = run.view()
    assert view.state == "finished"
    log = [row["text"] for row in view.store.table("log")]
    assert any("no valid TUNE record (NONE): tuning the motor" in t for t in log), log
    levels = view.store.levels()
    assert [round(lv["velocity"], 3) for lv in levels] == [0.05, 0.1, 0.2, 0.5, 1.0]
    assert all(lv["status"] == "done" for lv in levels), [(lv["velocity"], lv["reason"]) for lv in levels]
    caps = view.store.captures()
    assert len(caps) == 5, "every level stable within tol = 0.003 m/s and captured"
    for c in caps:
        truth = run.drv.simulator.shot_truth(c["seq"])
        assert truth is not None
        assert abs(truth.true_speed_mps - c["set_mps"]) <= 0.002, (c["set_mps"], truth.true_speed_mps)
