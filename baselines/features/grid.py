"""The dense descriptor grid of thesis section 4.4.1 and pooling descriptors over superpixels (eq. 4.3).

Grid: patch centres every ``stride`` pixels (thesis: 10), starting ``patch // 2`` pixels in from
the border so that every ``patch`` x ``patch`` patch (thesis: 40) lies inside the image.

Aggregation (eq. 4.3, read as the text says, see thesis-notes.md): the sparse codes ``g_i`` of
the grid points ``i`` inside superpixel ``s`` are summed and L1-normalised,

.. math::  f_s = \\frac{\\sum_{i \\in s} |g_i|}{\\sum_j \\sum_{i \\in s} |g_{ij}|},

so the dimensions of ``f_s`` sum to 1. The codes are OMP coefficients and can be negative; their
absolute values are summed (the printed equation's normaliser is a norm, which only makes the
dimensions sum to 1 for non-negative entries). A superpixel that holds no grid point (they are
small) takes the codes of the grid point nearest its centroid.
"""

from __future__ import annotations

import numpy as np


def grid_points(shape: tuple[int, int], *, stride: int = 10, patch: int = 40) -> np.ndarray:
    """``(N, 2)`` int ``(row, col)`` patch centres of an ``(H, W)`` image.

    >>> grid_points((60, 70), stride=10, patch=40).tolist()
    [[20, 20], [20, 30], [20, 40], [20, 50], [30, 20], [30, 30], [30, 40], [30, 50], [40, 20], [40, 30], [40, 40], [40, 50]]
    """
    h, w = shape
    half = patch // 2
    rows = np.arange(half, h - half + 1, stride)
    cols = np.arange(half, w - half + 1, stride)
    rr, cc = np.meshgrid(rows, cols, indexing="ij")
    return np.stack([rr.ravel(), cc.ravel()], axis=1).astype(np.int64)


def superpixel_descriptors(codes: np.ndarray, points: np.ndarray, superpixels: np.ndarray) -> np.ndarray:
    """Eq. 4.3: ``(S, K)`` L1-normalised sums of ``|codes|`` over each superpixel (module docstring).

    Parameters
    ----------
    codes
        ``(N, K)`` sparse codes of the grid points.
    points
        ``(N, 2)`` ``(row, col)`` of the grid points.
    superpixels
        ``(H, W)`` int map with ids ``0 .. S-1``.
    """
    n_sp = int(superpixels.max()) + 1 if superpixels.size else 0
    k = codes.shape[1]
    out = np.zeros((n_sp, k), np.float64)
    if len(points) == 0:
        return out
    owner = superpixels[points[:, 0], points[:, 1]]
    np.add.at(out, owner, np.abs(codes).astype(np.float64))
    empty = np.flatnonzero(np.bincount(owner, minlength=n_sp) == 0)
    if empty.size:
        # centroid of each empty superpixel -> nearest grid point
        rows, cols = np.indices(superpixels.shape)
        count = np.bincount(superpixels.ravel(), minlength=n_sp).astype(np.float64)
        cy = np.bincount(superpixels.ravel(), weights=rows.ravel(), minlength=n_sp)[empty] / count[empty]
        cx = np.bincount(superpixels.ravel(), weights=cols.ravel(), minlength=n_sp)[empty] / count[empty]
        d2 = (points[None, :, 0] - cy[:, None]) ** 2 + (points[None, :, 1] - cx[:, None]) ** 2
        out[empty] = np.abs(codes[np.argmin(d2, axis=1)])
    total = out.sum(axis=1, keepdims=True)
    return np.divide(out, total, out=np.zeros_like(out), where=total > 0)
