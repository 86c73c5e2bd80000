"""ddc._json: the one JSON sanitizer of every results writer."""
import json
import math
from dataclasses import dataclass
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from ddc._json import finite_or_nan, jsonable


class NT(NamedTuple):
    a: float
    b: np.ndarray


@dataclass
class DC:
    x: np.float32
    nt: NT


def test_jsonable_converts_every_result_type_and_strict_json_accepts_it():
    obj = {1: DC(np.float32(0.5), NT(float("nan"), np.array([1.0, np.inf, -2.0]))),
           "i": np.int64(3), "b": np.bool_(True), "j": jnp.arange(3.0), "s": np.str_("k"),
           "t": (np.float64(-np.inf), None), "f": math.sqrt}
    out = jsonable(obj)
    text = json.dumps(out, allow_nan=False)  # raises if any NaN/inf survived
    back = json.loads(text)
    assert back == {"1": {"x": 0.5, "nt": {"a": None, "b": [1.0, None, -2.0]}}, "i": 3, "b": True,
                    "j": [0.0, 1.0, 2.0], "s": "k", "t": [None, None], "f": "sqrt"}
    assert type(out["i"]) is int and type(out["b"]) is bool


def test_finite_or_nan_reads_back_what_jsonable_wrote():
    assert math.isnan(finite_or_nan(jsonable(float("nan"))))
    assert finite_or_nan(jsonable(np.float32(2.5))) == 2.5


def test_benchmark_prediction_round_trips_a_non_finite_wall_time_and_shrink():
    from ddc.gap.benchmark import Prediction

    p = Prediction(ranking=["armature"], verdict="armature", fitted={}, shrink={"armature": float("nan")})
    text = json.dumps(jsonable(p.to_dict()), allow_nan=False)
    q = Prediction.from_dict(json.loads(text))
    assert math.isnan(q.wall_s) and math.isnan(q.shrink["armature"]) and q.ranking == ["armature"]
