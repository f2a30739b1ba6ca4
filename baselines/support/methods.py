"""The six registered support/structure baselines (thesis Tables 7.3 and 7.4).

=================================  =========  ============================================
name                               task       method
=================================  =========  ============================================
``support-image-plane-rules``      support    floor classifier + image-plane rules
``support-structure-class-rules``  support    D_m + structure-class rules
``support-classifier``             support    D_s alone (most likely option per region)
``support-lp``                     support    energy (7.3)-(7.8) by LP relaxation, rounded
``structure-classifier``           structure  D_m alone
``structure-lp``                   structure  the LP's structure classes
=================================  =========  ============================================

All share one feature pipeline (:func:`SupportPipeline.features`), optionally cached on disk so
the six methods extract each frame's features once (``nyud baseline ... --cache DIR``); the
cache also memoises the training steps they share (SIFT dictionary, pooled SIFT, D_m, D_s)
under keys naming every input, so a memoised result is the one a fresh computation gives.
"""

from __future__ import annotations

import hashlib
import warnings
from dataclasses import asdict, dataclass

import numpy as np

from nyud.baselines.features.regions import sift_bag, structure_class_features
from nyud.baselines.features.sift import SiftCodebook
from nyud.baselines.geometry.pointcloud import frame_depth
from nyud.baselines.geometry.scene import (
    GeometryConfig,
    SceneGeometry,
    SceneRecord,
    analyse_frame,
    scene_from_record,
    scene_record,
)
from nyud.baselines.interface import Baseline, FramePrediction, TrainingSet
from nyud.baselines.support import GROUND
from nyud.baselines.support.cache import FeatureCache, feature_key, scene_key, text_key
from nyud.baselines.support.classifiers import (
    FloorClassifier,
    Learner,
    StructureClassifier,
    SupportClassifier,
    TransitionPrior,
    support_design,
    support_targets,
)
from nyud.baselines.support.energy import (
    SEGMENTATION_HIDDEN_BELOW,
    EnergyWeights,
    SupportProblem,
    decode_option,
    infer,
)
from nyud.baselines.support.features import N_STRUCTURE, FrameFeatures, frame_features
from nyud.baselines.support.labels import RegionTruth, region_truth, segment_truth
from nyud.baselines.support.rules import image_plane_rules, structure_class_rules
from nyud.camera import CameraParams
from nyud.errors import UserError, ValidationError
from nyud.progress import track
from nyud.records import Frame


def truth_digest(truth: RegionTruth) -> str:
    """SHA-256 of the labels a frame trains on (structure classes, all support relations)."""
    digest = hashlib.sha256(np.ascontiguousarray(truth.structure, dtype=np.int64).tobytes())
    relations = sorted((i, list(map(list, rels))) for i, rels in truth.all_support.items())
    digest.update(repr(relations).encode())
    return digest.hexdigest()


@dataclass(frozen=True)
class FeatureConfig:
    """Feature extraction and local classifiers shared by the support methods.

    The defaults are the ECCV'12 code's where it fixes a value the thesis leaves open (facts
    from its ``Params.m`` and the scripts that read it; public copies nazikus/nyu-seg and
    arron2003/rgbd2full3d ``NYUparser/``; see docs/thesis-notes.md).
    """

    #: surface normals of the geometry pass: the ECCV'12 code's local plane fits ("local-planes",
    #: block widths [1 3 6 9], relative depth threshold 0.05) or box-filtered derivatives ("box")
    normal_method: str = "local-planes"
    normal_window: int = 9
    #: dense SIFT: "reference" (the ECCV'12 code's convolution SIFT of the grey image and the
    #: scaled depth, ``extract_sift.m``) or "opencv" (OpenCV SIFT of the grey image)
    sift_descriptor: str = "reference"
    #: dense SIFT grid stride (pixels): ``params.sift.stride = 10``
    sift_step: int = 10
    #: grid margin from the image border (pixels): ``params.sift.gridMargin = 15``
    sift_margin: int = 15
    #: SIFT patch width (pixels; 4 x 4 cells of patch / 4): ``params.sift.patchSize = 40``
    sift_patch: float = 40
    #: also describe the depth image (scaled to [0, 1] per image), concatenated: the reference
    #: codes ``[siftRgb, siftD]`` (``extract_region_to_structure_classes_features.m``)
    sift_depth: bool = True
    #: OpenCV keypoint size (``sift_descriptor="opencv"`` only); a descriptor's 4 x 4 cells span
    #: 6 x size pixels, so 40 / 6 gives a 40-pixel patch
    sift_size: float = 40 / 6
    #: dictionary atoms of the sparse-coded SIFT: the thesis's and the reference's K = 1000
    #: (``params.sc.K``); the demo stage uses fewer (its tables say so)
    sift_atoms: int = 1000
    #: codes: "lasso" (the reference's: non-negative lasso, weight ``sift_lambda``, its
    #: ``mexLasso`` with ``pos = 1``, summed over the region and L1-normalised) or "omp"
    #: (``sift_nonzero`` atoms, max-pooled, L2). The default stays "omp": at K = 1000 the
    #: reference's lasso keeps ~50-75 atoms per descriptor and our exact batched solver
    #: (:func:`~nyud.baselines.features.sift.nonnegative_lasso`) needs ~7-15 CPU s per 640 x 480
    #: frame against ~0.1 s for OMP (bench_baselines.py); ``--set sift_coding=lasso`` runs it
    sift_coding: str = "omp"
    sift_nonzero: int = 3
    #: sparsity weight of coding and dictionary learning: ``params.sc.lambda = 0.1``
    sift_lambda: float = 0.1
    #: descriptors the dictionary is learned from (a random subsample of the training frames')
    sift_dictionary_samples: int = 10000
    #: Table 7.2 A4: "reference" (``numLevels = 2``, ``numInclinationBins = 5``,
    #: ``numAngleBins = 8``: height and length pyramids of inclination/azimuth histograms,
    #: ``get_surf_normal_features.m``) or "axis" (6 room-axis bins over a 2D-box pyramid)
    normal_histogram: str = "reference"
    #: local classifiers: "sgd" (softmax by mini-batch SGD as the reference trains them:
    #: D_s ``eta = 0.0001``, 40,000 updates (``params.support.classifier``); D_m and the floor
    #: classifier ``eta = 0.0005``, 5,000 updates, decay 0.0001
    #: (``train_structure_class_classifier.m``)) or "logistic" (scikit-learn, ``c_*``)
    classifier: str = "sgd"
    support_eta: float = 1e-4
    support_updates: int = 40000
    structure_eta: float = 5e-4
    structure_updates: int = 5000
    structure_decay: float = 1e-4
    seed: int = 0

    def support_learner(self, c: float = 1.0) -> Learner:
        if self.classifier == "sgd":
            return Learner("sgd", eta=self.support_eta, updates=self.support_updates, decay=0.0)
        return Learner(self.classifier, c=c)

    def structure_learner(self, c: float = 1.0) -> Learner:
        if self.classifier == "sgd":
            return Learner("sgd", eta=self.structure_eta, updates=self.structure_updates, decay=self.structure_decay)
        return Learner(self.classifier, c=c)


@dataclass(frozen=True)
class StructureConfig(FeatureConfig):
    c_structure: float = 1.0


@dataclass(frozen=True)
class SupportClassifierConfig(FeatureConfig):
    c_support: float = 1.0


@dataclass(frozen=True)
class LPConfig(FeatureConfig):
    """The LP's classifiers and energy coefficients.

    The coefficients default to the ECCV'12 code's ``Params.m`` (``params.support.coeffsGt``;
    see :class:`~nyud.baselines.support.energy.EnergyWeights` for how each enters eqs. 7.3-7.8):
    alpha 2 (D_s), beta 9 (D_m), kappa 5 (global ground), lambda 2 (transitions), tau 1
    (vertical consistency), upsilon 2 (horizontal consistency), rho2 65 on ground-truth regions
    and 500 on segmented regions (``coeffsSeg``; the other coefficients are equal there).
    """

    c_structure: float = 1.0
    c_support: float = 1.0
    transition_alpha: float = 1.0
    alpha: float = 2.0
    beta: float = 9.0
    kappa: float = 5.0
    lambda_transition: float = 2.0
    tau: float = 1.0
    upsilon: float = 2.0
    rho2: float = 65.0
    rho2_segmentation: float = SEGMENTATION_HIDDEN_BELOW
    ground_margin: float = 0.03
    hidden_floor_exclusive: bool = True
    solver: str = "glop"


class SupportPipeline(Baseline):
    """Feature extraction, caching and training-set assembly shared by the six methods."""

    #: set by the caller (the CLI) to share features between methods
    cache: FeatureCache | None = None
    #: where predicted regions come from: "ground-truth" or "segmentation" (set by the caller)
    region_source: str = "ground-truth"
    #: ``{frame_id: segment map}`` of the training frames: train on a segmentation's regions
    #: with the ground truth transferred onto them (:func:`~.labels.segment_truth`), as the
    #: ECCV'12 code trains its Segmentation-column classifiers; ``None`` = ground-truth regions
    train_segments: dict[str, np.ndarray] | None = None
    #: the regions the model was trained on (saved with its state)
    trained_regions: str = "ground-truth"

    def features(self, frame: Frame, camera: CameraParams, regions: np.ndarray) -> FrameFeatures:
        if regions is None:
            raise UserError(f"{self.name} needs the ground-truth region map", frame=frame.frame_id,
                            field="regions", expected="(H, W) region map", got=None)
        if regions.shape != frame.rgb.shape[:2]:
            raise ValidationError("region map and frame differ in size", frame=frame.frame_id, field="regions",
                                  expected=frame.rgb.shape[:2], got=regions.shape)
        cache = self.cache or FeatureCache(None)
        key = self.feature_cache_key(frame, camera, regions)
        hit = cache.get(key)
        if hit is not None:
            hit.key = key
            return hit
        scene = self.scene(frame, camera, cache)
        ff = frame_features(frame.rgb, regions, scene, **self._feature_params())
        ff.key = key
        cache.put(key, ff)
        return ff

    def scene(self, frame: Frame, camera: CameraParams, cache: FeatureCache) -> SceneGeometry:
        """The frame's geometry pass, through the cache: one entry per frame content, camera and
        geometry config (:func:`scene_key`), whatever the regions, so a frame's features on
        another region map (a segmentation; demo stage 57 after stage 50) skip the pass. The
        entry is the pass's costly part (:class:`~nyud.baselines.geometry.scene.SceneRecord`,
        arrays + JSON); the scene rebuilt from it is the computed one exactly (tested)."""
        key = self.scene_key(frame, camera)
        record = cache.get(key)
        if isinstance(record, SceneRecord):
            rgb = camera.rgb if isinstance(camera, CameraParams) else camera
            return scene_from_record(record, frame_depth(frame), rgb)
        scene = analyse_frame(frame, camera, self.geometry_config())
        cache.put(key, scene_record(scene))
        return scene

    def scene_key(self, frame: Frame, camera: CameraParams) -> str:
        """The scene cache key: the frame's content hash, the full camera, the accelerometer and
        the geometry config (its ``seed`` seeds RANSAC), and :data:`~.cache.SCENE_VERSION`."""
        params = {"geometry": asdict(self.geometry_config()),
                  "camera": camera.to_dict() if isinstance(camera, CameraParams) else asdict(camera),
                  "accel": None if frame.accel is None else [frame.accel.x, frame.accel.y, frame.accel.z]}
        return scene_key(params, frame=frame)

    def _feature_params(self) -> dict:
        cfg = self.config
        return {"sift_descriptor": cfg.sift_descriptor, "sift_step": cfg.sift_step, "sift_size": cfg.sift_size,
                "sift_margin": cfg.sift_margin, "sift_patch": cfg.sift_patch, "sift_depth": cfg.sift_depth,
                "normal_histogram": cfg.normal_histogram}

    def geometry_config(self) -> GeometryConfig:
        cfg = self.config
        return GeometryConfig(normal_method=cfg.normal_method, normal_window=cfg.normal_window, seed=cfg.seed)

    def feature_cache_key(self, frame: Frame, camera: CameraParams, regions: np.ndarray) -> str:
        """The feature cache key of a frame: its content hash (every image and the accelerometer),
        its region map, and everything the features depend on (the geometry's ``seed`` seeds
        RANSAC subsampling; the full camera, since its rotation enters the gravity estimate)."""
        cfg = self.config
        params = {"geometry": asdict(self.geometry_config()), **self._feature_params(), "seed": cfg.seed,
                  "camera": camera.to_dict() if isinstance(camera, CameraParams) else asdict(camera),
                  "accel": None if frame.accel is None else [frame.accel.x, frame.accel.y, frame.accel.z]}
        return feature_key([regions.astype(np.int32)], params, frame=frame)

    def _memo(self, what: str, data, params: dict, compute):
        """Memoise a training step on the training frames' feature keys, their annotations'
        content hashes, the labels the step learns from (structure classes and every support
        relation, :func:`truth_digest`) and ``params``."""
        cache = self.cache or FeatureCache(None)
        frames = [[ff.key, truth.source_hash, truth_digest(truth)] for ff, truth in data]
        return cache.memo(text_key(what, frames, params), compute)

    def training_features(self, train: TrainingSet) -> list[tuple[FrameFeatures, RegionTruth]]:
        out = []
        segments = self.train_segments
        for sample in track(train, total=len(train), desc=f"{self.name}: features"):
            if sample.annotation is None:
                continue
            if segments is None:
                truth = region_truth(sample.annotation)
            else:
                fid = sample.frame.frame_id
                if fid not in segments:
                    raise UserError("the training segmentation has no map for a training frame",
                                    frame=fid, field="--segmentation", expected="one map per frame", got="missing")
                truth = segment_truth(sample.annotation, segments[fid])
            if truth.n_regions == 0:
                continue
            out.append((self.features(sample.frame, train.camera, truth.regions), truth))
        if not out:
            raise UserError("no annotated frames with regions to train on", field="train",
                            expected=">= 1 annotated frame", got=f"{len(train)} frames")
        self.trained_on = train.info
        self.trained_regions = "ground-truth" if segments is None else "segmentation"
        return out

    def _with_regions(self, state: dict) -> dict:
        return {**state, "trained_regions": self.trained_regions}

    def _read_regions(self, state: dict) -> None:
        self.trained_regions = str(state.get("trained_regions", "ground-truth"))

    # -- shared model parts ----------------------------------------------------------------------
    def _learn_codebook(self, data) -> SiftCodebook:
        cfg = self.config
        params = {"atoms": cfg.sift_atoms, "nonzero": cfg.sift_nonzero, "seed": cfg.seed,
                  "samples": cfg.sift_dictionary_samples, "lambda": cfg.sift_lambda, "coding": cfg.sift_coding}
        return self._memo("codebook", data, params, lambda: self._learn_codebook_now(data))

    def _learn_codebook_now(self, data) -> SiftCodebook:
        rng = np.random.default_rng(self.config.seed)
        per_frame = max(200, 20000 // max(len(data), 1))
        parts = []
        for ff, _ in data:
            d = ff.sift_desc
            parts.append(d if len(d) <= per_frame else d[rng.choice(len(d), per_frame, replace=False)])
        cfg = self.config
        width = 128 * (2 if cfg.sift_descriptor == "reference" and cfg.sift_depth else 1)
        desc = np.vstack(parts) if parts else np.zeros((0, width), np.float32)
        lasso = cfg.sift_coding == "lasso"
        if len(desc) == 0:
            return SiftCodebook(atoms=np.zeros((cfg.sift_atoms, width), np.float32), nonzero=cfg.sift_nonzero,
                                coding=cfg.sift_coding, lam=cfg.sift_lambda, pooling="sum" if lasso else "max")
        return SiftCodebook.learn(desc, atoms=cfg.sift_atoms, nonzero=cfg.sift_nonzero,
                                  max_samples=cfg.sift_dictionary_samples, seed=cfg.seed, alpha=cfg.sift_lambda,
                                  fit_algorithm="cd" if lasso else "lars", coding=cfg.sift_coding,
                                  pooling="sum" if lasso else "max")

    def _structure_x(self, ff: FrameFeatures, book: SiftCodebook) -> np.ndarray:
        def pool():
            return sift_bag(book, ff.sift_owner, ff.sift_desc, ff.n_regions)

        if ff.key and self.cache is not None:
            book_id = hashlib.sha256(book.atoms.tobytes()).hexdigest()
            bow = self.cache.memo(text_key("bow", ff.key, book_id, book.nonzero, book.coding, book.lam,
                                           book.pooling), pool)
        else:
            bow = pool()
        return structure_class_features(ff.structure, bow)

    def _fit_structure(self, data, c: float) -> tuple[SiftCodebook, StructureClassifier]:
        book = self._learn_codebook(data)

        def fit():
            x = np.vstack([self._structure_x(ff, book) for ff, _ in data])
            y = np.concatenate([t.structure for _, t in data])
            return StructureClassifier(c=c, seed=self.config.seed, learner=learner).fit(x, y)

        learner = self.config.structure_learner(c)
        params = {"c": c, "seed": self.config.seed, "book": hashlib.sha256(book.atoms.tobytes()).hexdigest(),
                  "learner": asdict(learner)}
        return book, self._memo("structure-classifier", data, params, fit)

    def _fit_support(self, data, c: float) -> SupportClassifier:
        learner = asdict(self.config.support_learner(c))
        return self._memo("support-classifier", data, {"c": c, "seed": self.config.seed, "learner": learner},
                          lambda: self._fit_support_now(data, c))

    def _fit_support_now(self, data, c: float) -> SupportClassifier:
        ground = [ff.structure[t.structure == GROUND] for ff, t in data]
        ground = np.vstack(ground) if ground else np.zeros((0, N_STRUCTURE))
        with np.errstate(invalid="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)     # an all-NaN column stays NaN (imputed)
            hidden = np.nanmean(ground, axis=0) if len(ground) else np.zeros(N_STRUCTURE)
        xs, ys = [], []
        for ff, truth in data:
            y = support_targets(truth).ravel()
            keep = y > 0
            if keep.any():
                xs.append(support_design(ff, hidden).reshape(y.size, -1)[keep])
                ys.append(y[keep])
        if not xs:
            raise UserError("no support labels in the training frames", field="support",
                            expected="annotated support relations", got="none")
        return SupportClassifier(c=c, seed=self.config.seed, learner=self.config.support_learner(c)).fit(
            np.vstack(xs), np.concatenate(ys), hidden)

    @staticmethod
    def _rows(pairs: list[tuple[int, int]]) -> list[list[int]]:
        return [[i + 1, int(s), int(t)] for i, (s, t) in enumerate(pairs)]


# ---------------------------------------------------------------------------------------------
class StructureClassifierBaseline(SupportPipeline):
    """D_m alone: each region's most likely structure class (Table 7.4, "Classifier")."""

    name = "structure-classifier"
    task = "structure"
    summary = "logistic regression on Table 7.2 region features (D_m)"
    Config = StructureConfig

    def fit(self, train: TrainingSet) -> None:
        data = self.training_features(train)
        self.book, self.dm = self._fit_structure(data, self.config.c_structure)

    def predict(self, frame, *, camera, regions=None) -> FramePrediction:
        ff = self.features(frame, camera, regions)
        if ff.n_regions == 0:
            return FramePrediction(structure={})
        cls = np.argmax(self.dm.proba(self._structure_x(ff, self.book)), axis=1) + 1
        return FramePrediction(structure={r + 1: int(c) for r, c in enumerate(cls)})

    def state(self) -> dict:
        return self._with_regions({"book": self.book, "dm": self.dm})

    def set_state(self, state: dict) -> None:
        self.book, self.dm = state["book"], state["dm"]
        self._read_regions(state)


class ImagePlaneRules(SupportPipeline):
    """Table 7.3 "Image Plane Rules": floor classifier, then surrounded / directly-below rules."""

    name = "support-image-plane-rules"
    task = "support"
    summary = "floor classifier + image-plane surrounded/below rules"
    Config = StructureConfig

    def fit(self, train: TrainingSet) -> None:
        data = self.training_features(train)
        self.book = self._learn_codebook(data)
        x = np.vstack([self._structure_x(ff, self.book) for ff, _ in data])
        y = np.concatenate([t.structure for _, t in data])
        self.floor = FloorClassifier(c=self.config.c_structure, seed=self.config.seed,
                                     learner=self.config.structure_learner(self.config.c_structure)).fit(x, y)

    def predict(self, frame, *, camera, regions=None) -> FramePrediction:
        ff = self.features(frame, camera, regions)
        if ff.n_regions == 0:
            return FramePrediction(support=[])
        p = self.floor.proba(self._structure_x(ff, self.book))
        return FramePrediction(support=self._rows(image_plane_rules(ff, p)))

    def state(self) -> dict:
        return self._with_regions({"book": self.book, "floor": self.floor})

    def set_state(self, state: dict) -> None:
        self.book, self.floor = state["book"], state["floor"]
        self._read_regions(state)


class StructureClassRules(StructureClassifierBaseline):
    """Table 7.3 "Structure Class Rules": D_m's classes, then floor / nearest-floor / below rules."""

    name = "support-structure-class-rules"
    task = "support"
    summary = "D_m structure classes + structure-class support rules"

    def predict(self, frame, *, camera, regions=None) -> FramePrediction:
        ff = self.features(frame, camera, regions)
        if ff.n_regions == 0:
            return FramePrediction(support=[])
        cls = np.argmax(self.dm.proba(self._structure_x(ff, self.book)), axis=1) + 1
        return FramePrediction(support=self._rows(structure_class_rules(ff, cls)))


class SupportClassifierBaseline(SupportPipeline):
    """Table 7.3 "Support Classifier": each region's most likely option under D_s."""

    name = "support-classifier"
    task = "support"
    summary = "logistic regression on Table 7.1 pairwise features (D_s), argmax per region"
    Config = SupportClassifierConfig

    def fit(self, train: TrainingSet) -> None:
        data = self.training_features(train)
        self.ds = self._fit_support(data, self.config.c_support)

    def predict(self, frame, *, camera, regions=None) -> FramePrediction:
        ff = self.features(frame, camera, regions)
        n = ff.n_regions
        if n == 0:
            return FramePrediction(support=[])
        best = np.argmax(self.ds.options(ff), axis=1)
        return FramePrediction(support=self._rows([decode_option(int(k), n) for k in best]))

    def state(self) -> dict:
        return self._with_regions({"ds": self.ds})

    def set_state(self, state: dict) -> None:
        self.ds = state["ds"]
        self._read_regions(state)


class SupportLP(SupportPipeline):
    """Table 7.3/7.4 "Energy Min (LP)": D_s, D_m and the priors of (7.4) by LP relaxation."""

    name = "support-lp"
    task = "support"
    summary = "energy 7.3-7.8 minimised as the LP relaxation of IP 7.9-7.15 (OR-Tools GLOP)"
    Config = LPConfig

    def fit(self, train: TrainingSet) -> None:
        data = self.training_features(train)
        self.book, self.dm = self._fit_structure(data, self.config.c_structure)
        self.ds = self._fit_support(data, self.config.c_support)
        self.prior = TransitionPrior(alpha=self.config.transition_alpha)
        for _, truth in data:
            self.prior.add(truth)

    def solve(self, ff: FrameFeatures):
        cfg = self.config
        problem = SupportProblem(
            support_prob=self.ds.options(ff),
            structure_prob=self.dm.proba(self._structure_x(ff, self.book)),
            bottom=np.where(ff.has_depth, ff.bottom, np.nan),
            top=np.where(ff.has_depth, ff.top, np.nan),
            horizontal_gap=ff.horizontal_gap,
            transition=self.prior.cost,
        )
        return infer(problem, self.energy_weights(), solver=cfg.solver)

    def energy_weights(self) -> EnergyWeights:
        """The energy coefficients for the current region source (rho2 differs on segmentations)."""
        cfg = self.config
        rho2 = cfg.rho2_segmentation if self.region_source == "segmentation" else cfg.rho2
        return EnergyWeights(support_data=cfg.alpha, structure_data=cfg.beta, global_ground=cfg.kappa,
                             transition=cfg.lambda_transition, vertical=cfg.tau, horizontal=cfg.upsilon,
                             hidden_below=rho2, ground_margin=cfg.ground_margin,
                             hidden_floor_exclusive=cfg.hidden_floor_exclusive)

    def predict(self, frame, *, camera, regions=None) -> FramePrediction:
        ff = self.features(frame, camera, regions)
        if ff.n_regions == 0:
            return FramePrediction(support=[], structure={}, info={"tight": True})
        result = self.solve(ff)
        lab = result.labelling
        return FramePrediction(
            support=self._rows(lab.support_rows()),
            structure={r + 1: int(c) for r, c in enumerate(lab.structure)},
            info={"tight": bool(result.tight), "max_fractionality": result.max_fractionality,
                  "hidden_floor_repairs": int(result.repaired),
                  "lp_seconds": result.seconds, "n_variables": result.n_variables,
                  "n_constraints": result.n_constraints, "n_regions": ff.n_regions},
        )

    def state(self) -> dict:
        return self._with_regions({"book": self.book, "dm": self.dm, "ds": self.ds, "prior": self.prior})

    def set_state(self, state: dict) -> None:
        self.book, self.dm, self.ds, self.prior = state["book"], state["dm"], state["ds"], state["prior"]
        self._read_regions(state)


class StructureLP(SupportLP):
    """Table 7.4 "Energy Min (LP)": the structure classes of the LP solution."""

    name = "structure-lp"
    task = "structure"
    summary = "structure classes from the support LP (Table 7.4)"
