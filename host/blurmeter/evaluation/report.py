"""One self-contained HTML page from a study folder: figures (matplotlib Agg, base64 PNG) and tables.

:func:`build_report` looks in a folder (or at one file) for what the project's
commands write and draws each:

* a batch (``summary.json`` + ``results.csv``): the value against velocity
  with the level means and their error bars (±1 sd, ±95 % CI), the
  calibration curves and 95 % prediction bands, per-stage detection rates, the
  level table, the calibration table, the LOIO error distribution and sample
  overlays of the pipeline captioned with level and file (when the images are
  still where the CSV says). Refusals are counted from the results CSVs'
  ``measurable`` column and printed next to every error figure;
* ``robustness.json``: drift and refused share along every ladder per
  estimator (saturated drifts marked ``≥``), the valid ratios along the noise
  ladder, the paper's stage statistics (spec §4.1) and the CNR quality loss
  against the paper's range;
* ``sensitivity.json``: validity and calibration error against each
  parameter's scale factor, and the table of every variant;
* ``accuracy.json``: the blur-length accuracy table (seeds × settings) against
  the target and the estimator comparison.

The page has no external reference (no scripts, fonts or links to load), so it
opens offline in any browser. Every caption is built from its figure's axis
labels (:func:`._report_html.plot`) and every number goes through
:func:`._report_html.fmt` (3 significant digits, no float noise).
"""

from __future__ import annotations

import html
import json
import math
import os
from pathlib import Path
from typing import Callable

import numpy as np

from ..measurement import estimator_class, value_name
from ._report_html import Raw, fmt, image, pct, plot, png, plt as _plt, round_text, table as _table

__all__ = ["build_report", "ReportError", "find_inputs", "PAPER_CNR_LOSS_PCT"]

#: The quality loss the paper reports (spec §4.3), the yardstick of the CNR section.
PAPER_CNR_LOSS_PCT = (0.25, 4.25)


class ReportError(ValueError):
    """Nothing to report in the folder, or an input file is malformed."""


def find_inputs(path) -> dict:
    """What a folder (or file) holds: ``{"batch": dir, "robustness": file, ...}``."""
    path = Path(path)
    if not path.exists():
        raise ReportError(f"{path} does not exist")
    found = {}
    files = [path] if path.is_file() else sorted(path.iterdir())
    for f in files:
        if f.name == "summary.json" and ((f.parent / "results.csv").is_file()
                                         or any(f.parent.glob("results-*.csv"))):
            found["batch"] = f.parent
        elif f.suffix == ".json" and f.name in ("robustness.json", "sensitivity.json", "accuracy.json"):
            found[f.stem] = f
    if not found:
        raise ReportError(f"nothing to report in {path}: expected a batch folder (summary.json + results.csv) "
                          f"or robustness.json, sensitivity.json, accuracy.json")
    return found


# -- batch ----------------------------------------------------------------------------------------------
def _read_results(path: Path) -> tuple[list[dict], str]:
    from .report_data import read_results

    try:
        return read_results(path)
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise ReportError(str(exc) if isinstance(exc, ValueError) else f"cannot read {path}: {exc}") from None


def _f(text) -> float:
    try:
        return float(text)
    except (TypeError, ValueError):
        return math.nan


def _refused_cell(counts: dict) -> Raw:
    text = f"{counts['refused']} of {counts['total'] - counts['failed']} ({pct(counts['refused_rate'])})"
    return Raw(f'<span class=warn>{text}</span>' if counts["refused"] else text)


def _kept_note(counts: dict) -> Raw:
    """Which frames an error figure is over: never an error on the kept frames without saying so."""
    if counts["refused"] or counts["no_value"]:
        return Raw(f"<span class=warn>on the {counts['measured']} frames it measured; "
                   f"{counts['refused'] + counts['no_value']} left out</span>")
    return Raw(f"all {counts['measured']} frames")


def _batch_section(folder: Path, tick) -> str:
    from .report_data import result_counts

    try:
        summary = json.loads((folder / "summary.json").read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise ReportError(f"cannot read {folder / 'summary.json'}: {exc}") from None
    per = summary.get("estimators")
    if not per:
        return _one_batch(folder, folder / "results.csv", summary, tick, overlays=True)
    # --estimator all: a comparison table, then one section per estimator. Refusals are counted
    # from each results CSV's measurable column (the source of truth), next to every error figure.
    rows = []
    for name, part in per.items():
        path = folder / f"results-{name}.csv"
        counts = result_counts(*_read_results(path)) if path.is_file() else None
        cal = part.get("calibration") or {}
        full, restricted = cal.get("full") or {}, cal.get("restricted") or {}
        rows.append([name, (part.get("estimator") or {}).get("unit", ""),
                     _refused_cell(counts) if counts else "–",
                     full.get("cv_rmse"), full.get("cv_mae"), full.get("max_error"), restricted.get("cv_rmse"),
                     _kept_note(counts) if counts else "–"])
    parts = ["<h2>Estimator comparison on this batch</h2>"
             "<p class=note>Every error is over the frames the estimator measured. An estimator that refuses "
             "frames is scored on the ones it kept, which are not the same frames as another's: read the "
             "refused column before comparing errors.</p>" + _table(
                 ["estimator", "unit", "refused (measurable = no)", "LOIO RMSE full [m/s]", "CV-MAE full [m/s]",
                  "max error full [m/s]", "LOIO RMSE v ≤ 0.7 [m/s]", "errors over"], rows)]
    for name, part in per.items():
        path = folder / f"results-{name}.csv"
        if path.is_file():
            # Overlays draw the MAQ pipeline's rows: only for the estimator whose value they are.
            parts.append(_one_batch(folder, path, part, tick, overlays=estimator_class(name).pipeline_value,
                                    title=name))
    return "\n".join(parts)


def _counts_paragraph(counts: dict, summary: dict, est: dict) -> str:
    reasons = "".join(f"<li>{n} × {html.escape(round_text(r))}</li>" for r, n in counts["reasons"][:3])
    text = (f"<p>{counts['total']} images: {counts['measured']} measured, "
            f"{'<b>' if counts['refused'] else ''}{counts['refused']} refused{'</b>' if counts['refused'] else ''} "
            f"({pct(counts['refused_rate'])} of the analysed; measurable = no), "
            f"{counts['no_value']} without a value, {counts['failed']} failed to read. Only the measured images "
            f"enter the level means and the fits. Estimator <code>{html.escape(est['name'])}</code> "
            f"({html.escape(est['unit'])}).</p>")
    if reasons:
        text += f"<p class=note>Most frequent refusals:</p><ul class=note>{reasons}</ul>"
    said = summary.get("not_measurable")
    if said is not None and said != counts["refused"] and said + summary.get("no_maq", 0) != counts["refused"]:
        text += (f"<p class=warn>summary.json says not_measurable = {said}; the results file's measurable column "
                 f"(counted here) has {counts['refused']}.</p>")
    return text


def _one_batch(folder: Path, results: Path, summary: dict, tick, *, overlays: bool, title: str = "") -> str:
    from ..calibration import CalibrationError, fit_inverse
    from .report_data import result_counts
    from .stats import level_means

    plt = _plt()
    rows, col = _read_results(results)
    counts = result_counts(rows, col)
    v = np.array([_f(r["velocity"]) for r in rows])
    measured = [not (r.get("error") or "").strip() and (r.get("measurable") or "yes").strip().lower() != "no"
                for r in rows]
    x = np.array([_f(r[col]) if keep else math.nan for r, keep in zip(rows, measured)])
    est = summary.get("estimator") or {"name": "maq", "unit": "px"}
    unit = est["unit"]
    label = value_name(est["name"])
    parts = [f"<h2>Batch{': ' + html.escape(title) if title else ''} — {html.escape(str(results))}</h2>",
             _counts_paragraph(counts, summary, est)]
    fits = {}
    for key, maxv in (("restricted", 0.7), ("full", None)):
        try:
            fits[key] = fit_inverse(v, x, degree=2, max_velocity=maxv)
        except CalibrationError as exc:
            parts.append(f"<p class=warn>Calibration {key}: {html.escape(str(exc))}</p>")
    ok = np.isfinite(v) & np.isfinite(x)
    means = level_means(v, x)
    lv = [m.velocity for m in means]
    # The paper's figure: the value against velocity (velocity on x), level means with error bars;
    # the fits v(value) are drawn in the same axes, their prediction bands along velocity.
    fig, ax = plt.subplots(figsize=(7, 4.5))
    ax.plot(v[ok], x[ok], "o", ms=3, alpha=0.5, color="0.55", label="images")
    if means:
        mv = np.array([m.mean for m in means])
        ax.errorbar(lv, mv, yerr=[m.sd for m in means], fmt="none", ecolor="k", elinewidth=1, capsize=5,
                    label="level mean ± 1 sd", zorder=3)
        ax.errorbar(lv, mv, yerr=[m.ci95 for m in means], fmt="s", ms=4, color="tab:red", ecolor="tab:red",
                    elinewidth=3, capsize=0, label="level mean ± 95 % CI", zorder=4)
    colours = {"restricted": "tab:blue", "full": "tab:orange"}
    for key, fit in fits.items():
        q = np.linspace(fit.maq_range[0], fit.maq_range[1], 200)
        vh = fit.predict(q)
        band = 1.96 * fit.cv_rmse if math.isfinite(fit.cv_rmse) else 0.0
        name = f"v ≤ {fit.max_velocity:g}" if fit.max_velocity is not None else "full range"
        ax.plot(vh, q, color=colours[key], label=f"fit {name} (deg 2)")
        ax.fill_betweenx(q, vh - band, vh + band, color=colours[key], alpha=0.15,
                         label=f"95 % prediction band (±{fmt(band)} m/s)")
    cut = _frame_to_data(ax, v[ok], x[ok], means)
    ax.set_xlabel("velocity [m/s]")
    ax.set_ylabel(f"{label} [{unit}]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    parts.append(plot(fig, ax, "the measured images, level means with ±1 sd (black) and ±95 % CI of the mean "
                               "(red), the calibration fits with their 95 % prediction bands "
                               "(±1.96 × LOIO RMSE, along velocity)"
                      + ("; error bars and curves that leave the data's frame are cut at its edge (the Levels "
                         "table has every figure)" if cut else "")))
    tick()
    valid_cols = [c for c in ("valid_mape", "valid_rope", "valid_maq")
                  if c in rows[0] and any(math.isfinite(_f(r[c])) for r in rows)]
    if valid_cols:
        fig, ax = plt.subplots(figsize=(7, 3.5))
        keys = np.round(v[ok], 9)
        for c in valid_cols:
            vals = np.array([_f(r[c]) for r in rows])
            ax.plot(lv, [np.nanmean(vals[ok][keys == L]) for L in lv], "o-", label=c[6:].upper())
        ax.set_xlabel("velocity [m/s]")
        ax.set_ylabel("detection rate (fraction of rows)")
        ax.set_ylim(0, 1.05)
        ax.grid(alpha=0.3)
        ax.legend()
        parts.append(plot(fig, ax, "the mean valid ratio of each stage per level"))
    tick()
    parts.append(_levels_table(rows, v, measured, means, unit))
    if fits:
        parts.append(f"<h3>Calibration (leave-one-image-out errors, m/s; over the {counts['measured']} measured "
                     f"images)</h3>" + _table(
                         ["range", "coefficients (ascending)", "R²", "RMSE", "CV-MAE", "CV-RMSE", "max", "p95",
                          "monotonic"],
                         [[k, ", ".join(fmt(c, 4) for c in f.coefficients), f.r2, f.rmse, f.cv_mae, f.cv_rmse,
                           f.max_error, f.p95_error, "yes" if f.monotonic else Raw("<b>no</b>")]
                          for k, f in fits.items()]))
        fig, axes = plt.subplots(1, len(fits), figsize=(7, 3), squeeze=False)
        for ax, (k, f) in zip(axes[0], fits.items()):
            e = (f.cv_predicted - f.cv_true)
            e = e[np.isfinite(e)]
            ax.hist(e, bins=25, color=colours[k], alpha=0.8)
            ax.set_title(f"{k}: LOIO error", fontsize=9)
            ax.set_xlabel("predicted − true [m/s]")
            ax.set_ylabel("images")
        parts.append(plot(fig, axes[0], "the leave-one-image-out velocity errors of each calibration"))
    tick()
    if overlays:
        parts.append(_overlays(folder, rows, v, ok))
    tick()
    return "\n".join(parts)


def _frame_to_data(ax, v, x, means) -> bool:
    """Axes around the images and the ±1 sd bars, so a fit that runs away outside the data (a
    non-monotonic score's parabola) cannot squash the data to a line. True when something is cut."""
    if v.size == 0:
        return False
    lo_y = min([float(x.min())] + [m.mean - m.sd for m in means if math.isfinite(m.sd)])
    hi_y = max([float(x.max())] + [m.mean + m.sd for m in means if math.isfinite(m.sd)])
    pad_x = 0.06 * max(float(v.max() - v.min()), 0.1)
    pad_y = 0.08 * max(hi_y - lo_y, abs(hi_y) * 1e-3, 1e-9)
    xlim, ylim = (float(v.min()) - pad_x, float(v.max()) + pad_x), (lo_y - pad_y, hi_y + pad_y)
    drawn_x, drawn_y = ax.get_xlim(), ax.get_ylim()
    ax.set_xlim(*xlim)
    ax.set_ylim(*ylim)
    return drawn_x[0] < xlim[0] or drawn_x[1] > xlim[1] or drawn_y[0] < ylim[0] or drawn_y[1] > ylim[1]


def _levels_table(rows, v, measured, means, unit: str) -> str:
    keys = np.round(v, 9)
    by_level = {m.velocity: m for m in means}
    body = []
    for level in np.unique(keys[np.isfinite(keys)]):
        at = np.flatnonzero(keys == level)
        refused = sum(1 for i in at if not measured[i] and not (rows[i].get("error") or "").strip())
        m = by_level.get(float(level))
        valid = [_f(rows[i].get("valid_maq")) for i in at if measured[i]]
        valid = [w for w in valid if math.isfinite(w)]
        body.append([float(level), len(at), m.n if m else 0, refused, m.mean if m else None, m.sd if m else None,
                     m.ci95 if m else None, float(np.mean(valid)) if valid else None])
    return ("<h3>Levels</h3>" + _table(
        ["v [m/s]", "images", "measured", "refused", f"mean [{unit}]", f"sd [{unit}]", f"95 % CI ± [{unit}]",
         "valid MAQ ratio"], body)
            + "<p class=note>sd: sample standard deviation of the measured images; 95 % CI: half-width of the "
              "confidence interval of the level mean (Student t, n − 1 degrees of freedom), the error bars of "
              "the figure above.</p>")


def _dataset_root(rows) -> Path | None:
    paths = [Path(r["path"]) for r in rows if r.get("path")]
    try:
        return Path(os.path.commonpath([str(p.parent) for p in paths])) if paths else None
    except ValueError:                 # relative and absolute paths mixed
        return None


def _overlays(folder: Path, rows, v, ok) -> str:
    from ..imageio import ImageReadError, read_image
    from ..overlay import render_overlay
    from ..pipeline import analyze

    if not ok.any():
        return ""
    idx = np.flatnonzero(ok)
    order = idx[np.argsort(v[idx], kind="stable")]
    picks = sorted({int(order[0]), int(order[len(order) // 2]), int(order[-1])})
    root = _dataset_root(rows)
    figs = []
    for i in picks:
        p = Path(rows[i]["path"])
        name = p.relative_to(root).as_posix() if root is not None and p.is_relative_to(root) else p.name
        if name == p.name and p.parent.name:
            name = f"{p.parent.name}/{p.name}"
        if not p.is_absolute() and not p.exists():
            p = folder / p
        try:
            img = read_image(p)
        except (ImageReadError, OSError):
            continue
        res = analyze(img)
        if res.crop_grey.size == 0:
            continue
        ov = render_overlay(res, scale=1)
        plt = _plt()
        fig, ax = plt.subplots(figsize=(4, 4.6))
        ax.imshow(ov)
        ax.set_axis_off()
        ax.set_title(f"v = {fmt(v[i])} m/s, {name}: MAQ = {fmt(res.maq)} px", fontsize=8)
        figs.append(image(png(fig), f"Pipeline overlay at the v = {fmt(v[i])} m/s level, file {name} "
                                    f"(MAQ {fmt(res.maq)} px)"))
    if not figs:
        return "<p>Sample overlays: the images listed in results.csv are not readable from here.</p>"
    return "<h3>Sample overlays</h3><div class=row>" + "".join(figs) + "</div>"


# -- robustness -------------------------------------------------------------------------------------------
def _saturated(steps, ests) -> dict:
    """``{(step index, estimator): share}`` of the m/s drifts clipped at the clean span's end.

    A study file records ``clipped_rate``; an older one does not, and there a non-zero drift
    repeated exactly at another step can only be the span's end (the calibrator clips), so it
    is marked saturated with share 1."""
    out = {}
    for n in ests:
        entries = [s["estimators"][n] for s in steps]
        if all("clipped_rate" in e for e in entries):
            out.update({(i, n): e["clipped_rate"] for i, e in enumerate(entries) if e["clipped_rate"]})
            continue
        drifts = [e.get("drift_mps") for e in entries]
        for i, d in enumerate(drifts):
            if d and math.isfinite(d) and sum(1 for o in drifts if o is not None and abs(o - d) <= 1e-12 * d) > 1:
                out[(i, n)] = 1.0
    return out


def _drift_cell(entry: dict, saturated: float | None) -> Raw:
    d = entry.get("drift_mps")
    # A clean step's drift is float noise of the calibration (1e-17 m/s): it is 0.
    text = fmt(0.0 if d is not None and abs(d) < 1e-9 else d)
    if saturated:
        text = f'<span class=sat>≥ {text}<br><small>saturated {pct(saturated)}</small></span>'
    fail = entry.get("failure_rate")
    if fail:
        text += f'<br><small class=warn>refused {pct(fail)}</small>'
    return Raw(text)


def _robustness_section(path: Path, doc: dict, tick) -> str:
    plt = _plt()
    ests = doc.get("estimators", [])
    parts = [f"<h2>Robustness: {html.escape(str(doc.get('dataset', path)))}</h2>",
             f"<p>{len(doc.get('images', []))} images, estimators {', '.join(ests)}, seed {doc.get('seed')}.</p>"]
    for ladder, block in doc.get("ladders", {}).items():
        steps = block["steps"]
        xs = np.array([s["step"] for s in steps], dtype=float)
        order = np.argsort(xs, kind="stable")
        sat = _saturated(steps, ests)
        fig, (a1, a2) = plt.subplots(1, 2, figsize=(9.5, 3.4), layout="constrained")
        for n in ests:
            d = np.array([np.nan if steps[i]["estimators"][n]["drift_mps"] is None
                          else steps[i]["estimators"][n]["drift_mps"] for i in order], dtype=float)
            fr = [steps[i]["estimators"][n]["failure_rate"] for i in order]
            line, = a1.plot(xs[order], d, "o-", label=n, ms=3)
            hit = np.array([(int(i), n) in sat for i in order])
            if hit.any():
                a1.plot(xs[order][hit], d[hit], "x", ms=8, color=line.get_color())
            a2.plot(xs[order], fr, "o-", label=n, ms=3)
        if sat:
            a1.plot([], [], "x", color="k", label="saturated (≥)")
        a1.set_ylabel("mean |drift| [m/s]")
        a1.set_yscale("symlog", linthresh=1e-3)
        a2.set_ylabel("refused share")
        a2.set_ylim(-0.02, 1.02)
        for a in (a1, a2):
            a.set_xlabel(f"{ladder} ({block['unit']})")
            a.grid(alpha=0.3)
        a1.legend(fontsize=7)
        parts.append(plot(fig, (a1, a2), "per estimator, the drift through its clean-image calibration "
                                         "(× where it saturated) and the share of refused realisations"))
        header = ["step"] + (["σ̂", "MSE", "PSNR [dB]", "SNR [dB]"] if ladder == "noise" else []) + \
            [f"{n} drift [m/s]" for n in ests]
        body = []
        for i in order:
            s = steps[i]
            m = s.get("metrics", {})
            body.append([s["step"]] + ([m.get("sigma_measured"), m.get("mse"), m.get("psnr_db"), m.get("snr_db")]
                                       if ladder == "noise" else [])
                        + [_drift_cell(s["estimators"][n], sat.get((int(i), n))) for n in ests])
        parts.append(_table(header, body))
        if sat:
            parts.append("<p class=note>≥ … saturated: in that share of the measured realisations the value left "
                         "the span of the clean images, so its velocity was clipped to the calibration's end; the "
                         "drift shown is a lower bound, not the drift (the estimator's reading had left its "
                         "calibrated range).</p>")
        if ladder == "noise" and "maq" in ests:
            fig, ax = plt.subplots(figsize=(6, 3))
            for st in ("mape", "rope", "maq"):
                ax.plot(xs[order], [steps[i]["estimators"]["maq"].get("valid", {}).get(st, np.nan)
                                    for i in order], "o-", label=st.upper(), ms=3)
            ax.set_xlabel("noise σ_n")
            ax.set_ylabel("valid ratio η")
            ax.grid(alpha=0.3)
            ax.legend()
            parts.append(plot(fig, ax, "MAQ's per-stage valid ratios along the noise ladder (spec §4.4)"))
        tick()
    st = doc.get("stage_statistics")
    if st:
        rows = []
        for lvl in st["levels"]:
            for r in lvl["stages"]:
                rows.append([lvl["velocity_mps"], r["stage"], r["bias"], r["variance"], r["valid"], r["cv"],
                             r["rmse"], r["score"]])
        for r in st["pooled"]:
            rows.append(["pooled", r["stage"], r["bias"], r["variance"], r["valid"], r["cv"], r["rmse"], r["score"]])
        parts.append("<h3>Stage statistics (spec §4.1)</h3><p class=note>The three “biases” are different "
                     "quantities (a lag, a column index, a displacement): S compares incommensurable numbers.</p>"
                     + _table(["v [m/s]", "stage", "bias b̄", "variance σ̄²", "valid V̄", "CV", "RMSE", "S"], rows))
    cnr = doc.get("cnr")
    if cnr:
        parts.append(_cnr_block(cnr))
    tick()
    return "\n".join(parts)


def _cnr_block(cnr: list[dict]) -> str:
    loss = [c["loss_pct"] for c in cnr if c.get("loss_pct") is not None and math.isfinite(c["loss_pct"])]
    out = (f"<h3>CNR quality loss ({html.escape(cnr[0]['before'])} → {html.escape(cnr[0]['after'])})</h3>"
           + _table(["v [m/s]", "CNR before", "CNR after", "loss [%]"],
                    [[c["velocity"], c["cnr_before"], c["cnr_after"], c["loss_pct"]] for c in cnr]))
    if loss:
        lo, hi = PAPER_CNR_LOSS_PCT
        inside = sum(1 for x in loss if lo <= x <= hi)
        verdict = ("within" if inside == len(loss) else
                   "outside" if inside == 0 else f"partly within ({inside} of {len(loss)} images)")
        out += (f"<p>Mean loss {fmt(float(np.mean(loss)))} % (range {fmt(min(loss))} … {fmt(max(loss))} %): "
                f"<b>{verdict}</b> the paper's {fmt(lo)}–{fmt(hi)} %. The paper never says which images are "
                f"“before” and “after” (docs/evaluation.md §3). Inverting the grey crop leaves its CNR "
                f"unchanged, so rgb → inverted compares pooling the three colour channels with weighting them "
                f"into grey: a neutral grey crop loses 0 %, a coloured one anything from a few % gained to a few "
                f"% lost.</p>")
    return out


# -- sensitivity ------------------------------------------------------------------------------------------
def _variant_values(r: dict, doc: dict) -> str:
    values = r.get("values")
    if values is None:                  # an older study file: rebuild them from the baseline options
        base = ((doc.get("pipeline") or {}).get("options") or {})
        names = doc.get("parameters", {})
        values = {names[p]: base[names[p]] * f for p, f in r.get("change", {}).items()
                  if p in names and isinstance(base.get(names[p]), (int, float))}
    return ", ".join(f"{k} = {fmt(float(x), 6)}" for k, x in values.items())


def _sensitivity_section(path: Path, doc: dict, tick) -> str:
    plt = _plt()
    variants = doc.get("variants", [])
    base = next((r for r in variants if r["label"] == "baseline"), None)
    parts = [f"<h2>Sensitivity: {html.escape(str(doc.get('dataset', path)))}</h2>",
             f"<p>{doc.get('n_images')} images; parameters "
             f"{', '.join(f'{k} = {v}' for k, v in doc.get('parameters', {}).items())}.</p>"]
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(9.5, 3.4), layout="constrained")
    for p in doc.get("parameters", {}):
        pts = sorted([(1.0, base)] + [(r["change"][p], r) for r in variants
                                      if list(r.get("change", {})) == [p] and "skipped" not in r],
                     key=lambda t: t[0]) if base else []
        if not pts:
            continue
        f = [t[0] for t in pts]
        a1.plot(f, [t[1]["valid"]["maq"] for t in pts], "o-", label=p, ms=3)
        a2.plot(f, [np.nan if t[1]["calibration_rmse_mps"] is None else t[1]["calibration_rmse_mps"] for t in pts],
                "o-", label=p, ms=3)
    a1.set_ylabel("valid MAQ ratio")
    a2.set_ylabel("calibration RMSE (v ≤ 0.7) [m/s]")
    for a in (a1, a2):
        a.set_xlabel("scale factor")
        a.grid(alpha=0.3)
    a1.legend(fontsize=7)
    parts.append(plot(fig, (a1, a2), "each parameter scaled alone (1 = the baseline)"))
    header = ["variant", "values", "valid MAPE", "valid ROPE", "valid MAQ", "MAQ sd [px]", "MAQ CV", "RMSE [m/s]",
              "CV-MAE [m/s]"]
    rows = []
    for r in variants:
        label, values = html.escape(r["label"]), html.escape(_variant_values(r, doc))
        if "skipped" in r:
            # One cell across the measured columns: a skipped variant has no figures, and its
            # reason must not sit under a number's heading.
            rows.append(Raw(f"<tr class=skipped><td>{label}</td><td>{values}</td><td colspan={len(header) - 2}>"
                            f"not run: {html.escape(round_text(r['skipped']))}</td></tr>"))
            continue
        v = r["valid"]
        rows.append([Raw(label), Raw(values), v["mape"], v["rope"], v["maq"], r["maq_sd_px"], r["maq_cv"],
                     r["calibration_rmse_mps"], r["calibration_cv_mae_mps"]])
    parts.append(_table(header, rows))
    tick()
    return "\n".join(parts)


# -- accuracy ---------------------------------------------------------------------------------------------
def _accuracy_cell(cells: list[dict]) -> Raw:
    """Mean LOIO RMSE over seeds, with the share of frames the estimator refused beside it."""
    rmse = [c["cv_rmse_mps"] for c in cells if c.get("cv_rmse_mps") is not None]
    text = fmt(float(np.mean(rmse))) if rmse else "–"
    total = sum(c.get("n_images") or 0 for c in cells)
    kept = sum(c.get("n_measurable") or 0 for c in cells)
    if total and kept < total:
        text += f'<br><small class=warn>on {kept} of {total}: {pct(1 - kept / total)} refused</small>'
    return Raw(text)


def _accuracy_section(path: Path, doc: dict, tick) -> str:
    plt = _plt()
    rows = doc.get("rows", [])
    target = doc.get("target_mps")
    floor = doc.get("jitter_floor_mps")
    settings = list(doc.get("settings", {}))
    ests = list(dict.fromkeys(r["estimator"] for r in rows))
    seeds = sorted({r["seed"] for r in rows})
    cell = {(r["setting"], r["seed"], r["estimator"]): r for r in rows}
    parts = ["<h2>Estimator accuracy on simulated sweeps</h2>",
             f"<p>LOIO calibration RMSE, degree {doc.get('degree', 2)}, 0.0–1.0 m/s, {doc.get('per_level')} images "
             f"per level, labelled with the nominal level (speed jitter ±0.01 m/s: floor {fmt(floor)} m/s). "
             f"Target for blur-length: ≤ {fmt(target)} m/s.</p>"]
    if "blur-length" in ests:
        body = []
        for s in settings:
            vals = [cell.get((s, sd, "blur-length"), {}).get("cv_rmse_mps") for sd in seeds]
            worst = max((x for x in vals if x is not None), default=None)
            verdict = "–" if worst is None else ("meets" if worst <= target else Raw("<b>misses</b>"))
            body.append([f"{s}: {doc['settings'][s]}"] + vals + [verdict])
        parts.append("<h3>blur-length, seeds × settings</h3>"
                     + _table(["setting"] + [f"seed {sd}" for sd in seeds] + ["target"], body))
        fig, ax = plt.subplots(figsize=(8, 3.4))
        width = 0.8 / max(len(seeds), 1)
        for j, sd in enumerate(seeds):
            ax.bar(np.arange(len(settings)) + j * width,
                   [cell.get((s, sd, "blur-length"), {}).get("cv_rmse_mps") or np.nan for s in settings],
                   width, label=f"seed {sd}")
        ax.axhline(target, color="r", lw=1, label="target")
        ax.axhline(floor, color="k", lw=1, ls="--", label="speed-jitter floor")
        ax.set_xticks(np.arange(len(settings)) + 0.4 - width / 2, settings, rotation=20, fontsize=8)
        ax.set_xlabel("setting (bars: seeds)")
        ax.set_ylabel("LOIO RMSE [m/s]")
        ax.legend(fontsize=7)
        parts.append(plot(fig, ax, "blur-length's calibration error per setting and seed, with the target "
                                   "and the speed-jitter floor"))
    body = [[s] + [_accuracy_cell([cell[(s, sd, e)] for sd in seeds if (s, sd, e) in cell]) for e in ests]
            for s in settings]
    parts.append("<h3>Estimator comparison (mean LOIO RMSE over seeds, m/s, over the frames each measured)</h3>"
                 + _table(["setting"] + ests, body))
    tick()
    return "\n".join(parts)


_CSS = """body{font-family:sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222;line-height:1.4}
table{border-collapse:collapse;margin:.6em 0;font-size:12px}td,th{border:1px solid #ccc;padding:2px 6px;text-align:right}
th{background:#f0f0f0}td:first-child{text-align:left}tr.skipped td{color:#777;text-align:left}
figure{margin:.8em 0;max-width:100%}img{max-width:100%;height:auto}
figcaption{font-size:12px;color:#555}.row{display:flex;gap:8px;flex-wrap:wrap}.row figure{flex:1 1 300px;min-width:0}
.warn{color:#a40}.sat{color:#70a}.note{font-size:12px;color:#555}
h1,h2,h3,p,li,figcaption,code{overflow-wrap:anywhere}td,th{overflow-wrap:break-word}
h2{border-bottom:2px solid #ddd;padding-bottom:4px;margin-top:2em}code{background:#f4f4f4}"""


def report_steps(inputs: dict) -> int:
    """Progress steps of :func:`build_report` for these inputs."""
    steps = sum({"batch": 4, "robustness": 1, "sensitivity": 1, "accuracy": 1}[k] for k in inputs)
    if "batch" in inputs:
        try:
            per = json.loads((Path(inputs["batch"]) / "summary.json").read_text(encoding="utf-8")).get("estimators")
        except (OSError, json.JSONDecodeError):
            per = None
        steps += 4 * (len(per) - 1) if per else 0
    return steps + (len(_ladders(inputs)) if "robustness" in inputs else 0)


def _ladders(inputs) -> list:
    try:
        return list(json.loads(Path(inputs["robustness"]).read_text(encoding="utf-8")).get("ladders", {}))
    except (OSError, json.JSONDecodeError):
        return []


def build_report(source, out=None, *, title: str | None = None,
                 progress: Callable[[], object] | None = None) -> Path:
    """Write the HTML report of ``source`` (a folder or a study file) and return its path.

    ``out`` defaults to ``<folder>/report.html``.
    """
    from .report_data import read_study

    tick = progress or (lambda: None)
    inputs = find_inputs(source)
    src = Path(source)
    folder = src if src.is_dir() else src.parent
    sections = []
    if "accuracy" in inputs:
        sections.append(_accuracy_section(inputs["accuracy"], _study(inputs["accuracy"], read_study), tick))
    if "batch" in inputs:
        sections.append(_batch_section(inputs["batch"], tick))
    if "robustness" in inputs:
        sections.append(_robustness_section(inputs["robustness"], _study(inputs["robustness"], read_study), tick))
    if "sensitivity" in inputs:
        sections.append(_sensitivity_section(inputs["sensitivity"], _study(inputs["sensitivity"], read_study), tick))
    from .. import __version__

    heading = html.escape(title or f"blurmeter report: {folder}")
    page = (f"<!DOCTYPE html><html lang=en><head><meta charset=utf-8><title>{heading}</title>"
            f"<style>{_CSS}</style></head><body><h1>{heading}</h1>"
            f"<p class=note>blurmeter {__version__}. Figures: matplotlib; every figure and table is embedded in "
            f"this file.</p>{''.join(sections)}</body></html>\n")
    target = Path(out) if out is not None else folder / "report.html"
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.with_name(f".{target.name}.tmp")
    tmp.write_text(page, encoding="utf-8")
    tmp.replace(target)
    return target


def _study(path, read_study) -> dict:
    try:
        return read_study(path)
    except ValueError as exc:
        raise ReportError(str(exc)) from None
