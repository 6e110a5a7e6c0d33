"""The `blurmeter` entry point itself."""

import subprocess
import sys

from blurmeter.cli import build_parser, main


def test_every_command_is_registered_with_help():
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    assert set(sub.choices) == {"analyze", "batch", "calibrate", "estimate", "gui", "rig", "session",
                                "simulate", "robustness", "sensitivity", "report"}
    for name, p in sub.choices.items():
        assert p.format_help().strip(), name


def test_closed_stdout_exits_quietly():
    proc = subprocess.Popen([sys.executable, "-m", "blurmeter.cli", "--help"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()
    err = proc.stderr.read().decode()
    proc.wait(timeout=60)
    # argparse prints help then exits 0 itself, so only the absence of a traceback is guaranteed there.
    assert "Traceback" not in err


def test_closed_stdout_on_json_output(tmp_path):
    proc = subprocess.Popen([sys.executable, "-m", "blurmeter.cli", "simulate", "trajectory",
                             "--out", str(tmp_path / "t.png"), "--json"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()
    err = proc.stderr.read().decode()
    code = proc.wait(timeout=120)
    assert "Traceback" not in err
    assert code == 141


def test_version(capsys):
    import pytest

    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith("blurmeter ")
    from blurmeter.pipeline import backend

    # Says which implementation runs the row stages (bug reports need it).
    assert f"row stages: {'compiled kernels' if backend() == 'compiled' else 'numpy'}" in out


def test_a_command_starts_at_the_process_start_only_when_it_is_the_program(monkeypatch):
    import time

    import pytest

    import blurmeter.cli as cli

    started = cli._process_start()
    assert started <= time.monotonic()
    # Called with argv (embedded, as here): the command starts at the call, not at pytest's start.
    before = time.monotonic()
    try:
        cli.main(["batch", "--help"])
    except SystemExit:
        pass
    assert before <= cli.command_started() <= time.monotonic()
    # As the program (argv from sys.argv), at the process's start: before anything it imported.
    monkeypatch.setattr("sys.argv", ["blurmeter", "batch", "--help"])
    try:
        cli.main()
    except SystemExit:
        pass
    assert cli.command_started() == pytest.approx(started, abs=0.05) and cli.command_started() < before
