"""Pipeline options and the two presets.

Every place where the paper's text and the authors' script disagree
(``docs/method.md``, table "Options"; spec §0 rows D1–D13) and every open
point of spec §8 that touches the per-image pipeline is a named field of
:class:`PipelineOptions`. The field defaults are the ``reference`` preset,
which reproduces the paper's reported numbers; ``paper-text`` is the literal
text of the paper (and rejects nearly every row, see ``docs/method.md``).

Values are JSON-friendly (``str``, ``int``, ``float``, ``bool``, tuples) so
that calibration model files can record the exact options they came from.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Mapping

__all__ = ["PipelineOptions", "PRESETS", "resolve_options", "OPTION_CHOICES"]

#: Allowed values of every enumerated option.
OPTION_CHOICES: dict[str, tuple[str, ...]] = {
    "crop_anchor": ("center", "top"),
    "crop_ends": ("inclusive", "half-open"),
    "crop_auto": ("trailing-end", "centroid"),
    "crop_motion": ("left", "right"),
    "flat_rows": ("nan", "zero"),
    "acf_normalization": ("global", "per-lag"),
    "prominence_mode": ("dynamic", "fixed"),
    "prominence_definition": ("matlab", "paper"),
    "tie_rule": ("positive", "first", "random"),
    "complement_rule": ("script", "paper"),
    "rope_rule": ("script", "paper"),
    "sigma_fill": ("forward", "nearest"),
    "trend_window_unit": ("percent-of-columns", "pixels"),
    "empty_lower_peaks": ("keep-all", "reject-all"),
    "image_maq": ("mean-abs", "mean-signed"),
}

_CROP_CENTER_WORDS = ("rig", "auto")


@dataclass(frozen=True)
class PipelineOptions:
    """All settings of the MAPE–ROPE–MAQ pipeline (defaults: ``reference``).

    Attributes
    ----------
    preset : str
        Name of the preset these options were resolved from (informational).
    crop_center : str or tuple of float
        ``"rig"``: column ``W/2``, row ``crop_row`` (spec §1.2, D5).
        ``"auto"``: centre on the dark marker found in the frame.
        ``(x, y)``: explicit centre in MATLAB 1-based pixel coordinates
        (column, row), the convention in which the rig centre is ``(W/2, 720)``.
    crop_row : float
        Row used by ``"rig"``: 720 (spec D5).
    crop_anchor : {"center", "top"}
        D5. ``"center"`` (script): ``crop_row`` is the crop's centre row.
        ``"top"`` (paper text, "offset of 720 px from the top edge"): the crop
        starts ``crop_row`` rows below the top edge (0-based row ``crop_row``).
    crop_size : int or (int, int)
        Side of the crop in px, or ``(width, height)``. Reference 401 (D4).
    crop_ends : {"inclusive", "half-open"}
        D4. ``"inclusive"``: the script's ``round(c - (S-1)/2) ... round(c + (S-1)/2)``
        with both ends included (S = 401 gives the script's 400 ± both ends);
        ``"half-open"``: exactly S px starting at ``round(c - S/2)``.
    crop_auto : {"centroid", "trailing-end"}
        How ``crop_center="auto"`` places the crop, and which point of the marker
        the marker offset (measurability check 3) measures on any crop.
        ``"centroid"`` (default since issue 15; blurmeter <= 0.1 behaviour) centres
        the crop on the marker's centre at mid-exposure: the registration of a rig
        whose trigger centres the dot at mid-exposure (the rig's automatic trigger
        delay, the simulated rig, the independent renderer), and on a ±20 px jittered
        outside sweep the one that calibrates like the unjittered fixed crop
        (docs/evaluation.md §6a). ``"trailing-end"`` registers the end of the smear
        where the marker was when the shutter opened to where a resting marker
        centred in the crop has its edge: for a rig whose shutter opens with the
        marker at a fixed place; it keeps the smear's extent, which then carries
        the signal.
    crop_motion : {"left", "right"}
        Direction the marker moves in the image (the rig's rod turns so that it
        moves left; the simulated rig's default): the trailing end is then the
        smear's right end.
    invert : bool
        ``x -> 255 - x`` before normalisation (spec §1.3).
    zscore_ddof : int
        D12. Degrees of freedom of the row standard deviation: 1 (script), 0 (paper).
    flat_rows : {"nan", "zero"}
        D12. A constant row becomes NaN and is ignored (script, recommended)
        or a zero row that still runs through the stages (paper).
    acf_normalization : {"global", "per-lag"}
        D6. ``r[l] = a[l]/a[0]`` (script, MATLAB ``xcorr 'coeff'``) or the
        paper's per-lag overlap normalisation.
    prominence_mode : {"dynamic", "fixed"}
        D7. ``rho = prominence_alpha * std(r)`` or ``rho = prominence_fixed``.
    prominence_alpha : float
        Factor of the dynamic threshold (0.1).
    prominence_ddof : int
        D7. ddof of ``std(r)`` over all 2N-1 lags: 1 (script), 0 (paper text).
    prominence_fixed : float
        Fixed threshold (0.1, paper Table 1).
    prominence_definition : {"matlab", "paper"}
        D8. MATLAB/scipy prominence (search stops at a higher sample) or the
        paper's (minimum over the entire left and right sides).
    tie_rule : {"positive", "first", "random"}
        D13, §8.1. Which of the mirror ACF peaks ±d is the second peak:
        ``+d``; the first index of a stable sort (``-d``); a seeded random sign.
    tie_seed : int
        Seed of the ``"random"`` tie rule (one draw per row, in row order).
    complement_rule : {"script", "paper"}
        D9. ``p̄ = sign(p)(N-|p|)`` (script) or ``p̄ = p - sign(p) N`` (paper).
    ema_alpha : float
        ROPE EMA factor α (0.15).
    rope_tau : float
        ROPE threshold factor τ (0.8).
    rope_rule : {"script", "paper"}
        D2. ``"script"`` drops rows with ``|v̂| > T``; ``"paper"`` keeps only those.
    adaptive_filter : bool
        Run the MAQ adaptive row filter (spec §1.7).
    sigma_fill : {"forward", "nearest"}
        D10. How σ is filled between its lower peaks.
    trend_window_unit : {"percent-of-columns", "pixels"}
        D3. Unit of ``slow_window``/``fast_window``: percent of the crop width
        (script: 100 % and 25 % of 401 -> 401 and 100) or plain row counts (paper).
    slow_window, fast_window : float
        Trend-line window sizes (100 and 25 in either unit).
    empty_lower_peaks : {"keep-all", "reject-all"}
        §8.7. When σ has no lower peak (the script would crash): skip the
        filter and keep every row (recommended), or reject every row.
    theta : float
        D1, §8.6. MAQ plausibility threshold θ in px; ``|q| > θ`` is rejected
        (60 script, 30 paper text).
    image_maq : {"mean-abs", "mean-signed"}
        D11. Image MAQ = mean |q| (script) or the signed mean (paper text).
    compare_decimals : int
        Values are quantised to this many decimals before comparisons so the
        FFT path and the direct oracle agree exactly (see ``_numeric.quantize``);
        above about 12 the grid is finer than the round-off and agreement is no
        longer guaranteed.
    """

    preset: str = "reference"
    crop_center: Any = "rig"
    crop_row: float = 720.0
    crop_anchor: str = "center"
    crop_size: Any = 401
    crop_ends: str = "inclusive"
    crop_auto: str = "centroid"
    crop_motion: str = "left"
    invert: bool = True
    zscore_ddof: int = 1
    flat_rows: str = "nan"
    acf_normalization: str = "global"
    prominence_mode: str = "dynamic"
    prominence_alpha: float = 0.1
    prominence_ddof: int = 1
    prominence_fixed: float = 0.1
    prominence_definition: str = "matlab"
    tie_rule: str = "positive"
    tie_seed: int = 0
    complement_rule: str = "script"
    ema_alpha: float = 0.15
    rope_tau: float = 0.8
    rope_rule: str = "script"
    adaptive_filter: bool = True
    sigma_fill: str = "forward"
    trend_window_unit: str = "percent-of-columns"
    slow_window: float = 100.0
    fast_window: float = 25.0
    empty_lower_peaks: str = "keep-all"
    theta: float = 60.0
    image_maq: str = "mean-abs"
    compare_decimals: int = 10

    def __post_init__(self) -> None:
        for name in OPTION_CHOICES:
            _check_choice(name, getattr(self, name))
        object.__setattr__(self, "crop_center", _check_crop_center(self.crop_center))
        object.__setattr__(self, "crop_size", _check_crop_size(self.crop_size))
        for name in ("invert", "adaptive_filter"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"option {name!r} must be true or false, got {getattr(self, name)!r}")
        for name, lo, hi in (("zscore_ddof", 0, 1), ("prominence_ddof", 0, 1),
                             ("compare_decimals", 1, 15)):
            _check_int(name, getattr(self, name), lo, hi)
        _check_int("tie_seed", self.tie_seed, 0, None)
        _check_float(self, "crop_row", lo=None)
        _check_float(self, "prominence_alpha", lo=0.0)
        _check_float(self, "prominence_fixed", lo=0.0)
        _check_float(self, "ema_alpha", lo=0.0, hi=1.0, lo_open=True)
        _check_float(self, "rope_tau", lo=0.0, hi=1.0)
        _check_float(self, "slow_window", lo=0.0, lo_open=True)
        _check_float(self, "fast_window", lo=0.0, lo_open=True)
        _check_float(self, "theta", lo=0.0)
        if not isinstance(self.preset, str):
            raise ValueError(f"option 'preset' must be a name, got {self.preset!r}")

    # -- (de)serialisation -------------------------------------------------
    def to_dict(self) -> dict:
        """All options as a JSON-friendly dict (tuples become lists in JSON)."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], *, strict: bool = False) -> "PipelineOptions":
        """Rebuild options from :meth:`to_dict` output (e.g. a model file).

        Missing keys take the value of the preset named by ``data["preset"]``
        (``reference`` if absent), unless ``strict``: then every option must be
        present, because a record of settings (a model file) that lacks one
        does not say which value produced its numbers. Unknown keys raise
        ``ValueError`` naming them.
        """
        if not isinstance(data, Mapping):
            raise TypeError(f"options must be a mapping, got {type(data).__name__}")
        unknown = sorted(set(data) - set(option_names()))
        if unknown:
            raise ValueError(f"unknown pipeline option(s): {', '.join(unknown)}; "
                             f"valid names: {', '.join(option_names())}")
        missing = [name for name in option_names() if name not in data and name not in ADDED_OPTIONS]
        if strict and missing:
            raise ValueError(f"missing pipeline option(s): {', '.join(missing)} (a recorded pipeline "
                             "must name every option; defaults may have changed since it was written)")
        preset = data.get("preset", "reference")
        base = PRESETS.get(preset, PRESETS["reference"])
        values = {k: _from_json(v) for k, v in data.items()}
        if strict:
            # A record written before an option existed was made with the option's legacy value.
            values = {**{k: v for k, v in ADDED_OPTIONS.items() if k not in data}, **values}
        return dataclasses.replace(base, **values)

    def replace(self, **changes) -> "PipelineOptions":
        """A copy with some options changed (validated like :func:`resolve_options`)."""
        _check_names(changes)
        return dataclasses.replace(self, **{k: _from_json(v) for k, v in changes.items()})


def option_names() -> tuple[str, ...]:
    """Names of every option, in declaration order."""
    return tuple(f.name for f in dataclasses.fields(PipelineOptions))


def _from_json(value):
    # JSON has no tuples: crop_center/crop_size come back as lists.
    return tuple(value) if isinstance(value, list) else value


def _check_names(values: Mapping[str, Any]) -> None:
    unknown = sorted(set(values) - set(option_names()))
    if unknown:
        raise ValueError(f"unknown pipeline option(s): {', '.join(unknown)}; "
                         f"valid names: {', '.join(option_names())}")


def _check_choice(name: str, value) -> None:
    choices = OPTION_CHOICES[name]
    if value not in choices:
        raise ValueError(f"option {name!r} must be one of {', '.join(choices)}; got {value!r}")


def _check_int(name: str, value, lo, hi) -> None:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ValueError(f"option {name!r} must be an integer, got {value!r}")
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        rng = f"{lo}..{hi}" if hi is not None else f">= {lo}"
        raise ValueError(f"option {name!r} must be in {rng}, got {value!r}")


def _check_float(opts, name: str, *, lo=None, hi=None, lo_open=False) -> None:
    value = getattr(opts, name)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"option {name!r} must be a finite number, got {value!r}")
    bad = (lo is not None and (value <= lo if lo_open else value < lo)) or (hi is not None and value > hi)
    if bad:
        lo_txt = "" if lo is None else (f"> {lo}" if lo_open else f">= {lo}")
        hi_txt = "" if hi is None else f"<= {hi}"
        raise ValueError(f"option {name!r} must be {' and '.join(t for t in (lo_txt, hi_txt) if t)}, "
                         f"got {value!r}")
    object.__setattr__(opts, name, float(value))


def _check_crop_center(value):
    if isinstance(value, str):
        word = value.strip().lower()
        if word in _CROP_CENTER_WORDS:
            return word
        parts = word.split(",")
        if len(parts) == 2:
            try:
                return (float(parts[0]), float(parts[1]))
            except ValueError:
                pass
    elif isinstance(value, (tuple, list)) and len(value) == 2 and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in value):
        return (float(value[0]), float(value[1]))
    raise ValueError(f"option 'crop_center' must be 'rig', 'auto' or an (x, y) pair of pixel "
                     f"coordinates; got {value!r}")


def _check_crop_size(value):
    def ok(v):
        return isinstance(v, int) and not isinstance(v, bool) and v >= 3

    if ok(value):
        return value
    if isinstance(value, (tuple, list)) and len(value) == 2 and all(ok(v) for v in value):
        return (int(value[0]), int(value[1]))
    raise ValueError(f"option 'crop_size' must be an integer >= 3 or a (width, height) pair; got {value!r}")


#: Options added after the first model files were written, with the value that reproduces
#: what blurmeter did before they existed. A recorded pipeline that lacks one of these was
#: made with that value (not with today's default); any other missing option is an error.
ADDED_OPTIONS: dict[str, Any] = {"crop_auto": "centroid", "crop_motion": "left"}

#: The two named configurations. ``reference`` is the script's behaviour (spec §6);
#: ``paper-text`` follows the "Paper text" column of spec §0.
PRESETS: dict[str, PipelineOptions] = {
    "reference": PipelineOptions(),
    "paper-text": PipelineOptions(
        preset="paper-text",
        crop_anchor="top",
        crop_size=400,
        crop_ends="half-open",
        zscore_ddof=0,
        flat_rows="zero",
        acf_normalization="per-lag",
        prominence_mode="fixed",
        prominence_ddof=0,
        prominence_definition="paper",
        tie_rule="first",
        complement_rule="paper",
        rope_rule="paper",
        sigma_fill="nearest",
        trend_window_unit="pixels",
        theta=30.0,
        image_maq="mean-signed",
    ),
}


def resolve_options(preset: str = "reference", **overrides) -> PipelineOptions:
    """Start from a preset and apply overrides.

    Parameters
    ----------
    preset : str
        ``"reference"`` or ``"paper-text"``.
    **overrides
        Option name -> value. The ``preset`` name of the result stays the
        preset's name; overrides are visible in :meth:`PipelineOptions.to_dict`.

    Raises
    ------
    ValueError
        Unknown preset or option name (the message lists the valid ones), or
        an invalid value (the message lists the valid values).
    """
    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}; valid presets: {', '.join(PRESETS)}")
    overrides.pop("preset", None)
    _check_names(overrides)
    return PRESETS[preset].replace(**overrides)
