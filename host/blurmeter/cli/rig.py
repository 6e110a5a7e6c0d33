"""``blurmeter rig``: drive the rig over its serial port (docs/cli.md, docs/rig.md)."""

from __future__ import annotations

import argparse
import dataclasses
import json
import shlex
import sys
import threading
from pathlib import Path

from . import CliError
from ._output import to_json

HELP = "drive the rig over its serial port: status, speed, trigger, settings, monitor, scripts"

DESCRIPTION = """\
Talk to the rig firmware over a serial port (docs/protocol.md). PORT is a device
(/dev/ttyACM0, COM3), sim://?speedup=50 (the simulated rig) or simavr:// (the real
firmware in simavr); `blurmeter rig ports` lists them. Each invocation opens the
port (a real board reboots), pushes --set settings, runs one command and closes
the port, which stops the motor: use `script` or `monitor` to keep it running.

  ports                       serial ports of this computer (USB descriptions)
  status                      one STATUS snapshot
  set-speed V [--dir CW|CCW] [--wait-stable] [--timeout S]
  stop | halt | clear | abort motor ramp-down / off at once / clear a fault / cancel the trigger
  arm [N] | fire              arm for N automatic shots / a manual shot now
  delay MS                    beam break -> shutter delay
  tune [--timeout S]          identify the motor (TUNE, <= 30 s from rest); the board keeps it
  get KEY | set KEY VALUE     firmware settings (docs/protocol.md section 12)
  monitor [--duration S]      telemetry and events, one line each
  send LINE                   a raw protocol line; prints the reply line
  script FILE                 one step a line (see docs/cli.md); stops at the first failure

Exit status: 0 done, 1 the rig refused or failed (ERR reply, timeout, not stable,
fault, port lost), 2 usage error or the port cannot be opened.
"""

UNITS = {"target_mps": "m/s", "measured_mps": "m/s", "setpoint_mps": "m/s", "duty": "PWM counts 0-255",
         "t_ms": "ms since the board booted", "t_s": "s on the rig's clock", "delay_ms": "ms",
         "actual_delay_ms": "ms", "elapsed_s": "s on the rig's clock",
         "gain_mmps_per_count": "mm/s of marker speed per PWM duty count",
         "deadband_counts": "PWM duty counts", "tau_ms": "ms", "duration_s": "s on the rig's clock"}

SCRIPT_STEPS = {
    # name: (min args, max args, usage)
    "speed": (1, 2, "speed V [CW|CCW]"),
    "dir": (1, 1, "dir CW|CCW"),
    "wait-stable": (0, 1, "wait-stable [TIMEOUT_S]"),
    "capture": (1, 2, "capture N [TIMEOUT_S]"),
    "arm": (0, 1, "arm [N]"),
    "fire": (0, 0, "fire"),
    "sleep": (1, 1, "sleep S"),
    "set": (2, 2, "set KEY VALUE"),
    "get": (1, 1, "get KEY"),
    "delay": (1, 1, "delay MS"),
    "status": (0, 0, "status"),
    "stop": (0, 0, "stop"),
    "halt": (0, 0, "halt"),
    "clear": (0, 0, "clear"),
    "abort": (0, 0, "abort"),
    "send": (1, 1, "send LINE"),
    "tune": (0, 1, "tune [TIMEOUT_S]"),
}


class _StepFailed(Exception):
    pass


# ---- argument parsing ----------------------------------------------------------------------------


def _common(p: argparse.ArgumentParser, suppress: bool) -> None:
    d = {"default": argparse.SUPPRESS} if suppress else {}
    p.add_argument("--port", "-p", metavar="PORT", help="device path or URL (sim://, simavr://)",
                   **({"default": None} if not suppress else d))
    p.add_argument("--json", action="store_true", help="machine-readable output (docs/cli.md)",
                   **({} if not suppress else d))
    p.add_argument("--set", dest="settings", action="append", metavar="KEY=VALUE",
                   help="firmware setting pushed on connect and after every board reset (repeatable)",
                   **({"default": []} if not suppress else d))
    p.add_argument("--connect-timeout", type=float, metavar="S",
                   help="seconds to wait for the board's banner (default 10)",
                   **({"default": 10.0} if not suppress else d))


def register(subparsers) -> None:
    p = subparsers.add_parser("rig", help=HELP, description=DESCRIPTION,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    _common(p, suppress=False)
    sub = p.add_subparsers(dest="rig_command", metavar="COMMAND")
    sub.required = True

    def add(name, help_text):
        sp = sub.add_parser(name, help=help_text, description=help_text)
        _common(sp, suppress=True)
        return sp

    add("ports", "list serial ports (USB description; likely rig boards first)")
    add("status", "print one STATUS snapshot")
    sp = add("set-speed", "set the target speed (m/s)")
    sp.add_argument("speed", type=float, metavar="V", help="marker speed in m/s")
    sp.add_argument("--dir", choices=("CW", "CCW"), type=str.upper, help="direction")
    sp.add_argument("--wait-stable", action="store_true", help="wait until the board reports stable")
    sp.add_argument("--timeout", type=float, default=60.0, metavar="S",
                    help="seconds (rig time) for --wait-stable (default 60)")
    add("stop", "ramp the motor down to 0")
    add("halt", "switch the motor off at once")
    add("clear", "clear a latched STALL/OVERSPEED fault")
    add("abort", "cancel the trigger (the motor keeps running)")
    sp = add("arm", "arm the trigger for N automatic shots")
    sp.add_argument("n", type=int, nargs="?", metavar="N", help="shots (default: the shots setting)")
    add("fire", "a manual shot now")
    sp = add("delay", "set the beam break -> shutter delay")
    sp.add_argument("ms", type=float, metavar="MS")
    sp = add("tune", "identify the motor: a bounded test of at most 30 s from rest (docs/firmware.md, "
                     "Tuning); the board keeps the model in EEPROM")
    sp.add_argument("--timeout", type=float, default=35.0, metavar="S",
                    help="seconds (rig time) to wait for the result before sending STOP (default 35)")
    sp = add("get", "read a firmware setting")
    sp.add_argument("key", metavar="KEY")
    sp = add("set", "change a firmware setting")
    sp.add_argument("key", metavar="KEY")
    sp.add_argument("value", metavar="VALUE")
    sp = add("monitor", "print telemetry and events, one line each")
    sp.add_argument("--duration", type=float, default=None, metavar="S",
                    help="stop after S seconds of rig time (default: until Ctrl-C)")
    sp.add_argument("--tel-ms", type=int, default=200, metavar="MS",
                    help="telemetry period asked of the board (default 200; 0 = leave it as set)")
    sp = add("send", "send one raw protocol line and print the reply line")
    sp.add_argument("line", metavar="LINE")
    sp = add("script", "run a script of steps, one a line")
    sp.add_argument("file", metavar="FILE", help="script file ('-' = stdin)")
    p.set_defaults(func=run)


def _settings(pairs: list[str]) -> dict:
    out = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key.strip() or not value.strip():
            raise CliError(f"--set expects KEY=VALUE, got {pair!r}")
        out[key.strip().lower()] = value.strip()
    return out


# ---- output --------------------------------------------------------------------------------------


def _jsonline(payload: dict, kind: str) -> str:
    return json.dumps(json.loads(to_json(payload, kind=kind)), separators=(",", ":"))


def _status_dict(st) -> dict:
    return dataclasses.asdict(st)


def _status_text(st) -> str:
    return (f"target {st.target_mps:.3f} m/s  measured {st.measured_mps:.3f} m/s  duty {st.duty}  "
            f"{st.direction}  {'stable' if st.stable else 'not stable'}  trigger {st.trigger_state}  "
            f"shots {st.shots_done} done, {st.shots_remaining} remaining  last fault {st.last_fault}")


def _msg_dict(msg) -> tuple[str, dict]:
    from ..rig import Banner, Event, Info, LinkEvent, Telemetry

    if isinstance(msg, LinkEvent):
        return "rig-link", {"link": msg.kind, "detail": msg.detail, "t_s": msg.t_s}
    d = dataclasses.asdict(msg)
    d.pop("args", None)
    if isinstance(msg, Telemetry):
        return "rig-telemetry", d
    if isinstance(msg, Event):
        return "rig-event", d
    if isinstance(msg, Banner):
        return "rig-banner", d
    if isinstance(msg, Info):
        return "rig-info", {"info": msg.kind, "args": list(msg.args)}
    return "rig-line", {"text": str(msg)}


def _msg_text(msg) -> str:
    from ..rig import (Banner, BeamEvent, ButtonEvent, FaultEvent, Info, LinkEvent, ShotEvent,
                       StableEvent, Telemetry, TriggerEvent)

    if isinstance(msg, LinkEvent):
        return f"{msg.t_s:10.3f} s  LINK {msg.kind}: {msg.detail}"
    t = getattr(msg, "t_ms", None)
    stamp = f"{t / 1000:10.3f} s" if t is not None else " " * 12
    if isinstance(msg, Telemetry):
        return (f"{stamp}  TEL target {msg.target_mps:.3f} setpoint {msg.setpoint_mps:.3f} "
                f"measured {msg.measured_mps:.3f} m/s duty {msg.duty} {msg.direction} "
                f"{'stable' if msg.stable else 'unstable'} {msg.trigger_state}")
    if isinstance(msg, ShotEvent):
        return (f"{stamp}  SHOT #{msg.seq} measured {msg.measured_mps:.3f} m/s target "
                f"{msg.target_mps:.3f} m/s delay {msg.delay_ms:.3f} ms (actual "
                f"{msg.actual_delay_ms:.3f} ms) {'MANUAL' if msg.manual else 'AUTO'}")
    if isinstance(msg, StableEvent):
        return f"{stamp}  STABLE {'yes' if msg.stable else 'no'}"
    if isinstance(msg, TriggerEvent):
        return f"{stamp}  TRIG {msg.state}"
    if isinstance(msg, FaultEvent):
        return f"{stamp}  FAULT {msg.fault}"
    if isinstance(msg, ButtonEvent):
        return f"{stamp}  BUTTON {msg.press}"
    if isinstance(msg, BeamEvent):
        return f"{stamp}  BEAM edge {msg.edge_us} us"
    if isinstance(msg, Banner):
        return (f"{stamp}  BANNER firmware {msg.firmware_version} protocol {msg.protocol_version} "
                f"{msg.slots_per_rev} slots radius {msg.radius_mm} mm")
    if isinstance(msg, Info):
        return f"{stamp}  INFO {msg.kind} {','.join(msg.args)}"
    return f"{stamp}  EVT {getattr(msg, 'name', '?')} {','.join(getattr(msg, 'args', ()))}"


class _Out:
    """Where a command's results go: text lines or JSON (one document, or one object a line)."""

    def __init__(self, as_json: bool):
        self.json = as_json
        self._lock = threading.Lock()

    def line(self, text: str) -> None:
        with self._lock:
            print(text, flush=True)

    def obj(self, payload: dict, kind: str) -> None:
        with self._lock:
            print(_jsonline(payload, kind), flush=True)

    def doc(self, payload: dict, kind: str) -> None:
        print(to_json(payload, kind=kind), flush=True)


# ---- commands ------------------------------------------------------------------------------------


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


def _open(args):
    from ..rig import RigError, open_rig

    if not args.port:
        raise CliError("--port is required (a device such as /dev/ttyACM0, sim:// or simavr://; "
                       "`blurmeter rig ports` lists them)")
    try:
        return open_rig(args.port, settings=_settings(args.settings),
                        connect_timeout_s=args.connect_timeout)
    except RigError as exc:
        raise CliError(str(exc)) from None


def _wait_stable(drv, timeout_s: float, out: _Out) -> dict:
    start = drv.clock()
    with _LiveSpeed(drv, f"waiting for a stable speed (up to {timeout_s:g} s)"):
        st = drv.wait_stable(timeout_s)
    return {"status": _status_dict(st), "elapsed_s": round(drv.clock() - start, 3)}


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


def _capture(drv, n: int, timeout_s: float | None, out: _Out) -> dict:
    """Arm for n shots and wait for n SHOT events (and no fault)."""
    from ..rig import FaultEvent, RigError, ShotEvent

    shots: list = []
    faults: list = []

    def on_msg(msg):
        if isinstance(msg, ShotEvent):
            shots.append(msg)
        elif isinstance(msg, FaultEvent):
            faults.append(msg.fault)

    unsubscribe = drv.subscribe(on_msg)
    try:
        start = drv.clock()
        drv.arm(n)
        budget = timeout_s if timeout_s is not None else 60.0 * n
        ok = drv.wait_until(lambda: len(shots) >= n or bool(faults), budget)
        if faults:
            raise RigError(f"the rig faulted after {len(shots)} of {n} shot(s): {faults[0]}")
        if not ok:
            drv.abort()
            raise RigError(f"only {len(shots)} of {n} shot(s) within {budget:g} s (rig time)")
    finally:
        unsubscribe()
    return {"shots": [_msg_dict(s)[1] for s in shots[:n]], "elapsed_s": round(drv.clock() - start, 3)}


def _tune(drv, timeout_s: float) -> tuple[dict, str]:
    """TUNE with the elapsed time on one live stderr line (a terminal only)."""
    live = sys.stderr.isatty()

    def progress(elapsed_s: float) -> None:
        if live:
            sys.stderr.write(f"\rtuning the motor: {elapsed_s:4.1f} s (at most 30 s; Ctrl-C stops it)  ")
            sys.stderr.flush()

    try:
        r = drv.tune(timeout_s=timeout_s, progress=progress)
    finally:
        if live:
            sys.stderr.write("\n")
    result = dict(r.as_dict(), record=drv.tune_record)
    return result, (f"motor gain {r.gain_mmps_per_count:.3f} mm/s per count, dead band "
                    f"{r.deadband_counts} counts, time constant {r.tau_ms} ms "
                    f"(identified in {r.duration_s:.1f} s; kept in the board's EEPROM)")


def _monitor(drv, duration: float | None, tel_ms: int, out: _Out) -> int:
    def show(msg):
        if out.json:
            kind, d = _msg_dict(msg)
            out.obj(d, kind)
        else:
            out.line(_msg_text(msg))

    unsubscribe = drv.subscribe(show)
    try:
        if tel_ms:
            drv.set("tel_ms", tel_ms)
        if duration is None:
            while True:
                drv.sleep(3600.0)
        drv.sleep(duration)
    except KeyboardInterrupt:
        pass
    finally:
        unsubscribe()
    return 0


def _parse_script(path: str) -> list[tuple[int, str, list[str]]]:
    try:
        text = sys.stdin.read() if path == "-" else Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise CliError(f"cannot read script {path}: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise CliError(f"script {path} is not UTF-8 text") from None
    steps = []
    for n, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        name, _, rest = line.partition(" ")
        name = name.lower()
        if name == "send":
            args = [rest.strip()] if rest.strip() else []
        else:
            try:
                args = shlex.split(rest, comments=True)
            except ValueError as exc:
                raise CliError(f"{path}:{n}: {exc}") from None
        if name not in SCRIPT_STEPS:
            raise CliError(f"{path}:{n}: unknown step {name!r}; steps: {', '.join(SCRIPT_STEPS)}")
        lo, hi, usage = SCRIPT_STEPS[name]
        if not lo <= len(args) <= hi:
            raise CliError(f"{path}:{n}: {name} takes {usage!r}")
        try:
            _check_numbers(name, args)
        except ValueError as exc:
            raise CliError(f"{path}:{n}: {exc}") from None
        steps.append((n, line, [name] + args))
    return steps


def _check_numbers(name: str, args: list[str]) -> None:
    numeric = {"speed": [0], "wait-stable": [0], "capture": [0, 1], "arm": [0], "sleep": [0],
               "delay": [0]}
    for i in numeric.get(name, []):
        if i < len(args):
            value = float(args[i])
            if value != value or value < 0:
                raise ValueError(f"{name}: {args[i]!r} must be a number >= 0")
    if name in ("capture", "arm") and args and not args[0].isdigit():
        raise ValueError(f"{name}: {args[0]!r} is not a whole number of shots")
    if name == "speed" and len(args) == 2 and args[1].upper() not in ("CW", "CCW"):
        raise ValueError(f"speed: direction {args[1]!r} is not CW or CCW")
    if name == "dir" and args[0].upper() not in ("CW", "CCW"):
        raise ValueError(f"dir: {args[0]!r} is not CW or CCW")


def _run_step(drv, step: list[str], out: _Out) -> tuple[dict, str]:
    """Runs one script step; returns (result for JSON, text summary)."""
    name, a = step[0], step[1:]
    if name == "speed":
        drv.set_speed(float(a[0]), a[1].upper() if len(a) > 1 else None)
        return {"target_mps": float(a[0])}, f"target {float(a[0]):.3f} m/s"
    if name == "dir":
        drv.request("DIR", a[0].upper())
        return {"direction": a[0].upper()}, f"direction {a[0].upper()}"
    if name == "wait-stable":
        r = _wait_stable(drv, float(a[0]) if a else 60.0, out)
        st = r["status"]
        return r, f"stable at {st['measured_mps']:.3f} m/s after {r['elapsed_s']:.1f} s"
    if name == "capture":
        r = _capture(drv, int(a[0]), float(a[1]) if len(a) > 1 else None, out)
        speeds = ", ".join(f"{s['measured_mps']:.3f}" for s in r["shots"])
        return r, f"{len(r['shots'])} shot(s) at {speeds} m/s in {r['elapsed_s']:.1f} s"
    if name == "arm":
        n = drv.arm(int(a[0]) if a else None)
        return {"armed": n}, f"armed for {n} shot(s)"
    if name == "fire":
        drv.fire()
        return {}, "fired"
    if name == "sleep":
        drv.sleep(float(a[0]))
        return {"slept_s": float(a[0])}, f"slept {float(a[0]):g} s"
    if name == "set":
        stored = drv.set(a[0], a[1])
        return {"key": a[0].lower(), "value": stored}, f"{a[0].lower()} = {stored}"
    if name == "get":
        value = drv.get(a[0])
        return {"key": a[0].lower(), "value": value}, f"{a[0].lower()} = {value}"
    if name == "delay":
        drv.set_delay(float(a[0]))
        return {"delay_ms": float(a[0])}, f"delay {float(a[0]):.3f} ms"
    if name == "status":
        st = drv.status()
        return {"status": _status_dict(st)}, _status_text(st)
    if name == "tune":
        return _tune(drv, float(a[0]) if a else 35.0)
    if name == "send":
        reply = drv.send_raw(a[0])
        if reply.startswith("ERR"):
            raise _StepFailed(f"the rig answered {reply}")
        return {"reply": reply}, reply or "(no reply)"
    getattr(drv, name)()  # stop, halt, clear, abort
    return {}, "ok"


def _script(drv, path_steps, out: _Out) -> int:
    from ..rig import RigError

    path, steps = path_steps
    for n, text, step in steps:
        try:
            result, summary = _run_step(drv, step, out)
        except (RigError, _StepFailed, ValueError) as exc:
            if out.json:
                out.obj({"line": n, "step": text, "ok": False, "error": str(exc),
                         "code": getattr(exc, "code", None)}, "rig-script-step")
            else:
                out.line(f"{path}:{n}: {text}: FAILED: {exc}")
            return 1
        if out.json:
            out.obj({"line": n, "step": text, "ok": True, "result": result,
                     "t_s": round(drv.clock(), 3)}, "rig-script-step")
        else:
            out.line(f"{path}:{n}: {text}: {summary}")
    return 0


def run(args) -> int:
    from ..rig import RigError, RigErrorReply

    out = _Out(args.json)
    cmd = args.rig_command
    if cmd == "ports":
        return _ports(args, out)
    script = (args.file, _parse_script(args.file)) if cmd == "script" else None
    drv = _open(args)
    try:
        if cmd == "status":
            st = drv.status()
            if out.json:
                out.doc({"port": args.port, "status": _status_dict(st), "units": UNITS,
                         "firmware": drv.banner.firmware_version,
                         "protocol": drv.banner.protocol_version}, "rig-status")
            else:
                out.line(_status_text(st))
            return 0
        if cmd == "monitor":
            return _monitor(drv, args.duration, args.tel_ms, out)
        if cmd == "script":
            return _script(drv, script, out)
        if cmd == "set-speed":
            if args.speed < 0:
                raise CliError("the speed is a magnitude (>= 0); use --dir CCW to reverse")
            drv.set_speed(args.speed, args.dir)
            result: dict = {"target_mps": args.speed, "direction": args.dir}
            text = f"target {args.speed:.3f} m/s"
            if args.wait_stable:
                r = _wait_stable(drv, args.timeout, out)
                result.update(r)
                text += (f"; stable at {r['status']['measured_mps']:.3f} m/s after "
                         f"{r['elapsed_s']:.1f} s")
        elif cmd == "arm":
            n = drv.arm(args.n)
            result, text = {"armed": n}, f"armed for {n} shot(s)"
        elif cmd == "tune":
            result, text = _tune(drv, args.timeout)
        elif cmd == "delay":
            drv.set_delay(args.ms)
            result, text = {"delay_ms": args.ms}, f"delay {args.ms:.3f} ms"
        elif cmd == "get":
            value = drv.get(args.key)
            result, text = {"key": args.key.lower(), "value": value}, value
        elif cmd == "set":
            value = drv.set(args.key, args.value)
            result, text = {"key": args.key.lower(), "value": value}, value
        elif cmd == "send":
            reply = drv.send_raw(args.line)
            result, text = {"request": args.line, "reply": reply}, reply
            if reply.startswith("ERR"):
                _emit(out, cmd, args.port, result, text)
                return 1
        else:  # stop, halt, clear, abort, fire
            getattr(drv, cmd)()
            result, text = {}, "OK"
        _emit(out, cmd, args.port, result, text)
        return 0
    except RigError as exc:
        code = exc.code if isinstance(exc, RigErrorReply) else None
        if out.json:
            doc = {"port": args.port, "command": cmd, "error": str(exc), "code": code}
            if hasattr(exc, "reason"):  # TUNE_FAIL (RigTuneFailed)
                doc["reason"] = exc.reason
            out.doc(doc, "rig-error")
        print(f"blurmeter rig: {exc}", file=sys.stderr)
        return 1
    finally:
        drv.close()


def _emit(out: _Out, cmd: str, port: str, result: dict, text: str) -> None:
    if out.json:
        out.doc({"port": port, "command": cmd, "result": result, "units": UNITS}, "rig-command")
    else:
        out.line(text)
