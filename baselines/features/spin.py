"""Spin images (Johnson & Hebert, TPAMI 1999) of a depth map's 3D points, on a dense grid.

Thesis section 4.4.1 (Depth-SPIN): "around each point in the depth image, a 2D histogram is built
that counts nearby points as a function of radius and depth". For an oriented point ``(p, n)``
(the grid point's 3D position and unit surface normal) every nearby point ``x`` gets spin
coordinates

.. math::  \\beta = n \\cdot (x - p), \\qquad \\alpha = \\sqrt{\\lVert x - p \\rVert^2 - \\beta^2}

(radius from the normal axis, and depth along it). "Nearby" = the points of the ``patch`` x
``patch`` image window centred on the grid point (the same 40 x 40 patch as the SIFT
descriptors), sampled every ``sample`` pixels. The histogram has ``radius_bins`` equal bins on
``[0, radius)`` and ``depth_bins`` equal bins on ``[-radius, radius)`` (metres); points outside
are not counted; the histogram is L1-normalised (a point with no valid neighbour, or no depth,
gets zeros). No maintained library computes them, hence this NumPy version, vectorised over all
grid points at once.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SpinConfig:
    """Spin-image settings (the thesis gives none of them; these are ours)."""

    #: support radius in metres (radius bins span [0, r), depth bins [-r, r))
    radius: float = 0.2
    radius_bins: int = 8
    depth_bins: int = 8
    #: window side in pixels (the SIFT patch) and the pixel step of its sampled points
    patch: int = 40
    sample: int = 2

    @property
    def size(self) -> int:
        return self.radius_bins * self.depth_bins


def spin_images(points3d: np.ndarray, normals: np.ndarray, centres: np.ndarray,
                config: SpinConfig = SpinConfig()) -> np.ndarray:
    """``(N, radius_bins * depth_bins)`` float32 spin images (row-major: radius, then depth bin).

    Parameters
    ----------
    points3d
        ``(H, W, 3)`` point image (metres, NaN = no depth).
    normals
        ``(H, W, 3)`` unit normals (NaN = undefined).
    centres
        ``(N, 2)`` int ``(row, col)`` grid points.
    """
    h, w = points3d.shape[:2]
    half = config.patch // 2
    offsets = np.arange(-half, half, config.sample)
    dr, dc = np.meshgrid(offsets, offsets, indexing="ij")
    rows = np.clip(centres[:, 0:1] + dr.ravel()[None, :], 0, h - 1)  # (N, M)
    cols = np.clip(centres[:, 1:2] + dc.ravel()[None, :], 0, w - 1)
    p = points3d[centres[:, 0], centres[:, 1]].astype(np.float64)          # (N, 3)
    n = normals[centres[:, 0], centres[:, 1]].astype(np.float64)
    x = points3d[rows, cols].astype(np.float64) - p[:, None, :]           # (N, M, 3)
    beta = np.einsum("nmk,nk->nm", x, n)
    alpha = np.sqrt(np.maximum(np.einsum("nmk,nmk->nm", x, x) - beta ** 2, 0.0))
    r = config.radius
    ia = np.floor(alpha / r * config.radius_bins)
    ib = np.floor((beta + r) / (2 * r) * config.depth_bins)
    ok = (np.isfinite(ia) & np.isfinite(ib) & (ia >= 0) & (ia < config.radius_bins)
          & (ib >= 0) & (ib < config.depth_bins))
    cell = np.where(ok, ia * config.depth_bins + ib, 0).astype(np.int64)
    flat = (np.arange(len(centres))[:, None] * config.size + cell)[ok]
    hist = np.bincount(flat, minlength=len(centres) * config.size).reshape(len(centres), config.size)
    total = hist.sum(axis=1, keepdims=True)
    return np.divide(hist, total, out=np.zeros(hist.shape), where=total > 0).astype(np.float32)
