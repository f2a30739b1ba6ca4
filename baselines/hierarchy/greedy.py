"""The greedy merge tree (thesis section 5.2): staged region merging with learned boundary scores.

Starting from the initial oversegmentation, each of ``stages`` stages

1. scores every adjacent region pair with its own boosted decision-tree classifier on the
   Table 5.1 features (:mod:`nyud.baselines.features.region_pairs`) of the current regions;
2. merges pairs in order of decreasing merge confidence with
   :func:`~nyud.baselines.hierarchy.merge.greedy_merge` (a merged region's boundary to a
   neighbour keeps the *maximum* of its pieces' strengths, section 5.2.2, without re-scoring
   inside the stage), until no boundary with merge probability at least ``min_merge_prob[s]``
   remains.

What is modelled: the classifiers predict ``P(y_i != y_j | x_ij)``, the probability of a
boundary between regions ``i`` and ``j`` (section 5.2.2); a pair is merged while
``1 - P(y_i != y_j | x_ij) >= min_merge_prob[s]``, i.e. ``P(boundary) <= 1 - min_merge_prob[s]``.

Stages: nyud trains **five** classifiers (one per merging stage, the first one on the initial
superpixels), the reading of the released ECCV'12 code's ``numStages = 5`` with five-element
``numIters``/``numNodes``/``minProbs``; the "initial superpixels and then 5 iterative stages" of
section 5.2.2 would be six. Defaults are the released code's (``Params.m``; thesis-notes.md):
30 boosting rounds per stage, ``numNodes = [20, 20, 20, 10, 10]`` leaves per tree,
``minProbs = [0.9, 0.8, 0.7, 0.7, 0.7]`` and at most 500,000 training pairs per stage (the
thesis text says 0.8, Figure 5.1's caption 0.5). Boosting is scikit-learn's
``HistGradientBoostingClassifier`` (logistic loss, scikit-learn's default shrinkage 0.1), with
``numNodes`` read as the maximum number of leaves per tree.

Training (section 5.2.2): stage ``s`` is trained on the pairs of regions that stage ``s - 1``
produced on the training frames. A region's ground-truth instance is the labelled region
covering most of it; pairs where either region is mostly unlabelled are not used.

The tree: the levels (initial regions, then each stage's regions) stacked with
:func:`~nyud.baselines.hierarchy.trees.tree_from_levels`; node altitude = the stage that made it.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from nyud.baselines.features.boundaries import require_fitted
from nyud.baselines.features.region_pairs import LeafSums, PixelData, feature_columns
from nyud.baselines.hierarchy.adjacency import relabel_sequential
from nyud.baselines.hierarchy.merge import greedy_merge
from nyud.baselines.hierarchy.trees import tree_from_levels
from nyud.errors import ValidationError
from nyud.metrics.cub import SegmentationTree

#: ``score(stage, group) -> (edges (E, 2), P(boundary) (E,))`` for the current regions, given as
#: ``group`` ``(L,)``: the region (``0..R-1``) of each leaf
PairScorer = Callable[[int, np.ndarray], tuple[np.ndarray, np.ndarray]]


def staged_groups(n_leaves: int, score: PairScorer, thresholds: Sequence[float]) -> list[np.ndarray]:
    """Levels of the staged greedy merge as leaf groupings: ``[identity, after stage 1, ...]``.

    ``score`` is injected (a trained classifier, or a test oracle); stage ``s`` merges with
    :func:`greedy_merge` (max linkage) while the boundary strength is ``<= thresholds[s]``. Each
    level is ``(L,)``: the region of each leaf, numbered ``0..R-1`` in order of the smallest leaf.
    """
    group = np.arange(n_leaves, dtype=np.int64)
    levels = [group]
    for s, threshold in enumerate(thresholds):
        edges, strength = score(s, group)
        history = greedy_merge(int(group.max()) + 1, edges, strength, threshold=threshold, linkage="max")
        group, _ = relabel_sequential(history.labels()[group])
        levels.append(group)
    return levels


def staged_merge(leaves: np.ndarray, score: PairScorer, thresholds: Sequence[float]) -> list[np.ndarray]:
    """:func:`staged_groups` as pixel label maps: ``[leaves, after stage 1, ..., after stage S]``."""
    leaves, n = relabel_sequential(leaves)
    return [g[leaves] for g in staged_groups(n, score, thresholds)]


@dataclass(frozen=True)
class GreedyConfig:
    """Greedy merge tree settings (defaults: the released ECCV'12 code, see the module docstring)."""

    feature_set: str = "rgbd"
    rounds: tuple[int, ...] = (30, 30, 30, 30, 30)
    nodes: tuple[int, ...] = (20, 20, 20, 10, 10)
    min_merge_prob: tuple[float, ...] = (0.9, 0.8, 0.7, 0.7, 0.7)
    max_pairs: int = 500_000
    #: shrinkage: scikit-learn's default (the released code's own boosting is not reproduced)
    learning_rate: float = 0.1
    #: a region counts as labelled when this share of it is labelled ground truth
    min_labelled: float = 0.5
    seed: int = 0

    @property
    def n_stages(self) -> int:
        return len(self.min_merge_prob)

    def validate(self) -> None:
        if not (len(self.rounds) == len(self.nodes) == len(self.min_merge_prob)):
            raise ValidationError("one value per stage", field="rounds/nodes/min_merge_prob",
                                  expected="equal lengths", got=(len(self.rounds), len(self.nodes),
                                                                 len(self.min_merge_prob)))


@dataclass
class GreedyFrame:
    """One frame's inputs: pixel data (with the feature set's boundary map) and its initial regions.

    The Table 5.1 sums of the leaves are made once per feature set (:meth:`sums`) and shared by
    every stage (and by training and prediction of the same frame).
    """

    data: PixelData
    leaves: np.ndarray
    #: ground-truth region map (0 = unlabelled), training only
    truth: np.ndarray | None = None
    _sums: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        self.leaves, _ = relabel_sequential(self.leaves)

    @property
    def n_leaves(self) -> int:
        return int(self.leaves.max()) + 1

    def sums(self, feature_set: str) -> LeafSums:
        """The leaves' :class:`~nyud.baselines.features.region_pairs.LeafSums` (cached)."""
        if feature_set not in self._sums:
            self._sums[feature_set] = LeafSums.from_pixels(self.leaves, self.data, feature_set=feature_set)
        return self._sums[feature_set]

    def truth_histogram(self) -> tuple[np.ndarray, np.ndarray]:
        """``(hist (L, K), ids (K,))``: pixels of each ground-truth region id in each leaf (cached)."""
        if "truth" not in self._sums:
            self._sums["truth"] = _label_histogram(self.leaves, self.truth)
        return self._sums["truth"]

    def for_training(self, feature_set: str) -> GreedyTrainingFrame:
        """What :meth:`GreedyMerger.fit` reads of this frame, without its pixels."""
        if self.truth is None:
            raise ValidationError("greedy training needs frames with ground truth", field="truth",
                                  expected="a region map per frame", got=None)
        hist, ids = self.truth_histogram()
        return GreedyTrainingFrame(self.n_leaves, self.sums(feature_set), hist, ids)


@dataclass(frozen=True)
class GreedyTrainingFrame:
    """One training frame as greedy training reads it: the leaves' Table 5.1 sums and the
    ground-truth histogram of the leaves, a few MB instead of the frame's pixel arrays (so a
    benchmark-size training split fits in memory; :meth:`GreedyFrame.for_training`)."""

    n_leaves: int
    leaf_sums: LeafSums
    truth_hist: np.ndarray
    truth_ids: np.ndarray

    def sums(self, feature_set: str) -> LeafSums:
        if feature_set != self.leaf_sums.feature_set:
            raise ValidationError("training frame summed for another feature set", field="feature_set",
                                  expected=self.leaf_sums.feature_set, got=feature_set)
        return self.leaf_sums

    def truth_histogram(self) -> tuple[np.ndarray, np.ndarray]:
        return self.truth_hist, self.truth_ids


def _label_histogram(labels: np.ndarray, truth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    labels = np.asarray(labels, np.int64).ravel()
    truth = np.asarray(truth, np.int64).ravel()
    n = int(labels.max()) + 1
    ids, t = np.unique(truth, return_inverse=True)
    k = ids.size
    return np.bincount(labels * k + t, minlength=n * k).reshape(n, k), ids


def region_truth_labels(labels: np.ndarray, truth: np.ndarray, *, min_labelled: float = 0.5) -> np.ndarray:
    """Each region's majority labelled ground-truth region, 0 when under ``min_labelled`` is labelled."""
    return _majority_truth(*_label_histogram(labels, truth), min_labelled=min_labelled)


def _majority_truth(hist: np.ndarray, ids: np.ndarray, *, min_labelled: float) -> np.ndarray:
    """:func:`region_truth_labels` from the ``(R, K)`` histogram of ground-truth ids ``ids``."""
    n = hist.shape[0]
    size = hist.sum(axis=1)
    labelled = hist[:, ids != 0]
    lab_ids = ids[ids != 0]
    if lab_ids.size == 0:
        return np.zeros(n, np.int64)
    best = lab_ids[labelled.argmax(axis=1)]
    ok = labelled.sum(axis=1) >= min_labelled * np.maximum(size, 1)
    return np.where(ok, best, 0)


@dataclass
class GreedyMerger:
    """The five-stage greedy merge model (scikit-learn conventions: ``fit`` returns self).

    Learned: ``classifiers_`` (one ``HistGradientBoostingClassifier`` per stage) and
    ``training_pairs_`` (pairs used per stage).
    """

    config: GreedyConfig = field(default_factory=GreedyConfig)

    def __post_init__(self) -> None:
        self.config.validate()

    # -- scoring ---------------------------------------------------------------------------------
    def _features(self, frame: GreedyFrame, group: np.ndarray):
        return frame.sums(self.config.feature_set).features(group)

    def scorer(self, frame: GreedyFrame) -> PairScorer:
        """The trained classifiers as a :data:`PairScorer` on ``frame``."""
        require_fitted(self, "classifiers_")

        def score(stage: int, group: np.ndarray):
            adj, x = self._features(frame, group)
            if adj.n_edges == 0:
                return adj.edges, np.zeros(0)
            return adj.edges, self.classifiers_[stage].predict_proba(x)[:, 1]

        return score

    @property
    def thresholds(self) -> list[float]:
        """Boundary-strength thresholds of the stages: ``1 - min_merge_prob``."""
        return [1.0 - p for p in self.config.min_merge_prob]

    # -- training --------------------------------------------------------------------------------
    def fit(self, frames: Sequence[GreedyFrame | GreedyTrainingFrame]) -> GreedyMerger:
        from sklearn.ensemble import HistGradientBoostingClassifier

        cfg = self.config
        rng = np.random.default_rng(cfg.seed)
        if not frames:
            raise ValidationError("greedy training needs frames with ground truth", field="truth",
                                  expected="a region map per frame", got=None)
        frames = [f.for_training(cfg.feature_set) if isinstance(f, GreedyFrame) else f for f in frames]
        current = [np.arange(f.n_leaves, dtype=np.int64) for f in frames]
        self.classifiers_: list = []
        self.training_pairs_: list[int] = []
        n_features = feature_columns(cfg.feature_set).size
        for s in range(cfg.n_stages):
            xs, ys, cache = [], [], []
            for frame, group in zip(frames, current):
                adj, x = self._features(frame, group)
                cache.append((adj, x))
                hist, ids = frame.truth_histogram()
                gt = _majority_truth(_group_rows(group, adj.n_regions, hist), ids, min_labelled=cfg.min_labelled)
                a, b = gt[adj.edges[:, 0]], gt[adj.edges[:, 1]]
                keep = (a > 0) & (b > 0)
                xs.append(x[keep])
                ys.append((a[keep] != b[keep]).astype(np.int64))
            x = np.vstack(xs) if xs else np.zeros((0, n_features))
            y = np.concatenate(ys) if ys else np.zeros(0, np.int64)
            if len(y) > cfg.max_pairs:
                take = np.sort(rng.choice(len(y), cfg.max_pairs, replace=False))
                x, y = x[take], y[take]
            self.training_pairs_.append(int(len(y)))
            if np.unique(y).size < 2:
                clf = ConstantProbability(float(y.mean()) if len(y) else 1.0)
            else:
                clf = HistGradientBoostingClassifier(max_iter=cfg.rounds[s], max_leaf_nodes=cfg.nodes[s],
                                                     learning_rate=cfg.learning_rate, early_stopping=False,
                                                     random_state=cfg.seed).fit(x, y)
            self.classifiers_.append(clf)
            # the next stage trains on the regions this stage produces
            nxt = []
            for (adj, xf), group in zip(cache, current):
                p = clf.predict_proba(xf)[:, 1] if adj.n_edges else np.zeros(0)
                history = greedy_merge(adj.n_regions, adj.edges, p, threshold=self.thresholds[s], linkage="max")
                nxt.append(relabel_sequential(history.labels()[group])[0])
            current = nxt
        return self

    # -- inference -------------------------------------------------------------------------------
    def groups(self, frame: GreedyFrame) -> list[np.ndarray]:
        """The levels as leaf groupings (:func:`staged_groups`): ``(L,)`` region of each leaf."""
        return staged_groups(frame.n_leaves, self.scorer(frame), self.thresholds)

    def levels(self, frame: GreedyFrame) -> list[np.ndarray]:
        """``[initial regions, after stage 1, ..., after stage 5]`` of one frame (pixel label maps)."""
        return [g[frame.leaves] for g in self.groups(frame)]

    def tree(self, frame: GreedyFrame, *, include_leaves: bool = True) -> tuple[SegmentationTree, np.ndarray]:
        """The greedy merge tree ``(tree, altitudes)``; altitude = merge stage (0 = leaves).

        ``include_leaves=False`` starts the tree at stage 1's regions (Table 5.2's proposal
        tree; stage numbers keep their meaning, shifted so the new leaves are 0).
        """
        return tree_of_groups(self.groups(frame), frame.leaves, include_leaves=include_leaves)


def tree_of_groups(groups: Sequence[np.ndarray], leaves: np.ndarray, *,
                   include_leaves: bool = True) -> tuple[SegmentationTree, np.ndarray]:
    """The greedy tree of the levels ``groups`` (leaf groupings) of the leaf map ``leaves``.

    Built on the leaves (a few thousand) and mapped to the pixels once; altitude = merge stage.
    ``include_leaves=False`` drops the initial regions (the tree starts at stage 1).
    """
    use = list(groups) if include_leaves else list(groups)[1:]
    tree, alt = tree_from_levels(use, list(range(len(use))))
    return SegmentationTree(tree.leaf_map[leaves], tree.parent), alt


def _group_rows(group: np.ndarray, n: int, rows: np.ndarray) -> np.ndarray:
    """Sum of ``rows`` (``(L, K)``) per region of ``group``."""
    out = np.zeros((n, rows.shape[1]), rows.dtype)
    np.add.at(out, group, rows)
    return out


@dataclass(frozen=True)
class ConstantProbability:
    """A stage with one training class: a constant ``P(boundary)`` (a dataclass, so a model's
    state stores it as a number through :mod:`nyud.baselines.serialization`)."""

    p: float

    def predict_proba(self, x: np.ndarray) -> np.ndarray:
        return np.tile([1.0 - self.p, self.p], (len(x), 1))
