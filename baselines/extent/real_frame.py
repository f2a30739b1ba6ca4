"""Chapter 8's single-frame pipeline on a real NYU V2 frame (issue 20: "a real frame").

The real sample of ``../shared/anchors/nyu/rcnn-depth-demo-data`` (Gupta et al.'s demo data:
``images.png`` RGB, ``depth.png`` filled depth in millimetres, both cropped from NYU V2's
640 x 480 to 561 x 427 by 40 columns and 45 rows at the top-left, so the principal point moves by
the same amounts) runs through planes → plane classes → single-frame completion.

No real training data ships here, so its planes are labelled by the hand-written height rules
(:func:`nyud.baselines.extent.completion.rule_classes`), and whoever shows the result must say so.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

#: the crop of the rcnn-depth demo data relative to NYU V2's 640 x 480 frames
CROP_COLUMNS, CROP_ROWS = 40, 45


@dataclass(frozen=True)
class RealFrameRun:
    rgb: np.ndarray            # (H, W, 3) uint8
    depth: np.ndarray          # (H, W) float32 metres
    planes: object             # FramePlanes
    classes: tuple[int, ...]   # PLANE_CLASSES index per plane
    completion: object         # FrameCompletion


def anchor_intrinsics(shape: tuple[int, int]):
    """NYU V2's RGB intrinsics with the principal point moved by the demo data's crop."""
    from nyud.camera import CameraParams, Intrinsics

    rgb = CameraParams.nyu_v2().rgb
    return Intrinsics(fx=rgb.fx, fy=rgb.fy, cx=rgb.cx - CROP_COLUMNS, cy=rgb.cy - CROP_ROWS,
                      width=shape[1], height=shape[0])


def run_real_frame(folder: str | Path) -> RealFrameRun:
    """Planes, rule classes and the single-frame completion of the demo data in ``folder``."""
    import cv2

    from nyud.baselines.extent.completion import (
        CompletionConfig,
        complete_frame,
        frame_planes,
        rule_classes,
    )
    from nyud.baselines.geometry.scene import analyse_scene
    from nyud.errors import InputFormatError

    folder = Path(folder)
    depth_mm = cv2.imread(str(folder / "depth.png"), cv2.IMREAD_UNCHANGED)
    bgr = cv2.imread(str(folder / "images.png"), cv2.IMREAD_COLOR)
    if depth_mm is None or depth_mm.ndim != 2:
        raise InputFormatError("not a 16-bit depth image", path=folder / "depth.png")
    if bgr is None or bgr.shape[:2] != depth_mm.shape:
        raise InputFormatError("missing, or not the depth's size", path=folder / "images.png",
                               expected=depth_mm.shape)
    depth = depth_mm.astype(np.float32) / 1000.0
    intr = anchor_intrinsics(depth.shape)
    geometry = analyse_scene(depth, intr)
    config = CompletionConfig()
    planes = frame_planes(geometry, config)
    classes = tuple(int(k) for k in rule_classes(planes.features)) if planes.planes else ()
    completion = complete_frame(depth, intr, geometry, rule_classes, config)
    return RealFrameRun(bgr[:, :, ::-1].copy(), depth, planes, classes, completion)
