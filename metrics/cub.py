"""Coverage upper bound (CUB) of a segmentation tree, solved exactly as an integer program.

A segmentation tree (thesis section 5.1) is a set of nested regions: each node has at most one
parent and the leaves partition the image. A *cut* selects regions so that exactly one region is
selected on every path ``γ`` from a leaf to the root (eq. 5.11, *complete* cut) or, in the
*incomplete* variant, at most one (pixels under no selected region are left unexplained). The
CUB is the best weighted coverage (eq. 5.15) any cut reaches: it measures how good a tree is as
a search space (Table 5.2), and the optimal cut is the surrogate ground truth ``z`` of
section 5.7.

Integer program (thesis section 5.7, with constraints 5.18-5.20)::

    max   Σ_g Σ_i θ_gi o_gi                θ_gi = w_g · Overlap(r_g, r_i)
    s.t.  Σ_{i ∈ γ} a_i = 1   (≤ 1)         ∀ leaf-to-root paths γ            (5.11)
          o_gi ≤ a_i                        ∀ g, i                            (5.18)
          Σ_i o_gi = 1                      ∀ g                               (5.19)
          o_gi + a_j ≤ 1                    ∀ g, i, j: O(g, j) > O(g, i)      (5.20)
          a_i, o_gi ∈ {0, 1}

with ``w_g = |r_g| / Σ_g |r_g|`` (weighted CUB) or ``1 / |G|`` (unweighted). ``a_i`` selects
region ``i`` (the thesis's ``a_{i,1}``; ``a_{i,0} = 1 - a_i`` is eliminated) and ``o_gi`` marks
region ``i`` as the best-overlapping selected region of ground-truth region ``g``.

Two exact reductions keep the program small (they do not change its optimum):

- only regions that intersect ``g`` get an ``o_gi``; in the incomplete variant all regions with
  zero overlap are represented by one "no overlap" variable ``o_g∅`` with ``θ = 0`` (``g`` may
  be left uncovered; a complete cut always covers ``g`` with an intersecting region);
- (5.20) is summed over the worse regions: ``a_j + Σ_{i: O(g,i) < O(g,j)} o_gi ≤ 1`` for each
  ``j``. Given (5.19) and binary variables this is equivalent to the pairwise form, with
  ``|R_g|`` instead of ``|R_g|²`` constraints (and a tighter LP relaxation).

The program is :class:`nyud.metrics.cut_program.CutProgram` (no node scores, one overlap block),
the same formulation the SSVM's loss-augmented inference uses
(``nyud.baselines.inference.tree_cut``); (5.20)'s sums are written there with cumulative
variables, so the program grows linearly with ``|R_g|``. The default solver, ``"highs-lp"``,
solves the LP relaxation with HiGHS and accepts its cut when it is integral and reaches the
relaxation's bound (then no cut does better; the summed (5.20) makes the relaxation tight on
these programs, so this is the usual case), else it runs HiGHS's branch and bound on the same
rows. ``"cp-sat"`` (OR-Tools CP-SAT, objective scaled to integers, see that module; the
default before), ``"highs"`` and ``"scip"`` (branch and bound from the start, zero relative
gap) give the same optimum. The returned scores are
recomputed exactly from the returned cut with :func:`nyud.metrics.coverage.coverage`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from nyud.errors import ValidationError
from nyud.metrics.coverage import coverage_scores
from nyud.metrics.cut_program import (
    OBJECTIVE_SCALE,
    SOLVERS,
    CutProgram,
    OverlapBlock,
    solve_cut_program,
)
from nyud.metrics.overlap import joint_histogram

__all__ = ["OBJECTIVE_SCALE", "SOLVERS", "CUBAccumulator", "CUBResult", "SegmentationTree",
           "coverage_upper_bound", "node_overlaps", "truncate"]


@dataclass(frozen=True)
class SegmentationTree:
    """A hierarchy of nested regions over an image.

    Attributes
    ----------
    leaf_map
        ``(H, W)`` integer image: each pixel's leaf node, an index ``0..R-1``.
    parent
        ``(R,)`` int: ``parent[i]`` is the parent node of ``i``, ``-1`` for a root (a forest is
        allowed: each root is the top of its own paths).

    The pixels of a node are those of the leaves below it. Leaves are the nodes without
    children; ``leaf_map`` may only contain leaves.
    """

    leaf_map: np.ndarray
    parent: np.ndarray

    def __post_init__(self) -> None:
        parent = np.asarray(self.parent, dtype=np.int64)
        object.__setattr__(self, "parent", parent)
        leaf_map = np.asarray(self.leaf_map)
        object.__setattr__(self, "leaf_map", leaf_map)
        n = parent.size
        if parent.ndim != 1 or n == 0:
            raise ValidationError("a tree needs at least one node", field="parent",
                                  expected="(R,) array, R >= 1", got=parent.shape)
        if np.any((parent < -1) | (parent >= n)) or np.any(parent == np.arange(n)):
            raise ValidationError("parent index out of range or self-parent", field="parent",
                                  expected=f"-1 or 0..{n - 1}, not the node itself", got=parent.tolist())
        self._depths()  # raises on cycles
        if leaf_map.dtype.kind not in "iu":
            raise ValidationError("leaf_map must hold integer node indices", field="leaf_map",
                                  expected="integer dtype", got=str(leaf_map.dtype))
        if leaf_map.size:
            used = np.unique(leaf_map)
            if used[0] < 0 or used[-1] >= n:
                raise ValidationError("leaf_map refers to a node that does not exist",
                                      field="leaf_map", expected=f"0..{n - 1}",
                                      got=f"{int(used[0])}..{int(used[-1])}")
            inner = used[~self.is_leaf[used]]
            if inner.size:
                raise ValidationError("leaf_map refers to nodes that have children",
                                      field="leaf_map", expected="leaf nodes only",
                                      got=inner[:10].tolist())

    @property
    def num_nodes(self) -> int:
        return int(self.parent.size)

    @property
    def is_leaf(self) -> np.ndarray:
        has_child = np.zeros(self.num_nodes, dtype=bool)
        has_child[self.parent[self.parent >= 0]] = True
        return ~has_child

    @property
    def leaves(self) -> np.ndarray:
        return np.flatnonzero(self.is_leaf)

    def _depths(self) -> np.ndarray:
        n = self.num_nodes
        depth = np.full(n, -1, dtype=np.int64)
        for start in range(n):
            chain = []
            node = start
            while node != -1 and depth[node] < 0:
                chain.append(node)
                if len(chain) > n:
                    raise ValidationError("the parent links form a cycle", field="parent",
                                          expected="a forest", got=f"cycle through node {start}")
                node = int(self.parent[node])
            base = -1 if node == -1 else int(depth[node])
            for k, c in enumerate(reversed(chain)):
                depth[c] = base + 1 + k
        return depth

    def path(self, leaf: int) -> list[int]:
        """The nodes from ``leaf`` up to its root (the path ``γ`` of eq. 5.6)."""
        out = []
        node = int(leaf)
        while node != -1:
            out.append(node)
            node = int(self.parent[node])
        return out

    def ancestor_matrix(self) -> sp.csr_matrix:
        """``(R, R)`` 0/1 sparse matrix: ``M[i, l] = 1`` iff leaf ``l`` lies below (or is) ``i``."""
        leaves = self.leaves
        rows, cols = [], []
        node, leaf = leaves, leaves
        while node.size:  # all leaves climb one level per step (depth steps, not R Python loops)
            rows.append(node)
            cols.append(leaf)
            up = self.parent[node]
            keep = up >= 0
            node, leaf = up[keep], leaf[keep]
        rows_, cols_ = np.concatenate(rows), np.concatenate(cols)
        data = np.ones(rows_.size, dtype=np.int64)
        return sp.csr_matrix((data, (rows_, cols_)), shape=(self.num_nodes, self.num_nodes))

    def leaf_paths(self, ancestors: sp.csr_matrix | None = None) -> tuple[np.ndarray, ...]:
        """Per leaf (in :attr:`leaves` order), the nodes of its path to the root, as a set
        (sorted by node index, not by height); read from :meth:`ancestor_matrix`."""
        below = (self.ancestor_matrix() if ancestors is None else ancestors).tocsc()
        below.sort_indices()
        ptr, idx = below.indptr, below.indices.astype(np.int64)
        return tuple(idx[ptr[leaf]:ptr[leaf + 1]] for leaf in self.leaves.tolist())

    def region_map(self, node: int) -> np.ndarray:
        """Boolean mask of the pixels of ``node`` (for display and tests; not used by the solver)."""
        below = self.ancestor_matrix()[node].toarray().ravel().astype(bool)
        return below[self.leaf_map]

    @classmethod
    def from_levels(cls, levels: list[np.ndarray]) -> SegmentationTree:
        """Build a tree from nested planar segmentations, finest first (e.g. UCM thresholds).

        Each region of level ``k`` must lie inside one region of level ``k + 1``; a region equal
        to its only child is merged with it (strict nesting, section 5.1).
        """
        if not levels:
            raise ValidationError("at least one level is needed", field="levels", expected=">= 1",
                                  got=0)
        shape = np.shape(levels[0])
        node_of = []  # per level: dict id -> node
        parent: list[int] = []
        pixels: list[int] = []
        maps = []
        for k, level in enumerate(levels):
            level = np.asarray(level)
            if level.shape != shape:
                raise ValidationError("levels differ in size", field=f"levels[{k}]",
                                      expected=shape, got=level.shape)
            ids, inverse, counts = np.unique(level.ravel(), return_inverse=True, return_counts=True)
            maps.append(inverse)
            nodes = {}
            for i, c in zip(ids.tolist(), counts.tolist()):
                nodes[i] = len(parent)
                parent.append(-1)
                pixels.append(c)
            node_of.append((ids, nodes))
        for k in range(len(levels) - 1):
            hist = joint_histogram(maps[k], maps[k + 1])
            if np.any((hist.counts > 0).sum(axis=1) > 1):
                raise ValidationError("levels are not nested", field=f"levels[{k}]",
                                      expected="each region inside one coarser region",
                                      got="a region split between coarser regions")
            ids_k, nodes_k = node_of[k]
            ids_n, nodes_n = node_of[k + 1]
            up = hist.counts.argmax(axis=1)
            for r, c in zip(hist.a_ids.tolist(), up.tolist()):
                parent[nodes_k[int(ids_k[r])]] = nodes_n[int(ids_n[hist.b_ids[c]])]
        parent_arr = np.array(parent, dtype=np.int64)
        # merge a node into its parent when it is the parent's only child with the same pixels
        children = np.bincount(parent_arr[parent_arr >= 0], minlength=parent_arr.size)
        pix = np.array(pixels)
        alias = np.arange(parent_arr.size)
        for node in range(parent_arr.size):
            p = parent_arr[node]
            if p >= 0 and children[p] == 1 and pix[p] == pix[node]:
                alias[p] = node  # keep the finer node, drop the duplicate coarser one
        keep = np.array([alias[i] == i for i in range(parent_arr.size)])
        new_index = np.cumsum(keep) - 1
        new_parent = np.full(int(keep.sum()), -1, dtype=np.int64)
        for node in np.flatnonzero(keep):
            p = parent_arr[node]
            while p >= 0 and not keep[p]:
                p = parent_arr[p]
            new_parent[new_index[node]] = new_index[p] if p >= 0 else -1
        ids0, nodes0 = node_of[0]
        leaf_nodes = np.array([new_index[nodes0[int(i)]] for i in ids0], dtype=np.int64)
        leaf_map = leaf_nodes[maps[0]].reshape(shape)
        return cls(leaf_map, new_parent)


@dataclass(frozen=True)
class CUBResult:
    """The optimal cut and its coverage.

    Attributes
    ----------
    score
        The optimum of the objective: weighted (default) or unweighted coverage of ``cut``.
    weighted, unweighted
        Both coverages of the optimal cut, recomputed exactly from ``cut_map``.
    cut
        Sorted node indices of the selected regions.
    cut_map
        ``(H, W)`` int64 region image of the cut: ``node + 1`` of the selected node covering
        each pixel, ``0`` where none is (incomplete variant only) — the void convention of
        :mod:`nyud.metrics.coverage` (0 = no region), so ``coverage_loss(cut_map, gt)`` and
        :func:`~nyud.metrics.coverage.surrogate_loss` read it directly.
    best_region
        Per ground-truth region (in ``gt_ids`` order), its best-overlapping selected node, -1
        if none.
    gt_ids
        Ground-truth region ids.
    complete
        Whether the cut is complete (exactly one region per path) or incomplete (at most one).
    solver, status, seconds
        The solver, its status (``"OPTIMAL"``: proved; ``"FEASIBLE"``: a time limit stopped it
        with a cut that is only a lower bound) and how long it took.
    """

    score: float
    weighted: float
    unweighted: float
    cut: np.ndarray
    cut_map: np.ndarray
    best_region: np.ndarray
    gt_ids: np.ndarray
    complete: bool
    solver: str
    status: str
    seconds: float

    @property
    def optimal(self) -> bool:
        """Whether the solver proved the cut optimal (else ``score`` is only a lower bound)."""
        return self.status == "OPTIMAL"


def truncate(tree: SegmentationTree, keep: np.ndarray) -> SegmentationTree:
    """The forest of the nodes in ``keep`` (a boolean mask closed under descendants).

    A kept node whose parent is dropped becomes a root. Used for the tree after merging stage
    ``s`` (``keep = stage <= s``, thesis Figure 5.4). Leaves must all be kept.
    """
    keep = np.asarray(keep, dtype=bool)
    if keep.shape != tree.parent.shape or not keep[tree.leaves].all():
        raise ValidationError("a truncated tree keeps every leaf", field="keep",
                              expected="a mask over the nodes that keeps the leaves", got=keep.shape)
    parent = tree.parent
    new_index = np.cumsum(keep) - 1
    kept_parent = parent[keep]
    has_parent = kept_parent >= 0
    parent_kept = np.zeros_like(has_parent)
    parent_kept[has_parent] = keep[kept_parent[has_parent]]
    new_parent = np.where(parent_kept, new_index[np.maximum(kept_parent, 0)], -1)
    leaf_map = new_index[tree.leaf_map]
    return SegmentationTree(leaf_map, new_parent)


def node_overlaps(tree: SegmentationTree, target: np.ndarray, *, target_void: int | None = 0,
                  ancestors: sp.csr_matrix | None = None):
    """Intersections and IoU of every tree node with every ground-truth region.

    Returns ``(gt_ids, gt_sizes, node_sizes, inter, iou)`` where ``inter`` and ``iou`` are
    ``(G, R)``. Node sizes count every pixel (also over unlabelled ground truth), as in
    :func:`nyud.metrics.coverage.coverage`. One joint histogram of leaves x ground truth, summed
    up the tree by a sparse product (``ancestors``: the tree's :meth:`~SegmentationTree.ancestor_matrix`
    if already computed).
    """
    target = np.asarray(target)
    if target.shape != tree.leaf_map.shape:
        raise ValidationError("ground truth and tree differ in size", field="target",
                              expected=tree.leaf_map.shape, got=target.shape)
    hist = joint_histogram(tree.leaf_map, target)
    n = tree.num_nodes
    leaf_by_gt = np.zeros((n, hist.b_ids.size), dtype=np.int64)
    leaf_by_gt[hist.a_ids] = hist.counts
    below = tree.ancestor_matrix() if ancestors is None else ancestors
    inter_all = np.asarray(below @ leaf_by_gt)  # (R, G_all)
    node_sizes = inter_all.sum(axis=1)
    gt_ids = hist.b_ids
    gt_sizes = hist.counts.sum(axis=0)
    if target_void is not None:
        keep = gt_ids != target_void
        gt_ids, gt_sizes, inter_all = gt_ids[keep], gt_sizes[keep], inter_all[:, keep]
    inter = inter_all.T  # (G, R)
    union = gt_sizes[:, None] + node_sizes[None, :] - inter
    iou = inter / np.maximum(union, 1)
    return gt_ids, gt_sizes, node_sizes, inter, iou


def coverage_upper_bound(tree: SegmentationTree, target: np.ndarray, *, complete: bool = True,
                         weighted: bool = True, target_void: int | None = 0, solver: str = "highs-lp",
                         time_limit: float | None = None, workers: int = 1) -> CUBResult:
    """The best coverage any cut of ``tree`` reaches, and that cut (see the module docstring).

    Parameters
    ----------
    tree
        The segmentation tree.
    target
        Ground-truth region-id image (``target_void`` = unlabelled, not a region).
    complete
        True: exactly one selected region per leaf-to-root path; False: at most one.
    weighted
        Maximise weighted (default, the thesis's CUB) or unweighted coverage.
    solver
        ``"highs-lp"`` (default: LP relaxation, branch and bound only if it is fractional),
        ``"cp-sat"``, ``"highs"`` or ``"scip"``.
    time_limit
        Seconds; if the solver stops before proving optimality the status says so.
    workers
        CP-SAT search workers (1 = deterministic; the other solvers use one thread).
    """
    if solver not in SOLVERS:
        raise ValueError(f"solver must be one of {SOLVERS}, got {solver!r}")
    t0 = time.perf_counter()
    below = tree.ancestor_matrix()
    gt_ids, gt_sizes, _, inter, iou = node_overlaps(tree, target, target_void=target_void, ancestors=below)
    n_gt = gt_ids.size
    if n_gt:
        w = gt_sizes / gt_sizes.sum() if weighted else np.full(n_gt, 1.0 / n_gt)
    else:
        w = np.zeros(0)
    theta = iou * w[:, None]
    program = CutProgram(tree.leaf_paths(below), tree.num_nodes, complete, np.zeros(tree.num_nodes),
                         overlap=OverlapBlock.from_intersections(inter, iou, theta))
    solution = solve_cut_program(program, solver=solver, time_limit=time_limit, workers=workers)
    selected, status = solution.selected, solution.status.upper()
    cut = np.flatnonzero(selected)
    cut_map = _cut_map(tree, selected, below)
    cov = coverage_scores(cut_map, target, target_void=target_void, prediction_void=0)
    best = np.full(n_gt, -1, dtype=np.int64)
    if n_gt and cut.size:
        sel_iou = np.where(selected[None, :], iou, -1.0)
        arg = sel_iou.argmax(axis=1)
        best = np.where(sel_iou[np.arange(n_gt), arg] > 0, arg, -1)
    nan = float("nan")
    w_cov = cov.weighted if n_gt else nan
    u_cov = cov.unweighted if n_gt else nan
    return CUBResult(w_cov if weighted else u_cov, w_cov, u_cov, cut, cut_map, best, gt_ids,
                     complete, solver, status, time.perf_counter() - t0)


def _cut_map(tree: SegmentationTree, selected: np.ndarray, ancestors: sp.csr_matrix) -> np.ndarray:
    """Each pixel's selected node + 1 (the one on its leaf's path), 0 if none.

    A cut selects at most one node per path, so the sum over the selected ancestors of a leaf
    of ``node + 1`` is that node's ``+ 1`` (0 when none is selected).
    """
    label = np.where(selected, np.arange(tree.num_nodes) + 1, 0)
    owner = np.asarray(ancestors.T @ label).ravel()
    return owner[tree.leaf_map]


class CUBAccumulator:
    """Mean weighted and unweighted CUB over images (``update(tree, target)``; ``merge``; ``compute``).

    Each image's weighted CUB and unweighted CUB are two integer programs (each objective
    maximised on its own: the unweighted coverage of the weighted-optimal cut is not the
    unweighted CUB). A solution a time limit stopped before optimality was proved is a lower
    bound, never averaged as the optimum: :meth:`compute` gives ``weighted_cub`` /
    ``unweighted_cub`` only when every image was proved optimal, and otherwise
    ``*_cub_lower_bound`` (the mean of the values found) with ``images_not_optimal``.

    Per-image optima are averaged with :func:`math.fsum`, so merging accumulators from several
    processes gives the single-process result bit for bit.
    """

    def __init__(self, **options) -> None:
        options.pop("weighted", None)
        self.options = options
        self.weighted: list[float] = []
        self.unweighted: list[float] = []
        self.not_optimal = 0

    def update(self, tree: SegmentationTree, target: np.ndarray) -> tuple[CUBResult, CUBResult]:
        """Solve both objectives for one image; returns ``(weighted, unweighted)`` results."""
        w = coverage_upper_bound(tree, target, weighted=True, **self.options)
        u = coverage_upper_bound(tree, target, weighted=False, **self.options)
        self.add(w, u)
        return w, u

    def add(self, weighted: CUBResult, unweighted: CUBResult) -> None:
        if weighted.gt_ids.size == 0:
            return
        self.weighted.append(weighted.score)
        self.unweighted.append(unweighted.score)
        self.not_optimal += int(not (weighted.optimal and unweighted.optimal))

    def merge(self, other: CUBAccumulator) -> CUBAccumulator:
        if other.options != self.options:
            raise ValueError("cannot merge CUB accumulators with different options")
        self.weighted += other.weighted
        self.unweighted += other.unweighted
        self.not_optimal += other.not_optimal
        return self

    def compute(self) -> dict:
        import math

        n = len(self.weighted)
        if not n:
            return {"images": 0, "images_not_optimal": 0}
        suffix = "" if self.not_optimal == 0 else "_lower_bound"
        return {f"weighted_cub{suffix}": math.fsum(self.weighted) / n,
                f"unweighted_cub{suffix}": math.fsum(self.unweighted) / n, "images": n,
                "images_not_optimal": self.not_optimal}
