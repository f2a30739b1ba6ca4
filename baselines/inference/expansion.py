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
(evaluated directly), so the energy never rises.

Two builders of the same move:

- :func:`expansion_move`, any graph: variables that cannot switch are pruned (see there) and the
  rest are added with ``add_edges`` from the energy's edge list;
- :class:`GridExpansion`, energies made by :meth:`PottsEnergy.on_grid` (detected from the edge
  list): every pixel is a node and the arcs of each neighbour offset are added by one
  ``add_grid_edges`` call from ``(H, W)`` weight arrays (PyMaxflow's C++ loop over the grid),
  with the per-offset weights, the unary table (label-major) and the edge reach computed once
  per solve instead of once per move. Profile at 640x480, 13 labels, η = 1 (CPU s per move):
  index-list build 0.12 (NumPy gathers 0.07, ``add_edges`` 0.06) vs grid build 0.05, max-flow
  0.01; with η0 = 100 edges the max-flow itself takes 0.2-0.8 s per move.

Moves that cannot change anything are skipped (exact): a label whose last move (kept or not)
came after the last change of the labelling (an optimal expansion of ``a`` leaves a labelling
from which no expansion of ``a`` improves: its reachable set is a subset of the one just
searched), and, on grids, a label whose every expansion provably does not lower the energy (the
reach test and the flow certificate of :meth:`GridExpansion.may_improve`: a flow in a small
subgraph saturating every sink arc; on the chapter-4 energies with eta0 = 100 edges it proves
most re-verifying moves of the last cycles useless, e.g. 36 -> 15 moves on a real frame, at a
third to a half of a move's cost). A skipped move and a
tried move that is rejected leave the same labelling, so the result is the one every move
would give; only ``moves``/``skipped`` and the trace's length differ. Cycles over
the labels repeat until a cycle changes nothing (``status="converged"``: no expansion of any
label lowers the energy) or ``max_cycles`` is reached (``"iteration_limit"``).

The graph is refilled for each move (its memory and the arc end points are reused): the arcs'
capacities depend on the current labels and PyMaxflow cannot change an existing arc's capacity,
so its tree reuse (which only allows new terminal capacities) does not apply.
"""

from __future__ import annotations

import functools
import threading
import time
from collections.abc import Sequence

import cv2
import maxflow
import numpy as np

from nyud.baselines.inference.potts import GRID_OFFSETS, PottsEnergy, grid_edges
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


def _slices(shape: tuple[int, int], offset: tuple[int, int]) -> tuple[tuple[slice, slice], tuple[slice, slice]]:
    """``(first, second)``: the grid slices at both ends of the edges of one neighbour offset
    (as :func:`nyud.baselines.inference.potts.grid_pairs`)."""
    h, w = shape
    dr, dc = offset
    r1, c0, c1 = h - dr, max(0, -dc), w - max(0, dc)
    return (slice(0, r1), slice(c0, c1)), (slice(dr, r1 + dr), slice(c0 + dc, c1 + dc))


def grid_connectivity(energy: PottsEnergy) -> int | None:
    """4 or 8 if ``energy``'s edges are exactly :func:`~.potts.grid_edges` of its 2-D shape (as
    :meth:`PottsEnergy.on_grid` builds them), else None."""
    if len(energy.shape) != 2:
        return None
    h, w = energy.shape
    for connectivity, offsets in GRID_OFFSETS.items():
        count = sum((h - dr) * (w - abs(dc)) for dr, dc in offsets)
        if count == len(energy.edges) and np.array_equal(energy.edges, grid_edges((h, w), connectivity=connectivity)):
            return connectivity
    return None


@functools.lru_cache(maxsize=4)
def dense_arc_ends(shape: tuple[int, int], connectivity: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(first, second, zeros)``: the pixel-major arcs of :class:`GridExpansion`'s dense build,
    ``(p, p + offset_k)`` at ``p * K + k`` (beyond the border a zero-capacity arc to a neighbour
    that exists, never cut with positive cost), and their zero reverse capacities. Read-only, built
    once per grid shape and shared by every solve of that shape."""
    h, w = shape
    offsets = GRID_OFFSETS[connectivity]
    pixel = np.arange(h * w).reshape(h, w)
    rows, cols = np.divmod(pixel, w)
    ends = []
    for dr, dc in offsets:
        inside = (rows + dr < h) & (cols + dc >= 0) & (cols + dc < w)
        ends.append(np.where(inside, pixel + dr * w + dc, np.where(cols + 1 < w, pixel + 1, pixel - 1)))
    out = (np.repeat(pixel.ravel(), len(offsets)).astype(np.int32), np.stack(ends, axis=2).ravel().astype(np.int32),
           np.zeros(h * w * len(offsets)))
    for a in out:
        a.setflags(write=False)
    return out


_GRAPHS = threading.local()


def _reusable_graph(n_nodes: int, n_arcs: int):
    """A ``maxflow.Graph`` sized for ``n_nodes`` / ``n_arcs``, kept per thread and reused by the next
    solve of the same size (every move :meth:`~maxflow.GraphFloat.reset` s it first): a fresh graph
    spends about 0.1 s at 640x480 in first-touch page faults of its ~50 MB of arcs. One solve at a
    time per thread (:func:`alpha_expansion` runs its moves to completion), so sharing is safe."""
    key = (n_nodes, n_arcs)
    if getattr(_GRAPHS, "key", None) != key:
        _GRAPHS.key, _GRAPHS.graph = key, maxflow.Graph[float](n_nodes, n_arcs)
    return _GRAPHS.graph


class GridExpansion:
    """Expansion moves and energies of a grid energy on ``(H, W)`` arrays (module docstring).

    Built once per solve and reused by every move: the per-offset ``(H - dr, W - |dc|)`` weight
    arrays (views of the energy's weights), the unary table as ``(L, H, W)``, each pixel's reach
    (total weight of its edges) and one ``maxflow.Graph`` that each move
    :meth:`~maxflow.GraphFloat.reset` s and refills (a fresh graph per move spends most of its
    build time in first-touch page faults of its ~50 MB of arcs at 640x480; the graph and the
    dense build's arc end points are also kept for the next solve of the same grid size, see
    :func:`_reusable_graph`, :func:`dense_arc_ends`). :meth:`move` returns
    the same optimal move as :func:`expansion_move` (up to ties between equal-energy moves).

    With every pixel a node, the arcs are added pixel-major (pixel ``p``'s arcs to its forward
    neighbours one after the other, from an ``(H, W, K)`` capacity buffer; the few neighbours
    beyond the border get a zero-capacity arc to another pixel): the same cut function as the
    offset-major edge list, with each pixel's arcs close together in the solver's arc array, which
    cut the max-flow time by 10-25% at 640x480 (CPU s, loaded machine).
    """

    def __init__(self, energy: PottsEnergy, connectivity: int) -> None:
        h, w = energy.shape
        self.shape = (h, w)
        self.offsets = GRID_OFFSETS[connectivity]
        self.slices = [_slices((h, w), o) for o in self.offsets]
        self.weights, start = [], 0
        for dr, dc in self.offsets:  # grid_edges lists the edges grouped by offset, row-major
            n = (h - dr) * (w - abs(dc))
            self.weights.append(energy.weights[start:start + n].reshape(h - dr, w - abs(dc)))
            start += n
        self.half_weights = [0.5 * wk for wk in self.weights]
        self.unary = np.ascontiguousarray(energy.unary.T).reshape(energy.n_labels, h, w)
        self.reach = np.zeros((h, w))
        for (a, b), wk in zip(self.slices, self.weights):
            self.reach[a] += wk
            self.reach[b] += wk
        k = len(self.offsets)
        self.dense_first, self.dense_second, self.no_reverse = dense_arc_ends((h, w), connectivity)
        self.dense_arcs = np.zeros((h, w, k))  # entries beyond the border stay 0
        self.graph = _reusable_graph(h * w, h * w * k)

    def current(self, labels: np.ndarray) -> np.ndarray:
        """``(H, W)`` unary cost of each pixel's label."""
        return np.take_along_axis(self.unary, labels[None], axis=0)[0]

    def energy(self, labels: np.ndarray, current: np.ndarray | None = None) -> float:
        """Eq. 4.1 evaluated directly on the grid (same value as :meth:`PottsEnergy.energy`);
        ``current``: :meth:`current` of ``labels`` if already known."""
        value = float((self.current(labels) if current is None else current).sum())
        for (a, b), wk in zip(self.slices, self.weights):
            value += float(wk[labels[a] != labels[b]].sum())
        return value

    def can_take(self, labels: np.ndarray, alpha: int, current: np.ndarray) -> bool:
        """Whether any pixel passes the reach test for ``alpha`` (else the move changes nothing)."""
        return bool(np.any((labels != alpha) & (self.unary[alpha] - current <= self.reach)))

    def may_improve(self, labels: np.ndarray, alpha: int, current: np.ndarray, *, settled: bool = False) -> bool:
        """False if no expansion of ``alpha`` can lower the energy (then the move is skipped).

        Labels present in ``labels`` must pass the reach test (:meth:`can_take`). Absent labels, and
        ``settled`` ones (``alpha``'s last move changed nothing), are then checked by the flow
        certificate (:meth:`certifies_no_improvement`, which implies the reach test): on the
        chapter-4 energies it proves most re-verifying moves of the last cycles useless at a
        fraction of a move's cost, and rarely holds for the other moves (so it is not tried there).
        """
        present = bool(np.any(labels == alpha))
        if present and not self.can_take(labels, alpha, current):
            return False
        if present and not settled:
            return True
        return not self.certifies_no_improvement(labels, alpha, current)

    def slack(self, labels: np.ndarray, alpha: int, current: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(slack, is_alpha)``: per pixel ``d_n - c_n`` of :meth:`cannot_improve` (``(H, W)``) and
        the mask of pixels labelled ``alpha``."""
        is_alpha = labels == alpha
        flag = is_alpha.view(np.int8)
        slack = self.unary[alpha] - current
        for (a, b), hw in zip(self.slices, self.half_weights):
            cut = (labels[a] != labels[b]).view(np.int8)
            # for y_n != alpha: y_m = alpha implies a cut edge, so c = w/2 ([cut] + [y_m = alpha])
            slack[a] -= hw * (cut + flag[b])
            slack[b] -= hw * (cut + flag[a])
        return slack, is_alpha

    def cannot_improve(self, labels: np.ndarray, alpha: int, current: np.ndarray) -> bool:
        """A sufficient condition for no expansion of ``alpha`` to lower the energy.

        Switching a set ``S`` of pixels (none labelled ``alpha``) changes the energy by
        ``sum_S d_n + sum_edges Delta_e`` with ``d_n = U[n, alpha] - U[n, y_n]``. Give each pixel
        ``n`` the credit ``c_n``: for each of its edges ``(n, m)`` of weight ``w``, ``w`` if
        ``y_m = alpha`` and ``w / 2`` if ``y_m`` is another label than ``y_n``. Edge by edge,
        ``Delta_e`` plus the credits of its ends in ``S`` is never negative (both ends switch:
        ``-w [y_n != y_m]`` against ``w/2 + w/2``; one end switches next to an ``alpha`` pixel:
        ``-w`` against ``w``; next to a pixel that stays: ``w - w [y_n != y_m] >= 0``), so the
        change is at least ``sum_S (d_n - c_n)``: if ``d_n >= c_n`` for every pixel not labelled
        ``alpha`` (returns True), no move lowers the energy. ``c_n`` is at most the pixel's total
        edge weight, so the reach test failing everywhere implies it.
        """
        slack, is_alpha = self.slack(labels, alpha, current)
        return not bool(np.any((slack < 0) & ~is_alpha))

    #: pixels around the short ones (negative slack) whose flow the certificate may use
    certificate_margin = 10
    #: above this fraction of the grid in the certificate's graph, it is not tried (a move costs
    #: about the same)
    certificate_fraction = 0.4

    def certifies_no_improvement(self, labels: np.ndarray, alpha: int, current: np.ndarray) -> bool:
        """True if a flow proves that no expansion of ``alpha`` lowers the energy (exact, one-sided).

        The move's energy change, written symmetrically (pixels labelled ``alpha`` stay fixed):
        ``Delta(S) = sum_S s_n + sum_{n, m not alpha} a_nm [x_n != x_m]`` with ``s_n = d_n - c_n``
        the slack of :meth:`cannot_improve`, ``a_nm = w`` on uncut edges and ``w / 2`` on cut ones
        (``w [x_n != x_m]``, resp. ``w - w x_n x_m = w - w/2 x_n - w/2 x_m + w/2 [x_n != x_m]``; an
        edge to an ``alpha`` pixel is the linear ``-w x_n`` inside ``c_n``). As a graph (source
        capacity ``max(s, 0)``, sink capacity ``max(-s, 0)``, arcs ``a`` both ways) ``Delta(S) =
        cut(S) - sum max(-s, 0)``. A flow saturating every sink arc shows ``cut(S) >= sum max(-s,
        0)`` for every ``S`` (max-flow/min-cut), i.e. no move lowers the energy. Such a flow is
        searched in the subgraph of the short pixels (``s < 0``) dilated by
        :attr:`certificate_margin` pixels (a flow there is feasible in the whole graph); its
        maximum flow saturates every sink arc iff no node ends in the sink segment. With no short
        pixel this is :meth:`cannot_improve`. False means "not proven" (the move is then made).
        """
        slack, is_alpha = self.slack(labels, alpha, current)
        short = (slack < 0) & ~is_alpha
        if not np.any(short):
            return True
        size = 2 * self.certificate_margin + 1
        region = cv2.dilate(short.view(np.uint8), np.ones((size, size), np.uint8)).view(bool) & ~is_alpha
        m = int(np.count_nonzero(region))
        if m > self.certificate_fraction * labels.size:
            return False
        index = np.full(self.shape, -1, np.int32)
        index[region] = np.arange(m, dtype=np.int32)
        first, second, arcs = [], [], []
        for (a, b), wk, hw in zip(self.slices, self.weights, self.half_weights):
            both = region[a] & region[b]
            first.append(index[a][both])
            second.append(index[b][both])
            arcs.append(np.where(labels[a] != labels[b], hw, wk)[both])
        arc = np.concatenate(arcs)
        graph = maxflow.Graph[float](m, len(arc))
        nodes = np.asarray(graph.add_nodes(m))
        graph.add_edges(np.concatenate(first), np.concatenate(second), arc, arc)
        s = slack[region]
        graph.add_grid_tedges(nodes, np.maximum(s, 0.0), np.maximum(-s, 0.0))
        graph.maxflow()
        return not bool(np.any(graph.get_grid_segments(nodes)))

    #: above this fraction of pixels able to switch, every pixel is a node (masking costs more
    #: than the arcs it saves)
    dense_fraction = 0.5

    def move(self, labels: np.ndarray, alpha: int, current: np.ndarray | None = None) -> np.ndarray:
        """The optimal expansion of ``alpha`` from ``(H, W)`` ``labels`` (a new array).

        Pixels failing the reach test (:func:`expansion_move`: already ``alpha``, or a unary
        increase above their total edge weight) stay out of the graph when they are at least
        half of the grid; their pairs with graph pixels become linear terms.
        """
        current = self.current(labels) if current is None else current
        d = self.unary[alpha] - current  # cost(x = 1) - cost(x = 0), pairs' linear parts added below
        other = labels != alpha
        active = other & (d <= self.reach)
        n_active = int(np.count_nonzero(active))
        if n_active == 0:
            return labels.copy()
        graph = self.graph
        graph.reset()
        if n_active > self.dense_fraction * labels.size:
            arcs = self.dense_arcs
            flag = other.view(np.int8)
            for k, ((a, b), wk) in enumerate(zip(self.slices, self.weights)):
                # E00 = w [p != q], E01 = w [p != a], E10 = w [a != q] as w times 0/1 flags: the
                # linear parts E10 - E00, -E10 and the arc E01 + E10 - E00 (in {0, w, 2w}, never
                # negative) are w times small integers, bit for bit the float differences
                cut = (labels[a] != labels[b]).view(np.int8)
                fa, fb = flag[a], flag[b]
                d[a] += wk * (fb - cut)
                d[b] -= wk * fb
                np.multiply(wk, fa + fb - cut, out=arcs[a + (k,)])
            nodes = graph.add_grid_nodes(self.shape)
            graph.add_edges(self.dense_first, self.dense_second, arcs.reshape(-1), self.no_reverse)  # i -> j only
            # source capacity paid on the sink side (x = 1), sink capacity on the source side (x = 0)
            graph.add_grid_tedges(nodes, np.maximum(d, 0.0), np.maximum(-d, 0.0))
            graph.maxflow()
            return np.where(graph.get_grid_segments(nodes), alpha, labels)
        index = np.full(self.shape, -1, np.int32)
        index[active] = np.arange(n_active, dtype=np.int32)
        first, second, arcs = [], [], []
        for (a, b), wk in zip(self.slices, self.weights):
            e00 = wk * (labels[a] != labels[b])
            e01 = wk * other[a]
            e10 = wk * other[b]
            on_a = active[a]
            both = on_a & active[b]
            # i in the graph: E00 + (E10 - E00) x_i (+ the arc if j is too); j in the graph and i
            # fixed at x_i = 0: E00 + (E01 - E00) x_j; both: - E10 x_j (values at pixels outside
            # the graph are never read)
            d[a] += e10 - e00
            d[b] += np.where(on_a, -e10, e01 - e00)
            first.append(index[a][both])
            second.append(index[b][both])
            arcs.append(np.maximum(e01 + e10 - e00, 0.0)[both])
        arc = np.concatenate(arcs)
        nodes = np.asarray(graph.add_nodes(n_active))
        graph.add_edges(np.concatenate(first), np.concatenate(second), arc, np.zeros(len(arc)))
        dn = d[active]
        graph.add_grid_tedges(nodes, np.maximum(dn, 0.0), np.maximum(-dn, 0.0))
        graph.maxflow()
        out = labels.copy()
        out[active] = np.where(graph.get_grid_segments(nodes), alpha, labels[active])
        return out


def alpha_expansion(energy: PottsEnergy, *, init: np.ndarray | None = None, max_cycles: int = 20,
                    order: Sequence[int] | None = None) -> SolveResult:
    """Minimise a Potts energy by alpha-expansion (module docstring).

    Parameters
    ----------
    energy
        The problem (``(N, L)`` or grid unaries, per-edge Potts weights). Grid energies
        (:func:`grid_connectivity`) use :class:`GridExpansion`, others :func:`expansion_move`.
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
        (initial energy, then the energy after every move made; skipped moves add nothing: never
        rises), ``info`` (``moves`` made, ``skipped`` moves, ``builder`` "grid" or "graph").
    """
    start = time.perf_counter()
    labels = (np.argmin(energy.unary, axis=1).astype(np.int64) if init is None
              else energy.flat(init).copy())
    order = tuple(range(energy.n_labels)) if order is None else tuple(int(a) for a in order)
    if any(a < 0 or a >= energy.n_labels for a in order):
        raise ValueError(f"order must list labels 0..{energy.n_labels - 1}")
    connectivity = grid_connectivity(energy) if len(energy.edges) else None
    if connectivity is not None:
        grid = GridExpansion(energy, connectivity)
        labels = labels.reshape(energy.shape)
        value, move = grid.energy, grid.move
    else:
        grid = None
        value, move = energy.energy, (lambda y, a, _current=None: expansion_move(energy, y, a))
    current = value(labels)
    trace = [current]
    status, cycles, moves, skipped = "iteration_limit", 0, 0, 0
    if not len(energy.edges):  # no pairwise terms: the argmin is exact
        if init is None:
            status = "optimal"
        max_cycles = max_cycles if init is not None else 0
    step, last_change, last_tried, settled = 0, -1, {}, set()
    unary_now = grid.current(labels) if grid is not None else None
    for cycle in range(1, max_cycles + 1):
        cycles = cycle
        changed = False
        for alpha in order:
            step += 1
            # nothing changed since alpha's last move, or no expansion of alpha can lower the
            # energy: skip (exact)
            if last_tried.get(alpha, -2) >= last_change or (
                    grid is not None and not grid.may_improve(labels, alpha, unary_now, settled=alpha in settled)):
                last_tried[alpha] = step
                skipped += 1
                continue
            candidate = move(labels, alpha, unary_now)
            moves += 1
            switched = candidate != labels
            candidate_unary = None
            if not switched.any():  # an unchanged labelling needs no evaluation
                new = current
            elif grid is not None:  # the unary costs change only where pixels took alpha
                candidate_unary = np.where(switched, grid.unary[alpha], unary_now)
                new = grid.energy(candidate, candidate_unary)
            else:
                new = value(candidate)
            if new < current:
                labels, current, changed, last_change = candidate, new, True, step
                settled.discard(alpha)
                unary_now = candidate_unary
            else:  # its next move (after other labels changed) is first tried by the certificate
                settled.add(alpha)
            last_tried[alpha] = step
            trace.append(current)
        if not changed:
            status = "converged"
            break
    info = {"moves": moves, "skipped": skipped, "builder": "graph" if grid is None else "grid"}
    return SolveResult(labels=labels.reshape(energy.shape), energy=current, bound=float("-inf"), status=status,
                       iterations=cycles, seconds=time.perf_counter() - start, trace=tuple(trace), info=info)
