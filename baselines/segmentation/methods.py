"""Chapter 5's registered methods: segmentation trees and the greedy final segmentation.

=================================  ========  ====================================================
name                               task      method
=================================  ========  ====================================================
``proposals-hoiem``                tree      greedy merge tree on RGB features only: the Hoiem et
                                             al. ICCV'07 method on RGB as nyud implements it
                                             (Table 5.2 "Hoiem et al."; not a reproduction of
                                             their code or their geometric context)
``proposals-greedy-tree-depth``    tree      greedy merge tree, depth-only features
``proposals-greedy-tree``          tree      greedy merge tree, RGB-D features (Table 5.2 "Tree
                                             from Greedy Tree Inference")
``proposals-ucm-rgbd``             tree      UCM tree (mean-boundary hierarchy) on nyud's learned
                                             RGB-D boundaries: the Gupta-style row of Table 5.2,
                                             ours, not Gupta et al.'s gPb/code
``proposals-biased-ucm-rgbd``      tree      the UCM tree biased towards the ground truth
                                             (section 5.4.2; an oracle: reads the test ground truth)
``proposals-gt-height1``           tree      height-1 tree of the ground-truth regions (oracle)
``instance-greedy-rgb``            instance  final greedy segmentation, RGB features (Fig. 5.3)
``instance-greedy-depth``          instance  final greedy segmentation, depth features (Fig. 5.3)
``instance-greedy-rgbd``           instance  final greedy segmentation, RGB-D features (Table 5.4
                                             "Greedy Tree Inference", Fig. 5.3, Table 6.5)
=================================  ========  ====================================================

Every learned method trains a boundary classifier on the training split's instance boundaries
(:mod:`nyud.baselines.features.boundaries`, on the cue set of its feature set); the greedy ones
then train the five stage classifiers (:mod:`nyud.baselines.hierarchy.greedy`). A tree method
and the instance method of the same feature set learn the same model; :meth:`GreedyBaseline.
from_trained` moves a trained state from one to the other (the demo trains once per feature set).

Trained state: arrays, numbers, the scikit-learn estimators themselves and nyud dataclasses;
the artifact stores it through the shared :mod:`nyud.baselines.serialization` (estimators as
skops bytes, loaded trusting only NumPy/SciPy/scikit-learn types), so loading runs no code.

UCM levels (``proposals-ucm-rgbd``, ``proposals-biased-ucm-rgbd``): chosen on the training split
(:func:`~nyud.baselines.hierarchy.ucm.thresholds_for_regions`), so the training frames have
``ucm_level_regions`` regions per level on average (default 100, 50, 25, 12, 6, 3: about 200
nodes a tree, the size of the thesis's Gupta et al. trees, 195.8 regions per image in Table
5.2); never on the test split. ``--set ucm_thresholds=...`` fixes them instead.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from nyud.baselines.features.boundaries import BoundaryClassifier, BoundaryClassifierConfig
from nyud.baselines.geometry.scene import GeometryConfig
from nyud.baselines.hierarchy.biased import biased_tree, ground_truth_tree
from nyud.baselines.hierarchy.greedy import GreedyConfig, GreedyMerger, tree_of_groups
from nyud.baselines.hierarchy.oversegment import OversegmentConfig
from nyud.baselines.hierarchy.trees import stages
from nyud.baselines.hierarchy.ucm import (
    mean_boundary_hierarchy,
    smoothed_boundary,
    thresholds_for_regions,
    ucm_level_altitudes,
    ucm_tree,
)
from nyud.baselines.interface import Baseline, FramePrediction, Sample, TrainingSet
from nyud.baselines.segmentation.pipeline import (
    annotated_boundary_maps,
    fit_boundary_classifier_streamed,
    frame_arrays,
    frame_inputs,
    greedy_training_frames,
)
from nyud.errors import UserError, ValidationError


def one_thread():
    """``threadpool_limits(1)`` with scikit-learn's OpenMP runtime loaded first: threadpoolctl only
    limits the libraries already loaded, so a first ``import sklearn.ensemble`` inside the block
    would leave histogram boosting on a thread per core."""
    import sklearn.ensemble  # noqa: F401 - loads the OpenMP runtime before the limit is set
    from threadpoolctl import threadpool_limits

    return threadpool_limits(1)


def single_threaded(method):
    """Run ``method`` with BLAS/OpenMP pools limited to one thread (:func:`one_thread`):
    scikit-learn's histogram boosting otherwise spins a thread per core, which costs 10-20x CPU
    time on a shared machine and gains nothing when frames run in parallel."""
    import functools

    @functools.wraps(method)
    def wrapper(*args, **kwargs):
        with one_thread():
            return method(*args, **kwargs)

    return wrapper


def _floats(text: str, field: str) -> tuple[float, ...]:
    try:
        return tuple(float(v) for v in str(text).split(",") if v.strip())
    except ValueError:
        raise UserError("expected comma-separated numbers", field=field, expected="e.g. 0.9,0.8", got=text) from None


def _ints(text: str, field: str) -> tuple[int, ...]:
    return tuple(int(v) for v in _floats(text, field))


@dataclass(frozen=True)
class SegmentationConfig:
    """Flat settings of the chapter-5 methods (``--set KEY=VALUE``); lists are comma-separated.

    Greedy defaults are the released ECCV'12 code's (``Params.m``): 30 rounds, [20, 20, 20, 10,
    10] tree nodes, minimum merge probabilities [0.9, 0.8, 0.7, 0.7, 0.7], 500,000 pairs.
    """

    boundary_rounds: int = 30
    boundary_leaves: int = 15
    boundary_pixels: int = 6000
    overseg_regions: int = 1500
    overseg_min_size: int = 20
    greedy_rounds: str = "30,30,30,30,30"
    greedy_nodes: str = "20,20,20,10,10"
    min_merge_prob: str = "0.9,0.8,0.7,0.7,0.7"
    max_pairs: int = 500_000
    learning_rate: float = 0.1
    #: tree methods: keep the initial superpixels as the tree's leaves (Table 5.2 starts at stage 1)
    include_superpixels: bool = False
    #: UCM levels: empty = chosen on the training split so the training frames have
    #: ``ucm_level_regions`` regions per level on average; else fixed thresholds
    ucm_thresholds: str = ""
    ucm_level_regions: str = "200,100,50,25,12,6,3"
    #: Gaussian sigma (pixels) on the boundary map before the UCM (hierarchy/ucm.py
    #: ``smoothed_boundary``); chosen on the training split (docs/segmentation-trees.md)
    ucm_smooth_sigma: float = 4.0
    #: base regions of the biased tree: the UCM cut at this threshold (negative: the finest level)
    biased_base_threshold: float = -1.0
    normal_window: int = 9
    seed: int = 0
    #: frame-parallel feature extraction on dask: local processes, or a scheduler address
    workers: int = 1
    scheduler: str = ""

    def geometry(self) -> GeometryConfig:
        return GeometryConfig(normal_window=self.normal_window, seed=self.seed)

    def boundary(self, cue_set: str) -> BoundaryClassifierConfig:
        return BoundaryClassifierConfig(cue_set=cue_set, rounds=self.boundary_rounds,
                                        max_leaf_nodes=self.boundary_leaves,
                                        pixels_per_frame=self.boundary_pixels, seed=self.seed)

    def oversegment(self) -> OversegmentConfig:
        return OversegmentConfig(regions=self.overseg_regions, min_size=self.overseg_min_size)

    def greedy(self, feature_set: str) -> GreedyConfig:
        return GreedyConfig(feature_set=feature_set, rounds=_ints(self.greedy_rounds, "greedy_rounds"),
                            nodes=_ints(self.greedy_nodes, "greedy_nodes"),
                            min_merge_prob=_floats(self.min_merge_prob, "min_merge_prob"),
                            max_pairs=self.max_pairs, learning_rate=self.learning_rate, seed=self.seed)


def _estimator(value, field: str):
    """A restored estimator: what :mod:`nyud.baselines.serialization` rebuilt (or an in-memory one)."""
    if not hasattr(value, "predict_proba"):
        raise ValidationError("the state holds no classifier here", field=field, expected="a scikit-learn "
                              "classifier", got=type(value).__name__)
    return value


def learn_ucm_thresholds(probs, config: SegmentationConfig) -> tuple[float, ...]:
    """The UCM levels of the training boundary maps ``probs`` (see the module docstring)."""
    if config.ucm_thresholds.strip():
        return tuple(sorted(_floats(config.ucm_thresholds, "ucm_thresholds")))
    regions = _floats(config.ucm_level_regions, "ucm_level_regions")
    return thresholds_for_regions([mean_boundary_hierarchy(smoothed_boundary(p, config.ucm_smooth_sigma))
                                   for p in probs], regions)


class SegmentationBaseline(Baseline):
    """Shared training of the boundary classifier (every chapter-5 method learns one)."""

    Config = SegmentationConfig
    cue_set: ClassVar[str] = "rgbd"
    #: oracle methods read the frame's ground truth at prediction time
    uses_ground_truth: ClassVar[bool] = False

    @single_threaded
    def fit(self, train: TrainingSet) -> None:
        # frame by frame: a benchmark-size split's cues and pixel arrays do not fit in memory
        cfg = self.config
        self.boundary_ = fit_boundary_classifier_streamed(train, cfg.boundary(self.cue_set), cue_set=self.cue_set,
                                                          geometry=cfg.geometry(), workers=cfg.workers,
                                                          scheduler=cfg.scheduler)
        self._fit_more(train)

    def _fit_more(self, train: TrainingSet) -> None:
        """Further training after the boundary classifier (greedy stages)."""

    def frame_input(self, sample: Sample, camera):
        cfg = self.config
        arrays = frame_arrays(sample, camera, cue_set=self.cue_set, geometry=cfg.geometry())
        return arrays, frame_inputs(arrays, self.boundary_, cfg.oversegment())

    def state(self) -> dict:
        return {"cue_set": self.cue_set, "boundary": self.boundary_.model_}

    def set_state(self, state: dict) -> None:
        if state["cue_set"] != self.cue_set:
            raise ValueError(f"state is for cue set {state['cue_set']!r}, not {self.cue_set!r}")
        self.boundary_ = BoundaryClassifier(self.config.boundary(self.cue_set))
        self.boundary_.model_ = _estimator(state["boundary"], "boundary")


def tree_prediction(tree, altitudes, info: dict | None = None, *, level_altitudes=None) -> FramePrediction:
    """A ``tree`` task prediction: leaf image (leaf + 1), parent and stage arrays."""
    stage = stages(altitudes, level_altitudes)
    return FramePrediction(labels=(tree.leaf_map + 1).astype(np.uint16),
                           tree={"parent": tree.parent.astype(np.int64), "stage": stage},
                           info={"nodes": int(tree.num_nodes), "leaves": int(tree.is_leaf.sum()), **(info or {})})


class GreedyBaseline(SegmentationBaseline):
    """Boundary classifier + the five-stage greedy merge model of one feature set."""

    state_version = 2  # estimators stored by nyud.baselines.serialization (was: raw skops bytes)

    def _fit_more(self, train: TrainingSet) -> None:
        cfg = self.config
        frames = greedy_training_frames(train, self.boundary_, cfg.oversegment(), cue_set=self.cue_set,
                                        feature_set=self.cue_set, geometry=cfg.geometry(), workers=cfg.workers,
                                        scheduler=cfg.scheduler)
        self.merger_ = GreedyMerger(cfg.greedy(self.cue_set)).fit(frames)

    def state(self) -> dict:
        out = super().state()
        out["stages"] = list(self.merger_.classifiers_)
        out["training_pairs"] = np.array(self.merger_.training_pairs_, dtype=np.int64)
        return out

    def set_state(self, state: dict) -> None:
        super().set_state(state)
        merger = GreedyMerger(self.config.greedy(self.cue_set))
        merger.classifiers_ = [_estimator(c, f"stages[{i}]") for i, c in enumerate(state["stages"])]
        merger.training_pairs_ = [int(v) for v in state["training_pairs"]]
        self.merger_ = merger

    @classmethod
    def from_trained(cls, other: GreedyBaseline) -> GreedyBaseline:
        """This method with ``other``'s trained model (same feature set and config)."""
        if other.cue_set != cls.cue_set:
            raise UserError("a trained model of another feature set", field="model", expected=cls.cue_set,
                            got=other.cue_set)
        model = cls(other.config)
        model.set_state(other.state())
        model.trained_on = other.trained_on
        return model


class GreedyTree(GreedyBaseline):
    task = "tree"

    @single_threaded
    def predict(self, frame, *, camera, regions=None) -> FramePrediction:
        _, inputs = self.frame_input(Sample(frame, None), camera)
        groups = self.merger_.groups(inputs)
        tree, alt = tree_of_groups(groups, inputs.leaves, include_leaves=self.config.include_superpixels)
        return tree_prediction(tree, alt, {"regions_per_stage": [int(g.max()) + 1 for g in groups]})


class GreedySegmentation(GreedyBaseline):
    task = "instance"

    @single_threaded
    def predict(self, frame, *, camera, regions=None) -> FramePrediction:
        _, inputs = self.frame_input(Sample(frame, None), camera)
        groups = self.merger_.groups(inputs)
        return FramePrediction(labels=(groups[-1][inputs.leaves] + 1).astype(np.uint16),
                               info={"regions_per_stage": [int(g.max()) + 1 for g in groups]})


class HoiemRGBTree(GreedyTree):
    name = "proposals-hoiem"
    summary = "greedy merge tree on RGB-only features (the Hoiem et al. ICCV'07 method on RGB, nyud's version)"
    cue_set = "rgb"


class GreedyDepthTree(GreedyTree):
    name = "proposals-greedy-tree-depth"
    summary = "greedy merge tree on depth-only Table 5.1 features"
    cue_set = "depth"


class GreedyRGBDTree(GreedyTree):
    name = "proposals-greedy-tree"
    summary = "greedy merge tree on RGB-D Table 5.1 features (thesis section 5.2)"
    cue_set = "rgbd"


class GreedyRGB(GreedySegmentation):
    name = "instance-greedy-rgb"
    summary = "final greedy segmentation, RGB-only features (Figure 5.3)"
    cue_set = "rgb"


class GreedyDepth(GreedySegmentation):
    name = "instance-greedy-depth"
    summary = "final greedy segmentation, depth-only features (Figure 5.3)"
    cue_set = "depth"


class GreedyRGBD(GreedySegmentation):
    name = "instance-greedy-rgbd"
    summary = "final greedy segmentation, RGB-D features (Table 5.4 'Greedy Tree Inference', Figure 5.3)"
    cue_set = "rgbd"


class UCMLevelsBaseline(SegmentationBaseline):
    """Boundary classifier + UCM levels chosen on the training split (module docstring)."""

    state_version = 3  # 3: levels of the smoothed map (ucm_smooth_sigma); 2: estimators via serialization

    def _fit_more(self, train: TrainingSet) -> None:
        cfg = self.config
        probs = annotated_boundary_maps(train, self.boundary_, cue_set=self.cue_set, geometry=cfg.geometry(),
                                        workers=cfg.workers, scheduler=cfg.scheduler)
        self.ucm_thresholds_ = learn_ucm_thresholds(probs, cfg)

    def state(self) -> dict:
        return {**super().state(), "ucm_thresholds": np.asarray(self.ucm_thresholds_, np.float64)}

    def set_state(self, state: dict) -> None:
        super().set_state(state)
        thresholds = np.asarray(state["ucm_thresholds"], np.float64).ravel()
        if thresholds.size == 0 or np.any(np.diff(thresholds) <= 0):
            raise ValidationError("UCM thresholds must be increasing", field="ucm_thresholds",
                                  expected="increasing floats", got=thresholds.tolist())
        self.ucm_thresholds_ = tuple(float(t) for t in thresholds)


class UCMTree(UCMLevelsBaseline):
    name = "proposals-ucm-rgbd"
    task = "tree"
    summary = "UCM tree (higra mean-boundary hierarchy) on nyud's learned RGB-D boundaries (Gupta-style, ours)"
    cue_set = "rgbd"

    @single_threaded
    def predict(self, frame, *, camera, regions=None) -> FramePrediction:
        arrays = frame_arrays(Sample(frame, None), camera, cue_set=self.cue_set, geometry=self.config.geometry())
        return ucm_prediction(self.boundary_.predict_map(arrays.cues), self.ucm_thresholds_,
                              smooth_sigma=self.config.ucm_smooth_sigma)


def ucm_prediction(prob: np.ndarray, thresholds, *, smooth_sigma: float, hierarchy=None) -> FramePrediction:
    """The ``proposals-ucm-rgbd`` prediction of a boundary map (``hierarchy``: that of the map
    smoothed by ``smooth_sigma``, if already made)."""
    tree, alt = ucm_tree(smoothed_boundary(prob, smooth_sigma), thresholds=thresholds, hierarchy=hierarchy)
    return tree_prediction(tree, alt, {"ucm_thresholds": [float(t) for t in thresholds]},
                           level_altitudes=ucm_level_altitudes(thresholds))


def biased_prediction(prob: np.ndarray, regions: np.ndarray, thresholds, config: SegmentationConfig, *,
                      hierarchy=None) -> FramePrediction:
    """The ``proposals-biased-ucm-rgbd`` prediction: the biased tree towards ``regions``."""
    base = config.biased_base_threshold if config.biased_base_threshold >= 0 else min(thresholds)
    prob = smoothed_boundary(prob, config.ucm_smooth_sigma)  # the map the UCM levels were set on
    tree, alt = biased_tree(prob, regions, base_threshold=base, thresholds=thresholds,
                            coarse_thresholds=thresholds, hierarchy=hierarchy or mean_boundary_hierarchy(prob))
    return tree_prediction(tree, alt)


class BiasedUCMTree(UCMLevelsBaseline):
    name = "proposals-biased-ucm-rgbd"
    task = "tree"
    summary = "UCM tree biased towards the ground truth (section 5.4.2; oracle, reads the ground truth)"
    cue_set = "rgbd"
    uses_ground_truth = True

    def predict(self, frame, *, camera, regions=None) -> FramePrediction:
        if regions is None:
            raise UserError(f"{self.name} needs the ground-truth region map", frame=frame.frame_id,
                            field="regions", expected="(H, W) region map", got=None)
        return self._predict_biased(frame, camera, regions)

    @single_threaded
    def _predict_biased(self, frame, camera, regions) -> FramePrediction:
        arrays = frame_arrays(Sample(frame, None), camera, cue_set=self.cue_set, geometry=self.config.geometry())
        return biased_prediction(self.boundary_.predict_map(arrays.cues), regions, self.ucm_thresholds_,
                                 self.config)


class GroundTruthTree(Baseline):
    """Height-1 tree of the ground-truth regions (used by section 5.9.4's SEG + GT trees)."""

    name = "proposals-gt-height1"
    task = "tree"
    summary = "height-1 tree of the ground-truth regions under one root (oracle)"
    Config = SegmentationConfig
    uses_ground_truth = True

    def fit(self, train: TrainingSet) -> None:
        self.trained_on = train.info

    def predict(self, frame, *, camera, regions=None) -> FramePrediction:
        if regions is None:
            raise UserError(f"{self.name} needs the ground-truth region map", frame=frame.frame_id,
                            field="regions", expected="(H, W) region map", got=None)
        tree, alt = ground_truth_tree(regions)
        return tree_prediction(tree, alt)

    def state(self) -> dict:
        return {}

    def set_state(self, state: dict) -> None:
        pass


#: the chapter-5 methods of each feature set: (tree method, final segmentation method)
GREEDY_METHODS: dict[str, tuple[type, type]] = {
    "rgb": (HoiemRGBTree, GreedyRGB),
    "depth": (GreedyDepthTree, GreedyDepth),
    "rgbd": (GreedyRGBDTree, GreedyRGBD),
}


def trained_methods(feature_set: str, boundary: BoundaryClassifier, merger: GreedyMerger,
                    config: SegmentationConfig, trained_on, *,
                    ucm_thresholds: tuple[float, ...] | None = None) -> dict[str, Baseline]:
    """The registered methods one training of ``feature_set`` gives (name -> trained model).

    The greedy tree and final segmentation of the feature set; for ``rgbd`` with
    ``ucm_thresholds`` also the UCM, biased and height-1 ground-truth trees (same boundary
    classifier). Used by the demo and the experiments, which train once for all of them.
    """
    state = {"cue_set": feature_set, "boundary": boundary.model_, "stages": list(merger.classifiers_),
             "training_pairs": list(merger.training_pairs_)}
    classes: list[tuple[type, dict]] = [(cls, {}) for cls in GREEDY_METHODS[feature_set]]
    if feature_set == "rgbd" and ucm_thresholds is not None:
        classes += [(UCMTree, {"ucm_thresholds": ucm_thresholds}), (BiasedUCMTree, {"ucm_thresholds": ucm_thresholds})]
    out: dict[str, Baseline] = {}
    for cls, extra in classes:
        model = cls(config)
        model.set_state({**state, **extra})
        model.trained_on = trained_on
        out[model.name] = model
    if feature_set == "rgbd" and ucm_thresholds is not None:
        gt = GroundTruthTree(config)
        gt.trained_on = trained_on
        out[gt.name] = gt
    return out
