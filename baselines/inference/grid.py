"""Binary labellings of an image grid: grid edges, the Ising energy and its exact minimum.

A grid of ``H x W`` nodes is numbered row-major (``p = r * W + c``). Its edges are listed once,
``i < j``, in a fixed order: first the horizontal edges ``(p, p + 1)``, then the vertical ones
``(p, p + W)``, then (8-connectivity only) the two diagonals ``(p, p + W + 1)`` and
``(p, p + W - 1)``. Every edge-indexed array of this package (edge weights, edge groups) refers
to that order.

A binary energy with non-negative pairwise weights,

    E(x) = sum_i U_i(x_i) + sum_(ij) w_ij [x_i != x_j],    x_i in {0, 1},  w_ij >= 0,

is submodular, and :func:`minimise_binary` finds its exact minimum with one s-t min cut
(PyMaxflow's Boykov-Kolmogorov solver).
"""

from __future__ import annotations

from dataclasses import dataclass

import maxflow
import numpy as np

from nyud.baselines.inference import potts
from nyud.errors import ValidationError

#: finite stand-in for an infinite unary cost (larger than any sum of edge weights we build)
HARD = 1e12


@dataclass(frozen=True)
class GridEdges:
    """The edges of an ``(H, W)`` grid in the module's fixed order."""

    shape: tuple[int, int]
    i: np.ndarray  # (E,) int64, the lower node index
    j: np.ndarray  # (E,) int64, the higher node index
    #: edge kind: 0 horizontal, 1 vertical, 2 and 3 diagonal
    kind: np.ndarray

    @property
    def count(self) -> int:
        return int(self.i.size)

    def midpoints(self) -> np.ndarray:
        """``(E, 2)`` float ``(row, col)`` of each edge's midpoint."""
        w = self.shape[1]
        ri, ci = np.divmod(self.i, w)
        rj, cj = np.divmod(self.j, w)
        return np.stack([(ri + rj) / 2.0, (ci + cj) / 2.0], axis=1)

    def cut(self, labels: np.ndarray) -> np.ndarray:
        """``(E,)`` bool: the edges whose two ends carry different labels."""
        flat = np.asarray(labels).reshape(-1)
        return flat[self.i] != flat[self.j]


def grid_edges(shape: tuple[int, int], *, connectivity: int = 4) -> GridEdges:
    """All edges of a 4- or 8-connected grid, in :func:`nyud.baselines.inference.potts.grid_edges`
    order (see the module docstring)."""
    if connectivity not in (4, 8):
        raise ValidationError("grid connectivity must be 4 or 8", field="connectivity",
                              expected="4 or 8", got=connectivity)
    h, w = (int(s) for s in shape)
    pairs = potts.grid_edges((h, w), connectivity=connectivity)
    kind = potts.grid_offset_of_edges((h, w), connectivity=connectivity).astype(np.int8)
    # the down-left diagonal starts at the higher index; store every edge as (low, high)
    lo, hi = pairs.min(axis=1), pairs.max(axis=1)
    return GridEdges((h, w), lo, hi, kind)


def binary_energy(cost0: np.ndarray, cost1: np.ndarray, edges: GridEdges, weights: np.ndarray,
                  labels: np.ndarray) -> float:
    """``sum_i U_i(x_i) + sum_ij w_ij [x_i != x_j]`` evaluated directly."""
    x = np.asarray(labels).reshape(-1).astype(bool)
    unary = np.where(x, np.asarray(cost1).reshape(-1), np.asarray(cost0).reshape(-1)).sum()
    return float(unary + np.asarray(weights)[edges.cut(x)].sum())


def minimise_binary(cost0: np.ndarray, cost1: np.ndarray, edges: GridEdges,
                    weights: np.ndarray) -> np.ndarray:
    """Exact minimiser of the submodular binary grid energy (module docstring), ``(H, W)`` bool.

    ``cost0``/``cost1`` are the ``(H, W)`` unary costs of labels 0 and 1 (use :data:`HARD` for
    a forbidden label); ``weights`` the ``(E,)`` non-negative edge weights of ``edges``.
    Among several minimisers any one may be returned.
    """
    h, w = edges.shape
    weights = np.asarray(weights, dtype=np.float64)
    if weights.shape != (edges.count,) or np.any(weights < 0):
        raise ValidationError("edge weights must be non-negative, one per grid edge",
                              field="weights", expected=f"({edges.count},) >= 0", got=weights.shape)
    graph = maxflow.Graph[float](h * w, edges.count)
    nodes = graph.add_nodes(h * w)
    c0 = np.asarray(cost0, dtype=np.float64).reshape(-1)
    c1 = np.asarray(cost1, dtype=np.float64).reshape(-1)
    # PyMaxflow: a node in the sink segment (get_segment == 1) pays its source capacity.
    # Label 1 = sink segment, so the source capacity is the cost of label 1.
    base = np.minimum(c0, c1)
    graph.add_grid_tedges(nodes, c1 - base, c0 - base)
    live = weights > 0
    if live.any():
        graph.add_edges(edges.i[live], edges.j[live], weights[live], weights[live])
    graph.maxflow()
    return graph.get_grid_segments(nodes).reshape(h, w).astype(bool)
