import json

import pytest

from blurmeter.pipeline import OPTION_CHOICES, PRESETS, PipelineOptions, option_names, resolve_options


def test_reference_defaults_are_the_script_values():
    ref = PRESETS["reference"]
    assert ref == PipelineOptions()
    assert (ref.theta, ref.rope_rule, ref.crop_size, ref.crop_row, ref.acf_normalization,
            ref.prominence_mode, ref.prominence_ddof, ref.tie_rule, ref.complement_rule,
            ref.sigma_fill, ref.image_maq, ref.zscore_ddof, ref.ema_alpha, ref.rope_tau) == (
        60.0, "script", 401, 720.0, "global", "dynamic", 1, "positive", "script", "forward",
        "mean-abs", 1, 0.15, 0.8)


def test_paper_text_preset_follows_the_paper_column():
    p = PRESETS["paper-text"]
    assert p.preset == "paper-text"
    assert (p.theta, p.rope_rule, p.complement_rule, p.sigma_fill, p.image_maq,
            p.acf_normalization, p.prominence_mode, p.prominence_definition, p.zscore_ddof,
            p.trend_window_unit, p.crop_ends) == (
        30.0, "paper", "paper", "nearest", "mean-signed", "per-lag", "fixed", "paper", 0,
        "pixels", "half-open")


def test_round_trip_through_json():
    opts = resolve_options("paper-text", tie_rule="random", tie_seed=7, crop_center=(10, 20.5))
    back = PipelineOptions.from_dict(json.loads(json.dumps(opts.to_dict())))
    assert back == opts and back.preset == "paper-text" and back.crop_center == (10.0, 20.5)


def test_from_dict_missing_keys_take_the_named_preset():
    assert PipelineOptions.from_dict({"preset": "paper-text"}) == PRESETS["paper-text"]
    assert PipelineOptions.from_dict({"theta": 45}).theta == 45.0


def test_unknown_keys_and_names_are_named_in_the_error():
    with pytest.raises(ValueError, match="thetta") as err:
        PipelineOptions.from_dict({"thetta": 3})
    assert "theta" in str(err.value)   # the valid names are listed
    with pytest.raises(ValueError, match="unknown pipeline option"):
        resolve_options(no_such=1)
    with pytest.raises(ValueError, match="unknown preset 'nope'; valid presets: reference, paper-text"):
        resolve_options("nope")


@pytest.mark.parametrize("name, value, hint", [
    ("tie_rule", "last", "positive, first, random"),
    ("rope_rule", 3, "script, paper"),
    ("theta", -1, ">= 0"),
    ("theta", "big", "finite number"),
    ("ema_alpha", 0.0, "> 0"),
    ("crop_size", 2, ">= 3"),
    ("crop_center", "middle", "'rig', 'auto'"),
    ("invert", "yes", "true or false"),
    ("zscore_ddof", 2, "0..1"),
    ("tie_seed", 1.5, "integer"),
])
def test_bad_values_list_the_valid_ones(name, value, hint):
    with pytest.raises(ValueError) as err:
        resolve_options(**{name: value})
    assert name in str(err.value) and hint in str(err.value)


def test_every_enumerated_option_exists_and_values_are_json_friendly():
    names = option_names()
    for name in OPTION_CHOICES:
        assert name in names
    for value in PRESETS["reference"].to_dict().values():
        assert isinstance(value, (str, int, float, bool, tuple))


def test_crop_center_accepts_text_pairs():
    assert resolve_options(crop_center="450,720").crop_center == (450.0, 720.0)
    assert resolve_options(crop_center="AUTO").crop_center == "auto"
