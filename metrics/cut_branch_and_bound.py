"""Exact branch and bound over a cut program's LP relaxation, warm-started (OR-Tools GLOP).

Why: on BCFW's loss-augmented oracles after a few passes (small learned potentials next to a
coverage loss of order 1) the LP relaxation of :func:`~nyud.metrics.cut_program.sparse_form` is
a mixture of two cuts, and HiGHS through ``model_builder`` spends most of its time on LPs that
it cannot warm-start (root LP ~1.7 of 3 CPU s on a 1,173-node tree). GLOP through MathOpt keeps
its basis between solves: after the root LP, each branch's LP takes a few dozen dual simplex
iterations (0.02-0.1 s), so a small best-first branch and bound solves those programs in
0.3-0.9 CPU s (bench/bench_tree_cut.py, docs/global-tree-cut.md).

The algorithm (textbook LP-based branch and bound):

- root: the LP of ``max c·v, lower ≤ A v ≤ upper, 0 ≤ v ≤ u`` by GLOP with presolve; its basis
  warm-starts the next solve, which runs without presolve (so GLOP keeps its factorised basis);
- a node is a set of binary variables fixed to 0 or 1 (variable bounds); its LP optimum
  ``z`` bounds every integer solution below it; nodes are taken best bound first;
- a node is pruned when ``z ≤ incumbent + tol`` (``tol = 1e-9 · max(1, |incumbent|)``, tighter
  than HiGHS's default absolute MIP gap of 1e-6), or when its LP is infeasible;
- an LP whose binary variables are integral (within 1e-6) gives a cut; its objective is
  recomputed from the cut (:meth:`CutProgram.objective`) and it becomes the incumbent if better;
- else the node branches on the most fractional binary variable (``|v − ½|`` smallest; ties: the
  lowest index), children ``v = 1`` and ``v = 0``;
- incumbents also come from the program's hint and, at every node, from rounding: the complete
  cut of largest total LP value ``Σ a_i`` (a DP over the tree), recomputed exactly.

When the queue empties, the incumbent is optimal (every integer solution is below a pruned
node or was evaluated). ``node_limit`` / ``time_limit`` stop it early: status ``"feasible"``
with the largest open bound.

GLOP is driven through ``ortools.math_opt.core.python.solver`` with protocol buffers built from
the sparse arrays, and only the binary variables' values are read back: MathOpt's Python model
parses the full basis into Python objects after each solve (~0.2 s here), which would cost more
than the solves.
"""

from __future__ import annotations

import heapq
import time

import numpy as np

#: how far from 0/1 an LP value may be and still count as integral (as for "highs-lp")
INTEGRAL_TOLERANCE = 1e-6
#: relative pruning tolerance: a node whose bound exceeds the incumbent by less is pruned
PRUNE_TOLERANCE = 1e-9


class WarmLP:
    """One LP (a :class:`~nyud.metrics.cut_program.SparseForm`, all variables continuous) in
    GLOP, re-solved after changes of the first ``count`` variables' bounds with its last basis."""

    def __init__(self, form, count: int) -> None:
        from ortools.math_opt import model_parameters_pb2, parameters_pb2
        from ortools.math_opt.core.python import solver as core

        self._pb = parameters_pb2
        self.count = count
        self.lower = np.zeros(count)
        self.upper = np.asarray(form.variable_upper[:count], dtype=np.float64).copy()
        self._solver = core.new(parameters_pb2.SOLVER_TYPE_GLOP, _model_proto(form),
                                parameters_pb2.SolverInitializerProto())
        only = model_parameters_pb2.ModelSolveParametersProto()
        only.variable_values_filter.filter_by_ids = True  # read back only the first `count`
        only.variable_values_filter.filtered_ids.extend(range(count))
        only.dual_values_filter.filter_by_ids = True
        only.reduced_costs_filter.filter_by_ids = True
        self._model_params = only
        self._basis = None
        self.solves = 0
        self.iterations = 0

    def set_bounds(self, lower: np.ndarray, upper: np.ndarray) -> None:
        from ortools.math_opt import model_update_pb2

        changed = np.flatnonzero((lower != self.lower) | (upper != self.upper))
        if changed.size == 0:
            return
        update = model_update_pb2.ModelUpdateProto()
        ids = changed.tolist()
        update.variable_updates.lower_bounds.ids.extend(ids)
        update.variable_updates.lower_bounds.values.extend(lower[changed].tolist())
        update.variable_updates.upper_bounds.ids.extend(ids)
        update.variable_updates.upper_bounds.values.extend(upper[changed].tolist())
        if not self._solver.update(update):  # GLOP supports bound updates: not expected
            raise RuntimeError("GLOP refused a bound update")
        self.lower, self.upper = lower.copy(), upper.copy()

    def solve(self, time_limit: float | None = None) -> tuple[float, np.ndarray] | None:
        """``(objective, values of the first count variables)``, or None if infeasible.

        The first solve uses GLOP's presolve (about half the time of the root LP here) and keeps
        the basis it returns to start the second; later solves start from GLOP's own basis."""
        from ortools.math_opt import callback_pb2, model_parameters_pb2, result_pb2

        pb = self._pb
        params = pb.SolveParametersProto()
        first = self.solves == 0
        params.presolve = pb.EMPHASIS_UNSPECIFIED if first else pb.EMPHASIS_OFF
        # the root from scratch: primal simplex (fewer iterations here); after a bound change the
        # old basis stays dual feasible: dual simplex
        params.lp_algorithm = pb.LP_ALGORITHM_PRIMAL_SIMPLEX if first else pb.LP_ALGORITHM_DUAL_SIMPLEX
        if time_limit:
            params.time_limit.FromNanoseconds(int(max(time_limit, 1e-3) * 1e9))
        model_params = self._model_params
        if self._basis is not None:
            model_params = model_parameters_pb2.ModelSolveParametersProto()
            model_params.CopyFrom(self._model_params)
            model_params.initial_basis.CopyFrom(self._basis)
            self._basis = None
        result = self._solver.solve(params, model_params, None, callback_pb2.CallbackRegistrationProto(),
                                    None, None)
        self.solves += 1
        self.iterations += int(result.solve_stats.simplex_iterations)
        reason = result.termination.reason
        if reason == result_pb2.TERMINATION_REASON_INFEASIBLE:
            return None
        if reason != result_pb2.TERMINATION_REASON_OPTIMAL or not result.solutions:
            raise RuntimeError(f"GLOP stopped without an optimal LP: {result_pb2.TerminationReasonProto.Name(reason)}")
        solution = result.solutions[0]
        if first and solution.HasField("basis"):
            self._basis = solution.basis
        primal = solution.primal_solution
        values = np.zeros(self.count)
        values[np.asarray(primal.variable_values.ids, dtype=np.int64)] = np.asarray(
            primal.variable_values.values, dtype=np.float64)
        return float(primal.objective_value), values


def _model_proto(form):
    """The LP as a MathOpt ``ModelProto`` (maximisation, all variables continuous in ``[0, u]``)."""
    from ortools.math_opt import model_pb2

    matrix = form.matrix.tocsr()
    matrix.sort_indices()
    nvar = form.objective.size
    rows = matrix.shape[0]
    proto = model_pb2.ModelProto()
    proto.variables.ids.extend(range(nvar))
    proto.variables.lower_bounds.extend([0.0] * nvar)
    proto.variables.upper_bounds.extend(np.asarray(form.variable_upper, dtype=np.float64).tolist())
    proto.variables.integers.extend([False] * nvar)
    nonzero = np.flatnonzero(form.objective)
    proto.objective.maximize = True
    proto.objective.linear_coefficients.ids.extend(nonzero.tolist())
    proto.objective.linear_coefficients.values.extend(form.objective[nonzero].tolist())
    proto.linear_constraints.ids.extend(range(rows))
    proto.linear_constraints.lower_bounds.extend(np.asarray(form.lower, dtype=np.float64).tolist())
    proto.linear_constraints.upper_bounds.extend(np.asarray(form.upper, dtype=np.float64).tolist())
    entries = proto.linear_constraint_matrix
    entries.row_ids.extend(np.repeat(np.arange(rows), np.diff(matrix.indptr)).tolist())
    entries.column_ids.extend(matrix.indices.tolist())
    entries.coefficients.extend(matrix.data.tolist())
    return proto


class _CutRounding:
    """The complete cut of largest ``Σ_i score_i`` over the program's tree (a DP, leaves first):
    rounds an LP point to a cut (scores = the LP's ``a``)."""

    def __init__(self, paths: tuple[np.ndarray, ...], n: int) -> None:
        parent = np.full(n, -1, dtype=np.int64)
        depth = np.full(n, -1, dtype=np.int64)
        for path in paths:  # leaf first: consecutive entries are child and parent
            parent[path[:-1]] = path[1:]
            depth[path] = np.maximum(depth[path], len(path) - 1 - np.arange(len(path)))
        live = np.flatnonzero(depth >= 0)
        self.order = live[np.argsort(-depth[live], kind="stable")].tolist()  # children first
        self.parent = parent.tolist()
        has_child = np.zeros(n, dtype=bool)
        has_child[parent[parent >= 0]] = True
        self.has_child = has_child.tolist()
        self.n = n

    def __call__(self, score: np.ndarray) -> np.ndarray:
        score_l = np.asarray(score, dtype=np.float64).tolist()
        below = [0.0] * self.n
        take = [False] * self.n
        for i in self.order:
            if self.has_child[i] and below[i] > score_l[i]:
                best = below[i]
            else:
                best, take[i] = score_l[i], True
            p = self.parent[i]
            if p >= 0:
                below[p] += best
        selected = np.zeros(self.n, dtype=bool)
        covered = [False] * self.n
        for i in reversed(self.order):  # top down: the highest taken node of each path
            p = self.parent[i]
            above = p >= 0 and covered[p]
            if take[i] and not above:
                selected[i] = covered[i] = True
            else:
                covered[i] = above
        return selected


def branch_and_bound(program, form, *, node_limit: int | None = None,
                     time_limit: float | None = None):
    """Solve ``program`` (its rows ``form``; class-reduced: binary ``a`` only) exactly.

    Returns ``(selected, bound, status, nodes)``: the best cut, the proven upper bound
    (``program.constant`` included), ``"optimal"`` or ``"feasible"`` (a limit stopped it), and
    the number of LPs solved.
    """
    if form.num_classes:
        raise ValueError("branch_and_bound solves class-reduced programs (binary a only)")
    t0 = time.perf_counter()
    n = program.num_nodes
    binary = np.flatnonzero(form.integer)
    if not np.array_equal(binary, np.arange(n)):
        raise ValueError("branch_and_bound expects the binary variables first (a_0..a_{R-1})")
    lp = WarmLP(form, n)
    rounding = _CutRounding(program.paths, n) if program.complete else None
    best_sel, best_val = None, -np.inf

    def offer(selected: np.ndarray) -> None:
        nonlocal best_sel, best_val
        if program.feasible(selected):
            value = program.objective(selected)
            if value > best_val:
                best_sel, best_val = selected, value

    if program.hint is not None:
        offer(np.asarray(program.hint, dtype=bool))

    def pruned(bound: float) -> bool:
        return bound <= best_val + PRUNE_TOLERANCE * max(1.0, abs(best_val))

    # best bound first: (-parent bound, tie-break counter, lower, upper)
    queue = [(-np.inf, 0, lp.lower.copy(), lp.upper.copy())]
    count = nodes = 0
    stopped = False
    while queue:
        neg_bound, _, lower, upper = queue[0]
        if nodes and pruned(-neg_bound):
            heapq.heappop(queue)
            continue
        left = None if not time_limit else float(time_limit) - (time.perf_counter() - t0)
        if (node_limit is not None and nodes >= max(1, int(node_limit))) or (left is not None and left <= 0):
            stopped = True
            break
        heapq.heappop(queue)
        lp.set_bounds(lower, upper)
        solved = lp.solve(left)
        nodes += 1
        if solved is None:
            continue  # these fixings admit no cut
        z, a = solved
        z += program.constant
        if pruned(z):
            continue
        if rounding is not None:
            offer(rounding(np.where(upper > 0, a, -1.0)))
        fractional = np.flatnonzero(np.abs(a - np.round(a)) > INTEGRAL_TOLERANCE)
        if fractional.size == 0:
            offer(a > 0.5)
            continue
        i = int(fractional[np.argmin(np.abs(a[fractional] - 0.5))])
        for value in (1.0, 0.0):
            lo, hi = lower.copy(), upper.copy()
            lo[i] = hi[i] = value
            count += 1
            heapq.heappush(queue, (-z, count, lo, hi))
    if best_sel is None:
        raise RuntimeError("branch and bound found no cut")
    if stopped:
        bound = max([best_val] + [-q[0] for q in queue])
        return best_sel, bound, "feasible", nodes
    return best_sel, best_val, "optimal", nodes
