"""Location priors P(y_i, i) (thesis sections 4.2 and 4.4.2).

**2D prior**: the training label maps averaged per class (one-hot), smoothed with an 11 x 11
Gaussian (OpenCV's sigma for that size, 2.0 px) and each class map normalised to sum to ``1/C``
(a uniform class prior, thesis footnote 2). Frames of another size are resized (nearest) to the
prior's grid; at test time the prior is resized (bilinear) to the frame and renormalised.

**3D prior**: the scene is levelled with the accelerometer's pitch and roll
(:mod:`nyud.capture.gravity`, rotation ``A``: ``P_L = A P_cam``, ``y_L`` along gravity), and each
pixel gets room coordinates (:func:`room_coordinates`):

- ``h = -y_L``: height relative to the horizon (the camera's level), metres;
- ``omega = atan2(x_L, z_L)``: angle about the vertical axis, radians;
- ``r = hypot(x_L, z_L)``: horizontal distance from the camera, metres;
- ``z~ = r / max_column(r)``: relative depth, the farthest point of each image column being the
  room boundary (section 4.2: "the furthest point has relative depth 1", a cylinder of radius 1).

Histograms over ``(h, omega, z~)`` count the training pixels of each class; the z~ bins are
non-linear, fine near the boundary and coarse in the middle (the thesis prints no edges; ours are
:data:`RELATIVE_DEPTH_EDGES`). **3D (abs)** uses ``(h, omega, r)`` with linear ``r`` bins
(:data:`ABSOLUTE_RANGE_EDGES`) instead of the normalised depth. Values beyond the outer edges fall
in the outer bins. Each class histogram is normalised to sum to ``1/C``; a pixel without depth
gets ``1/(C B)`` for every class (``B`` bins), i.e. no preference.

Both priors add a floor of ``1e-3`` of the uniform value before normalising, so that
``-log P`` stays finite for class/location pairs never seen in training (our choice).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import cv2
import numpy as np

#: height bins (metres relative to the horizon): 0.25 m from -2 to +2
HEIGHT_EDGES = tuple(np.round(np.linspace(-2.0, 2.0, 17), 4).tolist())
#: angle about the vertical (radians): the Kinect's ~57 degree field of view in 8 bins
ANGLE_EDGES = tuple(np.round(np.linspace(-0.5, 0.5, 9), 4).tolist())
#: relative depth z~: coarse in the room's interior, fine near the boundary z~ = 1
RELATIVE_DEPTH_EDGES = (0.0, 0.3, 0.55, 0.7, 0.8, 0.87, 0.92, 0.95, 0.97, 0.985, 1.0)
#: absolute horizontal distance (metres) for "3D priors (abs)": 0.5 m bins to 7 m
ABSOLUTE_RANGE_EDGES = tuple(np.round(np.linspace(0.0, 7.0, 15), 4).tolist())
FLOOR = 1e-3


@dataclass(frozen=True)
class RoomCoordinates:
    """Per-pixel ``(H, W)`` room coordinates (module docstring); NaN where there is no depth."""

    height: np.ndarray
    angle: np.ndarray
    range: np.ndarray
    relative_depth: np.ndarray


def column_relative_depth(distance: np.ndarray) -> np.ndarray:
    """``distance / max over its image column`` (NaN-aware; a column without depth stays NaN)."""
    d = np.asarray(distance, np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        col_max = np.nanmax(np.where(np.isfinite(d), d, -np.inf), axis=0)
        return d / np.where(col_max > 0, col_max, np.nan)[None, :]


def room_coordinates(points3d: np.ndarray, alignment: np.ndarray) -> RoomCoordinates:
    """Levelled room coordinates of an ``(H, W, 3)`` camera-frame point image.

    ``alignment`` is the camera -> level rotation (``Gravity.alignment_rgb`` for registered depth).
    """
    level = np.einsum("ij,hwj->hwi", np.asarray(alignment, np.float64), points3d.astype(np.float64))
    x, y, z = level[..., 0], level[..., 1], level[..., 2]
    distance = np.hypot(x, z)
    return RoomCoordinates(height=-y, angle=np.arctan2(x, z), range=distance,
                           relative_depth=column_relative_depth(distance))


def _bin(values: np.ndarray, edges: tuple[float, ...]) -> np.ndarray:
    # interior edges only, so values beyond the outer edges fall in the outer bins
    return np.digitize(values, np.asarray(edges[1:-1]), right=False)


@dataclass(frozen=True)
class Prior3DConfig:
    relative: bool = True
    height_edges: tuple[float, ...] = HEIGHT_EDGES
    angle_edges: tuple[float, ...] = ANGLE_EDGES
    relative_depth_edges: tuple[float, ...] = RELATIVE_DEPTH_EDGES
    absolute_range_edges: tuple[float, ...] = ABSOLUTE_RANGE_EDGES

    @property
    def depth_edges(self) -> tuple[float, ...]:
        return self.relative_depth_edges if self.relative else self.absolute_range_edges

    @property
    def shape(self) -> tuple[int, int, int]:
        return (len(self.height_edges) - 1, len(self.angle_edges) - 1, len(self.depth_edges) - 1)


def bin_index(coords: RoomCoordinates, config: Prior3DConfig) -> np.ndarray:
    """``(H, W)`` flat histogram bin of each pixel (``-1`` where there is no depth)."""
    third = coords.relative_depth if config.relative else coords.range
    valid = np.isfinite(coords.height) & np.isfinite(coords.angle) & np.isfinite(third)
    nh, na, nd = config.shape
    hb = _bin(np.nan_to_num(coords.height), config.height_edges)
    ab = _bin(np.nan_to_num(coords.angle), config.angle_edges)
    db = _bin(np.nan_to_num(third), config.depth_edges)
    return np.where(valid, (hb * na + ab) * nd + db, -1)


def normalise_per_class(counts: np.ndarray) -> np.ndarray:
    """``(C, ...)`` non-negative counts -> each class sums to ``1/C`` (with the :data:`FLOOR`)."""
    c = counts.shape[0]
    flat = counts.reshape(c, -1).astype(np.float64)
    n = flat.shape[1]
    mass = flat / np.maximum(flat.sum(axis=1, keepdims=True), 1e-300)
    mass = (mass + FLOOR / n) / (1.0 + FLOOR)  # every class map then sums to 1 exactly
    mass[flat.sum(axis=1) == 0] = 1.0 / n      # a class never seen: uniform
    return (mass / c).reshape(counts.shape)


def fit_prior3d(frames: Iterable[tuple[np.ndarray, np.ndarray]], n_classes: int,
                config: Prior3DConfig) -> np.ndarray:
    """``(C, nh, na, nd)`` 3D prior from ``(bin map, label map)`` pairs (0 = unlabelled), streamed."""
    size = int(np.prod(config.shape))
    counts = np.zeros((n_classes, size), np.float64)
    for b, y in frames:
        keep = (b >= 0) & (y > 0)
        counts += np.bincount((y[keep].astype(np.int64) - 1) * size + b[keep],
                              minlength=n_classes * size).reshape(n_classes, size)
    return normalise_per_class(counts.reshape((n_classes,) + config.shape))


def lookup_prior3d(prior: np.ndarray, bins: np.ndarray) -> np.ndarray:
    """``(H, W, C)`` P(y_i = c, i) of each pixel (``1/(C B)`` where there is no depth)."""
    c = prior.shape[0]
    flat = prior.reshape(c, -1)
    out = flat[:, np.maximum(bins, 0)].transpose(1, 2, 0)
    out[bins < 0] = 1.0 / flat.size
    return out


def fit_prior2d(labels: Iterable[np.ndarray], n_classes: int, shape: tuple[int, int] | None = None) -> np.ndarray:
    """``(C, H, W)`` 2D prior: mean one-hot label maps (streamed; the first map's size unless
    ``shape`` is given), 11x11 Gaussian, each class summing to 1/C."""
    counts, frames = None, 0
    for y in labels:
        if counts is None:
            shape = tuple(y.shape) if shape is None else tuple(shape)
            counts = np.zeros((n_classes,) + shape, np.float64)
        if y.shape != shape:
            y = cv2.resize(y.astype(np.uint16), (shape[1], shape[0]), interpolation=cv2.INTER_NEAREST)
        flat = np.bincount(y.ravel().astype(np.int64), minlength=n_classes + 1)  # cheap skip of absent classes
        for c in np.flatnonzero(flat[1:n_classes + 1]):
            counts[c] += y == c + 1
        frames += 1
    if counts is None:
        raise ValueError("no label maps")
    counts /= frames
    smooth = np.stack([cv2.GaussianBlur(m, (11, 11), 0, borderType=cv2.BORDER_REPLICATE) for m in counts])
    return normalise_per_class(smooth)


def lookup_prior2d(prior: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """``(H, W, C)`` 2D prior at a frame's size (bilinear resize, renormalised to 1/C per class)."""
    if prior.shape[1:] == tuple(shape):
        return prior.transpose(1, 2, 0).copy()
    maps = np.stack([cv2.resize(m, (shape[1], shape[0]), interpolation=cv2.INTER_LINEAR) for m in prior])
    maps = maps / maps.reshape(len(maps), -1).sum(axis=1)[:, None, None] / len(maps)
    return maps.transpose(1, 2, 0)
