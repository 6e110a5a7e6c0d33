"""Command-line interface: ``blurmeter <command> ...``.

Each sub-command lives in its own module in this package and exposes
``register(subparsers)``, which adds an ``argparse`` parser and binds
``func=run`` through ``set_defaults``; ``run(args)`` returns the exit code.
Adding a command means adding a module and listing it in ``_COMMANDS``.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from .. import __version__

# Order is the order shown by ``blurmeter --help``.
_COMMANDS = ("analyze", "batch", "calibrate", "estimate", "gui", "session", "rig", "simulate",
             "robustness", "sensitivity", "report")


#: When the running command began (``time.monotonic()``), set by :func:`main`.
_started: float | None = None


def command_started() -> float:
    """When the running command began: the process's start when :func:`main` runs as the
    program (``argv`` from the command line: the interpreter and the imports are part of what
    the user waits for), else when ``main`` was called (an embedding program, the tests)."""
    import time

    return _started if _started is not None else time.monotonic()


def _process_start() -> float:
    """``time.monotonic()`` at which this process started, to 10 ms; now when the platform
    does not say (Linux does, in /proc)."""
    import os
    import time

    now = time.monotonic()
    try:
        with open("/proc/self/stat") as fh:
            # Field 22 (starttime, clock ticks after boot); the command name before it may hold spaces.
            ticks = int(fh.read().rsplit(")", 1)[1].split()[19])
        age = time.clock_gettime(time.CLOCK_BOOTTIME) - ticks / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError, AttributeError):
        return now
    # CLOCK_BOOTTIME runs on through a suspend and CLOCK_MONOTONIC does not: an age is the same on both.
    return now - age if 0.0 <= age < 86400.0 else now


class CliError(Exception):
    """A user-facing error: printed as ``blurmeter: error: ...``, exit code 2."""


class Terminated(KeyboardInterrupt):
    """SIGTERM or SIGHUP: unwinds like Ctrl-C (every ``finally`` runs, so an open rig gets its
    HALT and a simavr child is stopped; a session is left interrupted and resumable), then the
    command exits with 128 + the signal number (143, 129)."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


def _install_signal_handlers() -> dict:
    """SIGTERM/SIGHUP raise :class:`Terminated` in the main thread (once; a second signal during
    the clean-up is ignored, so the HALT gets out). Returns the handlers it replaced."""
    import os
    import signal

    main_pid = os.getpid()
    seen: list[int] = []

    def handler(signum, frame):
        if os.getpid() != main_pid:
            # A forked worker (batch's pool) that got the group's signal: the main process
            # winds the pool down; a worker that died here would break it mid-shutdown.
            return
        if seen:
            return
        seen.append(signum)
        raise Terminated(signum)

    previous = {}
    for name in ("SIGTERM", "SIGHUP"):
        sig = getattr(signal, name, None)
        if sig is not None:
            try:
                previous[sig] = signal.signal(sig, handler)
            except ValueError:  # not the main thread (an embedding program): leave them alone
                pass
    return previous


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The ``blurmeter`` parser; ``only``: register that one command (what ``main`` runs: the
    other commands' modules, the rig's and the window's among them, cost a batch ~0.2 s to import)."""
    parser = argparse.ArgumentParser(
        prog="blurmeter",
        description=(
            "Measure motion blur with the MAPE-ROPE-MAQ scanline pipeline, "
            "calibrate blur against velocity, and simulate the rig."
        ),
    )
    from ..pipeline._compiled import describe

    parser.add_argument("--version", action="version", version=f"blurmeter {__version__} ({describe()})")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in ((only,) if only in _COMMANDS else _COMMANDS):
        module = importlib.import_module(f"{__name__}.{name}")
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    import signal
    import time

    global _started
    _started = _process_start() if argv is None else time.monotonic()
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(argv[0] if argv else None)
    args = parser.parse_args(argv)
    # The window has its own close path (and Qt's loop would hold a Python handler back).
    previous = _install_signal_handlers() if args.command != "gui" else {}
    try:
        return int(args.func(args) or 0)
    except CliError as exc:
        print(f"blurmeter: error: {exc}", file=sys.stderr)
        return 2
    except Terminated as exc:
        _say(f"blurmeter: terminated by {signal.Signals(exc.signum).name}")
        return 128 + exc.signum
    except KeyboardInterrupt:
        _say("blurmeter: interrupted")
        return 130
    except BrokenPipeError:
        # The reader (e.g. `| head`) went away: not an error worth a traceback.
        # Point stdout at devnull so the interpreter's final flush cannot raise again.
        import os

        try:
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        except (OSError, ValueError):
            pass
        return 141
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


def _say(text: str) -> None:
    try:
        print(text, file=sys.stderr)
    except (OSError, ValueError):  # a closed terminal (SIGHUP) cannot take it
        pass


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
