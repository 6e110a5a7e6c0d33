"""The paper's per-velocity stage statistics and combined score (method spec §4.1).

For image i at level v and stage k (MAPE: the lag p before the filter; ROPE:
the origin ĵ after the threshold, before the filter; MAQ: the signed q), the
pipeline already records (``AnalysisResult.stats``) the mean of the finite
outputs b, their sample variance s² and the valid fraction V. Here they are
averaged per level and pooled, and turned into the paper's scores:

* b̄, σ̄², V̄: means over the images of a level (NaN images ignored);
* CV = std(b) / |mean(b)| over those images (sample std), and pooled over
  every image of every level;
* RMSE = √(b̄² + σ̄²);
* norm_bias_k = (|b̄_k| − min_j |b̄_j|) / (max_j |b̄_j| − min_j |b̄_j|) over the
  three stages (0 when max = min), norm_var likewise with σ̄²;
* S_k = 0.4 norm_bias + 0.4 norm_var + 0.2 (1 − V̄_k).

Pooled values average the per-level means (one weight per level, as the paper's
"mean over velocities"). The three "biases" are different quantities (a lag, a
column index, a displacement): S compares incommensurable numbers, as the
report says next to it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["STAGES", "StageRow", "stage_table", "combined_scores", "LEVEL_DECIMALS", "LevelMean", "level_means"]

STAGES = ("mape", "rope", "maq")
LEVEL_DECIMALS = 9


@dataclass(frozen=True)
class StageRow:
    """Statistics of one stage at one level (or pooled: ``velocity`` None)."""

    velocity: float | None
    stage: str
    n_images: int
    bias: float
    variance: float
    valid: float
    cv: float
    rmse: float
    norm_bias: float = math.nan
    norm_var: float = math.nan
    score: float = math.nan

    def to_dict(self) -> dict:
        return {"velocity_mps": self.velocity, "stage": self.stage, "n_images": self.n_images,
                "bias": self.bias, "variance": self.variance, "valid": self.valid, "cv": self.cv,
                "rmse": self.rmse, "norm_bias": self.norm_bias, "norm_var": self.norm_var, "score": self.score}


def _nanmean(x) -> float:
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    return float(x.mean()) if x.size else math.nan


def _cv(b) -> float:
    b = np.asarray(b, dtype=float)
    b = b[np.isfinite(b)]
    if b.size < 2 or b.mean() == 0:
        return math.nan
    return float(b.std(ddof=1) / abs(b.mean()))


def _normalise(values: list[float]) -> list[float]:
    a = np.abs(np.asarray(values, dtype=float))
    if not np.all(np.isfinite(a)):
        return [math.nan] * len(values)
    lo, hi = a.min(), a.max()
    if hi == lo:
        return [0.0] * len(values)
    return [float(x) for x in (a - lo) / (hi - lo)]


def combined_scores(rows: list[StageRow]) -> list[StageRow]:
    """Fill norm_bias, norm_var and S for the three stages of one level (spec §4.1)."""
    by = {r.stage: r for r in rows}
    order = [s for s in STAGES if s in by]
    nb = _normalise([by[s].bias for s in order])
    nv = _normalise([by[s].variance for s in order])
    out = []
    for s, b, v in zip(order, nb, nv):
        r = by[s]
        score = 0.4 * b + 0.4 * v + 0.2 * (1.0 - r.valid) if math.isfinite(b + v + r.valid) else math.nan
        out.append(StageRow(r.velocity, s, r.n_images, r.bias, r.variance, r.valid, r.cv, r.rmse, b, v, score))
    return out


def stage_table(velocity, stats) -> dict:
    """Per-level and pooled stage statistics.

    Parameters
    ----------
    velocity : sequence of float
        Velocity level of each image (m/s).
    stats : sequence of dict
        Each image's ``AnalysisResult.stats``:
        ``{"mape"|"rope"|"maq": {"bias_px", "variance_px2", "valid"}}``.

    Returns
    -------
    dict
        ``levels``: list of (velocity, [StageRow × 3]); ``pooled``: [StageRow × 3]
        (velocity None; CV over every image).
    """
    v = np.round(np.asarray(velocity, dtype=float), LEVEL_DECIMALS)
    if v.size != len(stats):
        raise ValueError(f"{v.size} velocities for {len(stats)} images")
    arr = {k: {f: np.array([s[k][f] if s.get(k) else math.nan for s in stats], dtype=float)
               for f in ("bias_px", "variance_px2", "valid")} for k in STAGES}
    levels = []
    for level in np.unique(v[np.isfinite(v)]):
        sel = v == level
        rows = []
        for k in STAGES:
            b, s2, val = arr[k]["bias_px"][sel], arr[k]["variance_px2"][sel], arr[k]["valid"][sel]
            bb, vv = _nanmean(b), _nanmean(s2)
            rows.append(StageRow(float(level), k, int(sel.sum()), bb, vv, _nanmean(val), _cv(b),
                                 math.sqrt(bb * bb + vv) if math.isfinite(bb + vv) else math.nan))
        levels.append((float(level), combined_scores(rows)))
    pooled = []
    for i, k in enumerate(STAGES):
        per = [rows[i] for _, rows in levels]
        bb, vv = _nanmean([r.bias for r in per]), _nanmean([r.variance for r in per])
        pooled.append(StageRow(None, k, int(np.isfinite(v).sum()), bb, vv, _nanmean([r.valid for r in per]),
                               _cv(arr[k]["bias_px"][np.isfinite(v)]),
                               math.sqrt(bb * bb + vv) if math.isfinite(bb + vv) else math.nan))
    return {"levels": levels, "pooled": combined_scores(pooled)}


@dataclass(frozen=True)
class LevelMean:
    """One level's mean with its error bars: ``sd`` (sample, ddof 1) and ``ci95`` (the half-width
    of the 95 % confidence interval of the mean, Student t with n − 1 degrees of freedom)."""

    velocity: float
    n: int
    mean: float
    sd: float
    ci95: float


def level_means(velocity, values) -> list[LevelMean]:
    """Mean, sd and 95 % CI of ``values`` per velocity level (the paper's MAQ-vs-velocity error
    bars). Non-finite values are left out; a level with one value has sd and CI NaN."""
    from scipy.special import stdtrit   # Student t quantile; scipy.stats costs seconds to import

    v = np.asarray(velocity, dtype=float)
    x = np.asarray(values, dtype=float)
    ok = np.isfinite(v) & np.isfinite(x)
    keys = np.round(v[ok], LEVEL_DECIMALS)
    out = []
    for level in np.unique(keys):
        q = x[ok][keys == level]
        n = int(q.size)
        sd = float(q.std(ddof=1)) if n >= 2 else math.nan
        half = float(stdtrit(n - 1, 0.975) * sd / math.sqrt(n)) if n >= 2 else math.nan
        out.append(LevelMean(float(level), n, float(q.mean()), sd, half))
    return out
