"""Exemplar-label pruning (thesis §6.3.1), pixel-to-exemplar pruning (§6.3.2) and what it costs.

For each class ``k`` a binary detector says whether an exemplar can take class ``k``:

- training points: exemplars (ground-truth regions and tree regions, §6.3.1) with their features;
  positive for ``k`` when the exemplar's overlap with some class-``k`` ground-truth region is
  ``> 0.2``, negative when it overlaps no class-``k`` region at all (overlap 0), discarded in
  between (:func:`exemplar_class_targets`);
- model: PCA, then standardisation to zero mean and unit variance, then logistic regression
  (a scikit-learn ``Pipeline`` per class, persisted with skops);
- at inference, the label ``E_m = k`` is pruned when the detector's probability is below 0.8.

A class with no positive (or no negative) training point gets a constant detector of
probability 0 (or 1). :func:`pruning_report` measures how much of the exemplar label space is
removed and the coverage lost: the best overlap each ground-truth region can still reach through
an exemplar whose own class survives, against the best before pruning.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from sklearn.decomposition import PCA
from sklearn.exceptions import NotFittedError
from sklearn.linear_model import LogisticRegression
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import StandardScaler


@dataclass(frozen=True)
class PruningConfig:
    """Exemplar pruning settings (§6.3.1 values: overlap 0.2, confidence 0.8; PCA size ours).

    Attributes
    ----------
    positive_overlap
        Overlap above which an exemplar is a positive of its region's class.
    threshold
        Detector probability below which a label is pruned.
    components
        PCA dimensions (capped by the data); the thesis does not give the number.
    regularisation
        Inverse regularisation ``C`` of the logistic regressions.
    class_weight
        The logistic regressions' class weights (``"balanced"`` or ``""``).
    """

    positive_overlap: float = 0.2
    threshold: float = 0.8
    components: int = 20
    regularisation: float = 1.0
    seed: int = 0
    #: "balanced": positives and negatives weigh equally (ours; the thesis does not say). With the
    #: natural imbalance (a few positives per class among thousands of exemplars) almost no label
    #: reaches 0.8 (the demo frames kept 4 of 1,520), against §6.3.1's "rare" fully pruned exemplar.
    class_weight: str = "balanced"


def exemplar_class_targets(overlap: np.ndarray, gt_classes: np.ndarray, num_classes: int, *,
                           positive_overlap: float = 0.2) -> np.ndarray:
    """``(R, K)`` int: 1 positive, 0 negative, -1 discarded (module docstring).

    ``overlap`` ``(G, R)`` region-exemplar overlaps; ``gt_classes`` ``(G,)`` classes 1..K.
    """
    overlap = np.asarray(overlap, dtype=np.float64)
    gt_classes = np.asarray(gt_classes, dtype=np.int64)
    out = np.full((overlap.shape[1], num_classes), -1, dtype=np.int64)
    for k in range(1, num_classes + 1):
        rows = overlap[gt_classes == k]
        best = rows.max(axis=0) if rows.size else np.zeros(overlap.shape[1])
        out[:, k - 1] = np.where(best > positive_overlap, 1, np.where(best == 0, 0, -1))
    return out


class ExemplarPruner:
    """Class-specific exemplar detectors (module docstring); scikit-learn conventions."""

    def __init__(self, config: PruningConfig = PruningConfig()) -> None:
        self.config = config

    def _check_fitted(self) -> None:
        if not hasattr(self, "models_"):
            raise NotFittedError("ExemplarPruner is not fitted: call fit() first")

    def fit(self, features: np.ndarray, targets: np.ndarray) -> ExemplarPruner:
        """``features`` ``(n, d)``, ``targets`` ``(n, K)`` from :func:`exemplar_class_targets`."""
        cfg = self.config
        x = np.asarray(features, dtype=np.float64)
        t = np.asarray(targets)
        models, constants = [], np.full(t.shape[1], np.nan)
        for k in range(t.shape[1]):
            use = t[:, k] >= 0
            y = t[use, k]
            if y.size == 0 or y.min() == y.max():
                constants[k] = float(y[0]) if y.size else 0.0
                models.append(None)
                continue
            n_comp = max(1, min(cfg.components, x.shape[1], int(use.sum()) - 1))
            model = make_pipeline(PCA(n_components=n_comp, random_state=cfg.seed), StandardScaler(),
                                  LogisticRegression(C=cfg.regularisation, max_iter=1000,
                                                     class_weight=cfg.class_weight or None))
            models.append(model.fit(x[use], y))
        self.models_ = models
        self.constants_ = constants
        return self

    def predict_proba(self, features: np.ndarray) -> np.ndarray:
        """``(n, K)`` detector probabilities ``P(E_m = k possible)``."""
        self._check_fitted()
        x = np.asarray(features, dtype=np.float64)
        out = np.empty((x.shape[0], len(self.models_)))
        for k, model in enumerate(self.models_):
            out[:, k] = self.constants_[k] if model is None else model.predict_proba(x)[:, 1]
        return out

    def keep(self, features: np.ndarray) -> np.ndarray:
        """``(n, K)`` bool: labels that survive (probability ≥ threshold)."""
        return self.predict_proba(features) >= self.config.threshold

    def state(self) -> dict:
        self._check_fitted()
        return {"models": [m if m is not None else {} for m in self.models_], "constants": self.constants_}

    def set_state(self, state: dict) -> ExemplarPruner:
        self.models_ = [m if not isinstance(m, dict) else None for m in state["models"]]
        self.constants_ = np.asarray(state["constants"], dtype=np.float64)
        return self


@dataclass(frozen=True)
class PruningReport:
    """What pruning removed on a set of images.

    Attributes
    ----------
    labels_before, labels_after
        Exemplar class labels ``(m, k)`` considered before and after pruning (summed over images).
    exemplars_removed
        Exemplars with every class pruned.
    coverage_before, coverage_after
        Weighted coverage upper bound over all ground-truth regions: ``Σ_g |g| max_r O(g, r)
        / Σ_g |g|``, with ``r`` over all exemplars (before) and over exemplars whose
        best-overlapping region's class survives for them (after).
    """

    labels_before: int
    labels_after: int
    exemplars_removed: int
    exemplars: int
    coverage_before: float
    coverage_after: float

    @property
    def fraction_removed(self) -> float:
        return 1.0 - self.labels_after / max(self.labels_before, 1)

    @property
    def coverage_lost(self) -> float:
        return self.coverage_before - self.coverage_after


def pruning_report(images: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]) -> PruningReport:
    """:class:`PruningReport` from ``[(keep (R, K), overlap (G, R), gt_sizes (G,), gt_classes (G,)), ...]``."""
    before = after = removed = total = 0
    cov_b = cov_a = weight = 0.0
    for keep, overlap, sizes, classes in images:
        keep = np.asarray(keep, dtype=bool)
        before += keep.size
        after += int(keep.sum())
        removed += int((~keep.any(axis=1)).sum())
        total += keep.shape[0]
        if overlap.shape[0] == 0:
            continue
        ok = keep[:, np.asarray(classes) - 1].T  # (G, R): exemplar r may take region g's class
        cov_b += float((np.asarray(sizes) * overlap.max(axis=1)).sum())
        cov_a += float((np.asarray(sizes) * np.where(ok, overlap, 0.0).max(axis=1)).sum())
        weight += float(np.sum(sizes))
    w = max(weight, 1.0)
    return PruningReport(before, after, removed, total, cov_b / w, cov_a / w)


# ----------------------------------------------------------------------------------------------
# pixel-to-exemplar pruning (§6.3.2)


@dataclass(frozen=True)
class PixelPruningConfig:
    """Pixel-to-exemplar pruning settings (§6.3.2 values: purity 0.5, overlap 0.2).

    ``threshold`` (probability below which a pixel-to-exemplar label is pruned) is not given by
    the thesis; ours is deliberately low, since a wrongly pruned pixel label cannot be recovered.
    """

    min_purity: float = 0.5
    min_overlap: float = 0.2
    threshold: float = 0.1
    regularisation: float = 1.0


def pixel_pruning_exemplars(overlap: np.ndarray, purity: np.ndarray, *, min_purity: float = 0.5,
                            min_overlap: float = 0.2) -> np.ndarray:
    """``(G,)`` per ground-truth region, its maximal-overlap exemplar among those with purity
    ``≥ min_purity`` and overlap ``≥ min_overlap`` (-1 when none qualifies)."""
    ok = (np.asarray(purity) >= min_purity) & (np.asarray(overlap) >= min_overlap)
    masked = np.where(ok, overlap, -1.0)
    best = np.argmax(masked, axis=1) if masked.size else np.zeros(masked.shape[0], dtype=np.int64)
    return np.where(ok.any(axis=1), best, -1).astype(np.int64)


def pixel_pruning_training_set(features: np.ndarray, pixel_region: np.ndarray, chosen: np.ndarray,
                               gt_classes: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(x (n, D), y (n,), class (n,))``: one point per (pixel, chosen exemplar) (§6.3.2).

    ``features`` ``(N, M, D)`` pixel-to-exemplar features; ``pixel_region`` ``(N,)`` each pixel's
    ground-truth region index (-1: none); ``chosen`` from :func:`pixel_pruning_exemplars`. A point
    is positive when the pixel lies in the region its exemplar was chosen for; its class is that
    region's class.
    """
    feats = np.asarray(features, dtype=np.float64)
    region = np.asarray(pixel_region, dtype=np.int64)
    xs, ys, ks = [], [], []
    for g, m in enumerate(np.asarray(chosen)):
        if m < 0:
            continue
        xs.append(feats[:, m, :])
        ys.append((region == g).astype(np.int64))
        ks.append(np.full(region.size, int(gt_classes[g])))
    if not xs:
        d = feats.shape[2]
        return np.zeros((0, d)), np.zeros(0, np.int64), np.zeros(0, np.int64)
    return np.vstack(xs), np.concatenate(ys), np.concatenate(ks)


class PixelPruner:
    """Class-specific pixel-to-exemplar classifiers (§6.3.2): standardisation + logistic regression."""

    def __init__(self, num_classes: int, config: PixelPruningConfig = PixelPruningConfig()) -> None:
        self.num_classes = num_classes
        self.config = config

    def fit(self, x: np.ndarray, y: np.ndarray, classes: np.ndarray) -> PixelPruner:
        x, y, classes = np.asarray(x, float), np.asarray(y), np.asarray(classes)
        models, constants = [], np.zeros(self.num_classes)
        for k in range(1, self.num_classes + 1):
            use = classes == k
            yk = y[use]
            if yk.size == 0 or yk.min() == yk.max():
                # no data: keep every label of the class; one-sided data: its constant
                constants[k - 1] = 1.0 if yk.size == 0 else float(yk[0])
                models.append(None)
                continue
            models.append(make_pipeline(StandardScaler(), LogisticRegression(
                C=self.config.regularisation, max_iter=1000)).fit(x[use], yk))
        self.models_ = models
        self.constants_ = constants
        return self

    def predict_proba(self, features: np.ndarray) -> np.ndarray:
        """``(N, M, K)`` probability that pixel ``i`` belongs to exemplar ``m`` if ``m`` has class ``k``."""
        if not hasattr(self, "models_"):
            raise NotFittedError("PixelPruner is not fitted: call fit() first")
        f = np.asarray(features, dtype=np.float64)
        n, m, d = f.shape
        flat = f.reshape(n * m, d)
        out = np.empty((n * m, self.num_classes))
        for k, model in enumerate(self.models_):
            out[:, k] = self.constants_[k] if model is None else model.predict_proba(flat)[:, 1]
        return out.reshape(n, m, self.num_classes)

    def keep(self, features: np.ndarray) -> np.ndarray:
        """``(N, M, K)`` bool surviving pixel-to-exemplar labels."""
        return self.predict_proba(features) >= self.config.threshold
