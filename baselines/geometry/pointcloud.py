"""Point clouds from registered depth and the RGB camera's intrinsics.

A registered depth map lives in the RGB camera's image plane (``nyud extract`` output), so a
pixel ``(u, v)`` with depth ``Z`` back-projects through the RGB pinhole model::

    X = (u - c_x) Z / f_x,   Y = (v - c_y) Z / f_y,   Z = Z

in camera coordinates (x right, y down, z forward; metres). Pixel coordinates are 0-based.
"""

from __future__ import annotations

import numpy as np

from nyud.camera import Intrinsics
from nyud.errors import ValidationError
from nyud.records import Frame


def frame_depth(frame: Frame) -> np.ndarray:
    """The depth a geometry pass should use: ``filled_depth`` if present, else measured ``depth``
    (NaN holes stay NaN)."""
    return frame.filled_depth if frame.filled_depth is not None else frame.depth


def backproject(depth: np.ndarray, intrinsics: Intrinsics) -> np.ndarray:
    """Back-project a depth map to an ``(H, W, 3)`` float32 point image (NaN where depth is NaN).

    Parameters
    ----------
    depth
        ``(H, W)`` metres, NaN = missing.
    intrinsics
        The camera whose image plane the depth is in (``CameraParams.rgb`` for registered depth).
        Its stored ``width``/``height`` may differ from the image (e.g. a crop); the focal
        lengths and principal point are used as given.
    """
    if depth.ndim != 2:
        raise ValidationError("depth must be 2-D", field="depth", expected="(H, W)", got=depth.shape)
    h, w = depth.shape
    z = depth.astype(np.float32, copy=False)
    u = (np.arange(w, dtype=np.float32) - np.float32(intrinsics.cx)) / np.float32(intrinsics.fx)
    v = (np.arange(h, dtype=np.float32) - np.float32(intrinsics.cy)) / np.float32(intrinsics.fy)
    points = np.empty((h, w, 3), dtype=np.float32)
    points[..., 0] = z * u[None, :]
    points[..., 1] = z * v[:, None]
    points[..., 2] = z
    return points


def project(points: np.ndarray, intrinsics: Intrinsics) -> np.ndarray:
    """Project ``(..., 3)`` camera points to ``(..., 2)`` pixel coordinates ``(u, v)``."""
    z = points[..., 2]
    u = intrinsics.fx * points[..., 0] / z + intrinsics.cx
    v = intrinsics.fy * points[..., 1] / z + intrinsics.cy
    return np.stack([u, v], axis=-1)
