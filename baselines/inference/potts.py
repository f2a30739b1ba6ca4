"""Pairwise energies with a spatially varying Potts term (thesis eqs. 4.1, 4.4), on any graph.

.. math::

   E(\\mathbf y) = \\sum_n U_{n, y_n} + \\sum_{e = (i, j)} w_e \\, [y_i \\ne y_j]

with ``U`` an ``(N, L)`` unary cost table, ``edges`` an ``(E, 2)`` list of neighbouring
variables and ``w`` their non-negative Potts weights (``eta(i, j)`` of eq. 4.5). A pixel grid is
the special case built by :meth:`PottsEnergy.on_grid` from an ``(H, W, L)`` unary table and
:func:`grid_edges`; its labellings then have shape ``(H, W)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: neighbour offsets ``(drow, dcol)`` of each connectivity; every undirected pair appears once
GRID_OFFSETS = {
    4: ((0, 1), (1, 0)),
    8: ((0, 1), (1, 0), (1, 1), (1, -1)),
}


def grid_edges(shape: tuple[int, int], *, connectivity: int = 4) -> np.ndarray:
    """The ``(E, 2)`` neighbour pairs of an ``(H, W)`` pixel grid in row-major node numbering.

    Edges come grouped by offset in the order of :data:`GRID_OFFSETS` (4: right, down; 8: also
    down-right, down-left), each group in row-major order of its first pixel, so a per-edge
    weight array can be built with the same slicing (:func:`grid_pairs`).

    >>> grid_edges((2, 2)).tolist()
    [[0, 1], [2, 3], [0, 2], [1, 3]]
    """
    if connectivity not in GRID_OFFSETS:
        raise ValueError(f"connectivity must be 4 or 8, got {connectivity}")
    h, w = (int(s) for s in shape)
    index = np.arange(h * w, dtype=np.int64).reshape(h, w)
    parts = [np.stack([a.ravel(), b.ravel()], axis=1) for a, b in grid_pairs(index, connectivity=connectivity)]
    return np.concatenate(parts, axis=0) if parts else np.zeros((0, 2), np.int64)


def grid_pairs(image: np.ndarray, *, connectivity: int = 4) -> list[tuple[np.ndarray, np.ndarray]]:
    """``[(first, second), ...]``: the values of ``image`` (``(H, W, ...)``) at both ends of the
    edges of each offset, in :func:`grid_edges` order (so ``np.concatenate`` of a per-pair
    function over them gives a per-edge array)."""
    h, w = image.shape[:2]
    out = []
    for dr, dc in GRID_OFFSETS[connectivity]:
        r0, r1 = 0, h - dr
        c0, c1 = max(0, -dc), w - max(0, dc)
        first = image[r0:r1, c0:c1]
        second = image[r0 + dr:r1 + dr, c0 + dc:c1 + dc]
        out.append((first, second))
    return out


def grid_offset_of_edges(shape: tuple[int, int], *, connectivity: int = 4) -> np.ndarray:
    """Per edge of :func:`grid_edges`, the index of its offset in ``GRID_OFFSETS[connectivity]``."""
    h, w = shape
    sizes = [(h - dr) * (w - abs(dc)) for dr, dc in GRID_OFFSETS[connectivity]]
    return np.repeat(np.arange(len(sizes)), sizes)


def _frozen(a: np.ndarray, dtype) -> np.ndarray:
    out = np.array(a, dtype=dtype, copy=True)
    out.setflags(write=False)
    return out


@dataclass(frozen=True)
class PottsEnergy:
    """``E(y) = sum_n unary[n, y_n] + sum_e weights[e] [y_i != y_j]`` (module docstring).

    Attributes
    ----------
    unary
        ``(N, L)`` float costs (finite).
    edges
        ``(E, 2)`` int pairs of variable indices ``i != j``.
    weights
        ``(E,)`` non-negative Potts weights.
    shape
        Shape of a labelling (``(N,)``, or ``(H, W)`` for a grid); ``prod(shape) == N``.

    The arrays are private read-only copies, so the caller's arrays are never modified.
    """

    unary: np.ndarray
    edges: np.ndarray
    weights: np.ndarray
    shape: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        unary = np.asarray(self.unary, dtype=np.float64)
        if unary.ndim != 2 or unary.shape[1] < 1:
            raise ValueError(f"unary must be (N, L) with L >= 1, got shape {unary.shape}")
        if not np.all(np.isfinite(unary)):
            raise ValueError("unary costs must be finite")
        edges = np.asarray(self.edges, dtype=np.int64).reshape(-1, 2)
        weights = np.broadcast_to(np.asarray(self.weights, dtype=np.float64), (len(edges),))
        n = unary.shape[0]
        if len(edges) and (edges.min() < 0 or edges.max() >= n or np.any(edges[:, 0] == edges[:, 1])):
            raise ValueError("edges must join two different variables 0..N-1")
        if not np.all(np.isfinite(weights)) or np.any(weights < 0):
            raise ValueError("Potts weights must be finite and >= 0 (alpha-expansion needs a metric)")
        shape = tuple(int(s) for s in self.shape) if self.shape else (n,)
        if int(np.prod(shape)) != n:
            raise ValueError(f"shape {shape} does not hold N = {n} variables")
        object.__setattr__(self, "unary", _frozen(unary, np.float64))
        object.__setattr__(self, "edges", _frozen(edges, np.int64))
        object.__setattr__(self, "weights", _frozen(weights, np.float64))
        object.__setattr__(self, "shape", shape)

    @classmethod
    def on_grid(cls, unary: np.ndarray, weights: np.ndarray | float = 1.0, *,
                connectivity: int = 4) -> PottsEnergy:
        """A grid energy from ``(H, W, L)`` unaries and per-edge weights in :func:`grid_edges` order
        (a scalar: the same weight on every edge)."""
        unary = np.asarray(unary)
        if unary.ndim != 3:
            raise ValueError(f"grid unary must be (H, W, L), got shape {unary.shape}")
        h, w, n_labels = unary.shape
        return cls(unary=unary.reshape(h * w, n_labels), edges=grid_edges((h, w), connectivity=connectivity),
                   weights=weights, shape=(h, w))

    @property
    def n_labels(self) -> int:
        return int(self.unary.shape[1])

    def flat(self, labels: np.ndarray) -> np.ndarray:
        """``labels`` checked (shape, range) and flattened to ``(N,)`` int64."""
        labels = np.asarray(labels)
        if labels.shape != self.shape and labels.shape != (self.unary.shape[0],):
            raise ValueError(f"labels must have shape {self.shape}, got {labels.shape}")
        flat = labels.reshape(-1).astype(np.int64)
        if flat.size and (flat.min() < 0 or flat.max() >= self.n_labels):
            raise ValueError(f"labels must lie in 0..{self.n_labels - 1}")
        return flat

    def energy(self, labels: np.ndarray) -> float:
        """Eq. 4.1 with the Potts term of eq. 4.4, evaluated directly."""
        y = self.flat(labels)
        unary = self.unary[np.arange(y.size), y].sum()
        cut = y[self.edges[:, 0]] != y[self.edges[:, 1]]
        return float(unary + self.weights[cut].sum())
