"""The integer program over cuts of a segmentation tree, shared by the CUB and the SSVM.

One formulation serves the coverage upper bound (:mod:`nyud.metrics.cub`, thesis section 5.7),
test-time tree-cut inference (eqs. 5.7-5.12) and loss-augmented inference with the coverage
loss (eqs. 5.17-5.21) of ``nyud.baselines.inference.tree_cut``::

    max   Σ_i s_i a_i + Σ_ik s_ik x_ik + Σ_ij s_ij p_ij + Σ_g Σ_i θ_gi o_gi + Σ_g θ_g∅ o_g∅ + const
    s.t.  Σ_{i ∈ γ} a_i = 1  (≤ 1: incomplete cut)      ∀ leaf-to-root paths γ          (5.11)
          Σ_k x_ik = a_i                                 ∀ i    (5.8-5.10; only with classes)
          p_ij ≤ a_i,  p_ij ≤ a_j  (s_ij > 0);  a_i + a_j − p_ij ≤ 1  (s_ij < 0)      (5.12)
          o_gi ≤ a_i                                     ∀ g, i                       (5.18)
          Σ_i o_gi + o_g∅ = 1                            ∀ g                          (5.19)
          a_j ≤ Σ_{i: O(g,i) ≥ O(g,j)} o_gi              ∀ g, j                       (5.20)
          all variables binary

``a_i`` selects region ``i`` (the thesis's ``a_{i,1}``; ``a_{i,0} = 1 − a_i`` is eliminated and
its score folded into ``s_i``); ``x_ik`` gives a selected region its class ``k`` (eq. 5.9-5.10:
an unselected region has none); ``o_gi`` marks ``i`` as the best-overlapping selected region of
ground-truth region ``g``. Of eq. 5.12 only the side that can bind at the optimum is written
(``p_ij`` is pushed up by a positive and down by a negative score), which leaves the optimum
unchanged.

Exact reductions that keep the program small (none changes its optimum):

- only regions intersecting ``g`` get an ``o_gi``; the others are represented by one "none"
  variable ``o_g∅`` (only in the incomplete variant: a complete cut always covers ``g`` with an
  intersecting region);
- (5.20) in its summed form, ``a_j + Σ_{i: O(g,i) < O(g,j)} o_gi + o_g∅ ≤ 1``, which, given
  (5.19) and binary variables, is the pairwise form ``o_gi + a_j ≤ 1`` (and a tighter LP
  relaxation). The sums are written with cumulative variables ``S_t = S_{t-1} + o_{g,(t)}`` over
  the candidates sorted by decreasing overlap, so the program grows linearly, not
  quadratically, with the number of candidates.

Solvers: OR-Tools CP-SAT (default; the objective is scaled to integers so that its largest
coefficient is ``2^40``; rounding moves no cut's value by more than ``(#terms) · 2^-41`` of
that coefficient) or SCIP through ``pywraplp`` (floating point, zero relative gap). The
returned objective is recomputed in floating point from the solution.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

#: largest objective coefficient after CP-SAT's integer scaling
OBJECTIVE_SCALE = float(1 << 40)
SOLVERS = ("cp-sat", "scip")


@dataclass(frozen=True)
class OverlapBlock:
    """The overlap variables ``o`` of eqs. 5.18-5.21 for ``G`` ground-truth regions.

    Attributes
    ----------
    iou
        ``(G, R)`` overlaps ``O(g, i)`` (eq. 5.14): they order the candidates in (5.20).
    theta
        ``(G, R)`` objective coefficient of ``o_gi`` (CUB: ``w_g O(g, i)``; coverage loss:
        ``w_g (1 − O(g, i))``).
    theta_none
        ``(G,)`` coefficient of ``o_g∅`` (used only by incomplete cuts).
    candidates
        Per ``g``, the regions that intersect it (``o_gi`` exists only for these).
    """

    iou: np.ndarray
    theta: np.ndarray
    theta_none: np.ndarray
    candidates: tuple[np.ndarray, ...]

    @classmethod
    def from_intersections(cls, inter: np.ndarray, iou: np.ndarray, theta: np.ndarray,
                           theta_none: np.ndarray | None = None) -> OverlapBlock:
        g = iou.shape[0]
        none = np.zeros(g) if theta_none is None else np.asarray(theta_none, dtype=np.float64)
        return cls(np.asarray(iou, dtype=np.float64), np.asarray(theta, dtype=np.float64), none,
                   tuple(np.flatnonzero(inter[k] > 0) for k in range(g)))

    def value(self, selected: np.ndarray, complete: bool) -> float:
        """``Σ_g θ_{g, best(g)}`` for the cut ``selected`` (eq. 5.21's loss term, directly)."""
        total = 0.0
        for g, cand in enumerate(self.candidates):
            on = cand[selected[cand]]
            if on.size:
                best = on[np.argmax(self.iou[g, on])]  # ties: any best region has the same θ
                total += float(self.theta[g, best])
            else:
                total += float(self.theta_none[g])
        return total


@dataclass(frozen=True)
class CutProgram:
    """A cut problem over a tree with ``R`` nodes (see the module docstring).

    Attributes
    ----------
    paths
        Leaf-to-root node lists ``γ``.
    num_nodes
        ``R``.
    complete
        Exactly one (True) or at most one (False) selected region per path.
    node_score
        ``(R,)`` ``s_i``, the score of selecting ``i`` (relative to leaving it unselected).
    class_score
        ``(R, K)`` ``s_ik`` or ``None``: with it the program has the class variables ``x_ik``.
    edges, edge_score
        ``(E, 2)`` pairs of regions and ``(E,)`` ``s_ij`` (both may be empty).
    overlap
        :class:`OverlapBlock` or ``None``.
    constant
        Added to the objective.
    hint
        ``(R,)`` bool, a feasible cut to start from (CP-SAT's solution hint; also the answer,
        with status ``"feasible"``, if a time limit stops the solver before it finds one).
    """

    paths: tuple[np.ndarray, ...]
    num_nodes: int
    complete: bool
    node_score: np.ndarray
    class_score: np.ndarray | None = None
    edges: np.ndarray | None = None
    edge_score: np.ndarray | None = None
    overlap: OverlapBlock | None = None
    constant: float = 0.0
    hint: np.ndarray | None = None

    def objective(self, selected: np.ndarray, classes: np.ndarray | None = None) -> float:
        """The objective at a cut (``classes``: per node 0..K-1, read where selected)."""
        sel = np.asarray(selected, dtype=bool)
        value = self.constant + float(self.node_score[sel].sum())
        if self.class_score is not None and classes is not None:
            value += float(self.class_score[np.flatnonzero(sel), np.asarray(classes)[sel]].sum())
        if self.edges is not None and len(self.edges):
            both = sel[self.edges[:, 0]] & sel[self.edges[:, 1]]
            value += float(self.edge_score[both].sum())
        if self.overlap is not None:
            value += self.overlap.value(sel, self.complete)
        return value

    def feasible(self, selected: np.ndarray) -> bool:
        sel = np.asarray(selected, dtype=bool)
        counts = [int(sel[p].sum()) for p in self.paths]
        return all(c == 1 for c in counts) if self.complete else all(c <= 1 for c in counts)


@dataclass(frozen=True)
class CutSolution:
    """A solved :class:`CutProgram`.

    ``selected`` (R,) bool; ``classes`` (R,) int class index 0..K-1 of each selected node (-1
    elsewhere; all -1 without class variables); ``objective`` recomputed from the solution;
    ``bound`` the solver's proven upper bound; ``status`` ``"optimal"`` or ``"feasible"`` (a
    time limit stopped the solver first).
    """

    selected: np.ndarray
    classes: np.ndarray
    objective: float
    bound: float
    status: str
    solver: str
    seconds: float


def _sorted_candidates(cand: np.ndarray, iou_g: np.ndarray):
    """Candidates by decreasing overlap, and for each the last position of its overlap value."""
    values = iou_g[cand]
    order = np.argsort(-values, kind="stable")
    ranked = cand[order]
    vals = values[order]
    # last index t' with vals[t'] == vals[t] (ties are "not better", so they count as >=)
    last = np.searchsorted(-vals, -vals, side="right") - 1
    return ranked, last


def solve_cut_program(program: CutProgram, *, solver: str = "cp-sat", time_limit: float | None = None,
                      workers: int = 1) -> CutSolution:
    """Solve ``program`` exactly (or until ``time_limit`` seconds; the status says which)."""
    if solver not in SOLVERS:
        raise ValueError(f"solver must be one of {SOLVERS}, got {solver!r}")
    t0 = time.perf_counter()
    run = _solve_cp_sat if solver == "cp-sat" else _solve_scip
    selected, classes, bound, status = run(program, time_limit, workers)
    objective = program.objective(selected, classes if program.class_score is not None else None)
    return CutSolution(selected, classes, objective, bound, status, solver, time.perf_counter() - t0)


def _coefficients(program: CutProgram) -> list[np.ndarray]:
    parts = [np.asarray(program.node_score, dtype=np.float64)]
    if program.class_score is not None:
        parts.append(np.asarray(program.class_score).ravel())
    if program.edge_score is not None:
        parts.append(np.asarray(program.edge_score, dtype=np.float64))
    if program.overlap is not None:
        parts += [program.overlap.theta.ravel(), program.overlap.theta_none]
    return parts


def _solve_cp_sat(program: CutProgram, time_limit, workers):
    from ortools.sat.python import cp_model

    peak = max((float(np.abs(p).max()) for p in _coefficients(program) if p.size), default=0.0)
    scale = OBJECTIVE_SCALE / peak if peak > 0 else 1.0

    def coef(value: float) -> int:
        return int(round(float(value) * scale))

    n = program.num_nodes
    model = cp_model.CpModel()
    a = [model.NewBoolVar(f"a{i}") for i in range(n)]
    terms: list[tuple[int, object]] = [(coef(s), a[i]) for i, s in enumerate(program.node_score)]
    for path in program.paths:  # eq. 5.11 (complete) or its "at most one" relaxation
        if program.complete:
            model.AddExactlyOne(a[i] for i in path)
        else:
            model.AddAtMostOne(a[i] for i in path)
    x = None
    if program.class_score is not None:
        k = program.class_score.shape[1]
        x = [[model.NewBoolVar(f"x{i}_{c}") for c in range(k)] for i in range(n)]
        for i in range(n):  # eqs. 5.8-5.10: unselected, or selected with exactly one class
            model.AddExactlyOne([a[i].Not(), *x[i]])
            terms += [(coef(program.class_score[i, c]), x[i][c]) for c in range(k)]
    if program.edges is not None:
        for e, (i, j) in enumerate(np.asarray(program.edges).tolist()):
            s = float(program.edge_score[e])
            if s == 0:
                continue
            p = model.NewBoolVar(f"p{e}")
            if s > 0:  # eq. 5.12, upper side: p only when both are selected
                model.AddImplication(p, a[i])
                model.AddImplication(p, a[j])
            else:  # lower side: both selected forces p
                model.AddBoolOr([a[i].Not(), a[j].Not(), p])
            terms.append((coef(s), p))
    if program.overlap is not None:
        ov = program.overlap
        for g, cand in enumerate(ov.candidates):
            ranked, last = _sorted_candidates(cand, ov.iou[g])
            o = [model.NewBoolVar(f"o{g}_{i}") for i in ranked]
            none = [] if program.complete else [model.NewBoolVar(f"o{g}_none")]
            model.AddExactlyOne([*o, *none])  # eq. 5.19
            for var, i in zip(o, ranked):
                model.AddImplication(var, a[i])  # eq. 5.18
            # eq. 5.20: a_j <= S_{last(j)}, S_t = o_(1) + ... + o_(t) (cumulative, binary)
            cum = []
            prev = None
            for t, var in enumerate(o):
                if prev is None:
                    cum.append(var)
                else:
                    s_t = model.NewBoolVar(f"S{g}_{t}")
                    model.Add(s_t == prev + var)
                    cum.append(s_t)
                prev = cum[-1]
            for t, i in enumerate(ranked):
                if last[t] < len(o) - 1 or none:  # S of the last position is 1 (complete)
                    model.AddImplication(a[i], cum[last[t]])
            terms += [(coef(ov.theta[g, i]), var) for var, i in zip(o, ranked)]
            terms += [(coef(ov.theta_none[g]), var) for var in none]
    terms = [(c, v) for c, v in terms if c]
    if program.hint is not None:
        for var, on in zip(a, np.asarray(program.hint, dtype=bool).tolist()):
            model.AddHint(var, on)
    model.Maximize(cp_model.LinearExpr.WeightedSum([v for _, v in terms], [c for c, _ in terms]))
    cp = cp_model.CpSolver()
    cp.parameters.num_search_workers = max(1, int(workers))
    if program.edges is not None and np.any(program.edge_score):
        # pairwise products (eq. 5.12) make a frustrated quadratic problem: CP-SAT's default
        # search barely moves its bound there, its full LP relaxation with cuts (level 2) proves
        # it in seconds (seen here: > 300 s vs 3 s on a 200-node tree with 587 edges)
        cp.parameters.linearization_level = 2
    if time_limit:
        cp.parameters.max_time_in_seconds = float(time_limit)
    status = cp.Solve(model)
    if status not in (cp_model.OPTIMAL, cp_model.FEASIBLE):
        if status == cp_model.UNKNOWN and program.hint is not None and x is None:
            # stopped by the time limit before any solution: the hint is feasible
            return (np.asarray(program.hint, dtype=bool).copy(), np.full(n, -1, dtype=np.int64),
                    float(cp.BestObjectiveBound() / scale + program.constant), "feasible")
        raise RuntimeError(f"CP-SAT found no cut: {cp.StatusName(status)}")
    selected = np.array([bool(cp.Value(v)) for v in a])
    classes = np.full(n, -1, dtype=np.int64)
    if x is not None:
        for i in np.flatnonzero(selected):
            classes[i] = next(c for c, v in enumerate(x[i]) if cp.Value(v))
    bound = cp.BestObjectiveBound() / scale + program.constant
    return selected, classes, float(bound), "optimal" if status == cp_model.OPTIMAL else "feasible"


def _solve_scip(program: CutProgram, time_limit, workers):
    from ortools.linear_solver import pywraplp

    solver = pywraplp.Solver.CreateSolver("SCIP")
    if solver is None:  # pragma: no cover - SCIP ships with the ortools wheels
        raise RuntimeError("OR-Tools was built without SCIP")
    n = program.num_nodes
    a = [solver.BoolVar(f"a{i}") for i in range(n)]
    objective = solver.Objective()
    for i, s in enumerate(program.node_score):
        objective.SetCoefficient(a[i], float(s))
    for path in program.paths:
        expr = solver.Sum([a[i] for i in path])
        solver.Add(expr == 1 if program.complete else expr <= 1)
    x = None
    if program.class_score is not None:
        k = program.class_score.shape[1]
        x = [[solver.BoolVar(f"x{i}_{c}") for c in range(k)] for i in range(n)]
        for i in range(n):
            solver.Add(solver.Sum(x[i]) == a[i])
            for c in range(k):
                objective.SetCoefficient(x[i][c], float(program.class_score[i, c]))
    if program.edges is not None:
        for e, (i, j) in enumerate(np.asarray(program.edges).tolist()):
            s = float(program.edge_score[e])
            if s == 0:
                continue
            p = solver.BoolVar(f"p{e}")
            if s > 0:
                solver.Add(p <= a[i])
                solver.Add(p <= a[j])
            else:
                solver.Add(a[i] + a[j] - p <= 1)
            objective.SetCoefficient(p, s)
    if program.overlap is not None:
        ov = program.overlap
        for g, cand in enumerate(ov.candidates):
            ranked, last = _sorted_candidates(cand, ov.iou[g])
            o = [solver.BoolVar(f"o{g}_{i}") for i in ranked]
            none = [] if program.complete else [solver.BoolVar(f"o{g}_none")]
            solver.Add(solver.Sum([*o, *none]) == 1)
            for var, i in zip(o, ranked):
                solver.Add(var <= a[i])
                objective.SetCoefficient(var, float(ov.theta[g, i]))
            for var in none:
                objective.SetCoefficient(var, float(ov.theta_none[g]))
            cum, prev = [], None
            for t, var in enumerate(o):
                if prev is None:
                    cum.append(var)
                else:
                    s_t = solver.NumVar(0.0, 1.0, f"S{g}_{t}")
                    solver.Add(s_t == prev + var)
                    cum.append(s_t)
                prev = cum[-1]
            for t, i in enumerate(ranked):
                solver.Add(a[i] <= cum[last[t]])
    objective.SetMaximization()
    params = pywraplp.MPSolverParameters()
    params.SetDoubleParam(pywraplp.MPSolverParameters.RELATIVE_MIP_GAP, 0.0)
    if time_limit:
        solver.SetTimeLimit(int(time_limit * 1000))
    if program.hint is not None:
        solver.SetHint(a, [float(v) for v in np.asarray(program.hint, dtype=bool)])
    status = solver.Solve(params)
    if status not in (pywraplp.Solver.OPTIMAL, pywraplp.Solver.FEASIBLE):
        if status == pywraplp.Solver.NOT_SOLVED and program.hint is not None and x is None:
            return (np.asarray(program.hint, dtype=bool).copy(), np.full(n, -1, dtype=np.int64),
                    float(objective.BestBound() + program.constant), "feasible")
        raise RuntimeError(f"SCIP found no cut (status {status})")
    selected = np.array([v.solution_value() > 0.5 for v in a])
    classes = np.full(n, -1, dtype=np.int64)
    if x is not None:
        for i in np.flatnonzero(selected):
            classes[i] = int(np.argmax([v.solution_value() for v in x[i]]))
    bound = objective.BestBound() + program.constant
    return selected, classes, float(bound), "optimal" if status == pywraplp.Solver.OPTIMAL else "feasible"
