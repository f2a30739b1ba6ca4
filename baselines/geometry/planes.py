"""RANSAC plane fitting with point-to-plane distance and normal agreement (thesis Figure 7.1).

Planes are found one after another on the points not yet explained. Each round draws
``hypotheses`` random point triples at once (vectorised), scores every candidate plane
``n . p + d = 0`` on a random subsample by counting points with

    |n . p + d| < distance    and    |n . n_p| > cos(max_angle)

(point-to-plane distance and agreement of the point's own surface normal ``n_p``), then
refits the best candidate to all its inliers by least squares (the smallest singular vector of
the centred inliers) and recounts. Rounds stop when the best plane has fewer than
``min_inliers`` points.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Plane:
    """A plane ``normal . p + offset = 0`` (unit normal) and the indices of its inliers."""

    normal: np.ndarray
    offset: float
    inliers: np.ndarray

    @property
    def size(self) -> int:
        return int(self.inliers.size)

    def distance(self, points: np.ndarray) -> np.ndarray:
        """Signed point-to-plane distances of ``(..., 3)`` points."""
        return points @ self.normal + self.offset


def fit_plane(points: np.ndarray) -> tuple[np.ndarray, float, np.ndarray]:
    """Least-squares plane through ``(N, 3)`` points: unit normal, offset, and residuals.

    The normal is the right singular vector of the smallest singular value of the centred
    points; residuals are signed point-to-plane distances.
    """
    centre = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - centre, full_matrices=False)
    normal = vt[-1]
    offset = float(-normal @ centre)
    return normal, offset, points @ normal + offset


def _inliers(points, normals, normal, offset, distance, cos_angle):
    """Inlier mask; ``distance`` is a scalar or one threshold per point."""
    close = np.abs(points @ normal + offset) < distance
    if normals is not None:
        close &= np.abs(normals @ normal) > cos_angle
    return close


def ransac_planes(points: np.ndarray, normals: np.ndarray | None = None, *, max_planes: int = 8,
                  distance: float = 0.03, max_angle_deg: float = 25.0, min_inliers: int = 2000,
                  hypotheses: int = 256, sample: int = 4000,
                  rng: np.random.Generator | None = None) -> list[Plane]:
    """Find up to ``max_planes`` planes in ``(N, 3)`` points (finite rows only).

    Parameters
    ----------
    points, normals
        ``(N, 3)`` points and their unit normals (``normals=None`` disables the normal test).
    distance
        Point-to-plane inlier threshold (metres): a scalar, or ``(N,)`` one per point (the
        ECCV'12 code's threshold grows with depth, ``0.0075 * Z``, as the Kinect's noise does).
    max_angle_deg
        Largest angle between a point's normal and the plane's for an inlier.
    min_inliers
        A plane with fewer inliers ends the search.
    hypotheses, sample
        Candidate planes per round, and the subsample they are scored on.

    Returns
    -------
    Planes in the order found (largest first, typically); ``inliers`` index ``points``.
    """
    rng = np.random.default_rng(0) if rng is None else rng
    cos_angle = np.cos(np.radians(max_angle_deg))
    remaining = np.flatnonzero(np.isfinite(points).all(axis=1)
                               & (np.isfinite(normals).all(axis=1) if normals is not None else True))
    per_point = np.ndim(distance) > 0
    dist_of = (lambda idx: np.asarray(distance)[idx]) if per_point else (lambda idx: distance)
    planes: list[Plane] = []
    for _ in range(max_planes):
        if remaining.size < max(3, min_inliers):
            break
        sub = remaining if remaining.size <= sample else rng.choice(remaining, sample, replace=False)
        p = points[sub]
        triples = rng.integers(0, len(sub), size=(hypotheses, 3))
        a, b, c = p[triples[:, 0]], p[triples[:, 1]], p[triples[:, 2]]
        n = np.cross(b - a, c - a)
        norm = np.linalg.norm(n, axis=1)
        ok = norm > 1e-9
        if not ok.any():
            break
        n = n[ok] / norm[ok, None]
        d = -np.einsum("hc,hc->h", n, a[ok])
        score = np.abs(p @ n.T + d) < (dist_of(sub)[:, None] if per_point else distance)
        if normals is not None:
            score &= np.abs(normals[sub] @ n.T) > cos_angle
        best = int(np.argmax(score.sum(axis=0)))
        normal, offset = n[best], float(d[best])
        mask = _inliers(points[remaining], None if normals is None else normals[remaining],
                        normal, offset, dist_of(remaining), cos_angle)
        if mask.sum() < 3:
            break
        # least-squares refit on the inliers (subsampled: the fit converges long before)
        inl = remaining[mask]
        fit_on = inl if inl.size <= 20000 else rng.choice(inl, 20000, replace=False)
        normal, offset, _ = fit_plane(points[fit_on].astype(np.float64))
        mask = _inliers(points[remaining], None if normals is None else normals[remaining],
                        normal, offset, dist_of(remaining), cos_angle)
        if mask.sum() < min_inliers:
            break
        planes.append(Plane(normal=normal, offset=offset, inliers=remaining[mask]))
        remaining = remaining[~mask]
    return planes
