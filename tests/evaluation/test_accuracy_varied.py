"""A CI-sized accuracy check on the varied rig (docs/simulation.md §9), so a regression on variety shows.

12 frames (0-1 m/s in 0.2 steps, 2 each, seed 7) of ``evaluation.SETTINGS["varied"]`` and 12 of the
same rig with a paper-sized card, measured by ``maq`` and ``blur-length`` through
``evaluation.sweep_values``. The asserts hold what is true of
today's estimators (blur-length revision 3); issue 15's targets are NOT met on this rig yet
(blur-length: LOIO 0.0118 / 0.0115 m/s against 0.008, 0.79 / 0.76 px RMS against 0.5; maq refuses
the small cards' frames, whose crop holds the card's edges, and on the paper-sized card its LOIO
RMSE is 0.12 m/s against 0.039 on the paper scene).
Tighten the bounds when the estimators improve.
"""

import math

import numpy as np
import pytest

from blurmeter.calibration import fit_inverse
from blurmeter.evaluation import SETTINGS, SweepSetting, sweep_values
from blurmeter.sim import VARIED_SCENE

LEVELS = [0.0, 0.2, 0.4, 0.6, 0.8, 1.0]
SEED = 7


@pytest.fixture(scope="module")
def sweep():
    return sweep_values(SETTINGS["varied"], SEED, ["maq", "blur-length"], levels=LEVELS, per_level=2)


@pytest.fixture(scope="module")
def big_card_sweep():
    """The varied rig with a paper-sized card (120-140 mm): its edges stay outside the crop."""
    setting = SweepSetting("varied-big-card", VARIED_SCENE.replace(card_width_m=(0.12, 0.14),
                                                                   card_height_m=(0.12, 0.14)))
    return sweep_values(setting, SEED, ["maq", "blur-length"], levels=LEVELS, per_level=2)


def test_blur_length_on_the_varied_rig_today(sweep):
    x = np.array(sweep["values"]["blur-length"], dtype=float)
    reasons = sweep["reasons"]["blur-length"]
    refused = np.array([bool(r) for r in reasons])
    blur = np.array(sweep["blur_px"])
    # Revision 3 measures all 12, small cards included (revision 2 refused 7: the card's edges).
    assert refused.sum() <= 1
    assert all(len(r) > 20 for r in reasons if r)
    # 2.17 px worst and 0.79 px RMS today (target 0.5 px RMS: not met).
    err = x[~refused] - blur[~refused]
    assert np.all(np.abs(err) <= 3.0) and math.sqrt(np.mean(err ** 2)) <= 1.0
    fit = fit_inverse(sweep["velocity"], np.where(refused, np.nan, x), degree=2)
    assert fit.cv_rmse <= 0.016                 # 0.0118 m/s today (target 0.008: not met)


def test_blur_length_on_a_paper_sized_card_measures_every_frame(big_card_sweep):
    x = np.array(big_card_sweep["values"]["blur-length"], dtype=float)
    assert not any(big_card_sweep["reasons"]["blur-length"])
    err = x - np.array(big_card_sweep["blur_px"])
    # 2.15 px worst and 0.76 px RMS today (target 0.5 px RMS: not met).
    assert np.all(np.abs(err) <= 3.0) and math.sqrt(np.mean(err ** 2)) <= 1.0
    fit = fit_inverse(big_card_sweep["velocity"], x, degree=2)
    assert fit.cv_rmse <= 0.016                 # 0.0115 m/s today (target 0.008: not met)


def test_maq_on_the_varied_rig_today(sweep, big_card_sweep):
    # The sweep judges every frame with blurmeter.measure (the verdict of batch and estimate):
    # where a small card's edges, the shadow or the rod are in the crop maq says no, with why.
    reasons = sweep["reasons"]["maq"]
    x = np.array(sweep["values"]["maq"], dtype=float)
    refused = [r for r in reasons if r]
    assert 3 <= len(refused) <= 9                       # 5 of 12 today (the small cards' edges)
    assert all("holds more than the marker" in r for r in refused), refused
    assert np.isnan(x[[bool(r) for r in reasons]]).all() and np.isfinite(x[[not r for r in reasons]]).all()
    # On a paper-sized card the crop holds the marker alone: every frame is measured.
    v = np.array(big_card_sweep["velocity"])
    x = np.array(big_card_sweep["values"]["maq"], dtype=float)
    assert not any(big_card_sweep["reasons"]["maq"]) and np.isfinite(x).all()
    fit = fit_inverse(v, x, degree=2)
    # 0.12 m/s today, 0.039 on the paper scene (target for large cards: within 2x, not met here).
    assert fit.cv_rmse <= 0.2 and fit.r2 >= 0.8
