"""Region adjacency of a label image, down to the pixel edges that separate two regions.

A *boundary element* is a pair of 4-neighbouring pixels ``(p, q)`` in different regions. Each
adjacent region pair ``(a, b)`` (``a < b``) is one edge of the region adjacency graph; its
boundary is the set of its boundary elements. Everything the merge features need along a
boundary (mean boundary probability, length, orientation, colours on each side) is a sum over
these elements, computed here once and aggregated with ``np.bincount``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nyud.errors import ValidationError


@dataclass(frozen=True)
class Adjacency:
    """The adjacency of ``labels`` (``(H, W)`` ints ``0..R-1``, every pixel labelled).

    Attributes
    ----------
    n_regions
        ``R``.
    edges
        ``(E, 2)`` int64, ``a < b``: the adjacent region pairs, sorted.
    element_edge
        ``(M,)`` edge index of each boundary element.
    element_p, element_q
        ``(M,)`` flat pixel indices of its two pixels; ``labels[p] == edges[e, 0]`` (the smaller
        region) and ``labels[q] == edges[e, 1]``.
    element_vertical
        ``(M,)`` bool: the two pixels are vertical neighbours (the boundary runs horizontally).
    """

    n_regions: int
    shape: tuple[int, int]
    edges: np.ndarray
    element_edge: np.ndarray
    element_p: np.ndarray
    element_q: np.ndarray
    element_vertical: np.ndarray

    @property
    def n_edges(self) -> int:
        return int(self.edges.shape[0])

    def boundary_length(self) -> np.ndarray:
        """``(E,)`` number of boundary elements of each edge."""
        return np.bincount(self.element_edge, minlength=self.n_edges).astype(np.float64)

    def boundary_mean(self, image: np.ndarray) -> np.ndarray:
        """``(E,)`` mean over each boundary of ``(image[p] + image[q]) / 2``."""
        flat = np.asarray(image, np.float64).ravel()
        v = 0.5 * (flat[self.element_p] + flat[self.element_q])
        return np.bincount(self.element_edge, v, minlength=self.n_edges) / np.maximum(self.boundary_length(), 1)

    def neighbours(self) -> list[np.ndarray]:
        """Per region, its adjacent regions."""
        both = np.concatenate([self.edges, self.edges[:, ::-1]])
        order = np.argsort(both[:, 0], kind="stable")
        both = both[order]
        bounds = np.searchsorted(both[:, 0], np.arange(self.n_regions + 1))
        return [both[bounds[r]:bounds[r + 1], 1] for r in range(self.n_regions)]


def region_adjacency(labels: np.ndarray, n_regions: int | None = None) -> Adjacency:
    """The :class:`Adjacency` of a label image (4-connectivity)."""
    labels = np.asarray(labels)
    if labels.ndim != 2 or labels.dtype.kind not in "iu":
        raise ValidationError("labels must be a 2-D integer image", field="labels", expected="(H, W) int",
                              got=f"{labels.shape} {labels.dtype}")
    h, w = labels.shape
    flat = labels.ravel().astype(np.int64)
    n = int(flat.max()) + 1 if n_regions is None and flat.size else int(n_regions or 0)
    idx = np.arange(h * w).reshape(h, w)
    ps, qs, vert = [], [], []
    for p_idx, q_idx, is_vertical in ((idx[:, :-1], idx[:, 1:], False), (idx[:-1, :], idx[1:, :], True)):
        p = p_idx.ravel()
        q = q_idx.ravel()
        differ = flat[p] != flat[q]
        ps.append(p[differ])
        qs.append(q[differ])
        vert.append(np.full(int(differ.sum()), is_vertical))
    p = np.concatenate(ps)
    q = np.concatenate(qs)
    vertical = np.concatenate(vert)
    lp, lq = flat[p], flat[q]
    swap = lp > lq
    p, q = np.where(swap, q, p), np.where(swap, p, q)
    a, b = np.minimum(lp, lq), np.maximum(lp, lq)
    key = a * n + b
    uniq, inverse = np.unique(key, return_inverse=True)
    edges = np.stack([uniq // n, uniq % n], axis=1) if uniq.size else np.zeros((0, 2), np.int64)
    return Adjacency(n, (h, w), edges.astype(np.int64), inverse.astype(np.int64), p, q, vertical)


def relabel_sequential(labels: np.ndarray) -> tuple[np.ndarray, int]:
    """Labels renumbered ``0..K-1`` in order of value (``np.unique`` order), and ``K``."""
    flat = np.asarray(labels).ravel()
    if flat.size and flat.dtype.kind in "iu":
        lo, hi = int(flat.min()), int(flat.max())
        if lo >= 0 and hi < 4 * flat.size + 1024:  # small non-negative ids: a lookup table, no sort
            flat = flat.astype(np.intp, copy=False)
            present = np.bincount(flat, minlength=hi + 1) > 0
            table = np.cumsum(present) - 1
            return table[flat].reshape(np.shape(labels)).astype(np.int64), int(present.sum())
    uniq, inverse = np.unique(flat, return_inverse=True)
    return inverse.reshape(np.shape(labels)).astype(np.int64), int(uniq.size)
