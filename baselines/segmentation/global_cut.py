"""Global tree cutting as a structured model (thesis section 5.5): the BCFW model protocol.

An input ``x`` (:class:`CutExample`) is one image's segmentation tree with its region,
semantic and pairwise features; a label ``y`` is a tree labelling (``(R,)`` ints: 0 = region
not selected, ``k`` = selected with class ``k``, :mod:`nyud.baselines.inference.tree_cut`). The
joint feature map (eqs. 5.2-5.5)::

    φ(x, y) = [ Σ_i [A_i] f^reg_i ,  (Σ_i [A_i ∧ C_i = k] f^sem_i)_{k=1..K} ,  Σ_ij [A_i ∧ A_j] f^pair_ij ]

so ``w·φ = Σ_i [A_i] (θ^r_i + θ^s_{i,C_i}) + Σ_ij [A_i ∧ A_j] θ^p_ij`` with ``θ^r = F^reg w_reg``,
``θ^s = F^sem W_semᵀ``, ``θ^p = F^pair w_pair`` (eq. 5.7); the tree term (5.6) is the
feasibility of the cut.

Training targets (:class:`CutTarget`) carry the surrogate labels ``z`` (section 5.7) and the
loss: ``"coverage"`` — the surrogate loss ``Δ_W2(z, ȳ) = Δ_W1(y, ȳ) − Δ_W1(y, z)`` (eq. 5.22)
with ``Δ_W1 = 1 − C_w`` (the weighted coverage the metric scores; eq. 5.16 divides by ``|I|``
instead, the same on fully labelled images), as the overlap block of the shared cut program;
or ``"hamming"`` — ``(1/R) Σ_i [ȳ_i ≠ z_i]`` (:func:`~nyud.baselines.inference.tree_cut.with_hamming_loss`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from nyud.baselines.inference.result import SolveResult
from nyud.baselines.inference.tree_cut import (
    TreeCutProblem,
    bottom_up_order,
    hamming_loss,
    solve_tree_cut,
    tree_paths,
    with_hamming_loss,
)
from nyud.metrics.cut_program import OverlapBlock

LOSSES = ("coverage", "hamming")


@dataclass(frozen=True)
class CutExample:
    """One image's tree and features (arrays only)."""

    parent: np.ndarray
    f_reg: np.ndarray   # (R, D_reg)
    f_sem: np.ndarray   # (R, D_sem)
    edges: np.ndarray   # (E, 2)
    f_pair: np.ndarray  # (E, D_pair)
    complete: bool = True

    @property
    def num_nodes(self) -> int:
        return int(np.asarray(self.parent).size)


@dataclass(frozen=True)
class CutTarget:
    """Surrogate labels ``z`` and the training loss of one image.

    ``coverage`` holds the overlap block of ``Δ_W1`` (``θ_gi = w_g (1 − O(g, i))``) and
    ``offset = −Δ_W1(y, z)`` (eq. 5.22); both are unused by the Hamming loss.
    """

    labels: np.ndarray
    loss: str = "coverage"
    coverage: OverlapBlock | None = None
    offset: float = 0.0

    def __post_init__(self) -> None:
        if self.loss not in LOSSES:
            raise ValueError(f"loss must be one of {LOSSES}, got {self.loss!r}")
        if self.loss == "coverage" and self.coverage is None:
            raise ValueError("the coverage loss needs the overlap block")


def _labels(y) -> np.ndarray:
    return np.asarray(y.labels if isinstance(y, CutTarget) else y, dtype=np.int64)


@dataclass(frozen=True)
class TreeCutModel:
    """The structured model of section 5.5 (implements ``StructuredModel`` of BCFW).

    Attributes
    ----------
    n_classes, d_reg, d_sem, d_pair
        ``K`` and the feature sizes.
    solver
        ILP solver of loss-augmented inference and of inference with pairwise terms.
    time_limit
        Wall-clock seconds per ILP (None: none), the backstop; a stopped solve is reported as
        inexact to BCFW (and depends on the machine's load).
    node_limit, deterministic_time
        The work limits per ILP (HiGHS/SCIP branch-and-bound nodes; CP-SAT deterministic
        seconds): a solve they stop is inexact too, but stops at the same point under any load.
    """

    n_classes: int
    d_reg: int
    d_sem: int
    d_pair: int
    solver: str = "auto"
    time_limit: float | None = None
    node_limit: int | None = None
    deterministic_time: float | None = None

    @property
    def size(self) -> int:
        return self.d_reg + self.n_classes * self.d_sem + self.d_pair

    def unpack(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        w = np.asarray(w, dtype=np.float64)
        a, b = self.d_reg, self.d_reg + self.n_classes * self.d_sem
        return w[:a], w[a:b].reshape(self.n_classes, self.d_sem), w[b:]

    def joint_feature(self, x: CutExample, y) -> np.ndarray:
        labels = _labels(y)
        sel = labels > 0
        reg = np.asarray(x.f_reg, np.float64)[sel].sum(axis=0)
        sem = np.zeros((self.n_classes, self.d_sem))
        np.add.at(sem, labels[sel] - 1, np.asarray(x.f_sem, np.float64)[sel])
        pair = np.zeros(self.d_pair)
        if len(x.edges):
            both = sel[x.edges[:, 0]] & sel[x.edges[:, 1]]
            pair = np.asarray(x.f_pair, np.float64)[both].sum(axis=0)
        return np.concatenate([reg, sem.ravel(), pair])

    def problem(self, x: CutExample, w: np.ndarray) -> TreeCutProblem:
        w_reg, w_sem, w_pair = self.unpack(w)
        pair = np.asarray(x.f_pair, np.float64) @ w_pair if len(x.edges) else np.zeros(0)
        return TreeCutProblem(x.parent, np.asarray(x.f_reg, np.float64) @ w_reg,
                              np.asarray(x.f_sem, np.float64) @ w_sem.T, x.edges, pair,
                              complete=x.complete)

    def loss(self, y_true: CutTarget, y_pred) -> float:
        labels = _labels(y_pred)
        if y_true.loss == "hamming":
            return hamming_loss(y_true.labels, labels)
        return y_true.coverage.value(labels > 0, True) + y_true.offset

    def loss_augmented(self, x: CutExample, y_true: CutTarget, w: np.ndarray) -> SolveResult:
        """``argmax_y Δ(y_true, y) + w·φ(x, y)`` (eqs. 5.17-5.21), exactly."""
        problem = self.problem(x, w)
        if y_true.loss == "hamming":  # linear in the states: the DP still applies
            problem = with_hamming_loss(problem, y_true.labels)
            solver = self.solver if np.any(problem.pair_score) else "dp"
        else:
            problem = replace(problem, loss=y_true.coverage, loss_constant=y_true.offset)
            solver = self.solver
        return solve_tree_cut(problem, solver=solver, time_limit=self.time_limit,
                              node_limit=self.node_limit, deterministic_time=self.deterministic_time,
                              paths=None if solver == "dp" else _paths(x))

    def inference(self, x: CutExample, w: np.ndarray) -> SolveResult:
        """Test-time ``argmax_y w·φ(x, y)``: the A.3 DP without pairwise terms, else the ILP."""
        problem = self.problem(x, w)
        solver = self.solver if np.any(problem.pair_score) else "dp"
        return solve_tree_cut(problem, solver=solver, time_limit=self.time_limit,
                              node_limit=self.node_limit, deterministic_time=self.deterministic_time,
                              order=bottom_up_order(x.parent) if solver == "dp" else None,
                              paths=_paths(x) if solver != "dp" else None)


def _paths(x: CutExample) -> tuple[np.ndarray, ...]:
    return tree_paths(x.parent)
