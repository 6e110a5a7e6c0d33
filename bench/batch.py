#!/usr/bin/env python3
"""Benchmark: `blurmeter batch` over 110 simulated 900x1600 rig JPEGs, against one core in-process.

Prints, measured in one run (interleaved rounds, medians), the table of issue 18:

* one core in-process: ``cv2.imread`` + ``measure`` (analyze + the measurability facts and
  verdict) over the same files, decode included: the floor a batch is judged against;
* ``blurmeter batch --workers 1 --no-figure`` and ``--workers 2 --no-figure``: the command's
  wall time (interpreter start-up included), its own split (``--json`` ``timing``: start-up,
  analysis, figure) and the CPU it used (user + system of the command and its workers);
* ``blurmeter batch --workers 2`` (with calibration.png): the figure's time after the analysis;
* ``analyze`` against the FFT-only floor, as bench/pipeline.py measures it.

Targets (PASS/FAIL lines): analysis with 2 workers >= 1.7x as fast as with 1; 1 worker's
analysis within 1.15x of the in-process loop; analyze <= 1.5x the FFT floor; the figure
<= 0.3 s after the analysis. The machine's load (``os.getloadavg``) is printed before and
after: on a shared machine only the ratios of one run mean anything, and when other sessions
keep both cores busy the kernel's per-session (autogroup) scheduling gives the command the
same CPU share whatever its worker count, so the 2-worker ratio needs a quiet machine.

    .venv/bin/python bench/batch.py [--dataset DIR] [--keep DIR] [--repeat 3] [--before SRC]

``--dataset`` takes any dataset folder (e.g. one of the independent renderer's sets); by
default 110 frames are simulated with the project's simulator. ``--before SRC`` also runs the
same commands from another source tree (``SRC/host``, e.g. ``git archive main host | tar -x -C
SRC``, with the compiled kernels copied in), interleaved in the same rounds: before and after
measured in one run.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import resource  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

TARGET_SPEEDUP = 1.7
TARGET_IN_PROCESS = 1.15
TARGET_FLOOR = 1.5
TARGET_FIGURE_S = 0.3

RUNS = {"w1": ["--workers", "1", "--no-figure"], "w2": ["--workers", "2", "--no-figure"],
        "w2 figure": ["--workers", "2"]}


def in_process(paths: list[str]) -> float:
    """Seconds to read and measure every file in this process, on one core."""
    import cv2

    from blurmeter.measurement import measure
    from blurmeter.pipeline import PipelineOptions

    cv2.setNumThreads(1)
    options = PipelineOptions()
    measure(cv2.cvtColor(cv2.imread(paths[0]), cv2.COLOR_BGR2RGB), options)   # warm-up
    t0 = time.perf_counter()
    for p in paths:
        measure(cv2.cvtColor(cv2.imread(p), cv2.COLOR_BGR2RGB), options)
    return time.perf_counter() - t0


def command(root: Path, out: Path, extra: list[str], source: Path | None = None) -> dict:
    """One ``blurmeter batch`` run: wall s, CPU s of it and its workers, and its --json timing
    (None where an older command has none). ``source``: run that tree's code instead."""
    env = dict(os.environ)
    if source is not None:
        env["PYTHONPATH"] = str(Path(source) / "host")
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "blurmeter.cli", "batch", str(root), "--out", str(out),
                           "--quiet", "--json", *extra], check=True, capture_output=True, text=True, env=env)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    timing = json.loads(done.stdout).get("timing") or dict.fromkeys(
        ("startup_s", "analysis_s", "figure_s", "images_per_s"))
    return {"wall": wall, "cpu": cpu, **timing}


def med(runs: list[dict], key: str) -> float:
    values = [r[key] for r in runs if r.get(key) is not None]
    return statistics.median(values) if values else float("nan")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dataset", type=Path, default=None, help="an existing dataset folder to time")
    ap.add_argument("--keep", type=Path, default=None, help="simulate the dataset here and keep it")
    ap.add_argument("--repeat", type=int, default=3, help="interleaved rounds (medians reported)")
    ap.add_argument("--before", type=Path, default=None, metavar="SRC",
                    help="also time the commands of this source tree (SRC/host), in the same rounds")
    args = ap.parse_args()

    from blurmeter.datasets import load_dataset
    from blurmeter.sim import write_dataset

    load0 = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp:
        root = args.dataset or args.keep or Path(tmp) / "dataset"
        if args.dataset is None and not (root / "manifest.csv").exists():
            t0 = time.perf_counter()
            write_dataset(root, [round(0.1 * i, 1) for i in range(11)], 10, seed=7, workers=2)
            print(f"simulated 110 frames in {time.perf_counter() - t0:.1f} s -> {root}")
        paths = [str(item.path) for item in load_dataset(root).items]
        n = len(paths)
        cases = {key: (extra, None) for key, extra in RUNS.items()}
        if args.before is not None:
            cases.update({f"before: {key}": (extra, args.before) for key, extra in RUNS.items()})
        loop, runs = [], {key: [] for key in cases}
        # Interleaved rounds: the machine's load drifts, and each round sees every case alike.
        for _ in range(args.repeat):
            loop.append(in_process(paths))
            for key, (extra, source) in cases.items():
                runs[key].append(command(root, Path(tmp) / "out", extra, source))
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from pipeline import floor_ratio

    an_ms, floor_ms = floor_ratio()
    load1 = os.getloadavg()

    loop_s = statistics.median(loop)
    w1, w2, fig = runs["w1"], runs["w2"], runs["w2 figure"]
    print(f"blurmeter batch benchmark: {n} images, {os.cpu_count()} cores, medians of {args.repeat} "
          f"interleaved rounds; load average {load0[0]:.1f} before, {load1[0]:.1f} after")
    print(f"{'what':<44} {'wall s':>7} {'analysis s':>10} {'img/s':>7} {'start-up s':>10} "
          f"{'figure s':>8} {'CPU s':>6}")
    print(f"{'one core in-process (imread + measure)':<44} {loop_s:7.2f} {loop_s:10.2f} {n / loop_s:7.1f}"
          f" {'-':>10} {'-':>8} {'-':>6}")
    labels = {"w1": "batch --workers 1 --no-figure", "w2": "batch --workers 2 --no-figure",
              "w2 figure": "batch --workers 2 (calibration.png)"}

    def cell(x: float, width: int, fmt: str = ".2f") -> str:
        return f"{'-' if x != x else format(x, fmt):>{width}}"

    for key, rs in runs.items():
        label = key.replace(key.removeprefix("before: "), labels[key.removeprefix("before: ")])
        print(f"{label:<44} {cell(med(rs, 'wall'), 7)} {cell(med(rs, 'analysis_s'), 10)} "
              f"{cell(med(rs, 'images_per_s'), 7, '.1f')} {cell(med(rs, 'startup_s'), 10)} "
              f"{cell(med(rs, 'figure_s'), 8)} {cell(med(rs, 'cpu'), 6)}")
    if args.before is not None:
        b1, b2, bf = runs["before: w1"], runs["before: w2"], runs["before: w2 figure"]
        print(f"before -> after, whole command: workers 1 {med(b1, 'wall') / med(w1, 'wall'):.2f}x faster, "
              f"workers 2 {med(b2, 'wall') / med(w2, 'wall'):.2f}x, with the figure "
              f"{med(bf, 'wall') / med(fig, 'wall'):.2f}x; CPU {med(b1, 'cpu') / med(w1, 'cpu'):.2f}x less "
              f"(1 worker); before, 2 vs 1 worker {med(b1, 'wall') / med(b2, 'wall'):.2f}x")
    print(f"{'analyze / FFT-only floor (bench/pipeline.py)':<44} {an_ms:.2f} / {floor_ms:.2f} ms")

    speedup = med(w2, "images_per_s") / med(w1, "images_per_s")
    wall_speedup = med(w1, "wall") / med(w2, "wall")
    vs_loop = med(w1, "analysis_s") / loop_s
    floor_x = an_ms / floor_ms
    figure_s = med(fig, "figure_s")
    print(f"ratios: analysis 2 vs 1 worker {speedup:.2f}x (whole command {wall_speedup:.2f}x); "
          f"1 worker's analysis / in-process {vs_loop:.2f}x (whole command {med(w1, 'wall') / loop_s:.2f}x); "
          f"analyze / floor {floor_x:.2f}x; CPU 2 / 1 worker {med(w2, 'cpu') / med(w1, 'cpu'):.2f}x")
    checks = [(speedup >= TARGET_SPEEDUP, f"analysis with 2 workers {speedup:.2f}x 1 worker's "
                                          f"(target >= {TARGET_SPEEDUP})"),
              (vs_loop <= TARGET_IN_PROCESS, f"1 worker's analysis {vs_loop:.2f}x the in-process loop "
                                             f"(target <= {TARGET_IN_PROCESS})"),
              (floor_x <= TARGET_FLOOR, f"analyze {floor_x:.2f}x the FFT-only floor (target <= {TARGET_FLOOR})"),
              (figure_s <= TARGET_FIGURE_S, f"figure {figure_s:.2f} s after the analysis "
                                            f"(target <= {TARGET_FIGURE_S} s)")]
    for ok, text in checks:
        print(f"{'PASS' if ok else 'FAIL'}: {text}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
