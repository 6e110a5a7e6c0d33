"""How long from `blurmeter gui` launched to its window on screen (target: <= 3 s, quiet machine).

Launches the real command, ``python -m blurmeter gui --screenshot PNG --after 0``, on an X
display (``--xvfb`` starts Xvfb here: Qt's xcb platform, a real X window; else ``DISPLAY``;
else offscreen) with ``BLURMETER_GUI_TRACE=1``, which makes the window print its start-up
stages (wall clock and its own CPU time). On X the first paint of the window follows the server
mapping it: "launch -> painted" is the time to a window on screen. Per run and as medians:

* interpreter + ``blurmeter`` + CLI imports (launch -> the GUI's ``run``),
* Qt and pyqtgraph imports and the QApplication,
* the window's modules, the window's construction (panels, presenters, settings),
* show -> first paint (on X: mapped and painted).

Wall times on a loaded machine are upper bounds; the CPU column (the process's own CPU time,
which is what a quiet machine would spend in wall time, to first order) is nearly
load-independent. The load average is printed beside the figures.

Compiled bytecode is allowed for the runs (``PYTHONDONTWRITEBYTECODE`` is dropped: an installed
package has its .pyc files); one unmeasured run first writes them.

    .venv/bin/python bench/gui_startup.py [--runs 3] [--xvfb] [--keep-bytecode-setting]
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

STAGES = (("run", "interpreter + blurmeter + CLI imports"), ("qt", "Qt + pyqtgraph imports, QApplication"),
          ("imports", "the window's modules"), ("constructed", "window construction"),
          ("painted", "show -> first paint (X: mapped)"))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--xvfb", action="store_true", help="start an Xvfb display (xcb platform) for the runs")
    ap.add_argument("--keep-bytecode-setting", action="store_true",
                    help="keep PYTHONDONTWRITEBYTECODE if set (every run then compiles every module)")
    args = ap.parse_args(argv)
    env = dict(os.environ, BLURMETER_GUI_TRACE="1")
    if not args.keep_bytecode_setting:
        env.pop("PYTHONDONTWRITEBYTECODE", None)
    xvfb = None
    if args.xvfb:
        if not shutil.which("Xvfb"):
            print("Xvfb is not installed (bash scripts/bootstrap.sh as root)", file=sys.stderr)
            return 2
        r, w = os.pipe()
        xvfb = subprocess.Popen(["Xvfb", "-displayfd", str(w), "-screen", "0", "1280x800x24", "-nolisten", "tcp"],
                                pass_fds=(w,), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        os.close(w)
        with os.fdopen(r) as f:
            env["DISPLAY"] = ":" + f.readline().strip()
        env["QT_QPA_PLATFORM"] = "xcb"
    platform = env.get("QT_QPA_PLATFORM") or ("xcb" if env.get("DISPLAY") else "offscreen")
    work = Path(tempfile.mkdtemp(prefix="bm-gui-startup-"))
    runs = []
    try:
        for i in range(args.runs + 1):  # run 0 writes the bytecode and is not counted
            got = _launch(env, work, i)
            if isinstance(got, str):
                print(got, file=sys.stderr)
                return 2
            if i:
                runs.append(got)
    finally:
        if xvfb is not None:
            xvfb.terminate()
            xvfb.wait()
    print(f"platform {platform}; load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores; "
          f"{len(runs)} runs (medians; wall s / the process's CPU s)")
    prev = None
    for key, label in STAGES:
        wall = [r[key][0] - (r[prev][0] if prev else r["launch"]) for r in runs]
        cpu = [r[key][1] - (r[prev][1] if prev else 0.0) for r in runs]
        print(f"  {label:<42s} {statistics.median(wall):6.2f} s wall  {statistics.median(cpu):6.2f} s CPU")
        prev = key
    total = [r["painted"][0] - r["launch"] for r in runs]
    cpu = [r["painted"][1] for r in runs]
    med, med_cpu = statistics.median(total), statistics.median(cpu)
    print(f"launch -> window on screen: median {med:.2f} s wall (min {min(total):.2f}, max {max(total):.2f}), "
          f"{med_cpu:.2f} s CPU. Target <= 3 s on a quiet machine: "
          + ("met" if med <= 3 else f"{'met in CPU time (' + format(med_cpu, '.2f') + ' s; the wall time is the load)' if med_cpu <= 3 else 'NOT met'}"))
    return 0


def _launch(env, work: Path, i: int):
    """One start: {stage: (epoch s, CPU s)} plus "launch"; or an error text."""
    t0 = time.time()
    r = subprocess.run([sys.executable, "-m", "blurmeter", "gui", "--screenshot", str(work / f"{i}.png"),
                        "--after", "0", "--settings", str(work / "g.ini")], env=env,
                       capture_output=True, text=True, timeout=300)
    if r.returncode != 0:
        return f"run {i}: exit {r.returncode}\n{r.stderr}"
    stages = {"launch": t0}
    for line in r.stderr.splitlines():
        parts = line.split()
        if len(parts) == 4 and parts[0] == "startup-trace":
            stages[parts[1]] = (float(parts[2]), float(parts[3]))
    missing = [k for k, _ in STAGES if k not in stages]
    if missing:
        return f"run {i}: no start-up trace for {', '.join(missing)}:\n{r.stderr}"
    return stages


if __name__ == "__main__":
    sys.exit(main())
