"""Lens undistortion exactly as the NYU toolbox does it (Bouguet's ``rect.m`` inverse mapping).

The toolbox's ``undistort.m`` and ``undistort_depth.m`` (nyu-formats.md section 4) compute, for
every pixel of the *undistorted* output image, where it comes from in the distorted input and
interpolate bilinearly there:

1. output pixel ``(u, v)`` in **0-based** coordinates (OpenCV-like, unlike the 1-based
   back-projection that follows in :mod:`nyud.capture.registration`);
2. normalised ray ``x = (u - c_x) / f_x``, ``y = (v - c_y) / f_y`` (skew 0);
3. distortion (Bouguet ``apply_distortion``, OpenCV model with ``k = (k1, k2, p1, p2, k3)``)::

       r2 = x^2 + y^2,  c = 1 + k1 r2 + k2 r2^2 + k3 r2^3
       x_d = x c + 2 p1 x y + p2 (r2 + 2 x^2)
       y_d = y c + p1 (r2 + 2 y^2) + 2 p2 x y

4. source position ``p_x = f_x x_d + c_x``, ``p_y = f_y y_d + c_y``; with
   ``x_0 = floor(p_x)``, ``y_0 = floor(p_y)`` the output is interpolated from the four pixels
   ``(x_0 .. x_0+1, y_0 .. y_0+1)`` only if ``0 <= x_0 <= W-2`` and ``0 <= y_0 <= H-2``;
   otherwise it keeps the initial value (255 in ``undistort``, 0 in ``undistort_depth``).

``undistort_depth`` additionally zeroes the bilinear weights of source pixels flagged in a
noise mask and renormalises the rest (0 when all four are flagged).

The source positions and weights depend only on the intrinsics, so they are computed once per
camera (:func:`undistort_map`, cached) and applied to every frame with a few gathers; OpenCV's
``remap`` is not used because it quantises the bilinear weights to 1/32 pixel, which would not
reproduce the toolbox's values.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from nyud.camera import Intrinsics


@dataclass(frozen=True)
class UndistortMap:
    """Precomputed inverse mapping of one camera (see the module docstring).

    Attributes
    ----------
    shape
        ``(H, W)`` of the images.
    targets
        Flat (row-major) indices of the output pixels that are interpolated (the others keep
        the initial value).
    sources
        ``(4, n)`` flat indices of the four source pixels of each target: top-left, top-right,
        bottom-left, bottom-right.
    weights
        ``(4, n)`` bilinear weights ``(1-a_y)(1-a_x), (1-a_y)a_x, a_y(1-a_x), a_y a_x``.
    """

    shape: tuple[int, int]
    targets: np.ndarray
    sources: np.ndarray
    weights: np.ndarray


def distort_normalised(x: np.ndarray, y: np.ndarray, intr: Intrinsics) -> tuple[np.ndarray, np.ndarray]:
    """Apply the lens distortion to normalised image coordinates (Bouguet ``apply_distortion``)."""
    r2 = x * x + y * y
    radial = 1.0 + intr.k1 * r2 + intr.k2 * r2 * r2 + intr.k3 * r2 * r2 * r2
    xy2 = 2.0 * x * y
    xd = x * radial + (intr.p1 * xy2 + intr.p2 * (r2 + 2.0 * x * x))
    yd = y * radial + (intr.p1 * (r2 + 2.0 * y * y) + intr.p2 * xy2)
    return xd, yd


@lru_cache(maxsize=16)
def undistort_map(intr: Intrinsics, shape: tuple[int, int] = (480, 640)) -> UndistortMap:
    """The toolbox's inverse undistortion mapping for images of ``shape`` (cached per camera)."""
    height, width = shape
    v, u = np.mgrid[0:height, 0:width].astype(np.float64)
    x = (u - intr.cx) / intr.fx
    y = (v - intr.cy) / intr.fy
    xd, yd = distort_normalised(x, y, intr)
    px = intr.fx * xd + intr.cx
    py = intr.fy * yd + intr.cy
    x0 = np.floor(px)
    y0 = np.floor(py)
    good = (x0 >= 0) & (x0 <= width - 2) & (y0 >= 0) & (y0 <= height - 2)
    targets = np.flatnonzero(good)
    px, py, x0, y0 = px.ravel()[targets], py.ravel()[targets], x0.ravel()[targets], y0.ravel()[targets]
    ax, ay = px - x0, py - y0
    weights = np.stack([(1 - ay) * (1 - ax), (1 - ay) * ax, ay * (1 - ax), ay * ax])
    top_left = (y0 * width + x0).astype(np.intp)
    sources = np.stack([top_left, top_left + 1, top_left + width, top_left + width + 1])
    for array in (targets, sources, weights):
        array.setflags(write=False)
    return UndistortMap(shape=(height, width), targets=targets, sources=sources, weights=weights)


def undistort_image(image: np.ndarray, umap: UndistortMap, init: float = 255.0) -> np.ndarray:
    """Undistort a 2-D image (toolbox ``undistort``): bilinear, ``init`` outside, float64 out."""
    flat = np.asarray(image, dtype=np.float64).ravel()
    out = np.full(flat.size, init, dtype=np.float64)
    s, w = umap.sources, umap.weights
    out[umap.targets] = w[0] * flat[s[0]] + w[1] * flat[s[1]] + w[2] * flat[s[2]] + w[3] * flat[s[3]]
    return out.reshape(umap.shape)


def undistort_depth(image: np.ndarray, umap: UndistortMap, noise_mask: np.ndarray) -> np.ndarray:
    """Undistort depth (toolbox ``undistort_depth``): bilinear ignoring flagged source pixels.

    The weight of every source pixel with ``noise_mask`` true is set to 0 and the remaining
    weights are divided by their sum; the output is 0 where that sum is 0 and outside the
    interpolated region.
    """
    flat = np.asarray(image, dtype=np.float64).ravel()
    noise = np.asarray(noise_mask, dtype=bool).ravel()
    out = np.zeros(flat.size, dtype=np.float64)
    s = umap.sources
    w = np.where(noise[s], 0.0, umap.weights)
    total = w.sum(axis=0)
    value = w[0] * flat[s[0]] + w[1] * flat[s[1]] + w[2] * flat[s[2]] + w[3] * flat[s[3]]
    with np.errstate(invalid="ignore", divide="ignore"):
        out[umap.targets] = np.where(total > 0, value / total, 0.0)
    return out.reshape(umap.shape)
