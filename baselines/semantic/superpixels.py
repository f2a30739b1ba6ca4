"""The two coarse superpixelations of thesis section 4.4.1: S_RGB (image only) and S_RGBD.

The thesis does not say which algorithm made them. nyud uses SLIC (Achanta et al. 2012,
``skimage.segmentation.slic``):

- **S_RGB**: SLIC on the RGB image in CIELAB (``n_segments``, ``compactness``, ``sigma``);
- **S_RGBD**: SLIC on four channels, CIELAB plus ``depth_weight * depth`` (depth in metres, so
  1 m of depth counts as ``depth_weight`` Lab units; holes take the image's median depth).

Both return ``(H, W)`` int32 maps numbered ``0 .. S-1`` (consecutive).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SuperpixelConfig:
    #: SLIC's target number of superpixels per 640x480 frame (scaled with the image area)
    n_segments: int = 300
    compactness: float = 10.0
    sigma: float = 1.0
    #: Lab units per metre of depth in S_RGBD
    depth_weight: float = 20.0


def _consecutive(segments: np.ndarray) -> np.ndarray:
    _, inverse = np.unique(segments, return_inverse=True)
    return inverse.reshape(segments.shape).astype(np.int32)


def _n_segments(shape: tuple[int, int], config: SuperpixelConfig) -> int:
    return max(2, int(round(config.n_segments * shape[0] * shape[1] / (640 * 480))))


def superpixels_rgb(rgb: np.ndarray, config: SuperpixelConfig = SuperpixelConfig()) -> np.ndarray:
    """S_RGB: SLIC on the image alone."""
    from skimage.segmentation import slic

    seg = slic(rgb, n_segments=_n_segments(rgb.shape[:2], config), compactness=config.compactness,
               sigma=config.sigma, start_label=0, channel_axis=-1)
    return _consecutive(seg)


def superpixels_rgbd(rgb: np.ndarray, depth: np.ndarray,
                     config: SuperpixelConfig = SuperpixelConfig()) -> np.ndarray:
    """S_RGBD: SLIC on CIELAB + weighted depth (module docstring)."""
    from skimage.color import rgb2lab
    from skimage.segmentation import slic

    d = np.asarray(depth, np.float64)
    fill = np.nanmedian(d) if np.any(np.isfinite(d)) else 0.0
    d = np.where(np.isfinite(d), d, fill)
    stack = np.concatenate([rgb2lab(rgb), config.depth_weight * d[..., None]], axis=-1)
    seg = slic(stack, n_segments=_n_segments(rgb.shape[:2], config), compactness=config.compactness,
               sigma=config.sigma, start_label=0, channel_axis=-1, convert2lab=False)
    return _consecutive(seg)
