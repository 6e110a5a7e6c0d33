"""SIGKILL mid-session, then `session resume`: integrity, no duplicate, nothing half-written."""

import os
import signal
import sqlite3
import subprocess
import sys
import time

import pytest

from blurmeter.session import open_session
from blurmeter.session.store import SessionStore

from .conftest import FAST_RIG, check_folder

PLAN = '''
name = "kill"
levels = [0.0, 0.2, 0.4, 0.6, 0.8, 1.0]
per_level = 2
''' + FAST_RIG


def _cli(*args, **kw):
    return subprocess.Popen([sys.executable, "-m", "blurmeter.cli", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, **kw)


def _captures(folder):
    db = folder / "session.sqlite"
    if not db.exists():
        return 0
    try:
        con = sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=1)
        try:
            return con.execute("SELECT COUNT(*) FROM captures").fetchone()[0]
        finally:
            con.close()
    except sqlite3.Error:
        return 0


@pytest.mark.skipif(not hasattr(signal, "SIGKILL"), reason="needs SIGKILL")
def test_sigkill_then_resume(tmp_path):
    plan = tmp_path / "plan.toml"
    plan.write_text(PLAN)
    folder = tmp_path / "session"
    proc = _cli("session", "run", str(plan), "--rig", "sim://?speedup=max&seed=5", "--camera", "sim",
                "--out", str(folder), "--quiet")
    try:
        # Kill it once a few captures are committed (no wall-clock judgement: we poll the DB).
        deadline = time.monotonic() + 300
        while _captures(folder) < 3:
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "the session made no progress"
            time.sleep(0.01)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait()
    assert proc.returncode == -signal.SIGKILL

    with open_session(folder) as view:
        assert view.state == "interrupted"     # recorded as running, but no live runner
        assert view.integrity() == "ok"
        killed_at = len(view.captures())
    assert 3 <= killed_at < 12
    # Simulate the worst moment too: an image renamed into place whose row never committed, and a
    # temp file of the next one.
    store = SessionStore(folder)
    nxt = store.levels()[2]["folder"]
    (folder / "images" / nxt).mkdir(parents=True, exist_ok=True)
    (folder / "images" / nxt / "9.jpg").write_bytes(b"\xff\xd8\xff uncommitted")
    (folder / "images" / nxt / ".10.jpg.tmp").write_bytes(b"\xff\xd8\xff half")
    store.close()

    res = _cli("session", "resume", str(folder), "--quiet")
    out, err = res.communicate(timeout=600)
    assert res.returncode == 0, err
    with open_session(folder) as view:
        assert view.state == "finished"
        caps = check_folder(view)
        assert len(caps) == 12
        assert [lv["captured"] for lv in view.levels()] == [2] * 6
        notes = [e["text"] for e in view.log()]
    assert any("moved uncommitted images/" in t for t in notes)
    assert any("removed half-written images/" in t for t in notes)
    assert (folder / "orphans").is_dir()
    assert "Calibration" in out and str(folder) in out
