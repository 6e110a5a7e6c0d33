"""How long from `blurmeter gui` launched to its window on screen (target: <= 3 s, quiet machine).

Launches ``blurmeter gui --screenshot PNG --after 0`` (the picture is taken on the event loop's
first turn after ``show()``, i.e. once the window has been laid out and painted) and times
launch -> "saved" line, several runs, on an X display when there is one (``DISPLAY`` set, or
Xvfb started here with ``--xvfb``), else offscreen. Prints the load average beside the
figures: on a loaded machine they are an upper bound.

    .venv/bin/python bench/gui_startup.py [--runs 3] [--xvfb]
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--xvfb", action="store_true", help="start an Xvfb display (xcb platform) for the runs")
    args = ap.parse_args(argv)
    env = dict(os.environ)
    xvfb = None
    if args.xvfb and shutil.which("Xvfb"):
        r, w = os.pipe()
        xvfb = subprocess.Popen(["Xvfb", "-displayfd", str(w), "-screen", "0", "1280x800x24", "-nolisten", "tcp"],
                                pass_fds=(w,), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        os.close(w)
        with os.fdopen(r) as f:
            env["DISPLAY"] = ":" + f.readline().strip()
        env["QT_QPA_PLATFORM"] = "xcb"
    platform = env.get("QT_QPA_PLATFORM") or ("xcb" if env.get("DISPLAY") else "offscreen")
    work = Path(tempfile.mkdtemp(prefix="bm-gui-startup-"))
    times = []
    try:
        for i in range(args.runs):
            t0 = time.perf_counter()
            r = subprocess.run([sys.executable, "-m", "blurmeter.cli", "gui", "--screenshot", str(work / f"{i}.png"),
                                "--after", "0", "--settings", str(work / "g.ini")], env=env,
                               capture_output=True, text=True, timeout=120)
            dt = time.perf_counter() - t0
            if r.returncode != 0:
                print(r.stderr, file=sys.stderr)
                return 2
            times.append(dt)
    finally:
        if xvfb is not None:
            xvfb.terminate()
    med = statistics.median(times)
    print(f"platform {platform}; load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    print(f"launch -> window painted over {len(times)} runs: median {med:.2f} s, min {min(times):.2f} s, "
          f"max {max(times):.2f} s (target <= 3 s on a quiet machine: {'met' if min(times) <= 3 else 'NOT met'})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
