"""The session's side of the rig: what a driver error means for a session, the board's limits
against a plan, the plan's [rig] settings, and the firmware settings with their defaults.

The runner asks here instead of reading messages: a driver error is classified by its type
(:class:`~blurmeter.rig.RigFault` carries the fault's name, :class:`~blurmeter.rig.RigReset` a
reboot), and a firmware default comes from :mod:`blurmeter.rig.settings`, the host's one copy of
``defaults.h``.
"""

from __future__ import annotations

__all__ = ["LinkLost", "BoardReset", "LevelFailed", "RigRefused", "RigTimedOut", "call",
           "setting_s", "setting_value", "limits_problem", "push_plan_settings"]


class LinkLost(Exception):
    """The port is gone (the session waits for it)."""


class BoardReset(Exception):
    """The board rebooted (the level spins up again)."""


class LevelFailed(Exception):
    """This level cannot be done (the session goes on, or stops with on_unstable = "stop")."""


class RigRefused(Exception):
    """The board answered ERR."""


class RigTimedOut(Exception):
    """A wait on the rig ran out (raised where the caller asked for it, ``timeout=``)."""


def call(rig, fn, *args, timeout: type[Exception] | None = None, on_fault=None):
    """``fn(*args)`` with the driver's errors as the session's: ``RigReset`` → :class:`BoardReset`,
    ``RigDisconnected`` → :class:`LinkLost`, ``RigErrorReply`` → :class:`RigRefused`,
    ``RigTimeout`` → ``timeout`` when given (a wait that may run out), else a lost link or a board
    that stopped answering; ``RigFault`` → ``on_fault(name)`` (which may raise), then
    :class:`LevelFailed`."""
    from ..rig import RigDisconnected, RigError, RigErrorReply, RigFault, RigReset, RigTimeout

    try:
        return fn(*args)
    except RigReset as exc:  # a reboot, not a lost port: spin the level up again
        raise BoardReset(str(exc)) from None
    except RigDisconnected as exc:
        raise LinkLost(str(exc)) from None
    except RigErrorReply as exc:
        raise RigRefused(str(exc)) from None
    except RigTimeout as exc:
        if timeout is not None:
            raise timeout(str(exc)) from None
        if not getattr(rig, "connected", True):
            raise LinkLost(str(exc)) from None
        raise BoardReset(f"the rig did not answer ({exc})") from None
    except RigFault as exc:
        if on_fault is not None:
            on_fault(exc.fault)
        raise LevelFailed(str(exc)) from None
    except RigError as exc:
        raise LevelFailed(str(exc)) from None


def setting_value(rig, key: str) -> float:
    """A firmware setting as the host set it (``rig.settings``), else the firmware's default."""
    from ..rig.settings import default

    try:
        return float(getattr(rig, "settings", {}).get(key, default(key)))
    except (TypeError, ValueError):
        return float(default(key))


def setting_s(rig, key: str) -> float:
    """A millisecond setting (``focus_ms``, ...) in seconds."""
    return setting_value(rig, key) / 1000.0


def limits_problem(plan, rig) -> str | None:
    """Why the connected board cannot run ``plan``'s levels (None when it can): a level above
    its speed ceiling (``max_speed``, the plan's ``[rig] max_speed`` when it sets one) or at or
    above its overspeed trip. Asked of the board, so a board built with a lower limit is judged
    by its own."""
    from ..rig import RigError
    from ..rig.settings import parse_value

    limits = {}
    for key in ("max_speed", "overspeed"):
        if key in plan.rig:
            limits[key] = float(plan.rig[key])
            continue
        try:
            limits[key] = float(parse_value(key, rig.get(key)))
        except (RigError, ValueError, TypeError, AttributeError):
            continue  # the board will say so when the level starts
    top = max(plan.levels)
    ceiling = limits.get("max_speed")
    if ceiling is not None and top > ceiling + 1e-9:
        over = ", ".join(f"{v:g}" for v in plan.levels if v > ceiling + 1e-9)
        return (f"level(s) {over} m/s exceed the board's max_speed of {ceiling:g} m/s: the board "
                "would refuse them (ERR 4); lower the levels, or raise [rig] max_speed if the rod "
                "may go that fast")
    trip = limits.get("overspeed")
    if trip and top >= trip - 1e-9:
        return (f"level {top:g} m/s is at or above the board's overspeed trip of {trip:g} m/s: the "
                "motor would be switched off with FAULT,OVERSPEED; lower the levels")
    return None


def push_plan_settings(plan, rig) -> None:
    """The plan's ``[rig]`` settings to the board (remembered by the driver for re-pushing);
    raises :class:`RigRefused` naming the key for the first one the board refuses."""
    for key, value in plan.rig.items():
        try:
            call(rig, rig.set, key, value)
        except RigRefused as exc:
            raise RigRefused(f"plan [rig] {key} = {value}: {exc}") from None
