"""The chapter-8 demo driver (nyud.baselines.extent.demo) predicts what each method predicts alone."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

FRAME = Path(__file__).resolve().parents[2] / "shared" / "anchors" / "nyu" / "rcnn-depth-demo-data"
if not FRAME.exists():
    FRAME = Path("/work/shared/anchors/nyu/rcnn-depth-demo-data")


def test_one_completion_per_frame_equals_each_methods_own_prediction():
    cv2 = pytest.importorskip("cv2")
    depth = cv2.imread(str(FRAME / "depth.png"), cv2.IMREAD_UNCHANGED)
    rgb = cv2.imread(str(FRAME / "images.png"), cv2.IMREAD_COLOR)
    if depth is None or rgb is None:
        pytest.skip(f"real frame not found under {FRAME}")
    from sklearn.ensemble import RandomForestClassifier

    from nyud.baselines import registry
    from nyud.baselines.extent.completion import frame_planes
    from nyud.baselines.extent.demo import SHARED_METHODS, predict_shared
    from nyud.baselines.geometry.scene import analyse_frame
    from nyud.camera import CameraParams
    from nyud.records import Frame

    # the real NYU V2 frame at a quarter of its resolution (cropped by 40/45 px, as in
    # test_extent_completion), so that the six completions stay cheap
    half = (depth.shape[1] // 4, depth.shape[0] // 4)
    metres = cv2.resize(depth.astype(np.float32) / 1000.0, half, interpolation=cv2.INTER_NEAREST)
    colour = cv2.resize(rgb[:, :, ::-1], half, interpolation=cv2.INTER_AREA)
    nyu = CameraParams.nyu_v2()
    intr = dataclasses.replace(nyu.rgb, fx=nyu.rgb.fx / 4, fy=nyu.rgb.fy / 4, cx=(nyu.rgb.cx - 40) / 4,
                               cy=(nyu.rgb.cy - 45) / 4, width=half[0], height=half[1])
    camera = dataclasses.replace(nyu, rgb=intr)
    frame = Frame(rgb=np.ascontiguousarray(colour), depth=metres, frame_id="real/quarter")
    # any fixed forest over this frame's plane features: the claim is equality, not accuracy
    models = {name: registry.get(name)(registry.get(name).Config(min_points=30)) for name in SHARED_METHODS}
    first = models[SHARED_METHODS[0]]
    planes = frame_planes(analyse_frame(frame, camera), first.config.pipeline())
    assert len(planes.features) >= 4
    labels = np.arange(len(planes.features)) % 4
    forest = RandomForestClassifier(n_estimators=5, random_state=0).fit(planes.features, labels)
    for model in models.values():
        model.forest_, model.training_planes_ = forest, {"floor": 1}
    shared = predict_shared(models, frame, camera)
    assert list(shared) == list(SHARED_METHODS)
    for name, model in models.items():
        alone = model.predict(frame, camera=camera)
        for field in ("occupancy", "labels", "scores"):
            a, b = getattr(alone, field, None), getattr(shared[name], field)
            assert (a is None) == (b is None), (name, field)
            if a is not None:
                assert np.array_equal(a, b), (name, field)
        assert alone.info == shared[name].info, name
