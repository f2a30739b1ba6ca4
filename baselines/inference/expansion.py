"""Alpha-expansion (Boykov, Veksler & Zabih, TPAMI 2001) for :class:`~.potts.PottsEnergy`.

PyMaxflow's ``fastmin.aexpansion_grid`` takes one ``(L, L)`` label-cost matrix for every edge of
a 4-connected grid and edits the caller's labels in place; the spatially varying Potts models of
thesis eq. 4.5 need a weight per edge, so the moves are built here on ``maxflow.Graph`` from the
energy's edge list (any graph: 4- or 8-connected grids, superpixel adjacency, ...).

One expansion move on label ``a``: each variable ``n`` keeps its label ``y_n`` (``x_n = 0``) or
takes ``a`` (``x_n = 1``). For an edge ``(i, j)`` with weight ``w`` and current labels ``p, q``
the move's pairwise table is ``E00 = w[p != q]``, ``E01 = w[p != a]``, ``E10 = w[a != q]``,
``E11 = 0``, which is submodular because Potts is a metric (Kolmogorov & Zabih 2004). Written as
``E00 + (E10 - E00) x_i - E10 x_j + (E01 + E10 - E00) (1 - x_i) x_j``, the last coefficient is the
capacity of the directed arc ``i -> j`` (cut when ``i`` is on the source side, ``j`` on the sink
side) and the linear parts join the unary differences ``U[n, a] - U[n, y_n]`` on the terminal
arcs. The minimum cut gives the best move exactly; a move is kept only if it lowers the energy
(evaluated directly with :meth:`PottsEnergy.energy`), so the energy never rises. Cycles over
all labels repeat until one changes nothing (``status="converged"``) or ``max_cycles`` is
reached (``"iteration_limit"``).

The graph is rebuilt for each move: the arcs' capacities depend on the current labels and
PyMaxflow cannot change an existing arc's capacity, so its tree reuse (which only allows new
terminal capacities) does not apply.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import maxflow
import numpy as np

from nyud.baselines.inference.potts import PottsEnergy
from nyud.baselines.inference.result import SolveResult


def expansion_move(energy: PottsEnergy, labels: np.ndarray, alpha: int) -> np.ndarray:
    """The optimal expansion of ``alpha`` from the flat labelling ``labels`` (a new array).

    Variables that cannot take ``alpha`` in any optimal move are left out of the graph (exact
    pruning): those already labelled ``alpha``, and those whose unary increase
    ``U[n, alpha] - U[n, y_n]`` exceeds the total weight of their edges (switching such a
    variable back to ``y_n`` changes each pair's cost by at most its weight, so it always
    lowers the move's energy). Their pairs with graph variables become unary terms.

    Parameters
    ----------
    energy
        The problem.
    labels
        ``(N,)`` int current labelling (not modified).
    alpha
        The label to expand.
    """
    n = labels.size
    edges, w = energy.edges, energy.weights
    i, j = edges[:, 0], edges[:, 1]
    p, q = labels[i], labels[j]
    e00 = w * (p != q)
    e01 = w * (p != alpha)
    e10 = w * (alpha != q)
    delta = energy.unary[:, alpha] - energy.unary[np.arange(n), labels]
    reach = np.bincount(i, weights=w, minlength=n) + np.bincount(j, weights=w, minlength=n)
    active = (labels != alpha) & (delta <= reach)
    out = labels.copy()
    if not np.any(active):
        return out
    ai, aj = active[i], active[j]
    both = ai & aj
    # cost(x = 1) - cost(x = 0) per variable: unary difference + the linear parts of its pairs
    #   both in the graph: E00 + (E10 - E00) x_i - E10 x_j + (E01 + E10 - E00) (1 - x_i) x_j
    #   only i (x_j = 0):  E00 + (E10 - E00) x_i;   only j (x_i = 0):  E00 + (E01 - E00) x_j
    lin_i = np.where(both, e10 - e00, np.where(ai, e10 - e00, 0.0))
    lin_j = np.where(both, -e10, np.where(aj, e01 - e00, 0.0))
    delta = delta + np.bincount(i, weights=lin_i, minlength=n) + np.bincount(j, weights=lin_j, minlength=n)
    index = np.cumsum(active) - 1  # graph node of each active variable
    m = int(active.sum())
    arc = np.maximum(e01 + e10 - e00, 0.0)[both]  # >= 0 by the triangle inequality; clip rounding
    src, dst = index[i[both]], index[j[both]]
    live = arc > 0
    graph = maxflow.Graph[float](m, int(live.sum()))
    nodes = np.asarray(graph.add_nodes(m))
    d = delta[active]
    # add_grid_tedges(ids, source_caps, sink_caps): the source cap is paid when the node ends on
    # the sink side (x = 1), the sink cap when it stays on the source side (x = 0)
    graph.add_grid_tedges(nodes, np.maximum(d, 0.0), np.maximum(-d, 0.0))
    if np.any(live):
        graph.add_edges(src[live], dst[live], arc[live], np.zeros(int(live.sum())))
    graph.maxflow()
    take = graph.get_grid_segments(nodes)
    out[np.flatnonzero(active)[take]] = alpha
    return out


def alpha_expansion(energy: PottsEnergy, *, init: np.ndarray | None = None, max_cycles: int = 20,
                    order: Sequence[int] | None = None) -> SolveResult:
    """Minimise a Potts energy by alpha-expansion (module docstring).

    Parameters
    ----------
    energy
        The problem (``(N, L)`` or grid unaries, per-edge Potts weights).
    init
        Initial labelling in ``energy.shape`` (not modified); default the per-variable argmin of
        the unaries (as ``aexpansion_grid``).
    max_cycles
        Cap on the number of full cycles over the labels.
    order
        Label order within a cycle (default ``0 .. L-1``, as ``aexpansion_grid``).

    Returns
    -------
    SolveResult
        ``labels`` (``energy.shape``, int64), ``energy`` (direct evaluation), ``bound = -inf``,
        ``status`` ``"converged"`` or ``"iteration_limit"``, ``iterations`` (cycles), ``trace``
        (initial energy, then the energy after every move: never rises).
    """
    start = time.perf_counter()
    labels = (np.argmin(energy.unary, axis=1).astype(np.int64) if init is None
              else energy.flat(init).copy())
    order = tuple(range(energy.n_labels)) if order is None else tuple(int(a) for a in order)
    if any(a < 0 or a >= energy.n_labels for a in order):
        raise ValueError(f"order must list labels 0..{energy.n_labels - 1}")
    current = energy.energy(labels)
    trace = [current]
    status, cycles = "iteration_limit", 0
    if not len(energy.edges):  # no pairwise terms: the argmin is exact
        if init is None:
            status = "optimal"
        max_cycles = max_cycles if init is not None else 0
    for cycle in range(1, max_cycles + 1):
        cycles = cycle
        changed = False
        for alpha in order:
            candidate = expansion_move(energy, labels, alpha)
            value = energy.energy(candidate)
            if value < current:
                labels, current, changed = candidate, value, True
            trace.append(current)
        if not changed:
            status = "converged"
            break
    return SolveResult(labels=labels.reshape(energy.shape), energy=current, bound=float("-inf"), status=status,
                       iterations=cycles, seconds=time.perf_counter() - start, trace=tuple(trace))
