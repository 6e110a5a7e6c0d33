"""A plain ``pip install .`` (a wheel, not ``-e``) runs the main job outside the checkout.

The wheel is built from this checkout and installed into a fresh venv in a temporary folder; the
venv sees the test venv's site-packages through a ``.pth`` line for the dependencies (offline, and
a plain path line does not run the editable install's hook, so ``blurmeter`` is the wheel's). It
runs with no ``BLURMETER_FIRMWARE`` from a folder outside the checkout, with its own
``XDG_CACHE_HOME``: a short ``sim://`` session (which compiles the wheel's copy of bm_core into
the cache), ``blurmeter gui --screenshot``, and, for ``simavr://``, the Makefile targets it
builds are complete in the cache copy (``make -n``; the full AVR build takes longer than this
test may, and is what the conformance suite runs from the checkout).
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import site
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _run(cmd, timeout=300, **kw):
    with subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                          **kw) as proc:
        try:
            out, err = proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            # Python's faulthandler (PYTHONFAULTHANDLER, set below) prints every thread's
            # stack on SIGABRT: a hang says where it hung.
            proc.send_signal(signal.SIGABRT)
            try:
                out, err = proc.communicate(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
                out, err = proc.communicate()
            pytest.fail(f"{cmd}: no end after {timeout} s\n{out[-2000:]}\n{err[-6000:]}")
    done = subprocess.CompletedProcess(cmd, proc.returncode, out, err)
    assert done.returncode == 0, f"{cmd}: rc {done.returncode}\n{done.stdout[-2000:]}\n{done.stderr[-3000:]}"
    return done


def test_a_wheel_install_runs_sim_sessions_and_the_window(tmp_path):
    wheels = tmp_path / "wheels"
    _run([sys.executable, "-m", "pip", "wheel", str(ROOT), "--no-deps", "--no-build-isolation",
          "-q", "-w", str(wheels)])
    (wheel,) = wheels.glob("blurmeter-*.whl")
    venv = tmp_path / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", str(venv)])
    py = venv / "bin" / "python"
    _run([sys.executable, "-m", "pip", "--python", str(py), "install", "--no-deps", "-q", str(wheel)])
    sp = Path(_run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"])
              .stdout.strip())
    (sp / "test-venv.pth").write_text(site.getsitepackages()[0] + "\n")

    work = tmp_path / "elsewhere"
    work.mkdir()
    env = {k: v for k, v in os.environ.items()
           if k not in ("BLURMETER_FIRMWARE", "BLURMETER_SIMRIG_CACHE", "PYTHONPATH")}
    env.update(XDG_CACHE_HOME=str(tmp_path / "cache"), QT_QPA_PLATFORM="offscreen",
               PYTHONFAULTHANDLER="1")
    where = _run([str(py), "-c", "import blurmeter; print(blurmeter.__file__)"], cwd=work, env=env)
    assert Path(where.stdout.strip()).is_relative_to(venv)

    blurmeter = str(venv / "bin" / "blurmeter")
    (work / "plan.toml").write_text('name = "wheel"\nlevels = [0.3, 0.6]\nper_level = 1\ndegree = 1\n')
    done = _run([blurmeter, "session", "run", "plan.toml", "--rig", "sim://?speedup=max&seed=1",
                 "--camera", "sim", "--out", "s1", "--json", "--quiet"], cwd=work, env=env)
    doc = json.loads(done.stdout)
    assert doc["state"] == "finished" and doc["captures"] == 2
    assert all(lv["status"] == "done" for lv in doc["levels"])
    assert list((tmp_path / "cache" / "blurmeter" / "simrig").glob("bmcore-*.so"))
    assert not (ROOT / "host" / "blurmeter" / "_firmware").exists()

    _run([blurmeter, "gui", "--screenshot", "shot.png", "--after", "0.5", "--settings",
          "gui.ini"], cwd=work, env=env)
    assert (work / "shot.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    if shutil.which("make") is None:
        pytest.skip("make is not installed: simavr:// cannot be checked")
    root = Path(_run([str(py), "-c", "from blurmeter.rig._sources import make_root; "
                      "print(make_root())"], cwd=work, env=env).stdout.strip())
    assert root.is_relative_to(tmp_path / "cache")
    # every source of the harness and the firmware is there (make -n fails on a missing one)
    _run(["make", "-n", "-C", str(root), "sim", "build/firmware/blurmeter.hex"], env=env)
