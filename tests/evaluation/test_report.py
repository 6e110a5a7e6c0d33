"""The HTML report's numbers against values computed by hand (tests/evaluation/conftest.py builds
the inputs): error bars, captions, rounding, overlays, saturation, refusals, the CNR verdict."""

from __future__ import annotations

import html
import math
import re

import numpy as np
import pytest
from scipy.special import stdtrit

from blurmeter.evaluation import robustness_study, variants
from blurmeter.evaluation._images import StudyImage
from blurmeter.evaluation._report_html import fmt
from blurmeter.evaluation.report import _robustness_section
from blurmeter.evaluation.report_data import read_results, result_counts
from blurmeter.evaluation.stats import level_means
from blurmeter.pipeline import resolve_options
from blurmeter.sim import render_frame

from .conftest import CEPSTRUM, MAQ


def _text(cell: str) -> str:
    return " ".join(html.unescape(re.sub(r"<[^>]+>", " ", cell)).split())


def _rows(page: str, section: str) -> list[list[str]]:
    """Cell texts of the first table after the heading that contains ``section``."""
    start = page.index(section)
    body = page[start:page.index("</table>", start)]
    rows = [[_text(c) for c in re.findall(r"<td[^>]*>(.*?)</td>", tr)] for tr in re.findall(r"<tr[^>]*>(.*?)</tr>", body)]
    return [r for r in rows if r]


def _maq_section(page: str) -> str:
    return page[page.index("Batch: maq"):page.index("Batch: cepstrum")]


def test_level_means_by_hand():
    v = [0.0, 0.0, 0.0, 0.5, 0.5, 1.0, math.nan]
    x = [1.0, 2.0, 3.0, 10.0, math.nan, 7.0, 4.0]
    got = level_means(v, x)
    assert [m.velocity for m in got] == [0.0, 0.5, 1.0] and [m.n for m in got] == [3, 1, 1]
    assert got[0].mean == 2.0 and got[0].sd == pytest.approx(1.0)
    assert got[0].ci95 == pytest.approx(4.302652729911275 / math.sqrt(3))      # t(0.975, 2) · sd / √n
    assert math.isnan(got[1].sd) and math.isnan(got[1].ci95) and got[1].mean == 10.0


def test_levels_table_has_the_means_sd_and_95ci_of_the_measured_images(report_page):
    _, page = report_page
    rows = _rows(_maq_section(page), "<h3>Levels")
    assert len(rows) == 3
    for row, (v, values) in zip(rows, MAQ.items()):
        q = np.array(values)
        sd = q.std(ddof=1)
        ci = stdtrit(q.size - 1, 0.975) * sd / math.sqrt(q.size)
        # v, images, measured, refused, mean, sd, 95 % CI half-width: the refused 90 px frame of
        # 1.0 m/s counts as an image, not in the mean.
        assert row[:7] == [fmt(v), str(q.size + (v == 1.0)), str(q.size), str(int(v == 1.0)), fmt(q.mean()),
                           fmt(sd), fmt(ci)]


def test_every_caption_names_the_axes_as_drawn(report_page):
    _, page = report_page
    figures = re.findall(r"<figure([^>]*)>.*?<figcaption>(.*?)</figcaption>", page)
    with_axes = [(dict(re.findall(r'data-(x|y)="([^"]*)"', a)), html.unescape(c)) for a, c in figures if "data-x" in a]
    overlays = [html.unescape(c) for a, c in figures if "data-x" not in a]
    assert len(with_axes) >= 8 and len(overlays) == 3
    for axes, caption in with_axes:
        assert caption.startswith(f"{html.unescape(axes['y'])} against {html.unescape(axes['x'])}: ")
    # The paper's figure: the value against velocity, velocity on the horizontal axis.
    main = [(a, c) for a, c in with_axes if c.startswith("MAQ [px] against")]
    assert main and main[0][0]["x"] == "velocity [m/s]"
    assert "±1 sd" in main[0][1] and "95 % CI" in main[0][1]


def test_numbers_are_rounded_for_people(report_page):
    _, page = report_page
    cells = [html.unescape(re.sub(r"<[^>]+>", " ", c)) for c in re.findall(r"<td[^>]*>(.*?)</td>", page)]
    long = [c for c in cells for n in re.findall(r"\d+\.\d+", c) if len(n.replace(".", "").lstrip("0")) > 4]
    assert not long, long[:5]
    assert not [c for c in cells if re.search(r"\de[+-]\d", c)]
    assert "1.2000000000000002" not in page and "0.30000000000000004" not in page


def test_sensitivity_skipped_variant_is_one_row_cell_not_a_rope_figure(report_page):
    _, page = report_page
    rows = _rows(page, "<h2>Sensitivity")
    skipped = [r for r in rows if r[0] == "tau x1.5"]
    assert skipped == [["tau x1.5", "rope_tau = 1.2",
                        "not run: option 'rope_tau' must be >= 0.0 and <= 1.0, got 1.2"]]
    assert re.search(r"<tr class=skipped><td>tau x1.5</td><td>rope_tau = 1.2</td><td colspan=7>", page)
    ran = next(r for r in rows if r[0] == "tau x0.5")
    index = [label for label, _, _ in variants(resolve_options("reference"))].index("tau x0.5")
    assert ran[1] == "rope_tau = 0.4" and ran[2:5] == ["1", "0.958", fmt(0.30000000000000004 + 0.001 * index)]


def test_sensitivity_variant_values_are_the_rounded_products():
    opts = resolve_options("reference")
    by_label = {label: why for label, _, why in variants(opts)}
    assert by_label["tau x1.5"] == "option 'rope_tau' must be >= 0.0 and <= 1.0, got 1.2"
    assert by_label["alpha x1.1"].ema_alpha == float(f"{opts.ema_alpha * 1.1:.12g}")


def test_overlay_captions_name_the_level_and_the_file(report_page):
    _, page = report_page
    captions = [html.unescape(c) for c in re.findall(r"<figcaption>(Pipeline overlay[^<]*)</figcaption>", page)]
    assert len(captions) == 3
    for caption, v in zip(captions, MAQ):
        assert re.match(rf"Pipeline overlay at the v = {fmt(v)} m/s level, file {v:.1f}/\S+\.\w+ \(MAQ [\d.]+ px\)$",
                        caption), caption


def test_refusals_are_counted_from_the_results_and_shown_next_to_every_error(report_page, report_inputs):
    _, page = report_page
    counts = result_counts(*read_results(report_inputs / "results-cepstrum.csv"))
    refused = sum(x is None for values in CEPSTRUM.values() for x in values)
    assert (counts["refused"], counts["measured"], counts["total"]) == (refused, 9, 20) == (11, 9, 20)
    assert counts["refused_rate"] == pytest.approx(0.55)
    # Reasons differing only in their numbers are one reason.
    assert len(counts["reasons"]) == 1 and counts["reasons"][0][1] == 11
    rows = {r[0]: r for r in _rows(page, "Estimator comparison on this batch")}
    assert rows["cepstrum"][2] == "11 of 20 (55 %)" and rows["cepstrum"][3] == "0.031"
    assert rows["cepstrum"][-1] == "on the 9 frames it measured; 11 left out"
    assert rows["maq"][2] == "1 of 10 (10 %)" and rows["maq"][-1] == "on the 9 frames it measured; 1 left out"
    cep = page[page.index("Batch: cepstrum"):page.index("<h2>Robustness")]
    assert "9 measured, <b>11 refused</b> (55 % of the analysed" in cep
    # The accuracy comparison says which share each estimator's RMSE leaves out.
    acc = {r[0]: r for r in _rows(page, "Estimator comparison (mean LOIO RMSE")}
    assert acc["default"][3] == "0.147 on 147 of 330: 55 % refused"
    assert acc["default"][1] == "0.0063"


def test_robustness_table_marks_saturated_drifts(report_page):
    _, page = report_page
    rows = _rows(page, "<h2>Robustness")
    step = next(r for r in rows if r[0] == "0.2")
    # step, σ̂, MSE, PSNR, SNR, then maq, blur-length, cepstrum, laplacian, blur-effect.
    assert step[5] == fmt(0.0123456789 * 9) and "saturated" not in step[5]
    assert step[8] == "≥ 0.5 saturated 100 %" and step[9] == "≥ 0.54 saturated 100 %"
    first = next(r for r in rows if r[0] == "0")
    assert first[8] == "0" and first[7] == "0 refused 68 %"


def test_saturation_is_measured_on_real_frames_and_in_older_study_files():
    images = [StudyImage(f"{v}.png", v, render_frame(v, seed=21 + i).image) for i, v in enumerate((0.0, 0.45, 0.9))]
    out = robustness_study(images, ("laplacian",), ("noise",), steps={"noise": (0.0, 0.2)}, repeats=1)
    clean, noisy = (s["estimators"]["laplacian"] for s in out["ladders"]["noise"]["steps"])
    assert clean["clipped_rate"] == 0 and clean["drift_mps"] == pytest.approx(0, abs=1e-9)
    # Noise inflates the sharpness score far beyond every clean frame's: the velocity is the span's end.
    assert noisy["clipped_rate"] == 1.0 and noisy["drift_mps"] > 0.2
    doc = {"estimators": ["laplacian"], "images": [], **out}
    table = _robustness_section("x", doc, lambda: None).split("<table>")[1].split("</table>")[0]
    assert f"≥ {fmt(noisy['drift_mps'])}<br><small>saturated 100 %</small>" in table
    # An older file has no clipped_rate: a drift repeated exactly at another step is the span's end.
    steps = doc["ladders"]["noise"]["steps"]
    for s in steps:
        s["estimators"]["laplacian"].pop("clipped_rate")
    steps.append({"step": 0.3, "estimators": {"laplacian": dict(steps[1]["estimators"]["laplacian"])}})
    assert _robustness_section("x", doc, lambda: None).count("saturated 100 %") == 2
    steps[2]["estimators"]["laplacian"]["drift_mps"] *= 1.01
    assert "saturated" not in _robustness_section("x", doc, lambda: None).split("<table>")[1]


def test_cnr_verdict_against_the_papers_range(report_page):
    _, page = report_page
    block = page[page.index("<h3>CNR quality loss"):]
    assert "range -0.12 … 0.02 %): <b>outside</b> the paper's 0.25–4.25 %" in block


def test_rgb_to_inverted_loss_is_only_the_colour():
    """Why the paper's 0.25–4.25 % is not reproduced (docs/evaluation.md §3): inverting changes no CNR,
    so a neutral grey crop loses nothing and a tinted one gains or loses with its colour."""
    from blurmeter.evaluation import quality_loss

    frame = render_frame(0.5, seed=31).image
    grey = np.repeat(frame.mean(axis=2, keepdims=True), 3, axis=2).round().astype(np.uint8)
    assert abs(quality_loss(grey, "rgb", "inverted")["loss_pct"]) < 0.01
    assert quality_loss(grey, "grey", "inverted")["loss_pct"] == pytest.approx(0, abs=1e-9)
    tinted = frame.astype(float)
    tinted[..., 2] *= 0.6                                   # a warm lamp: the blue channel loses contrast
    loss = quality_loss(np.clip(tinted, 0, 255).astype(np.uint8), "rgb", "inverted")["loss_pct"]
    assert abs(loss) > 0.5
