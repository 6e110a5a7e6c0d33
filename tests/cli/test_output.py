import json
import math

import numpy as np

from blurmeter.cli._output import JSON_SCHEMA_VERSION, to_json


def test_envelope_and_nan_become_null():
    doc = json.loads(to_json({"maq_px": math.nan, "n": np.int64(3), "xs": [1.0, math.inf]}, kind="t"))
    assert doc["schema"] == JSON_SCHEMA_VERSION
    assert doc["kind"] == "t"
    assert doc["maq_px"] is None
    assert doc["n"] == 3 and isinstance(doc["n"], int)
    assert doc["xs"] == [1.0, None]


def test_nested_numpy_floats_are_plain_numbers():
    doc = json.loads(to_json({"fit": {"r2": np.float64(0.5), "c": (np.float32(1.5),)}}, kind="t"))
    assert doc["fit"] == {"r2": 0.5, "c": [1.5]}
