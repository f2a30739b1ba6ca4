"""Global tree inference (thesis sections 5.5-5.9, Tables 5.4 and 5.5): the baselines.

Per frame (:func:`frame_base`, :func:`tree_example`): the geometry pass, local RGB-D cues and a
learned boundary map (:mod:`nyud.baselines.features.boundaries`, the gPb stand-in), a tree —
SEG: the UCM tree (:func:`nyud.baselines.hierarchy.ucm.ucm_tree`); GT-SEG: the tree biased by
the ground truth (:func:`nyud.baselines.hierarchy.biased.biased_tree`; at test time too, so
these methods read the test ground truth: the upper-bound row); GT: the height-1 tree of the
ground truth (training only) — and the node features of :mod:`.region_potentials`.

Training (:meth:`GlobalTreeCut.fit`):

1. the boundary classifier on the training frames;
2. the semantic features' learned part: the SIFT codebook, or the small from-scratch CNN on
   the training frames' ground-truth region windows (masked, with the section 5.9.3
   augmentation, classes inst20) — or a user's ONNX model (``cnn_model=PATH``), which is not
   trained;
3. surrogate labels ``z`` per tree: the CUB cut (section 5.7, the coverage-optimal cut of
   :func:`nyud.metrics.cub.coverage_upper_bound`), each selected region taking the inst20 class
   of the ground-truth region it overlaps most (section 5.3.1);
4. feature standardisation (training nodes' mean and std, all but the bias columns);
5. the slack weight ``C`` (the thesis's λ of eq. 5.13; the BCFW paper's λ is ``1 / C``) chosen
   from ``slack_weights`` by weighted coverage on a validation part of the training frames
   (``validation_fraction``, never the test split), then BCFW on all training frames with it.

Losses: ``coverage`` — the surrogate coverage loss (eq. 5.22); ``hamming`` — node
disagreements with ``z`` (Table 5.5). SEG + GT trees: coverage loss on the SEG trees, Hamming
loss on the GT trees (section 5.9.4).

Prediction: the A.3 DP without pairwise terms, else the ILP (CP-SAT); the instance map numbers
the selected regions 1..n, and each region's inst20 class is its predicted class.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, replace
from functools import partial

import numpy as np

from nyud.annotations.vocab import class_names
from nyud.baselines.geometry.work_scale import scaled_sample
from nyud.baselines.interface import Baseline, FramePrediction, TrainingSet
from nyud.baselines.learning.bcfw import BCFWConfig, DaskOracles, fit_bcfw
from nyud.baselines.learning.region_targets import region_classes
from nyud.baselines.segmentation import region_potentials as rp
from nyud.baselines.segmentation.global_cut import CutExample, CutTarget, TreeCutModel
from nyud.baselines.serialization import estimator_bytes, load_estimator
from nyud.errors import UserError
from nyud.metrics.cub import SegmentationTree, coverage_upper_bound, node_overlaps

INST20 = class_names("inst20")
TREES = ("seg", "seg+gt", "gtseg")
FEATURES = ("sift", "cnn")


def _floats(text: str, name: str) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in str(text).split(",") if v.strip())
    except ValueError:
        raise UserError("expected comma-separated numbers", field=name, expected="e.g. 0.1,1,10",
                        got=text) from None
    if not values:
        raise UserError("expected at least one number", field=name, expected="e.g. 1", got=text)
    return values


@dataclass(frozen=True)
class GlobalCutConfig:
    """Settings of the global tree-cut baselines (flat, for ``--set KEY=VALUE``).

    Attributes
    ----------
    slack_weights
        Candidate ``C`` (thesis λ, eq. 5.13), chosen on validation; one value skips the choice.
    validation_fraction
        Share of the training frames held out to choose ``C``.
    max_passes, gap_tolerance
        BCFW's pass limit and stopping rule (duality gap, BCFW scale).
    bcfw_batch
        Blocks whose oracles are solved together against one ``w`` (in parallel on dask; each
        update then has its own line search). 1 is exact BCFW; 2 keeps two workers busy in the
        passes as well as in the gap sweeps. Independent of ``workers``: results do not change
        with the number of workers.
    pairwise
        Use the pairwise potentials (eq. 5.5); without them inference is the A.3 DP.
    ilp_node_limit, ilp_deterministic_time
        Work limits per ILP: HiGHS branch-and-bound nodes, CP-SAT deterministic seconds. A solve
        they stop is counted in the training report (inexact oracles) and stops at the same
        point however loaded the machine is, so results do not depend on the load.
    ilp_time_limit
        Wall-clock seconds per ILP, only a backstop (a solve it stops depends on the load; also
        counted).
    ucm_thresholds, biased_base_threshold
        The standard tree's UCM levels; the biased tree's base regions.
    cnn_model
        A user's ONNX model for the window features (empty: train the small CNN).
    cnn_output
        The ONNX output to use (empty: the first).
    cnn_epochs, cnn_hidden, cnn_max_windows
        The small CNN's training epochs, feature size and training window cap.
    sift_atoms, sift_step
        The SIFT codebook size and dense-SIFT stride.
    boundary_rounds, boundary_pixels
        Boundary classifier boosting rounds and training pixels per frame.
    verbose
        Print each BCFW pass's objectives and duality gap to stderr as it happens.
    workers, scheduler
        Dask: BCFW oracles in parallel over images (``workers`` local processes or the
        scheduler at ``scheduler``); identical results with any number of workers.
    max_train_frames
        Use at most this many training frames (0 = all; the demo's reduced protocol).
    work_scale
        Process frames resized by this factor (RGB area-averaged, depth and ground truth
        nearest, intrinsics scaled); predictions are upsampled (nearest) to the frame's size.
        1 = full resolution (the protocol); the demo's reduced protocol uses 0.5.
    """

    slack_weights: str = "1,10,100"
    validation_fraction: float = 0.34
    max_passes: int = 30
    gap_tolerance: float = 1e-3
    bcfw_batch: int = 2
    pairwise: bool = True
    ilp_node_limit: int = 5000
    ilp_deterministic_time: float = 60.0
    ilp_time_limit: float = 600.0
    ucm_thresholds: str = "0.1,0.2,0.3,0.4,0.5,0.6,0.7,0.8,0.9"
    biased_base_threshold: float = 0.1
    cnn_model: str = ""
    cnn_output: str = ""
    cnn_epochs: int = 8
    cnn_hidden: int = 64
    cnn_max_windows: int = 3000
    sift_atoms: int = 64
    sift_step: int = 12
    boundary_rounds: int = 40
    boundary_pixels: int = 4000
    workers: int = 1
    scheduler: str = ""
    verbose: bool = False
    max_train_frames: int = 0
    work_scale: float = 1.0
    seed: int = 0


@dataclass
class FrameBase:
    """One frame's shared arrays: image, geometry, boundary cues, ground truth."""

    frame_id: str
    rgb: np.ndarray
    scene: object
    cues: np.ndarray
    truth: np.ndarray | None          # (H, W) region ids 1..G, 0 = unlabelled
    truth_class: np.ndarray | None    # (G + 1,) inst20 class of each region (0: none)


def frame_base(sample, camera, *, geometry=None, scale: float = 1.0) -> FrameBase:
    from nyud.baselines.features.boundaries import local_cues
    from nyud.baselines.geometry.scene import analyse_frame

    sample, camera = scaled_sample(sample, camera, scale)
    frame = sample.frame
    scene = analyse_frame(frame, camera, geometry)
    cues = local_cues(frame.rgb, scene.depth, scene.normals, cue_set="rgbd")
    truth = truth_class = None
    if sample.annotation is not None:
        a = sample.annotation
        truth, truth_class = region_classes(a.labels, a.instances, a.names)
    return FrameBase(frame.frame_id, frame.rgb, scene, cues, truth, truth_class)


def build_tree(kind: str, prob: np.ndarray, truth: np.ndarray | None, cfg: GlobalCutConfig):
    from nyud.baselines.hierarchy.biased import biased_tree, ground_truth_tree
    from nyud.baselines.hierarchy.ucm import ucm_tree

    thresholds = _floats(cfg.ucm_thresholds, "ucm_thresholds")
    if kind == "seg":
        return ucm_tree(prob, thresholds=thresholds)
    if kind == "gtseg":
        return biased_tree(prob, truth, base_threshold=cfg.biased_base_threshold, thresholds=thresholds,
                           coarse_thresholds=thresholds)
    if kind == "gt":
        return ground_truth_tree(truth)
    raise ValueError(f"unknown tree kind {kind!r}")


def surrogate_target(tree: SegmentationTree, truth: np.ndarray, truth_class: np.ndarray, loss: str,
                     *, default_class: int) -> tuple[CutTarget, float]:
    """Surrogate labels z (CUB cut + most-overlapped region's class) and the loss; also CUB."""
    from nyud.baselines.inference.tree_cut import coverage_loss_block

    cub = coverage_upper_bound(tree, truth)
    gt_ids, gt_sizes, _, inter, iou = node_overlaps(tree, truth)
    z = np.zeros(tree.num_nodes, np.int64)
    for node in cub.cut.tolist():
        if gt_ids.size and inter[:, node].max() > 0:
            z[node] = int(truth_class[gt_ids[int(np.argmax(inter[:, node]))]]) or default_class
        else:
            z[node] = default_class
    if gt_ids.size == 0:
        return CutTarget(z, "hamming"), float("nan")
    block = coverage_loss_block(inter, iou, gt_sizes, total=float(gt_sizes.sum()))
    offset = -block.value(np.isin(np.arange(tree.num_nodes), cub.cut), True)
    return CutTarget(z, loss, block, offset), cub.weighted


class _Same:
    """A memo-key wrapper comparing an object by identity (it also keeps the object alive, so
    its id cannot be reused by another object while the memo holds the key)."""

    __slots__ = ("obj",)

    def __init__(self, obj) -> None:
        self.obj = obj

    def __hash__(self) -> int:
        return id(self.obj)

    def __eq__(self, other) -> bool:
        return isinstance(other, _Same) and other.obj is self.obj


class SharedWork:
    """An in-memory memo of the steps several global tree-cut models compute identically.

    Models given the same ``SharedWork`` (``model.shared = work``) compute each per-frame base
    (geometry, cues), boundary classifier, CNN / SIFT codebook, tree with its region / pairwise /
    RGB-D features, semantic features and surrogate target once: every key holds the frame and
    all the settings the step depends on, and steps that depend on a trained part (the boundary
    map, the CNN) are keyed by that very object, so a value is reused only where the models'
    own computation would return the same. Used by :mod:`.global_demo` (demo stage 55) to train
    and predict the SEG-tree methods in one process; a model without it computes everything
    itself. Nothing is written to disk.
    """

    def __init__(self) -> None:
        self._values: dict = {}
        self.hits = 0
        self.misses = 0

    def get(self, key: tuple, compute):
        if key in self._values:
            self.hits += 1
            return self._values[key]
        self.misses += 1
        value = self._values[key] = compute()
        return value


def _camera_key(camera) -> str:
    """The camera's parameters as text (a memo key part: frames seen through other intrinsics
    give other geometry)."""
    import dataclasses

    if dataclasses.is_dataclass(camera):
        return repr(dataclasses.asdict(camera))
    return repr(camera)


def _memo(shared: SharedWork | None, key: tuple, compute):
    return compute() if shared is None else shared.get(key, compute)


@dataclass
class Standardiser:
    """Per-column mean/std over training nodes; constant columns (the bias) are left as they are."""

    mean: np.ndarray
    std: np.ndarray

    @classmethod
    def fit(cls, rows: np.ndarray) -> Standardiser:
        mean, std = rows.mean(axis=0), rows.std(axis=0)
        const = std < 1e-9
        return cls(np.where(const, 0.0, mean), np.where(const, 1.0, std))

    def __call__(self, rows: np.ndarray) -> np.ndarray:
        return (np.asarray(rows, np.float64) - self.mean) / self.std


class GlobalTreeCut(Baseline):
    """Base class of the global tree-cut baselines (module docstring)."""

    task = "instance"
    classes = "inst20"
    Config = GlobalCutConfig
    state_version = 1
    trees: str = "seg"
    features: str = "cnn"
    loss: str = "coverage"
    #: predict with the complete cut (eq. 5.11) or its at-most-one relaxation (Table 6.3, §6.5.1)
    complete_at_test: bool = True

    @property
    def uses_ground_truth(self) -> bool:  # GT-SEG trees are biased by the test ground truth
        return self.trees == "gtseg"

    #: a :class:`SharedWork` memo shared with other models (None: compute everything here)
    shared: SharedWork | None = None

    # -- features ----------------------------------------------------------------------------
    def _semantic_extra(self, base: FrameBase, tree: SegmentationTree) -> np.ndarray:
        if self.features == "sift":
            return rp.sift_features(base.rgb, tree, self.codebook_, step=self.config.sift_step)
        return rp.cnn_features(base.rgb, tree, self._extractor(), masking="masked",
                               downsample_to=None if self.config.cnn_model else 61)

    def _frame_base(self, sample, camera) -> FrameBase:
        cfg = self.config
        if self.shared is None:
            return frame_base(sample, camera, scale=cfg.work_scale)
        from nyud.baselines.cache import annotation_content_hash, frame_content_hash

        key = ("base", frame_content_hash(sample.frame), None if sample.annotation is None else
               annotation_content_hash(sample.annotation), _camera_key(camera), cfg.work_scale)
        return self.shared.get(key, lambda: frame_base(sample, camera, scale=cfg.work_scale))

    def _extractor(self):
        from nyud.baselines.features.cnn import OnnxFeatures

        if self.config.cnn_model:
            return OnnxFeatures(self.config.cnn_model, output=self.config.cnn_output)
        return self.cnn_

    def _raw_example(self, base: FrameBase, kind: str):
        cfg = self.config

        def tree_part():
            prob = self.boundary_.predict_map(base.cues)
            tree, altitudes = build_tree(kind, prob, base.truth, cfg)
            f_reg = rp.region_features(tree, altitudes, prob)
            rgbd = rp.rgbd_features(base.rgb, base.scene, tree)
            if cfg.pairwise:
                edges, f_pair = rp.pair_features(tree, altitudes, prob)
            else:
                edges, f_pair = np.zeros((0, 2), np.int64), np.zeros((0, len(rp.PAIR_COLUMNS)))
            return tree, f_reg, rgbd, edges, f_pair

        tree_key = ("tree", _Same(base), _Same(self.boundary_), kind, cfg.ucm_thresholds,
                    cfg.biased_base_threshold if kind == "gtseg" else None, cfg.pairwise)
        tree, f_reg, rgbd, edges, f_pair = _memo(self.shared, tree_key, tree_part)
        learned = self.codebook_ if self.features == "sift" else (
            cfg.cnn_model + "|" + cfg.cnn_output if cfg.cnn_model else self.cnn_)
        extra = _memo(self.shared, ("semantic", _Same(tree), self.features, _Same(learned),
                                    cfg.sift_step if self.features == "sift" else None),
                      lambda: self._semantic_extra(base, tree))
        f_sem = np.hstack([rgbd, extra]).astype(np.float64)
        return tree, (f_reg, f_sem, edges, f_pair)

    def _model(self) -> TreeCutModel:
        return TreeCutModel(len(INST20), len(rp.REGION_COLUMNS), self.d_sem_, len(rp.PAIR_COLUMNS),
                            time_limit=self.config.ilp_time_limit, node_limit=self.config.ilp_node_limit,
                            deterministic_time=self.config.ilp_deterministic_time)

    # -- training ----------------------------------------------------------------------------
    def _fit_boundary(self, bases: list[FrameBase]) -> None:
        cfg = self.config
        key = ("boundary", tuple(_Same(b) for b in bases), cfg.boundary_rounds, cfg.boundary_pixels,
               cfg.seed)
        self.boundary_ = _memo(self.shared, key, lambda: self._train_boundary(bases))

    def _train_boundary(self, bases: list[FrameBase]):
        from nyud.baselines.features.boundaries import (
            BoundaryClassifier,
            BoundaryClassifierConfig,
            sample_training_pixels,
        )

        rng = np.random.default_rng(self.config.seed)
        xs, ys = [], []
        for b in bases:
            x, y = sample_training_pixels(b.cues, b.truth, pixels=self.config.boundary_pixels, rng=rng)
            xs.append(x)
            ys.append(y)
        cfg = BoundaryClassifierConfig(rounds=self.config.boundary_rounds, seed=self.config.seed)
        return BoundaryClassifier(cfg).fit(np.concatenate(xs), np.concatenate(ys))

    def _fit_semantic(self, bases: list[FrameBase]) -> None:
        cfg = self.config
        frames = tuple(_Same(b) for b in bases)
        if self.features == "sift":
            from nyud.baselines.features.sift import SiftCodebook, region_descriptors

            def learn():
                desc = [region_descriptors(b.rgb, b.truth, step=cfg.sift_step)[1] for b in bases]
                return SiftCodebook.learn(np.concatenate(desc), atoms=cfg.sift_atoms, seed=cfg.seed)

            self.codebook_ = _memo(self.shared, ("sift", frames, cfg.sift_step, cfg.sift_atoms, cfg.seed),
                                   learn)
            return
        if cfg.cnn_model:
            return
        key = ("cnn", frames, cfg.cnn_epochs, cfg.cnn_hidden, cfg.cnn_max_windows, cfg.seed)
        self.cnn_, self.cnn_windows_ = _memo(self.shared, key, lambda: self._train_cnn(bases))

    def _train_cnn(self, bases: list[FrameBase]):
        from nyud.baselines.features.cnn import SmallCNN, SmallCNNConfig, downsample
        from nyud.baselines.features.windows import region_windows

        rng = np.random.default_rng(self.config.seed)
        wins, labels = [], []
        for b in bases:
            for g in range(1, int(b.truth.max()) + 1):
                cls = int(b.truth_class[g])
                if cls == 0:
                    continue
                w = region_windows(b.rgb, b.truth == g, "masked", train=True)
                if len(w):
                    wins.append(downsample(w, 61))
                    labels += [cls] * len(w)
        if not wins:
            raise UserError("no training region is large enough for a CNN window (>= 20 px)",
                            field="train", expected="annotated regions", got=0)
        x, y = np.concatenate(wins), np.asarray(labels)
        if len(x) > self.config.cnn_max_windows:
            keep = np.sort(rng.choice(len(x), self.config.cnn_max_windows, replace=False))
            x, y = x[keep], y[keep]
        cfg = SmallCNNConfig(epochs=self.config.cnn_epochs, hidden=self.config.cnn_hidden,
                             seed=self.config.seed)
        return SmallCNN(cfg).fit(x, y), int(len(x))

    def fit(self, train: TrainingSet) -> None:
        cfg = self.config
        t0 = time.perf_counter()
        samples = [s for s in train if s.annotation is not None]
        if cfg.max_train_frames:
            samples = samples[: cfg.max_train_frames]
        if len(samples) < 2:
            raise UserError("global tree cutting needs at least 2 annotated training frames",
                            field="train", expected=">= 2", got=len(samples))
        bases = [self._frame_base(s, train.camera) for s in samples]
        self._fit_boundary(bases)
        self._fit_semantic(bases)
        kinds = ["gtseg"] if self.trees == "gtseg" else ["seg"]
        if self.trees == "seg+gt":
            kinds.append("gt")
        raws, targets, owners, kinds_of, cubs = [], [], [], [], []
        default = INST20.index("prop") + 1
        for fi, b in enumerate(bases):
            for kind in kinds:
                tree, raw = self._raw_example(b, kind)
                loss = "hamming" if kind == "gt" or self.loss == "hamming" else "coverage"
                target, cub = _memo(self.shared, ("target", _Same(tree), loss, default),
                                    partial(surrogate_target, tree, b.truth, b.truth_class, loss,
                                            default_class=default))
                raws.append((tree, raw))
                targets.append(target)
                owners.append(fi)
                kinds_of.append(kind)
                if kind != "gt":
                    cubs.append(cub)
        self.d_sem_ = raws[0][1][1].shape[1]
        self.std_reg_ = Standardiser.fit(np.vstack([r[1][0] for r in raws]))
        self.std_sem_ = Standardiser.fit(np.vstack([r[1][1] for r in raws]))
        pairs = [r[1][3] for r in raws if len(r[1][3])]
        self.std_pair_ = Standardiser.fit(np.vstack(pairs)) if pairs else Standardiser(
            np.zeros(len(rp.PAIR_COLUMNS)), np.ones(len(rp.PAIR_COLUMNS)))
        self.phi_scale_ = 1.0
        examples = [self._to_example(tree, raw) for tree, raw in raws]
        # one global scale of the joint feature map: the mean ‖φ(x, z)‖ of the training trees
        # becomes 1, so a loss of order 1 meets features of order 1 (with the raw sums over
        # hundreds of regions, ‖ψ‖ ~ 100 made every BCFW step tiny: gap 0.16 after 20 passes)
        model = self._model()
        norms = [np.linalg.norm(model.joint_feature(e, t)) for e, t in zip(examples, targets)]
        self.phi_scale_ = float(np.mean(norms)) if np.mean(norms) > 0 else 1.0
        examples = [self._to_example(tree, raw) for tree, raw in raws]
        truths = [(bases[o].truth, t) for o, t in zip(owners, raws)]
        self.c_, self.validation_ = self._choose_c(examples, targets, owners, kinds_of, truths,
                                                   len(bases))
        result = self._bcfw(examples, targets, self.c_)
        self.w_ = result.w
        self.report_ = {"bcfw": result.report(), "slack_weight": self.c_, "lambda_bcfw": 1.0 / self.c_,
                        "validation": self.validation_, "train_frames": len(bases),
                        "phi_scale": self.phi_scale_,
                        "train_trees": len(examples), "train_cub_mean": float(np.nanmean(cubs)),
                        "train_nodes_mean": float(np.mean([e.num_nodes for e in examples])),
                        "seconds": time.perf_counter() - t0}

    def _to_example(self, tree: SegmentationTree, raw) -> CutExample:
        f_reg, f_sem, edges, f_pair = raw
        pair = self.std_pair_(f_pair) if len(f_pair) else np.zeros((0, len(rp.PAIR_COLUMNS)))
        s = 1.0 / self.phi_scale_
        return CutExample(tree.parent, s * self.std_reg_(f_reg), s * self.std_sem_(f_sem), edges, s * pair)

    def _bcfw(self, examples, targets, c):
        cfg = self.config
        model = self._model()
        # the batch does not depend on the workers, so any number of them trains the same w
        bcfw_cfg = BCFWConfig(slack_weight=c, max_passes=cfg.max_passes, gap_tolerance=cfg.gap_tolerance,
                              batch_size=max(1, cfg.bcfw_batch), seed=cfg.seed)
        progress = None
        if cfg.verbose:
            import sys

            t0, c0 = time.perf_counter(), time.process_time()

            def progress(rec):
                print(f"{self.name} BCFW C={c:g} blocks={len(examples)} pass {rec.epoch}: primal "
                      f"{rec.primal:.6g} dual {rec.dual:.6g} gap {rec.gap:.6g} inexact {rec.inexact_oracles} "
                      f"({time.perf_counter() - t0:.0f} s wall, {time.process_time() - c0:.0f} CPU s "
                      "in this process)", file=sys.stderr, flush=True)
        if cfg.workers > 1 or cfg.scheduler:
            from nyud.parallel import dask_client

            with dask_client(cfg.workers, cfg.scheduler or None) as client:
                return fit_bcfw(model, examples, targets, bcfw_cfg, progress=progress,
                                oracles=DaskOracles(model, examples, targets, client))
        return fit_bcfw(model, examples, targets, bcfw_cfg, progress=progress)

    def _choose_c(self, examples, targets, owners, kinds, truths, n_frames):
        from nyud.metrics.coverage import coverage_scores

        grid = _floats(self.config.slack_weights, "slack_weights")
        if len(grid) == 1:
            return grid[0], {"chosen": grid[0], "grid": list(grid), "scores": None}
        rng = np.random.default_rng(self.config.seed)
        n_val = max(1, int(round(self.config.validation_fraction * n_frames)))
        val_frames = set(rng.permutation(n_frames)[:n_val].tolist())
        fit_idx = [i for i, o in enumerate(owners) if o not in val_frames]
        val_idx = [i for i, o in enumerate(owners) if o in val_frames and kinds[i] != "gt"]
        scores = []
        model = self._model()
        for c in grid:
            result = self._bcfw([examples[i] for i in fit_idx], [targets[i] for i in fit_idx], c)
            covs = []
            for i in val_idx:
                truth, (tree, _) = truths[i]
                labels = model.inference(examples[i], result.w).labels
                covs.append(coverage_scores(instance_map(tree, labels), truth).weighted)
            scores.append(float(np.nanmean(covs)) if covs else float("nan"))
        best = grid[int(np.nanargmax(scores))] if np.any(np.isfinite(scores)) else grid[0]
        return best, {"chosen": best, "grid": list(grid), "weighted_coverage": scores,
                      "validation_frames": sorted(val_frames)}

    # -- prediction --------------------------------------------------------------------------
    def predict(self, frame, *, camera, regions=None) -> FramePrediction:
        from nyud.baselines.interface import Sample

        if not hasattr(self, "w_"):
            raise UserError("the model has not been trained", field="model", expected="fit() first",
                            got="untrained")
        if self.trees == "gtseg":
            if regions is None:
                raise UserError("GT-SEG trees are biased by the ground truth: predict needs it",
                                frame=frame.frame_id, field="regions", expected="ground-truth regions",
                                got=None)
            import cv2

            base = frame_base(Sample(frame, None), camera, scale=self.config.work_scale)
            small = cv2.resize(np.asarray(regions, np.int32), base.rgb.shape[1::-1],
                               interpolation=cv2.INTER_NEAREST)
            base.truth = small.astype(np.int64)
        else:
            base = self._frame_base(Sample(frame, None), camera)
        t0 = time.perf_counter()
        tree, raw = self._raw_example(base, "gtseg" if self.trees == "gtseg" else "seg")
        example = self._to_example(tree, raw)
        if not self.complete_at_test:
            example = replace(example, complete=False)
        t1 = time.perf_counter()
        result = self._model().inference(example, self.w_)
        labels = result.labels
        inst = instance_map(tree, labels)
        if inst.shape != frame.rgb.shape[:2]:
            import cv2

            inst = cv2.resize(inst.astype(np.int32), frame.rgb.shape[1::-1],
                              interpolation=cv2.INTER_NEAREST)
        sel = np.flatnonzero(labels > 0)
        classes = {k + 1: int(labels[node]) for k, node in enumerate(sel.tolist())}
        info = {"nodes": int(tree.num_nodes), "regions": int(sel.size), "inference_seconds": result.seconds,
                "feature_seconds": t1 - t0, "solver": result.info.get("solver"), "status": result.status}
        pred = FramePrediction(labels=inst.astype(np.uint16), region_classes=classes, info=info)
        return pred

    # -- state: arrays and plain values only (no pickled objects) ------------------------------
    def state(self) -> dict:
        out = {"w": self.w_, "c": self.c_, "d_sem": self.d_sem_,
               "boundary": estimator_bytes(self.boundary_.model_),
               "std_reg": [self.std_reg_.mean, self.std_reg_.std],
               "std_sem": [self.std_sem_.mean, self.std_sem_.std],
               "std_pair": [self.std_pair_.mean, self.std_pair_.std], "phi_scale": self.phi_scale_,
               "report": json.dumps(self.report_, default=float)}
        if self.features == "sift":
            out["codebook"] = self.codebook_.atoms
        elif not self.config.cnn_model:
            out["cnn"] = self.cnn_.to_arrays()
        return out

    def set_state(self, state: dict) -> None:
        from nyud.baselines.features.boundaries import BoundaryClassifier, BoundaryClassifierConfig

        self.w_ = np.asarray(state["w"], np.float64)
        self.c_ = float(state["c"])
        self.d_sem_ = int(state["d_sem"])
        self.boundary_ = BoundaryClassifier(BoundaryClassifierConfig(rounds=self.config.boundary_rounds))
        self.boundary_.model_ = load_estimator(np.asarray(state["boundary"], np.uint8).tobytes(),
                                              field="state.boundary")
        self.std_reg_ = Standardiser(*map(np.asarray, state["std_reg"]))
        self.std_sem_ = Standardiser(*map(np.asarray, state["std_sem"]))
        self.std_pair_ = Standardiser(*map(np.asarray, state["std_pair"]))
        self.phi_scale_ = float(state.get("phi_scale", 1.0))  # (models saved before it: unscaled)
        self.report_ = json.loads(state["report"])
        if self.features == "sift":
            from nyud.baselines.features.sift import SiftCodebook

            self.codebook_ = SiftCodebook(atoms=np.asarray(state["codebook"], np.float32))
        elif not self.config.cnn_model:
            from nyud.baselines.features.cnn import SmallCNN, SmallCNNConfig

            self.cnn_ = SmallCNN.from_arrays(state["cnn"], SmallCNNConfig(hidden=self.config.cnn_hidden))
        expected = self._model().size
        if self.w_.size != expected:
            raise ValueError(f"weights have {self.w_.size} entries, the model needs {expected}")


def instance_map(tree: SegmentationTree, labels: np.ndarray) -> np.ndarray:
    """``(H, W)`` instance ids 1..n of the selected nodes (in node order), 0 where none."""
    sel = np.flatnonzero(np.asarray(labels) > 0)
    rid = np.zeros(tree.num_nodes + 1, np.int64)
    owner = np.full(tree.num_nodes, -1, np.int64)
    rid[sel] = np.arange(1, sel.size + 1)
    for leaf in tree.leaves:
        for node in tree.path(int(leaf)):
            if labels[node] > 0:
                owner[leaf] = node
                break
    pix = owner[tree.leaf_map]
    return np.where(pix >= 0, rid[np.maximum(pix, 0)], 0)


class SegTreesSift(GlobalTreeCut):
    name = "instance-global-seg-sift"
    summary = "Global tree inference, SEG trees, sparse-coded SIFT + RGBD features (Table 5.4)"
    trees, features = "seg", "sift"


class SegTreesCNN(GlobalTreeCut):
    name = "instance-global-seg-cnn"
    summary = ("Global tree inference, SEG trees, masked-window CNN + RGBD features, coverage loss "
               "(Tables 5.4, 5.5; small from-scratch CNN unless cnn_model=ONNX)")
    trees, features = "seg", "cnn"


class SegTreesCNNHamming(GlobalTreeCut):
    name = "instance-global-seg-cnn-hamming"
    summary = "As instance-global-seg-cnn, trained with the Hamming loss (Table 5.5)"
    trees, features, loss = "seg", "cnn", "hamming"


class SegGTTreesCNN(GlobalTreeCut):
    name = "instance-global-seg-gt-cnn"
    summary = "Global tree inference, SEG + height-1 GT trees at training, CNN features (Table 5.4)"
    trees, features = "seg+gt", "cnn"


class SegGTTreesCNNIncomplete(SegGTTreesCNN):
    name = "instance-global-seg-gt-cnn-incomplete"
    summary = ("As instance-global-seg-gt-cnn (same training), predicting with the incomplete cut: "
               "at most one region per path (Table 6.3 'Tree Cutting, Incomplete')")
    complete_at_test = False


class GTSegTreesCNN(GlobalTreeCut):
    name = "instance-global-gtseg-cnn"
    summary = "Global tree inference on GT-biased trees (train and test; upper bound), CNN features"
    trees, features = "gtseg", "cnn"


__all__ = ["GlobalCutConfig", "GlobalTreeCut", "SegTreesSift", "SegTreesCNN", "SegTreesCNNHamming",
           "SegGTTreesCNN", "SegGTTreesCNNIncomplete", "GTSegTreesCNN", "instance_map", "surrogate_target"]
