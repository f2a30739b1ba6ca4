"""Tree cuts with class-cardinality potentials: the exemplar subselection model (thesis §6.1.1).

A labelling of a tree with ``R`` nodes and ``K`` classes is ``labels`` ``(R,)``: 0 = not
selected, ``k ∈ 1..K`` = selected with class ``k``. The score (eqs. 6.1–6.4)::

    score(y) = Σ_i [y_i = 0] u_i + Σ_i [y_i = k] s_{ik} + Σ_k w_{k, b_k(y)}
               (−inf unless at most one node per leaf-to-root path is selected, eq. 6.4;
                exactly one with ``complete=True``, eq. 5.11)

with ``b_k(y) = #{i : y_i = k}`` the number of class-``k`` instances (counts above ``B`` take
``w_{k,B}``) and ``u_i`` zero except in loss-augmented inference (Hamming loss). The
cardinality terms couple every node, so the A.3 DP no longer applies. Two exact solvers:

- ``"highs"`` (default): a MILP for HiGHS (``scipy.optimize.milp``). Binary ``x_{ik}``; the
  paths as ``Σ x ≤ 1`` (``= 1`` for complete cuts) rows; per class the incremental count
  ``Σ_i x_{ik} = Σ_{t=1..B} y_{kt} + e_k`` with binary ``y_{k1} ≥ … ≥ y_{kB}`` ("at least ``t``
  instances"), ``0 ≤ e_k ≤ R y_{kB}`` (the instances beyond ``B``) and objective
  ``Σ_t (w_{k,t} − w_{k,t−1}) y_{kt}``: for a count ``n < B`` the only feasible ``y`` is
  ``[t ≤ n]`` with ``e = 0``, for ``n ≥ B`` all ones, so the objective is exactly ``w_{k, min(n, B)}
  − w_{k,0}``. Without the count rows the path rows are an interval matrix (each column's
  leaves are consecutive in a depth-first order), totally unimodular, so the LP is nearly integral
  and branch-and-bound is short (bench/bench_instance_methods.py: 1.6 CPU s against CP-SAT's
  115 s time-limited on a 2,105-node tree).
- ``"cp-sat"``: Boolean ``x_{ik}``, the paths as at-most-one / exactly-one constraints, one-hot
  count indicators ``z_{kb}``; the objective scaled to integers as :mod:`nyud.metrics.cut_program`
  does, started from the DP's cut without cardinality terms.

**Exact pre-solve reduction** (:func:`reduce_cardinality_cut`, before CP-SAT; the analogue of
:func:`nyud.baselines.inference.tree_cut.dominated_regions` for the cardinality terms). Adding
one class-``k`` instance changes ``Σ_k w_{k, b_k}`` by a step ``δ_k(b) = w_{k, min(b+1, B)} −
w_{k, min(b, B)}``, which lies in ``[Δ⁻_k, Δ⁺_k]`` (``Δ⁻_k = min(0, min_b δ_k(b))``,
``Δ⁺_k = max(0, max_b δ_k(b))``: counts above ``B`` give the step 0) whatever the other
selections are; removing one lies in ``[−Δ⁺_k, −Δ⁻_k]``. Hence, in every optimum:

- node ``i`` never takes class ``k`` when ``s_{ik} + Δ⁺_k < max_{k'} (s_{ik'} + Δ⁻_{k'})``
  (switching its class strictly gains), nor, for the incomplete cut, when ``s_{ik} + Δ⁺_k < u_i``
  (unselecting it strictly gains);
- with the selected-state value of ``i`` bounded by ``U_i = max_k (s_{ik} + Δ⁺_k) − u_i`` and
  ``L_i = max_k (s_{ik} + Δ⁻_k) − u_i`` over its remaining classes, the subtree dominance rules
  of ``dominated_regions`` fix regions (a swap of ``i`` for a cut of its subtree changes the
  cardinality terms by at most the sum of the swapped nodes' single steps).

All rules are strict, so they hold in every optimum at once and the reduced CP-SAT model (only
the remaining (node, class) pairs, and the paths restricted to the remaining nodes) has the same
optimum. When every class has constant weights the cardinality terms vanish and the A.3 DP
solves the problem directly (:func:`nyud.baselines.inference.tree_cut.tree_cut_dp`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from nyud.baselines.inference.result import SolveResult
from nyud.baselines.inference.tree_cut import (
    bottom_up_order,
    dominated_regions,
    tree_cut_dp,
    tree_paths,
)

#: the largest objective coefficient after scaling to CP-SAT's integers
OBJECTIVE_SCALE = float(1 << 40)


@dataclass(frozen=True)
class CardinalityCutProblem:
    """One image's subselection problem (module docstring): arrays only.

    Attributes
    ----------
    parent
        ``(R,)`` parent per node, -1 for roots.
    class_score
        ``(R, K)`` ``s_{ik}``: selecting node ``i`` with class ``k`` (``(w^{ex}_k)^T f_i``, 6.10).
    cardinality_score
        ``(K, B+1)`` ``w_{k,b}`` (6.3 / 6.14).
    unselected_score
        ``(R,)`` ``u_i`` or None (zeros).
    complete
        Exactly one region per path (the §5.5 complete cut) or at most one (eq. 6.4).
    """

    parent: np.ndarray
    class_score: np.ndarray
    cardinality_score: np.ndarray
    unselected_score: np.ndarray | None = None
    complete: bool = False

    def __post_init__(self) -> None:
        parent = np.asarray(self.parent, dtype=np.int64)
        cs = np.asarray(self.class_score, dtype=np.float64)
        card = np.asarray(self.cardinality_score, dtype=np.float64)
        if cs.ndim != 2 or cs.shape[0] != parent.size:
            raise ValueError(f"class_score must be ({parent.size}, K), got {cs.shape}")
        if card.ndim != 2 or card.shape[0] != cs.shape[1] or not np.all(np.isfinite(card)):
            raise ValueError(f"cardinality_score must be finite ({cs.shape[1]}, B+1), got {card.shape}")
        u = np.zeros(parent.size) if self.unselected_score is None else np.asarray(self.unselected_score, float)
        if u.shape != (parent.size,):
            raise ValueError("unselected_score must be (R,)")
        object.__setattr__(self, "parent", parent)
        object.__setattr__(self, "class_score", cs)
        object.__setattr__(self, "cardinality_score", card)
        object.__setattr__(self, "unselected_score", u)

    @property
    def num_nodes(self) -> int:
        return int(self.parent.size)

    @property
    def num_classes(self) -> int:
        return int(self.class_score.shape[1])

    def counts(self, labels: np.ndarray) -> np.ndarray:
        """``(K,)`` instances per class."""
        return np.bincount(np.asarray(labels, dtype=np.int64), minlength=self.num_classes + 1)[1:]

    def score(self, labels: np.ndarray) -> float:
        """The module docstring's score, evaluated directly (``-inf`` if not a valid cut)."""
        y = np.asarray(labels, dtype=np.int64)
        if y.shape != (self.num_nodes,) or y.min(initial=0) < 0 or y.max(initial=0) > self.num_classes:
            raise ValueError("labels must be (R,) with values 0..K")
        for path in tree_paths(self.parent):
            chosen = int(np.count_nonzero(y[path]))
            if chosen > 1 or (self.complete and chosen != 1):
                return float("-inf")
        sel = y > 0
        value = float(self.unselected_score[~sel].sum())
        value += float(self.class_score[np.flatnonzero(sel), y[sel] - 1].sum())
        b = np.minimum(self.counts(y), self.cardinality_score.shape[1] - 1)
        value += float(self.cardinality_score[np.arange(self.num_classes), b].sum())
        return value


def cardinality_steps(cardinality_score: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(Δ⁻ (K,), Δ⁺ (K,))``: bounds on the change of ``w_{k, min(b, B)}`` when one instance is
    added (module docstring); both include the step 0 of counts at or above ``B``."""
    w = np.asarray(cardinality_score, dtype=np.float64)
    d = np.diff(w, axis=1)
    return np.minimum(d.min(axis=1, initial=0.0), 0.0), np.maximum(d.max(axis=1, initial=0.0), 0.0)


@dataclass(frozen=True)
class CardinalityReduction:
    """What :func:`reduce_cardinality_cut` proves about every optimum.

    Attributes
    ----------
    allowed
        ``(R, K)`` bool: the (node, class) pairs an optimum may use.
    off
        ``(R,)`` bool: nodes no optimum selects (no allowed class).
    """

    allowed: np.ndarray
    off: np.ndarray


def reduce_cardinality_cut(problem: CardinalityCutProblem, *, order: np.ndarray | None = None,
                           rounds: int = 5) -> CardinalityReduction:
    """The exact pre-solve reduction of the module docstring (class dominance, then the subtree
    dominance of :func:`~nyud.baselines.inference.tree_cut.dominated_regions` on the bounds
    ``U_i``, ``L_i``)."""
    pb = problem
    lo, hi = cardinality_steps(pb.cardinality_score)
    s, u = pb.class_score, pb.unselected_score
    upper_k, lower_k = s + hi[None, :], s + lo[None, :]
    allowed = upper_k >= lower_k.max(axis=1, keepdims=True)
    if not pb.complete:
        allowed &= upper_k >= u[:, None]
    some = allowed.any(axis=1)
    # finite stand-ins for "no class left" (only possible for incomplete cuts: never selected)
    upper = np.where(some, np.where(allowed, upper_k, -np.inf).max(axis=1, initial=-np.inf) - u, -1e300)
    lower = np.where(some, np.where(allowed, lower_k, -np.inf).max(axis=1, initial=-np.inf) - u, -1e300)
    off = dominated_regions(pb.parent, 0.5 * (upper + lower), np.zeros((0, 2), np.int64), np.zeros(0),
                            complete=pb.complete, slack=0.5 * (upper - lower), order=order, rounds=rounds)
    off = off | ~some
    return CardinalityReduction(allowed & ~off[:, None], off)


def _path_groups(parent: np.ndarray, free: np.ndarray, complete: bool,
                 order: np.ndarray) -> list[np.ndarray]:
    """The path constraints restricted to the ``free`` nodes: for a complete cut every leaf path's
    free nodes (deduplicated); for an incomplete one, each free node without a free descendant
    with its free ancestors (the maximal restricted paths; the others are implied)."""
    par = np.asarray(parent, dtype=np.int64)
    if complete:
        seen, out = set(), []
        for path in tree_paths(par):
            kept = path[free[path]]
            key = tuple(kept.tolist())
            if key not in seen:
                seen.add(key)
                out.append(kept)
        return out
    par_l, free_l = par.tolist(), free.tolist()
    free_below = [False] * par.size
    for i in np.asarray(order).tolist():  # children first
        p = par_l[i]
        if p >= 0 and (free_l[i] or free_below[i]):
            free_below[p] = True
    out = []
    for v in np.flatnonzero(free & ~np.array(free_below, dtype=bool)).tolist():
        group, node = [], v
        while node != -1:
            if free_l[node]:
                group.append(node)
            node = par_l[node]
        out.append(np.array(group, dtype=np.int64))
    return out


SOLVERS = ("highs", "cp-sat")


def _solve_highs(pb: CardinalityCutProblem, pairs: np.ndarray, groups: list[np.ndarray],
                 node_limit: int | None) -> tuple[np.ndarray | None, float, bool]:
    """``(labels or None, upper bound, optimal)`` of the MILP of the module docstring over the
    (node, class) ``pairs`` and the path ``groups``."""
    from scipy import sparse
    from scipy.optimize import Bounds, LinearConstraint, milp

    r, k = pb.num_nodes, pb.num_classes
    w = pb.cardinality_score
    nb = w.shape[1] - 1                                  # B
    npair = len(pairs)
    y0, e0 = npair, npair + k * nb                       # offsets of y_{kt} and e_k
    nv = e0 + k
    first = np.full(r + 1, 0, dtype=np.int64)            # pairs of node i: first[i]..first[i+1]
    np.add.at(first, pairs[:, 0] + 1, 1)
    first = np.cumsum(first)
    rows, cols = [], []
    for g, grp in enumerate(groups):
        for i in grp.tolist():
            cols.extend(range(first[i], first[i + 1]))
            rows.extend([g] * int(first[i + 1] - first[i]))
    paths = sparse.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(len(groups), nv))
    tk = np.repeat(np.arange(k), nb)
    count = sparse.csr_matrix((np.concatenate([np.ones(npair), -np.ones(k * nb), -np.ones(k)]),
                               (np.concatenate([pairs[:, 1], tk, np.arange(k)]),
                                np.concatenate([np.arange(npair), y0 + np.arange(k * nb), e0 + np.arange(k)]))),
                              shape=(k, nv))
    order_rows, order_cols, order_vals = [], [], []
    row = 0
    for c in range(k):
        for t in range(nb - 1):                          # y_{k,t+1} - y_{k,t} <= 0
            order_rows += [row, row]
            order_cols += [y0 + c * nb + t + 1, y0 + c * nb + t]
            order_vals += [1.0, -1.0]
            row += 1
        if nb:                                           # e_k - R y_{kB} <= 0
            order_rows += [row, row]
            order_cols += [e0 + c, y0 + c * nb + nb - 1]
            order_vals += [1.0, -float(r)]
            row += 1
    obj = np.zeros(nv)
    obj[:npair] = pb.class_score[pairs[:, 0], pairs[:, 1]] - pb.unselected_score[pairs[:, 0]]
    obj[y0:e0] = np.diff(w, axis=1).ravel()
    cons = [LinearConstraint(paths, 1.0 if pb.complete else -np.inf, 1.0), LinearConstraint(count, 0.0, 0.0)]
    if row:
        cons.append(LinearConstraint(sparse.csr_matrix((order_vals, (order_rows, order_cols)), shape=(row, nv)),
                                     -np.inf, 0.0))
    upper = np.concatenate([np.ones(npair + k * nb), np.full(k, float(r) if nb else 0.0)])
    options = {} if node_limit is None else {"node_limit": int(node_limit)}
    res = milp(-obj, constraints=cons, integrality=np.concatenate([np.ones(npair + k * nb), np.zeros(k)]),
               bounds=Bounds(0.0, upper), options=options)
    constant = float(pb.unselected_score.sum() + w[:, 0].sum())
    bound = -float(getattr(res, "mip_dual_bound", np.nan)) + constant
    if res.x is None:
        return None, float("inf"), False
    labels = np.zeros(r, dtype=np.int64)
    chosen = res.x[:npair] > 0.5
    labels[pairs[chosen, 0]] = pairs[chosen, 1] + 1
    optimal = res.status == 0
    return labels, (bound if np.isfinite(bound) else float("inf")), optimal


def solve_cardinality_cut(problem: CardinalityCutProblem, *, time_limit: float | None = None,
                          workers: int = 1, reduce: bool = True, solver: str = "highs") -> SolveResult:
    """The best labelling of ``problem`` (module docstring): the exact reduction
    (:func:`reduce_cardinality_cut`, ``reduce``), then the A.3 DP when no cardinality term is
    left, else CP-SAT on the remaining (node, class) pairs.

    Returns a :class:`SolveResult` with ``labels`` ``(R,)`` (0..K), ``energy`` the direct
    :meth:`CardinalityCutProblem.score` (a maximisation, as the tree cuts report), ``bound`` the
    solver's upper bound, status ``"optimal"`` or ``"time_limit"``; ``info["free_pairs"]`` the
    (node, class) pairs left to the solver.
    """
    from ortools.sat.python import cp_model

    t0 = time.perf_counter()
    pb = problem
    r, k = pb.num_nodes, pb.num_classes
    nb = pb.cardinality_score.shape[1]
    u, s, w = pb.unselected_score, pb.class_score, pb.cardinality_score
    order = bottom_up_order(pb.parent)
    if reduce:
        red = reduce_cardinality_cut(pb, order=order)
        allowed, off = red.allowed, red.off
    else:
        allowed, off = np.ones((r, k), dtype=bool), np.zeros(r, dtype=bool)
    if solver not in SOLVERS:
        raise ValueError(f"solver must be one of {SOLVERS}, got {solver!r}")
    lo, hi = cardinality_steps(w)
    masked = np.where(allowed, s, -np.inf)
    best = masked.argmax(axis=1)
    best_score = np.where(allowed.any(axis=1), masked[np.arange(r), best] - u, -1e300)
    hint = tree_cut_dp(pb.parent, best_score, complete=pb.complete, order=order).labels
    hint_labels = np.where(hint, best + 1, 0).astype(np.int64)
    info = {"free_pairs": int(allowed.sum()), "fixed_off": int(off.sum())}
    if not np.any(hi - lo):
        # constant cardinality weights: the A.3 DP is exact
        return SolveResult(hint_labels, pb.score(hint_labels), pb.score(hint_labels), "optimal", iterations=1,
                           seconds=time.perf_counter() - t0, info={**info, "solver": "dp"})
    pairs = np.argwhere(allowed)                                       # (P, 2) node, class
    groups = _path_groups(pb.parent, ~off, pb.complete, order)
    if solver == "highs":
        # a deterministic limit (branch-and-bound nodes, ~1,000 per time_limit unit), not wall time
        labels, bound, optimal = _solve_highs(pb, pairs, groups,
                                              None if time_limit is None else max(1, int(1000 * time_limit)))
        if labels is None or pb.score(labels) < pb.score(hint_labels):
            labels, optimal = hint_labels, False
        return SolveResult(labels, pb.score(labels), bound, "optimal" if optimal else "time_limit", iterations=1,
                           seconds=time.perf_counter() - t0, info={**info, "solver": "highs"})
    peak = max(float(np.abs(s[allowed] - u[pairs[:, 0]]).max(initial=0)), float(np.abs(w).max(initial=0)))
    scale = OBJECTIVE_SCALE / peak if peak > 0 else 1.0

    def coef(v: float) -> int:
        return int(round(float(v) * scale))

    model = cp_model.CpModel()
    x = [model.NewBoolVar(f"x{i}_{c}") for i, c in pairs.tolist()]
    of_node: list[list] = [[] for _ in range(r)]
    of_class: list[list] = [[] for _ in range(k)]
    for v, (i, c) in zip(x, pairs.tolist()):
        of_node[i].append(v)
        of_class[c].append(v)
    for group in groups:
        terms = [v for i in group.tolist() for v in of_node[i]]
        if pb.complete:
            model.AddExactlyOne(terms)
        else:
            model.AddAtMostOne(terms)
    objective = [(coef(s[i, c] - u[i]), v) for v, (i, c) in zip(x, pairs.tolist())]
    constant = float(u.sum())
    for c in range(k):
        if not of_class[c]:
            constant += float(w[c, 0])
            continue
        count = model.NewIntVar(0, len(of_class[c]), f"n{c}")
        model.Add(count == sum(of_class[c]))
        zc = [model.NewBoolVar(f"z{c}_{b}") for b in range(nb)]
        model.AddExactlyOne(zc)
        for b in range(nb - 1):
            model.Add(count == b).OnlyEnforceIf(zc[b])
        model.Add(count >= nb - 1).OnlyEnforceIf(zc[nb - 1])
        objective += [(coef(w[c, b]), zc[b]) for b in range(nb)]
    model.Maximize(cp_model.LinearExpr.WeightedSum([v for _, v in objective], [a for a, _ in objective]))
    for v, (i, c) in zip(x, pairs.tolist()):  # hint: the DP cut without cardinality terms
        model.AddHint(v, bool(hint_labels[i] == c + 1))
    solver = cp_model.CpSolver()
    solver.parameters.num_workers = max(1, int(workers))
    if time_limit is not None:
        # deterministic time (CP-SAT's work units, about seconds on an idle core): the same
        # answer on a loaded machine and on every dask worker; wall time only as a backstop
        solver.parameters.max_deterministic_time = float(time_limit)
        solver.parameters.max_time_in_seconds = 20.0 * float(time_limit)
    status = solver.Solve(model)
    if status not in (cp_model.OPTIMAL, cp_model.FEASIBLE):
        # stopped before any solution: the hint (the DP cut without cardinality) is feasible
        if pb.score(hint_labels) == -np.inf:
            raise RuntimeError(f"CP-SAT found no cut (status {solver.StatusName(status)})")
        return SolveResult(hint_labels, pb.score(hint_labels), float("inf"), "time_limit", iterations=1,
                           seconds=time.perf_counter() - t0, info={**info, "solver": "dp-hint (cp-sat stopped)"})
    labels = np.zeros(r, dtype=np.int64)
    for v, (i, c) in zip(x, pairs.tolist()):
        if solver.Value(v):
            labels[i] = c + 1
    bound = solver.BestObjectiveBound() / scale + constant
    return SolveResult(labels, pb.score(labels), float(bound),
                       "optimal" if status == cp_model.OPTIMAL else "time_limit", iterations=1,
                       seconds=time.perf_counter() - t0, info={**info, "solver": "cp-sat"})
