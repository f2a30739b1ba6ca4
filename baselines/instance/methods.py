"""Chapter 6's registered methods (so far: stage 1 alone).

=================================  ========  ====================================================
name                               task      method
=================================  ========  ====================================================
``instance-exemplar-subselection`` instance  exemplar subselection (§6.1.1, Table 6.3): the UCM
                                             tree of the learned RGB-D boundary map, region
                                             features, the tree cut with class-cardinality
                                             potentials and the incomplete tree constraint,
                                             trained by BCFW with the Hamming loss on the
                                             coverage+purity targets of
                                             :mod:`~nyud.baselines.instance.exemplars`
=================================  ========  ====================================================

Classes are the ``inst20`` set (as chapter 5's global tree cut); a region's class is the
majority ``inst20`` class of its pixels. Region features (:data:`REGION_FEATURES`, ours — the
thesis's exemplar features are the Table 7.2 region features, not wired here): bias, log of the
region's share of the image, mean RGB (/255), mean boundary probability inside the region, and
with depth the mean and spread of the room height ``z``. Features are standardised on the
training split.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from nyud.annotations.vocab import class_names, map_labels
from nyud.baselines.features.boundaries import BoundaryClassifier, BoundaryClassifierConfig
from nyud.baselines.geometry.scene import GeometryConfig
from nyud.baselines.hierarchy.pipeline import fit_boundary_classifier, frame_arrays, split_arrays
from nyud.baselines.hierarchy.ucm import ucm_tree
from nyud.baselines.instance.exemplars import (
    exemplar_overlaps,
    subselection_targets,
    target_classes,
)
from nyud.baselines.instance.subselection import SubselectionInput, SubselectionModel
from nyud.baselines.interface import Baseline, FramePrediction, Sample, TrainingSet
from nyud.baselines.learning.bcfw import BCFWConfig, fit_bcfw
from nyud.errors import UserError
from nyud.metrics.cub import SegmentationTree
from nyud.regions import region_map

INST20 = class_names("inst20")
REGION_FEATURES = ("bias", "log_area", "r", "g", "b", "boundary", "height_mean", "height_std")


def region_features(tree: SegmentationTree, rgb: np.ndarray, prob: np.ndarray,
                    points: np.ndarray | None) -> np.ndarray:
    """``(R, len(REGION_FEATURES))`` per tree node (module docstring), summed over its leaves."""
    leaf = np.asarray(tree.leaf_map).ravel()
    r = tree.num_nodes
    cols = [np.ones(leaf.size), np.asarray(rgb, float).reshape(-1, 3) / 255.0, np.asarray(prob, float).ravel()[:, None]]
    if points is not None:
        z = np.asarray(points, float)[..., 2].ravel()
        ok = np.isfinite(z)
        cols += [ok.astype(float)[:, None], np.where(ok, z, 0.0)[:, None], np.where(ok, z * z, 0.0)[:, None]]
    else:
        cols += [np.zeros((leaf.size, 3))]
    per_pixel = np.column_stack([c if c.ndim == 2 else c[:, None] for c in cols])
    leaf_sum = np.zeros((r, per_pixel.shape[1]))
    np.add.at(leaf_sum, leaf, per_pixel)
    node_sum = np.asarray(tree.ancestor_matrix() @ leaf_sum)
    area = np.maximum(node_sum[:, 0], 1.0)
    nz = np.maximum(node_sum[:, 5], 1.0)
    zmean = node_sum[:, 6] / nz
    zstd = np.sqrt(np.maximum(node_sum[:, 7] / nz - zmean ** 2, 0.0))
    return np.column_stack([np.ones(r), np.log(area / leaf.size), node_sum[:, 1:4] / area[:, None],
                            node_sum[:, 4] / area, zmean, zstd])


def region_inst20(regions: np.ndarray, labels: np.ndarray, names) -> np.ndarray:
    """``(G + 1,)`` majority inst20 class of each ground-truth region (0: none)."""
    cls = map_labels(labels, list(names), to="inst20", unknown=0).astype(np.int64)
    g = int(regions.max()) if regions.size else 0
    counts = np.zeros((g + 1, len(INST20) + 1), np.int64)
    np.add.at(counts, (regions.ravel(), cls.ravel()), 1)
    counts[:, 0] = 0
    out = counts.argmax(axis=1)
    out[0] = 0
    return out


def cut_instances(tree: SegmentationTree, labels: np.ndarray) -> tuple[np.ndarray, dict[int, int]]:
    """``(regions (H, W) uint16, {id: class})`` of the selected nodes (an incomplete cut; 0 = none)."""
    sel = np.flatnonzero(np.asarray(labels) > 0)
    owner = np.zeros(tree.num_nodes, dtype=np.int64)  # leaf -> region id
    if sel.size:
        a = tree.ancestor_matrix()[sel].tocoo()
        owner[a.col] = a.row + 1
    classes = {k + 1: int(labels[n]) for k, n in enumerate(sel.tolist())}
    return owner[np.asarray(tree.leaf_map)].astype(np.uint16), classes


@dataclass(frozen=True)
class ExemplarConfig:
    """Flat settings of the chapter-6 methods (``--set KEY=VALUE``); lists are comma-separated."""

    boundary_rounds: int = 30
    boundary_leaves: int = 15
    boundary_pixels: int = 6000
    ucm_thresholds: str = "0.1,0.2,0.3,0.4,0.5,0.6,0.7,0.8,0.9"
    max_count: int = 5
    slack_weight: float = 10.0
    bcfw_passes: int = 20
    ilp_time_limit: float = 30.0
    #: train on the first N frames of the split only (0 = all; a reduced protocol must say so)
    max_train_frames: int = 0
    normal_window: int = 9
    seed: int = 0
    workers: int = 1
    scheduler: str = ""

    def thresholds(self) -> tuple[float, ...]:
        try:
            return tuple(float(v) for v in self.ucm_thresholds.split(",") if v.strip())
        except ValueError:
            raise UserError("expected comma-separated numbers", field="ucm_thresholds",
                            expected="e.g. 0.2,0.4", got=self.ucm_thresholds) from None


class ExemplarSubselection(Baseline):
    """``instance-exemplar-subselection`` (module docstring)."""

    name = "instance-exemplar-subselection"
    task = "instance"
    classes = "inst20"
    summary = "Exemplar subselection: incomplete tree cut with class cardinality, BCFW + Hamming (Table 6.3)"
    Config = ExemplarConfig

    def _geometry(self) -> GeometryConfig:
        return GeometryConfig(normal_window=self.config.normal_window, seed=self.config.seed)

    def _model(self) -> SubselectionModel:
        return SubselectionModel(len(INST20), len(REGION_FEATURES), self.config.max_count, complete=False)

    def _example(self, arrays) -> tuple[SegmentationTree, np.ndarray]:
        prob = self.boundary_.predict_map(arrays.cues)
        tree, _ = ucm_tree(prob, thresholds=self.config.thresholds())
        return tree, region_features(tree, arrays.rgb, prob, arrays.points)

    def fit(self, train: TrainingSet) -> None:
        cfg = self.config
        if cfg.max_train_frames > 0:
            train = dataclasses.replace(train, frame_ids=list(train.frame_ids)[: cfg.max_train_frames])
        arrays = split_arrays(train, cue_set="rgbd", geometry=self._geometry(), workers=cfg.workers,
                              scheduler=cfg.scheduler, annotated_only=True)
        if not arrays:
            raise UserError("no annotated frames to train on", field="train", expected=">= 1 annotated frame",
                            got=f"{len(train)} frames")
        self.boundary_ = fit_boundary_classifier(arrays, BoundaryClassifierConfig(
            rounds=cfg.boundary_rounds, max_leaf_nodes=cfg.boundary_leaves,
            pixels_per_frame=cfg.boundary_pixels, seed=cfg.seed))
        trees, feats, targets = [], [], []
        for a in arrays:
            ann = train.load(a.frame_id).annotation
            regions, _ = region_map(ann.labels, ann.instances)
            gt_cls = region_inst20(regions.astype(np.int64), ann.labels, train.names)
            tree, f = self._example(a)
            ov = exemplar_overlaps(tree, a.truth)
            sel = subselection_targets(tree.parent, ov)
            targets.append(target_classes(ov, gt_cls[ov.gt_ids], sel))
            trees.append(tree)
            feats.append(f)
        stacked = np.vstack(feats)
        self.mean_ = stacked.mean(axis=0)
        self.std_ = np.where(stacked.std(axis=0) > 1e-9, stacked.std(axis=0), 1.0)
        self.mean_[0], self.std_[0] = 0.0, 1.0  # keep the bias column
        xs = [SubselectionInput(t.parent, (f - self.mean_) / self.std_) for t, f in zip(trees, feats)]
        result = fit_bcfw(self._model(), xs, targets,
                          BCFWConfig(slack_weight=cfg.slack_weight, max_passes=cfg.bcfw_passes, seed=cfg.seed))
        self.w_ = result.w
        self.report_ = {"gap": float(result.gap), "passes": int(result.passes), "frames": len(arrays),
                        "targets_selected": int(sum(int((t > 0).sum()) for t in targets))}

    def predict(self, frame, *, camera, regions=None) -> FramePrediction:
        if not hasattr(self, "w_"):
            raise UserError("the model has not been trained", field="model", expected="fit() first", got="untrained")
        arrays = frame_arrays(Sample(frame, None), camera, cue_set="rgbd", geometry=self._geometry())
        tree, f = self._example(arrays)
        x = SubselectionInput(tree.parent, (f - self.mean_) / self.std_)
        from nyud.baselines.inference.cardinality_cut import solve_cardinality_cut

        result = solve_cardinality_cut(self._model().problem(x, self.w_), time_limit=self.config.ilp_time_limit)
        inst, classes = cut_instances(tree, result.labels)
        return FramePrediction(labels=inst, region_classes=classes,
                               info={"nodes": int(tree.num_nodes), "regions": len(classes),
                                     "status": result.status, "inference_seconds": result.seconds})

    def state(self) -> dict:
        return {"w": self.w_, "mean": self.mean_, "std": self.std_, "boundary": self.boundary_.model_,
                "report": dict(self.report_)}

    def set_state(self, state: dict) -> None:
        self.w_ = np.asarray(state["w"], np.float64)
        self.mean_ = np.asarray(state["mean"], np.float64)
        self.std_ = np.asarray(state["std"], np.float64)
        self.boundary_ = BoundaryClassifier(BoundaryClassifierConfig(rounds=self.config.boundary_rounds))
        self.boundary_.model_ = state["boundary"]
        self.report_ = dict(state.get("report", {}))
