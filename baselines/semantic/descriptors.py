"""The local descriptor kinds of thesis section 4.4.1 on the dense grid (stride 10, 40x40 patches).

==========================  ======  =========================================================
kind                        dim     what
==========================  ======  =========================================================
``rgb-sift``                128     OpenCV SIFT of the grey RGB image
``depth-sift``              128     OpenCV SIFT of the depth image scaled to [0, 1] per image
                                    (``(d - min) / (max - min)``, then to 0..255; holes -> 0)
``depth-spin``              64      spin images of the depth map's 3D points
                                    (:mod:`nyud.baselines.features.spin`)
``rgbd-sift``               256     ``[rgb-sift, depth-sift]``
``rgb-sift-depth-spin``     192     ``[rgb-sift, depth-spin]`` ("RGB-SIFT/D-SPIN")
==========================  ======  =========================================================

Concatenated kinds join their parts after L2-normalising each part, so that neither dominates
the dictionary (the thesis does not say how the parts were scaled). SIFT keypoints are upright
with OpenCV diameter ``patch``.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from nyud.baselines.features.sift import sift_at
from nyud.baselines.features.spin import SpinConfig, spin_images

#: kind -> the per-frame parts it concatenates (name -> slice table of the descriptor columns)
KINDS: dict[str, tuple[str, ...]] = {
    "rgb-sift": ("rgb_sift",),
    "depth-sift": ("depth_sift",),
    "depth-spin": ("spin",),
    "rgbd-sift": ("rgb_sift", "depth_sift"),
    "rgb-sift-depth-spin": ("rgb_sift", "spin"),
}


@dataclass(frozen=True)
class DescriptorConfig:
    stride: int = 10
    patch: int = 40
    spin: SpinConfig = SpinConfig()


def depth_image(depth: np.ndarray) -> np.ndarray:
    """The depth map scaled to [0, 1] per image (thesis: smallest value 0, largest 1), as uint8."""
    d = np.asarray(depth, np.float64)
    finite = np.isfinite(d)
    if not np.any(finite):
        return np.zeros(d.shape, np.uint8)
    lo, hi = d[finite].min(), d[finite].max()
    scaled = (d - lo) / (hi - lo) if hi > lo else np.zeros_like(d)
    return np.round(np.where(finite, scaled, 0.0) * 255).astype(np.uint8)


def part_descriptors(part: str, *, rgb: np.ndarray, depth: np.ndarray, points3d: np.ndarray,
                     normals: np.ndarray, grid: np.ndarray, config: DescriptorConfig) -> np.ndarray:
    """One part (``rgb_sift``, ``depth_sift`` or ``spin``) at the grid points, float32."""
    if part == "rgb_sift":
        return sift_at(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY), grid, size=config.patch)
    if part == "depth_sift":
        return sift_at(depth_image(depth), grid, size=config.patch)
    if part == "spin":
        return spin_images(points3d, normals, grid, config.spin)
    raise ValueError(f"unknown descriptor part {part!r}")


def _unit(x: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(x, axis=1, keepdims=True)
    return np.divide(x, n, out=np.zeros_like(x), where=n > 0)


def combine(kind: str, parts: dict[str, np.ndarray]) -> np.ndarray:
    """The descriptors of ``kind`` from its parts (one part: as is; several: L2 each, concatenated)."""
    names = KINDS[kind]
    if len(names) == 1:
        return np.asarray(parts[names[0]], np.float32)
    return np.hstack([_unit(np.asarray(parts[n], np.float32)) for n in names]).astype(np.float32)
