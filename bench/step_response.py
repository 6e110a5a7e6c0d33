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

Build first with ``make firmware sim``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "firmware" / "sim"))

from simrig import ELF, SimRig  # noqa: E402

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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--elf", type=Path, action="append",
                        help="firmware ELF (repeat for a before/after comparison)")
    args = parser.parse_args()
    for elf in args.elf or [ELF]:
        print_table(elf, run_steps(elf))


if __name__ == "__main__":
    main()
