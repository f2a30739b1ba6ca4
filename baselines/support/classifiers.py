"""The local classifiers of section 7.2 and the transition prior.

- :class:`StructureClassifier` is ``D_m`` (section 7.2.4): logistic regression on the
  Table 7.2 region features (non-SIFT block + pooled sparse-coded SIFT), giving
  ``P(M_i = u | F_i^m)``.
- :class:`SupportClassifier` is ``D_s`` (section 7.2.3): logistic regression on the Table 7.1
  pairwise features of (supported ``i``, candidate ``j``) with labels
  {1 supported from below, 2 from behind, 3 ``j`` stands for the ground, 4 no relation}.
  Candidates are every other visible region and the hallucinated hidden floor ``h``; the pair
  ``(i, h)`` carries label 3 when ``i`` is itself the floor, so ``D_s(S_i = g)`` is read from it and
  the scores over all of ``i``'s options normalise to a proper distribution (section 7.2.3).
- :class:`TransitionPrior` is ``psi_TC`` of equation 7.5, counted on the training labels.
- :class:`FloorClassifier` is the image-plane rules' floor classifier (Table 7.3).

Two learners (``learner``):

- ``"sgd"`` (default): one softmax layer trained by mini-batch SGD as the ECCV'12 code does
  (:class:`nyud.baselines.learning.softmax_sgd.SoftmaxSGD`; D_s with its ``Params.m`` values
  ``eta = 0.0001``, 40,000 updates; D_m and the floor classifier with its structure-class
  trainer's ``eta = 0.0005``, 5,000 updates, weight decay 0.0001);
- ``"logistic"``: scikit-learn's ``LogisticRegression`` (multinomial, L2, ``C`` configurable),
  run to convergence.

Both impute missing features (a region without depth) with the training mean and standardise
their inputs.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from sklearn.impute import SimpleImputer
from sklearn.linear_model import LogisticRegression
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import StandardScaler

from nyud.baselines.learning.softmax_sgd import SoftmaxSGD
from nyud.baselines.support import GROUND, STRUCTURE_CLASSES
from nyud.baselines.support.features import N_STRUCTURE, FrameFeatures
from nyud.baselines.support.labels import HIDDEN, IS_GROUND, RegionTruth
from nyud.errors import UserError

BELOW, BEHIND, IS_GROUND_LABEL, NONE = 1, 2, 3, 4
SUPPORT_LABELS = (BELOW, BEHIND, IS_GROUND_LABEL, NONE)


def _logistic(c: float, seed: int):
    # NaN features (a region without depth) are imputed with the training mean: neutral evidence
    return make_pipeline(SimpleImputer(strategy="mean", keep_empty_features=True), StandardScaler(),
                         LogisticRegression(C=c, max_iter=2000, random_state=seed))


@dataclass(frozen=True)
class Learner:
    """How a local classifier is trained: ``"sgd"`` (:class:`SoftmaxSGD`, ``eta``, ``updates``,
    ``decay``) or ``"logistic"`` (``LogisticRegression`` with inverse regularisation ``c``)."""

    kind: str = "sgd"
    c: float = 1.0
    eta: float = 1e-4
    updates: int = 40000
    decay: float = 0.0

    def make(self, seed: int):
        if self.kind == "sgd":
            return SoftmaxSGD(eta=self.eta, updates=self.updates, decay=self.decay, seed=seed)
        if self.kind == "logistic":
            return _logistic(self.c, seed)
        raise UserError(f"unknown classifier learner {self.kind!r}", field="learner",
                        expected="'sgd' or 'logistic'", got=self.kind)


#: the ECCV'12 code's trainers: D_s (``Params.m``) and the structure-class classifier
#: (``train_structure_class_classifier.m``)
SUPPORT_SGD = Learner("sgd", eta=1e-4, updates=40000, decay=0.0)
STRUCTURE_SGD = Learner("sgd", eta=5e-4, updates=5000, decay=1e-4)


def _proba(model, x: np.ndarray, classes: tuple[int, ...], prior: float = 1e-4) -> np.ndarray:
    """Class probabilities in the order of ``classes`` (absent classes get ``prior``), renormalised."""
    out = np.full((len(x), len(classes)), prior)
    if len(x) == 0:
        return out
    p = model.predict_proba(x)
    for col, c in enumerate(model.classes_):
        out[:, classes.index(int(c))] = np.maximum(p[:, col], prior)
    return out / out.sum(axis=1, keepdims=True)


def _check_classes(y: np.ndarray, what: str) -> None:
    if len(np.unique(y)) < 2:
        raise UserError(f"cannot train the {what}: the training data has fewer than two classes",
                        field="train", expected=">= 2 classes", got=sorted(set(np.unique(y).tolist())))


class _Trained:
    c: float
    seed: int
    learner: Learner | None

    def _make(self):
        # no learner: scikit-learn's logistic regression with ``c`` (models saved before "sgd")
        return (self.learner or Learner("logistic", c=self.c)).make(self.seed)


@dataclass
class StructureClassifier(_Trained):
    """``D_m``: P(structure class | region features); columns in :data:`STRUCTURE_CLASSES` order."""

    c: float = 1.0
    seed: int = 0
    model: object = None
    learner: Learner | None = None

    def fit(self, x: np.ndarray, y: np.ndarray) -> StructureClassifier:
        keep = y > 0
        _check_classes(y[keep], "structure classifier")
        self.model = self._make().fit(x[keep], y[keep])
        return self

    def proba(self, x: np.ndarray) -> np.ndarray:
        return _proba(self.model, x, STRUCTURE_CLASSES)


@dataclass
class FloorClassifier(_Trained):
    """P(region is floor | region features), for the image-plane rules."""

    c: float = 1.0
    seed: int = 0
    model: object = None
    learner: Learner | None = None

    def fit(self, x: np.ndarray, y: np.ndarray) -> FloorClassifier:
        keep = y > 0
        target = (y[keep] == GROUND).astype(int)
        _check_classes(target, "floor classifier")
        self.model = self._make().fit(x[keep], target)
        return self

    def proba(self, x: np.ndarray) -> np.ndarray:
        return _proba(self.model, x, (0, 1))[:, 1]


def support_design(ff: FrameFeatures, hidden_features: np.ndarray) -> np.ndarray:
    """Design matrix ``(R, R + 1, 19 + 2 * 128)`` of every (supported, candidate) pair.

    Table 7.1: the pairwise block, then the non-SIFT structure features of the supported
    region and of the candidate (the hidden candidate gets ``hidden_features``).
    """
    n = ff.n_regions
    cand = np.vstack([ff.structure, hidden_features[None, :]]) if n else hidden_features[None, :]
    return np.concatenate([
        ff.pair,
        np.broadcast_to(ff.structure[:, None, :], (n, n + 1, N_STRUCTURE)),
        np.broadcast_to(cand[None, :, :], (n, n + 1, N_STRUCTURE)),
    ], axis=2)


def support_targets(truth: RegionTruth) -> np.ndarray:
    """``(R, R + 1)`` D_s labels of every pair; 0 where region ``i`` has no support label.

    Every annotated supporter of a region is a positive (as the ECCV'12 code's
    ``create_dataset_support_features.m`` labels every annotated pair), so a region resting on
    two others trains both pairs as "supported"; the evaluation counts any annotated supporter
    as correct. If one pair is annotated with both types, the first listed wins.
    """
    n = truth.n_regions
    y = np.zeros((n, n + 1), np.int64)
    for i, relations in truth.all_support.items():
        y[i - 1, :] = NONE
        for j, t in reversed(relations):          # reversed: the first listed is written last
            if (j, t) == IS_GROUND:
                y[i - 1, n] = IS_GROUND_LABEL
            elif j == HIDDEN:
                y[i - 1, n] = t
            else:
                y[i - 1, j - 1] = t
    y[np.arange(n), np.arange(n)] = 0  # a region is no candidate for itself
    return y


@dataclass
class SupportClassifier(_Trained):
    """``D_s`` over {below, behind, is ground, none} for (supported, candidate) pairs."""

    c: float = 1.0
    seed: int = 0
    model: object = None
    hidden_features: np.ndarray = field(default_factory=lambda: np.zeros(N_STRUCTURE, np.float32))
    learner: Learner | None = None

    def fit(self, x: np.ndarray, y: np.ndarray, hidden_features: np.ndarray) -> SupportClassifier:
        _check_classes(y, "support classifier")
        self.hidden_features = hidden_features
        self.model = self._make().fit(x, y)
        return self

    def pair_proba(self, ff: FrameFeatures) -> np.ndarray:
        """``(R, R + 1, 4)`` D_s class probabilities of every pair (self pairs 0)."""
        n = ff.n_regions
        x = support_design(ff, self.hidden_features).reshape(n * (n + 1), -1)
        p = _proba(self.model, x, SUPPORT_LABELS).reshape(n, n + 1, 4)
        p[np.arange(n), np.arange(n)] = 0.0
        return p

    def options(self, ff: FrameFeatures) -> tuple[np.ndarray, np.ndarray]:
        """Normalised support distribution of each region over its options.

        Returns ``below`` / ``behind`` ``(R, R + 1)`` (column R = hidden) and ``ground`` ``(R,)``
        stacked as ``(R, 2 * (R + 1) + 1)``: ``[below by 1..R, h | behind by 1..R, h | ground]``
        (the order of the thesis's ``s_{i,j}``, section 7.2.2), rows summing to 1.
        """
        p = self.pair_proba(ff)
        n = ff.n_regions
        dist = np.concatenate([p[:, :, 0], p[:, :, 1], p[:, n:, 2]], axis=1)
        return dist / np.maximum(dist.sum(axis=1, keepdims=True), 1e-12)


@dataclass
class TransitionPrior:
    """``psi_TC(M_i, M_j, T_i)`` of equation 7.5 with add-``alpha`` smoothing.

    ``cost[t, u, v] = -log (#[M_i=u, M_j=v, T=t] + alpha) / (#[M_i=u, T=t] + 4 alpha)`` for
    ``t`` in (below, behind) and classes ``u, v`` in 1..4 (index ``u - 1``); the hidden
    supporter counts as ground.
    """

    alpha: float = 1.0
    counts: np.ndarray = field(default_factory=lambda: np.zeros((2, 4, 4)))

    def add(self, truth: RegionTruth) -> None:
        for i, (j, t) in truth.support.items():
            if (j, t) == IS_GROUND or t not in (1, 2):
                continue
            u = truth.structure[i - 1]
            v = GROUND if j == HIDDEN else truth.structure[j - 1]
            if u > 0 and v > 0:
                self.counts[t - 1, u - 1, v - 1] += 1

    @property
    def cost(self) -> np.ndarray:
        c = self.counts + self.alpha
        return -np.log(c / c.sum(axis=2, keepdims=True))
