"""Build bench/data/instance_frame_640x480.npz: one real-style demo frame at full resolution.

The first test frame of the demo dataset (synthetic@1.0.0, rendered from the annotated
anchor scenes) with what chapter 6 needs from it at ``work_scale = 1``: RGB, room-frame points
(float16: ~2 mm at 4 m), room-frame normals (float16) and the geometry pass's plane map (int16),
the learned boundary map (uint8), its UCM tree at the protocol's nine levels and the
ground-truth regions. Usage::

    NYUD_HOME=... python bench/make_instance_frame.py MODEL.zip OUT.npz

``MODEL.zip`` is a trained chapter-6 model (its boundary classifier draws the boundary map).
"""

from __future__ import annotations

import dataclasses
import os
import sys

import numpy as np


def main(model_path: str, out: str) -> None:
    from nyud.baselines import artifacts
    from nyud.baselines.data import open_split
    from nyud.regions import region_map

    model = artifacts.load(model_path)
    model.config = dataclasses.replace(model.config, work_scale=1.0,
                                       ucm_thresholds="0.1,0.2,0.3,0.4,0.5,0.6,0.7,0.8,0.9")
    test = open_split(os.environ.get("NYUD_HOME", "datasets"), "synthetic", "1.0.0", "test", "default")
    sample = test.load(test.frame_ids[0])
    ef = model._frame(sample.frame, test.camera)
    truth, _ = region_map(sample.annotation.labels, sample.annotation.instances)
    np.savez_compressed(out, frame_id=ef.frame_id, rgb=ef.rgb, points=ef.points.astype(np.float16),
                        normals=ef.normals.astype(np.float16), plane_map=ef.plane_map.astype(np.int16),
                        prob=np.round(np.clip(ef.prob, 0, 1) * 255).astype(np.uint8),
                        leaf_map=ef.tree.leaf_map.astype(np.int32), parent=ef.tree.parent.astype(np.int32),
                        truth=truth.astype(np.int32))


if __name__ == "__main__":
    main(*sys.argv[1:3])
