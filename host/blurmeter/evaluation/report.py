"""One self-contained HTML page from a study folder: figures (matplotlib Agg, base64 PNG) and tables.

:func:`build_report` looks in a folder (or at one file) for what the project's
commands write and draws each:

* a batch (``summary.json`` + ``results.csv``): value vs velocity with the
  calibration curves and 95 % prediction bands, per-stage detection rates, the
  level table, the calibration table, the LOIO error distribution and sample
  overlays of the pipeline (when the images are still where the CSV says);
* ``robustness.json``: drift and failure rate along every ladder per
  estimator, the valid ratios along the noise ladder, the paper's stage
  statistics (spec §4.1) and the CNR quality loss;
* ``sensitivity.json``: validity and calibration error against each
  parameter's scale factor, and the table of every variant;
* ``accuracy.json``: the blur-length accuracy table (seeds × settings) against
  the target and the estimator comparison.

The page has no external reference (no scripts, fonts or links to load), so it
opens offline in any browser.
"""

from __future__ import annotations

import base64
import csv
import html
import io
import json
import math
from pathlib import Path
from typing import Callable

import numpy as np

__all__ = ["build_report", "ReportError", "find_inputs"]


class ReportError(ValueError):
    """Nothing to report in the folder, or an input file is malformed."""


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _png(fig) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    _plt().close(fig)
    return base64.b64encode(buf.getvalue()).decode("ascii")


def _img(b64: str, alt: str) -> str:
    return f'<figure><img alt="{html.escape(alt)}" src="data:image/png;base64,{b64}"><figcaption>{html.escape(alt)}</figcaption></figure>'


def _num(x, fmt=".4g") -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "–"
    if isinstance(x, (int, float)):
        return format(x, fmt)
    return html.escape(str(x))


def _table(header: list[str], rows: list[list], cls: str = "") -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{c if isinstance(c, str) else _num(c)}</td>" for c in r) + "</tr>"
                   for r in rows)
    return f'<table class="{cls}"><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>'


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
    with open(path, newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        raise ReportError(f"{path} has no rows")
    value_col = "value" if "value" in rows[0] else "maq"
    if value_col not in rows[0] or "velocity" not in rows[0]:
        raise ReportError(f"{path} has no velocity and maq/value columns")
    return rows, value_col


def _f(text) -> float:
    try:
        return float(text)
    except (TypeError, ValueError):
        return math.nan


def _batch_section(folder: Path, tick) -> str:
    try:
        summary = json.loads((folder / "summary.json").read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise ReportError(f"cannot read {folder / 'summary.json'}: {exc}") from None
    per = summary.get("estimators")
    if not per:
        return _one_batch(folder, folder / "results.csv", summary, tick, overlays=True)
    # --estimator all: a comparison table, then one section per estimator.
    rows = []
    for name, part in per.items():
        cal = part.get("calibration") or {}
        full, restricted = cal.get("full") or {}, cal.get("restricted") or {}
        rows.append([name, (part.get("estimator") or {}).get("unit", ""), full.get("cv_rmse"), full.get("cv_mae"),
                     full.get("max_error"), restricted.get("cv_rmse"), part.get("not_measurable")])
    parts = ["<h2>Estimator comparison on this batch</h2>" + _table(
        ["estimator", "unit", "LOIO RMSE full [m/s]", "CV-MAE full", "max err full", "LOIO RMSE v ≤ 0.7",
         "not measurable"], rows)]
    for name, part in per.items():
        path = folder / f"results-{name}.csv"
        if path.is_file():
            parts.append(_one_batch(folder, path, part, tick, overlays=(name == "maq"), title=name))
    return "\n".join(parts)


def _one_batch(folder: Path, results: Path, summary: dict, tick, *, overlays: bool, title: str = "") -> str:
    from ..calibration import CalibrationError, fit_inverse

    plt = _plt()
    rows, col = _read_results(results)
    v = np.array([_f(r["velocity"]) for r in rows])
    x = np.array([_f(r[col]) if (r.get("measurable") or "yes") != "no" else math.nan for r in rows])
    est = summary.get("estimator") or {"name": "maq", "unit": "px"}
    unit = est["unit"]
    col = est["name"] if est["name"] != "maq" else "MAQ"
    parts = [f"<h2>Batch{': ' + html.escape(title) if title else ''} — {html.escape(str(results))}</h2>",
             f"<p>{summary.get('images', len(rows))} images, {summary.get('failed', 0)} failed, "
             f"{summary.get('no_maq', 0)} without a value, {summary.get('not_measurable', 0)} not measurable "
             f"(left out of the fits). Estimator <code>{html.escape(est['name'])}</code> ({html.escape(unit)}).</p>"]
    fits = {}
    for key, maxv in (("restricted", 0.7), ("full", None)):
        try:
            fits[key] = fit_inverse(v, x, degree=2, max_velocity=maxv)
        except CalibrationError as exc:
            parts.append(f"<p class=warn>Calibration {key}: {html.escape(str(exc))}</p>")
    fig, ax = plt.subplots(figsize=(7, 4.5))
    ok = np.isfinite(v) & np.isfinite(x)
    ax.plot(x[ok], v[ok], "o", ms=3, alpha=0.5, color="0.4", label="images")
    lv = sorted(set(np.round(v[ok], 9)))
    means = [np.mean(x[ok][np.round(v[ok], 9) == L]) for L in lv]
    ax.plot(means, lv, "s", color="k", label="level means")
    colours = {"restricted": "tab:blue", "full": "tab:orange"}
    for key, fit in fits.items():
        q = np.linspace(fit.maq_range[0], fit.maq_range[1], 200)
        vh = fit.predict(q)
        band = 1.96 * fit.cv_rmse if math.isfinite(fit.cv_rmse) else 0.0
        name = f"v ≤ {fit.max_velocity:g}" if fit.max_velocity is not None else "full range"
        ax.plot(q, vh, color=colours[key], label=f"fit {name} (deg 2)")
        ax.fill_between(q, vh - band, vh + band, color=colours[key], alpha=0.15,
                        label=f"95 % prediction band (±1.96 LOIO RMSE = ±{band:.3f} m/s)")
    ax.set_xlabel(f"{col} [{unit}]")
    ax.set_ylabel("velocity [m/s]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    parts.append(_img(_png(fig), "Value against velocity with the calibration curves and prediction bands"))
    tick()
    valid_cols = [c for c in ("valid_mape", "valid_rope", "valid_maq")
                  if c in rows[0] and any(math.isfinite(_f(r[c])) for r in rows)]
    if valid_cols:
        fig, ax = plt.subplots(figsize=(7, 3.5))
        for c in valid_cols:
            vals = np.array([_f(r[c]) for r in rows])
            ax.plot(lv, [np.nanmean(vals[ok][np.round(v[ok], 9) == L]) for L in lv], "o-", label=c[6:].upper())
        ax.set_xlabel("velocity [m/s]")
        ax.set_ylabel("detection rate (fraction of rows)")
        ax.set_ylim(0, 1.05)
        ax.grid(alpha=0.3)
        ax.legend()
        parts.append(_img(_png(fig), "Per-stage detection rates (mean valid ratio per level)"))
    tick()
    levels = summary.get("levels", [])
    parts.append("<h3>Levels</h3>" + _table(
        ["v [m/s]", "n", f"mean [{unit}]", f"sd [{unit}]", "valid"],
        [[lvl.get("velocity"), lvl.get("n"), lvl.get("maq_mean"), lvl.get("maq_sd"), lvl.get("valid")] for lvl in levels]))
    if fits:
        parts.append("<h3>Calibration (leave-one-image-out errors, m/s)</h3>" + _table(
            ["range", "coefficients (ascending)", "R²", "RMSE", "CV-MAE", "CV-RMSE", "max", "p95", "monotonic"],
            [[k, ", ".join(f"{c:.6g}" for c in f.coefficients), f.r2, f.rmse, f.cv_mae, f.cv_rmse, f.max_error,
              f.p95_error, "yes" if f.monotonic else "<b>no</b>"] for k, f in fits.items()]))
        fig, axes = plt.subplots(1, len(fits), figsize=(7, 3), squeeze=False)
        for ax, (k, f) in zip(axes[0], fits.items()):
            e = (f.cv_predicted - f.cv_true)
            e = e[np.isfinite(e)]
            ax.hist(e, bins=25, color=colours[k], alpha=0.8)
            ax.set_title(f"{k}: LOIO error", fontsize=9)
            ax.set_xlabel("predicted − true [m/s]")
        parts.append(_img(_png(fig), "Distribution of the leave-one-image-out velocity errors"))
    tick()
    if overlays:
        parts.append(_overlays(folder, rows, v, ok))
    tick()
    return "\n".join(parts)


def _overlays(folder: Path, rows, v, ok) -> str:
    from ..imageio import ImageReadError, read_image
    from ..overlay import render_overlay
    from ..pipeline import analyze

    if not ok.any():
        return ""
    idx = np.flatnonzero(ok)
    order = idx[np.argsort(v[idx])]
    picks = sorted({int(order[0]), int(order[len(order) // 2]), int(order[-1])})
    figs = []
    for i in picks:
        p = Path(rows[i]["path"])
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
        buf = io.BytesIO()
        plt = _plt()
        fig, ax = plt.subplots(figsize=(4, 4.6))
        ax.imshow(ov)
        ax.set_axis_off()
        ax.set_title(f"{p.name}: v = {v[i]:g} m/s, MAQ = {res.maq:.1f} px", fontsize=8)
        figs.append(_img(_png(fig), f"Pipeline overlay of {p.name}"))
    if not figs:
        return "<p>Sample overlays: the images listed in results.csv are not readable from here.</p>"
    return "<h3>Sample overlays</h3><div class=row>" + "".join(figs) + "</div>"


# -- robustness -------------------------------------------------------------------------------------------
def _robustness_section(path: Path, doc: dict, tick) -> str:
    plt = _plt()
    ests = doc.get("estimators", [])
    parts = [f"<h2>Robustness: {html.escape(str(doc.get('dataset', path)))}</h2>",
             f"<p>{len(doc.get('images', []))} images, estimators {', '.join(ests)}, seed {doc.get('seed')}.</p>"]
    for ladder, block in doc.get("ladders", {}).items():
        steps = block["steps"]
        xs = [s["step"] for s in steps]
        order = np.argsort(xs)
        fig, (a1, a2) = plt.subplots(1, 2, figsize=(9.5, 3.4), layout="constrained")
        for n in ests:
            d = [steps[i]["estimators"][n]["drift_mps"] for i in order]
            fr = [steps[i]["estimators"][n]["failure_rate"] for i in order]
            a1.plot(np.array(xs)[order], [np.nan if x is None else x for x in d], "o-", label=n, ms=3)
            a2.plot(np.array(xs)[order], fr, "o-", label=n, ms=3)
        a1.set_ylabel("mean |drift| [m/s]")
        a1.set_yscale("symlog", linthresh=1e-3)
        a2.set_ylabel("failure rate")
        a2.set_ylim(-0.02, 1.02)
        for a in (a1, a2):
            a.set_xlabel(f"{ladder} ({block['unit']})")
            a.grid(alpha=0.3)
        a1.legend(fontsize=7)
        parts.append(_img(_png(fig), f"{ladder} ladder: drift (through each estimator's clean calibration) and failure rate"))
        header = ["step"] + (["σ̂", "MSE", "PSNR dB", "SNR dB"] if ladder == "noise" else []) + \
            [f"{n} drift [m/s]" for n in ests] + [f"{n} fail" for n in ests]
        body = []
        for i in order:
            s = steps[i]
            m = s.get("metrics", {})
            body.append([s["step"]] + ([m.get("sigma_measured"), m.get("mse"), m.get("psnr_db"), m.get("snr_db")]
                                       if ladder == "noise" else [])
                        + [s["estimators"][n]["drift_mps"] for n in ests]
                        + [f"{s['estimators'][n]['failure_rate']:.0%}" for n in ests])
        parts.append(_table(header, body))
        if ladder == "noise" and "maq" in ests:
            fig, ax = plt.subplots(figsize=(6, 3))
            for st in ("mape", "rope", "maq"):
                ax.plot(np.array(xs)[order], [steps[i]["estimators"]["maq"].get("valid", {}).get(st, np.nan)
                                              for i in order], "o-", label=st.upper(), ms=3)
            ax.set_xlabel("noise σ_n")
            ax.set_ylabel("valid ratio η")
            ax.grid(alpha=0.3)
            ax.legend()
            parts.append(_img(_png(fig), "Per-stage valid ratios along the noise ladder (spec §4.4)"))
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
        loss = [c["loss_pct"] for c in cnr if c.get("loss_pct") is not None]
        parts.append(f"<h3>CNR quality loss ({html.escape(cnr[0]['before'])} → {html.escape(cnr[0]['after'])})</h3>"
                     + _table(["v [m/s]", "CNR before", "CNR after", "loss %"],
                              [[c["velocity"], c["cnr_before"], c["cnr_after"], c["loss_pct"]] for c in cnr])
                     + (f"<p>Mean loss {np.mean(loss):.2f} % (range {min(loss):.2f} … {max(loss):.2f} %).</p>" if loss else ""))
    tick()
    return "\n".join(parts)


# -- sensitivity ------------------------------------------------------------------------------------------
def _sensitivity_section(path: Path, doc: dict, tick) -> str:
    plt = _plt()
    variants = doc.get("variants", [])
    base = next((r for r in variants if r["label"] == "baseline"), None)
    parts = [f"<h2>Sensitivity: {html.escape(str(doc.get('dataset', path)))}</h2>",
             f"<p>{doc.get('n_images')} images; parameters {', '.join(f'{k} = {v}' for k, v in doc.get('parameters', {}).items())}.</p>"]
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
    parts.append(_img(_png(fig), "Validity and restricted-range calibration error against each parameter's scale"))
    rows = []
    for r in variants:
        if "skipped" in r:
            rows.append([r["label"], "skipped", html.escape(r["skipped"]), "", "", "", "", ""])
            continue
        v = r["valid"]
        rows.append([r["label"], v["mape"], v["rope"], v["maq"], r["maq_sd_px"], r["maq_cv"],
                     r["calibration_rmse_mps"], r["calibration_cv_mae_mps"]])
    parts.append(_table(["variant", "valid MAPE", "ROPE", "MAQ", "MAQ sd [px]", "MAQ CV", "RMSE [m/s]",
                         "CV-MAE [m/s]"], rows))
    tick()
    return "\n".join(parts)


# -- accuracy ---------------------------------------------------------------------------------------------
def _accuracy_section(path: Path, doc: dict, tick) -> str:
    plt = _plt()
    rows = doc.get("rows", [])
    target = doc.get("target_mps")
    floor = doc.get("jitter_floor_mps")
    settings = list(doc.get("settings", {}))
    ests = list(dict.fromkeys(r["estimator"] for r in rows))
    seeds = sorted({r["seed"] for r in rows})
    cell = {(r["setting"], r["seed"], r["estimator"]): r for r in rows}
    parts = [f"<h2>Estimator accuracy on simulated sweeps</h2>",
             f"<p>LOIO calibration RMSE, degree {doc.get('degree', 2)}, 0.0–1.0 m/s, {doc.get('per_level')} images "
             f"per level, labelled with the nominal level (speed jitter ±0.01 m/s: floor {_num(floor)} m/s). "
             f"Target for blur-length: ≤ {_num(target)} m/s.</p>"]
    if "blur-length" in ests:
        body = []
        for s in settings:
            vals = [cell.get((s, sd, "blur-length"), {}).get("cv_rmse_mps") for sd in seeds]
            worst = max((x for x in vals if x is not None), default=None)
            verdict = "–" if worst is None else ("meets" if worst <= target else "<b>misses</b>")
            body.append([f"{s}: {html.escape(doc['settings'][s])}"] + vals + [verdict])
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
        ax.set_ylabel("LOIO RMSE [m/s]")
        ax.legend(fontsize=7)
        parts.append(_img(_png(fig), "blur-length LOIO calibration RMSE per setting and seed"))
    body = []
    for s in settings:
        body.append([s] + [np.mean([cell[(s, sd, e)]["cv_rmse_mps"] for sd in seeds
                                    if (s, sd, e) in cell and cell[(s, sd, e)]["cv_rmse_mps"] is not None] or [np.nan])
                           for e in ests])
    parts.append("<h3>Estimator comparison (mean LOIO RMSE over seeds, m/s)</h3>" + _table(["setting"] + ests, body))
    tick()
    return "\n".join(parts)


_CSS = """body{font-family:sans-serif;max-width:1100px;margin:2em auto;color:#222;line-height:1.4}
table{border-collapse:collapse;margin:.6em 0;font-size:12px}td,th{border:1px solid #ccc;padding:2px 6px;text-align:right}
th{background:#f0f0f0}td:first-child{text-align:left}figure{margin:.8em 0}img{max-width:100%}
figcaption{font-size:12px;color:#555}.row{display:flex;gap:8px;flex-wrap:wrap}.warn{color:#a40}.note{font-size:12px;color:#555}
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
