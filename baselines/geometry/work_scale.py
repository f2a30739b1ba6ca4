"""Working at a reduced resolution (``work_scale``): one frame and its annotation resized, and a
prediction brought back to the frame's size (moved here from chapter 5's global tree cut so that
every chapter scales frames the same way).

RGB is area-averaged (``cv2.INTER_AREA``); depth maps, label and instance maps are resized
nearest-neighbour (so no depth or label is invented); the intrinsics are scaled so that the
resized pixels back-project to the same rays (pixel centres: ``c' = (c + ½)·s − ½``). Support
relations refer to instance ids that survive unchanged but are dropped, as no caller of a scaled
sample reads them.
"""

from __future__ import annotations

import dataclasses

import numpy as np


def scaled_size(shape: tuple[int, int], scale: float) -> tuple[int, int]:
    """``(height, width)`` of an image of ``shape`` resized by ``scale`` (at least 1×1)."""
    h, w = shape[:2]
    return max(1, int(round(h * scale))), max(1, int(round(w * scale)))


def scaled_sample(sample, camera, scale: float):
    """``(sample, intrinsics)`` resized by ``scale`` (module docstring); ``scale == 1`` returns them as given."""
    import cv2

    from nyud.baselines.interface import Sample
    from nyud.camera import CameraParams

    if scale == 1.0:
        return sample, camera
    intr = camera.rgb if isinstance(camera, CameraParams) else camera
    frame = sample.frame
    h, w = frame.rgb.shape[:2]
    sh, sw = scaled_size((h, w), scale)
    size = (sw, sh)
    sx, sy = sw / w, sh / h

    def nearest(a):
        return None if a is None else cv2.resize(a, size, interpolation=cv2.INTER_NEAREST)

    small = dataclasses.replace(frame, rgb=cv2.resize(frame.rgb, size, interpolation=cv2.INTER_AREA),
                                depth=nearest(frame.depth), filled_depth=nearest(frame.filled_depth),
                                raw_depth=nearest(frame.raw_depth))
    intr = dataclasses.replace(intr, fx=intr.fx * sx, fy=intr.fy * sy, cx=(intr.cx + 0.5) * sx - 0.5,
                               cy=(intr.cy + 0.5) * sy - 0.5)
    ann = sample.annotation
    if ann is not None:
        ann = dataclasses.replace(ann, labels=nearest(ann.labels), instances=nearest(ann.instances),
                                  support=())
    return Sample(small, ann), intr


def resize_nearest(labels: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """``labels`` resized nearest-neighbour to ``shape`` ``(H, W)`` (unchanged when it has that shape)."""
    import cv2

    labels = np.asarray(labels)
    if labels.shape[:2] == tuple(shape[:2]):
        return labels
    dtype = labels.dtype
    out = cv2.resize(labels.astype(np.int32), (int(shape[1]), int(shape[0])), interpolation=cv2.INTER_NEAREST)
    return out.astype(dtype)
