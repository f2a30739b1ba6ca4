"""Small frames and annotations for store tests (importable helpers, not tests)."""

from __future__ import annotations

import numpy as np

from nyud.records import AccelSample, Annotation, Frame, SupportRelation

NAMES = ("wall", "floor", "table", "cup")


def make_frame(i: int, scene: str = "bedroom_0001", shape=(48, 64)) -> Frame:
    rng = np.random.default_rng(i)
    depth = rng.uniform(0.5, 5.0, shape).astype(np.float32)
    depth[: shape[0] // 4, : shape[1] // 4] = np.nan
    return Frame(
        rgb=rng.integers(0, 256, (*shape, 3), dtype=np.uint8), depth=depth,
        filled_depth=np.nan_to_num(depth, nan=1.0), raw_depth=rng.integers(600, 2048, shape, dtype=np.uint16),
        accel=AccelSample(10, -800, 30, 2, 0), rgb_time=100.0 + i, depth_time=100.01 + i, accel_time=100.02 + i,
        frame_id=f"{scene}/d-{100 + i}.000000-{i}", scene_id=scene, scene_type=scene.rsplit("_", 1)[0],
    )


def make_annotation(frame: Frame, cup_rows: int = 10) -> Annotation:
    h, w = frame.height, frame.width
    labels = np.zeros((h, w), np.uint16)
    labels[: h // 3] = 1
    labels[-h // 4:] = 2
    labels[h // 3: h // 3 + 12, 10:40] = 3
    labels[h // 3 - cup_rows // 2: h // 3, 15:20] = 4
    instances = (labels > 0).astype(np.uint16)
    support = (SupportRelation((4, 1), (3, 1), 1), SupportRelation((3, 1), None, 1))
    return Annotation(labels, instances, NAMES, support=support, frame_id=frame.frame_id)


def fill_version(writer, n: int = 4, scenes=("bedroom_0001", "kitchen_0002"), annotated=True):
    ids = []
    for i in range(n):
        frame = make_frame(i, scenes[i % len(scenes)])
        writer.add_frame(frame, make_annotation(frame) if annotated else None)
        ids.append(frame.frame_id)
    writer.set_splits({"default": {"train": ids[: n // 2], "test": ids[n // 2:]}})
    return ids
