"""`blurmeter session ...` from the command line (in process, against sim://)."""

import csv
import json

import pytest

from blurmeter.cli import main

from .conftest import FAST_RIG

PLAN = 'name = "cli"\nlevels = [0.0, 0.4, 0.8]\nper_level = 1\n' + FAST_RIG


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("cli")
    plan = tmp / "plan.toml"
    plan.write_text(PLAN)
    return tmp, plan


def test_run_show_list_export(finished, capsys):
    tmp, plan = finished
    out_dir = tmp / "s"
    rc = main(["session", "run", str(plan), "--rig", "sim://?speedup=max&seed=4", "--camera", "sim",
               "--out", str(out_dir), "--quiet"])
    out = capsys.readouterr().out
    assert rc == 0
    assert f"Session folder: {out_dir}" in out
    assert "Calibration" in out and "0.400  CW     1/1" in out

    assert main(["session", "show", str(out_dir), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["kind"] == "session" and doc["schema"] == 1 and doc["state"] == "finished"
    assert doc["captures"] == 3 and [lv["captured"] for lv in doc["levels"]] == [1, 1, 1]
    assert doc["levels"][2]["maq_mean"] > doc["levels"][1]["maq_mean"] > doc["levels"][0]["maq_mean"]

    assert main(["session", "list", str(tmp), "--json"]) == 0
    listed = json.loads(capsys.readouterr().out)["sessions"]
    assert [s["folder"] for s in listed] == [str(out_dir)] and listed[0]["state"] == "finished"

    assert main(["session", "export", str(out_dir), "--json"]) == 0
    exp = json.loads(capsys.readouterr().out)
    names = sorted(p.rsplit("/", 1)[-1] for p in exp["files"])
    assert names == ["levels.jpg", "model.json", "pipeline.json", "results.csv", "summary.json"]
    from blurmeter.imageio import read_image

    sheet = read_image(out_dir / "export" / "levels.jpg")
    assert sheet.shape == (220, 3 * 220, 3)          # one crop per level, side by side
    # The marker (dark) is in the middle of every tile.
    for k in range(3):
        tile = sheet[:, 220 * k:220 * (k + 1)].mean(axis=2)
        assert tile[100:120, 100:120].mean() < 100 < tile[190:, :30].mean()
    with open(out_dir / "export" / "results.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [float(r["velocity"]) for r in rows] == [0.0, 0.4, 0.8]
    assert all(abs(float(r["measured_velocity"]) - float(r["velocity"])) <= 0.01 for r in rows)
    summary = json.loads((out_dir / "export" / "summary.json").read_text())
    assert summary["images"] == 3

    # A finished session cannot be resumed.
    assert main(["session", "resume", str(out_dir)]) == 2
    assert "is finished" in capsys.readouterr().err


@pytest.mark.parametrize("args,words", [
    (["session", "run", "PLAN", "--rig", "sim://?speedup=max", "--camera", "nikon"], "unknown camera 'nikon'"),
    (["session", "run", "MISSING", "--rig", "sim://", "--camera", "sim"], "plan file not found"),
    (["session", "run", "PLAN", "--rig", "sim://?warp=9", "--camera", "sim"], "warp"),
    (["session", "show", "NOWHERE"], "not a blurmeter session"),
])
def test_user_errors_exit_2_with_a_message(finished, capsys, args, words):
    tmp, plan = finished
    args = [str(plan) if a == "PLAN" else str(tmp / "nope.toml") if a == "MISSING" else
            str(tmp / "nowhere") if a == "NOWHERE" else a for a in args]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.startswith("blurmeter: error: ") and words in err


def test_run_refuses_a_non_empty_out_folder(finished, capsys):
    tmp, plan = finished
    busy = tmp / "busy"
    busy.mkdir()
    (busy / "notes.txt").write_text("mine")
    assert main(["session", "run", str(plan), "--rig", "sim://?speedup=max", "--camera", "sim",
                 "--out", str(busy), "--quiet"]) == 2
    assert "exists and is not empty" in capsys.readouterr().err
    assert sorted(p.name for p in busy.iterdir()) == ["notes.txt"]
