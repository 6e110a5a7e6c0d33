"""Speed-step response of the real firmware in simavr: overshoot and time to the stable gate.

Runs the AVR build in the lockstep harness (free-running simulated time, not the wall clock) on
the default plant and commands, one after the other, the steps of issue 10:
0 -> 0.2, 0.2 -> 0.5, 0.5 -> 0.7, 0.7 -> 1.0 m/s, a CW -> CCW reversal at 1.0 m/s and
1.0 -> 0.5 m/s. For each it prints the extreme of the plant's true speed in the commanded
direction (the peak of a step up, the trough of a step down), the overshoot beyond the target in %
of the target and the time from the command to the firmware's
``EVT,...,STABLE,1``. Targets: overshoot <= 10 % of the target for every step.

    python bench/step_response.py                      # build/firmware/blurmeter.elf
    python bench/step_response.py --elf OLD.elf --elf build/firmware/blurmeter.elf   # before/after

``--family`` prints issue 14's table instead: every motor of the family (the same table as
``firmware/test/host/motor_family.h``: gain 7.5 .. 30 mm/s per count, dead band 0 .. 40 counts,
tau 0.3 .. 2 s) from rest to 0.05, 0.1, 0.2, 0.5 and 1.0 m/s, each on a fresh boot: the overshoot
of the true speed, its mean from 8 s to 16 s after the command against the set speed, the time
after which its 1 s mean stays within max(2 mm/s, 0.5 %), and any fault. Two tables by default
(``--model both``): ``tuned``, after one TUNE of each motor: the firmware runs ``TUNE`` on the
motor, and every step then boots with the EEPROM record that TUNE wrote (the model TUNE learned,
with its own errors, as a lab has it); and ``none``, without a record. ``--model true`` gives the
firmware the motor's true model with ``SET,motor_gain|motor_deadband|motor_tau_ms`` instead (a
firmware without those keys is reported and skipped). ``--watch S`` watches longer than 16 s
(without a record the sticky motors need minutes at 0.05 m/s).

    python bench/step_response.py --family [--model tuned|none|both|true] [--motor NAME ...]

Build first with ``make firmware sim``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "firmware" / "sim"))

from simrig import ELF, SimRig  # noqa: E402

sys.path.insert(0, str(ROOT / "host"))
from blurmeter.rig.sim.plant import MOTOR_FAMILY  # noqa: E402

FAMILY_SPEEDS = [0.05, 0.1, 0.2, 0.5, 1.0]

STEPS = [  # (label, speed command, direction command)
    ("0 -> 0.2", "SPEED,0.2", None),
    ("0.2 -> 0.5", "SPEED,0.5", None),
    ("0.5 -> 0.7", "SPEED,0.7", None),
    ("0.7 -> 1.0", "SPEED,1.0", None),
    ("1.0 CW -> CCW", None, "DIR,CCW"),
    ("1.0 -> 0.5", "SPEED,0.5", None),
]
TIMEOUT_S = 60.0
AFTER_STABLE_S = 3.0  # keep watching the true speed this long after the gate opened
SAMPLE_MS = 20.0


def run_steps(elf: Path) -> list[dict]:
    rows = []
    with SimRig(elf=elf) as r:
        r.boot()
        ccw = False
        for label, speed, direction in STEPS:
            if direction:
                ccw = direction.endswith("CCW")
            target = float(speed.split(",")[1]) if speed else rows[-1]["target"]
            since = r.t_us
            reply = r.request(speed or direction)
            assert reply.startswith("OK,"), reply
            sign = -1.0 if ccw else 1.0
            start = sign * r.state()["v"]
            up = target >= start  # a step down overshoots below its target
            peak, stable_at, end_us = start, None, since + TIMEOUT_S * 1e6
            n = 0
            while r.t_us < end_us:
                n += 1
                if n % 25 == 0:
                    r.send("PING")  # the host-silence watchdog wants a line every 2 s
                r.run(SAMPLE_MS)
                v = sign * r.state()["v"]
                peak = max(peak, v) if up else min(peak, v)
                if stable_at is None:
                    hit = r.find_line(r"^EVT,\d+,STABLE,1$", since)
                    if hit:
                        stable_at = hit.t_us
                        end_us = min(end_us, r.t_us + AFTER_STABLE_S * 1e6)
            faults = [e.text.split(",")[3] for e in r.lines(since) if ",FAULT," in e.text]
            rows.append({
                "step": label, "target": target, "peak": peak,
                "overshoot_pct": max(0.0, (peak - target if up else target - peak) / target * 100.0),
                "stable_s": None if stable_at is None else (stable_at - since) / 1e6,
                "faults": faults,
            })
    return rows


def print_table(elf: Path, rows: list[dict]) -> None:
    print(f"\n{elf}")
    print(f"{'step':<15} {'target m/s':>10} {'true extreme':>13} {'overshoot %':>11} "
          f"{'to stable s':>11}  faults")
    for row in rows:
        stable = "never" if row["stable_s"] is None else f"{row['stable_s']:.1f}"
        ok = "" if row["overshoot_pct"] <= 10.0 else "  (> 10 %)"
        print(f"{row['step']:<15} {row['target']:>10.3f} {row['peak']:>13.3f} "
              f"{row['overshoot_pct']:>11.1f} {stable:>11}  {','.join(row['faults']) or '-'}{ok}")


def _motor_params(motor: str) -> dict:
    gain, dead, tau = MOTOR_FAMILY[motor]
    return {"vmax": gain * (255 - dead) / 1000, "tau": tau, "dead": dead / 255}


def tune_once(elf: Path, motor: str) -> tuple[str, tuple]:
    """TUNE on a fresh board with this motor: the TUNED line and the EEPROM record it wrote, as
    simrig.SimRig's ``record`` (a firmware that prints the dead band in whole counts wrote a
    version-1 record)."""
    with SimRig(elf=elf, params=_motor_params(motor)) as r:
        r.boot()
        since = r.t_us
        reply = r.request("TUNE")
        if reply != "OK,TUNE":
            raise SystemExit(f"{elf}: the firmware refuses TUNE ({reply}); run with --model none")
        hit = r.wait_line(r"^EVT,\d+,(TUNED|TUNE_FAIL),", 35_000, step_ms=250, since_us=since,
                          feed=True)
    f = hit.text.split(",")
    if f[2] != "TUNED":
        return hit.text, ()
    version = 2 if "." in f[4] else 1
    return hit.text, (round(float(f[3]) * 1000), round(float(f[4]) * 1000), int(f[5]), version)


def family_step(elf: Path, motor: str, speed: float, model: str, watch_s: float,
                record: tuple = ()) -> dict:
    """One motor, from rest to one speed, judged on the plant's true speed. ``model``: "tuned"
    (boots with ``record``), "none" or "true" (SETs the motor's true model)."""
    gain, dead, tau = MOTOR_FAMILY[motor]
    with SimRig(elf=elf, params=_motor_params(motor), record=record or None) as r:
        r.boot()
        if model == "tuned":
            try:
                r.wait_line(r"^#TUNE,OK$", 50, since_us=-1)
            except AssertionError:
                raise SystemExit(f"{elf}: the board did not load the record TUNE wrote "
                                 f"({record})") from None
        if model == "true":
            for key, value in (("motor_gain", f"{gain:.3f}"), ("motor_deadband", f"{dead:.3f}"),
                               ("motor_tau_ms", f"{tau * 1000:.0f}")):
                reply = r.request(f"SET,{key},{value}")
                if not reply.startswith("OK,"):
                    raise SystemExit(f"{elf}: the firmware refuses SET,{key} ({reply}): it has no "
                                     "motor model keys; run with --model none")
        since = r.t_us
        assert r.request(f"SPEED,{speed:.3f}").startswith("OK,")
        tol = max(0.002, 0.005 * speed)
        peak, total, n, window, out_at = 0.0, 0.0, 0, [], 0.0
        steps = int(watch_s * 1000 / SAMPLE_MS)
        for i in range(steps):
            if i % 25 == 0:
                r.send("PING")
            r.run(SAMPLE_MS)
            v = r.state()["v"]
            peak = max(peak, v)
            t = (i + 1) * SAMPLE_MS / 1000
            if watch_s - 8.0 <= t - 1e-9:
                total += v
                n += 1
            window = (window + [v])[-int(1000 / SAMPLE_MS):]
            if len(window) * SAMPLE_MS >= 1000 and abs(sum(window) / len(window) - speed) > tol:
                out_at = t
        faults = [e.text.split(",")[3] for e in r.lines(since) if ",FAULT," in e.text]
    error = abs(total / n - speed)
    return {"motor": motor, "speed": speed, "overshoot_pct": max(0.0, (peak - speed) / speed * 100),
            "error_mmps": error * 1000, "settle_s": None if out_at >= watch_s - 0.02 else out_at,
            "faults": faults, "ok": peak <= speed * 1.10 and error <= tol and not faults}


_MODEL_TITLES = {"tuned": "after one TUNE (the record TUNE wrote)", "none": "no record",
                 "true": "the true model SET"}


def print_family(elf: Path, motors: list[str], model: str, watch_s: float) -> bool:
    print(f"\n{elf}: motor family, {_MODEL_TITLES[model]}, "
          f"mean from {watch_s - 8:.0f} to {watch_s:.0f} s")
    print(f"{'motor':<19} {'set m/s':>7} {'overshoot %':>11} {'|mean-set| mm/s':>15} "
          f"{'settled s':>9}  faults")
    all_ok = True
    for motor in motors:
        record: tuple = ()
        if model == "tuned":
            line, record = tune_once(elf, motor)
            print(f"{motor:<19} {line}", flush=True)
            if not record:
                all_ok = False
                continue
        for speed in FAMILY_SPEEDS:
            row = family_step(elf, motor, speed, model, watch_s, record)
            all_ok &= row["ok"]
            settled = "never" if row["settle_s"] is None else f"{row['settle_s']:.1f}"
            print(f"{motor:<19} {speed:>7.2f} {row['overshoot_pct']:>11.1f} "
                  f"{row['error_mmps']:>15.2f} {settled:>9}  {','.join(row['faults']) or '-'}"
                  f"{'' if row['ok'] else '  (out of issue 14 limits)'}", flush=True)
    return all_ok


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--elf", type=Path, action="append",
                        help="firmware ELF (repeat for a before/after comparison)")
    parser.add_argument("--family", action="store_true", help="issue 14's motor-family table")
    parser.add_argument("--model", choices=("both", "tuned", "none", "true"), default="both",
                        help="with --family: after one TUNE, without a record (both: the two "
                             "tables), or with the true model SET")
    parser.add_argument("--motor", action="append", choices=sorted(MOTOR_FAMILY),
                        help="with --family: only these motors (repeat)")
    parser.add_argument("--watch", type=float, default=16.0,
                        help="with --family: seconds to watch each step (>= 9)")
    args = parser.parse_args()
    if args.family and args.watch < 9:
        parser.error("--watch must be at least 9 s (the mean is taken over its last 8 s)")
    for elf in args.elf or [ELF]:
        if args.family:
            for model in ("tuned", "none") if args.model == "both" else (args.model,):
                print_family(elf, args.motor or list(MOTOR_FAMILY), model, args.watch)
        else:
            print_table(elf, run_steps(elf))


if __name__ == "__main__":
    main()
