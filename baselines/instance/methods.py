"""Chapter 6's registered methods: stage 1, the two-stage model and the joint model.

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
``instance-exemplar-two-stage``    instance  stage 1, then SLIC superpixels assigned to the
                                             selected exemplars by the stage-2 CRF (§6.1.2,
                                             Table 6.5 "Two-Stage"), trained on the eq. 6.8
                                             exemplars of the training trees
``instance-exemplar-joint-uap``    instance  joint model (eq. 6.9) over SLIC superpixels, every
                                             tree node an exemplar, weights of the two stages
                                             (piecewise, §6.4), exemplar-label pruning (§6.3.1),
                                             MPLP (Appendix A) (Table 6.5 "Joint (U+A+P)")
``instance-exemplar-joint-ua``     instance  the same without the pairwise term ("Joint (U+A)")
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


# ----------------------------------------------------------------------------------------------
# the two-stage model: subselection, then superpixel assignment (§6.1, Table 6.5 "Two-Stage")


def slic_superpixels(rgb: np.ndarray, segments: int, compactness: float, seed: int = 0) -> np.ndarray:
    """``(H, W)`` SLIC superpixels (scikit-image), relabelled 0..N-1."""
    from skimage.segmentation import slic

    sp = slic(np.asarray(rgb), n_segments=segments, compactness=compactness, start_label=0,
              channel_axis=-1)
    return np.unique(sp, return_inverse=True)[1].reshape(sp.shape).astype(np.int64)


def node_masks(tree: SegmentationTree, nodes: np.ndarray) -> np.ndarray:
    """``(len(nodes), H, W)`` bool pixel masks of tree nodes."""
    a = tree.ancestor_matrix()[np.asarray(nodes, dtype=np.int64)].toarray().astype(bool)  # (S, R)
    return a[:, np.asarray(tree.leaf_map)]


def superpixel_majority(sp: np.ndarray, values: np.ndarray) -> np.ndarray:
    """``(N,)`` the most frequent value ``≥ 0`` of each superpixel (-1 when it has none)."""
    flat, v = sp.ravel(), np.asarray(values).ravel()
    ok = v >= 0
    n = int(sp.max()) + 1
    if not ok.any():
        return np.full(n, -1)
    counts = np.zeros((n, int(v[ok].max()) + 1), dtype=np.int64)
    np.add.at(counts, (flat[ok], v[ok]), 1)
    return np.where(counts.sum(axis=1) > 0, counts.argmax(axis=1), -1)


@dataclass(frozen=True)
class TwoStageConfig(ExemplarConfig):
    """:class:`ExemplarConfig` plus the superpixel-assignment settings (§6.1.2, §6.5.2: SLIC with
    about 2,000 superpixels). ``tau`` is eq. 6.8's purity weight (not chosen on validation data)."""

    slic_segments: int = 2000
    slic_compactness: float = 10.0
    tau: float = 1.0
    assignment_slack_weight: float = 10.0
    assignment_passes: int = 10


class ExemplarTwoStage(ExemplarSubselection):
    """``instance-exemplar-two-stage``: stage 1 (:class:`ExemplarSubselection`), then the stage-2
    superpixel assignment CRF (:class:`~nyud.baselines.instance.assignment.AssignmentModel`)
    trained on the eq. 6.8 exemplars of the training trees (Table 6.5 "Two-Stage")."""

    name = "instance-exemplar-two-stage"
    summary = "Two-stage exemplar model: subselection, then SLIC superpixel assignment CRF (Table 6.5)"
    Config = TwoStageConfig

    def _sites(self, arrays, tree: SegmentationTree, nodes: np.ndarray, classes: np.ndarray):
        from nyud.baselines.instance.assignment import (
            AssignmentInput,
            assignment_features,
            transition_features,
        )

        cfg = self.config
        sp = slic_superpixels(arrays.rgb, cfg.slic_segments, cfg.slic_compactness, cfg.seed)
        prob = self.boundary_.predict_map(arrays.cues)
        feats = assignment_features(sp, node_masks(tree, nodes), arrays.rgb, arrays.points)
        edges, g = transition_features(sp, arrays.rgb, prob, arrays.points)
        return sp, AssignmentInput(feats, np.asarray(classes, np.int64), edges, g)

    def _assignment_model(self):
        from nyud.baselines.instance.assignment import AssignmentModel

        return AssignmentModel(num_classes=len(INST20))

    def fit(self, train: TrainingSet) -> None:
        from nyud.baselines.instance.assignment import AssignmentInput
        from nyud.baselines.instance.exemplars import (
            pixel_assignment_selection,
            pixel_assignment_targets,
        )

        super().fit(train)
        cfg = self.config
        if cfg.max_train_frames > 0:
            train = dataclasses.replace(train, frame_ids=list(train.frame_ids)[: cfg.max_train_frames])
        xs, ys = [], []
        for fid in train.frame_ids:
            sample = train.load(fid)
            if sample.annotation is None:
                continue
            arrays = frame_arrays(sample, train.camera, cue_set="rgbd", geometry=self._geometry())
            regions, _ = region_map(sample.annotation.labels, sample.annotation.instances)
            gt_cls = region_inst20(regions.astype(np.int64), sample.annotation.labels, train.names)
            tree, _ = self._example(arrays)
            ov = exemplar_overlaps(tree, arrays.truth)
            keep = gt_cls[ov.gt_ids] > 0
            if not keep.any():
                continue
            chosen = pixel_assignment_selection(ov, tau=cfg.tau)
            nodes, label_of_gt = np.unique(chosen[keep], return_inverse=True)
            node_cls = np.zeros(nodes.size, np.int64)
            node_cls[label_of_gt] = gt_cls[ov.gt_ids][keep]
            sel = np.full(chosen.size, -1)
            sel[keep] = label_of_gt
            y_pix = pixel_assignment_targets(arrays.truth, ov, sel)
            sp, x = self._sites(arrays, tree, nodes, node_cls)
            y = superpixel_majority(sp, y_pix)
            use = np.flatnonzero(y >= 0)  # train on the superpixels with a target (§6.1.2)
            index = np.full(y.size, -1)
            index[use] = np.arange(use.size)
            e_ok = (index[x.edges[:, 0]] >= 0) & (index[x.edges[:, 1]] >= 0)
            xs.append(AssignmentInput(x.features[use], x.exemplar_classes, index[x.edges[e_ok]],
                                      x.pair_features[e_ok]))
            ys.append(y[use])
        if not xs:
            raise UserError("no training frame has classed ground-truth regions", field="train",
                            expected=">= 1 frame with inst20 regions", got=0)
        result = fit_bcfw(self._assignment_model(), xs, ys, BCFWConfig(
            slack_weight=cfg.assignment_slack_weight, max_passes=cfg.assignment_passes, seed=cfg.seed))
        self.w_assign_ = result.w
        self.report_ = {**self.report_, "assignment_gap": float(result.gap),
                        "assignment_inexact_oracles": int(result.inexact_oracles)}

    def predict(self, frame, *, camera, regions=None) -> FramePrediction:
        if not hasattr(self, "w_assign_"):
            raise UserError("the model has not been trained", field="model", expected="fit() first", got="untrained")
        from nyud.baselines.inference.cardinality_cut import solve_cardinality_cut

        arrays = frame_arrays(Sample(frame, None), camera, cue_set="rgbd", geometry=self._geometry())
        tree, f = self._example(arrays)
        x = SubselectionInput(tree.parent, (f - self.mean_) / self.std_)
        cut = solve_cardinality_cut(self._model().problem(x, self.w_), time_limit=self.config.ilp_time_limit)
        nodes = np.flatnonzero(cut.labels > 0)
        if nodes.size == 0:
            return FramePrediction(labels=np.zeros(frame.rgb.shape[:2], np.uint16), region_classes={},
                                   info={"nodes": int(tree.num_nodes), "regions": 0})
        sp, xa = self._sites(arrays, tree, nodes, cut.labels[nodes])
        y = self._assignment_model().predict(xa, self.w_assign_)
        used = np.unique(y)
        region_of = np.zeros(nodes.size, np.int64)
        region_of[used] = np.arange(1, used.size + 1)
        inst = region_of[y][sp].astype(np.uint16)
        classes = {int(region_of[u]): int(cut.labels[nodes[u]]) for u in used}
        return FramePrediction(labels=inst, region_classes=classes,
                               info={"nodes": int(tree.num_nodes), "regions": len(classes),
                                     "superpixels": int(sp.max()) + 1, "status": cut.status})

    def state(self) -> dict:
        return {**super().state(), "w_assign": self.w_assign_}

    def set_state(self, state: dict) -> None:
        super().set_state(state)
        self.w_assign_ = np.asarray(state["w_assign"], np.float64)


# ----------------------------------------------------------------------------------------------
# the joint model (§6.2–6.4, Table 6.5 "Joint (U+A)" and "Joint (U+A+P)")


@dataclass(frozen=True)
class JointConfig(TwoStageConfig):
    """:class:`TwoStageConfig` plus joint inference settings. ``prune`` trains the §6.3.1
    exemplar-label pruner on the training trees' regions and uses it (pixel-to-exemplar pruning
    is not wired here); the §6.4 scale factors are parameters (not chosen on validation data)."""

    mplp_passes: int = 20
    prune: bool = True
    exemplar_scale: float = 1.0
    pixel_scale: float = 1.0
    pairwise_scale: float = 1.0


class ExemplarJointUAP(ExemplarTwoStage):
    """``instance-exemplar-joint-uap``: the joint model (eq. 6.9) with unary, agreement and
    pairwise terms, weights from the two stages (piecewise, §6.4), every tree node an exemplar,
    SLIC superpixels as the sites, MPLP inference (:func:`~nyud.baselines.inference.mplp.solve_mplp`)."""

    name = "instance-exemplar-joint-uap"
    summary = "Joint exemplar model, unary + agreement + pairwise, MPLP over SLIC superpixels (Table 6.5)"
    Config = JointConfig
    pairwise: bool = True

    def fit(self, train: TrainingSet) -> None:
        super().fit(train)
        self.pruner_ = None
        if not self.config.prune:
            return
        from nyud.baselines.instance.pruning import ExemplarPruner, exemplar_class_targets

        cfg = self.config
        if cfg.max_train_frames > 0:
            train = dataclasses.replace(train, frame_ids=list(train.frame_ids)[: cfg.max_train_frames])
        feats, targets = [], []
        for fid in train.frame_ids:
            sample = train.load(fid)
            if sample.annotation is None:
                continue
            arrays = frame_arrays(sample, train.camera, cue_set="rgbd", geometry=self._geometry())
            regions, _ = region_map(sample.annotation.labels, sample.annotation.instances)
            gt_cls = region_inst20(regions.astype(np.int64), sample.annotation.labels, train.names)
            tree, f = self._example(arrays)
            ov = exemplar_overlaps(tree, arrays.truth)
            feats.append((f - self.mean_) / self.std_)
            targets.append(exemplar_class_targets(ov.overlap, gt_cls[ov.gt_ids], len(INST20)))
        # §6.3.1 also trains on the ground-truth regions themselves; here only the tree regions
        self.pruner_ = ExemplarPruner().fit(np.vstack(feats), np.vstack(targets))

    def predict(self, frame, *, camera, regions=None) -> FramePrediction:
        if not hasattr(self, "w_assign_"):
            raise UserError("the model has not been trained", field="model", expected="fit() first", got="untrained")
        from nyud.baselines.inference.mplp import MPLPConfig, solve_mplp
        from nyud.baselines.instance.assignment import AssignmentInput
        from nyud.baselines.instance.joint import JointScales, instance_map, joint_problem

        cfg = self.config
        arrays = frame_arrays(Sample(frame, None), camera, cue_set="rgbd", geometry=self._geometry())
        tree, f = self._example(arrays)
        fx = (f - self.mean_) / self.std_
        nodes = np.arange(tree.num_nodes)
        sp, xa = self._sites(arrays, tree, nodes, np.ones(nodes.size, np.int64))
        if not self.pairwise:
            xa = AssignmentInput(xa.features, xa.exemplar_classes, np.zeros((0, 2), np.int64),
                                 np.zeros((0, xa.pair_features.shape[1])))
        keep = self.pruner_.keep(fx) if getattr(self, "pruner_", None) is not None else None
        pb = joint_problem(SubselectionInput(tree.parent, fx), self._model(), self.w_, xa,
                           self._assignment_model(), self.w_assign_, exemplar_keep=keep,
                           scales=JointScales(cfg.exemplar_scale, cfg.pixel_scale, cfg.pairwise_scale))
        res = solve_mplp(pb, MPLPConfig(max_passes=cfg.mplp_passes))
        inst, classes = instance_map(sp, pb, res.labels)
        kept = int(keep.sum()) if keep is not None else int(tree.num_nodes * len(INST20))
        return FramePrediction(labels=inst, region_classes=classes, info={
            "nodes": int(tree.num_nodes), "regions": len(classes), "superpixels": int(sp.max()) + 1,
            "exemplar_labels_kept": kept, "exemplar_labels": int(tree.num_nodes * len(INST20)),
            "dual": float(res.info["dual"]), "score": float(res.info["score"]), "gap": float(res.info["gap"]),
            "passes": int(res.iterations), "status": res.status, "inference_seconds": res.seconds})

    def state(self) -> dict:
        out = super().state()
        out["pruner"] = self.pruner_.state() if getattr(self, "pruner_", None) is not None else {}
        return out

    def set_state(self, state: dict) -> None:
        super().set_state(state)
        self.pruner_ = None
        if state.get("pruner"):
            from nyud.baselines.instance.pruning import ExemplarPruner

            self.pruner_ = ExemplarPruner().set_state(state["pruner"])


class ExemplarJointUA(ExemplarJointUAP):
    """``instance-exemplar-joint-ua``: the joint model without the pairwise term (Table 6.5)."""

    name = "instance-exemplar-joint-ua"
    summary = "Joint exemplar model, unary + agreement (no pairwise), MPLP over SLIC superpixels (Table 6.5)"
    pairwise = False
