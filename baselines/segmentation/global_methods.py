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

Checkpoints: with ``checkpoint_dir`` set (``nyud baseline fit`` sets it), every BCFW run saves
its state after each pass (:func:`~nyud.baselines.learning.bcfw.save_checkpoint`), under a key
of the BCFW inputs (the standardised examples, the targets, the result-changing settings). A fit
stopped during BCFW and started again with the same inputs recomputes the features (steps 1-4,
deterministic), then continues each run from its last finished pass, exactly where it stopped: a
finished run costs only its final sweeps again. Checkpoints of other inputs are discarded. With
a cache (``cache``, ``nyud baseline fit --cache``) steps 1-3 are read back instead of recomputed
(:mod:`.fit_cache`): the continuation starts BCFW at once.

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
from nyud.baselines.features.windows import WindowConfig, region_box, region_windows
from nyud.baselines.geometry.work_scale import scaled_sample
from nyud.baselines.interface import Baseline, FramePrediction, TrainingSet
from nyud.baselines.learning.bcfw import (
    BCFWConfig,
    DaskOracles,
    fit_bcfw,
    load_checkpoint,
    save_checkpoint,
)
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
    warm_start
        Start each slack weight's BCFW from the previous candidate's dual point, and the final
        training from the chosen candidate's (its blocks; the validation frames' blocks at the
        start). The same problem and optimum, fewer passes (:mod:`nyud.baselines.learning.bcfw`).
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
    warm_start: bool = True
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
    #: a :class:`nyud.baselines.cache.FeatureCache` for the fit's per-frame work (``nyud baseline
    #: fit --cache``; :mod:`.fit_cache`); None: nothing kept on disk
    cache = None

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
    def _fit_boundary(self, inputs: list[dict]) -> None:
        cfg = self.config
        key = ("boundary", tuple(_Same(d["pixels"]) for d in inputs), cfg.boundary_rounds,
               cfg.boundary_pixels, cfg.seed)
        self.boundary_ = _memo(self.shared, key, lambda: self._train_boundary(inputs))

    def _train_boundary(self, inputs: list[dict]):
        from nyud.baselines.features.boundaries import BoundaryClassifier, BoundaryClassifierConfig

        x = np.concatenate([d["pixels"][0] for d in inputs])
        y = np.concatenate([d["pixels"][1] for d in inputs])
        cfg = BoundaryClassifierConfig(rounds=self.config.boundary_rounds, seed=self.config.seed)
        return BoundaryClassifier(cfg).fit(x, y)

    def _fit_semantic(self, inputs: list[dict], total_windows: int) -> None:
        cfg = self.config
        frames = tuple(_Same(d["pixels"]) for d in inputs)
        if self.features == "sift":
            from nyud.baselines.features.sift import SiftCodebook

            def learn():
                return SiftCodebook.learn(np.concatenate([d["sift"] for d in inputs]), atoms=cfg.sift_atoms,
                                          seed=cfg.seed)

            self.codebook_ = _memo(self.shared, ("sift", frames, cfg.sift_step, cfg.sift_atoms, cfg.seed),
                                   learn)
            return
        if cfg.cnn_model:
            return
        key = ("cnn", frames, cfg.cnn_epochs, cfg.cnn_hidden, cfg.cnn_max_windows, cfg.seed)
        self.cnn_, self.cnn_windows_ = _memo(self.shared, key, lambda: self._train_cnn(inputs, total_windows))

    def _train_cnn(self, inputs: list[dict], total_windows: int):
        from nyud.baselines.features.cnn import SmallCNN, SmallCNNConfig

        if not total_windows:
            raise UserError("no training region is large enough for a CNN window (>= 20 px)",
                            field="train", expected="annotated regions", got=0)
        x = np.concatenate([d["windows"] for d in inputs])
        y = np.concatenate([d["window_labels"] for d in inputs])
        cfg = SmallCNNConfig(epochs=self.config.cnn_epochs, hidden=self.config.cnn_hidden,
                             seed=self.config.seed)
        return SmallCNN(cfg).fit(x, y), int(len(x))

    def _window_pick(self, counts: list[int]) -> list[np.ndarray | None]:
        """Per frame, the CNN training windows kept (indices into the frame's windows): all, or
        ``cnn_max_windows`` drawn uniformly over all frames' windows (one seeded draw)."""
        total = int(sum(counts))
        if total <= self.config.cnn_max_windows:
            return [None] * len(counts)
        rng = np.random.default_rng(self.config.seed)
        keep = np.sort(rng.choice(total, self.config.cnn_max_windows, replace=False))
        starts = np.concatenate([[0], np.cumsum(counts)])
        return [keep[(keep >= a) & (keep < b)] - a for a, b in zip(starts[:-1], starts[1:])]

    def _map_frames(self, client, fn, jobs: list[tuple], what: str) -> list:
        """``[fn(self, *job) for job in jobs]``, on the dask ``client`` (the model is sent once) or
        here; in job order either way, so the result does not depend on the workers."""
        import sys

        if not jobs:  # (e.g. every frame served by the fit cache)
            return []
        t0 = time.perf_counter()

        def log(done: int) -> None:  # every tenth of the frames: the report and (verbose) stderr
            if done != len(jobs) and done % max(1, len(jobs) // 10):
                return
            self._report["progress"] = {"step": what, "frames_done": done, "frames": len(jobs),
                                        "wall_seconds": time.perf_counter() - t0}
            self._write_report()
            if self.config.verbose and len(jobs) >= 8:
                print(f"{self.name} {what}: {done}/{len(jobs)} frames ({time.perf_counter() - t0:.0f} s wall)",
                      file=sys.stderr, flush=True)

        if client is None:
            out = []
            for job in jobs:
                out.append(fn(self, *job))
                log(len(out))
            return out
        from dask.distributed import as_completed

        shared, self.shared = self.shared, None  # (None on this path: the memo stays here)
        model_ = client.scatter(self, broadcast=True, hash=False)
        self.shared = shared
        futures = [client.submit(fn, model_, *job, pure=False) for job in jobs]
        index = {f.key: i for i, f in enumerate(futures)}
        out: list = [None] * len(jobs)
        for done, future in enumerate(as_completed(futures), 1):
            out[index[future.key]] = future.result()
            future.release()
            log(done)
        return out

    def fit(self, train: TrainingSet) -> None:
        cfg = self.config
        if cfg.workers > 1 or cfg.scheduler:
            from nyud.parallel import dask_client

            # a training runs for hours on a shared machine: dask_client gives a local cluster
            # patient timeouts (nyud.parallel.PATIENT_LOCAL_TIMEOUTS; seen before them: the
            # client's connection to the scheduler dropped, "Connection timed out", at load 28)
            with dask_client(cfg.workers, cfg.scheduler or None) as client:
                self._fit(train, client)
        else:
            self._fit(train, None)

    def _fit(self, train: TrainingSet, client) -> None:
        cfg = self.config
        t0, c0 = time.perf_counter(), time.process_time()
        ids = list(train.frame_ids)
        if cfg.max_train_frames:
            ids = ids[: cfg.max_train_frames]
        self._report = {"method": self.name, "workers": cfg.workers, "scheduler": cfg.scheduler or None,
                        "status": "running", "phases": {}, "validation": {"runs": []}}
        camera = train.camera
        disk = self._fit_cache(train, camera)
        learned = None if disk is None else disk.get_learned(ids)
        if learned is not None:  # steps 1-2 of an earlier fit on the same frames (fit_cache)
            ids = list(learned["ids"])
            self._set_learned(learned)
            self._phase("frame_inputs", t0, c0, frames=len(ids), cached=True)
            self._phase("boundary_and_semantic_training", time.perf_counter(), time.process_time(), cached=True)
        else:
            requested = ids
            # 1. per frame, the CNN windows there are (no geometry), then the training inputs of
            # the boundary classifier and of the semantic features; the frames' geometry is not kept
            counts = self._map_frames(client, _window_count, [(train.load, fid, camera) for fid in ids],
                                      "window count")
            annotated = [i for i, c in enumerate(counts) if c is not None]
            ids = [ids[i] for i in annotated]
            counts = [counts[i] for i in annotated]
            if len(ids) < 2:
                raise UserError("global tree cutting needs at least 2 annotated training frames",
                                field="train", expected=">= 2", got=len(ids))
            picks = self._window_pick(counts)
            inputs = self._map_frames(client, _training_inputs,
                                      [(train.load, fid, camera, i, pick)
                                       for i, (fid, pick) in enumerate(zip(ids, picks))],
                                      "boundary / semantic inputs")
            self._phase("frame_inputs", t0, c0, frames=len(ids))
            t1, c1 = time.perf_counter(), time.process_time()
            self._fit_boundary(inputs)
            self._fit_semantic(inputs, int(sum(counts)))
            del inputs
            self._phase("boundary_and_semantic_training", t1, c1)
            if disk is not None:
                disk.put_learned(requested, ids, self._learned_state())
        # 2. per frame (in parallel): its trees with their features and surrogate targets
        t1, c1 = time.perf_counter(), time.process_time()
        kinds = ["gtseg"] if self.trees == "gtseg" else ["seg"]
        if self.trees == "seg+gt":
            kinds.append("gt")
        frames = [None] * len(ids) if disk is None else [disk.get_frame(fid, kinds, self.loss) for fid in ids]
        todo = [i for i, f in enumerate(frames) if f is None]
        computed = self._map_frames(client, _training_trees, [(train.load, ids[i], camera, tuple(kinds)) for i in todo],
                                    "trees, features, surrogate labels")
        for i, frame in zip(todo, computed):
            frames[i] = frame
            if disk is not None:
                disk.put_frame(ids[i], kinds, self.loss, frame)
        del computed
        self._phase("trees_features_targets", t1, c1, cached_frames=len(ids) - len(todo))
        raws, targets, owners, kinds_of, cubs, truths = [], [], [], [], [], []
        for fi, frame in enumerate(frames):
            for kind, tree, raw, target, cub in frame["items"]:
                raws.append((tree, raw))
                targets.append(target)
                owners.append(fi)
                kinds_of.append(kind)
                truths.append((frame["truth"], (tree, raw)))
                if kind != "gt":
                    cubs.append(cub)
        del frames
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
        self._report.update({"train_frames": len(ids), "train_trees": len(examples),
                             "train_cub_mean": float(np.nanmean(cubs)),
                             "train_nodes_mean": float(np.mean([e.num_nodes for e in examples])),
                             "phi_scale": self.phi_scale_})
        self._open_checkpoints(examples, targets)
        t1, c1 = time.perf_counter(), time.process_time()
        self.c_, self.validation_, start = self._choose_c(examples, targets, owners, kinds_of, truths,
                                                          len(ids), client)
        self._phase("slack_weight_choice", t1, c1)
        t1, c1 = time.perf_counter(), time.process_time()
        result = self._bcfw(examples, targets, self.c_, client=client, start=start, stage="final")
        self._phase("final_bcfw", t1, c1)
        self.w_ = result.w
        self._report.update({"status": "done", "bcfw": result.report(), "slack_weight": self.c_,
                             "lambda_bcfw": 1.0 / self.c_, "validation": self.validation_,
                             "wall_seconds": time.perf_counter() - t0,
                             "main_process_cpu_seconds": time.process_time() - c0})
        self._report.pop("bcfw_running", None)
        self._report.pop("progress", None)
        self.report_ = {k: v for k, v in self._report.items()}
        self._write_report()

    # -- the training report (JSON next to the model, rewritten as training goes) -------------
    #: where :meth:`fit` writes its training report as it goes (``nyud baseline fit`` sets it to
    #: the model's path with the suffix ``.training.json``); None: not written
    training_report_path = None
    #: where :meth:`fit` keeps its BCFW checkpoints (module docstring; ``nyud baseline fit`` sets
    #: it to the model's path with the suffix ``.checkpoint`` and removes it once the model is
    #: saved); None: no checkpoints
    checkpoint_dir = None
    _checkpoint_folder = None

    def _open_checkpoints(self, examples, targets) -> None:
        """Point the BCFW runs at ``checkpoint_dir`` for these inputs: its ``key.json`` holds
        their digest, and the checkpoints of other inputs are removed first."""
        self._checkpoint_folder = None
        if self.checkpoint_dir is None:
            return
        from dataclasses import asdict
        from pathlib import Path

        from nyud.io import atomic_write_text

        settings = {k: v for k, v in asdict(self.config).items() if k not in self.execution_keys}
        key = bcfw_inputs_key(self.name, settings, self.phi_scale_, examples, targets)
        folder = Path(self.checkpoint_dir)
        marker = folder / "key.json"
        try:
            known = json.loads(marker.read_text()).get("key") if marker.is_file() else None
        except (OSError, ValueError, AttributeError):
            known = None
        if known != key:
            for old in folder.glob("bcfw-*.npz"):  # another training's state: never resumed
                old.unlink()
            folder.mkdir(parents=True, exist_ok=True)
            atomic_write_text(marker, json.dumps({"method": self.name, "key": key}) + "\n")
        self._checkpoint_folder = folder

    def _fit_cache(self, train: TrainingSet, camera):
        """The fit's disk entries (:class:`.fit_cache.FitCache`), or None: no cache, or a training
        set without a content hash to name its frames by."""
        from nyud.baselines.segmentation.fit_cache import FitCache, feature_settings

        content = getattr(train.info, "content_hash", "")
        if self.cache is None or getattr(self.cache, "directory", None) is None or not content:
            return None
        return FitCache(self.cache, content, _camera_key(camera), self.features,
                        feature_settings(self.config, self.execution_keys))

    def _phase(self, name: str, t0: float, c0: float, **extra) -> None:
        self._report["phases"][name] = {"wall_seconds": time.perf_counter() - t0,
                                        "main_process_cpu_seconds": time.process_time() - c0, **extra}
        self._write_report()

    def _write_report(self) -> None:
        if self.training_report_path is None:
            return
        from nyud.io import atomic_write_text

        atomic_write_text(self.training_report_path, json.dumps(self._report, indent=1, default=float) + "\n")

    def _to_example(self, tree: SegmentationTree, raw) -> CutExample:
        f_reg, f_sem, edges, f_pair = raw
        pair = self.std_pair_(f_pair) if len(f_pair) else np.zeros((0, len(rp.PAIR_COLUMNS)))
        s = 1.0 / self.phi_scale_
        return CutExample(tree.parent, s * self.std_reg_(f_reg), s * self.std_sem_(f_sem), edges, s * pair)

    def _bcfw(self, examples, targets, c, *, client=None, start=None, stage: str = "final"):
        import sys

        from nyud.baselines.learning.bcfw import DualState

        cfg = self.config
        model = self._model()
        # the batch does not depend on the workers, so any number of them trains the same w
        bcfw_cfg = BCFWConfig(slack_weight=c, max_passes=cfg.max_passes, gap_tolerance=cfg.gap_tolerance,
                              batch_size=max(1, cfg.bcfw_batch), seed=cfg.seed)
        t0, c0 = time.perf_counter(), time.process_time()
        running = {"stage": stage, "slack_weight": c, "blocks": len(examples),
                   "warm_start": isinstance(start, DualState), "passes": []}
        self._report["bcfw_running"] = running

        def progress(rec):
            if cfg.verbose:
                print(f"{self.name} BCFW {stage} C={c:g} blocks={len(examples)} pass {rec.epoch}: primal "
                      f"{rec.primal:.6g} dual {rec.dual:.6g} gap {rec.gap:.6g} inexact {rec.inexact_oracles} "
                      f"({time.perf_counter() - t0:.0f} s wall, {time.process_time() - c0:.0f} CPU s "
                      "in this process)", file=sys.stderr, flush=True)

        def on_pass(rec):
            running["passes"].append({**{k: float(v) if isinstance(v, np.floating) else v
                                         for k, v in vars(rec).items()},
                                      "wall_seconds_so_far": time.perf_counter() - t0})
            self._write_report()

        oracles = DaskOracles(model, examples, targets, client) if client is not None else None
        save, resume = None, None
        if self._checkpoint_folder is not None:
            path = self._checkpoint_folder / f"bcfw-{stage}-C{c:g}.npz"
            save = partial(save_checkpoint, path)
            if path.is_file():
                resume = load_checkpoint(path)
                running["resumed"] = {"at_pass": resume.epoch, "seconds_before": resume.seconds}
                self._report.setdefault("resumed", []).append({"stage": stage, "slack_weight": c,
                                                               **running["resumed"]})
                print(f"{self.name}: BCFW {stage} C={c:g} continues at pass {resume.epoch} "
                      f"({resume.seconds:.0f} s of it done before) from {path}", file=sys.stderr, flush=True)
        result = fit_bcfw(model, examples, targets, bcfw_cfg, progress=progress, on_pass=on_pass,
                          oracles=oracles, start=start if isinstance(start, DualState) else None,
                          checkpoint=save, resume=resume)
        self._report.pop("bcfw_running", None)
        return result

    def _choose_c(self, examples, targets, owners, kinds, truths, n_frames, client=None):
        """The slack weight with the best validation coverage; BCFW on the fit part per candidate,
        each candidate warm-started from the previous one's dual point (``warm_start``), and the
        chosen one's dual point (its blocks, the rest at the start) for the final training."""
        from nyud.metrics.coverage import coverage_scores

        grid = _floats(self.config.slack_weights, "slack_weights")
        if len(grid) == 1:
            return grid[0], {"chosen": grid[0], "grid": list(grid), "scores": None}, None
        rng = np.random.default_rng(self.config.seed)
        n_val = max(1, int(round(self.config.validation_fraction * n_frames)))
        val_frames = set(rng.permutation(n_frames)[:n_val].tolist())
        fit_idx = [i for i, o in enumerate(owners) if o not in val_frames]
        val_idx = [i for i, o in enumerate(owners) if o in val_frames and kinds[i] != "gt"]
        scores, states, runs = [], [], self._report["validation"]["runs"]
        self._report["validation"].update({"grid": list(grid), "validation_frames": sorted(val_frames)})
        model = self._model()
        start = None
        for c in grid:
            result = self._bcfw([examples[i] for i in fit_idx], [targets[i] for i in fit_idx], c,
                                client=client, start=start, stage="validation")
            if self.config.warm_start:
                start = result.state
            states.append(result.state)
            covs = []
            for i in val_idx:
                truth, (tree, _) = truths[i]
                labels = model.inference(examples[i], result.w).labels
                covs.append(coverage_scores(instance_map(tree, labels), truth).weighted)
            scores.append(float(np.nanmean(covs)) if covs else float("nan"))
            runs.append({"slack_weight": c, "weighted_coverage": scores[-1], "bcfw": result.report()})
            self._write_report()
        best_i = int(np.nanargmax(scores)) if np.any(np.isfinite(scores)) else 0
        best = grid[best_i]
        final_start = states[best_i].spread(fit_idx, len(examples)) if self.config.warm_start else None
        return best, {"chosen": best, "grid": list(grid), "weighted_coverage": scores,
                      "validation_frames": sorted(val_frames), "runs": runs,
                      "warm_start": self.config.warm_start}, final_start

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
    def _learned_state(self) -> dict:
        """The learned parts of the features (fit steps 1-2) as arrays: the boundary classifier
        (skops bytes) and the SIFT codebook or the small CNN (none for a user's ONNX model)."""
        out = {"boundary": estimator_bytes(self.boundary_.model_)}
        if self.features == "sift":
            out["codebook"] = self.codebook_.atoms
        elif not self.config.cnn_model:
            out["cnn"] = self.cnn_.to_arrays()
        return out

    def _set_learned(self, state: dict) -> None:
        """Restore what :meth:`_learned_state` gives (from a saved model or the fit cache)."""
        from nyud.baselines.features.boundaries import BoundaryClassifier, BoundaryClassifierConfig

        self.boundary_ = BoundaryClassifier(BoundaryClassifierConfig(rounds=self.config.boundary_rounds))
        self.boundary_.model_ = load_estimator(np.asarray(state["boundary"], np.uint8).tobytes(),
                                              field="state.boundary")
        if self.features == "sift":
            from nyud.baselines.features.sift import SiftCodebook

            self.codebook_ = SiftCodebook(atoms=np.asarray(state["codebook"], np.float32))
        elif not self.config.cnn_model:
            from nyud.baselines.features.cnn import SmallCNN, SmallCNNConfig

            self.cnn_ = SmallCNN.from_arrays(state["cnn"], SmallCNNConfig(hidden=self.config.cnn_hidden))

    def state(self) -> dict:
        return {"w": self.w_, "c": self.c_, "d_sem": self.d_sem_, **self._learned_state(),
                "std_reg": [self.std_reg_.mean, self.std_reg_.std],
                "std_sem": [self.std_sem_.mean, self.std_sem_.std],
                "std_pair": [self.std_pair_.mean, self.std_pair_.std], "phi_scale": self.phi_scale_,
                "report": json.dumps(self.report_, default=float)}

    def set_state(self, state: dict) -> None:
        self.w_ = np.asarray(state["w"], np.float64)
        self.c_ = float(state["c"])
        self.d_sem_ = int(state["d_sem"])
        self._set_learned(state)
        self.std_reg_ = Standardiser(*map(np.asarray, state["std_reg"]))
        self.std_sem_ = Standardiser(*map(np.asarray, state["std_sem"]))
        self.std_pair_ = Standardiser(*map(np.asarray, state["std_pair"]))
        self.phi_scale_ = float(state.get("phi_scale", 1.0))  # (models saved before it: unscaled)
        self.report_ = json.loads(state["report"])
        expected = self._model().size
        if self.w_.size != expected:
            raise ValueError(f"weights have {self.w_.size} entries, the model needs {expected}")


#: CNN training windows per large-enough region: the box at scale 1 and each training scale, each
#: also mirrored (:func:`nyud.baselines.features.windows.region_windows` with ``train=True``)
_TRAIN_WINDOWS = 2 * (1 + len(WindowConfig().train_scales))


def bcfw_inputs_key(name: str, settings: dict, phi_scale: float, examples, targets) -> str:
    """SHA-256 of everything a BCFW run of :meth:`GlobalTreeCut.fit` depends on: the method,
    its result-changing settings, the feature scale, and every example's and target's arrays."""
    from nyud.baselines.cache import array_digest, cache_key

    arrays = []
    for x, y in zip(examples, targets):
        arrays += [x.parent, x.f_reg, x.f_sem, x.edges, x.f_pair, np.array([x.complete]), y.labels,
                   np.array([y.offset])]
        block = y.coverage
        arrays += [None] if block is None else [block.iou, block.theta, block.theta_none, *block.candidates]
    return cache_key("bcfw-inputs", code_version=1, config={"method": name, "settings": settings,
                                                          "phi_scale": phi_scale,
                                                          "losses": [y.loss for y in targets]},
                     inputs=[array_digest(arrays)])


def _window_regions(truth: np.ndarray, truth_class: np.ndarray) -> list[int]:
    """The ground-truth regions with a class and a window (tight box not under 20×20)."""
    return [g for g in range(1, int(truth.max()) + 1)
            if int(truth_class[g]) and region_box(truth == g) is not None]


def _window_count(model: GlobalTreeCut, load, frame_id: str, camera) -> int | None:
    """Training step 1 (a dask task): the frame's CNN training windows (None: not annotated)."""
    sample = load(frame_id)
    if sample.annotation is None:
        return None
    if model.features != "cnn" or model.config.cnn_model:
        return 0
    sample, _ = scaled_sample(sample, camera, model.config.work_scale)
    a = sample.annotation
    truth, truth_class = region_classes(a.labels, a.instances, a.names)
    return _TRAIN_WINDOWS * len(_window_regions(truth, truth_class))


def _training_inputs(model: GlobalTreeCut, load, frame_id: str, camera, index: int,
                     pick: np.ndarray | None) -> dict:
    """Training step 2 (a dask task): the boundary classifier's training pixels of the frame (its
    own seeded draw), and its semantic inputs: SIFT descriptors, or the CNN training windows
    ``pick`` (indices into the frame's windows; None: all) with their classes."""
    from nyud.baselines.features.boundaries import sample_training_pixels

    cfg = model.config
    base = model._frame_base(load(frame_id), camera)

    def pixels():
        rng = np.random.default_rng([cfg.seed, index])
        return sample_training_pixels(base.cues, base.truth, pixels=cfg.boundary_pixels, rng=rng)

    out = {"pixels": _memo(model.shared, ("pixels", _Same(base), index, cfg.boundary_pixels, cfg.seed),
                           pixels)}
    if model.features == "sift":
        from nyud.baselines.features.sift import region_descriptors

        out["sift"] = _memo(model.shared, ("descriptors", _Same(base), cfg.sift_step),
                            lambda: region_descriptors(base.rgb, base.truth, step=cfg.sift_step)[1])
    elif not cfg.cnn_model:
        key = ("windows", _Same(base), None if pick is None else pick.tobytes())
        out["windows"], out["window_labels"] = _memo(model.shared, key, lambda: _cnn_windows(base, pick))
    return out


def _cnn_windows(base: FrameBase, pick: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """The frame's masked training windows (§5.9.3 augmentation, downsampled to 61 px) of its
    classed ground-truth regions, in region order, only those in ``pick``; and their classes."""
    from nyud.baselines.features.cnn import downsample

    wins, labels = [np.zeros((0, 61, 61, 3), np.float32)], []
    image_mean = np.asarray(base.rgb, np.float32).reshape(-1, 3).mean(axis=0)
    for k, g in enumerate(_window_regions(base.truth, base.truth_class)):
        local = np.arange(_TRAIN_WINDOWS) if pick is None else (
            pick[(pick >= k * _TRAIN_WINDOWS) & (pick < (k + 1) * _TRAIN_WINDOWS)] - k * _TRAIN_WINDOWS)
        if local.size == 0:
            continue
        w = region_windows(base.rgb, base.truth == g, "masked", train=True, image_mean=image_mean)
        wins.append(downsample(w[local], 61))
        labels += [int(base.truth_class[g])] * int(local.size)
    return np.concatenate(wins), np.asarray(labels, np.int64)


def _training_trees(model: GlobalTreeCut, load, frame_id: str, camera, kinds: tuple[str, ...]) -> dict:
    """Training step 3 (a dask task): the frame's trees (``kinds``) with their features and
    surrogate targets, and its ground truth (the frame's geometry is dropped)."""
    base = model._frame_base(load(frame_id), camera)
    default = INST20.index("prop") + 1
    items = []
    for kind in kinds:
        tree, raw = model._raw_example(base, kind)
        loss = "hamming" if kind == "gt" or model.loss == "hamming" else "coverage"
        target, cub = _memo(model.shared, ("target", _Same(tree), loss, default),
                            partial(surrogate_target, tree, base.truth, base.truth_class, loss,
                                    default_class=default))
        items.append((kind, tree, raw, target, cub))
    return {"truth": base.truth, "items": items}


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
