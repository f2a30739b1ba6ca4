"""Packed state (arrays + JSON + skops): round trips, refusals, and no code run on load."""

from __future__ import annotations

import dataclasses
import io
import json

import numpy as np
import pytest

from nyud.baselines.serialization import TREE, pack, unpack
from nyud.errors import InputFormatError


def test_round_trip_of_every_supported_kind():
    from sklearn.linear_model import LogisticRegression

    from nyud.baselines.features.sift import SiftCodebook

    rng = np.random.default_rng(0)
    x, y = rng.normal(size=(40, 3)), np.repeat([0, 1], 20)
    model = LogisticRegression().fit(x, y)
    value = {"n": 3, "f": 0.5, "nan": float("nan"), "s": "x", "none": None, "flag": True,
             "array": np.arange(6, dtype=np.int16).reshape(2, 3), "np_scalar": np.float32(2.5),
             (1, 2): "tuple key", 7: [1, (2, 3)], "book": SiftCodebook(atoms=np.eye(3), nonzero=2),
             "model": model}
    back, header = unpack(pack(value, meta={"what": "test"}))
    assert header["meta"] == {"what": "test"} and "numpy" in header["versions"]
    assert back["n"] == 3 and back["f"] == 0.5 and np.isnan(back["nan"]) and back["none"] is None
    assert back["array"].dtype == np.int16 and np.array_equal(back["array"], value["array"])
    assert back[(1, 2)] == "tuple key" and back[7] == [1, (2, 3)]
    assert isinstance(back["book"], SiftCodebook) and back["book"].nonzero == 2
    assert np.array_equal(back["book"].atoms, np.eye(3))
    assert np.array_equal(back["model"].predict_proba(x), model.predict_proba(x))


@pytest.mark.parametrize("value", [lambda: 1, object(), np.array([None], dtype=object),
                                   {"x": io.BytesIO()}])
def test_values_that_need_pickle_are_refused_at_save_time(value):
    with pytest.raises(TypeError, match="pickle|nyud"):
        pack(value)


def test_foreign_dataclasses_are_not_stored_or_rebuilt():
    @dataclasses.dataclass
    class Local:
        a: int = 1

    with pytest.raises(TypeError, match="nyud's own"):
        pack(Local())
    # a crafted tree naming a non-nyud class is refused, nothing is imported from it
    from nyud.io import npz_bytes

    tree = {"format": "nyud.packed/1", "versions": {}, "meta": {},
            "value": {"__dataclass__": "subprocess:Popen", "fields": {"args": "true"}}}
    raw = npz_bytes({TREE: np.frombuffer(json.dumps(tree).encode(), np.uint8)})
    with pytest.raises(InputFormatError, match="nyud's own"):
        unpack(raw)


def test_untrusted_types_in_a_skops_model_are_refused():
    import skops.io as sio

    from nyud.baselines.serialization import load_estimator

    class NotAnEstimator:
        pass

    try:
        raw = sio.dumps({"x": NotAnEstimator()})
    except Exception:  # skops may refuse to dump it at all: then nothing can be smuggled this way
        pytest.skip("skops cannot serialise a foreign object")
    with pytest.raises(InputFormatError, match="not trusted"):
        load_estimator(raw)


def test_deeply_nested_tree_is_one_clear_error():
    from nyud.io import npz_bytes

    deep = "[" * 100_000 + "]" * 100_000
    text = '{"format": "nyud.packed/1", "versions": {}, "meta": {}, "value": ' + deep + "}"
    raw = npz_bytes({TREE: np.frombuffer(text.encode(), np.uint8)})
    with pytest.raises(InputFormatError):
        unpack(raw)
