"""Surface normals of an organised point image, vectorised with OpenCV box filters.

The normal at a pixel is the cross product of the point image's horizontal and vertical
derivatives after NaN-aware box smoothing (a ``window`` x ``window`` mean over valid points)::

    n = normalise( dP/du x dP/dv ),   oriented towards the camera (n . P < 0)

This is the "integral image" normal estimate (Holzer et al. 2012) that the NYU pipeline's
surface-normal images (thesis Figure 7.1) approximate; it runs in tens of milliseconds on a
640x480 frame, where a per-pixel PCA would take seconds.
"""

from __future__ import annotations

import cv2
import numpy as np


def _nan_box_mean(image: np.ndarray, valid: np.ndarray, window: int) -> np.ndarray:
    """Mean over each ``window`` x ``window`` neighbourhood of the valid pixels only."""
    weight = cv2.boxFilter(valid.astype(np.float32), -1, (window, window), normalize=False,
                           borderType=cv2.BORDER_REPLICATE)
    filled = np.where(valid[..., None], image, 0.0).astype(np.float32)
    total = cv2.boxFilter(filled, -1, (window, window), normalize=False, borderType=cv2.BORDER_REPLICATE)
    with np.errstate(invalid="ignore", divide="ignore"):
        return total / weight[..., None]


def estimate_normals(points: np.ndarray, window: int = 9) -> np.ndarray:
    """Unit surface normals ``(H, W, 3)`` float32 of a point image; NaN where undefined.

    Parameters
    ----------
    points
        ``(H, W, 3)`` camera-frame points, NaN where depth is missing.
    window
        Side of the smoothing window in pixels (odd). Larger windows give smoother normals
        and blur creases.
    """
    valid = np.isfinite(points[..., 2])
    smooth = _nan_box_mean(points, valid, window)
    # central differences over half a window: a longer baseline than neighbouring pixels,
    # so sensor quantisation does not dominate the direction
    step = max(1, window // 2)
    # edge padding makes the differences one-sided at the image border
    padded = np.pad(smooth, ((step, step), (step, step), (0, 0)), mode="edge")
    du = padded[step:-step, 2 * step:] - padded[step:-step, :-2 * step]
    dv = padded[2 * step:, step:-step] - padded[:-2 * step, step:-step]
    normal = np.cross(du, dv)
    norm = np.linalg.norm(normal, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        normal = normal / norm
    # orient towards the camera: the viewing ray is P itself
    flip = np.einsum("hwc,hwc->hw", normal, np.nan_to_num(points)) > 0
    normal[flip] *= -1
    normal[~valid] = np.nan
    normal[~np.isfinite(norm[..., 0]) | (norm[..., 0] == 0)] = np.nan
    return normal.astype(np.float32)
