"""Speed of the MAPE-ROPE-MAQ pipeline against its targets.

Targets (checked here, never in unit tests):

* one 401×401 ROI analysed in <= 3 ms (median, one core);
* >= 20× faster than the direct O(M·N²) oracle (``blurmeter.pipeline.direct``),
  both measured in this run on the same images;
* ``analyze`` <= 1.5× the FFT-only floor: scipy's ``rfft`` of the ROI's inverted rows
  (float64, at the pipeline's circular length ``mape.acf_length``) and the ``irfft`` of
  their power spectra, the least any FFT autocorrelation of those rows costs, timed
  alternately with ``analyze`` on the same ROIs (``floor_ratio``; bench/batch.py prints it too).
  ``analyze`` computes its marker facts when they are read; the same loop also times
  ``analyze`` with them read (what ``measurement.measure`` pays), printed beside it.

Run ``python bench/pipeline.py`` (``--quick`` for fewer repeats;
``BLURMETER_BACKEND=numpy`` to time the numpy path and its stages). Numeric
libraries and OpenCV are limited to one thread. The script prints the figures,
a per-stage breakdown and one PASS/FAIL line per target; its exit code is 0
either way (it reports, it does not gate).

The ROI time is measured in rounds spread over several seconds, each round
timing every test ROI ``--repeat`` times. On a shared machine the speed of the
same code drifts by half or more from one second to the next (other tenants),
so the script prints every round's median, the median over all runs, and
judges the target on the quietest round's median: the code's speed on this
machine when nothing else is competing for the core.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

cv2.setNumThreads(1)

from blurmeter.pipeline import analyze, analyze_rows, direct, resolve_options, to_grey  # noqa: E402
from blurmeter.pipeline import maq, mape, normalize, rope  # noqa: E402

TARGET_MS = 3.0
TARGET_RATIO = 20.0
TARGET_FLOOR_RATIO = 1.5


def disc_roi(blur: int, seed: int, size: int = 401) -> np.ndarray:
    """The spec §7 test image: dark disc (128 px, grey 30) on 230, box blur, noise sd 2."""
    yy, xx = np.mgrid[:size, :size]
    c = (size - 1) / 2
    img = np.where((yy - c) ** 2 + (xx - c) ** 2 <= 64 ** 2, 30.0, 230.0)
    if blur > 1:
        img = cv2.filter2D(img, -1, np.ones((1, blur)) / blur, borderType=cv2.BORDER_REPLICATE)
    img = img + np.random.default_rng(seed).normal(0, 2, img.shape)
    return np.clip(np.floor(img + 0.5), 0, 255).astype(np.uint8)


def rig_frame(blur: int, seed: int) -> np.ndarray:
    """A 1600×900 RGB frame with the ROI at the default crop position."""
    try:
        from blurmeter.sim import render_frame

        return render_frame(blur / 70.0, seed=seed).image
    except Exception:
        frame = np.full((1600, 900), 230, dtype=np.uint8)
        frame[519:920, 249:650] = disc_roi(blur, seed)
        return np.repeat(frame[:, :, None], 3, axis=2)


def median_ms(fn, repeat: int) -> float:
    fn()  # warm-up: imports, FFT plans, caches
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times) * 1e3


def stage_breakdown(roi: np.ndarray, repeat: int) -> list[tuple[str, float]]:
    """Each row stage as ``analyze_rows`` calls it, timed alone on the whole ROI.

    ``analyze_rows`` runs the MAPE stages block by block (``analysis.ROW_BLOCK``
    rows) and the slope stages on the whole image; here each stage sees all
    rows at once, so the figures add up to roughly, not exactly, the row-stage
    total.
    """
    opts = resolve_options()
    x = normalize.invert(roi)
    centred, inv_std = normalize.center_rows(x)
    h = mape.autocorrelation_half(centred)
    rho = mape.prominence_threshold(h)
    s = rope.ema_slope(x, scale=inv_std)
    sigma = maq.slope_sigma(s)
    return [
        ("centre rows", median_ms(lambda: normalize.center_rows(normalize.invert(roi)), repeat)),
        ("ACF (FFT)", median_ms(lambda: mape.autocorrelation_half(centred), repeat)),
        ("prominence rho", median_ms(lambda: mape.prominence_threshold(h), repeat)),
        ("second peak", median_ms(lambda: mape.second_peak(h, rho), repeat)),
        ("EMA slopes", median_ms(lambda: rope.ema_slope(x, scale=inv_std), repeat)),
        ("steepest step", median_ms(lambda: rope.steepest_step(s), repeat)),
        ("sigma", median_ms(lambda: maq.slope_sigma(s), repeat)),
        ("filter", median_ms(lambda: maq.adaptive_filter(sigma, roi.shape[1], opts), repeat)),
    ]


def compiled_breakdown(roi: np.ndarray, repeat: int) -> list[tuple[str, float]]:
    """The row stages as the compiled kernels run them (``_compiled``), each timed alone."""
    from blurmeter.pipeline import _compiled
    from blurmeter.pipeline.mape import _ACF_BLOCK_ROWS, _AcfBlocks, acf_length

    opts = resolve_options()
    x = normalize.invert(roi)
    m, n = x.shape
    _, _, inv_std = _compiled.mape_rows(x, opts)
    sigma = _compiled.rope_rows(x, opts, inv_std)[2]
    block = min(m, _ACF_BLOCK_ROWS)
    bufs = _AcfBlocks.get(block, acf_length(n), n)

    def dfts():
        for start in range(0, m, block):
            bufs.transform(min(block, m - start))

    return [
        ("MAPE: centre, DFTs, kernel", median_ms(lambda: _compiled.mape_rows(x, opts), repeat)),
        ("  of which DFTs", median_ms(dfts, repeat)),
        ("ROPE + sigma kernel", median_ms(lambda: _compiled.rope_rows(x, opts, inv_std), repeat)),
        ("filter", median_ms(lambda: maq.adaptive_filter(sigma, n, opts), repeat)),
    ]


def fft_floor(roi: np.ndarray) -> None:
    """The FFT-only floor of one ROI: forward real FFT of its inverted rows, inverse of the power."""
    import scipy.fft

    from blurmeter.pipeline.mape import acf_length

    x = 255.0 - roi.astype(np.float64)
    length = acf_length(x.shape[1])
    spec = scipy.fft.rfft(x, n=length, axis=1)
    scipy.fft.irfft(spec.real ** 2 + spec.imag ** 2, n=length, axis=1)


def floor_ratio(repeat: int = 30) -> tuple[float, float]:
    """``(analyze ms, floor ms)``: medians over the spec §7 ROIs, each ROI timed ``repeat``
    times, analyze and the floor alternately (so that a load change hits both alike)."""
    an_ms, floor_ms, _ = floor_ratios(repeat)
    return an_ms, floor_ms


def _with_facts(r, opts) -> None:
    """What ``measurement.measure`` pays for the MAQ: the analysis and its marker facts."""
    res = analyze(r, options=opts)
    res.marker_offset_px  # noqa: B018 - reading it computes the finder, contrast and clutter


def floor_ratios(repeat: int = 30) -> tuple[float, float, float]:
    """``(analyze ms, floor ms, analyze + marker facts ms)``, all three timed alternately on
    the spec §7 ROIs (medians of ``repeat`` rounds of every ROI)."""
    rois = [disc_roi(blur, seed) for blur, seed in ((20, 0), (40, 1), (5, 2))]
    opts = resolve_options(crop_center=(201, 201))
    a, f, m = [], [], []
    for r in rois:
        analyze(r, options=opts)
        fft_floor(r)
        _with_facts(r, opts)
    for _ in range(repeat):
        for r in rois:
            t0 = time.perf_counter()
            analyze(r, options=opts)
            t1 = time.perf_counter()
            fft_floor(r)
            t2 = time.perf_counter()
            _with_facts(r, opts)
            t3 = time.perf_counter()
            a.append(t1 - t0)
            f.append(t2 - t1)
            m.append(t3 - t2)
    return statistics.median(a) * 1e3, statistics.median(f) * 1e3, statistics.median(m) * 1e3


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=60, help="timed runs per figure")
    ap.add_argument("--rounds", type=int, default=8, help="rounds of ROI timings (spread over time)")
    ap.add_argument("--oracle-images", type=int, default=2, help="images timed with the oracle")
    ap.add_argument("--quick", action="store_true", help="fewer repeats, one oracle image")
    args = ap.parse_args()
    repeat = 15 if args.quick else args.repeat
    rounds = 4 if args.quick else args.rounds
    n_oracle = 1 if args.quick else args.oracle_images

    rois = [disc_roi(blur, seed) for blur, seed in ((20, 0), (40, 1), (5, 2))]
    centre = dict(crop_center=(201, 201))
    opts = resolve_options(**centre)
    round_ms, all_runs = [], []
    for _ in range(rounds):
        runs = []
        for r in rois:
            analyze(r, options=opts)   # warm-up
            for _ in range(repeat):
                t0 = time.perf_counter()
                analyze(r, options=opts)
                runs.append((time.perf_counter() - t0) * 1e3)
        round_ms.append(statistics.median(runs))
        all_runs += runs
    fast_ms = min(round_ms)
    all_ms = statistics.median(all_runs)
    frames = [rig_frame(blur, seed) for blur, seed in ((20, 0), (45, 1))]
    frame_ms = statistics.median([median_ms(lambda f=f: analyze(f), repeat) for f in frames])
    grey_ms = median_ms(lambda: to_grey(frames[0][519:920, 249:650]), repeat)

    oracle_s = []
    rows_ms = []
    for r in rois[:n_oracle]:
        t0 = time.perf_counter()
        direct.analyze_rows(r, opts)
        oracle_s.append(time.perf_counter() - t0)
        rows_ms.append(median_ms(lambda r=r: analyze_rows(r, opts), max(5, repeat // 3)))
    ratio = statistics.median(oracle_s) * 1e3 / statistics.median(rows_ms)

    from blurmeter.pipeline import _compiled

    compiled = _compiled.backend() == "compiled"
    if compiled:
        # The numpy path on the same images, measured in this run, for the ratio below.
        previous = _compiled.set_backend("numpy")
        numpy_ms = statistics.median([median_ms(lambda r=r: analyze(r, options=opts), repeat)
                                      for r in rois])
        _compiled.set_backend(previous)

    print(f"blurmeter pipeline benchmark (1 thread; {_compiled.describe()})")
    print(f"  analyze(401×401 grey ROI)        median {fast_ms:8.2f} ms  (quietest of {rounds} rounds; "
          f"{all_ms:.2f} ms over all {len(all_runs)} runs)")
    print(f"    round medians [ms]: {', '.join(f'{m:.2f}' for m in round_ms)}")
    print(f"  analyze(1600×900 RGB frame)      median {frame_ms:8.2f} ms  (crop + grey + pipeline)")
    print(f"  grey conversion of the RGB ROI   median {grey_ms:8.2f} ms")
    if compiled:
        print(f"  same ROIs on the numpy path      median {numpy_ms:8.2f} ms  "
              f"(compiled kernels {numpy_ms / fast_ms:.1f}× faster)")
    for name, ms in (compiled_breakdown if compiled else stage_breakdown)(rois[0], repeat):
        print(f"    stage {name:<27}  {ms:8.2f} ms")
    # Both sides timed back to back, so that machine load drifts less between them.
    whole_ms = median_ms(lambda: analyze(rois[0], options=opts), repeat)
    rows0_ms = median_ms(lambda: analyze_rows(rois[0], opts), repeat)
    print(f"    analyze() outside the row stages       {whole_ms - rows0_ms:8.2f} ms  "
          f"(crop, checks, summary, result)")
    an_ms, floor_ms, facts_ms = floor_ratios(max(10, repeat // 2))
    print(f"  analyze / FFT-only floor         {an_ms:8.2f} / {floor_ms:.2f} ms = {an_ms / floor_ms:.2f}×  "
          "(scipy rfft + irfft of the ROI rows, timed alternately)")
    print(f"  analyze + marker facts / floor   {facts_ms:8.2f} / {floor_ms:.2f} ms = "
          f"{facts_ms / floor_ms:.2f}×  (what measure() pays: the finder, contrast, clutter read)")
    print(f"  direct oracle, {len(oracle_s)} image(s)          median {statistics.median(oracle_s) * 1e3:8.1f} ms")
    print(f"  fast row stages, same images     median {statistics.median(rows_ms):8.2f} ms")
    print(f"  speed-up over the oracle         {ratio:8.1f}×")
    print(f"{'PASS' if fast_ms <= TARGET_MS else 'FAIL'}: 401×401 ROI median {fast_ms:.2f} ms in the "
          f"quietest round, {all_ms:.2f} ms over all runs (target <= {TARGET_MS:g} ms)")
    print(f"{'PASS' if ratio >= TARGET_RATIO else 'FAIL'}: {ratio:.1f}× faster than the direct oracle "
          f"(target >= {TARGET_RATIO:g}×)")
    floor_x = an_ms / floor_ms
    print(f"{'PASS' if floor_x <= TARGET_FLOOR_RATIO else 'FAIL'}: analyze {floor_x:.2f}× the FFT-only floor "
          f"(target <= {TARGET_FLOOR_RATIO:g}×)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
