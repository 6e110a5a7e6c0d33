"""A short session against the real firmware in simavr (simavr://, about real time: 3 levels)."""

import os

import pytest

from blurmeter.cli import main
from blurmeter.rig.simavr import build_virtual_rig, toolchain_missing
from blurmeter.session import open_session

from .conftest import check_folder

PLAN = '''
name = "simavr"
levels = [0.0, 0.6, 1.0]
per_level = 1
settle_timeout_s = 30
[rig]
hold_n = 5
focus_ms = 50
release_ms = 20
'''


@pytest.fixture(scope="module")
def simavr():
    missing = toolchain_missing()
    if missing is not None:
        if os.environ.get("BM_REQUIRE_SIM") == "1":
            pytest.fail(f"BM_REQUIRE_SIM=1 but {missing}")
        pytest.skip(missing)
    build_virtual_rig()


def test_three_level_session_on_the_real_firmware_from_the_cli(simavr, tmp_path, capsys):
    plan = tmp_path / "plan.toml"
    plan.write_text(PLAN)
    folder = tmp_path / "session"
    rc = main(["session", "run", str(plan), "--rig", "simavr://", "--camera", "sim", "--out", str(folder),
               "--quiet"])
    assert rc == 0          # every level done; the restricted fit needs more levels and says so
    out = capsys.readouterr().out
    assert "restricted range not fitted" in out and f"Session folder: {folder}" in out
    view = open_session(folder)
    assert view.state == "finished"
    caps = check_folder(view)
    assert [c["velocity"] for c in caps] == [0.0, 0.6, 1.0]
    assert caps[0]["manual"] == 1 and caps[1]["manual"] == 0
    for c in caps:
        assert abs(c["measured_mps"] - c["velocity"]) <= 0.01 + 1e-9
        assert c["error"] == ""
    # The firmware's SHOT reports the delay it was timed with: the tuned one.
    levels = view.levels()
    assert caps[1]["delay_ms"] == pytest.approx(levels[1]["delay_ms"], abs=1e-3)
    assert caps[2]["maq"] > caps[1]["maq"] > caps[0]["maq"]
