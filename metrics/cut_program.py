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
  quadratically, with the number of candidates;
- loss-augmented inference maximises the coverage loss, i.e. *minimises* each ``g``'s best
  overlap: there (complete cuts, ``θ_g`` not increasing with the overlap) the ``o`` variables
  are not needed at all, and the HiGHS/SCIP rows use the epigraph ``v_g ≤ Σ_{i ∈ γ} θ_gi a_i``
  per leaf-to-root path ``γ`` meeting ``g`` (:func:`epigraph_applies`; about half the solve time
  on learned trees of 400-1,600 regions, the same optimum: bench/bench_tree_cut.py). The CUB
  (which maximises the best overlap) keeps eqs. 5.18-5.20;
- the HiGHS/SCIP rows of negative pairwise terms get valid path rows
  (:func:`path_pair_rows`: eq. 5.11 times ``a_i``), which tighten the LP relaxation where the
  loss and small learned pairwise terms compete (BCFW's oracles after a few passes: 59 → 1.2
  and 27 → 3.5 CPU s on two full-resolution trees, the same optima).

Solvers: OR-Tools CP-SAT (default; the objective is scaled to integers so that its largest
coefficient is ``2^40``; rounding moves no cut's value by more than ``(#terms) · 2^-41`` of
that coefficient), HiGHS or SCIP through ``model_builder`` (floating point, zero relative
gap), or ``"highs-lp"``: HiGHS's LP relaxation, accepted when its cut is integral and reaches
the relaxation's bound (then it is optimal), else HiGHS's branch and bound (see
:func:`_solve_lp_first`). The returned objective is recomputed in floating point from the
solution.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np

#: largest objective coefficient after CP-SAT's integer scaling
OBJECTIVE_SCALE = float(1 << 40)
SOLVERS = ("cp-sat", "highs", "highs-lp", "scip", "glop-bb")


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
    fixed_off
        ``(R,)`` bool, regions known to be unselected in every optimum (e.g. by
        :func:`nyud.baselines.inference.tree_cut.dominated_regions`): ``a_i = 0``, and the
        paths, pairwise terms and overlap candidates lose them before the program is built.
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
    fixed_off: np.ndarray | None = None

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


def without_fixed(program: CutProgram) -> CutProgram:
    """``program`` with its ``fixed_off`` regions removed from the paths (duplicates merged),
    the pairwise terms and the overlap candidates; the same optimum (they are 0 there)."""
    off = program.fixed_off
    if off is None or not np.any(off):
        return program
    off = np.asarray(off, dtype=bool)
    seen: dict[tuple, None] = {}
    for path in program.paths:
        kept = tuple(int(i) for i in path if not off[i])
        if not kept and program.complete:
            raise ValueError("fixed_off empties a leaf-to-root path of a complete cut")
        seen[kept] = None
    paths = tuple(np.array(p, dtype=np.int64) for p in seen if p)
    edges, edge_score = program.edges, program.edge_score
    if edges is not None and len(edges):
        keep = ~(off[edges[:, 0]] | off[edges[:, 1]])
        edges, edge_score = edges[keep], np.asarray(edge_score)[keep]
    overlap = program.overlap
    if overlap is not None:
        overlap = replace(overlap, candidates=tuple(c[~off[c]] for c in overlap.candidates))
    return replace(program, paths=paths, edges=edges, edge_score=edge_score, overlap=overlap)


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
                      workers: int = 1, node_limit: int | None = None,
                      deterministic_time: float | None = None) -> CutSolution:
    """Solve ``program`` exactly, or until a limit stops the solver (the status says which).

    Limits: ``node_limit`` — branch-and-bound nodes of HiGHS (``mip_max_nodes``) or SCIP
    (``limits/nodes``); ``deterministic_time`` — CP-SAT's deterministic time (its work count in
    "deterministic seconds", also for the CP-SAT fallback of a failed HiGHS solve). Both count
    work, not seconds, so a stopped solve stops at the same point however loaded the machine
    is: the results do not depend on the load. ``time_limit`` (wall-clock seconds) is the
    backstop only; a solve it stops depends on the load.
    """
    if solver not in SOLVERS:
        raise ValueError(f"solver must be one of {SOLVERS}, got {solver!r}")
    t0 = time.perf_counter()
    objective_of = program
    program = without_fixed(program)
    used = solver  # the glop-bb branch and bound may hand over to CP-SAT
    if solver == "cp-sat":
        selected, classes, bound, status = _solve_cp_sat(program, time_limit, workers, deterministic_time)
    elif solver == "highs-lp":
        selected, classes, bound, status = _solve_lp_first(program, time_limit, node_limit,
                                                           deterministic_time)
    elif solver == "glop-bb":
        selected, classes, bound, status, used = _solve_branch_and_bound(program, time_limit, node_limit,
                                                                         deterministic_time)
    else:
        selected, classes, bound, status = _solve_mip(program, solver, time_limit, node_limit=node_limit,
                                                      deterministic_time=deterministic_time)
    objective = objective_of.objective(selected, classes if program.class_score is not None else None)
    return CutSolution(selected, classes, objective, bound, status, used, time.perf_counter() - t0)


def _coefficients(program: CutProgram) -> list[np.ndarray]:
    parts = [np.asarray(program.node_score, dtype=np.float64)]
    if program.class_score is not None:
        parts.append(np.asarray(program.class_score).ravel())
    if program.edge_score is not None:
        parts.append(np.asarray(program.edge_score, dtype=np.float64))
    if program.overlap is not None:
        parts += [program.overlap.theta.ravel(), program.overlap.theta_none]
    return parts


def _solve_cp_sat(program: CutProgram, time_limit, workers, deterministic_time=None):
    from ortools.sat.python import cp_model

    peak = max((float(np.abs(p).max()) for p in _coefficients(program) if p.size), default=0.0)
    scale = OBJECTIVE_SCALE / peak if peak > 0 else 1.0

    def coef(value: float) -> int:
        return int(round(float(value) * scale))

    n = program.num_nodes
    model = cp_model.CpModel()
    a = [model.NewBoolVar(f"a{i}") for i in range(n)]
    if program.fixed_off is not None:
        for i in np.flatnonzero(program.fixed_off).tolist():
            model.Add(a[i] == 0)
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
    if deterministic_time:
        cp.parameters.max_deterministic_time = float(deterministic_time)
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


@dataclass(frozen=True)
class SparseForm:
    """The cut program as arrays: ``max c·v  s.t.  lower ≤ A v ≤ upper,  0 ≤ v ≤ 1``.

    ``integer`` marks the variables that must be binary: ``a`` (and ``x`` with classes). The
    others (``p``, ``o``, ``o∅``, the cumulative ``S``) are left continuous: once ``a`` is binary,
    every optimal ``p_ij`` is ``min(a_i, a_j)`` (positive score) or ``max(0, a_i + a_j − 1)``
    (negative), and the ``o`` of one ground-truth region may only spread its unit over selected
    regions tied for the best overlap, which share one coefficient; so the optimum is that of
    the binary program (and the returned objective is recomputed from ``a`` anyway).
    """

    objective: np.ndarray
    matrix: object  # scipy.sparse.csr_matrix
    lower: np.ndarray
    upper: np.ndarray
    integer: np.ndarray
    num_classes: int
    variable_upper: np.ndarray


class _Rows:
    """Accumulates sparse constraint rows (COO triplets) block by block."""

    def __init__(self) -> None:
        self.rows, self.cols, self.vals, self.lower, self.upper = [], [], [], [], []
        self.count = 0

    def add(self, row, col, val, lower, upper) -> None:
        upper = np.asarray(upper, dtype=np.float64).ravel()
        self.rows.append(np.asarray(row, dtype=np.int64) + self.count)
        self.cols.append(np.asarray(col, dtype=np.int64))
        self.vals.append(np.asarray(val, dtype=np.float64))
        self.lower.append(np.broadcast_to(np.asarray(lower, dtype=np.float64), upper.shape))
        self.upper.append(upper)
        self.count += upper.size


def sparse_form(program: CutProgram, *, epigraph: bool | None = None) -> SparseForm:
    """Build the program's rows with array operations (no per-term Python objects).

    Variable layout: ``a`` (R) | ``x`` (R·K, with classes) | ``p`` (one per edge with a non-zero
    score) | per ground-truth region ``g``: ``o_g`` (its candidates by decreasing overlap),
    ``o_g∅`` (incomplete cuts), ``S_g`` (cumulative sums of ``o_g``) — or, where
    :func:`epigraph_applies` (``epigraph=None``: whenever it does; False: never), one ``v_g``
    per ground-truth region instead.
    """
    from scipy import sparse

    n = program.num_nodes
    rows = _Rows()
    objective = [np.asarray(program.node_score, dtype=np.float64)]
    integer = [np.ones(n, dtype=bool)]
    nvar = n

    def new(count: int, coef, binary: bool = False) -> np.ndarray:
        nonlocal nvar
        idx = nvar + np.arange(count)
        nvar += count
        objective.append(np.broadcast_to(np.asarray(coef, dtype=np.float64), (count,)))
        integer.append(np.full(count, binary))
        return idx

    # eq. 5.11 (or at most one): one row per leaf-to-root path
    lengths = np.array([len(p) for p in program.paths], dtype=np.int64)
    n_paths = lengths.size
    rows.add(np.repeat(np.arange(n_paths), lengths),
             np.concatenate(program.paths) if n_paths else np.zeros(0, np.int64), np.ones(lengths.sum()),
             1.0 if program.complete else -np.inf, np.ones(n_paths))
    k = 0
    if program.class_score is not None:  # eqs. 5.8-5.10: Σ_k x_ik = a_i
        k = program.class_score.shape[1]
        x = new(n * k, np.asarray(program.class_score, dtype=np.float64).ravel(), binary=True)
        rows.add(np.concatenate([np.repeat(np.arange(n), k), np.arange(n)]),
                 np.concatenate([x, np.arange(n)]), np.concatenate([np.ones(n * k), -np.ones(n)]),
                 0.0, np.zeros(n))
    if program.edges is not None and len(program.edges):
        score = np.asarray(program.edge_score, dtype=np.float64)
        keep = score != 0
        edges = np.asarray(program.edges, dtype=np.int64).reshape(-1, 2)[keep]
        score = score[keep]
        p = new(score.size, score)
        up = np.flatnonzero(score > 0)  # eq. 5.12, upper side: p - a_i <= 0, p - a_j <= 0
        m = up.size
        rows.add(np.repeat(np.arange(2 * m), 2),
                 np.column_stack([np.concatenate([p[up], p[up]]),
                                  np.concatenate([edges[up, 0], edges[up, 1]])]).ravel(),
                 np.tile([1.0, -1.0], 2 * m), -np.inf, np.zeros(2 * m))
        down = np.flatnonzero(score < 0)  # lower side: a_i + a_j - p <= 1
        m = down.size
        rows.add(np.repeat(np.arange(m), 3), np.column_stack([edges[down], p[down]]).ravel(),
                 np.tile([1.0, 1.0, -1.0], m), -np.inf, np.ones(m))
        if PATH_PAIR_ROWS and m:
            row, col, val = path_pair_rows(program.paths, n, edges[down], p[down])
            rows.add(row, col, val, -np.inf, np.ones(int(row.max(initial=-1)) + 1))
    if epigraph is None:
        epigraph = program.overlap is not None and epigraph_applies(program)
    elif epigraph and not (program.overlap is not None and epigraph_applies(program)):
        raise ValueError("the epigraph form needs a complete cut and a loss falling with the overlap")
    v_upper = np.zeros(0)
    if epigraph:  # a loss that falls as the best overlap rises: see epigraph_applies
        ov = program.overlap
        g_count = len(ov.candidates)
        v = new(g_count, 1.0)
        v_upper = np.array([float(ov.theta[g, c].max()) if c.size else 0.0
                            for g, c in enumerate(ov.candidates)])
        mask = np.zeros((g_count, n), dtype=bool)
        for g, cand in enumerate(ov.candidates):
            mask[g, cand] = True
        firsts = np.array([int(path[0]) for path in program.paths], dtype=np.int64)
        gs, ps = np.nonzero(mask[:, firsts])  # (g, path) with the path's lowest node meeting g
        lengths_gp = lengths[ps]
        starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
        flat = np.concatenate(program.paths) if n_paths else np.zeros(0, np.int64)
        cols = flat[np.repeat(starts[ps], lengths_gp) + _ranges(lengths_gp)]
        row_of = np.repeat(np.arange(gs.size), lengths_gp)
        # v_g - Σ_{i ∈ γ} θ_gi a_i <= 0
        rows.add(np.concatenate([np.arange(gs.size), row_of]),
                 np.concatenate([v[gs], cols]),
                 np.concatenate([np.ones(gs.size), -ov.theta[np.repeat(gs, lengths_gp), cols]]),
                 -np.inf, np.zeros(gs.size))
    elif program.overlap is not None:
        ov = program.overlap
        for g, cand in enumerate(ov.candidates):
            ranked, last = _sorted_candidates(cand, ov.iou[g])
            t = ranked.size
            o = new(t, ov.theta[g, ranked])
            none = new(1, ov.theta_none[g]) if not program.complete else np.zeros(0, np.int64)
            members = np.concatenate([o, none])
            rows.add(np.zeros(members.size), members, np.ones(members.size), 1.0, np.ones(1))  # (5.19)
            rows.add(np.repeat(np.arange(t), 2), np.column_stack([o, ranked]).ravel(),  # (5.18)
                     np.tile([1.0, -1.0], t), -np.inf, np.zeros(t))
            if t == 0:
                continue
            cum = new(t, 0.0)  # S_0 = o_0, S_t = S_{t-1} + o_t
            rows.add(np.concatenate([[0, 0], np.repeat(np.arange(1, t), 3)]),
                     np.concatenate([[cum[0], o[0]],
                                     np.column_stack([cum[1:], cum[:-1], o[1:]]).ravel()]),
                     np.concatenate([[1.0, -1.0], np.tile([1.0, -1.0, -1.0], t - 1)]), 0.0, np.zeros(t))
            need = np.flatnonzero((last < t - 1) | (none.size > 0))  # (5.20): a_j - S_last(j) <= 0
            rows.add(np.repeat(np.arange(need.size), 2),
                     np.column_stack([ranked[need], cum[last[need]]]).ravel(),
                     np.tile([1.0, -1.0], need.size), -np.inf, np.zeros(need.size))
    cat = np.concatenate
    matrix = sparse.csr_matrix((cat(rows.vals), (cat(rows.rows), cat(rows.cols))), shape=(rows.count, nvar))
    variable_upper = np.ones(nvar)
    if epigraph:
        variable_upper[v] = v_upper
    if program.fixed_off is not None:
        variable_upper[:n][np.asarray(program.fixed_off, dtype=bool)] = 0.0
    return SparseForm(cat(objective), matrix, cat(rows.lower), cat(rows.upper), cat(integer), k,
                      variable_upper)


#: add :func:`path_pair_rows` to the rows of negative pairwise terms (HiGHS/SCIP); False gives
#: eq. 5.12 alone (the formulation before, kept for bench/bench_tree_cut.py's comparison)
PATH_PAIR_ROWS = True


def ancestor_matrix(paths: tuple[np.ndarray, ...], n: int) -> np.ndarray:
    """``(n, n)`` bool, ``[i, j]`` True when ``j`` is a proper ancestor of ``i`` (``j`` after
    ``i`` on a leaf-to-root path)."""
    anc = np.zeros((n, n), dtype=bool)
    if not paths:
        return anc
    lengths = np.array([len(path) for path in paths], dtype=np.int64)
    flat = np.concatenate(paths).astype(np.int64)
    left = np.repeat(lengths, lengths) - _ranges(lengths) - 1  # nodes after each entry on its path
    for d in range(1, int(lengths.max())):
        at = np.flatnonzero(left >= d)
        anc[flat[at], flat[at + d]] = True
    return anc


def path_pair_rows(paths: tuple[np.ndarray, ...], n: int, edges: np.ndarray,
                   p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Valid rows that tighten the LP of negative pairwise terms (eq. 5.12's lower side).

    For a region ``i``, a chain ``C`` of its negative-score neighbours on one leaf-to-root path
    (a neighbour ``x`` with no neighbour below it, and its neighbour ancestors; all coexisting
    with ``i``) and the common ancestors ``A`` of ``i`` and ``x``::

        a_i + Σ_{j ∈ C} (a_j − p_ij) + Σ_{k ∈ A} a_k ≤ 1

    Why it holds at every cut with ``p_ij = a_i a_j`` (the value the optimum takes for a
    negative score once ``a`` is binary): if ``a_i = 1``, no ancestor of ``i`` is selected and at
    most one ``j ∈ C`` (they share a path), whose ``a_j − p_ij`` is then 0: the left side is 1;
    if ``a_i = 0``, the left side counts selected nodes of ``C ∪ A``, all on the path through
    ``x``: at most 1. It is the path constraint (5.11) through ``x`` multiplied by ``a_i``
    (a reformulation-linearisation step), with the products that are not pairwise terms bounded.
    With ``C = {j}`` and ``A = ∅`` it is eq. 5.12's ``a_i + a_j − p_ij ≤ 1`` (not repeated); the
    ancestors forbid the LP's cheapest fractional point, half of ``i`` and ``j`` with half of
    their common parent, where ``p_ij = 0`` (on learned trees after a few BCFW passes the LP
    bound's gap fell ~8× and the slowest oracles 5-50×, bench/bench_tree_cut.py). The optimum
    is unchanged: only valid rows are added and the rows of eq. 5.12 stay.

    Returns the rows as COO triplets ``(row, column, value)`` (right side 1); ``p[e]`` is the
    variable of ``edges[e]``. Built with array operations (one ``(n, n)`` ancestor matrix).
    """
    from scipy import sparse

    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    p = np.asarray(p, dtype=np.int64)
    empty = (np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0))
    if edges.size == 0:
        return empty
    anc = ancestor_matrix(paths, n)
    a_end, b_end = edges[:, 0], edges[:, 1]
    coexist = ~(anc[a_end, b_end] | anc[b_end, a_end])
    heads = np.concatenate([a_end[coexist], b_end[coexist]])
    others = np.concatenate([b_end[coexist], a_end[coexist]])
    pvars = np.concatenate([p[coexist], p[coexist]])
    if heads.size == 0:
        return empty
    neighbour = np.zeros((n, n), dtype=bool)
    neighbour[heads, others] = True
    pvar = np.full((n, n), -1, dtype=np.int64)
    pvar[heads, others] = pvars
    # [i, j]: how many neighbours of i lie below j; a neighbour with none is the lowest of its chain
    below = sparse.csr_matrix(neighbour, dtype=np.int32) @ anc.astype(np.int32)
    lowest = np.asarray(below[heads, others]).ravel() == 0
    i_of, x_of = heads[lowest], others[lowest]
    members = neighbour[i_of] & anc[x_of]  # (L, n): i's neighbours above x
    common = anc[i_of] & anc[x_of]          # (L, n): the common ancestors of i and x
    keep = members.any(axis=1) | common.any(axis=1)  # else eq. 5.12's own row
    i_of, x_of, members, common = i_of[keep], x_of[keep], members[keep], common[keep]
    count = i_of.size
    if count == 0:
        return empty
    rm, jm = np.nonzero(members)
    rc, kc = np.nonzero(common)
    r = np.arange(count)
    row = np.concatenate([r, r, r, rm, rm, rc])
    col = np.concatenate([i_of, x_of, pvar[i_of, x_of], jm, pvar[i_of[rm], jm], kc])
    val = np.concatenate([np.ones(2 * count), -np.ones(count), np.ones(rm.size), -np.ones(rm.size),
                          np.ones(rc.size)])
    return row, col, val


def _ranges(lengths: np.ndarray) -> np.ndarray:
    """``[0..l_0-1, 0..l_1-1, ...]`` for the given lengths."""
    total = int(lengths.sum())
    starts = np.repeat(np.cumsum(lengths) - lengths, lengths)
    return np.arange(total) - starts


def epigraph_applies(program: CutProgram) -> bool:
    """Whether the overlap terms may be written as an epigraph (no ``o`` variables).

    For a complete cut whose ``θ_g`` does not increase with the overlap (the coverage loss of
    eq. 5.16, ``θ_gi = w_g (1 − O(g, i))``, ``w_g ≥ 0``), ``θ_{g, best(g)} = min_{i selected, i ∩ g ≠ ∅}
    θ_gi``: maximising it is maximising a minimum, which one continuous ``v_g ≤ θ_gi`` per
    selected candidate expresses. Written per leaf-to-root path ``γ`` whose lowest node meets ``g``
    (every node of ``γ`` then meets ``g``)::

        v_g ≤ Σ_{i ∈ γ} θ_gi a_i

    exactly one ``a_i`` of ``γ`` is 1, so the right side is the ``θ_gi`` of the region selected
    on ``γ``; each selected region meeting ``g`` contains a leaf meeting ``g``, whose path gives
    its row, so at the optimum ``v_g`` is the minimum over the selected candidates: the same
    objective at every cut as eqs. 5.18-5.20, with ``|paths meeting g|`` rows instead of their
    ``o_gi``, ``S_gt`` and about four rows per candidate. Needed: complete cuts, ``θ ≥ 0`` and,
    per ``g``, ``θ_gi ≤ θ_gj`` whenever ``O(g, i) > O(g, j)`` and equal ``θ`` at equal overlaps
    (the CUB's ``θ = w_g O`` increases, so it keeps the ``o`` variables).
    """
    ov = program.overlap
    if ov is None or not program.complete:
        return False
    for g, cand in enumerate(ov.candidates):
        if cand.size < 2:
            if cand.size and ov.theta[g, cand[0]] < 0:
                return False
            continue
        iou, theta = ov.iou[g, cand], ov.theta[g, cand]
        order = np.argsort(-iou, kind="stable")
        iou, theta = iou[order], theta[order]
        if theta.min() < 0 or np.any(np.diff(theta) < 0):  # θ must not fall as overlap falls
            return False
        if np.any((np.diff(iou) == 0) & (np.diff(theta) != 0)):
            return False
    return True


#: model_builder backends and the settings that make them exact (zero relative gap)
_MIP_BACKENDS = {"highs": "mip_rel_gap=0\npresolve=off\noutput_flag=false", "scip": "limits/gap = 0"}


def _mip_model(form: SparseForm, *, integral: bool = True):
    """The sparse rows as an OR-Tools ``model_builder`` model (``integral``: ``a``, ``x`` binary)."""
    from ortools.linear_solver.python import model_builder as mb

    nvar = form.objective.size
    model = mb.Model()
    helper = model.helper
    helper.fill_model_from_sparse_data(np.zeros(nvar), form.variable_upper, form.objective, form.lower,
                                       form.upper, form.matrix)
    if integral:
        for v in np.flatnonzero(form.integer).tolist():
            helper.set_var_integrality(v, True)
    helper.set_maximize(True)
    return model


def _solve_mip(program: CutProgram, backend: str, time_limit, form: SparseForm | None = None, *,
               node_limit: int | None = None, deterministic_time: float | None = None):
    """HiGHS or SCIP through OR-Tools' ``model_builder``, the rows filled from sparse arrays.

    A solve stopped by ``node_limit`` with a cut is ``"feasible"`` (HiGHS reports no bound then:
    OR-Tools copies the objective, so the bound is returned as +inf); without one, or on any other
    failure of the backend, the same program goes to CP-SAT (with the hint and
    ``deterministic_time``): either way the answer does not depend on the machine's load."""
    from ortools.linear_solver.python import model_builder as mb

    form = sparse_form(program) if form is None else form
    n, nvar = program.num_nodes, form.objective.size
    model = _mip_model(form)
    if program.hint is not None and backend == "scip":  # (OR-Tools' HiGHS bridge crashes on hints)
        for i, on in enumerate(np.asarray(program.hint, dtype=bool).tolist()):
            model.helper.add_hint(i, float(on))
    solver = mb.Solver(backend)
    if not solver.solver_is_supported():  # pragma: no cover - both ship with the ortools wheels
        raise RuntimeError(f"OR-Tools was built without {backend}")
    params = _MIP_BACKENDS[backend]
    if node_limit is not None:
        params += (f"\nmip_max_nodes={int(node_limit)}" if backend == "highs"
                   else f"\nlimits/nodes = {int(node_limit)}")
    solver.set_solver_specific_parameters(params)
    if time_limit:
        solver.set_time_limit_in_seconds(float(time_limit))
    t0 = time.perf_counter()
    status = solver.solve(model)
    done = {mb.SolveStatus.OPTIMAL: "optimal", mb.SolveStatus.FEASIBLE: "feasible"}
    if status not in done:
        raw = solver._Solver__solve_helper  # the bound without model_builder's pandas NA
        stopped = status == mb.SolveStatus.NOT_SOLVED and time_limit and (
            time.perf_counter() - t0 >= 0.9 * float(time_limit))
        if stopped and program.hint is not None and program.class_score is None:
            # stopped by the time limit before any solution: the hint is feasible
            bound = raw.best_objective_bound() if raw.has_response() else float("inf")
            return (np.asarray(program.hint, dtype=bool).copy(), np.full(n, -1, dtype=np.int64),
                    float(bound) + program.constant, "feasible")
        if stopped:
            raise RuntimeError(f"{backend} found no cut within {time_limit} s")
        # any other failure of the backend (status {status.name}): the same program on CP-SAT
        left = None if not time_limit else max(1.0, float(time_limit) - (time.perf_counter() - t0))
        return _solve_cp_sat(program, left, 1, deterministic_time)
    values = _values(solver, nvar)
    selected, classes = _decode_cut(values, n, form.num_classes)
    bound = float(solver.best_objective_bound + program.constant)
    if status == mb.SolveStatus.FEASIBLE and backend == "highs":
        bound = float("inf")  # OR-Tools' HiGHS bridge reports the incumbent as the bound
    return selected, classes, bound, done[status]


def _decode_cut(values: np.ndarray, n: int, num_classes: int) -> tuple[np.ndarray, np.ndarray]:
    """``(selected, classes)`` from a solved program's variable values: ``a`` first, then the
    ``(n, K)`` block of ``x`` (class ``-1`` where a region is not selected or K = 0)."""
    selected = values[:n] > 0.5
    classes = np.full(n, -1, dtype=np.int64)
    if num_classes:
        x = values[n:n + n * num_classes].reshape(n, num_classes)
        classes[selected] = np.argmax(x[selected], axis=1)
    return selected, classes


#: HiGHS settings of the LP relaxation (simplex without presolve: faster on these small sparse
#: programs, seen 0.2 vs 0.29 CPU s on a 1,430-node tree) and tighter-than-default tolerances
_LP_SETTINGS = ("output_flag=false\npresolve=off\nprimal_feasibility_tolerance=1e-9\n"
                "dual_feasibility_tolerance=1e-9")
#: how far from 0/1 a relaxed ``a``/``x`` may be and still count as integral
_INTEGRAL_TOLERANCE = 1e-6


def _solve_lp_first(program: CutProgram, time_limit, node_limit=None, deterministic_time=None):
    """The LP relaxation by HiGHS; if its binary variables come out integral, that cut is optimal.

    Why this is exact: the relaxation's optimum ``z_LP`` bounds the integer program's from
    above, so an integral ``a`` (and ``x``) of the relaxation, whose objective recomputed from
    the cut reaches ``z_LP`` (to the solver's tolerances), is an integer optimum (the continuous
    ``o``/``S``/``p`` need not be integral, see :class:`SparseForm`). The summed form of (5.20)
    makes the relaxation tight on the CUB's programs: it was integral on 11 of the 12 weighted
    and unweighted CUB programs of ``bench/data/tree_cut_cases.npz``. Otherwise (a fractional
    vertex, or the relaxation's cut falls short of its bound) HiGHS's branch and bound solves
    the same rows with the remaining time.
    """
    from ortools.linear_solver.python import model_builder as mb

    t0 = time.perf_counter()
    form = sparse_form(program)
    n, nvar = program.num_nodes, form.objective.size
    solver = mb.Solver("highs")
    solver.set_solver_specific_parameters(_LP_SETTINGS)
    if time_limit:
        solver.set_time_limit_in_seconds(float(time_limit))
    if solver.solve(_mip_model(form, integral=False)) == mb.SolveStatus.OPTIMAL:
        values = _values(solver, nvar)
        binary = values[np.flatnonzero(form.integer)]
        if np.all(np.abs(binary - np.round(binary)) <= _INTEGRAL_TOLERANCE):
            selected, classes = _decode_cut(values, n, form.num_classes)
            bound = float(solver.objective_value + program.constant)
            reached = program.objective(selected, classes if form.num_classes else None)
            if program.feasible(selected) and reached >= bound - 1e-9 * max(1.0, abs(bound)):
                return selected, classes, bound, "optimal"
    remaining = None
    if time_limit:
        remaining = max(float(time_limit) - (time.perf_counter() - t0), 1e-3)
    return _solve_mip(program, "highs", remaining, form=form, node_limit=node_limit,
                      deterministic_time=deterministic_time)


#: LPs the GLOP branch and bound solves before it hands a program to CP-SAT. Why: on the
#: benchmark's loss-augmented oracles in training (trees of ~1,700 nodes, ~5,600 edges, small
#: ``w``) the branch and bound solved 99.1 % of 1,056 of them in under 3 s (median 0.31 s, ≈ 22 ms per LP),
#: but a few per pass run into thousands of LPs (5,000 LPs, 112 CPU s, still open), where CP-SAT,
#: started from the branch and bound's incumbent, proves the optimum in 7-9 CPU s
#: (docs/global-tree-cut.md, "Hard oracles")
BB_HANDOVER_NODES = 200


def _solve_branch_and_bound(program: CutProgram, time_limit, node_limit=None, deterministic_time=None):
    """:func:`nyud.metrics.cut_branch_and_bound.branch_and_bound` (GLOP, warm-started LPs) for up
    to :data:`BB_HANDOVER_NODES` LPs (or ``node_limit`` if lower), then, if the optimum is not
    proven yet, CP-SAT on the same program from the best cut found (its work limited by
    ``deterministic_time``); with class variables, or if GLOP fails, HiGHS's branch and bound
    on the same rows. Returns ``(selected, classes, bound, status, solver)``."""
    from nyud.metrics.cut_branch_and_bound import branch_and_bound

    t0 = time.perf_counter()
    form = sparse_form(program)
    no_classes = np.full(program.num_nodes, -1, dtype=np.int64)
    if form.num_classes == 0:
        budget = BB_HANDOVER_NODES if node_limit is None else min(int(node_limit), BB_HANDOVER_NODES)
        try:
            selected, bound, status, _ = branch_and_bound(program, form, node_limit=budget,
                                                          time_limit=time_limit)
        except RuntimeError:  # GLOP stopped without an LP optimum: the same rows in HiGHS
            pass
        else:
            if status == "optimal" or (node_limit is not None and int(node_limit) <= budget):
                return selected, no_classes, bound, status, "glop-bb"
            left = None if not time_limit else max(float(time_limit) - (time.perf_counter() - t0), 1e-3)
            cp_selected, _, cp_bound, cp_status = _solve_cp_sat(replace(program, hint=selected), left, 1,
                                                                deterministic_time)
            if program.objective(cp_selected) < program.objective(selected):
                cp_selected = selected  # CP-SAT stopped below the incumbent it was given
            return cp_selected, no_classes, min(bound, cp_bound), cp_status, "glop-bb+cp-sat"
    return (*_solve_mip(program, "highs", time_limit, form=form, node_limit=node_limit,
                        deterministic_time=deterministic_time), "highs")


def _values(solver, nvar: int) -> np.ndarray:
    """All variable values at once (model_builder's per-variable API is pandas-based)."""
    helper = solver._Solver__solve_helper  # the vectorised accessor has no public wrapper
    return np.asarray(helper.variable_values(), dtype=np.float64)[:nvar]
