"""Table 6.3 "Tree Cutting, Incomplete": the §5.5 model predicting with the at-most-one cut."""

from __future__ import annotations

import types

import numpy as np

from nyud.baselines import registry
from nyud.baselines.inference.result import SolveResult
from nyud.baselines.segmentation import global_methods as gm
from nyud.baselines.segmentation.global_cut import CutExample
from nyud.metrics.cub import SegmentationTree


def _predict_complete_flag(cls, monkeypatch) -> bool:
    """Run ``predict`` with the feature pass stubbed; return the ``complete`` flag the model saw."""
    model = cls()
    model.w_ = np.zeros(1)
    tree = SegmentationTree(np.array([[0, 1]]), np.array([2, 2, -1]))
    seen = {}

    class Recorder:
        def inference(self, x, w):
            seen["complete"] = x.complete
            return SolveResult(np.array([1, 1, 0]), 0.0, 0.0, "optimal", 1, 0.0)

    monkeypatch.setattr(gm, "frame_base", lambda *a, **k: types.SimpleNamespace(rgb=np.zeros((1, 2, 3))))
    model._raw_example = lambda base, kind: (tree, None)
    model._to_example = lambda t, raw: CutExample(t.parent, np.zeros((3, 1)), np.zeros((3, 1)),
                                                  np.zeros((0, 2), int), np.zeros((0, 1)))
    model._model = lambda: Recorder()
    frame = types.SimpleNamespace(rgb=np.zeros((1, 2, 3)), frame_id="a/b")
    pred = model.predict(frame, camera=None)
    assert pred.labels.shape == (1, 2)
    return seen["complete"]


def test_incomplete_variant_is_registered_and_relaxes_only_prediction(monkeypatch):
    cls = registry.get("instance-global-seg-gt-cnn-incomplete")
    assert issubclass(cls, registry.get("instance-global-seg-gt-cnn"))  # same training
    assert _predict_complete_flag(cls, monkeypatch) is False
    assert _predict_complete_flag(registry.get("instance-global-seg-gt-cnn"), monkeypatch) is True
