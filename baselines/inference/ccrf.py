"""The Contour Completion Random Field (thesis section 8.3, eqs. 8.6-8.10) and its inference.

Labels ``x_i in {0, 1}`` live on a 4-connected grid (``1`` = inside the completed region: the
plane, or the room's free space). The observed ternary image ``y`` fixes the known pixels
(section 8.3.1): ``y_i = 1`` forbids ``x_i = 0``, ``y_i = 0`` forbids ``x_i = 1``, and an
unknown pixel (``y_i = -1``) pays a slight bias ``epsilon`` for ``x_i = 0`` (section 8.3.6,
``epsilon = 1e-6``), so an unconstrained hole is filled.

Edge groups ``g`` are sets of grid edges along a curve (a line, a parabola, a hallucinated
parallel line; :mod:`nyud.baselines.extent.edge_groups`). With ``t_g(x)`` the number of cut
edges of ``g``, the curve-completion potential (eq. 8.7) is

    Psi_g(x) = F(t_g(x)),    F(t) = min(lambda * t, theta)                                (8.7)

Groups are organised in hierarchies ``c(g)`` (a detected line and its hallucinated parallels);
only one group of a hierarchy counts (eq. 8.8)::

    E(x) = sum_i phi_i(x_i) + sum_g min_{k in c(g)} Psi_k(x) + kappa * sum_{ij in no group} [x_i != x_j]   (8.8)

The last term is our reading of "adds a penalty" (section 8.3.2): an edge that belongs to no
group is cut at the Ising cost ``kappa`` (the pairwise MRF of eq. 8.5), so a transition is cheap
only where it follows a curve. With ``kappa = 0`` eq. 8.8 is exactly the printed energy.

**Pairwise form** (eq. 8.9). Expanding eq. 8.9 over its auxiliaries, ``h_g = 0`` costs ``T`` and
``h_g = 1`` costs ``sum theta_ij [x_i != x_j]`` (minimising each ``z_ij``: ``min(s, 2 - s)`` for
``s = x_i + x_j``), so eq. 8.9 equals eq. 8.7 when ``T = theta`` and ``theta_ij = lambda``
(the thesis defines neither; :func:`psi_pairwise` evaluates eq. 8.9 as printed).

**Hierarchies** (eq. 8.10: ``sum_{k in c(g)} h_k <= 1``). With one child active each *inactive*
child still pays ``T``, so for a hierarchy of ``m`` groups eq. 8.10 costs
``(m - 1) T + min(T, lambda * min_k t_k)`` while eq. 8.8 costs ``min(T, lambda * min_k t_k)``:
the two differ by the constant ``(m - 1) T`` whenever every group of the hierarchy has the same
``theta`` (as here), so they have the same minimisers, and the thesis's equivalence claim holds
up to that constant; with group-specific caps it would not (both brute-forced in
``tests/test_extent_ccrf.py``).

What the printed energy does with a hierarchy is, however, not what section 8.3.4 describes:
``min_k`` counts only the *cheapest* group, so a hallucinated line that the labelling does not
cut costs 0 and every other edge of its hierarchy — the detected line's included — becomes free.
Adding hallucinated lines therefore removes the boundary cost of the hierarchy altogether (on a
square with a hidden corner the printed energy rates cutting the corner off exactly as cheap as
completing it). We therefore minimise, by default (``hierarchy="exclusive"``), the reading of
section 8.3.4's words, "only a single child per parent may be active": each group of a
hierarchy is either *used* — it explains its cut edges at the flat cost ``theta`` — or not, and
then its cut edges pay ``lambda`` each; at most one group per hierarchy is used::

    hierarchy cost = min( lambda * sum_k t_k ,  min_k [theta + lambda * sum_{j != k} t_j] )

For a hierarchy of one group both readings are eq. 8.7. ``hierarchy="printed"`` minimises eq.
8.8/8.10 as printed.

**Inference** (section 8.3.5). For fixed ``h`` the energy is submodular: every active group adds
``lambda`` to its edges, inactive groups add a constant, and one min cut
(:func:`nyud.baselines.inference.grid.minimise_binary`) gives the exact ``x``. The ``h`` search
is exhaustive when the number of configurations ``prod_g (|c(g)| + 1)`` is at most
``max_configurations`` (status ``"optimal"``: the exact minimum of eq. 8.10). Beyond that cap we
alternate — ``x`` by min cut for fixed ``h``, then every hierarchy's best choice for fixed ``x``
— from two starts (all groups inactive; every detected parent active) until ``h`` repeats (status
``"converged"``); the energy never rises along the way. The ``h`` options are the same in both
readings — per hierarchy: no group, or group ``k`` — only their meaning differs.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from itertools import product

import numpy as np

from nyud.baselines.inference.grid import HARD, GridEdges, grid_edges, minimise_binary
from nyud.baselines.inference.result import SolveResult
from nyud.errors import ValidationError

#: the thesis's bias towards filling (section 8.3.6, footnote 4)
EPSILON = 1e-6


@dataclass(frozen=True)
class CCRFProblem:
    """A CCRF instance (module docstring).

    Attributes
    ----------
    observed
        ``(H, W)`` int: ``1`` inside, ``0`` outside, ``-1`` unknown.
    groups
        Edge groups: each an int array of indices into ``grid_edges(shape, connectivity=4)``.
    hierarchies
        A partition of ``range(len(groups))``: each tuple is one ``c(g)`` (a lone group is a
        hierarchy of one).
    slope, cap
        ``lambda`` and ``theta`` of ``F(t) = min(lambda t, theta)`` (``T = theta``).
    ising
        ``kappa``: the cost of cutting an edge that belongs to no group.
    bias
        Cost of ``x_i = 0`` at an unknown pixel (``epsilon``).
    """

    observed: np.ndarray
    groups: tuple[np.ndarray, ...] = ()
    hierarchies: tuple[tuple[int, ...], ...] = ()
    slope: float = 1.0
    cap: float = 10.0
    ising: float = 1.0
    bias: float = EPSILON
    #: "exclusive" (ours, the default) or "printed" (eqs. 8.8/8.10); see the module docstring
    hierarchy: str = "exclusive"
    edges: GridEdges = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        y = np.asarray(self.observed)
        if y.ndim != 2 or not np.all(np.isin(y, (-1, 0, 1))):
            raise ValidationError("the observed image must be a 2-D ternary image", field="observed",
                                  expected="(H, W) with values -1, 0, 1", got=y.shape)
        object.__setattr__(self, "observed", y.astype(np.int8))
        edges = grid_edges(y.shape, connectivity=4)
        object.__setattr__(self, "edges", edges)
        groups = tuple(np.unique(np.asarray(g, dtype=np.int64)) for g in self.groups)
        for k, g in enumerate(groups):
            if g.size and (g[0] < 0 or g[-1] >= edges.count):
                raise ValidationError("an edge group refers to an edge outside the grid",
                                      field=f"groups[{k}]", expected=f"0..{edges.count - 1}",
                                      got=f"{int(g[0])}..{int(g[-1])}")
        object.__setattr__(self, "groups", groups)
        hierarchies = self.hierarchies or tuple((k,) for k in range(len(groups)))
        members = sorted(k for h in hierarchies for k in h)
        if members != list(range(len(groups))) or any(len(h) == 0 for h in hierarchies):
            raise ValidationError("hierarchies must partition the edge groups", field="hierarchies",
                                  expected=f"each of 0..{len(groups) - 1} exactly once", got=hierarchies)
        object.__setattr__(self, "hierarchies", tuple(tuple(int(k) for k in h) for h in hierarchies))
        if self.hierarchy not in ("exclusive", "printed"):
            raise ValidationError("unknown hierarchy reading", field="hierarchy",
                                  expected="exclusive or printed", got=self.hierarchy)
        if self.slope < 0 or self.cap < 0 or self.ising < 0 or self.bias < 0:
            raise ValidationError("CCRF weights must be non-negative", field="slope/cap/ising/bias",
                                  expected=">= 0", got=(self.slope, self.cap, self.ising, self.bias))

    # ------------------------------------------------------------------ potentials
    @property
    def shape(self) -> tuple[int, int]:
        return self.edges.shape

    def unary_costs(self) -> tuple[np.ndarray, np.ndarray]:
        """``(cost0, cost1)``: phi_i(0) and phi_i(1) of section 8.3.1 (HARD for forbidden)."""
        y = self.observed
        cost0 = np.where(y == 1, HARD, np.where(y == -1, self.bias, 0.0))
        cost1 = np.where(y == 0, HARD, 0.0)
        return cost0, cost1

    def in_any_group(self) -> np.ndarray:
        mask = np.zeros(self.edges.count, dtype=bool)
        for g in self.groups:
            mask[g] = True
        return mask

    def cut_counts(self, labels: np.ndarray) -> np.ndarray:
        """``t_g(x)`` for every group."""
        cut = self.edges.cut(labels)
        return np.array([int(cut[g].sum()) for g in self.groups], dtype=np.int64)

    def _unary_and_ising(self, labels: np.ndarray) -> float:
        x = np.asarray(labels).astype(bool)
        cost0, cost1 = self.unary_costs()
        if np.any(x & (self.observed == 0)) or np.any(~x & (self.observed == 1)):
            return float("inf")
        unary = float(np.where(x, cost1, cost0).sum())
        cut = self.edges.cut(x)
        return unary + self.ising * float(cut[~self.in_any_group()].sum())

    def energy(self, labels: np.ndarray) -> float:
        """The energy minimised (module docstring); ``inf`` if ``x`` contradicts ``y``.

        ``hierarchy="printed"``: eq. 8.8 (plus the Ising term). ``"exclusive"``: at most one
        group per hierarchy explains its cuts at ``theta``, the others pay ``lambda`` per cut.
        """
        base = self._unary_and_ising(labels)
        if not np.isfinite(base):
            return base
        t = self.cut_counts(labels)
        total = 0.0
        for members in self.hierarchies:
            tk = self.slope * t[list(members)]
            if self.hierarchy == "printed":
                total += float(np.minimum(tk, self.cap).min())
            else:
                total += float(tk.sum() - max(0.0, float((tk - self.cap).max())))
        return base + total

    def energy_flat(self, labels: np.ndarray) -> float:
        """Eq. 8.6 with eq. 8.7: every group counts (no hierarchy)."""
        base = self._unary_and_ising(labels)
        if not np.isfinite(base):
            return base
        t = self.cut_counts(labels)
        return base + float(np.minimum(self.slope * t, self.cap).sum())

    def energy_constrained(self, labels: np.ndarray, active: np.ndarray) -> float:
        """The pairwise form for given group auxiliaries ``h`` (``inf`` if a hierarchy has two on).

        ``"printed"`` (eq. 8.10): an active group costs ``lambda * t_g``, an inactive one ``T``
        (eq. 8.9 minimised over its edge auxiliaries ``z``). ``"exclusive"``: an active group
        costs ``theta`` (it explains its cuts), an inactive one ``lambda * t_g``.
        """
        h = np.asarray(active, dtype=bool)
        if any(h[list(c)].sum() > 1 for c in self.hierarchies):
            return float("inf")
        base = self._unary_and_ising(labels)
        t = self.cut_counts(labels)
        per_edge, flat = self.slope * t, np.full(t.shape, float(self.cap))
        cost = np.where(h, per_edge, flat) if self.hierarchy == "printed" else np.where(h, flat, per_edge)
        return base + float(cost.sum())

    def edge_weights(self, active: np.ndarray) -> np.ndarray:
        """Pairwise weights of the submodular energy for fixed ``h`` (section 8.3.5).

        A group whose edges are charged per cut adds ``lambda`` to each of them: the active
        groups under ``"printed"``, the inactive ones under ``"exclusive"``.
        """
        weights = np.where(self.in_any_group(), 0.0, self.ising)
        charged = np.asarray(active, dtype=bool)
        if self.hierarchy == "exclusive":
            charged = ~charged
        for g, on in zip(self.groups, charged):
            if on:
                np.add.at(weights, g, self.slope)
        return weights


def psi_pairwise(x_i: np.ndarray, x_j: np.ndarray, h: int, z: np.ndarray, *, theta_ij: float,
                 T: float) -> float:
    """The bracket of eq. 8.9 plus ``T`` for given ``h_g`` and edge auxiliaries ``z_ij``.

    ``T + sum theta_ij ((x_i + x_j - 2 z_ij) h - 2 (x_i + x_j) z_ij + 4 z_ij) - T h``; the
    potential is its minimum over ``h`` and ``z``.
    """
    s = np.asarray(x_i, dtype=float) + np.asarray(x_j, dtype=float)
    z = np.asarray(z, dtype=float)
    return float(T + (theta_ij * ((s - 2 * z) * h - 2 * s * z + 4 * z)).sum() - T * h)


def _configuration_count(problem: CCRFProblem) -> int:
    count = 1
    for h in problem.hierarchies:
        count *= len(h) + 1
    return count


def _active_from_choice(problem: CCRFProblem, choice: tuple[int, ...]) -> np.ndarray:
    active = np.zeros(len(problem.groups), dtype=bool)
    for members, pick in zip(problem.hierarchies, choice):
        if pick >= 0:
            active[members[pick]] = True
    return active


def _solve_fixed(problem: CCRFProblem, active: np.ndarray, cost0, cost1) -> tuple[np.ndarray, float]:
    labels = minimise_binary(cost0, cost1, problem.edges, problem.edge_weights(active))
    return labels, problem.energy_constrained(labels, active)


def _best_choice(problem: CCRFProblem, labels: np.ndarray) -> tuple[int, ...]:
    """Every hierarchy's cheapest option for fixed ``x`` (see ``energy_constrained``)."""
    t = problem.cut_counts(labels)
    choice = []
    for members in problem.hierarchies:
        per_edge = problem.slope * t[list(members)]
        if problem.hierarchy == "printed":  # option k: lambda t_k + (m-1) T ; none: m T
            k = int(np.argmin(per_edge))
            choice.append(k if per_edge[k] < problem.cap else -1)
        else:  # option k: theta + sum_{j != k} lambda t_j ; none: sum_j lambda t_j
            k = int(np.argmax(per_edge))
            choice.append(k if per_edge[k] > problem.cap else -1)
    return tuple(choice)


def solve_ccrf(problem: CCRFProblem, *, max_configurations: int = 256,
               max_rounds: int = 25) -> SolveResult:
    """Minimise the pairwise form over ``(x, h)`` (module docstring); report ``energy(x)``.

    Returns a :class:`~nyud.baselines.inference.result.SolveResult`: ``labels`` (H, W) bool,
    ``status`` ``"optimal"`` (exhaustive ``h`` search) or ``"converged"`` (the alternation
    stopped: no hierarchy's choice changes), ``iterations`` the min cuts computed, ``trace`` the
    pairwise-form energies along the alternation, ``info["active"]`` the group auxiliaries.
    """
    start = time.perf_counter()
    cost0, cost1 = problem.unary_costs()
    options = [range(-1, len(h)) for h in problem.hierarchies]
    best: tuple[float, np.ndarray, np.ndarray] | None = None
    evaluated = 0
    trace: list[float] = []
    if _configuration_count(problem) <= max_configurations:
        status = "optimal"
        for choice in product(*options):
            active = _active_from_choice(problem, choice)
            labels, value = _solve_fixed(problem, active, cost0, cost1)
            evaluated += 1
            if best is None or value < best[0]:
                best = (value, labels, active)
    else:
        status = "converged"
        starts = [tuple(-1 for _ in problem.hierarchies), tuple(0 for _ in problem.hierarchies)]
        for choice in starts:
            seen: set[tuple[int, ...]] = set()
            for _ in range(max_rounds):
                if choice in seen:
                    break
                seen.add(choice)
                active = _active_from_choice(problem, choice)
                labels, value = _solve_fixed(problem, active, cost0, cost1)
                evaluated += 1
                trace.append(value)
                if best is None or value < best[0]:
                    best = (value, labels, active)
                choice = _best_choice(problem, labels)
    assert best is not None
    _, labels, active = best
    return SolveResult(labels=labels, energy=problem.energy(labels), bound=-np.inf, status=status,
                       iterations=evaluated, seconds=time.perf_counter() - start, trace=tuple(trace),
                       info={"active": active, "configurations": evaluated})


def solve_ising(observed: np.ndarray, *, weight: float = 1.0, connectivity: int = 4,
                bias: float = EPSILON) -> np.ndarray:
    """Graph-cut in-painting with an Ising prior (eq. 8.5): the pairwise-MRF baseline.

    Observed pixels are fixed as in the CCRF; every edge of the 4- or 8-connected grid costs
    ``weight`` when cut (diagonals ``weight / sqrt(2)``, the Boykov-Kolmogorov Euclidean
    approximation); unknown pixels pay ``bias`` for label 0.
    """
    problem = CCRFProblem(observed, bias=bias)
    cost0, cost1 = problem.unary_costs()
    edges = grid_edges(problem.shape, connectivity=connectivity)
    weights = np.where(edges.kind >= 2, weight / np.sqrt(2.0), weight)
    return minimise_binary(cost0, cost1, edges, weights)
