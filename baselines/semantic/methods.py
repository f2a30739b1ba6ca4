"""The registered semantic baselines of thesis Tables 4.1-4.3 (names fixed in docs/leaderboard.md).

One implementation, :class:`SemanticBaseline` (the chapter-4 model of :mod:`.model`); each
registered name is that class with other config defaults (:data:`METHODS`, one row per name):

================================================  ====================  ========  ========  =========
name                                              descriptor            S         prior     transitions
================================================  ====================  ========  ========  =========
``semantic-rgb-sift-srgb-{unary,crf}``            rgb-sift              S_RGB     none      none
``semantic-rgb-sift-{unary,crf}``                 rgb-sift              S_RGBD    none      none
``semantic-depth-sift-{unary,crf}``               depth-sift            S_RGBD    none      none
``semantic-depth-spin-{unary,crf}``               depth-spin            S_RGBD    none      none
``semantic-rgbd-sift-{unary,crf}``                rgbd-sift             S_RGBD    none      none
``semantic-rgb-sift-depth-spin-{unary,crf}``      rgb-sift-depth-spin   S_RGBD    none      none
``semantic-rgb-sift-2d-prior-{unary,crf}``        rgb-sift              S_RGBD    2d        none
``semantic-rgbd-sift-2d-prior-{unary,crf}``       rgbd-sift             S_RGBD    2d        none
``semantic-rgbd-sift-3d-prior-{unary,crf}``       rgbd-sift             S_RGBD    3d        none
``semantic-rgbd-sift-3d-prior-abs-{unary,crf}``   rgbd-sift             S_RGBD    3d-abs    none
``semantic-rgbd-sift-3d-prior-crf-<edges>``       rgbd-sift             S_RGBD    3d        rgb, depth, rgb-depth, sp, sp-rgb, sp-depth
================================================  ====================  ========  ========  =========

``-unary`` predicts the per-pixel argmin of the unary (Unary Only), ``-crf`` minimises eq. 4.1.
Everything shared is computed once and cached as ``.npz`` (arrays only, never pickles) under
``<--cache>/semantic/``, each entry keyed on what it is computed from:

==================================  ======================================================  ===========================
entry                               key                                                     shared by
==================================  ======================================================  ===========================
descriptor parts, superpixels,      the frame's images, camera, accelerometer + settings    every split set and variant
3D prior bins (per frame)
``frames/`` reference record        the stored version's content hash + frame id + class    every fit of every split set
(per training frame: the entries'   set + feature settings                                  (a cached frame is never read
keys above, size, labels)                                                                   from the dataset again)
``codebooks/`` dictionary           the exact descriptor sample + learning settings; also   a descriptor kind's models
                                    the training frames + descriptor kind + sample size     of one split set (a cached
                                                                                            one: no descriptor read)
``appearance/`` network             the dictionary atoms + training frames (dataset         the models that differ only
                                    content hash, frame ids, class set) + features and      in prior, inference or
                                    MLP settings                                            transitions
``models/`` trained model           the training frames + every setting the fit reads       Unary Only and CRF, every
                                    (not inference, transitions, eta0, connectivity)        transition variant
``probabilities/`` P(y | f_s)       the trained dictionary + network arrays + the frame's   every prior, inference and
(per test frame)                    descriptor and superpixel keys                          transition variant
==================================  ======================================================  ===========================

Tables 4.1-4.3 (26 methods) per split set thus learn 5 dictionaries, train 6 networks and fit 10
models. An entry is computed by one process while concurrent jobs wanting it wait for it (an
advisory ``flock`` on a lock file next to it): two benchmark workers starting Unary Only and CRF
of one model at once train its network once. Without a cache (inline training sets, no
``--cache``) everything is computed in place, with the same results.

A fit on a stored dataset with a cache reads each training frame through its reference record
and, per pass, only the entries that pass uses: a model on a cached network and dictionary (the
prior variants) reads labels and 3D bins only; a prediction whose P(y | f_s) is cached reads no
descriptors.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import hashlib
import io
import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from nyud.baselines.geometry.normals import estimate_normals
from nyud.baselines.geometry.pointcloud import backproject, frame_depth
from nyud.baselines.interface import Baseline, BaselineConfig, FramePrediction, TrainingSet
from nyud.baselines.semantic import priors
from nyud.baselines.semantic.appearance import MLPConfig
from nyud.baselines.semantic.descriptors import KINDS, DescriptorConfig
from nyud.baselines.semantic.model import (
    FrameParts,
    ModelConfig,
    SemanticModel,
    frame_parts,
)
from nyud.baselines.semantic.potentials import TransitionConfig
from nyud.baselines.semantic.superpixels import SuperpixelConfig
from nyud.camera import CameraParams
from nyud.errors import UserError
from nyud.io import atomic_write_bytes, npz_bytes
from nyud.progress import track
from nyud.records import Frame

#: bump when a per-frame feature's computation changes (invalidates cached entries)
FEATURE_VERSION = 2
#: bump when dictionary learning changes (invalidates cached dictionaries)
CODEBOOK_VERSION = 1
#: bump when the appearance network's training changes (invalidates cached networks)
APPEARANCE_VERSION = 1
#: bump when the fit's order of computation or its state changes (invalidates cached models)
MODEL_VERSION = 1
#: bump when a training frame's reference record (``frames/``) changes
FRAME_REF_VERSION = 1


@dataclass(frozen=True)
class SemanticConfig(BaselineConfig):
    """Flat config of every semantic baseline (``--set KEY=VALUE``); see docs/semantic.md."""

    #: one of rgb-sift, depth-sift, depth-spin, rgbd-sift, rgb-sift-depth-spin
    descriptor: str = "rgbd-sift"
    #: superpixels the descriptors are pooled over: rgb (S_RGB) or rgbd (S_RGBD)
    superpixels: str = "rgbd"
    #: none, 2d, 3d, 3d-abs
    prior: str = "none"
    #: unary (per-pixel argmin) or crf (alpha-expansion on eq. 4.1)
    inference: str = "crf"
    #: none, rgb, depth, rgb-depth, sp, sp-rgb, sp-depth (eq. 4.5 variants)
    transitions: str = "none"
    connectivity: int = 4
    #: class set the labels are predicted (and scored) in: nyuv1, nyu13, nyu40, ...
    classes: str = "nyuv1"
    stride: int = 10
    patch: int = 40
    #: dictionary atoms (the authors' released code: 1000) and OMP non-zeros per code
    atoms: int = 256
    nonzero: int = 3
    dictionary_samples: int = 20000
    #: lasso solver while learning the dictionary: cd (coordinate descent) or lars; same objective
    dictionary_algorithm: str = "cd"
    hidden: int = 1000
    mlp_alpha: float = 1e-4
    mlp_max_iter: int = 200
    n_segments: int = 300
    compactness: float = 10.0
    depth_weight: float = 20.0
    eta0: float = 100.0
    max_cycles: int = 10
    seed: int = 0


def model_config(cfg: SemanticConfig, n_classes: int) -> ModelConfig:
    """The model's nested config, built in one place from the flat Baseline config."""
    return ModelConfig(
        descriptor=cfg.descriptor, superpixels=cfg.superpixels, prior=cfg.prior, inference=cfg.inference,
        transitions=cfg.transitions, n_classes=n_classes,
        descriptors=DescriptorConfig(stride=cfg.stride, patch=cfg.patch),
        segmentation=SuperpixelConfig(n_segments=cfg.n_segments, compactness=cfg.compactness,
                                      depth_weight=cfg.depth_weight),
        transition=TransitionConfig(eta0=cfg.eta0, connectivity=cfg.connectivity),
        mlp=MLPConfig(hidden=cfg.hidden, alpha=cfg.mlp_alpha, max_iter=cfg.mlp_max_iter, seed=cfg.seed),
        atoms=cfg.atoms, nonzero=cfg.nonzero, dictionary_samples=cfg.dictionary_samples,
        dictionary_algorithm=cfg.dictionary_algorithm, max_cycles=cfg.max_cycles, seed=cfg.seed)


class LazyFrameInputs:
    """A frame as the model's :class:`FrameInputs`: filled depth if present, levelled with the
    accelerometer (identity rotation when the frame has none); the 3D points and normals are
    computed on first use (features served from the cache never need them)."""

    def __init__(self, frame: Frame, camera: CameraParams, *, normals: bool) -> None:
        from nyud.capture.gravity import estimate_gravity

        self._frame, self._camera, self._with_normals = frame, camera, normals
        self.rgb = frame.rgb
        self.depth = frame_depth(frame)
        self.alignment = np.eye(3) if frame.accel is None else estimate_gravity(frame.accel, camera).alignment_rgb

    @functools.cached_property
    def points3d(self) -> np.ndarray:
        return backproject(self.depth, self._camera.rgb)

    @functools.cached_property
    def normals(self) -> np.ndarray | None:
        return estimate_normals(self.points3d) if self._with_normals else None


def frame_labels(annotation, classes: str) -> np.ndarray:
    """The annotation's labels in the class set (names without a class -> 0, not trained on)."""
    from nyud.annotations.vocab import map_labels

    return map_labels(annotation.labels, annotation.names, to=classes, unknown=0)


@contextlib.contextmanager
def _compute_lock(path: Path):
    """Hold an exclusive advisory lock for computing the entry ``path`` (``flock`` on
    ``.<name>.lock`` beside it, removed on release; a waiter that wakes on a removed lock file
    takes a fresh one). Where the file system has no ``flock`` the entry is computed unlocked."""
    try:
        import fcntl
    except ImportError:  # not POSIX: no lock, at worst an entry is computed twice
        yield
        return
    lock = path.parent / f".{path.name}.lock"
    lock.parent.mkdir(parents=True, exist_ok=True)
    while True:
        fd = os.open(lock, os.O_CREAT | os.O_RDWR, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
        except OSError:  # no flock here (some network file systems)
            os.close(fd)
            yield
            return
        try:
            if os.stat(lock).st_ino == os.fstat(fd).st_ino:
                break
        except FileNotFoundError:
            pass
        os.close(fd)  # the holder removed this lock file on release: take the new one
    try:
        yield
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(lock)
        os.close(fd)


class NpzFrameCache:
    """Named arrays as ``.npz`` files under ``directory`` (no cache when ``directory`` is None).

    A missing entry is computed once: the first process computes and writes it (atomically) while
    any other asking for it waits on its lock, then reads it (:func:`_compute_lock`)."""

    def __init__(self, directory: str | Path | None) -> None:
        self.directory = None if directory is None else Path(directory)

    @staticmethod
    def _read(path: Path) -> dict[str, np.ndarray] | None:
        try:
            with np.load(path, allow_pickle=False) as data:
                return {k: data[k] for k in data.files}
        except Exception:  # noqa: BLE001 - any unreadable entry (missing, truncated, foreign) is recomputed
            return None

    def _path(self, key: str) -> Path:
        return self.directory / key[:2] / f"{key}.npz"

    def get(self, key: str) -> dict[str, np.ndarray] | None:
        """The arrays under ``key`` if cached (None without a cache or entry)."""
        return None if self.directory is None else self._read(self._path(key))

    def put(self, key: str, arrays: dict[str, np.ndarray]) -> None:
        """Store ``arrays`` under ``key`` (atomically; no-op without a cache)."""
        if self.directory is not None:
            atomic_write_bytes(self._path(key), npz_bytes({k: np.asarray(v) for k, v in arrays.items()}))

    def fetch_arrays(self, key: str, compute) -> dict[str, np.ndarray]:
        """The dict of named arrays under ``key``, computed by ``compute()`` if missing."""
        if self.directory is None:
            return compute()
        path = self._path(key)
        value = self._read(path)
        if value is not None:
            return value
        with _compute_lock(path):
            value = self._read(path)  # computed by another process while this one waited
            if value is None:
                value = {k: np.asarray(v) for k, v in compute().items()}
                atomic_write_bytes(path, npz_bytes(value))
        return value

    def fetch(self, key: str, compute) -> np.ndarray:
        """As :meth:`fetch_arrays` for one array."""
        return self.fetch_arrays(key, lambda: {"value": compute()})["value"]


def _digest(*items) -> str:
    h = hashlib.sha256()
    for item in items:
        if isinstance(item, np.ndarray):
            a = np.ascontiguousarray(item)
            h.update(str((a.dtype.str, a.shape)).encode())
            h.update(a.tobytes())
        else:
            h.update(json.dumps(item, sort_keys=True, default=str).encode())
    return h.hexdigest()


def training_identity(train: TrainingSet, classes: str) -> dict | None:
    """What a training set's frames are, for cache keys: the stored dataset version's content
    hash (immutable: it covers every frame's images and annotation), the frame ids in order, the
    class set and the version of the class tables names are mapped through. None for a training
    set without a content hash (frames held in memory): then nothing keyed on it is cached."""
    from nyud.annotations.vocab import TABLE_VERSION

    content = getattr(train.info, "content_hash", "")
    if not content:
        return None
    return {"dataset": train.info.ref, "content_hash": content, "classes": classes, "class_tables": TABLE_VERSION,
            "frames": hashlib.sha256("\n".join(train.frame_ids).encode()).hexdigest(), "n_frames": len(train)}


def fit_settings(config: ModelConfig) -> dict:
    """Every setting the fit reads: the model config without the inference-time ones (Unary Only
    vs CRF, transitions, eta0, connectivity, alpha-expansion cycles)."""
    settings = dataclasses.asdict(config)
    for name in ("inference", "transitions", "transition", "max_cycles"):
        settings.pop(name)
    return settings


#: every per-frame cache entry a semantic model may read (one reference record lists them all)
FRAME_ENTRIES = ("part:rgb_sift", "part:depth_sift", "part:spin", "superpixels:rgb", "superpixels:rgbd",
                 "prior-bins:3d", "prior-bins:3d-abs")


def entry_key(config: ModelConfig, entry: str, frame_key: tuple) -> str:
    """Content key of one per-frame entry (:data:`FRAME_ENTRIES`) of the frame ``frame_key``
    (its images, camera, levelling and :data:`FEATURE_VERSION`) under ``config``'s settings."""
    kind, _, name = entry.partition(":")
    if kind == "part":
        return _digest("part", name, dataclasses.asdict(config.descriptors), *frame_key)
    if kind == "superpixels":
        return _digest("superpixels", name, dataclasses.asdict(config.segmentation), *frame_key)
    if kind == "prior-bins":
        return _digest("prior-bins", dataclasses.asdict(priors.Prior3DConfig(relative=name == "3d")), *frame_key)
    raise ValueError(f"unknown per-frame entry {entry!r}")


class _DeferredInputs:
    """:class:`LazyFrameInputs` read from the dataset on first use (an entry missing from the
    cache); a frame whose entries are all cached is never read."""

    def __init__(self, load) -> None:
        self._load, self._inputs = load, None

    def __getattr__(self, name: str):
        if name.startswith("_"):
            raise AttributeError(name)
        if self._inputs is None:
            self._inputs = self._load()
        return getattr(self._inputs, name)


class CodebookSource:
    """Dictionaries under ``<cache>/semantic/codebooks`` (:meth:`SemanticModel.fit`'s
    ``codebook_source``): keyed on the exact descriptor sample and the learning ``settings``, and
    (with a stored training set) also under ``identity_key``, what the sample is drawn from (the
    training frames, descriptor kind and settings, sample size, seed). :meth:`cached` serves the
    latter without the sample, so a fit on a cached dictionary reads no descriptors."""

    def __init__(self, books: NpzFrameCache, identity_key: str | None, settings: tuple) -> None:
        self.books, self.identity_key, self.settings = books, identity_key, settings

    def cached(self) -> np.ndarray | None:
        got = None if self.identity_key is None else self.books.get(self.identity_key)
        return None if got is None else got["value"]

    def __call__(self, sample: np.ndarray, compute) -> np.ndarray:
        atoms = self.books.fetch(_digest("codebook", self.settings[0], sample, *self.settings[1:]), compute)
        if self.identity_key is not None:
            self.books.put(self.identity_key, {"value": atoms})
        return atoms


class SemanticBaseline(Baseline):
    """The chapter-4 model behind the Baseline interface (module docstring)."""

    name = "semantic-crf"
    task = "semantic"
    classes = "nyuv1"
    summary = "thesis ch.4: sparse-coded descriptors over superpixels, location priors, Potts CRF"
    Config = SemanticConfig

    def __init__(self, config: SemanticConfig | None = None) -> None:
        super().__init__(config)
        from nyud.annotations.vocab import class_names

        self.classes = self.config.classes  # the declared class set of the predictions
        self.class_names = class_names(self.config.classes)
        self.model_config = model_config(self.config, len(self.class_names))
        #: the CLI attaches a feature cache (anything with a ``directory``) here
        self.cache = None

    # -- features ---------------------------------------------------------------------------------
    def _store(self) -> NpzFrameCache:
        directory = getattr(self.cache, "directory", None)
        return NpzFrameCache(None if directory is None else Path(directory) / "semantic")

    def _parts(self, key_of, x, *, shape=None, lazy: bool = False) -> FrameParts:
        """The frame's :class:`FrameParts` from the cache, each entry under ``key_of(entry)``
        (:data:`FRAME_ENTRIES` names) and computed from ``x`` when missing; ``lazy``: the
        descriptors are read only if asked for (a cached P(y | f_s) or dictionary never needs them)."""
        cfg, store = self.model_config, self._store()
        parts = frame_parts(
            x, cfg, shape=shape, lazy_descriptors=lazy,
            part_source=lambda name, compute: store.fetch(key_of(f"part:{name}"), compute),
            superpixel_source=lambda which, compute: store.fetch(key_of(f"superpixels:{which}"), compute),
            bins_source=lambda compute: store.fetch(key_of(f"prior-bins:{cfg.prior}"), compute))
        # what the appearance model reads: the descriptor kind's parts and the pooling superpixels
        read = [key_of(f"part:{name}") for name in KINDS[cfg.descriptor]] + [key_of(f"superpixels:{cfg.superpixels}")]
        return dataclasses.replace(parts, key=_digest("frame-parts", cfg.descriptor, [str(k) for k in read]))

    def _content_keys(self, x: LazyFrameInputs, camera: CameraParams):
        """``entry -> key`` of a frame in hand: keyed on its images, camera and levelling."""
        frame_key = (x.rgb, np.nan_to_num(x.depth, nan=-1.0), camera.to_dict(), np.round(x.alignment, 9),
                     FEATURE_VERSION)
        return functools.cache(lambda entry: entry_key(self.model_config, entry, frame_key))

    def features(self, frame: Frame, camera: CameraParams, regions=None) -> FrameParts:
        """The frame's :class:`FrameParts` (cached per part; ``regions`` is ignored: the dask
        prefetch of :mod:`nyud.baselines.parallel` calls it this way)."""
        x = LazyFrameInputs(frame, camera, normals="spin" in KINDS[self.model_config.descriptor])
        return self._parts(self._content_keys(x, camera), x)

    def _frame_ref(self, train: TrainingSet, identity: dict, frame_id: str) -> dict[str, np.ndarray]:
        """A training frame's reference record under ``<cache>/semantic/frames``, keyed on the
        stored version's content hash (immutable), the frame id, the class set and the feature
        settings: its :data:`FRAME_ENTRIES` keys, size and labels in the class set
        (``annotated`` False: no annotation). A fit reads this instead of the frame, so a cached
        frame is never read from the dataset again (the keys are the content keys a prediction
        computes from the frame in hand, so both share the entries). On a miss the frame is read
        once and this config's entries are computed too (while it is in memory)."""
        from nyud.annotations.vocab import TABLE_VERSION

        cfg = self.model_config
        key = _digest("frame-ref", FRAME_REF_VERSION, FEATURE_VERSION, identity["content_hash"], frame_id,
                      self.classes, TABLE_VERSION, dataclasses.asdict(cfg.descriptors),
                      dataclasses.asdict(cfg.segmentation),
                      [dataclasses.asdict(priors.Prior3DConfig(relative=r)) for r in (True, False)])

        def compute() -> dict:
            sample = train.load(frame_id)
            x = LazyFrameInputs(sample.frame, train.camera, normals=True)
            key_of = self._content_keys(x, train.camera)
            annotated = sample.annotation is not None
            if annotated:  # this config's features now, while the frame is in memory
                self._parts(key_of, x)
            labels = frame_labels(sample.annotation, self.classes) if annotated else np.zeros((0, 0), np.uint16)
            return {"entries": np.array(FRAME_ENTRIES), "keys": np.array([key_of(e) for e in FRAME_ENTRIES]),
                    "shape": np.array(x.rgb.shape[:2]), "labels": labels, "annotated": np.array(annotated)}

        return NpzFrameCache(self._store().directory / "frames").fetch_arrays(key, compute)

    def _referenced_parts(self, train: TrainingSet, ref: dict, frame_id: str) -> FrameParts:
        """:meth:`_parts` of a training frame through its reference record (the frame is read
        from the dataset only if an entry is missing)."""
        keys = {str(e): str(k) for e, k in zip(ref["entries"], ref["keys"])}
        x = _DeferredInputs(lambda: LazyFrameInputs(train.load(frame_id).frame, train.camera, normals=True))
        return self._parts(keys.__getitem__, x, shape=tuple(int(v) for v in ref["shape"]), lazy=True)

    # -- Baseline ---------------------------------------------------------------------------------
    def fit(self, train: TrainingSet) -> None:
        """Train (:meth:`SemanticModel.fit`); with a cache and a stored dataset the trained model
        is cached under ``<cache>/semantic/models`` keyed on the training frames and every setting
        the fit reads, so Unary Only, CRF and the transition variants of one model share one fit."""
        identity = training_identity(train, self.classes)
        store = self._store()
        if store.directory is None or identity is None:
            self.model_ = self._fit_model(train, identity)
        else:
            key = _digest("model", MODEL_VERSION, FEATURE_VERSION, CODEBOOK_VERSION, APPEARANCE_VERSION,
                          fit_settings(self.model_config), identity)
            state = NpzFrameCache(store.directory / "models").fetch_arrays(
                key, lambda: self._fit_model(train, identity).state())
            self.model_ = SemanticModel.from_state(self.model_config, state)
        self._model_key = None

    def _fit_model(self, train: TrainingSet, identity: dict | None) -> SemanticModel:
        if identity is not None and self._store().directory is not None:
            return self._fit_referenced(train, identity)
        # with a feature cache every training pass streams the frames' features from disk; without
        # one they are kept in memory (a few MB per 640x480 frame: use --cache for large sets)
        cached = self._store().directory is not None
        annotated, kept = [], []
        for sample in track(train, total=len(train), desc=f"{self.name}: frames"):
            if sample.annotation is not None:
                annotated.append(sample.frame.frame_id)
                if not cached:  # with a cache the first pass computes (or reads) the features
                    kept.append((self.features(sample.frame, train.camera),
                                 frame_labels(sample.annotation, self.classes)))
        if not annotated:
            raise UserError("no annotated frames to train on", field="train", expected=">= 1 annotated frame",
                            got=f"{len(train)} frames")

        def frames():
            if not cached:
                yield from kept
                return
            for frame_id in annotated:
                sample = train.load(frame_id)
                yield self.features(sample.frame, train.camera), frame_labels(sample.annotation, self.classes)

        return SemanticModel(self.model_config).fit(frames, n_frames=len(annotated),
                                                    codebook_source=self._codebook_source(),
                                                    appearance_source=self._appearance_source(identity))

    def _fit_referenced(self, train: TrainingSet, identity: dict) -> SemanticModel:
        """The fit on a stored training set with a cache: every pass streams the frames' cached
        entries through their reference records (:meth:`_frame_ref`), so a frame is read from the
        dataset once per cache, not once per pass of every job; a pass reads only the entries it
        uses (the labels, the prior's bins; descriptors only for a dictionary or network not
        cached yet)."""
        annotated = [fid for fid in track(train.frame_ids, total=len(train), desc=f"{self.name}: frames")
                     if bool(self._frame_ref(train, identity, fid)["annotated"])]
        if not annotated:
            raise UserError("no annotated frames to train on", field="train", expected=">= 1 annotated frame",
                            got=f"{len(train)} frames")

        def frames():
            for frame_id in annotated:
                ref = self._frame_ref(train, identity, frame_id)
                yield self._referenced_parts(train, ref, frame_id), ref["labels"]

        return SemanticModel(self.model_config).fit(frames, n_frames=len(annotated),
                                                    codebook_source=self._codebook_source(identity),
                                                    appearance_source=self._appearance_source(identity))

    def _codebook_source(self, identity: dict | None = None):
        """Dictionaries cached under ``<cache>/semantic/codebooks`` keyed on the exact descriptor
        sample and every learning setting (the Table 4.1-4.3 models of one descriptor kind and
        split learn the same dictionary once); no cache without ``--cache``."""
        store = self._store()
        if store.directory is None:
            return None
        cfg = self.model_config
        of = None if identity is None else _digest(
            "codebook-of", CODEBOOK_VERSION, FEATURE_VERSION, identity, cfg.descriptor,
            dataclasses.asdict(cfg.descriptors), cfg.atoms, cfg.nonzero, cfg.dictionary_samples,
            cfg.dictionary_algorithm, cfg.seed)
        return CodebookSource(NpzFrameCache(store.directory / "codebooks"), of, (
            CODEBOOK_VERSION, cfg.atoms, cfg.nonzero, cfg.dictionary_samples, cfg.dictionary_algorithm, cfg.seed))

    def _appearance_source(self, identity: dict | None = None):
        """Appearance networks cached under ``<cache>/semantic/appearance``: the models of one
        descriptor kind, superpixelation and split that differ only in prior, inference or
        transitions (Tables 4.1-4.3: 26 methods, 6 networks per split set) train it once. With the
        training frames' ``identity`` (:func:`training_identity`) the key is what the network's
        training data are computed from (dictionary atoms, frames, feature settings), so a cached
        network skips the pass that computes them; without it, the exact training features and
        targets. Either way it includes the class count and every training setting, and the
        training is deterministic (fixed seed): a cached network is the one a refit gives."""
        store = self._store()
        if store.directory is None:
            return None
        nets = NpzFrameCache(store.directory / "appearance")
        cfg = self.model_config

        def source(atoms, training, train):
            if identity is not None:
                key = _digest("appearance-of", APPEARANCE_VERSION, FEATURE_VERSION, atoms, identity, cfg.n_classes,
                              dataclasses.asdict(cfg.mlp), cfg.descriptor, dataclasses.asdict(cfg.descriptors),
                              cfg.superpixels, dataclasses.asdict(cfg.segmentation), cfg.nonzero)
                return nets.fetch_arrays(key, lambda: train(*training()))
            x, y = training()
            key = _digest("appearance", APPEARANCE_VERSION, x, y, cfg.n_classes, dataclasses.asdict(cfg.mlp))
            return nets.fetch_arrays(key, lambda: train(x, y))

        return source

    def _model_digest(self) -> str:
        """Content key of the trained dictionary and network (what P(y | f_s) depends on)."""
        if getattr(self, "_model_key", None) is None:
            m = self.model_
            self._model_key = _digest("trained-appearance", m.codebook_.atoms, m.codebook_.nonzero,
                                      *(m.appearance_.state()[k] for k in ("w0", "w1", "b0", "b1", "classes")))
        return self._model_key

    def predict(self, frame: Frame, *, camera: CameraParams, regions=None) -> FramePrediction:
        if not hasattr(self, "model_"):
            raise UserError(f"{self.name} is not trained", field="model", expected="fit() first", got="untrained")
        x = LazyFrameInputs(frame, camera, normals="spin" in KINDS[self.model_config.descriptor])
        # descriptors read only if P(y | f_s) is not cached; the CRF's edges read rgb and depth
        parts = self._parts(self._content_keys(x, camera), x, lazy=True)
        probabilities = None
        store = self._store()
        if store.directory is not None and parts.key:
            # P(y | f_s) is the same for every prior / inference / transition variant of a network
            probabilities = NpzFrameCache(store.directory / "probabilities").fetch(
                _digest("superpixel-probabilities", APPEARANCE_VERSION, self._model_digest(), parts.key),
                lambda: self.model_.superpixel_probabilities(parts))
        labels, info = self.model_.predict(parts, x, probabilities=probabilities)
        return FramePrediction(labels=labels, info={**info, "classes": self.classes})

    def state(self) -> dict:
        """Arrays only (``codebook_*``, ``prior``, ``mlp_*``) plus the class names."""
        return {"arrays": self.model_.state(), "class_names": list(self.class_names)}

    def set_state(self, state: dict) -> None:
        if list(state["class_names"]) != list(self.class_names):
            raise ValueError(f"the state's classes are not {self.classes}")
        self.model_ = SemanticModel.from_state(self.model_config, dict(state["arrays"]))
        self._model_key = None


def state_npz(model: SemanticBaseline) -> bytes:
    """The trained state as one ``.npz`` (what an arrays-only artifact stores)."""
    buffer = io.BytesIO()
    np.savez(buffer, **model.state()["arrays"])
    return buffer.getvalue()


#: registered name -> (summary, config defaults); docs/leaderboard.md fixes the names
METHODS: dict[str, tuple[str, dict]] = {}


def _add(stem: str, summary: str, **defaults) -> None:
    METHODS[f"{stem}-unary"] = (f"{summary}, unary only", {**defaults, "inference": "unary"})
    METHODS[f"{stem}-crf"] = (f"{summary}, CRF without spatial transitions", {**defaults, "inference": "crf"})


_add("semantic-rgb-sift-srgb", "Table 4.1/4.2: RGB-SIFT on S_RGB", descriptor="rgb-sift", superpixels="rgb")
_add("semantic-rgb-sift", "Table 4.1: RGB-SIFT on S_RGBD", descriptor="rgb-sift")
_add("semantic-depth-sift", "Table 4.1: Depth-SIFT", descriptor="depth-sift")
_add("semantic-depth-spin", "Table 4.1: Depth-SPIN", descriptor="depth-spin")
_add("semantic-rgbd-sift", "Table 4.1/4.2: RGBD-SIFT", descriptor="rgbd-sift")
_add("semantic-rgb-sift-depth-spin", "Table 4.1: RGB-SIFT/D-SPIN", descriptor="rgb-sift-depth-spin")
_add("semantic-rgb-sift-2d-prior", "Table 4.2: RGB-SIFT + 2D priors", descriptor="rgb-sift", prior="2d")
_add("semantic-rgbd-sift-2d-prior", "Table 4.2: RGBD-SIFT + 2D priors", descriptor="rgbd-sift", prior="2d")
_add("semantic-rgbd-sift-3d-prior", "Table 4.2: RGBD-SIFT + 3D priors", descriptor="rgbd-sift", prior="3d")
_add("semantic-rgbd-sift-3d-prior-abs", "Table 4.2: RGBD-SIFT + 3D priors (abs)", descriptor="rgbd-sift",
     prior="3d-abs")
for _suffix, _variant, _title in (("rgb-edges", "rgb", "RGB edges"), ("depth-edges", "depth", "Depth edges"),
                                  ("rgb-depth-edges", "rgb-depth", "RGB + Depth edges"),
                                  ("sp-edges", "sp", "Super-Pixel edges"),
                                  ("sp-rgb-edges", "sp-rgb", "Super-Pixel + RGB edges"),
                                  ("sp-depth-edges", "sp-depth", "Super-Pixel + Depth edges")):
    METHODS[f"semantic-rgbd-sift-3d-prior-crf-{_suffix}"] = (
        f"Table 4.3: RGBD-SIFT + 3D priors, CRF with {_title}",
        {"descriptor": "rgbd-sift", "prior": "3d", "inference": "crf", "transitions": _variant})


#: the first model of each appearance network (one per descriptor kind and superpixelation): they
#: run first in a split set, so parallel workers train different networks (nyud.reproduce.job_order)
NETWORK_TRAINERS = ("semantic-rgbd-sift-crf", "semantic-rgb-sift-crf", "semantic-rgb-sift-srgb-crf",
                    "semantic-depth-sift-crf", "semantic-depth-spin-crf", "semantic-rgb-sift-depth-spin-crf")


def _job_order(name: str, defaults: dict) -> int:
    """0: trains a network; 1: another fit (a prior) on a trained network; 2: a Table 4.3
    transition variant (a cached fit, CRF-heavy); 3: Unary Only (a cached fit, no CRF)."""
    if name in NETWORK_TRAINERS:
        return 0
    if defaults.get("inference") == "unary":
        return 3
    return 2 if defaults.get("transitions", "none") != "none" else 1


def _method_class(name: str, summary: str, defaults: dict) -> type[SemanticBaseline]:
    # the registry needs one class per entry point; only the name and the config defaults differ
    fields = [(f.name, f.type, dataclasses.field(default=defaults.get(f.name, f.default)))
              for f in dataclasses.fields(SemanticConfig)]
    config = dataclasses.make_dataclass(
        "Config_" + name.replace("-", "_"), fields, bases=(SemanticConfig,), frozen=True,
        namespace={"__doc__": f"{SemanticConfig.__doc__} Defaults of ``{name}``: {defaults}.",
                   "__module__": __name__})
    cls_name = "".join(part.capitalize() for part in name.split("-"))
    return type(cls_name, (SemanticBaseline,), {"name": name, "summary": summary, "Config": config,
                                                 "job_order": _job_order(name, defaults),
                                                 "__module__": __name__, "__qualname__": cls_name})


for _name, (_summary, _defaults) in METHODS.items():
    _cls = _method_class(_name, _summary, _defaults)
    globals()[_cls.__name__] = _cls

#: entry-point targets, ``name -> "nyud.baselines.semantic.methods:ClassName"``
ENTRY_POINTS = {name: f"{__name__}:{''.join(p.capitalize() for p in name.split('-'))}" for name in METHODS}
