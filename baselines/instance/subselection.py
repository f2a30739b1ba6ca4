"""Stage 1 of the two-stage model: exemplar subselection (thesis §6.1.1, eqs. 6.1–6.4).

The structured model that :func:`nyud.baselines.learning.bcfw.fit_bcfw` trains
(:class:`~nyud.baselines.learning.bcfw.StructuredModel` protocol). An input is a tree with
per-node region features; a label is ``(R,)`` 0..K (0 = exemplar not selected). With weights
``w = [W^{ex} (K × D), W^{card} (K × (B+1))]`` the score is
:class:`~nyud.baselines.inference.cardinality_cut.CardinalityCutProblem`'s::

    w · φ(x, y) = Σ_{i: y_i = k} W^{ex}_k · f_i + Σ_k W^{card}_{k, min(b_k, B)}

so ``φ(x, y)`` stacks the per-class sums of the selected regions' features and the one-hot
count of each class. The loss is the Hamming loss over nodes, normalised by ``R``
(``Δ = (1/R) Σ_i [y_i ≠ ŷ_i]``); it is a sum of per-node terms, so loss-augmented inference
is the same cut problem with the loss added to the unaries (``u_i`` and ``s_{ik}``), solved
exactly by CP-SAT. The incomplete tree constraint (eq. 6.4) is the default
(``complete=False``); ``complete=True`` gives the §5.5-style complete cut.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nyud.baselines.inference.cardinality_cut import CardinalityCutProblem, solve_cardinality_cut
from nyud.baselines.inference.result import SolveResult


@dataclass(frozen=True)
class SubselectionInput:
    """One image: the tree over its exemplars and their ``(R, D)`` region features."""

    parent: np.ndarray
    features: np.ndarray


@dataclass(frozen=True)
class SubselectionModel:
    """The §6.1.1 structured model (module docstring).

    Attributes
    ----------
    num_classes
        ``K``.
    num_features
        ``D``.
    max_count
        ``B``: counts above it share one cardinality weight.
    complete
        Complete cut instead of the incomplete one of eq. 6.4.
    """

    num_classes: int
    num_features: int
    max_count: int = 5
    complete: bool = False
    #: CP-SAT deterministic time per loss-augmented oracle (None: to optimality); a stopped
    #: oracle is inexact and BCFW counts it
    time_limit: float | None = None

    @property
    def size(self) -> int:
        return self.num_classes * (self.num_features + self.max_count + 1)

    def split(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(W^{ex} (K, D), W^{card} (K, B+1))`` views of ``w``."""
        w = np.asarray(w, dtype=np.float64)
        k, d = self.num_classes, self.num_features
        return w[: k * d].reshape(k, d), w[k * d:].reshape(k, self.max_count + 1)

    def joint_feature(self, x: SubselectionInput, y: np.ndarray) -> np.ndarray:
        y = np.asarray(y, dtype=np.int64)
        f = np.asarray(x.features, dtype=np.float64)
        ex = np.zeros((self.num_classes, self.num_features))
        sel = y > 0
        np.add.at(ex, y[sel] - 1, f[sel])
        card = np.zeros((self.num_classes, self.max_count + 1))
        counts = np.bincount(y, minlength=self.num_classes + 1)[1:]
        card[np.arange(self.num_classes), np.minimum(counts, self.max_count)] = 1.0
        return np.concatenate([ex.ravel(), card.ravel()])

    def loss(self, y_true: np.ndarray, y_pred: np.ndarray) -> float:
        y_true, y_pred = np.asarray(y_true), np.asarray(y_pred)
        return float(np.mean(y_true != y_pred)) if y_true.size else 0.0

    def problem(self, x: SubselectionInput, w: np.ndarray, y_true: np.ndarray | None = None) -> CardinalityCutProblem:
        """The cut problem of ``x`` under ``w`` (with the Hamming loss of ``y_true`` when given)."""
        wex, wcard = self.split(w)
        s = np.asarray(x.features, dtype=np.float64) @ wex.T
        r = s.shape[0]
        u = np.zeros(r)
        if y_true is not None:
            t = np.asarray(y_true, dtype=np.int64)
            s = s + (np.arange(1, self.num_classes + 1)[None, :] != t[:, None]) / r
            u = u + (t != 0) / r
        return CardinalityCutProblem(x.parent, s, wcard, u, complete=self.complete)

    def loss_augmented(self, x: SubselectionInput, y_true: np.ndarray, w: np.ndarray) -> SolveResult:
        return solve_cardinality_cut(self.problem(x, w, y_true), time_limit=self.time_limit)

    def predict(self, x: SubselectionInput, w: np.ndarray) -> np.ndarray:
        return solve_cardinality_cut(self.problem(x, w), time_limit=self.time_limit).labels
