"""Thesis chapter 4's model on arrays: features -> unary (eq. 4.2) -> Potts CRF (eq. 4.1) -> labels.

Per frame (:func:`frame_parts`): the dense grid, the descriptor parts it needs, the superpixels
and (for the 3D priors) the levelled room coordinates. Training (:meth:`SemanticModel.fit`):

1. a sparse-coding dictionary of the descriptor kind (:class:`nyud.baselines.features.sift.SiftCodebook`:
   scikit-learn mini-batch dictionary learning; codes by OMP with ``nonzero`` atoms) from a random
   sample of the training frames' descriptors;
2. superpixel descriptors, eq. 4.3 (:func:`nyud.baselines.features.grid.superpixel_descriptors`),
   each labelled with the majority class of its labelled pixels (superpixels without labelled
   pixels are left out);
3. the appearance network (:mod:`.appearance`) on them;
4. the location prior (:mod:`.priors`) from the training label maps.

Prediction: ``P(y_i | x_i) = P(y_i | f_s)`` for the superpixel ``s`` holding pixel ``i``, times the
prior; ``phi = -log(max(P_app P_loc, 1e-12))``. "Unary only" is the per-pixel argmin of
``-log P_app`` (no prior, as Table 4.1's first column) or of ``phi`` (Table 4.2's first column
with priors); "CRF" minimises eq. 4.1 with the transition variant's ``eta`` by alpha-expansion
(:func:`nyud.baselines.inference.expansion.alpha_expansion`, 4-connected grid by default; the
thesis names neither the inference method nor the neighbourhood).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

import numpy as np

from nyud.baselines.features.grid import grid_points, superpixel_descriptors
from nyud.baselines.features.sift import SiftCodebook
from nyud.baselines.inference.expansion import alpha_expansion
from nyud.baselines.inference.potts import PottsEnergy
from nyud.baselines.semantic import priors
from nyud.baselines.semantic.appearance import AppearanceMLP, MLPConfig
from nyud.baselines.semantic.descriptors import KINDS, DescriptorConfig, combine, part_descriptors
from nyud.baselines.semantic.potentials import (
    VARIANTS,
    EdgeInputs,
    TransitionConfig,
    edge_weights,
    intensity,
)
from nyud.baselines.semantic.superpixels import SuperpixelConfig, superpixels_rgb, superpixels_rgbd

PRIORS = ("none", "2d", "3d", "3d-abs")
SUPERPIXELS = ("rgb", "rgbd")
INFERENCE = ("unary", "crf")
_EPS = 1e-12


@dataclass(frozen=True)
class ModelConfig:
    """Everything the model's result depends on (the Baseline's flat config maps onto it)."""

    descriptor: str = "rgbd-sift"
    superpixels: str = "rgbd"
    prior: str = "none"
    inference: str = "crf"
    transitions: str = "none"
    n_classes: int = 13
    descriptors: DescriptorConfig = DescriptorConfig()
    segmentation: SuperpixelConfig = SuperpixelConfig()
    transition: TransitionConfig = TransitionConfig()
    mlp: MLPConfig = MLPConfig()
    atoms: int = 256
    nonzero: int = 3
    dictionary_samples: int = 20000
    #: scikit-learn's lasso solver while learning the dictionary ("cd" or "lars": same objective)
    dictionary_algorithm: str = "cd"
    max_cycles: int = 10
    seed: int = 0

    def __post_init__(self) -> None:
        for value, allowed, name in ((self.descriptor, tuple(KINDS), "descriptor"),
                                     (self.superpixels, SUPERPIXELS, "superpixels"),
                                     (self.prior, PRIORS, "prior"), (self.inference, INFERENCE, "inference"),
                                     (self.transitions, tuple(VARIANTS), "transitions")):
            if value not in allowed:
                raise ValueError(f"{name} must be one of {allowed}, got {value!r}")

    @property
    def prior3d(self) -> priors.Prior3DConfig:
        return priors.Prior3DConfig(relative=self.prior == "3d")


@dataclass(frozen=True)
class FrameInputs:
    """One frame as arrays: ``rgb`` uint8 (H, W, 3), ``depth`` metres (filled if available, NaN =
    none), ``points3d`` (H, W, 3) RGB-camera points, ``normals`` (H, W, 3), ``alignment`` (3, 3)
    camera -> level rotation from the accelerometer."""

    rgb: np.ndarray
    depth: np.ndarray
    points3d: np.ndarray
    normals: np.ndarray
    alignment: np.ndarray


@dataclass(frozen=True)
class FrameParts:
    """Per-frame features a model needs (cacheable: arrays only)."""

    grid: np.ndarray
    #: ``(N, D)`` float32 at the grid points; None when read on demand from ``descriptor_source``
    descriptors: np.ndarray | None
    superpixels: np.ndarray
    #: S_RGBD for the superpixel-edge variants (None when the model uses neither them nor S_RGBD)
    edge_superpixels: np.ndarray | None
    prior_bins: np.ndarray | None
    #: content key of ``descriptors`` + ``superpixels`` (what the appearance model reads), set by
    #: a caching caller; "" = unknown (nothing derived from them is cached)
    key: str = ""
    #: reads (or computes) the descriptors when ``descriptors`` is None: a caller whose model
    #: finds P(y | f_s) or the dictionary cached never reads them
    descriptor_source: Callable[[], np.ndarray] | None = field(default=None, repr=False, compare=False)

    def descriptor_array(self) -> np.ndarray:
        """The descriptors (read through ``descriptor_source`` if not held)."""
        if self.descriptors is not None:
            return self.descriptors
        if self.descriptor_source is None:
            raise ValueError("FrameParts has neither descriptors nor a descriptor source")
        return self.descriptor_source()


def frame_parts(x: FrameInputs, config: ModelConfig, *, part_source=None, superpixel_source=None,
                bins_source=None, shape: tuple[int, int] | None = None, lazy_descriptors: bool = False) -> FrameParts:
    """The features of one frame. ``part_source(name, compute)`` / ``superpixel_source(which,
    compute)`` / ``bins_source(compute)`` (3D prior bins) may serve cached arrays (default:
    compute). ``shape``: the frame's ``(H, W)`` if known (then ``x`` is read only by a
    ``compute``); ``lazy_descriptors``: the descriptors are read when first asked for
    (:meth:`FrameParts.descriptor_array`), not now."""
    part_source = part_source or (lambda name, compute: compute())
    superpixel_source = superpixel_source or (lambda which, compute: compute())
    bins_source = bins_source or (lambda compute: compute())
    shape = x.rgb.shape[:2] if shape is None else tuple(shape)
    grid = grid_points(shape, stride=config.descriptors.stride, patch=config.descriptors.patch)

    def descriptors() -> np.ndarray:
        parts = {name: part_source(name, lambda name=name: part_descriptors(
            name, rgb=x.rgb, depth=x.depth, points3d=x.points3d, normals=x.normals, grid=grid,
            config=config.descriptors)) for name in KINDS[config.descriptor]}
        return combine(config.descriptor, parts)

    held = None if lazy_descriptors else descriptors()
    # S_RGBD: the descriptors' pooling regions, or the boundary mask of the superpixel-edge
    # variants; neither for RGB-SIFT on S_RGB without them (not computed: 0.5 s per frame)
    needs_rgbd = config.superpixels == "rgbd" or (config.inference == "crf" and config.transitions.startswith("sp"))
    rgbd = superpixel_source("rgbd", lambda: superpixels_rgbd(x.rgb, x.depth, config.segmentation)) \
        if needs_rgbd else None
    sp = rgbd if config.superpixels == "rgbd" else superpixel_source(
        "rgb", lambda: superpixels_rgb(x.rgb, config.segmentation))
    bins = None
    if config.prior in ("3d", "3d-abs"):
        bins = bins_source(lambda: priors.bin_index(priors.room_coordinates(x.points3d, x.alignment),
                                                    config.prior3d))
    return FrameParts(grid=grid, descriptors=held, superpixels=sp, edge_superpixels=rgbd, prior_bins=bins,
                      descriptor_source=descriptors if lazy_descriptors else None)


def superpixel_targets(superpixels: np.ndarray, labels: np.ndarray, n_classes: int) -> np.ndarray:
    """Majority class (1..C) of the labelled pixels of each superpixel; 0 if it has none."""
    n_sp = int(superpixels.max()) + 1
    keep = labels > 0
    counts = np.bincount(superpixels[keep].astype(np.int64) * n_classes + labels[keep].astype(np.int64) - 1,
                         minlength=n_sp * n_classes).reshape(n_sp, n_classes)
    return np.where(counts.sum(axis=1) > 0, counts.argmax(axis=1) + 1, 0)


class SemanticModel:
    """The chapter-4 model (scikit-learn conventions: ``fit`` sets the ``_`` attributes)."""

    def __init__(self, config: ModelConfig = ModelConfig()) -> None:
        self.config = config

    def fit(self, frames: Callable[[], Iterable[tuple[FrameParts, np.ndarray]]], *, n_frames: int | None = None,
            codebook_source: Callable[[np.ndarray, Callable[[], np.ndarray]], np.ndarray] | None = None,
            appearance_source: Callable[[np.ndarray, Callable[[], tuple[np.ndarray, np.ndarray]],
                                         Callable[[np.ndarray, np.ndarray], dict]], dict] | None = None
            ) -> SemanticModel:
        """Train on ``(parts, labels)`` pairs, labels ``(H, W)`` in ``0..C`` (0 = unlabelled).

        ``frames()`` returns a fresh iterator each call; the data are streamed in at most two
        passes (1: dictionary sample and location prior; 2: superpixel descriptors), so the
        memory needed is the descriptor sample plus one ``(superpixels, atoms)`` float32 row block
        per frame, not the frames' features. ``codebook_source(sample, compute)`` may serve the
        dictionary atoms learned from the descriptor sample ``sample`` from a cache (the models
        of one descriptor kind and split share it); default: compute.
        ``appearance_source(atoms, training, train)`` may serve the appearance network's state
        (:meth:`AppearanceMLP.state`): ``training()`` runs pass 2 and returns the superpixel
        features and targets ``(x, y)``, ``train(x, y)`` trains the network; a cache keyed on
        what ``x, y`` are computed from (the dictionary ``atoms`` and the training frames) skips
        pass 2 altogether (the models that differ only in prior, inference or transitions train
        the same network). ``n_frames``: the number of frames ``frames()`` yields, if known (else
        one more pass counts them).
        """
        cfg = self.config
        if n_frames is None:
            n_frames = sum(1 for _ in frames())
        if not n_frames:
            raise ValueError("no training frames")
        rng = np.random.default_rng(cfg.seed)
        per_frame = max(50, cfg.dictionary_samples // n_frames)
        sample = []
        # a source keyed on the training frames may hold the dictionary already: then pass 1 reads
        # no descriptors (only what the prior needs)
        atoms = None if codebook_source is None or not hasattr(codebook_source, "cached") else \
            codebook_source.cached()

        def first_pass():  # the dictionary sample, while the prior reads the same frames' labels
            for parts, labels in frames():
                if atoms is None:
                    d = parts.descriptor_array()
                    sample.append(d if len(d) <= per_frame else d[rng.choice(len(d), per_frame, replace=False)])
                yield parts, labels

        self.prior_ = self._fit_prior(first_pass)
        if atoms is None:
            sample = np.vstack(sample)

            def learn() -> np.ndarray:
                return SiftCodebook.learn(sample, atoms=cfg.atoms, nonzero=cfg.nonzero,
                                          max_samples=cfg.dictionary_samples, seed=cfg.seed,
                                          fit_algorithm=cfg.dictionary_algorithm).atoms

            atoms = learn() if codebook_source is None else codebook_source(sample, learn)
        self.codebook_ = SiftCodebook(atoms=np.asarray(atoms, np.float32), nonzero=cfg.nonzero)
        sample = None  # free the descriptor sample before the next pass

        def training() -> tuple[np.ndarray, np.ndarray]:
            xs, ys = [], []
            for parts, labels in frames():
                t = superpixel_targets(parts.superpixels, labels, cfg.n_classes)
                xs.append(self.superpixel_features(parts)[t > 0].astype(np.float32))
                ys.append(t[t > 0])
            return np.vstack(xs), np.concatenate(ys)

        def train(x: np.ndarray, y: np.ndarray) -> dict:
            if len(y) == 0:
                raise ValueError("no labelled superpixels in the training frames")
            return AppearanceMLP(cfg.n_classes, cfg.mlp).fit(x, y).state()

        state = train(*training()) if appearance_source is None else \
            appearance_source(self.codebook_.atoms, training, train)
        self.appearance_ = AppearanceMLP.from_state(state, cfg.n_classes, cfg.mlp)
        return self

    def _fit_prior(self, frames) -> np.ndarray:
        """The location prior from one pass over ``frames()`` (the pass runs without a prior too)."""
        cfg = self.config
        if cfg.prior == "2d":
            return priors.fit_prior2d((y for _, y in frames()), cfg.n_classes)
        if cfg.prior in ("3d", "3d-abs"):
            return priors.fit_prior3d(((p.prior_bins, y) for p, y in frames()), cfg.n_classes, cfg.prior3d)
        for _ in frames():
            pass
        return np.zeros(0)

    def superpixel_features(self, parts: FrameParts) -> np.ndarray:
        codes = self.codebook_.encode(parts.descriptor_array())
        return superpixel_descriptors(codes, parts.grid, parts.superpixels)

    def _check(self) -> None:
        if not hasattr(self, "appearance_"):
            raise RuntimeError("SemanticModel is not fitted; call fit first")

    def superpixel_probabilities(self, parts: FrameParts) -> np.ndarray:
        """``(S, C)`` P(y | f_s) of each superpixel: the appearance part of the unary, the same
        for every prior, inference and transition variant."""
        self._check()
        return self.appearance_.predict_proba(self.superpixel_features(parts).astype(np.float32))

    def appearance(self, parts: FrameParts, probabilities: np.ndarray | None = None) -> np.ndarray:
        """``(H, W, C)`` P(y_i | f_s) per pixel (``probabilities``: :meth:`superpixel_probabilities`
        if already known)."""
        probs = self.superpixel_probabilities(parts) if probabilities is None else probabilities
        return probs[parts.superpixels]

    def location(self, parts: FrameParts) -> np.ndarray | None:
        """``(H, W, C)`` P(y_i, i), or None without a prior."""
        self._check()
        cfg = self.config
        if cfg.prior == "2d":
            return priors.lookup_prior2d(self.prior_, parts.superpixels.shape)
        if cfg.prior in ("3d", "3d-abs"):
            return priors.lookup_prior3d(self.prior_, parts.prior_bins)
        return None

    def unary(self, parts: FrameParts, probabilities: np.ndarray | None = None) -> np.ndarray:
        """``(H, W, C)`` phi = -log(P_app P_loc) (eq. 4.2)."""
        if self.config.prior in ("3d", "3d-abs"):
            rows, inverse = self._pair_unary(parts, probabilities)
            return rows[inverse].reshape(parts.superpixels.shape + (rows.shape[1],))
        loc = self.location(parts)
        if loc is None:  # constant per superpixel: the log of each superpixel's row, spread (same values)
            return self.superpixel_unary(parts, probabilities)[parts.superpixels]
        return -np.log(np.maximum(self.appearance(parts, probabilities) * loc, _EPS))

    def _pair_unary(self, parts: FrameParts, probabilities: np.ndarray | None = None
                    ) -> tuple[np.ndarray, np.ndarray]:
        """phi of a 3D-prior model per distinct (superpixel, prior bin) pair: ``(U, C)`` rows and
        each pixel's row ``(H W,)``. A pixel's phi depends only on its superpixel's P(y | f_s) and
        its bin's P(y, i), so this is eq. 4.2 on far fewer elements, with the same products and
        logs as per pixel (bit-identical to :func:`priors.lookup_prior3d` times the spread P)."""
        self._check()
        probs = self.superpixel_probabilities(parts) if probabilities is None else probabilities
        flat = self.prior_.reshape(self.prior_.shape[0], -1)
        n_bins = flat.shape[1] + 1                                  # bin -1 (no depth) -> 0
        pair = parts.superpixels.ravel().astype(np.int64) * n_bins + (parts.prior_bins.ravel() + 1)
        unique, inverse = np.unique(pair, return_inverse=True)
        sp, bins = unique // n_bins, unique % n_bins - 1
        loc = flat[:, np.maximum(bins, 0)].T
        loc[bins < 0] = 1.0 / flat.size
        return -np.log(np.maximum(probs[sp] * loc, _EPS)), inverse.reshape(-1)

    def superpixel_unary(self, parts: FrameParts, probabilities: np.ndarray | None = None) -> np.ndarray:
        """``(S, C)`` phi = -log P_app of each superpixel (the unary of a model without a prior)."""
        probs = self.superpixel_probabilities(parts) if probabilities is None else probabilities
        return -np.log(np.maximum(probs, _EPS))

    def predict(self, parts: FrameParts, inputs: FrameInputs, *,
                probabilities: np.ndarray | None = None) -> tuple[np.ndarray, dict]:
        """``(H, W)`` labels ``1..C`` and diagnostics (CRF energy, cycles, status, seconds);
        ``probabilities``: the frame's :meth:`superpixel_probabilities` if already known."""
        cfg = self.config
        if cfg.inference == "unary" and cfg.prior == "none":  # the per-pixel argmin is its superpixel's
            best = np.argmin(self.superpixel_unary(parts, probabilities), axis=1) + 1
            return best.astype(np.uint16)[parts.superpixels], {}
        if cfg.inference == "unary" and cfg.prior in ("3d", "3d-abs"):  # the argmin of each pixel's pair row
            rows, inverse = self._pair_unary(parts, probabilities)
            best = (np.argmin(rows, axis=1) + 1).astype(np.uint16)
            return best[inverse].reshape(parts.superpixels.shape), {}
        phi = self.unary(parts, probabilities)
        if cfg.inference == "unary":
            return (np.argmin(phi, axis=2) + 1).astype(np.uint16), {}
        weights = edge_weights(cfg.transitions, EdgeInputs(intensity=intensity(inputs.rgb), depth=inputs.depth,
                                                           superpixels=parts.edge_superpixels), cfg.transition)
        energy = PottsEnergy.on_grid(phi, weights, connectivity=cfg.transition.connectivity)
        cpu = time.process_time()
        result = alpha_expansion(energy, max_cycles=cfg.max_cycles)
        info = {"energy": result.energy, "initial_energy": result.trace[0], "cycles": result.iterations,
                "moves": result.info.get("moves"), "status": result.status, "crf_seconds": round(result.seconds, 3),
                "crf_cpu_seconds": round(time.process_time() - cpu, 3)}
        return (result.labels + 1).astype(np.uint16), info

    # -- arrays-only state ------------------------------------------------------------------------
    def state(self) -> dict[str, np.ndarray]:
        self._check()
        out = {"codebook_atoms": self.codebook_.atoms, "codebook_nonzero": np.array([self.codebook_.nonzero]),
               "prior": self.prior_}
        out.update({f"mlp_{k}": v for k, v in self.appearance_.state().items()})
        return out

    @classmethod
    def from_state(cls, config: ModelConfig, state: dict) -> SemanticModel:
        model = cls(config)
        model.codebook_ = SiftCodebook(atoms=np.asarray(state["codebook_atoms"], np.float32),
                                       nonzero=int(np.asarray(state["codebook_nonzero"]).reshape(-1)[0]))
        model.prior_ = np.asarray(state["prior"], np.float64)
        mlp = {k[4:]: v for k, v in state.items() if k.startswith("mlp_")}
        model.appearance_ = AppearanceMLP.from_state(mlp, config.n_classes, config.mlp)
        return model
