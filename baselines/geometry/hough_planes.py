"""Plane detection by a normal-voting Hough transform and greedy set selection (thesis section 8.2).

The plane set ``H`` minimises (eqs. 8.1-8.2)::

    E(H) = sum_i f_i(H) + lambda |H|,     f_i(H) = min( min_{h in H} delta(p_i, h), lambda_b )

with ``delta = 0`` when point ``p_i`` lies on plane ``h`` and infinity otherwise: every point
no plane explains costs ``lambda_b``, every plane ``lambda``. Adding plane ``h`` to ``H``
lowers ``E`` by ``lambda_b * (points h newly explains) - lambda``, so the greedy of section
8.2.1 repeatedly adds the candidate that newly explains the most points while that count
exceeds ``lambda / lambda_b`` (:func:`plane_set_energy` evaluates eq. 8.1 directly).

Candidates come from a Hough accumulator over azimuth, elevation and offset: each point votes
once, with its own normal ``n`` (azimuth ``atan2(n_y, n_x)`` in A = 128 bins over
``[-pi, pi)``, elevation ``asin(n_z)`` in E = 64 bins over ``[-pi/2, pi/2]``) and offset
``rho = n . p`` in bins 5 cm apart between the extreme offsets (footnote 1). Local maxima of the
accumulator (3 x 3 x 3 non-maximum suppression) are the candidates; each is refined by a
least-squares fit to its voters.

A point is on a plane ``(n_h, rho_h)`` when it is unassigned, its planar disparity
``|n_h . p - rho_h|`` is below 0.1 and its angular disparity ``1 - n_h . n_p`` is below 0.1
(footnote 2; the thesis gives no units: we read the planar disparity in metres and the angular
one as a cosine distance, the reading of the released code's ``1 - |n . n_p| < 0.1``). Every
accepted plane is split into its connected components on the image grid (8-connectivity), and
components smaller than ``min_points`` are dropped (the heuristic of section 8.2.1).

Normals must be oriented consistently (towards the camera, as depth-map normals are), so that a
plane seen from one side gathers its votes in one cell.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage


@dataclass(frozen=True)
class HoughPlaneConfig:
    azimuth_bins: int = 128       # A (footnote 1)
    elevation_bins: int = 64      # E (footnote 1)
    offset_step: float = 0.05     # metres between offset bin edges (footnote 1)
    planar_disparity: float = 0.1  # footnote 2 (metres, our reading)
    angular_disparity: float = 0.1  # footnote 2 (1 - cos, our reading)
    #: lambda / lambda_b: a plane must newly explain more points than this (eq. 8.1; ours)
    min_points: int = 600
    max_planes: int = 20
    max_candidates: int = 200


@dataclass(frozen=True)
class DetectedPlane:
    normal: np.ndarray     # (3,) unit
    offset: float          # n . p = offset on the plane
    points: np.ndarray     # (K,) indices of its points
    votes: int


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def hough_candidates(points: np.ndarray, normals: np.ndarray,
                     config: HoughPlaneConfig) -> list[tuple[np.ndarray, float, int]]:
    """``[(normal, offset, votes)]`` of the accumulator's local maxima, most votes first."""
    n = _unit(np.asarray(normals, np.float64))
    p = np.asarray(points, np.float64)
    az = np.arctan2(n[:, 1], n[:, 0])
    el = np.arcsin(np.clip(n[:, 2], -1, 1))
    rho = np.einsum("ij,ij->i", n, p)
    a_bin = np.clip(((az + np.pi) / (2 * np.pi) * config.azimuth_bins).astype(np.int64), 0, config.azimuth_bins - 1)
    e_bin = np.clip(((el + np.pi / 2) / np.pi * config.elevation_bins).astype(np.int64), 0, config.elevation_bins - 1)
    lo = float(rho.min())
    d_bins = int(np.floor((float(rho.max()) - lo) / config.offset_step)) + 1
    d_bin = np.clip(((rho - lo) / config.offset_step).astype(np.int64), 0, d_bins - 1)
    flat = (a_bin * config.elevation_bins + e_bin) * d_bins + d_bin
    acc = np.bincount(flat, minlength=config.azimuth_bins * config.elevation_bins * d_bins)
    acc = acc.reshape(config.azimuth_bins, config.elevation_bins, d_bins)
    peaks = (acc > 0) & (acc == ndimage.maximum_filter(acc, size=3, mode=("wrap", "nearest", "nearest")))
    cells = np.flatnonzero(peaks.reshape(-1))
    cells = cells[np.argsort(-acc.reshape(-1)[cells], kind="stable")][: config.max_candidates]
    # the voters of every cell at once: points sorted by cell, each cell a contiguous run
    order = np.argsort(flat, kind="stable")
    starts = np.searchsorted(flat[order], cells, side="left")
    ends = np.searchsorted(flat[order], cells, side="right")
    out = []
    for cell, a, b in zip(cells, starts, ends):
        voters = order[a:b]
        normal, offset = _fit_plane(p[voters], n[voters])
        out.append((normal, offset, int(acc.reshape(-1)[cell])))
    return out


def _fit_plane(points: np.ndarray, normals: np.ndarray) -> tuple[np.ndarray, float]:
    """Least-squares plane through the voters, its normal on the voters' side."""
    mean_normal = _unit(normals.mean(axis=0))
    if len(points) < 3:
        return mean_normal, float(mean_normal @ points.mean(axis=0))
    centre = points.mean(axis=0)
    normal = np.linalg.svd(points - centre, full_matrices=False)[2][-1]
    if normal @ mean_normal < 0:
        normal = -normal
    return normal, float(normal @ centre)


def on_plane(points: np.ndarray, normals: np.ndarray, normal: np.ndarray, offset: float,
             config: HoughPlaneConfig) -> np.ndarray:
    """Footnote 2's association test (module docstring), ignoring assignment."""
    planar = np.abs(points @ normal - offset) < config.planar_disparity
    angular = 1.0 - normals @ normal < config.angular_disparity
    return planar & angular


def detect_planes(points: np.ndarray, normals: np.ndarray, config: HoughPlaneConfig | None = None,
                  *, pixels: np.ndarray | None = None, shape: tuple[int, int] | None = None) -> list[DetectedPlane]:
    """Greedy plane set selection of eq. 8.1 over the Hough candidates (module docstring).

    ``pixels`` ``(N, 2)`` (row, col) and ``shape`` give each point's image position for the
    connected-component split; without them the planes are not split.
    """
    config = config or HoughPlaneConfig()
    p = np.asarray(points, np.float64)
    n = _unit(np.asarray(normals, np.float64))
    if len(p) == 0:
        return []
    candidates = hough_candidates(p, n, config)
    masks = [on_plane(p, n, normal, offset, config) for normal, offset, _ in candidates]
    free = np.ones(len(p), dtype=bool)
    planes: list[DetectedPlane] = []
    remaining = list(range(len(candidates)))
    while remaining and len(planes) < config.max_planes:
        gains = [int((masks[k] & free).sum()) for k in remaining]
        best = int(np.argmax(gains))
        if gains[best] <= config.min_points:
            break
        k = remaining.pop(best)
        members = np.flatnonzero(masks[k] & free)
        normal, offset = _fit_plane(p[members], n[members])
        for part in _components(members, pixels, shape):
            free[part] = False  # explained, even when its component is too small to keep
            if part.size > config.min_points:
                planes.append(DetectedPlane(normal, offset, part, candidates[k][2]))
    return planes


def _components(members: np.ndarray, pixels: np.ndarray | None, shape) -> list[np.ndarray]:
    if pixels is None or shape is None:
        return [members]
    mask = np.zeros(shape, dtype=bool)
    rows, cols = pixels[members, 0], pixels[members, 1]
    mask[rows, cols] = True
    labels, count = ndimage.label(mask, structure=np.ones((3, 3)))
    owner = labels[rows, cols]
    return [members[owner == c] for c in range(1, count + 1)]


def plane_set_energy(points: np.ndarray, normals: np.ndarray, planes: list[tuple[np.ndarray, float]],
                     config: HoughPlaneConfig, *, lambda_b: float = 1.0) -> float:
    """Eq. 8.1 for a plane set (``delta`` by footnote 2's test, ``lambda = min_points * lambda_b``)."""
    p, n = np.asarray(points, np.float64), _unit(np.asarray(normals, np.float64))
    explained = np.zeros(len(p), dtype=bool)
    for normal, offset in planes:
        explained |= on_plane(p, n, np.asarray(normal), float(offset), config)
    return float(lambda_b * (~explained).sum() + config.min_points * lambda_b * len(planes))
