"""Chapter 6's registered methods: stage 1, stage 2 on given exemplars, the two-stage and joint models.

======================================  ========  ===============================================
name                                    task      method
======================================  ========  ===============================================
``instance-exemplar-subselection``      instance  exemplar subselection (§6.1.1, Table 6.3): the
                                                  UCM tree of the learned RGB-D boundary map,
                                                  region features, the tree cut with class-
                                                  cardinality potentials and the incomplete tree
                                                  constraint, trained by BCFW with the Hamming
                                                  loss on the coverage+purity targets of
                                                  :mod:`~nyud.baselines.instance.exemplars`
``instance-exemplar-superpixels-input`` instance  Table 6.4 "Input": the eq. 6.8 exemplars of the
                                                  ground-truth regions (needs ground truth)
``instance-exemplar-superpixels``       instance  Table 6.4: those exemplars' SLIC superpixels
                                                  assigned by the stage-2 CRF (§6.1.2)
``instance-exemplar-pixels-input``      instance  the same inputs (Table 6.4 "Pixels" row)
``instance-exemplar-pixels``            instance  stage 2 with every pixel a site (Table 6.4)
``instance-exemplar-two-stage``         instance  stage 1, then the SLIC superpixels assigned to
                                                  the selected exemplars (Table 6.5 "Two-Stage")
``instance-exemplar-joint-uap``         instance  joint model (eq. 6.9) over SLIC superpixels,
                                                  every tree node an exemplar, weights of the two
                                                  stages (piecewise, §6.4), exemplar-label pruning
                                                  (§6.3.1), MPLP (Appendix A) ("Joint (U+A+P)")
``instance-exemplar-joint-ua``          instance  the same without the pairwise term ("Joint (U+A)")
======================================  ========  ===============================================

**Working resolution.** Every method runs at ``work_scale`` (1 = the frame's resolution, the
protocol; smaller values are a reduced protocol and must be stated):
:mod:`~nyud.baselines.instance.frames` resizes each frame first, and the prediction (a region
map at the working resolution) is resized nearest-neighbour back to the frame's size. The SLIC
superpixel count ``slic_segments`` is per full-resolution frame and scales with
``work_scale²``, so a superpixel covers the same part of the scene at every working resolution.

**Validation (never the test split).** A seeded random ``validation_fraction`` of the training
frames is held out; every model part trains on the rest. Eq. 6.8's ``τ`` (from ``tau_grid``) is
chosen by the weighted coverage of the stage-2 assignment on the held-out frames, of the
exemplars the method uses at test time (the stage-1 cut for the two-stage and joint models, the
eq. 6.8 exemplars for the Table 6.4 rows); the §6.4 scale factors of the joint model (exemplar
and, for U+A+P, pairwise, from ``exemplar_scale_grid`` × ``pairwise_scale_grid``; the pixel term
is the unit) by the weighted coverage of joint inference on the held-out frames. The choices and
scores are in the training report. Nothing is retrained on the held-out frames.

**Shared trained parts (memoised).** With a cache (``nyud baseline --cache DIR``, which
``nyud reproduce`` always passes: its jobs share ``cache/baseline-features``), the trained
parts several methods have in common are stored there, as packed arrays + JSON (no pickles),
under keys naming everything they depend on (:func:`~nyud.baselines.cache.cache_key`: every
annotated training frame's content and annotation hash, the camera, the settings the part
reads, :data:`TRAINING_CACHE_VERSION`): ``stage1`` (the boundary classifier, the standardisation
and the stage-1 weights), ``stage2`` (the stage-2 weights for every ``τ`` of the grid, per site
kind) and ``pruner`` (the §6.3 pruners). A job whose parts are all stored prepares only its
held-out validation frames (for its own ``τ`` and scale choices, which depend on the method)
and none of the others; the results are those of training from scratch (the parts are
deterministic; ``tests/test_instance_methods.py`` checks it). The report lists the parts read
from the cache (``memoised_parts``).

**Classes** are ``inst20``. Stage 2 needs each exemplar's class (eq. 6.6): for the stage-1
selection it is the cut's class; for the eq. 6.8 exemplars at test time (Table 6.4, where the
ground-truth regions but not their classes reach ``predict``) it is the class maximising the
stage-1 exemplar potential ``W^{ex}_k · f_m`` (eq. 6.10).
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from nyud.baselines.features.boundaries import BoundaryClassifier, BoundaryClassifierConfig
from nyud.baselines.geometry.scene import GeometryConfig
from nyud.baselines.geometry.work_scale import resize_nearest
from nyud.baselines.instance.exemplars import (
    exemplar_overlaps,
    pixel_assignment_selection,
    pixel_assignment_targets,
    subselection_targets,
    target_classes,
)
from nyud.baselines.instance.frames import (
    INST20,
    REGION_FEATURES,
    ExemplarFrame,
    exemplar_frame,
    prepare_frames,
    region_features,
    scaled_arrays,
    validation_split,
)
from nyud.baselines.instance.subselection import SubselectionInput, SubselectionModel
from nyud.baselines.interface import Baseline, FramePrediction, Sample, TrainingSet
from nyud.baselines.learning.bcfw import BCFWConfig, fit_bcfw
from nyud.errors import UserError
from nyud.metrics.cub import SegmentationTree

__all__ = ["INST20", "REGION_FEATURES", "region_features", "cut_instances", "ExemplarConfig",
           "TwoStageConfig", "JointConfig", "ExemplarSubselection", "ExemplarTwoStage",
           "ExemplarSuperpixels", "ExemplarSuperpixelsInput", "ExemplarPixels", "ExemplarPixelsInput",
           "ExemplarJointUAP", "ExemplarJointUA"]


def _floats(text: str, field: str) -> tuple[float, ...]:
    try:
        out = tuple(float(v) for v in str(text).split(",") if v.strip())
    except ValueError:
        out = ()
    if not out:
        raise UserError("expected comma-separated numbers", field=field, expected="e.g. 0.5,1,2", got=text)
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


def node_masks(tree: SegmentationTree, nodes: np.ndarray) -> np.ndarray:
    """``(len(nodes), H, W)`` bool pixel masks of tree nodes."""
    a = tree.ancestor_matrix()[np.asarray(nodes, dtype=np.int64)].toarray().astype(bool)  # (S, R)
    return a[:, np.asarray(tree.leaf_map)]


def exemplar_instances(tree: SegmentationTree, nodes: np.ndarray, classes: np.ndarray
                       ) -> tuple[np.ndarray, dict[int, int]]:
    """``(regions, {id: class})`` of possibly overlapping exemplars (the eq. 6.8 pool is
    structureless): larger exemplars are painted first, so a pixel in two goes to the smaller."""
    nodes = np.asarray(nodes, dtype=np.int64)
    out = np.zeros(np.asarray(tree.leaf_map).shape, np.uint16)
    if nodes.size == 0:
        return out, {}
    masks = node_masks(tree, nodes)
    order = np.argsort(-masks.reshape(nodes.size, -1).sum(axis=1), kind="stable")
    for j in order:
        out[masks[j]] = j + 1
    present = set(np.unique(out).tolist()) - {0}
    return out, {int(j + 1): int(classes[j]) for j in range(nodes.size) if j + 1 in present}


def slic_superpixels(rgb: np.ndarray, segments: int, compactness: float, seed: int = 0) -> np.ndarray:
    """``(H, W)`` SLIC superpixels (scikit-image), relabelled 0..N-1."""
    from skimage.segmentation import slic

    sp = slic(np.asarray(rgb), n_segments=max(2, int(segments)), compactness=compactness, start_label=0,
              channel_axis=-1)
    return np.unique(sp, return_inverse=True)[1].reshape(sp.shape).astype(np.int64)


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


#: version of the memoised trained parts (module docstring): bump it when their computation changes
TRAINING_CACHE_VERSION = 1
#: settings that say how a part is computed (scheduling), not what it is: not in its key
_SCHEDULING = ("workers", "scheduler")


class DeferredFrames(Sequence):
    """Training frames prepared (together, frame-parallel) only when one of them is first used:
    a job whose trained parts are all memoised never prepares its fit frames."""

    def __init__(self, make, frame_ids) -> None:
        self._make, self.frame_ids, self._items = make, list(frame_ids), None

    def __len__(self) -> int:
        return len(self.frame_ids)

    def _all(self) -> list:
        if self._items is None:
            self._items = self._make(self.frame_ids)
        return self._items

    def __getitem__(self, i):
        return self._all()[i]

    def __iter__(self):
        return iter(self._all())

    def subset(self, index) -> DeferredFrames:
        return DeferredFrames(self._make, [self.frame_ids[i] for i in index])


def _frame_ids(frames, index) -> list[str]:
    if isinstance(frames, DeferredFrames):
        return [frames.frame_ids[i] for i in index]
    return [frames[i].frame_id for i in index]


def _subset(frames, index):
    return frames.subset(index) if isinstance(frames, DeferredFrames) else [frames[i] for i in index]


# ----------------------------------------------------------------------------------------------
# configs


@dataclass(frozen=True)
class ExemplarConfig:
    """Flat settings of the chapter-6 methods (``--set KEY=VALUE``); lists are comma-separated.

    ``work_scale`` and ``validation_fraction``: module docstring. ``max_train_frames``: train on
    the first N frames of the split only (0 = all; a reduced protocol must say so).
    """

    work_scale: float = 1.0
    boundary_rounds: int = 30
    boundary_leaves: int = 15
    boundary_pixels: int = 6000
    ucm_thresholds: str = "0.1,0.2,0.3,0.4,0.5,0.6,0.7,0.8,0.9"
    max_count: int = 5
    slack_weight: float = 10.0
    bcfw_passes: int = 20
    ilp_time_limit: float = 30.0
    max_train_frames: int = 0
    validation_fraction: float = 0.3
    normal_window: int = 9
    seed: int = 0
    workers: int = 1
    scheduler: str = ""

    def thresholds(self) -> tuple[float, ...]:
        return _floats(self.ucm_thresholds, "ucm_thresholds")


@dataclass(frozen=True)
class TwoStageConfig(ExemplarConfig):
    """:class:`ExemplarConfig` plus stage 2 (§6.1.2; §6.5.2: SLIC, about 2,000 superpixels per
    full-resolution frame). ``tau_grid``: eq. 6.8's candidate ``τ`` (one value: no choice)."""

    slic_segments: int = 2000
    slic_compactness: float = 10.0
    #: the 2D pixel-to-exemplar distance (Table 6.1) on ``distance_step``-pixel cells (error at
    #: most ``step·√2`` pixels; 1 = exact), scaled with ``work_scale`` (at least 1)
    distance_step: int = 4
    tau_grid: str = "0,0.5,1,2"
    assignment_slack_weight: float = 10.0
    assignment_passes: int = 10


@dataclass(frozen=True)
class JointConfig(TwoStageConfig):
    """:class:`TwoStageConfig` plus joint inference. ``prune`` trains and uses the §6.3.1
    exemplar-label pruner (on the ground-truth regions and the UCM-tree regions) and the §6.3.2
    pixel-to-exemplar pruner; the §6.4 scale grids are searched on the validation frames with
    ``validation_mplp_passes`` MPLP passes."""

    mplp_passes: int = 20
    prune: bool = True
    exemplar_scale_grid: str = "0.5,1,2"
    pairwise_scale_grid: str = "0.5,1,2"
    validation_mplp_passes: int = 10


# ----------------------------------------------------------------------------------------------
# stage 1


class ExemplarSubselection(Baseline):
    """``instance-exemplar-subselection`` (module docstring)."""

    name = "instance-exemplar-subselection"
    task = "instance"
    classes = "inst20"
    summary = "Exemplar subselection: incomplete tree cut with class cardinality, BCFW + Hamming (Table 6.3)"
    Config = ExemplarConfig

    # -- shared pieces --------------------------------------------------------------------------
    def _geometry(self) -> GeometryConfig:
        return GeometryConfig(normal_window=self.config.normal_window, seed=self.config.seed)

    def _model(self) -> SubselectionModel:
        return SubselectionModel(len(INST20), len(REGION_FEATURES), self.config.max_count, complete=False,
                                 time_limit=self.config.ilp_time_limit)

    def _standardised(self, frame: ExemplarFrame) -> SubselectionInput:
        return SubselectionInput(frame.tree.parent, (frame.features - self.mean_) / self.std_)

    def _frame(self, frame, camera) -> ExemplarFrame:
        """The :class:`ExemplarFrame` of a test frame (no annotation)."""
        arrays, _, shape = scaled_arrays(Sample(frame, None), camera, scale=self.config.work_scale,
                                         geometry=self._geometry())
        return exemplar_frame(arrays, None, shape, self.boundary_, self.config.thresholds())

    def _cut_split(self, train: TrainingSet) -> TrainingSet:
        n = self.config.max_train_frames
        return dataclasses.replace(train, frame_ids=list(train.frame_ids)[:n]) if n > 0 else train

    def _boundary(self, model) -> BoundaryClassifier:
        boundary = BoundaryClassifier(BoundaryClassifierConfig(rounds=self.config.boundary_rounds))
        boundary.model_ = model
        return boundary

    def _prepare(self, train: TrainingSet, *, frame_ids=None, fitted: bool = False) -> list[ExemplarFrame]:
        """The annotated training frames (``frame_ids`` of them only: None all); ``fitted``: with
        the boundary classifier already set (else it is trained on the split's frames)."""
        cfg = self.config
        train = self._cut_split(train)
        if frame_ids is not None:
            train = dataclasses.replace(train, frame_ids=list(frame_ids))
        frames, self.boundary_ = prepare_frames(
            train, scale=cfg.work_scale, geometry=self._geometry(),
            boundary_config=BoundaryClassifierConfig(rounds=cfg.boundary_rounds, max_leaf_nodes=cfg.boundary_leaves,
                                                     pixels_per_frame=cfg.boundary_pixels, seed=cfg.seed),
            thresholds=cfg.thresholds(), workers=cfg.workers, scheduler=cfg.scheduler,
            boundary=self.boundary_ if fitted else None)
        if not frames:
            raise UserError("no annotated frames to train on", field="train", expected=">= 1 annotated frame",
                            got=f"{len(train)} frames")
        return frames

    def _cut(self, frame: ExemplarFrame):
        """The stage-1 cut of a frame, once per frame and weights (methods sharing stage 1 reuse it)."""
        import hashlib

        from nyud.baselines.inference.cardinality_cut import solve_cardinality_cut

        key = hashlib.sha1(b"".join(np.ascontiguousarray(a).tobytes()
                                    for a in (self.w_, self.mean_, self.std_))).hexdigest()
        memo = frame.__dict__.setdefault("_cuts", {})
        if key not in memo:
            memo[key] = solve_cardinality_cut(self._model().problem(self._standardised(frame), self.w_),
                                              time_limit=self.config.ilp_time_limit)
        return memo[key]

    def _full_size(self, regions: np.ndarray, frame: ExemplarFrame) -> np.ndarray:
        return resize_nearest(np.asarray(regions, np.uint16), frame.shape)

    def _check_trained(self, attr: str = "w_") -> None:
        if not hasattr(self, attr):
            raise UserError("the model has not been trained", field="model", expected="fit() first", got="untrained")

    # -- training -------------------------------------------------------------------------------
    #: a :class:`~nyud.baselines.cache.FeatureCache` (``nyud baseline --cache``, attached by the
    #: CLI) memoising the trained parts the methods share (module docstring); None: no memo
    cache = None
    #: the memoised parts this method trains (module docstring)
    parts: tuple[str, ...] = ("stage1",)

    def fit(self, train: TrainingSet) -> None:
        if getattr(self.cache, "directory", None) is None:
            self.fit_frames(self._prepare(train))
            return
        keys, annotated = self._part_keys(train)
        stored = {p: self.cache.get(k) for p, k in keys.items()}
        self._memo_keys, self._memo_values = keys, {p: v for p, v in stored.items() if v is not None}
        try:
            if "stage1" not in self._memo_values:
                frames = self._prepare(train)
            else:  # the stored boundary classifier: only the frames a missing part uses are prepared
                self.boundary_ = self._boundary(self._memo_values["stage1"]["boundary"])
                frames = DeferredFrames(lambda ids: self._prepare(train, frame_ids=ids, fitted=True), annotated)
            self.fit_frames(frames)
        finally:
            del self._memo_keys, self._memo_values

    def _part_config(self, part: str) -> dict:
        """The settings a memoised part reads: its stage's config fields (and the site kind)."""
        cls = {"stage1": ExemplarConfig}.get(part, TwoStageConfig)
        out = {f.name: getattr(self.config, f.name) for f in dataclasses.fields(cls) if f.name not in _SCHEDULING}
        if part != "stage1":
            out["sites"] = self.site_kind
        if part == "pruner":
            out["prune"] = self.config.prune
        return out

    def _part_keys(self, train: TrainingSet) -> tuple[dict[str, str], list[str]]:
        """``({part: cache key}, annotated frame ids)``: each key names every annotated training
        frame's content and annotation, the camera, the part's settings and the code version."""
        from nyud.baselines.cache import annotation_content_hash, cache_key, frame_content_hash

        train = self._cut_split(train)
        annotated, inputs = [], []
        for fid in train.frame_ids:
            sample = train.load(fid)
            if sample.annotation is None:
                continue
            annotated.append(fid)
            inputs.append(f"{frame_content_hash(sample.frame)}:{annotation_content_hash(sample.annotation)}")
        if not annotated:
            raise UserError("no annotated frames to train on", field="train", expected=">= 1 annotated frame",
                            got=f"{len(train)} frames")
        camera = json.dumps(dataclasses.asdict(train.camera), default=lambda a: np.asarray(a).tolist(),
                            sort_keys=True)
        keys = {p: cache_key(f"instance-exemplar-{p}", code_version=TRAINING_CACHE_VERSION,
                             config={"settings": self._part_config(p), "camera": camera}, inputs=inputs)
                for p in self.parts}
        return keys, annotated

    def _memo(self, part: str, compute):
        """``compute()`` (a packable dict), or the stored value of ``part`` (module docstring)."""
        values = getattr(self, "_memo_values", None)
        if values is not None and part in values:
            self.report_.setdefault("memoised_parts", []).append(part)
            return values[part]
        value = compute()
        keys = getattr(self, "_memo_keys", None)
        if keys is not None and part in keys:
            self.cache.put(keys[part], value)
        return value

    def fit_frames(self, frames) -> tuple[list[ExemplarFrame], list[ExemplarFrame]]:
        """Train on prepared frames (the boundary classifier already set; or
        :class:`DeferredFrames`); returns ``(fit, validation)``."""
        fit_idx, val_idx = validation_split(len(frames), self.config.validation_fraction, self.config.seed)
        self.report_ = {"frames": len(frames), "fit_frames": _frame_ids(frames, fit_idx),
                        "validation_frames": _frame_ids(frames, val_idx),
                        "work_scale": self.config.work_scale}
        fit, val = _subset(frames, fit_idx), _subset(frames, val_idx)
        self._fit_stage1(fit)
        self._fit_rest(fit, val)
        return fit, val

    def _fit_rest(self, fit: list[ExemplarFrame], val: list[ExemplarFrame]) -> None:
        """Further parts (stage 2, pruning, validation) of the subclasses."""

    def _fit_stage1(self, frames: list[ExemplarFrame]) -> None:
        part = self._memo("stage1", lambda: self._train_stage1(frames))
        self.w_, self.mean_, self.std_ = (np.asarray(part[k], np.float64) for k in ("w", "mean", "std"))
        self.report_.update(part["report"])

    def _train_stage1(self, frames: list[ExemplarFrame]) -> dict:
        cfg = self.config
        targets = []
        for f in frames:
            ov = exemplar_overlaps(f.tree, f.truth)
            sel = subselection_targets(f.tree.parent, ov)
            targets.append(target_classes(ov, f.truth_class[ov.gt_ids], sel))
        stacked = np.vstack([f.features for f in frames])
        self.mean_ = stacked.mean(axis=0)
        self.std_ = np.where(stacked.std(axis=0) > 1e-9, stacked.std(axis=0), 1.0)
        self.mean_[0], self.std_[0] = 0.0, 1.0  # keep the bias column
        xs = [self._standardised(f) for f in frames]
        t0 = time.process_time()
        result = fit_bcfw(self._model(), xs, targets,
                          BCFWConfig(slack_weight=cfg.slack_weight, max_passes=cfg.bcfw_passes, seed=cfg.seed))
        return {"boundary": self.boundary_.model_, "w": result.w, "mean": self.mean_, "std": self.std_,
                "report": {"gap": float(result.gap), "passes": int(result.passes),
                           "stage1_cpu_seconds": time.process_time() - t0,
                           "targets_selected": int(sum(int((t > 0).sum()) for t in targets))}}

    # -- prediction ----------------------------------------------------------------------------
    def predict(self, frame, *, camera, regions=None) -> FramePrediction:
        self._check_trained(self._trained_attr)
        t0 = time.process_time()
        ef = self._frame(frame, camera)
        truth = None if regions is None else resize_nearest(np.asarray(regions, np.int64), ef.rgb.shape[:2])
        pred = self.predict_exemplar_frame(ef, truth)
        pred.info["cpu_seconds"] = time.process_time() - t0
        return pred

    _trained_attr = "w_"

    def predict_exemplar_frame(self, ef: ExemplarFrame, truth: np.ndarray | None = None) -> FramePrediction:
        """The prediction from an already computed :class:`ExemplarFrame` (``truth``: ground-truth
        regions at the working resolution, for the methods that start from them)."""
        result = self._cut(ef)
        inst, classes = cut_instances(ef.tree, result.labels)
        return FramePrediction(labels=self._full_size(inst, ef), region_classes=classes,
                               info={"nodes": int(ef.tree.num_nodes), "regions": len(classes),
                                     "status": result.status, "inference_seconds": result.seconds})

    # -- state ----------------------------------------------------------------------------------
    def state(self) -> dict:
        return {"w": self.w_, "mean": self.mean_, "std": self.std_, "boundary": self.boundary_.model_,
                "report": dict(self.report_)}

    def set_state(self, state: dict) -> None:
        self.w_ = np.asarray(state["w"], np.float64)
        self.mean_ = np.asarray(state["mean"], np.float64)
        self.std_ = np.asarray(state["std"], np.float64)
        self.boundary_ = self._boundary(state["boundary"])
        self.report_ = dict(state.get("report", {}))


# ----------------------------------------------------------------------------------------------
# stage 2: assignment of sites (superpixels or pixels) to exemplars (§6.1.2)


@dataclass
class Sites:
    """One frame's stage-2 sites: ``site_map`` ``(h, w)`` 0..N-1 and the SLIC superpixels."""

    site_map: np.ndarray
    slic: np.ndarray
    #: the sites' :class:`~nyud.baselines.instance.assignment.SiteTable`, edges and transition
    #: features, once computed
    table: tuple | None = None
    #: the joint model's last ``(key, live exemplars' input, pixel pruning mask)``
    joint_inputs: tuple | None = None


@dataclass(frozen=True, eq=False)
class SiteParts:
    """``()`` -> a frame's ``(SiteTable, edges, transition features)``, built when called (the
    pixel model's :class:`~nyud.baselines.instance.assignment.LazyAssignmentInput`)."""

    method: object
    frame: ExemplarFrame
    sites: Sites

    def __call__(self):
        return self.method._site_table(self.frame, self.sites)


class ExemplarTwoStage(ExemplarSubselection):
    """``instance-exemplar-two-stage``: stage 1 (:class:`ExemplarSubselection`), then the stage-2
    superpixel assignment CRF (:class:`~nyud.baselines.instance.assignment.AssignmentModel`)
    trained on the eq. 6.8 exemplars of the training trees (Table 6.5 "Two-Stage")."""

    name = "instance-exemplar-two-stage"
    summary = "Two-stage exemplar model: subselection, then SLIC superpixel assignment CRF (Table 6.5)"
    Config = TwoStageConfig
    #: stage-2 sites: "superpixels" (SLIC) or "pixels" (every pixel of the working resolution)
    site_kind = "superpixels"
    parts = ("stage1", "stage2")

    def _assignment_model(self):
        from nyud.baselines.instance.assignment import AssignmentModel

        return AssignmentModel(num_classes=len(INST20))

    def _sites(self, frame: ExemplarFrame) -> Sites:
        """The frame's stage-2 sites, once per frame and site settings (methods sharing a frame
        share its SLIC superpixels and their feature table)."""
        cfg = self.config
        key = (self.site_kind, cfg.slic_segments, cfg.slic_compactness, cfg.seed, cfg.work_scale, cfg.distance_step)
        memo = frame.__dict__.setdefault("_sites", {})
        if key not in memo:
            slic = slic_superpixels(frame.rgb, round(cfg.slic_segments * cfg.work_scale ** 2), cfg.slic_compactness,
                                    cfg.seed)
            site_map = np.arange(slic.size, dtype=np.int64).reshape(slic.shape) if self.site_kind == "pixels" else slic
            memo[key] = Sites(site_map, slic)
        return memo[key]

    def _site_input(self, frame: ExemplarFrame, sites: Sites, nodes: np.ndarray, classes: np.ndarray,
                    rows: np.ndarray | None = None):
        """Stage-2 input of the exemplars ``nodes`` (tree nodes) on the sites ``rows`` (None: all):
        features from the sites' leaf table through the tree's ancestor matrix. Superpixel sites'
        table is computed once per frame and kept; pixel sites get a
        :class:`~nyud.baselines.instance.assignment.LazyAssignmentInput` (the same model, its
        features computed block by block when used: a frame's would take about 1 GB)."""
        from nyud.baselines.instance.assignment import (
            AssignmentInput,
            LazyAssignmentInput,
            exemplar_features,
        )

        membership = frame.tree.ancestor_matrix()[np.asarray(nodes, dtype=np.int64)]
        classes = np.asarray(classes, np.int64)
        if self.site_kind == "pixels":
            n = int(sites.site_map.size) if rows is None else len(rows)
            return LazyAssignmentInput(SiteParts(self, frame, sites), membership, classes, n,
                                       None if rows is None else np.asarray(rows, np.int64))
        table, edges, g = self._site_table(frame, sites)
        x = AssignmentInput(exemplar_features(table, membership), classes, edges, g)
        if rows is None:
            return x
        index = np.full(table.num_sites, -1)
        index[rows] = np.arange(len(rows))
        e_ok = (index[edges[:, 0]] >= 0) & (index[edges[:, 1]] >= 0)
        return AssignmentInput(x.features[rows], classes, index[edges[e_ok]], g[e_ok])

    def _site_table(self, frame: ExemplarFrame, sites: Sites):
        """``(SiteTable, edges, transition features)`` of a frame's sites (kept on ``sites``
        except for pixel sites, whose table is as large as the frame's arrays several times)."""
        if sites.table is not None:
            return sites.table
        parts = self._build_site_table(frame, sites)
        if self.site_kind != "pixels":
            sites.table = parts
        return parts

    def _build_site_table(self, frame: ExemplarFrame, sites: Sites):
        from nyud.baselines.instance.assignment import (
            _lab,
            egbs_segments,
            site_table,
            transition_features,
        )

        # the LAB image and the EGBS superpixelations (17 MB at 640x480) are kept on the frame
        # only for pixel sites, whose table is rebuilt at every use; a superpixel table is kept
        memo = frame.__dict__
        lab, egbs = memo.get("_lab"), memo.get("_egbs")
        lab = _lab(frame.rgb) if lab is None else lab
        egbs = egbs_segments(frame.rgb) if egbs is None else egbs
        if self.site_kind == "pixels":
            memo["_lab"], memo["_egbs"] = lab, egbs
        colour = sites.slic if self.site_kind == "pixels" else None
        table = site_table(sites.site_map, frame.tree.leaf_map, frame.rgb, frame.points, frame.normals,
                           frame.plane_map, colour_segments=colour, egbs=egbs, lab=lab,
                           distance_step=max(1, round(self.config.distance_step * self.config.work_scale)),
                           num_leaves=frame.tree.num_nodes)
        edges, g = transition_features(sites.site_map, frame.rgb, frame.prob, frame.points, lab=lab)
        return table, edges, g

    def _training_example(self, frame: ExemplarFrame, sites: Sites, tau: float):
        """``(x, y)`` of one frame for the eq. 6.8 exemplars at ``τ`` (None without classed regions)."""

        ov = exemplar_overlaps(frame.tree, frame.truth)
        cls = frame.truth_class[ov.gt_ids]
        keep = cls > 0
        if not keep.any():
            return None
        chosen = pixel_assignment_selection(ov, tau=tau)
        nodes, label_of_gt = np.unique(chosen[keep], return_inverse=True)
        node_cls = np.zeros(nodes.size, np.int64)
        node_cls[label_of_gt] = cls[keep]
        sel = np.full(chosen.size, -1)
        sel[keep] = label_of_gt
        y_pix = pixel_assignment_targets(frame.truth, ov, sel)
        y = superpixel_majority(sites.site_map, y_pix)
        use = np.flatnonzero(y >= 0)  # train on the sites with a target (§6.1.2)
        return self._site_input(frame, sites, nodes, node_cls, rows=use), y[use]

    def _train_assignment(self, frames, sites, tau: float):
        cfg = self.config
        pairs = [self._training_example(f, s, tau) for f, s in zip(frames, sites)]
        pairs = [p for p in pairs if p is not None]
        if not pairs:
            raise UserError("no training frame has classed ground-truth regions", field="train",
                            expected=">= 1 frame with inst20 regions", got=0)
        return fit_bcfw(self._assignment_model(), [p[0] for p in pairs], [p[1] for p in pairs], BCFWConfig(
            slack_weight=cfg.assignment_slack_weight, max_passes=cfg.assignment_passes, seed=cfg.seed))

    def _test_exemplars(self, frame: ExemplarFrame, tau: float, truth: np.ndarray | None):
        """``(nodes, classes)`` the stage-2 labels at test time: the stage-1 cut's selection."""
        cut = self._cut(frame)
        nodes = np.flatnonzero(cut.labels > 0)
        return nodes, cut.labels[nodes]

    def _assign(self, frame: ExemplarFrame, sites: Sites, nodes, classes, w) -> tuple[np.ndarray, dict[int, int]]:
        """Stage-2 region map (working resolution) and classes of the exemplars ``nodes``."""
        if len(nodes) == 0:
            return np.zeros(frame.rgb.shape[:2], np.uint16), {}
        x = self._site_input(frame, sites, nodes, classes)
        y = self._assignment_model().predict(x, w)
        used = np.unique(y)
        region_of = np.zeros(len(nodes), np.int64)
        region_of[used] = np.arange(1, used.size + 1)
        return region_of[y][sites.site_map].astype(np.uint16), {int(region_of[u]): int(classes[u]) for u in used}

    def _validation_score(self, frames, sites, w, tau) -> float:
        from nyud.metrics.coverage import coverage_scores

        scores = []
        for f, s in zip(frames, sites):
            nodes, classes = self._test_exemplars(f, tau, f.truth)
            inst, _ = self._assign(f, s, nodes, classes, w)
            scores.append(coverage_scores(inst, f.truth).weighted)
        return float(np.mean(scores)) if scores else float("nan")

    def _fit_rest(self, fit, val) -> None:
        self._fit_stage2(fit, val)

    def _fit_stage2(self, fit, val) -> None:
        taus = _floats(self.config.tau_grid, "tau_grid")
        t0 = time.process_time()
        trained_taus = taus[:1] if len(taus) == 1 or not val else taus
        part = self._memo("stage2", lambda: self._train_stage2(fit, trained_taus))
        weights = np.asarray(part["w"], np.float64)
        if len(trained_taus) == 1:
            best, scores = 0, None
        else:
            val_sites = [self._sites(f) for f in val]
            scores = [self._validation_score(val, val_sites, w, t) for w, t in zip(weights, taus)]
            best = int(np.nanargmax(scores)) if np.any(np.isfinite(scores)) else 0
        self.tau_, self.w_assign_ = taus[best], weights[best]
        self.report_.update({"tau": self.tau_, "tau_grid": list(taus), "tau_validation_weighted_coverage": scores,
                             "assignment_gap": float(part["gap"][best]), "sites": self.site_kind,
                             "assignment_inexact_oracles": int(part["inexact_oracles"][best]),
                             "stage2_cpu_seconds": time.process_time() - t0,
                             "stage2_training_cpu_seconds": float(part["cpu_seconds"])})

    def _train_stage2(self, fit, taus) -> dict:
        """The stage-2 weights for each ``τ`` of ``taus`` (rows of ``w``), trained on ``fit``."""
        fit_sites = [self._sites(f) for f in fit]
        t0 = time.process_time()
        trained = [self._train_assignment(fit, fit_sites, t) for t in taus]
        return {"taus": list(taus), "w": np.stack([r.w for r in trained]), "gap": [float(r.gap) for r in trained],
                "inexact_oracles": [int(r.inexact_oracles) for r in trained], "cpu_seconds": time.process_time() - t0}

    _trained_attr = "w_assign_"

    def predict_exemplar_frame(self, ef: ExemplarFrame, truth: np.ndarray | None = None) -> FramePrediction:
        nodes, classes = self._test_exemplars(ef, self.tau_, truth)
        sites = self._sites(ef)
        inst, out_classes = self._assign(ef, sites, nodes, classes, self.w_assign_)
        return FramePrediction(labels=self._full_size(inst, ef), region_classes=out_classes,
                               info={"nodes": int(ef.tree.num_nodes), "exemplars": int(len(nodes)),
                                     "regions": len(out_classes), "sites": int(sites.site_map.max()) + 1})

    def state(self) -> dict:
        return {**super().state(), "w_assign": self.w_assign_, "tau": float(self.tau_)}

    def set_state(self, state: dict) -> None:
        super().set_state(state)
        self.w_assign_ = np.asarray(state["w_assign"], np.float64)
        self.tau_ = float(state.get("tau", 1.0))


class ExemplarSuperpixels(ExemplarTwoStage):
    """``instance-exemplar-superpixels`` (Table 6.4): the eq. 6.8 exemplars of the frame's
    ground-truth regions (at the chosen ``τ``), their SLIC superpixels assigned by stage 2."""

    name = "instance-exemplar-superpixels"
    summary = "Stage-2 superpixel assignment of the eq. 6.8 (ground-truth selected) exemplars (Table 6.4)"
    uses_ground_truth = True

    def _test_exemplars(self, frame: ExemplarFrame, tau: float, truth):
        if truth is None:
            raise UserError("this method starts from the ground-truth regions' exemplars", field="regions",
                            expected="ground-truth regions", got=None)
        ov = exemplar_overlaps(frame.tree, truth)
        if ov.gt_ids.size == 0:
            return np.zeros(0, np.int64), np.zeros(0, np.int64)
        nodes = np.unique(pixel_assignment_selection(ov, tau=tau))
        wex, _ = self._model().split(self.w_)
        scores = self._standardised(frame).features[nodes] @ wex.T       # eq. 6.10 potentials
        return nodes, np.argmax(scores, axis=1) + 1


class ExemplarPixels(ExemplarSuperpixels):
    """``instance-exemplar-pixels`` (Table 6.4): as :class:`ExemplarSuperpixels`, every pixel of the
    working resolution a site (colour features from its SLIC superpixel, Table 6.1 C1)."""

    name = "instance-exemplar-pixels"
    summary = "Stage-2 pixel assignment of the eq. 6.8 (ground-truth selected) exemplars (Table 6.4)"
    site_kind = "pixels"


class ExemplarSuperpixelsInput(ExemplarSuperpixels):
    """``instance-exemplar-superpixels-input`` (Table 6.4 "Input"): the eq. 6.8 exemplars themselves."""

    name = "instance-exemplar-superpixels-input"
    summary = "The eq. 6.8 (ground-truth selected) input exemplars of the superpixel model (Table 6.4)"

    def predict_exemplar_frame(self, ef: ExemplarFrame, truth: np.ndarray | None = None) -> FramePrediction:
        nodes, classes = self._test_exemplars(ef, self.tau_, truth)
        inst, out_classes = exemplar_instances(ef.tree, nodes, classes)
        return FramePrediction(labels=self._full_size(inst, ef), region_classes=out_classes,
                               info={"nodes": int(ef.tree.num_nodes), "exemplars": int(len(nodes)), "tau": self.tau_})


class ExemplarPixelsInput(ExemplarSuperpixelsInput):
    """``instance-exemplar-pixels-input`` (Table 6.4 "Input", pixel row): the pixel model's input
    exemplars (its ``τ`` is chosen with pixel sites)."""

    name = "instance-exemplar-pixels-input"
    summary = "The eq. 6.8 (ground-truth selected) input exemplars of the pixel model (Table 6.4)"
    site_kind = "pixels"


# ----------------------------------------------------------------------------------------------
# the joint model (§6.2–6.4, Table 6.5 "Joint (U+A)" and "Joint (U+A+P)")


class ExemplarJointUAP(ExemplarTwoStage):
    """``instance-exemplar-joint-uap``: the joint model (eq. 6.9) with unary, agreement and
    pairwise terms, weights of the two stages (piecewise, §6.4) scaled by factors chosen on the
    validation frames, every tree node an exemplar, SLIC superpixels as the sites, exemplar-label
    pruning (§6.3.1), MPLP inference (:func:`~nyud.baselines.inference.mplp.solve_mplp`)."""

    name = "instance-exemplar-joint-uap"
    summary = "Joint exemplar model, unary + agreement + pairwise, MPLP over SLIC superpixels (Table 6.5)"
    Config = JointConfig
    pairwise: bool = True
    parts = ("stage1", "stage2", "pruner")
    #: keep each validation frame's live-exemplar stage-2 input after the scale search (the demo,
    #: whose few held-out frames serve two searches); else one frame's at a time (about 75 MB each
    #: at 640x480: 5 GB for the benchmark's 68)
    keep_joint_inputs: bool = False

    def _fit_rest(self, fit, val) -> None:
        self._fit_stage2(fit, val)
        self._fit_pruner(fit)
        self.choose_scales(val)

    def _fit_pruner(self, frames) -> None:
        """The §6.3.1 exemplar pruner (on the ground-truth regions and the UCM-tree regions of the
        fit frames) and the §6.3.2 pixel-to-exemplar pruner; their cost on those frames."""
        self.pruner_ = self.pixel_pruner_ = None
        if not self.config.prune:
            return
        part = self._memo("pruner", lambda: self._train_pruner(frames))
        if self.pruner_ is None:  # read from the cache
            self._set_pruners(part["pruners"])
        self.report_.update(part["report"])

    def _train_pruner(self, frames) -> dict:
        from nyud.baselines.instance.pruning import (
            ExemplarPruner,
            PixelPruner,
            exemplar_class_targets,
            pixel_pruning_exemplars,
            pixel_pruning_training_set,
            pruning_report,
        )

        feats, targets, pix = [], [], ([], [], [])
        for f in frames:
            ov = exemplar_overlaps(f.tree, f.truth)
            cls = f.truth_class[ov.gt_ids]
            feats.append(self._standardised(f).features)
            targets.append(exemplar_class_targets(ov.overlap, cls, len(INST20)))
            # §6.3.1: the ground-truth regions themselves are exemplars too (overlap 1 with their own
            # region, 0 with the others)
            gt_tree = SegmentationTree(np.searchsorted(np.concatenate([[0], ov.gt_ids]), f.truth),
                                       np.concatenate([np.full(ov.gt_ids.size + 1, ov.gt_ids.size + 1), [-1]]))
            gt_feats = region_features(gt_tree, f.rgb, f.prob, f.points)[1:ov.gt_ids.size + 1]
            feats.append((gt_feats - self.mean_) / self.std_)
            targets.append(exemplar_class_targets(np.eye(ov.gt_ids.size), cls, len(INST20)))
            # §6.3.2: per classed region its best exemplar of purity >= 0.5 and overlap >= 0.2
            chosen = np.where(cls > 0, pixel_pruning_exemplars(ov.overlap, ov.purity), -1)
            if not (chosen >= 0).any():
                continue
            sites = self._sites(f)
            nodes, local = np.unique(chosen[chosen >= 0], return_inverse=True)
            chosen_local = np.full(chosen.size, -1)
            chosen_local[chosen >= 0] = local
            x = self._site_input(f, sites, nodes, np.ones(nodes.size, np.int64))
            region_index = np.searchsorted(ov.gt_ids, f.truth)
            region_index = np.where((f.truth > 0) & (region_index < ov.gt_ids.size), region_index, -1)
            site_region = superpixel_majority(sites.site_map, region_index)
            for acc, part in zip(pix, pixel_pruning_training_set(x.features, site_region, chosen_local, cls)):
                acc.append(part)
        self.pruner_ = ExemplarPruner().fit(np.vstack(feats), np.vstack(targets))
        if pix[0]:
            self.pixel_pruner_ = PixelPruner(len(INST20)).fit(*(np.concatenate(a) for a in pix))
        # what exemplar pruning removes, and the coverage it costs, on the training frames (§6.3)
        images = []
        for f in frames:
            ov = exemplar_overlaps(f.tree, f.truth)
            cls = f.truth_class[ov.gt_ids]
            ok = cls > 0
            images.append((self.pruner_.keep(self._standardised(f).features), ov.overlap[ok], ov.gt_sizes[ok],
                           cls[ok]))
        rep = pruning_report(images)
        return {"pruners": self._pruner_state(),
                "report": {"pruning_labels_removed": rep.fraction_removed,
                           "pruning_exemplars_removed": rep.exemplars_removed, "pruning_exemplars": rep.exemplars,
                           "pruning_coverage_before": rep.coverage_before,
                           "pruning_coverage_after": rep.coverage_after,
                           "pixel_pruner_points": int(sum(len(a) for a in pix[0]))}}

    def _scales(self):
        from nyud.baselines.instance.joint import JointScales

        return JointScales(self.exemplar_scale_, 1.0, self.pairwise_scale_ if self.pairwise else 0.0)

    def choose_scales(self, val: list[ExemplarFrame]) -> None:
        """The §6.4 scale factors maximising the validation frames' weighted coverage (module docstring)."""
        from nyud.baselines.instance.joint import JointScales
        from nyud.metrics.coverage import coverage_scores

        cfg = self.config
        ex_grid = _floats(cfg.exemplar_scale_grid, "exemplar_scale_grid")
        pw_grid = _floats(cfg.pairwise_scale_grid, "pairwise_scale_grid") if self.pairwise else (0.0,)
        grid = [(e, p) for e in ex_grid for p in pw_grid]
        self.exemplar_scale_, self.pairwise_scale_ = grid[0]
        scores = None
        if len(grid) > 1 and val:
            covs = np.empty((len(grid), len(val)))
            for j, f in enumerate(val):  # frame by frame: one frame's live-exemplar input at a time
                s = self._sites(f)
                for g, (e, p) in enumerate(grid):
                    covs[g, j] = coverage_scores(self._joint(f, s, JointScales(e, 1.0, p), cfg.validation_mplp_passes)[0],
                                                 f.truth).weighted
                if not self.keep_joint_inputs:
                    s.joint_inputs = None
            scores = [float(np.mean(c)) for c in covs]
            self.exemplar_scale_, self.pairwise_scale_ = grid[int(np.argmax(scores))]
        self.report_.update({"exemplar_scale": self.exemplar_scale_, "pairwise_scale": self.pairwise_scale_,
                             "scale_grid": [list(g) for g in grid], "scale_validation_weighted_coverage": scores})

    def _joint_problem(self, frame: ExemplarFrame, sites: Sites, scales):
        """``(eq. 6.9 problem, exemplar keep mask (M, K))`` of one frame after pruning (§6.3):
        pixel features only for the exemplars with a surviving label, the pixel-to-exemplar
        pruner on those."""
        from nyud.baselines.instance.assignment import AssignmentInput
        from nyud.baselines.instance.joint import joint_problem

        sx = self._standardised(frame)
        m = frame.tree.num_nodes
        keep = self.pruner_.keep(sx.features) if getattr(self, "pruner_", None) is not None else np.ones((m, len(INST20)), bool)
        live = np.flatnonzero(keep.any(axis=1))
        pp = getattr(self, "pixel_pruner_", None)
        # the live exemplars' features and pixel pruning, once per frame for models sharing the
        # pruners (U+A and U+A+P; the §6.4 scale grid): the last one is kept on the sites
        key = (live.tobytes(), None if pp is None else (tuple(id(x) for x in pp.models_), pp.config.threshold))
        if sites.joint_inputs is None or sites.joint_inputs[0] != key:
            xa = self._site_input(frame, sites, live, np.ones(live.size, np.int64))
            pixel_keep = pp.keep(xa.features) if pp is not None and live.size else None
            sites.joint_inputs = (key, xa, pixel_keep)
        _, xa, pixel_keep = sites.joint_inputs
        if not self.pairwise:
            xa = AssignmentInput(xa.features, xa.exemplar_classes, np.zeros((0, 2), np.int64),
                                 np.zeros((0, xa.pair_features.shape[1])))
        pb = joint_problem(sx, self._model(), self.w_, xa, self._assignment_model(), self.w_assign_,
                           exemplar_keep=keep, pixel_keep=pixel_keep, scales=scales, pixel_exemplars=live)
        return pb, keep

    def _joint(self, frame: ExemplarFrame, sites: Sites, scales, passes: int):
        """``(regions (h, w), classes, info)`` of joint inference on one frame."""
        from nyud.baselines.inference.mplp import MPLPConfig, solve_mplp
        from nyud.baselines.instance.joint import instance_map

        pb, keep = self._joint_problem(frame, sites, scales)
        res = solve_mplp(pb, MPLPConfig(max_passes=passes))
        inst, classes = instance_map(sites.site_map, pb, res.labels)
        info = {"exemplar_labels_kept": int(keep.sum()), "exemplar_labels": int(keep.size),
                "pixel_labels": int(np.isfinite(pb.pixel_score[:, 1:]).sum()),
                "dual": float(res.info["dual"]), "score": float(res.info["score"]), "gap": float(res.info["gap"]),
                "passes": int(res.iterations), "status": res.status, "inference_seconds": res.seconds}
        return inst, classes, info

    def predict_exemplar_frame(self, ef: ExemplarFrame, truth: np.ndarray | None = None) -> FramePrediction:
        sites = self._sites(ef)
        inst, classes, info = self._joint(ef, sites, self._scales(), self.config.mplp_passes)
        return FramePrediction(labels=self._full_size(inst, ef), region_classes=classes, info={
            "nodes": int(ef.tree.num_nodes), "regions": len(classes), "sites": int(sites.site_map.max()) + 1,
            **info})

    def _pruner_state(self) -> dict:
        pp = getattr(self, "pixel_pruner_", None)
        return {"pruner": self.pruner_.state() if getattr(self, "pruner_", None) is not None else {},
                "pixel_pruner": {"models": [m if m is not None else {} for m in pp.models_],
                                 "constants": pp.constants_} if pp is not None else {}}

    def state(self) -> dict:
        out = {**super().state(), **self._pruner_state()}
        out["scales"] = np.array([self.exemplar_scale_, self.pairwise_scale_], np.float64)
        return out

    def set_state(self, state: dict) -> None:
        super().set_state(state)
        self._set_pruners(state)
        scales = np.asarray(state.get("scales", [1.0, 1.0]), np.float64)
        self.exemplar_scale_, self.pairwise_scale_ = float(scales[0]), float(scales[1])

    def _set_pruners(self, state: dict) -> None:
        self.pruner_ = None
        if state.get("pruner"):
            from nyud.baselines.instance.pruning import ExemplarPruner

            self.pruner_ = ExemplarPruner().set_state(state["pruner"])
        self.pixel_pruner_ = None
        if state.get("pixel_pruner"):
            from nyud.baselines.instance.pruning import PixelPruner

            pp = PixelPruner(len(INST20))
            pp.models_ = [m if not isinstance(m, dict) else None for m in state["pixel_pruner"]["models"]]
            pp.constants_ = np.asarray(state["pixel_pruner"]["constants"], np.float64)
            self.pixel_pruner_ = pp


class ExemplarJointUA(ExemplarJointUAP):
    """``instance-exemplar-joint-ua``: the joint model without the pairwise term (Table 6.5)."""

    name = "instance-exemplar-joint-ua"
    summary = "Joint exemplar model, unary + agreement (no pairwise), MPLP over SLIC superpixels (Table 6.5)"
    pairwise = False
