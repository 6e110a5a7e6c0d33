"""``blurmeter rig``: drive the rig over its serial port (docs/cli.md, docs/rig.md).

Every command and script step is one :class:`Command` entry of :data:`COMMANDS`: its arguments
(with the converter that checks them: finite, in range, with the unit in the message), the
driver call and its output. The table feeds argparse, the script checker and runner, and the
help text, so a command line and a script line are checked and run by the same code. Adding a
command is adding one entry (plus its row in docs/cli.md).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import shlex
import sys
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from . import CliError
from ._output import to_json

HELP = "drive the rig over its serial port: status, speed, trigger, settings, monitor, scripts"

UNITS = {"target_mps": "m/s", "measured_mps": "m/s", "setpoint_mps": "m/s", "duty": "PWM counts 0-255",
         "t_ms": "ms since the board booted (the board's clock)",
         "host_s": "s since the port opened (the host's rig clock: simulated for sim://)",
         "t_s": "same as host_s (older name)", "delay_ms": "ms", "actual_delay_ms": "ms",
         "elapsed_s": "s on the host's rig clock", "edge_us": "us since the board booted",
         "slot_mps": "m/s", "gain_mmps_per_count": "mm/s of marker speed per PWM duty count",
         "deadband_counts": "PWM duty counts", "tau_ms": "ms", "duration_s": "s on the rig's clock"}


class _StepFailed(Exception):
    """A step ran but its result is a failure (an ERR reply to ``send``)."""

    def __init__(self, message: str, code: int | None = None, result: dict | None = None):
        super().__init__(message)
        self.code = code
        self.result = result or {}


# ---- argument converters: one place for NaN/inf/negative/units -----------------------------------


def _number(text: str, what: str, unit: str, *, positive: bool = False) -> float:
    from ..rig.settings import finite_number

    value = finite_number(text, what, unit)
    if value < 0 or (positive and value == 0):
        raise ValueError(f"{what}: {text} must be {'> 0' if positive else '>= 0'} {unit}")
    return value


def speed_mps(text: str) -> float:
    value = _number(text, "speed", "m/s")
    from ..rig.settings import check_value

    check_value("speed", str(value))
    return value


def timeout_s(text: str) -> float:
    return _number(text, "timeout", "s of rig time", positive=True)


def sleep_s(text: str) -> float:
    return _number(text, "sleep", "s of rig time")


def delay_ms(text: str) -> float:
    from ..rig.settings import check_value

    value = _number(text, "delay", "ms")
    check_value("delay_ms", str(value))
    return value


def shots(text: str) -> int:
    if not text.strip().isdigit() or int(text) < 1:
        raise ValueError(f"shots: {text!r} is not a whole number of shots >= 1")
    from ..rig.settings import check_value

    check_value("shots", text)
    return int(text)


def direction(text: str) -> str:
    if text.upper() not in ("CW", "CCW"):
        raise ValueError(f"direction: {text!r} is not CW or CCW")
    return text.upper()


def setting_key(text: str) -> str:
    from ..rig.settings import setting

    try:
        return setting(text).key
    except KeyError as exc:
        raise ValueError(exc.args[0]) from None


def raw_line(text: str) -> str:
    from ..rig import LINE_MAX

    if not text.strip(" \t"):
        raise ValueError("send: the line is empty (the board answers nothing to an empty line)")
    bad = next((c for c in text if not 0x20 <= ord(c) <= 0x7E), None)
    if bad is not None:
        raise ValueError(f"send: the line holds {bad!r}; one line of printable ASCII, without line "
                         "ends (the driver adds the newline)")
    if len(text) > LINE_MAX:
        raise ValueError(f"send: the line is {len(text)} characters; the firmware accepts {LINE_MAX}")
    return text


def _checked(convert: Callable[[str], Any]) -> Callable[[str], Any]:
    """``convert`` as an argparse ``type``: its message, not argparse's "invalid value"."""
    def f(text: str):
        try:
            return convert(text)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
    f.__name__ = convert.__name__
    return f


# ---- the command table ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Arg:
    """A positional argument, the same on the command line and in a script line."""
    name: str
    convert: Callable[[str], Any]
    help: str
    optional: bool = False
    rest: bool = False  # in a script: the rest of the line verbatim (send)


@dataclass(frozen=True)
class Opt:
    """A command-line-only option (a script step gets its default)."""
    flag: str
    dest: str
    help: str
    convert: Callable[[str], Any] | None = None
    default: Any = None
    metavar: str | None = None
    switch: bool = False


@dataclass(frozen=True)
class Command:
    name: str                       # the command's name (and a script step's)
    help: str
    run: Callable[["_Ctx", dict], tuple[dict, str]]  # -> (JSON result, text line)
    args: tuple[Arg, ...] = ()
    options: tuple[Opt, ...] = ()
    aliases: tuple[str, ...] = ()   # other script names (speed = set-speed)
    cli: bool = True                # a command of its own
    script: bool = True             # a script step
    check: Callable[[dict], None] | None = None  # arguments judged together (ValueError)

    def usage(self, name: str | None = None) -> str:
        parts = [name or self.name]
        for a in self.args:
            parts.append(f"[{a.name}]" if a.optional else a.name)
        return " ".join(parts)


@dataclass
class _Ctx:
    drv: Any
    out: "_Out"
    port: str
    t0: float = 0.0
    script: bool = False

    def host_s(self) -> float:
        return round(self.drv.clock() - self.t0, 3)


def _status_dict(st) -> dict:
    return dataclasses.asdict(st)


def _status_text(st) -> str:
    return (f"target {st.target_mps:.3f} m/s  measured {st.measured_mps:.3f} m/s  duty {st.duty}  "
            f"{st.direction}  {'stable' if st.stable else 'not stable'}  trigger {st.trigger_state}  "
            f"shots {st.shots_done} done, {st.shots_remaining} remaining  last fault {st.last_fault}")


def _do_status(c: _Ctx, v: dict):
    st = c.drv.status()
    return {"status": _status_dict(st)}, _status_text(st)


def _do_speed(c: _Ctx, v: dict):
    d = v.get("dir_opt") or v.get("DIR")
    c.drv.set_speed(v["V"], d)
    if d is None:
        d = c.drv.status().direction  # as the board holds it: never a null in the output
    result: dict = {"target_mps": v["V"], "direction": d}
    text = f"target {v['V']:.3f} m/s {d}"
    if v.get("wait_stable"):
        r = _wait_stable(c, v.get("timeout") or 60.0)
        result.update(r)
        text += f"; stable at {r['status']['measured_mps']:.3f} m/s after {r['elapsed_s']:.1f} s"
    return result, text


def _do_dir(c: _Ctx, v: dict):
    c.drv.request("DIR", v["DIR"])
    return {"direction": v["DIR"]}, f"direction {v['DIR']}"


def _wait_stable(c: _Ctx, timeout: float) -> dict:
    start = c.drv.clock()
    with _LiveSpeed(c.drv, f"waiting for a stable speed (up to {timeout:g} s)"):
        st = c.drv.wait_stable(timeout)
    return {"status": _status_dict(st), "elapsed_s": round(c.drv.clock() - start, 3)}


def _do_wait_stable(c: _Ctx, v: dict):
    r = _wait_stable(c, v.get("TIMEOUT_S") or 60.0)
    return r, f"stable at {r['status']['measured_mps']:.3f} m/s after {r['elapsed_s']:.1f} s"


def _do_capture(c: _Ctx, v: dict):
    """Arm for N shots and wait for N SHOT events (and no fault)."""
    from ..rig import FaultEvent, RigFault, RigTimeout, ShotEvent

    n = v["N"]
    shots_seen: list = []
    faults: list = []

    def on_msg(msg):
        if isinstance(msg, ShotEvent):
            shots_seen.append(msg)
        elif isinstance(msg, FaultEvent):
            faults.append(msg.fault)

    unsubscribe = c.drv.subscribe(on_msg)
    try:
        start = c.drv.clock()
        c.drv.arm(n)
        budget = v.get("TIMEOUT_S") or 60.0 * n
        ok = c.drv.wait_until(lambda: len(shots_seen) >= n or bool(faults), budget)
        if faults:
            raise RigFault(faults[0], f"after {len(shots_seen)} of {n} shot(s)")
        if not ok:
            c.drv.abort()
            raise RigTimeout(f"only {len(shots_seen)} of {n} shot(s) within {budget:g} s (rig time)")
    finally:
        unsubscribe()
    r = {"shots": [_event_dict(s) for s in shots_seen[:n]], "elapsed_s": round(c.drv.clock() - start, 3)}
    speeds = ", ".join(f"{s['measured_mps']:.3f}" for s in r["shots"])
    return r, f"{len(r['shots'])} shot(s) at {speeds} m/s in {r['elapsed_s']:.1f} s"


def _do_arm(c: _Ctx, v: dict):
    n = c.drv.arm(v.get("N"))
    return {"armed": n}, f"armed for {n} shot(s)"


def _do_fire(c: _Ctx, v: dict):
    budget = v.get("TIMEOUT_S")
    if budget is None:
        from ..rig.settings import parse_value

        budget = float(parse_value("focus_ms", c.drv.get("focus_ms"))) / 1000 + 2.0
    shot = c.drv.fire(wait_s=budget)
    d = _event_dict(shot)
    return ({"shot": d},
            f"shot #{shot.seq} at {shot.measured_mps:.3f} m/s (board t {shot.t_ms / 1000:.3f} s)")


def _do_sleep(c: _Ctx, v: dict):
    c.drv.sleep(v["S"])
    return {"slept_s": v["S"]}, f"slept {v['S']:g} s"


def _do_set(c: _Ctx, v: dict):
    from ..rig.settings import parse_value, setting

    stored = c.drv.set(v["KEY"], v["VALUE"])
    unit = setting(v["KEY"]).unit
    return ({"key": v["KEY"], "value": parse_value(v["KEY"], stored), "unit": unit},
            f"{v['KEY']} = {stored} {unit}" if c.script else stored)


def _do_get(c: _Ctx, v: dict):
    from ..rig.settings import parse_value, setting

    value = c.drv.get(v["KEY"])
    unit = setting(v["KEY"]).unit
    return ({"key": v["KEY"], "value": parse_value(v["KEY"], value), "unit": unit},
            f"{v['KEY']} = {value} {unit}" if c.script else value)


def _do_settings(c: _Ctx, v: dict):
    from ..rig.settings import SETTINGS

    values = c.drv.dump_settings()
    lines = [f"{s.key:<12} = {values[s.key]} {s.unit}" for s in SETTINGS]
    return {"settings": values, "units": {s.key: s.unit for s in SETTINGS}}, "\n".join(lines)


def _do_delay(c: _Ctx, v: dict):
    c.drv.set_delay(v["MS"])
    return {"delay_ms": v["MS"]}, f"delay {v['MS']:.3f} ms"


def _do_tune(c: _Ctx, v: dict):
    """TUNE with the elapsed time on one live stderr line (a terminal only)."""
    live = sys.stderr.isatty()

    def progress(elapsed_s: float) -> None:
        if live:
            sys.stderr.write(f"\rtuning the motor: {elapsed_s:4.1f} s (at most 30 s; Ctrl-C stops it)  ")
            sys.stderr.flush()

    budget = v.get("TIMEOUT_S") or v.get("timeout") or 35.0
    try:
        r = c.drv.tune(timeout_s=budget, progress=progress)
    finally:
        if live:
            sys.stderr.write("\n")
    result = dict(r.as_dict(), record=c.drv.tune_record)
    return result, (f"motor gain {r.gain_mmps_per_count:.3f} mm/s per count, dead band "
                    f"{r.deadband_counts:.3f} counts, time constant {r.tau_ms} ms "
                    f"(identified in {r.duration_s:.1f} s; kept in the board's EEPROM)")


def _do_send(c: _Ctx, v: dict):
    reply = c.drv.send_raw(v["LINE"])
    result = {"request": v["LINE"], "reply": reply}
    if reply.startswith("ERR"):
        parts = reply.split(",")
        code = int(parts[1]) if len(parts) > 1 and parts[1].isdigit() else None
        raise _StepFailed(f"the rig answered {reply}", code, result)
    return result, reply


def _check_setting(key: str, value: str) -> None:
    from ..rig.settings import check_value

    check_value(key, value)


def _simple(method: str):
    def run(c: _Ctx, v: dict):
        getattr(c.drv, method)()
        return {}, "OK"
    return run


_T = Arg("TIMEOUT_S", _checked(timeout_s), "seconds of rig time", optional=True)
_KEYS_HELP = "a firmware setting (`blurmeter rig --help` lists the keys and units)"

#: Every command and script step. ``cli=False``: a script step only (it needs a turning rod,
#: which one invocation of the command does not keep); ``script=False``: a command only.
COMMANDS: tuple[Command, ...] = (
    Command("status", "one STATUS snapshot: target, measured (m/s), duty, direction, stable, "
            "trigger state, shots, last fault", _do_status),
    Command("set-speed", "target marker speed (m/s) and direction", _do_speed,
            args=(Arg("V", _checked(speed_mps), "marker speed in m/s, 0..max_speed"),
                  Arg("DIR", _checked(direction), "CW or CCW (default: as the board holds it)",
                      optional=True)),
            options=(Opt("--dir", "dir_opt", "CW or CCW", _checked(direction), metavar="CW|CCW"),
                     Opt("--wait-stable", "wait_stable", "wait until the board says stable", switch=True),
                     Opt("--timeout", "timeout", "seconds of rig time for --wait-stable (default 60)",
                         _checked(timeout_s), 60.0, "S")),
            aliases=("speed",)),
    Command("dir", "direction of rotation", _do_dir, args=(Arg("DIR", _checked(direction), "CW or CCW"),)),
    Command("wait-stable", "wait until stable (default 60 s of rig time); fails on a timeout or a "
            "fault", _do_wait_stable, args=(_T,), cli=False),
    Command("capture", "arm for N shots and wait for N SHOT events (default 60 s of rig time per "
            "shot); fails on a fault", _do_capture,
            args=(Arg("N", _checked(shots), "shots, 1..1000"), _T), cli=False),
    Command("arm", "arm the trigger for N automatic shots (default: the shots setting)", _do_arm,
            args=(Arg("N", _checked(shots), "shots, 1..1000", optional=True),)),
    Command("fire", "a manual shot; waits for its SHOT event (default focus_ms + 2 s of rig time) "
            "and fails when none came", _do_fire, args=(_T,)),
    Command("delay", "beam break -> shutter delay in ms (0..60000)", _do_delay,
            args=(Arg("MS", _checked(delay_ms), "milliseconds, 0..60000"),)),
    Command("tune", "identify the motor: a bounded test of at most 30 s from rest (docs/firmware.md, "
            "Tuning); the board keeps the model in EEPROM", _do_tune,
            args=(Arg("TIMEOUT_S", _checked(timeout_s), "seconds of rig time to wait for the result "
                      "before sending STOP (default 35)", optional=True),),
            options=(Opt("--timeout", "timeout", "seconds of rig time to wait for the result before "
                         "sending STOP (default 35)", _checked(timeout_s), None, "S"),)),
    Command("get", "read a firmware setting (its value as a number, in its unit)", _do_get,
            args=(Arg("KEY", _checked(setting_key), _KEYS_HELP),)),
    Command("set", "change a firmware setting; prints the value as stored", _do_set,
            args=(Arg("KEY", _checked(setting_key), _KEYS_HELP),
                  Arg("VALUE", str, "a number in the key's unit")),
            check=lambda v: _check_setting(v["KEY"], v["VALUE"])),
    Command("settings", "every firmware setting as the board holds it now (grbl's $$)", _do_settings),
    Command("sleep", "let S seconds of rig time pass (the heartbeat keeps the watchdog fed)",
            _do_sleep, args=(Arg("S", _checked(sleep_s), "seconds of rig time"),), cli=False),
    Command("stop", "ramp the motor down to 0", _simple("stop")),
    Command("halt", "switch the motor off at once", _simple("halt")),
    Command("clear", "clear a latched STALL/OVERSPEED fault", _simple("clear")),
    Command("abort", "cancel the trigger (the motor keeps running)", _simple("abort")),
    Command("send", "one raw protocol line as typed (printable ASCII, at most 64 characters, no "
            "line end); prints the reply line; an ERR reply fails", _do_send,
            args=(Arg("LINE", _checked(raw_line), "the line, e.g. 'GET,tol' or 'PING*10'", rest=True),)),
)
_BY_NAME = {n: c for c in COMMANDS for n in (c.name, *c.aliases)}
STEPS = {n: c for n, c in _BY_NAME.items() if c.script}


def _settings_help() -> str:
    from ..rig.settings import SETTINGS

    return "\n".join("  " + s.describe() for s in SETTINGS)


def _description() -> str:
    cmds = [f"  {'ports':<26}serial ports of this computer (USB descriptions)"]
    cmds += [f"  {c.usage():<26}{c.help}" for c in COMMANDS if c.cli]
    cmds += [f"  {'monitor [--duration S]':<26}telemetry and events, one line each",
             f"  {'script FILE':<26}one step a line (below); stops at the first failure"]
    steps = [f"  {c.usage(n):<26}{'as the command' if c.cli else c.help}"
             for n, c in STEPS.items()]
    return (
        "Talk to the rig firmware over a serial port (docs/protocol.md). PORT is a device\n"
        "(/dev/ttyACM0, COM3), sim://?speedup=50 (the simulated rig) or simavr:// (the real\n"
        "firmware in simavr); `blurmeter rig ports` lists them. Each invocation opens the\n"
        "port (a real board reboots), pushes --set settings, runs one command and closes\n"
        "the port, which stops the motor (HALT): use `script` or `monitor` to keep it running.\n\n"
        "Commands:\n" + "\n".join(cmds) + "\n\nScript steps (one a line, # comments):\n"
        + "\n".join(steps) + "\n\nSettings (get/set/--set KEY=VALUE; range, unit, default):\n"
        + _settings_help() + "\n\n"
        "Exit status: 0 done; 1 the rig refused or failed (ERR reply, timeout, not stable, fault,\n"
        "no shot, port lost); 2 usage error, bad script, or the port cannot be opened or is busy;\n"
        "129/130/143 ended by SIGHUP/SIGINT/SIGTERM (motor halted first); 141 stdout closed\n"
        "(| head). Times: t_ms is the board's clock, host_s the host's (docs/cli.md).")


# ---- argument parsing ----------------------------------------------------------------------------


def _common(p: argparse.ArgumentParser, suppress: bool, port: bool = True) -> None:
    def d(default):
        return {"default": argparse.SUPPRESS} if suppress else {"default": default}

    p.add_argument("--json", action="store_true", help="machine-readable output (docs/cli.md)",
                   **d(False))
    if not port:
        return
    p.add_argument("--port", "-p", metavar="PORT", help="device path or URL (sim://, simavr://)",
                   **d(None))
    p.add_argument("--set", dest="settings", action="append", metavar="KEY=VALUE",
                   help="firmware setting pushed on connect and after every board reset "
                        "(repeatable; speed is pushed on connect only)", **d([]))
    p.add_argument("--connect-timeout", type=_checked(timeout_s), metavar="S",
                   help="seconds to wait for the board's banner (default 10)", **d(10.0))
    p.add_argument("--baud", type=_checked(_baud), metavar="N",
                   help="serial speed in bit/s for a device (default 115200, the firmware's)",
                   **d(115200))
    p.add_argument("--trace", metavar="FILE",
                   help="append every line sent ('> LINE') and received ('< LINE') to FILE",
                   **d(None))


def _baud(text: str) -> int:
    if not text.isdigit() or not 300 <= int(text) <= 2_000_000:
        raise ValueError(f"baud: {text!r} is not a whole number of bit/s in 300..2000000")
    return int(text)


def register(subparsers) -> None:
    p = subparsers.add_parser("rig", help=HELP, description=_description(),
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    _common(p, suppress=False)
    sub = p.add_subparsers(dest="rig_command", metavar="COMMAND")
    sub.required = True

    def add(name, help_text, port=True):
        sp = sub.add_parser(name, help=help_text, description=help_text)
        _common(sp, suppress=True, port=port)
        return sp

    add("ports", "list serial ports (USB description; likely rig boards first)", port=False)
    for c in COMMANDS:
        if not c.cli:
            continue
        sp = add(c.name, c.help)
        for a in c.args:
            sp.add_argument(a.name, type=a.convert, nargs="?" if a.optional else None,
                            help=a.help)
        for o in c.options:
            if o.switch:
                sp.add_argument(o.flag, dest=o.dest, action="store_true", help=o.help)
            else:
                sp.add_argument(o.flag, dest=o.dest, type=o.convert, default=o.default,
                                metavar=o.metavar, help=o.help)
    sp = add("monitor", "print telemetry and events, one line each")
    sp.add_argument("--duration", type=_checked(timeout_s), default=None, metavar="S",
                    help="stop after S seconds of rig time (default: until Ctrl-C)")
    sp.add_argument("--tel-ms", type=_checked(_tel_ms), default=200, metavar="MS",
                    help="telemetry period asked of the board, 20..60000 ms (default 200; 0 = "
                         "leave it as set)")
    sp.add_argument("--lost-timeout", type=_checked(timeout_s), default=10.0, metavar="S",
                    help="give up (exit 1) when the port has been gone this long (default 10 s)")
    sp = add("script", "run a script of steps, one a line")
    sp.add_argument("file", metavar="FILE", help="script file ('-' = stdin)")
    p.set_defaults(func=run)


def _tel_ms(text: str) -> int:
    from ..rig.settings import check_value

    check_value("tel_ms", text)
    return int(float(text))


def _settings(pairs: list[str]) -> dict:
    from ..rig.settings import check_value, setting

    out = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key.strip() or not value.strip():
            raise CliError(f"--set expects KEY=VALUE, got {pair!r}")
        try:
            out[setting(key).key] = check_value(key, value)
        except (KeyError, ValueError) as exc:
            raise CliError(f"--set {pair}: {exc.args[0]}") from None
    return out


# ---- output --------------------------------------------------------------------------------------


def _event_dict(msg) -> dict:
    d = dataclasses.asdict(msg)
    d.pop("args", None)
    return d


def _msg_dict(msg) -> tuple[str, dict]:
    from ..rig import Banner, Event, Info, LinkEvent, Telemetry

    if isinstance(msg, LinkEvent):
        return "rig-link", {"link": msg.kind, "detail": msg.detail}
    if isinstance(msg, Telemetry):
        return "rig-telemetry", _event_dict(msg)
    if isinstance(msg, Event):
        return "rig-event", _event_dict(msg)
    if isinstance(msg, Banner):
        return "rig-banner", dataclasses.asdict(msg)
    if isinstance(msg, Info):
        return "rig-info", {"info": msg.kind, "args": list(msg.args)}
    return "rig-line", {"text": str(msg)}


def _msg_text(msg) -> str:
    from ..rig import (Banner, BeamEvent, ButtonEvent, FaultEvent, Info, LinkEvent, ShotEvent,
                       StableEvent, Telemetry, TriggerEvent)

    if isinstance(msg, LinkEvent):
        return f"LINK {msg.kind}: {msg.detail}"
    if isinstance(msg, Telemetry):
        return (f"TEL target {msg.target_mps:.3f} setpoint {msg.setpoint_mps:.3f} "
                f"measured {msg.measured_mps:.3f} m/s duty {msg.duty} {msg.direction} "
                f"{'stable' if msg.stable else 'unstable'} {msg.trigger_state}")
    if isinstance(msg, ShotEvent):
        return (f"SHOT #{msg.seq} measured {msg.measured_mps:.3f} m/s target "
                f"{msg.target_mps:.3f} m/s delay {msg.delay_ms:.3f} ms (actual "
                f"{msg.actual_delay_ms:.3f} ms) {'MANUAL' if msg.manual else 'AUTO'}")
    if isinstance(msg, StableEvent):
        return f"STABLE {'yes' if msg.stable else 'no'}"
    if isinstance(msg, TriggerEvent):
        return f"TRIG {msg.state}"
    if isinstance(msg, FaultEvent):
        return f"FAULT {msg.fault}"
    if isinstance(msg, ButtonEvent):
        return f"BUTTON {msg.press}"
    if isinstance(msg, BeamEvent):
        return f"BEAM edge {msg.edge_us / 1e6:.6f} s"
    if isinstance(msg, Banner):
        return (f"BANNER firmware {msg.firmware_version} protocol {msg.protocol_version} "
                f"{msg.slots_per_rev} slots radius {msg.radius_mm} mm")
    if isinstance(msg, Info):
        return f"INFO {msg.kind} {','.join(msg.args)}"
    return f"EVT {getattr(msg, 'name', '?')} {','.join(getattr(msg, 'args', ()))}"


def _silence_stdout() -> None:
    # The reader is gone: later writes (and the interpreter's last flush) go nowhere, quietly.
    try:
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    except (OSError, ValueError, AttributeError):
        pass


class _Out:
    """Where results go: text lines or JSON (one document, or one object a line). Thread-safe;
    a closed stdout (``| head``) sets :attr:`closed` instead of raising on a reader thread."""

    def __init__(self, as_json: bool):
        self.json = as_json
        self.closed = False
        self._lock = threading.Lock()

    def _write(self, text: str) -> None:
        with self._lock:
            if self.closed:
                return
            try:
                sys.stdout.write(text + "\n")
                sys.stdout.flush()
            except BrokenPipeError:
                self.closed = True
                _silence_stdout()

    def line(self, text: str) -> None:
        self._write(text)

    def obj(self, payload: dict, kind: str) -> None:
        self._write(json.dumps(json.loads(to_json(payload, kind=kind)), separators=(",", ":")))

    def doc(self, payload: dict, kind: str) -> None:
        self._write(to_json(payload, kind=kind))

    def check(self) -> None:
        """In the main thread: end the command (exit 141) once the reader has gone."""
        if self.closed:
            raise BrokenPipeError


def _warn(text: str) -> None:
    try:
        print(f"blurmeter rig: {text}", file=sys.stderr, flush=True)
    except (OSError, ValueError):
        pass


class _LiveSpeed:
    """On a terminal, the measured speed on one live stderr line while a wait lasts (telemetry is
    asked for during the wait and switched back off afterwards)."""

    def __init__(self, drv, label: str):
        self.drv, self.label = drv, label
        self.on = sys.stderr.isatty()

    def __enter__(self):
        if self.on:
            from ..rig import Telemetry

            self._previous = self.drv.get("tel_ms")

            def show(msg):
                if isinstance(msg, Telemetry):
                    sys.stderr.write(f"\r{self.label}: measured {msg.measured_mps:.3f} m/s, target "
                                     f"{msg.target_mps:.3f} m/s, {'stable' if msg.stable else 'not stable'}  ")
                    sys.stderr.flush()

            self._unsubscribe = self.drv.subscribe(show)
            self.drv.request("SET", "tel_ms", 250)  # not remembered in drv.settings
        return self

    def __exit__(self, *exc):
        if self.on:
            self._unsubscribe()
            sys.stderr.write("\n")
            try:
                self.drv.request("SET", "tel_ms", int(self._previous))
            except Exception:  # the wait itself failed; its error is what the user must see
                pass


# ---- ports, monitor, script ----------------------------------------------------------------------


def _ports(args, out: _Out) -> int:
    from ..rig import list_ports

    ports = list_ports()
    if out.json:
        out.doc({"ports": [p.to_dict() for p in ports], "virtual": ["sim://", "simavr://"]},
                "rig-ports")
        return 0
    if not ports:
        out.line("no serial ports found (is the board plugged in? on Linux, are you in the "
                 "'dialout' group?)")
    for p in ports:
        mark = "  <- likely the rig" if p.likely_rig else ""
        out.line(f"{p.device:<16} {p.description or '-'}  [{p.hwid or '-'}]{mark}")
    out.line("sim://           the simulated rig (options: docs/rig.md)")
    out.line("simavr://        the real firmware in the simavr virtual rig")
    return 0


class _Link:
    """Follows the link for a command: says on stderr when the port goes and comes back, and
    knows since when it is gone (host rig clock)."""

    def __init__(self, c: _Ctx):
        self.c = c
        self.lost_at: float | None = None
        self.lost_detail = ""
        self.ever_lost = False

    def __call__(self, msg) -> None:
        from ..rig import LinkEvent

        if not isinstance(msg, LinkEvent):
            return
        if msg.kind == "lost":
            self.lost_at, self.lost_detail, self.ever_lost = self.c.drv.clock(), msg.detail, True
            _warn(f"port lost at host {self.c.host_s():.3f} s: {msg.detail}")
        elif msg.kind == "restored":
            self.lost_at = None
            _warn(f"port back at host {self.c.host_s():.3f} s: {msg.detail}")
        elif msg.kind == "reset":
            _warn(f"the board rebooted at host {self.c.host_s():.3f} s: {msg.detail}; the motor "
                  "stays off")

    def gone_for(self) -> float:
        return 0.0 if self.lost_at is None else self.c.drv.clock() - self.lost_at


def _monitor(c: _Ctx, args, link: _Link) -> int:
    from ..rig import RigDisconnected

    out = c.out

    def show(msg):
        kind, d = _msg_dict(msg)
        host = c.host_s()
        if out.json:
            out.obj({**d, "host_s": host, **({"t_s": host} if kind == "rig-link" else {})}, kind)
        else:
            t = getattr(msg, "t_ms", None)
            board = f"{t / 1000:10.3f} s" if t is not None else f"{'-':>12}"
            out.line(f"{host:10.3f} s  board {board}  {_msg_text(msg)}")

    unsubscribe = c.drv.subscribe(show)
    try:
        if args.tel_ms:
            c.drv.set("tel_ms", args.tel_ms)
        lost_limit = args.lost_timeout
        c.drv.wait_until(lambda: out.closed or link.gone_for() >= lost_limit, args.duration)
        out.check()
        if link.lost_at is not None:
            raise RigDisconnected(f"{c.port} was lost {link.gone_for():.1f} s ago and has not come "
                                  f"back ({link.lost_detail})")
    finally:
        unsubscribe()
    return 0


def _read_script(path: str) -> str:
    try:
        if path == "-":
            text = sys.stdin.read()
        else:
            text = Path(path).read_text(encoding="utf-8-sig")
    except OSError as exc:
        raise CliError(f"cannot read script {path}: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise CliError(f"script {path} is not UTF-8 text") from None
    return text.lstrip("\ufeff")  # a BOM from an editor (stdin too)


def parse_script(path: str, text: str | None = None) -> list[tuple[int, str, Command, dict]]:
    """``(line number, line, command, values)`` per step; ``CliError`` with ``path:line`` for the
    first bad line, before anything is sent."""
    text = _read_script(path) if text is None else text
    steps = []
    for n, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        name, _, rest = line.partition(" ")
        name = name.lower()
        cmd = STEPS.get(name)
        if cmd is None:
            raise CliError(f"{path}:{n}: unknown step {name!r}; steps: {', '.join(STEPS)}")
        try:
            if cmd.args and cmd.args[-1].rest:
                words = [rest.strip()] if rest.strip() else []
            else:
                words = shlex.split(rest, comments=True)
        except ValueError as exc:
            raise CliError(f"{path}:{n}: {exc}") from None
        need = sum(not a.optional for a in cmd.args)
        if not need <= len(words) <= len(cmd.args):
            raise CliError(f"{path}:{n}: {name} takes {cmd.usage(name)!r}")
        values = {o.dest: o.default for o in cmd.options}
        for a, w in zip(cmd.args, words):
            try:
                values[a.name] = a.convert(w)
            except (ValueError, argparse.ArgumentTypeError) as exc:
                raise CliError(f"{path}:{n}: {exc}") from None
        try:
            if cmd.check is not None:
                cmd.check(values)
        except ValueError as exc:
            raise CliError(f"{path}:{n}: {exc}") from None
        steps.append((n, line, cmd, values))
    return steps


def _error_doc(c: _Ctx, command: str, exc: BaseException, extra: dict | None = None) -> dict:
    from ..rig import error_kind

    kind = "refused" if isinstance(exc, _StepFailed) else error_kind(exc)
    doc = {"port": c.port, "command": command, "error": str(exc), "error_kind": kind,
           "code": getattr(exc, "code", None), **(extra or {})}
    if hasattr(exc, "reason"):  # TUNE_FAIL (RigTuneFailed): the board's reason
        doc["reason"] = exc.reason
    return doc


def _script(c: _Ctx, path: str, steps) -> int:
    from ..rig import RigError

    c.script = True
    for n, text, cmd, values in steps:
        try:
            result, summary = cmd.run(c, values)
        except (RigError, _StepFailed, ValueError) as exc:
            doc = _error_doc(c, cmd.name, exc)
            if c.out.json:
                c.out.obj({"line": n, "step": text, "ok": False, "error": doc["error"],
                           "error_kind": doc["error_kind"], "code": doc["code"],
                           "result": getattr(exc, "result", {}),
                           "host_s": c.host_s(), "t_s": c.host_s()}, "rig-script-step")
            else:
                c.out.line(f"{path}:{n}: {text}: FAILED: {exc}")
            _warn(f"{path}:{n}: {text}: {exc}")
            c.out.check()
            return 1
        if c.out.json:
            c.out.obj({"line": n, "step": text, "ok": True, "result": result,
                       "host_s": c.host_s(), "t_s": c.host_s()}, "rig-script-step")
        else:
            c.out.line(f"{path}:{n}: {text}: {summary}")
        c.out.check()
    return 0


def _open(args):
    from ..rig import RigError, open_rig

    if not args.port:
        raise CliError("--port is required (a device such as /dev/ttyACM0, sim:// or simavr://; "
                       "`blurmeter rig ports` lists them)")
    trace = None
    if args.trace:
        try:
            fh = open(args.trace, "a", encoding="ascii", errors="backslashreplace", buffering=1)
        except OSError as exc:
            raise CliError(f"cannot write the trace file {args.trace}: {exc.strerror or exc}") from None
        lock = threading.Lock()

        def trace(direction: str, line: str) -> None:
            with lock:
                fh.write(f"{direction} {line}\n")
    try:
        return open_rig(args.port, settings=_settings(args.settings),
                        connect_timeout_s=args.connect_timeout, baudrate=args.baud, trace=trace)
    except RigError as exc:
        raise CliError(str(exc)) from None


def run(args) -> int:
    out = _Out(args.json)
    name = args.rig_command
    if name == "ports":
        return _ports(args, out)
    steps = parse_script(args.file) if name == "script" else None
    _settings(args.settings)  # checked before the port opens
    cmd = _BY_NAME.get(name)
    if cmd is not None:
        values = {a.name: getattr(args, a.name) for a in cmd.args}
        values.update({o.dest: getattr(args, o.dest) for o in cmd.options})
        try:
            if cmd.check is not None:
                cmd.check(values)
        except ValueError as exc:
            raise CliError(str(exc)) from None
    from ..rig import RigError

    drv = _open(args)
    c = _Ctx(drv, out, args.port, t0=drv.clock())
    link = _Link(c)
    unsubscribe = drv.subscribe(link)
    try:
        try:
            if name == "monitor":
                return _monitor(c, args, link)
            if name == "script":
                return _script(c, args.file, steps)
            result, text = cmd.run(c, values)
        except (RigError, _StepFailed) as exc:
            if out.json:
                out.doc(_error_doc(c, name, exc, {"result": getattr(exc, "result", {})} if
                                   isinstance(exc, _StepFailed) else None), "rig-error")
            elif isinstance(exc, _StepFailed) and "reply" in exc.result:
                out.line(exc.result["reply"])
            _warn(str(exc))
            out.check()
            return 1
        if name == "status" and out.json:
            out.doc({"port": args.port, **result, "units": UNITS,
                     "firmware": drv.banner.firmware_version,
                     "protocol": drv.banner.protocol_version, "host_s": c.host_s()}, "rig-status")
        elif out.json:
            out.doc({"port": args.port, "command": name, "result": result, "units": UNITS,
                     "host_s": c.host_s()}, "rig-command")
        else:
            out.line(text)
        out.check()
        return 0
    finally:
        unsubscribe()
        drv.close()
