"""Cutting a segmentation tree: the ILP of eqs. 5.7-5.12 (+ the loss terms of 5.17-5.21) and the
Appendix A.3 dynamic programme.

A labelling of a tree with ``R`` nodes and ``K`` classes is an int array ``labels`` of shape
``(R,)``: 0 = region not selected (``A_i = 0``), ``k ∈ 1..K`` = selected with class ``k``
(``A_i = 1, C_i = k``). Its score (eq. 5.7, with the loss terms when present)::

    score(y) = Σ_i [A_i = 0] u_i + Σ_i [A_i = 1] (θ^r_i + θ^s_{i, C_i}) + Σ_ij θ^p_ij [A_i ∧ A_j]
               + Δ(y)                                    (−inf unless y is a cut, eq. 5.6/5.11)

``u_i`` is 0 in eq. 5.7; it carries the Hamming loss of the unselected state during
loss-augmented inference (:func:`with_hamming_loss`). ``Δ`` is the coverage loss (eq. 5.16) or
the surrogate loss (eq. 5.22) as an :class:`~nyud.metrics.cut_program.OverlapBlock`: the o
variables of eqs. 5.18-5.20.

Class reduction (exact): no term couples a region's class with anything but its own unary (the
pairwise terms (5.5) and the coverage loss see only ``A``), so a selected region always takes
``argmax_k θ^s_ik`` and the program needs only ``a_i``, with the selected-state score
``θ^r_i + max_k θ^s_ik − u_i`` (the rule the issue gives for eq. 5.11 and A.3). The full
formulation with class variables (eqs. 5.8-5.10) is kept (``reduce_classes=False``) and both are
tested against brute force over cuts × classes.

Solvers (:data:`SOLVERS`): ``"highs"``, ``"cp-sat"`` and ``"scip"`` solve the shared cut program
of :mod:`nyud.metrics.cut_program` (the CUB's formulation; HiGHS and SCIP get its rows as sparse
arrays, built without per-term Python objects); ``"dp"`` is the A.3 tree DP (no pairwise or
coverage terms); ``"auto"`` picks the DP when it applies, else CP-SAT for inference with
pairwise terms and HiGHS with a coverage loss (the faster exact solver of each in
bench/bench_tree_cut.py on learned potentials, trees of 200-2,000 regions; docs/global-tree-cut.md).
Before any ILP, :func:`dominated_regions` fixes the regions no optimum selects.

Appendix A.3. Each node takes one of three states: 0 (neither it nor an ancestor is selected),
1 (an ancestor is selected), 2 (selected). The transition table A.1 allows child 0 under parent
0, child 1 under parent 1 or 2, child 2 under parent 0; the root cannot be 1; the unary of state
2 is the selected-state score and 0 otherwise. For eq. 5.11 (exactly one region per path) the
leaves may not take state 0; the at-most-one variant of A.3 allows it. Max-sum messages from a
child ``c`` are ``m_c(0) = max(b_c(0), b_c(2))`` and ``m_c(1) = m_c(2) = b_c(1) = 0`` (everything
below a selected node is in state 1, with unary 0), so ``b_i(2) = s_i`` and
``b_i(0) = Σ_c m_c(0)``: the DP below is exactly that message passing, leaves first, with a
top-down decoding.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np

from nyud.baselines.inference.result import SolveResult
from nyud.metrics.cut_program import CutProgram, OverlapBlock, solve_cut_program

SOLVERS = ("auto", "dp", "highs", "cp-sat", "scip", "glop-bb")


def node_depths(parent: np.ndarray) -> np.ndarray:
    """Depth of every node (roots 0), ``O(R)``: each node's chain is walked once."""
    par = np.asarray(parent, dtype=np.int64).tolist()
    n = len(par)
    depth = [-1] * n
    for start in range(n):
        chain, node = [], start
        while node != -1 and depth[node] < 0:
            chain.append(node)
            if len(chain) > n:
                raise ValueError("the parent links form a cycle")
            node = par[node]
        base = -1 if node == -1 else depth[node]
        for k, c in enumerate(reversed(chain)):
            depth[c] = base + 1 + k
    return np.array(depth, dtype=np.int64)


def bottom_up_order(parent: np.ndarray) -> np.ndarray:
    """Nodes ordered so that every child comes before its parent (deepest first)."""
    return np.argsort(-node_depths(parent), kind="stable")


def tree_paths(parent: np.ndarray) -> tuple[np.ndarray, ...]:
    """The leaf-to-root paths ``γ`` (eq. 5.6), one per leaf, leaves in index order."""
    parent = np.asarray(parent, dtype=np.int64)
    is_leaf = np.ones(parent.size, dtype=bool)
    is_leaf[parent[parent >= 0]] = False
    out = []
    for leaf in np.flatnonzero(is_leaf):
        path, node = [], int(leaf)
        while node != -1:
            path.append(node)
            node = int(parent[node])
        out.append(np.array(path, dtype=np.int64))
    return tuple(out)


def tree_cut_dp(parent: np.ndarray, node_score: np.ndarray, *, complete: bool = True,
                order: np.ndarray | None = None) -> SolveResult:
    """The best cut for per-node selection scores, by the A.3 max-sum DP (module docstring).

    Parameters
    ----------
    parent
        ``(R,)`` parent indices, -1 for roots (a forest is allowed).
    node_score
        ``(R,)`` score ``s_i`` of selecting node ``i`` (relative to not selecting it).
    complete
        Exactly one selected node per leaf-to-root path (eq. 5.11: leaves may not take state 0)
        or at most one (A.3 as printed).
    order
        A bottom-up order (:func:`bottom_up_order`), to reuse across calls on one tree.

    Returns
    -------
    SolveResult
        ``labels``: ``(R,)`` bool selected nodes; ``energy = bound = Σ_{selected} s_i``;
        status ``"optimal"``. Ties prefer selecting the coarser node.
    """
    t0 = time.perf_counter()
    par = np.asarray(parent, dtype=np.int64)
    n = par.size
    s = np.asarray(node_score, dtype=np.float64).tolist()
    order_l = (bottom_up_order(par) if order is None else np.asarray(order)).tolist()
    par_l = par.tolist()
    has_child = [False] * n
    for p in par_l:
        if p >= 0:
            has_child[p] = True
    below = [0.0] * n   # b_i(0) = Σ_c m_c(0): the best with i and its ancestors unselected
    best = [0.0] * n    # m_i(0) = max(b_i(0), b_i(2))
    take = [False] * n  # whether state 2 wins at i
    for i in order_l:
        if has_child[i]:
            b0 = below[i]
        else:
            b0 = float("-inf") if complete else 0.0
        si = s[i]
        if si >= b0:
            best[i], take[i] = si, True
        else:
            best[i] = b0
        p = par_l[i]
        if p >= 0:
            below[p] += best[i]
    # top-down decoding: a node is reached in state 0 iff every ancestor declined state 2
    selected = [False] * n
    reach = [False] * n
    for i in reversed(order_l):
        p = par_l[i]
        reach[i] = p < 0 or (reach[p] and not take[p])
        selected[i] = reach[i] and take[i]
    sel = np.array(selected, dtype=bool)
    energy = float(np.asarray(node_score, dtype=np.float64)[sel].sum())
    roots = [i for i in range(n) if par_l[i] < 0]
    total = float(sum(best[r] for r in roots))
    return SolveResult(sel, energy, total, "optimal", iterations=n, seconds=time.perf_counter() - t0)


def dominated_regions(parent: np.ndarray, node_score: np.ndarray, edges: np.ndarray,
                      pair_score: np.ndarray, *, complete: bool = True,
                      slack: np.ndarray | None = None, order: np.ndarray | None = None,
                      rounds: int = 5) -> np.ndarray:
    """Regions that no optimal cut selects (an exact reduction of the ILP, before solving).

    A selected region ``i`` is worth at most ``U_i = s_i + Σ_j max(0, θ^p_ij) + D_i`` and at
    least ``L_i = s_i + Σ_j min(0, θ^p_ij) − D_i`` whatever else is selected (``s_i`` the
    class-reduced selected-state score, ``D_i = slack[i]`` a bound on how much the loss can change
    when ``i`` is swapped for a cut of its subtree, 0 without a loss). Bottom up, the best cut
    strictly inside the subtree of ``i`` is worth at most ``ΣU`` and at least ``ΣL`` (children's
    ``max(U, ΣU)`` and ``max(L, ΣL)``; a leaf's ``U`` and ``L``, or ``max(U, 0)`` and ``max(L, 0)``
    for incomplete cuts, whose paths may stay empty). Then, comparing the cut with ``i`` against the same cut
    with ``i`` swapped for the subtree's best:

    - ``U_i < ΣL_i``: every optimum leaves ``i`` unselected;
    - ``L_i > ΣU_i``: every optimum selects ``i`` or an ancestor, so nothing strictly below ``i``.

    Both are strict, so all fixings hold in every optimum at once; the test is repeated with the
    pairwise terms of fixed regions dropped (``rounds`` at most, until nothing changes). Leaves
    are never fixed by the first rule, so a complete cut always remains.

    Returns ``(R,)`` bool: True where ``a_i = 0`` in every optimum.
    """
    par = np.asarray(parent, dtype=np.int64)
    n = par.size
    s = np.asarray(node_score, dtype=np.float64)
    e = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    w = np.asarray(pair_score, dtype=np.float64)
    slack_ = np.zeros(n) if slack is None else np.asarray(slack, dtype=np.float64)
    order_l = (bottom_up_order(par) if order is None else np.asarray(order)).tolist()
    par_l = par.tolist()
    has_child = np.zeros(n, dtype=bool)
    has_child[par[par >= 0]] = True
    has_child_l = has_child.tolist()
    off = np.zeros(n, dtype=bool)
    for _ in range(rounds):
        live = ~(off[e[:, 0]] | off[e[:, 1]]) if e.size else np.zeros(0, dtype=bool)
        up = np.where(live, np.maximum(w, 0.0), 0.0)
        down = np.where(live, np.minimum(w, 0.0), 0.0)
        upper = (s + np.bincount(e[:, 0], up, n) + np.bincount(e[:, 1], up, n) + slack_).tolist()
        lower = (s + np.bincount(e[:, 0], down, n) + np.bincount(e[:, 1], down, n) - slack_).tolist()
        sum_u, sum_l = [0.0] * n, [0.0] * n
        never, cap = off.copy(), np.zeros(n, dtype=bool)
        for i in order_l:
            if not has_child_l[i]:  # (an incomplete cut may also leave a leaf's path empty: 0)
                best_u, best_l = (upper[i], lower[i]) if complete else (max(upper[i], 0.0),
                                                                        max(lower[i], 0.0))
            elif never[i] or upper[i] < sum_l[i]:
                never[i] = True
                best_u, best_l = sum_u[i], sum_l[i]
            elif lower[i] > sum_u[i]:
                cap[i] = True
                best_u, best_l = upper[i], lower[i]
            else:
                best_u, best_l = max(upper[i], sum_u[i]), max(lower[i], sum_l[i])
            p = par_l[i]
            if p >= 0:
                sum_u[p] += best_u
                sum_l[p] += best_l
        below = np.zeros(n, dtype=bool)  # strictly below a capped region
        below_l, cap_l = below.tolist(), cap.tolist()
        for i in reversed(order_l):
            p = par_l[i]
            below_l[i] = p >= 0 and (cap_l[p] or below_l[p])
        new = never | np.array(below_l, dtype=bool)
        if np.array_equal(new, off):
            break
        off = new
    return off


def loss_slack(loss: OverlapBlock, num_nodes: int, complete: bool) -> np.ndarray:
    """``D_i`` of :func:`dominated_regions` for a coverage-type loss: ``Σ_{g ∋ i} (max − min)``
    of ``θ_g`` over ``g``'s candidates (and ``θ_g∅`` for incomplete cuts). Swapping ``i`` for a cut
    of its subtree keeps the covered pixels, so only the ground-truth regions meeting ``i`` can
    change their best region, each by at most that range."""
    out = np.zeros(num_nodes)
    for g, cand in enumerate(loss.candidates):
        if cand.size == 0:
            continue
        vals = loss.theta[g, cand]
        hi, lo = float(vals.max()), float(vals.min())
        if not complete:
            hi, lo = max(hi, float(loss.theta_none[g])), min(lo, float(loss.theta_none[g]))
        out[cand] += hi - lo
    return out


@dataclass(frozen=True)
class TreeCutProblem:
    """One image's tree-cut problem (module docstring): arrays only.

    Attributes
    ----------
    parent
        ``(R,)`` parent index per node, -1 for roots.
    region_score
        ``(R,)`` θ^r (eq. 5.7).
    class_score
        ``(R, K)`` θ^s.
    edges, pair_score
        ``(E, 2)`` adjacent region pairs and ``(E,)`` θ^p.
    unselected_score
        ``(R,)`` u_i, the score of ``A_i = 0`` (zero in eq. 5.7).
    complete
        Eq. 5.11 (exactly one region per path) or the at-most-one variant.
    loss
        The coverage / surrogate loss as an overlap block (loss-augmented inference), or None.
    loss_constant
        Added to the loss (``−Δ_W1(y, z)`` for the surrogate loss, eq. 5.22).
    """

    parent: np.ndarray
    region_score: np.ndarray
    class_score: np.ndarray
    edges: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), dtype=np.int64))
    pair_score: np.ndarray = field(default_factory=lambda: np.zeros(0))
    unselected_score: np.ndarray | None = None
    complete: bool = True
    loss: OverlapBlock | None = None
    loss_constant: float = 0.0

    def __post_init__(self) -> None:
        r = np.asarray(self.parent).size
        cs = np.asarray(self.class_score, dtype=np.float64)
        if cs.ndim != 2 or cs.shape[0] != r or np.asarray(self.region_score).shape != (r,):
            raise ValueError(f"region_score must be ({r},) and class_score ({r}, K), got "
                             f"{np.shape(self.region_score)} and {cs.shape}")
        edges = np.asarray(self.edges, dtype=np.int64).reshape(-1, 2)
        object.__setattr__(self, "edges", edges)
        object.__setattr__(self, "pair_score", np.asarray(self.pair_score, dtype=np.float64))
        if self.pair_score.shape != (edges.shape[0],):
            raise ValueError("pair_score must have one score per edge")

    @property
    def num_nodes(self) -> int:
        return int(np.asarray(self.parent).size)

    @property
    def num_classes(self) -> int:
        return int(np.asarray(self.class_score).shape[1])

    def unselected(self) -> np.ndarray:
        if self.unselected_score is None:
            return np.zeros(self.num_nodes)
        return np.asarray(self.unselected_score, dtype=np.float64)

    def is_cut(self, selected: np.ndarray) -> bool:
        """Exactly (at most) one selected node on every leaf-to-root path (eq. 5.6)."""
        par = np.asarray(self.parent, dtype=np.int64).tolist()
        sel = np.asarray(selected, dtype=bool).tolist()
        count = [0] * len(par)  # selected nodes on the path from the root down to each node
        for i in reversed(bottom_up_order(self.parent).tolist()):
            count[i] = sel[i] + (count[par[i]] if par[i] >= 0 else 0)
        leaf = [True] * len(par)
        for p in par:
            if p >= 0:
                leaf[p] = False
        on_leaves = [c for c, is_leaf in zip(count, leaf) if is_leaf]
        return all(c == 1 for c in on_leaves) if self.complete else all(c <= 1 for c in on_leaves)

    def score(self, labels: np.ndarray) -> float:
        """Eq. 5.7 (+ the loss of eq. 5.21) evaluated directly; ``-inf`` for a non-cut."""
        labels = np.asarray(labels, dtype=np.int64)
        sel = labels > 0
        if labels.shape != (self.num_nodes,) or labels.max(initial=0) > self.num_classes:
            raise ValueError("labels must be (R,) with values 0..K")
        if not self.is_cut(sel):
            return float("-inf")
        idx = np.flatnonzero(sel)
        value = float(self.unselected()[~sel].sum())
        value += float(np.asarray(self.region_score)[idx].sum())
        value += float(np.asarray(self.class_score)[idx, labels[idx] - 1].sum())
        if self.edges.size:
            both = sel[self.edges[:, 0]] & sel[self.edges[:, 1]]
            value += float(self.pair_score[both].sum())
        if self.loss is not None:
            value += self.loss.value(sel, self.complete) + self.loss_constant
        return value

    def selected_score(self) -> tuple[np.ndarray, np.ndarray]:
        """``(θ^r_i + max_k θ^s_ik − u_i, argmax_k θ^s_ik + 1)``: the class reduction."""
        cs = np.asarray(self.class_score, dtype=np.float64)
        best = cs.argmax(axis=1)
        s = np.asarray(self.region_score, dtype=np.float64) + cs[np.arange(cs.shape[0]), best]
        return s - self.unselected(), best + 1


def solve_tree_cut(problem: TreeCutProblem, *, solver: str = "auto", reduce_classes: bool = True,
                   reduce_regions: bool = True, time_limit: float | None = None, workers: int = 1,
                   node_limit: int | None = None, deterministic_time: float | None = None,
                   order: np.ndarray | None = None,
                   paths: tuple[np.ndarray, ...] | None = None) -> SolveResult:
    """The highest-scoring labelling of ``problem`` (module docstring).

    Returns a :class:`SolveResult` whose ``labels`` are ``(R,)`` ints (0 = not selected, else
    the class 1..K), ``energy`` the direct evaluation :meth:`TreeCutProblem.score`, ``bound`` the
    solver's proven bound and ``status`` ``"optimal"`` or ``"time_limit"``; ``info["solver"]``
    names the solver used and ``info["fixed_off"]`` how many regions :func:`dominated_regions`
    fixed before the ILP (``reduce_regions``). ``order``/``paths`` may be passed to reuse them
    across calls. ``node_limit`` / ``deterministic_time`` / ``time_limit``: the solver's limits
    (:func:`~nyud.metrics.cut_program.solve_cut_program`; the first two count work, so a
    stopped solve does not depend on the machine's load).
    """
    if solver not in SOLVERS:
        raise ValueError(f"solver must be one of {SOLVERS}, got {solver!r}")
    t0 = time.perf_counter()
    simple = problem.loss is None and not np.any(problem.pair_score)
    if solver == "auto":  # measured in bench/bench_tree_cut.py (docs/global-tree-cut.md)
        solver = "dp" if simple else ("cp-sat" if problem.loss is None else "glop-bb")
    if solver == "dp" and not simple:
        raise ValueError("the A.3 DP solves only problems without pairwise and loss terms")
    s, best_class = problem.selected_score()
    base = float(problem.unselected().sum())
    if solver == "dp":
        dp = tree_cut_dp(problem.parent, s, complete=problem.complete, order=order)
        labels = np.where(dp.labels, best_class, 0)
        bound, status = dp.bound + base, "optimal"
    else:
        paths = paths if paths is not None else tree_paths(problem.parent)
        order = bottom_up_order(problem.parent) if order is None else order
        slack = None if problem.loss is None else loss_slack(problem.loss, problem.num_nodes,
                                                             problem.complete)
        off = dominated_regions(problem.parent, s, problem.edges, problem.pair_score,
                                complete=problem.complete, slack=slack,
                                order=order) if reduce_regions else None
        # the unary-only optimum without the fixed regions (A.3 DP, milliseconds) is a feasible
        # start for the ILP
        hint_score = s if off is None else np.where(off, -np.inf, s)
        hint = tree_cut_dp(problem.parent, hint_score, complete=problem.complete, order=order).labels
        if reduce_classes:
            program = CutProgram(paths, problem.num_nodes, problem.complete, s, None,
                                 problem.edges, problem.pair_score, problem.loss,
                                 base + problem.loss_constant, hint, off)
        else:
            u = problem.unselected()
            program = CutProgram(paths, problem.num_nodes, problem.complete,
                                 np.asarray(problem.region_score, dtype=np.float64) - u,
                                 np.asarray(problem.class_score, dtype=np.float64), problem.edges,
                                 problem.pair_score, problem.loss, base + problem.loss_constant,
                                 None, off)
        sol = solve_cut_program(program, solver=solver, time_limit=time_limit, workers=workers,
                                node_limit=node_limit, deterministic_time=deterministic_time)
        if reduce_classes:
            labels = np.where(sol.selected, best_class, 0)
        else:
            labels = np.where(sol.selected, sol.classes + 1, 0)
        bound = sol.bound
        status = "optimal" if sol.status == "optimal" else "time_limit"
        solver = sol.solver  # "glop-bb+cp-sat" when the branch and bound handed over
    labels = labels.astype(np.int64)
    info = {"solver": solver}
    if solver != "dp":
        info["fixed_off"] = 0 if off is None else int(off.sum())
    return SolveResult(labels, problem.score(labels), bound, status, iterations=0,
                       seconds=time.perf_counter() - t0, info=info)


def coverage_loss_block(inter: np.ndarray, iou: np.ndarray, gt_sizes: np.ndarray, *,
                        total: float) -> OverlapBlock:
    """The coverage loss (eq. 5.16) as overlap variables: ``θ_gi = |r_g| (1 − O(g, i)) / total``.

    ``total`` is ``|I|`` (eq. 5.16 as printed) or ``Σ_g |r_g|`` (``1 − C_w``, the metric's
    normalisation, :func:`nyud.metrics.coverage.coverage_loss`'s ``normalize``). A ground-truth
    region no selected region intersects (incomplete cuts only) costs ``|r_g| / total``.
    """
    w = np.asarray(gt_sizes, dtype=np.float64) / float(total)
    return OverlapBlock.from_intersections(inter, iou, w[:, None] * (1.0 - iou), w)


def with_hamming_loss(problem: TreeCutProblem, target: np.ndarray) -> TreeCutProblem:
    """Add the Hamming loss to the unaries: ``Δ_H(z, y) = (1/R) Σ_i [y_i ≠ z_i]``.

    ``target`` is a labelling ``z`` (0 = not selected, else class 1..K); a node disagrees when
    its selection or, selected in both, its class differs (the count the issue fixes, since the
    thesis leaves "Hamming loss" undefined, l. 806). The loss is linear in the states, so it
    enters as +1/R on every state but ``z_i``'s.
    """
    z = np.asarray(target, dtype=np.int64)
    r = problem.num_nodes
    u = problem.unselected() + (z != 0) / r
    cs = np.asarray(problem.class_score, dtype=np.float64) + 1.0 / r
    idx = np.flatnonzero(z > 0)
    cs[idx, z[idx] - 1] -= 1.0 / r
    return replace(problem, class_score=cs, unselected_score=u)


def hamming_loss(target: np.ndarray, labels: np.ndarray) -> float:
    """``(1/R) Σ_i [labels_i ≠ target_i]`` (see :func:`with_hamming_loss`)."""
    t, y = np.asarray(target), np.asarray(labels)
    return float(np.mean(t != y)) if t.size else 0.0
