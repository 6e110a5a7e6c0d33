"""Half-made folders, the stored name, plans checked against the board before anything moves,
incomplete exports, what resume keeps, and the simulated camera's LCD (issue 17, items 11-15)."""

from __future__ import annotations

import json
import sqlite3

import pytest

from blurmeter.cli import main
from blurmeter.session import PlanError, parse_plan
from blurmeter.session.store import DB_NAME, SessionStore, StoreError

from .conftest import FAST_RIG

SIM = "sim://?speedup=max&seed=2"


def _store(folder, name="good"):
    return SessionStore.create(folder, name=name, plan_toml=f'name = "{name}"\n', levels=[0.3, 0.6],
                               folders=["0.3", "0.6"], directions=["CW", "CW"], per_level=1)


def _main(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_the_stored_name_is_the_sessions(tmp_path):
    store = _store(tmp_path / "a", name="lab-3")
    assert store.session_row()["name"] == "lab-3"


def test_a_full_disk_while_creating_leaves_no_half_made_database(tmp_path, monkeypatch):
    import blurmeter.session.store as store_mod

    def full():
        raise sqlite3.OperationalError("database or disk is full")

    monkeypatch.setattr(store_mod, "utc_now", full)
    with pytest.raises(StoreError) as err:
        _store(tmp_path / "b")
    assert err.value.kind == "disk-full"
    assert not (tmp_path / "b").exists()  # it made the folder, so it took it away again


def test_half_made_folders_are_listed_and_named_never_a_traceback(tmp_path, capsys):
    _store(tmp_path / "good").close()
    # What an older blurmeter left when the disk filled up: the schema but no session row.
    old = tmp_path / "old"
    (old / "images").mkdir(parents=True)
    (old / "plan.toml").write_text('name = "old"\n')
    conn = sqlite3.connect(old / DB_NAME)
    conn.execute("CREATE TABLE session (id INTEGER PRIMARY KEY, name TEXT)")
    conn.commit()
    conn.close()
    # The plan and images/ written, the database never.
    nodb = tmp_path / "nodb"
    (nodb / "images").mkdir(parents=True)
    (nodb / "plan.toml").write_text('name = "nodb"\n')

    code, out, _ = _main(capsys, "session", "list", str(tmp_path), "--json")
    rows = {r["folder"].rsplit("/", 1)[-1]: r for r in json.loads(out)["sessions"]}
    assert code == 0 and set(rows) == {"good", "old", "nodb"}
    assert rows["good"]["state"] == "interrupted" and rows["good"]["name"] == "good"
    assert rows["old"]["half_made"] and "no session record" in rows["old"]["error"]
    assert rows["nodb"]["half_made"] and "has a plan but no session.sqlite" in rows["nodb"]["error"]
    code, out, _ = _main(capsys, "session", "list", str(tmp_path))
    assert code == 0 and sum(line.startswith("half-made ") for line in out.splitlines()) == 2
    for action in ("show", "resume"):
        code, _, err = _main(capsys, "session", action, str(old))
        assert code == 2 and "half-made session folder" in err and "Traceback" not in err


def test_impossible_plans_are_refused_at_plan_check():
    with pytest.raises(PlanError, match="degree must be 1..5"):
        parse_plan("levels = [0.1, 0.2, 0.3]\ndegree = 100\n")
    with pytest.raises(PlanError, match="2 level\\(s\\) cannot calibrate a degree-2 fit"):
        parse_plan("levels = [0.3, 0.6]\n")
    with pytest.raises(PlanError, match=r"\[rig\] tol: 5 is out of range"):
        parse_plan("levels = [0.3, 0.6]\ndegree = 1\n[rig]\ntol = 5\n")
    assert parse_plan("levels = [0.5]\ndegree = 0\n").degree == 0  # images only


@pytest.mark.parametrize("plan,why", [
    ('levels = [0.0, 0.5, 6.0]\n', "6 m/s exceed the board's max_speed of 5 m/s"),
    ('levels = [0.3, 0.5, 0.8]\n[rig]\nmax_speed = 0.6\n', "0.8 m/s exceed the board's max_speed of 0.6"),
    ('levels = [0.3, 0.5, 0.8]\n[rig]\nnope = 1\n', "plan [rig] nope = 1"),
])
def test_a_plan_the_board_cannot_run_is_refused_before_anything_moves(tmp_path, capsys, plan, why):
    path = tmp_path / "plan.toml"
    path.write_text('name = "limits"\nper_level = 1\n' + plan)
    code, _, err = _main(capsys, "session", "run", str(path), "--rig", SIM, "--camera", "sim",
                         "--root", str(tmp_path / "runs"), "--quiet")
    assert code == 2 and why in err and "Traceback" not in err
    assert not (tmp_path / "runs").exists() or not any((tmp_path / "runs").iterdir())


@pytest.fixture(scope="module")
def interrupted(tmp_path_factory):
    """A session stopped after its first capture (3 levels planned, 1 image each)."""
    from blurmeter.camera import open_camera
    from blurmeter.rig import open_rig
    from blurmeter.session import Session

    folder = tmp_path_factory.mktemp("inc") / "s"
    plan = parse_plan('name = "inc"\nlevels = [0.3, 0.5, 0.7]\nper_level = 1\n' + FAST_RIG)
    with open_rig(SIM) as drv:
        cam = open_camera("sim", rig=drv, settings=plan.camera)
        session = Session.create(plan, drv, cam, out=folder, rig_url=SIM, camera_spec="sim")
        session.run(lambda e: session.abort() if e.kind == "capture" else None)
        session.store.close()
        cam.close()
    return folder


def test_export_refuses_an_incomplete_session_unless_asked(interrupted, capsys, tmp_path):
    code, _, err = _main(capsys, "session", "export", str(interrupted), "--out", str(tmp_path / "e"))
    assert code == 2 and "incomplete" in err and "--allow-incomplete" in err
    assert "0.5 m/s 0/1" in err and not (tmp_path / "e").exists()
    code, out, err = _main(capsys, "session", "export", str(interrupted), "--out", str(tmp_path / "e"),
                           "--allow-incomplete", "--json")
    doc = json.loads(out)
    missing = [m["velocity"] for m in doc["incomplete"]["missing_levels"]]
    assert code == 0 and doc["incomplete"]["state"] == "interrupted" and missing == [0.5, 0.7]
    summary = json.loads((tmp_path / "e" / "summary.json").read_text())
    assert [m["velocity"] for m in summary["incomplete"]["missing_levels"]] == [0.5, 0.7]


def test_resume_keeps_the_history_and_logs_itself(interrupted, capsys):
    other = "sim://?speedup=max&seed=3"
    code, _, err = _main(capsys, "session", "resume", str(interrupted), "--rig", other, "--quiet")
    assert code == 0, err
    code, out, _ = _main(capsys, "session", "show", str(interrupted), "--json")
    doc = json.loads(out)
    assert [(c["action"], c["rig_url"]) for c in doc["connections"]] == [("run", SIM), ("resume", other)]
    assert doc["rig"] == other and doc["state"] == "finished"
    from blurmeter.session import open_session

    with open_session(interrupted) as view:
        texts = [e["text"] for e in view.log()]
    assert any(t.startswith("resumed: the session was interrupted (stopped by the operator); "
                            f"1 capture(s) kept; rig {other} (before: {SIM})") for t in texts)


def test_the_simulated_cameras_lcd_shows_the_target_and_the_boards_tolerance(monkeypatch):
    import blurmeter.sim as sim_mod
    from blurmeter.camera import open_camera
    from blurmeter.rig import ShotEvent

    seen = {}
    real = sim_mod.render_frame

    def spy(v, **kw):
        seen.update(kw, v=v)
        return real(v, **kw)

    monkeypatch.setattr(sim_mod, "render_frame", spy)
    cam = open_camera("sim")
    shot = ShotEvent(1000, "SHOT", (), seq=1, measured_mps=0.106, target_mps=0.10, delay_ms=0.0,
                     actual_delay_ms=0.0, manual=False)
    cam.capture(shot, 1.0)
    assert seen["lcd_set_mps"] == 0.10 and seen["lcd_tol_mps"] == 0.01
    from blurmeter.sim.render import _lcd_lines

    assert _lcd_lines(0.10, 0.106, 0.01)[0] == "SET   0.10 m/s"
    assert _lcd_lines(0.10, 0.106, 0.01)[2] == "TOL   0.01 m/s"


def test_the_delay_tuner_knows_when_only_a_negative_delay_would_do():
    """At 3 m/s the marker of a rig whose camera sits 10.8 mm of travel past a 0.5 m/s shot
    at 21.5 ms is out of the frame at every delay tried: the search runs into 0 ms."""
    from blurmeter.session.autodelay import DelayTuner
    from blurmeter.session.plan import AutoDelay

    tuner = DelayTuner(AutoDelay())
    tuner.tuned.append((0.5, 21.5))
    delay = tuner.begin_level(3.0, "CW")
    for _ in range(8):
        _, delay = tuner.observe(delay, 3.0, None)
    assert tuner.below_zero and delay >= 0.0
    tuner.begin_level(0.5, "CW")
    assert not tuner.below_zero
    assert tuner.observe(21.5, 0.5, 0.4) == ("centred", 21.5) and not tuner.below_zero
