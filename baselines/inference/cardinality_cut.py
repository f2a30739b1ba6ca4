"""Tree cuts with class-cardinality potentials: the exemplar subselection model (thesis §6.1.1).

A labelling of a tree with ``R`` nodes and ``K`` classes is ``labels`` ``(R,)``: 0 = not
selected, ``k ∈ 1..K`` = selected with class ``k``. The score (eqs. 6.1–6.4)::

    score(y) = Σ_i [y_i = 0] u_i + Σ_i [y_i = k] s_{ik} + Σ_k w_{k, b_k(y)}
               (−inf unless at most one node per leaf-to-root path is selected, eq. 6.4;
                exactly one with ``complete=True``, eq. 5.11)

with ``b_k(y) = #{i : y_i = k}`` the number of class-``k`` instances (counts above ``B`` take
``w_{k,B}``) and ``u_i`` zero except in loss-augmented inference (Hamming loss). The
cardinality terms couple every node, so the A.3 DP no longer applies: the problem is solved
exactly by CP-SAT (Boolean ``x_{ik}``, the paths as at-most-one / exactly-one constraints,
one-hot count indicators ``z_{kb}``; the objective scaled to integers as
:mod:`nyud.metrics.cut_program` does), started from the DP's cut without cardinality terms.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from nyud.baselines.inference.result import SolveResult
from nyud.baselines.inference.tree_cut import tree_cut_dp, tree_paths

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


def solve_cardinality_cut(problem: CardinalityCutProblem, *, time_limit: float | None = None,
                          workers: int = 1) -> SolveResult:
    """The best labelling of ``problem`` by CP-SAT (module docstring).

    Returns a :class:`SolveResult` with ``labels`` ``(R,)`` (0..K), ``energy`` the direct
    :meth:`CardinalityCutProblem.score` (a maximisation, as the tree cuts report), ``bound`` the
    solver's upper bound, status ``"optimal"`` or ``"time_limit"``.
    """
    from ortools.sat.python import cp_model

    t0 = time.perf_counter()
    pb = problem
    r, k = pb.num_nodes, pb.num_classes
    nb = pb.cardinality_score.shape[1]
    u, s, w = pb.unselected_score, pb.class_score, pb.cardinality_score
    peak = max(float(np.abs(u).max(initial=0)), float(np.abs(s).max(initial=0)), float(np.abs(w).max(initial=0)))
    scale = OBJECTIVE_SCALE / peak if peak > 0 else 1.0

    def coef(v: float) -> int:
        return int(round(float(v) * scale))

    model = cp_model.CpModel()
    x = [[model.NewBoolVar(f"x{i}_{c}") for c in range(k)] for i in range(r)]
    sel = []
    for i in range(r):
        si = model.NewBoolVar(f"sel{i}")
        model.Add(sum(x[i]) == si)
        sel.append(si)
    for path in tree_paths(pb.parent):
        terms = [sel[int(i)] for i in path]
        if pb.complete:
            model.AddExactlyOne(terms)
        else:
            model.AddAtMostOne(terms)
    z = []
    for c in range(k):
        count = model.NewIntVar(0, r, f"n{c}")
        model.Add(count == sum(x[i][c] for i in range(r)))
        zc = [model.NewBoolVar(f"z{c}_{b}") for b in range(nb)]
        model.AddExactlyOne(zc)
        for b in range(nb - 1):
            model.Add(count == b).OnlyEnforceIf(zc[b])
        model.Add(count >= nb - 1).OnlyEnforceIf(zc[nb - 1])
        z.append(zc)
    objective = [(coef(-u[i]), sel[i]) for i in range(r)]  # Σ u_i (1 - sel_i): constant Σ u_i
    objective += [(coef(s[i, c]), x[i][c]) for i in range(r) for c in range(k)]
    objective += [(coef(w[c, b]), z[c][b]) for c in range(k) for b in range(nb)]
    model.Maximize(cp_model.LinearExpr.WeightedSum([v for _, v in objective], [a for a, _ in objective]))
    # hint: the DP cut without cardinality terms
    best = s.argmax(axis=1)
    hint = tree_cut_dp(pb.parent, s[np.arange(r), best] - u, complete=pb.complete).labels
    for i in range(r):
        for c in range(k):
            model.AddHint(x[i][c], bool(hint[i] and best[i] == c))
    solver = cp_model.CpSolver()
    solver.parameters.num_workers = max(1, int(workers))
    if time_limit is not None:
        # deterministic time (CP-SAT's work units, about seconds on an idle core): the same
        # answer on a loaded machine and on every dask worker; wall time only as a backstop
        solver.parameters.max_deterministic_time = float(time_limit)
        solver.parameters.max_time_in_seconds = 20.0 * float(time_limit)
    status = solver.Solve(model)
    labels = np.zeros(r, dtype=np.int64)
    if status in (cp_model.OPTIMAL, cp_model.FEASIBLE):
        for i in range(r):
            for c in range(k):
                if solver.Value(x[i][c]):
                    labels[i] = c + 1
    else:
        # stopped before any solution: the hint (the DP cut without cardinality) is feasible
        labels = np.where(hint, best + 1, 0).astype(np.int64)
        if pb.score(labels) == -np.inf:
            raise RuntimeError(f"CP-SAT found no cut (status {solver.StatusName(status)})")
        return SolveResult(labels, pb.score(labels), float("inf"), "time_limit", iterations=1,
                           seconds=time.perf_counter() - t0, info={"solver": "dp-hint (cp-sat stopped)"})
    constant = float(u.sum())
    bound = solver.BestObjectiveBound() / scale + constant
    return SolveResult(labels, pb.score(labels), float(bound),
                       "optimal" if status == cp_model.OPTIMAL else "time_limit", iterations=1,
                       seconds=time.perf_counter() - t0, info={"solver": "cp-sat"})
