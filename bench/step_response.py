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
after which its 1 s mean stays within max(2 mm/s, 0.5 %), and any fault. ``--model identified``
first gives the firmware the motor's model with ``SET,motor_gain|motor_deadband|motor_tau_ms``
(what TUNE stores; a firmware without those keys is reported and skipped), ``--model none`` (the
default) runs it without a record. ``--watch S`` watches longer than 16 s (without a record the
sticky motors need minutes at 0.05 m/s).

    python bench/step_response.py --family [--model identified] [--motor NAME ...]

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


def family_step(elf: Path, motor: str, speed: float, identified: bool, watch_s: float) -> dict:
    """One motor, from rest to one speed, judged on the plant's true speed."""
    gain, dead, tau = MOTOR_FAMILY[motor]
    params = {"vmax": gain * (255 - dead) / 1000, "tau": tau, "dead": dead / 255}
    with SimRig(elf=elf, params=params) as r:
        r.boot()
        if identified:
            for key, value in (("motor_gain", f"{gain:.3f}"), ("motor_deadband", f"{dead:.0f}"),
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


def print_family(elf: Path, motors: list[str], identified: bool, watch_s: float) -> bool:
    print(f"\n{elf}: motor family, {'identified model' if identified else 'no record'}, "
          f"mean from {watch_s - 8:.0f} to {watch_s:.0f} s")
    print(f"{'motor':<19} {'set m/s':>7} {'overshoot %':>11} {'|mean-set| mm/s':>15} "
          f"{'settled s':>9}  faults")
    all_ok = True
    for motor in motors:
        for speed in FAMILY_SPEEDS:
            row = family_step(elf, motor, speed, identified, watch_s)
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
    parser.add_argument("--model", choices=("none", "identified"), default="none",
                        help="with --family: run without a record, or SET the motor's model first")
    parser.add_argument("--motor", action="append", choices=sorted(MOTOR_FAMILY),
                        help="with --family: only these motors (repeat)")
    parser.add_argument("--watch", type=float, default=16.0,
                        help="with --family: seconds to watch each step (>= 9)")
    args = parser.parse_args()
    if args.family and args.watch < 9:
        parser.error("--watch must be at least 9 s (the mean is taken over its last 8 s)")
    for elf in args.elf or [ELF]:
        if args.family:
            print_family(elf, args.motor or list(MOTOR_FAMILY), args.model == "identified", args.watch)
        else:
            print_table(elf, run_steps(elf))


if __name__ == "__main__":
    main()
