"""rpc._json.jsonable: the one conversion of results to JSON values."""

import json
import math

import numpy as np

from rpc._json import jsonable


def test_plain_values_nan_numpy_and_private_keys():
    v = {"a": math.nan, "b": [np.float64(1.5), np.int64(3), np.bool_(True), True], "_trace": np.zeros(3),
         "c": (math.inf, None, "x"), 4: np.arange(3)}
    out = jsonable(v, drop_private=True)
    assert out == {"a": None, "b": [1.5, 3, True, True], "c": [None, None, "x"], "4": [0, 1, 2]}
    assert type(out["b"][2]) is bool and type(out["b"][3]) is bool and type(out["b"][1]) is int
    json.dumps(out)                              # valid JSON throughout
    assert "_trace" in jsonable(v)               # kept unless asked
    assert jsonable(np.zeros(100), max_array=64) == "array(100,)"
