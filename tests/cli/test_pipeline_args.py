import argparse

import pytest

from blurmeter.cli import CliError
from blurmeter.cli._pipeline_args import add_pipeline_arguments, overrides_from_args, parse_value


def parse(argv):
    p = argparse.ArgumentParser()
    add_pipeline_arguments(p)
    return p.parse_args(argv)


@pytest.mark.parametrize("text,value", [
    ("30", 30), ("0.15", 0.15), ("true", True), ("Off", False), ("script", "script"),
    ("450,720", (450, 720)), ("none", None),
])
def test_parse_value(text, value):
    assert parse_value(text) == value
    assert type(parse_value(text)) is type(value)


def test_overrides_collect_options_and_crop():
    args = parse(["-o", "theta=30", "--option", "rope-rule=paper", "--crop-center", "auto",
                  "--crop-size", "201"])
    assert overrides_from_args(args) == {"theta": 30, "rope_rule": "paper",
                                         "crop_center": "auto", "crop_size": 201}


def test_crop_center_xy_and_errors():
    assert overrides_from_args(parse(["--crop-center", "450,700.5"]))["crop_center"] == (450.0, 700.5)
    with pytest.raises(CliError, match="X,Y"):
        overrides_from_args(parse(["--crop-center", "middle"]))
    with pytest.raises(CliError, match="KEY=VALUE"):
        overrides_from_args(parse(["-o", "theta"]))
