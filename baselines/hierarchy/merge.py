"""Greedy region merging: one generic loop, the edge score injected (style guide shape 9).

:func:`greedy_merge` merges adjacent regions in order of increasing boundary strength (the most
confident merge first) until the weakest remaining boundary exceeds ``threshold``. When two
regions merge, the boundary between the new region and a neighbour ``k`` is the union of the
old boundaries to ``k``; its strength comes from a *linkage* (:data:`LINKAGES`):

- ``max``: the maximum of the pieces' strengths (thesis section 5.2.2: "the composite strength is
  computed as the maximum of the individual boundary strengths"), i.e. complete linkage;
- ``mean``: the length-weighted mean (the mean boundary probability of the merged boundary, as
  in mean-boundary / UCM merging, section 5.4).

The whole merge history is returned as a tree (like higra's ``binary_partition_tree``): node
``n + t`` is made by merge ``t``; its altitude is the merge's strength, max-corrected so
altitudes never decrease rootwards (mean linkage can propose a weaker boundary after a stronger
one). Regions never merged stay roots: the result is a forest when ``threshold`` stops early.
"""

from __future__ import annotations

import heapq
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from nyud.errors import ValidationError


def _max_linkage(w1: float, l1: float, w2: float, l2: float) -> tuple[float, float]:
    return max(w1, w2), l1 + l2


def _mean_linkage(w1: float, l1: float, w2: float, l2: float) -> tuple[float, float]:
    total = l1 + l2
    return (w1 * l1 + w2 * l2) / total if total > 0 else 0.5 * (w1 + w2), total


#: how a merged boundary's strength follows from its two pieces ``(strength, length)``
LINKAGES: dict[str, Callable[[float, float, float, float], tuple[float, float]]] = {
    "max": _max_linkage,
    "mean": _mean_linkage,
}


@dataclass(frozen=True)
class MergeHistory:
    """The merges made by :func:`greedy_merge`.

    ``merges[t] = (a, b)`` are the two nodes merged into node ``n_leaves + t`` at strength
    ``strengths[t]`` (as scored; ``altitudes`` holds the max-corrected values, leaves 0).
    """

    n_leaves: int
    merges: np.ndarray
    strengths: np.ndarray

    @property
    def n_nodes(self) -> int:
        return self.n_leaves + len(self.merges)

    @property
    def parent(self) -> np.ndarray:
        parent = np.full(self.n_nodes, -1, dtype=np.int64)
        for t, (a, b) in enumerate(self.merges):
            parent[a] = parent[b] = self.n_leaves + t
        return parent

    @property
    def altitudes(self) -> np.ndarray:
        alt = np.zeros(self.n_nodes)
        for t, (a, b) in enumerate(self.merges):
            alt[self.n_leaves + t] = max(float(self.strengths[t]), alt[a], alt[b])
        return alt

    def labels(self, *, upto: int | None = None) -> np.ndarray:
        """The region (0..K-1, in order of the smallest leaf) of each leaf after ``upto`` merges."""
        upto = len(self.merges) if upto is None else upto
        root = np.arange(self.n_nodes)
        for t in range(upto):
            a, b = self.merges[t]
            root[a] = root[b] = self.n_leaves + t
        # follow each leaf to its top node
        top = np.arange(self.n_leaves)
        changed = True
        while changed:
            nxt = root[top]
            changed = bool(np.any(nxt != top))
            top = nxt
        _, inverse = np.unique(top, return_inverse=True)
        return inverse.astype(np.int64)


def greedy_merge(n_regions: int, edges: np.ndarray, strengths: np.ndarray, *,
                 lengths: np.ndarray | None = None, threshold: float = np.inf,
                 linkage: str = "max", blocked: np.ndarray | None = None) -> MergeHistory:
    """Merge regions ``0..n-1`` along ``edges`` weakest boundary first (module docstring).

    Parameters
    ----------
    edges
        ``(E, 2)`` adjacent region pairs.
    strengths
        ``(E,)`` boundary strength (e.g. ``P(y_i != y_j | x_ij)``; lower merges first).
    lengths
        ``(E,)`` boundary lengths for the ``mean`` linkage (default 1 each).
    threshold
        Merging stops when the weakest remaining boundary is stronger than this.
    blocked
        ``(E,)`` bool: boundaries never merged across (e.g. biasing-segmentation edges); a
        merged boundary is blocked when any of its pieces is.

    Ties merge the lower edge first (edges ordered by ``(strength, a, b)``), so the result is
    deterministic.
    """
    if linkage not in LINKAGES:
        raise ValidationError("unknown linkage", field="linkage", expected=sorted(LINKAGES), got=linkage)
    combine = LINKAGES[linkage]
    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    strengths = np.asarray(strengths, dtype=np.float64).ravel()
    if strengths.size != edges.shape[0]:
        raise ValidationError("one strength per edge", field="strengths", expected=edges.shape[0],
                              got=strengths.size)
    lengths = np.ones(len(edges)) if lengths is None else np.asarray(lengths, np.float64).ravel()
    blocked = np.zeros(len(edges), bool) if blocked is None else np.asarray(blocked, bool).ravel()
    # adjacency of live nodes: node -> {neighbour: (strength, length, blocked)}
    adj: dict[int, dict[int, tuple[float, float, bool]]] = {i: {} for i in range(n_regions)}
    lo, hi = np.minimum(edges[:, 0], edges[:, 1]), np.maximum(edges[:, 0], edges[:, 1])
    proper = lo != hi
    key = lo[proper] * max(n_regions, 1) + hi[proper]
    if np.unique(key).size == key.size:  # the usual case: each pair once (no combining needed)
        rows = zip(lo[proper].tolist(), hi[proper].tolist(), strengths[proper].tolist(),
                   lengths[proper].tolist(), blocked[proper].tolist())
        for a, b, s, ln, bl in rows:
            adj[a][b] = adj[b][a] = (s, ln, bl)
        # with max linkage a boundary above the threshold never merges (merging only raises it),
        # so it need not enter the heap: the merges are the same
        free = proper & ~blocked & ((strengths <= threshold) if linkage == "max" else True)
        heap = list(zip(strengths[free].tolist(), lo[free].tolist(), hi[free].tolist()))
    else:
        for (a, b), s, ln, bl in zip(edges.tolist(), strengths.tolist(), lengths.tolist(), blocked.tolist()):
            if a == b:
                continue
            if b in adj[a]:  # duplicate edge: combine
                s0, l0, b0 = adj[a][b]
                s, ln = combine(s0, l0, s, ln)
                bl = bl or b0
            adj[a][b] = adj[b][a] = (s, ln, bl)
        heap = [(s, min(a, b), max(a, b)) for a, nb in adj.items() for b, (s, _, bl) in nb.items()
                if a < b and not bl]
    heapq.heapify(heap)
    max_linkage = linkage == "max"
    merges: list[tuple[int, int]] = []
    scores: list[float] = []
    alive = set(range(n_regions))
    next_id = n_regions
    while heap:
        s, a, b = heapq.heappop(heap)
        if s > threshold:
            break
        if a not in alive or b not in alive or adj[a].get(b, (None,))[0] != s:
            continue  # stale entry
        c = next_id
        next_id += 1
        alive.discard(a)
        alive.discard(b)
        alive.add(c)
        merges.append((a, b))
        scores.append(s)
        na, nb = adj.pop(a), adj.pop(b)
        na.pop(b, None)
        nb.pop(a, None)
        merged: dict[int, tuple[float, float, bool]] = {}
        for k in set(na) | set(nb):
            if k in na and k in nb:
                (s1, l1, b1), (s2, l2, b2) = na[k], nb[k]
                sk, lk = combine(s1, l1, s2, l2)
                merged[k] = (sk, lk, b1 or b2)
            else:
                merged[k] = na[k] if k in na else nb[k]
            adj[k].pop(a, None)
            adj[k].pop(b, None)
            adj[k][c] = merged[k]
            if not merged[k][2] and not (max_linkage and merged[k][0] > threshold):
                heapq.heappush(heap, (merged[k][0], min(k, c), max(k, c)))
        adj[c] = merged
    return MergeHistory(n_regions, np.array(merges, dtype=np.int64).reshape(-1, 2), np.array(scores))


def naive_greedy_merge(n_regions: int, edges: np.ndarray, strengths: np.ndarray, *,
                       threshold: float = np.inf) -> MergeHistory:
    """The obvious O(E^2) max-linkage loop: rescan every edge for the weakest after each merge.

    Kept as the brute-force reference for tests and the benchmark; same output as
    :func:`greedy_merge` with ``linkage="max"``.
    """
    label = np.arange(n_regions)
    node = np.arange(n_regions)  # current tree node of each label
    edges = np.asarray(edges, np.int64).reshape(-1, 2).copy()
    strengths = np.asarray(strengths, np.float64).copy()
    merges, scores = [], []
    next_id = n_regions
    while True:
        a, b = label[edges[:, 0]], label[edges[:, 1]]
        live = a != b
        if not live.any():
            break
        # boundary between current regions = max over their pieces
        lo, hi = np.minimum(a[live], b[live]), np.maximum(a[live], b[live])
        key = lo * n_regions + hi
        uniq, inv = np.unique(key, return_inverse=True)
        comp = np.full(uniq.size, -np.inf)
        np.maximum.at(comp, inv, strengths[live])
        ua, ub = uniq // n_regions, uniq % n_regions
        na, nb = node[ua], node[ub]
        order = np.lexsort((np.maximum(na, nb), np.minimum(na, nb), comp))
        best = order[0]
        if comp[best] > threshold:
            break
        x, y = int(ua[best]), int(ub[best])
        merges.append((min(node[x], node[y]), max(node[x], node[y])))
        scores.append(comp[best])
        label[label == y] = x
        node[x] = next_id
        next_id += 1
    return MergeHistory(n_regions, np.array(merges, dtype=np.int64).reshape(-1, 2), np.array(scores))


def horizontal_cut(history: MergeHistory, threshold: float) -> np.ndarray:
    """Leaf labels (0..K-1) of the regions merged at max-corrected altitude ``<= threshold``.

    Altitudes never decrease rootwards, so this is a horizontal cut of the merge forest: each
    leaf goes to its highest ancestor whose altitude is within ``threshold``.
    """
    parent = history.parent
    alt = history.altitudes
    rep = np.arange(history.n_nodes)
    for node in range(history.n_nodes - 1, -1, -1):  # parents have larger indices
        p = parent[node]
        if p >= 0 and alt[p] <= threshold:
            rep[node] = rep[p]
    _, inverse = np.unique(rep[:history.n_leaves], return_inverse=True)
    return inverse.astype(np.int64)
