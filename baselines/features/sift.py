"""Bag of sparse-coded SIFT for region classification (thesis Table 7.2, A1).

Dense SIFT descriptors (OpenCV ``SIFT.compute`` on a regular grid of keypoints, ``step`` pixels
apart, ``size`` pixels wide) are assigned to the region under each keypoint. A dictionary ``D``
of ``atoms`` unit vectors is learned from training descriptors with scikit-learn's
``MiniBatchDictionaryLearning``; each descriptor ``x`` is sparse-coded with orthogonal matching
pursuit (``min ||x - D a||`` s.t. ``||a||_0 <= nonzero``), and a region's feature is the max
pooling of ``|a|`` over its descriptors, L2-normalised (Yang et al., CVPR 2009). The thesis uses
1000 atoms; the default here is smaller so training fits the demo's time budget.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np


def dense_sift(gray: np.ndarray, *, step: int = 8, size: int = 16) -> tuple[np.ndarray, np.ndarray]:
    """Dense SIFT of a uint8 grey image: ``(N, 2)`` int keypoint ``(row, col)`` and ``(N, 128)`` uint8."""
    h, w = gray.shape
    half = size // 2
    rows = np.arange(half, h - half + 1, step)
    cols = np.arange(half, w - half + 1, step)
    if rows.size == 0 or cols.size == 0:
        return np.zeros((0, 2), int), np.zeros((0, 128), np.uint8)
    rr, cc = np.meshgrid(rows, cols, indexing="ij")
    keypoints = [cv2.KeyPoint(float(c), float(r), float(size)) for r, c in zip(rr.ravel(), cc.ravel())]
    sift = cv2.SIFT_create()
    keypoints, desc = sift.compute(gray, keypoints)
    if desc is None:
        return np.zeros((0, 2), int), np.zeros((0, 128), np.uint8)
    pos = np.array([[int(round(k.pt[1])), int(round(k.pt[0]))] for k in keypoints], dtype=int)
    return pos, np.clip(np.round(desc), 0, 255).astype(np.uint8)


def _octave_of(size: float, layers: int = 3, sigma: float = 1.6) -> int:
    """OpenCV's packed ``KeyPoint.octave`` of a keypoint of diameter ``size``: the pyramid octave
    and layer its detector would give it (``size = 2 sigma 2^(octave + layer / layers)``)."""
    x = math.log2(max(size, 2 * sigma) / (2 * sigma))
    octave, layer = int(math.floor(x)), int(round((x - math.floor(x)) * layers))
    if layer == 0 and octave > 0:
        octave, layer = octave - 1, layers
    return (octave & 255) | (max(layer, 1) << 8)


def sift_at(gray: np.ndarray, points: np.ndarray, *, size: int = 40) -> np.ndarray:
    """``(N, 128)`` float32 OpenCV SIFT descriptors of a uint8 grey image at given ``(row, col)``
    points, keypoint diameter ``size``, orientation 0 (upright, as dense SIFT).

    Each keypoint carries the pyramid octave/layer OpenCV's detector would assign to its size
    (:func:`_octave_of`), so the descriptor is computed on the Gaussian layer of its scale, as
    SIFT does; a bare ``KeyPoint(x, y, 40)`` (octave 0) samples the full-resolution image over
    the 40-pixel window instead, unsmoothed and ~50x slower. Any keypoint OpenCV drops raises
    ``ValueError`` rather than misaligning rows.
    """
    if len(points) == 0:
        return np.zeros((0, 128), np.float32)
    octave = _octave_of(float(size))
    keypoints = [cv2.KeyPoint(float(c), float(r), float(size), -1, 0, octave) for r, c in points]
    kept, desc = cv2.SIFT_create().compute(gray, keypoints)
    if desc is None or len(kept) != len(points):
        raise ValueError(f"OpenCV SIFT dropped {len(points) - len(kept or ())} of {len(points)} keypoints")
    return desc.astype(np.float32)


def region_descriptors(rgb: np.ndarray, regions: np.ndarray, *, step: int = 8,
                       size: int = 16) -> tuple[np.ndarray, np.ndarray]:
    """Dense SIFT of a frame with the region id under each keypoint (0 = none dropped)."""
    gray = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
    pos, desc = dense_sift(gray, step=step, size=size)
    owner = regions[pos[:, 0], pos[:, 1]] if len(pos) else np.zeros(0, int)
    keep = owner > 0
    return owner[keep].astype(np.int32), desc[keep]


def _normalise(desc: np.ndarray) -> np.ndarray:
    x = desc.astype(np.float32)
    n = np.linalg.norm(x, axis=1, keepdims=True)
    return x / np.maximum(n, 1e-6)


@dataclass
class SiftCodebook:
    """A learned SIFT dictionary and the region pooling that uses it."""

    atoms: np.ndarray
    nonzero: int = 3

    @property
    def size(self) -> int:
        return int(self.atoms.shape[0])

    @classmethod
    def learn(cls, descriptors: np.ndarray, *, atoms: int = 64, nonzero: int = 3, max_samples: int = 4000,
              epochs: int = 3, seed: int = 0, alpha: float = 0.5, fit_algorithm: str = "lars") -> SiftCodebook:
        """Learn ``atoms`` dictionary atoms from ``(N, 128)`` descriptors.

        Dictionary learning runs ``epochs`` passes of mini-batches over a random subsample of
        ``max_samples`` unit-normalised descriptors (its cost grows with both); ``alpha`` is the
        L1 weight of the learning objective (the ECCV'12 code uses 0.1). ``fit_algorithm`` is
        scikit-learn's lasso solver for the codes during learning: ``"lars"`` (default) or
        ``"cd"`` (coordinate descent: the same objective, about 2x faster at 256 atoms).
        """
        import warnings

        from sklearn.decomposition import MiniBatchDictionaryLearning
        from sklearn.exceptions import ConvergenceWarning

        rng = np.random.default_rng(seed)
        x = _normalise(descriptors)
        if len(x) > max_samples:
            x = x[rng.choice(len(x), max_samples, replace=False)]
        n_atoms = max(1, min(atoms, len(x)))
        learner = MiniBatchDictionaryLearning(n_components=n_atoms, alpha=alpha, batch_size=256, max_iter=epochs,
                                              fit_algorithm=fit_algorithm, transform_algorithm="omp",
                                              random_state=seed)
        with warnings.catch_warnings():  # "cd" warns when a batch's lasso stops short of tol 1e-8
            warnings.simplefilter("ignore", ConvergenceWarning)
            learner.fit(x)
        book = learner.components_.astype(np.float32)
        if n_atoms < atoms:  # too few descriptors: pad with zero atoms so feature sizes are fixed
            book = np.vstack([book, np.zeros((atoms - n_atoms, book.shape[1]), np.float32)])
        return cls(atoms=book, nonzero=nonzero)

    def encode_sparse(self, descriptors: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """OMP codes of ``(N, 128)`` descriptors as ``(N, s)`` atom indices and coefficients.

        Orthogonal matching pursuit, batched over descriptors: ``s = min(nonzero, live atoms)``
        rounds each pick the live atom most correlated with the residual (``argmax |r . d|``,
        already-picked atoms excluded), then refit all picked atoms by least squares (normal
        equations) and update ``r = x - A^T c``. The same greedy rule as scikit-learn's
        ``orthogonal_mp_gram``, but one matrix product per round for all descriptors instead
        of a Python loop per descriptor (what makes K = 1000 atoms affordable). A descriptor
        whose residual vanishes early gets coefficient 0 for the remaining picks.
        """
        live = np.flatnonzero(np.linalg.norm(self.atoms, axis=1) > 0)
        n = len(descriptors)
        steps = min(self.nonzero, live.size)
        if n == 0 or steps == 0:
            return np.zeros((n, 0), np.int64), np.zeros((n, 0), np.float32)
        x = _normalise(descriptors).astype(np.float64)
        d = self.atoms[live].astype(np.float64)
        # the selection products in float32 (half the cost of the (N, K) product each round; a
        # pick differs from float64's only on a tie within ~1e-7), the least squares in float64
        d32 = d.astype(np.float32)
        rows = np.arange(n)
        picked = np.zeros((n, steps), np.int64)
        coef = np.zeros((n, 0))
        residual = x
        for k in range(steps):
            corr = np.abs(residual.astype(np.float32) @ d32.T)
            corr[rows[:, None], picked[:, :k]] = -1.0
            picked[:, k] = np.argmax(corr, axis=1)
            a = d[picked[:, : k + 1]]                                # (N, k+1, 128)
            gram = np.einsum("nif,njf->nij", a, a) + 1e-12 * np.eye(k + 1)
            coef = np.linalg.solve(gram, np.einsum("nif,nf->ni", a, x)[..., None])[..., 0]
            if k + 1 < steps:
                residual = x - np.einsum("ni,nif->nf", coef, a)
        return live[picked], coef.astype(np.float32)

    def encode(self, descriptors: np.ndarray) -> np.ndarray:
        """Sparse codes ``(N, atoms)`` by orthogonal matching pursuit (:meth:`encode_sparse`)."""
        idx, val = self.encode_sparse(descriptors)
        codes = np.zeros((len(descriptors), self.size), np.float32)
        if idx.size:
            codes[np.arange(len(descriptors))[:, None], idx] = val
        return codes

    def pool(self, owner: np.ndarray, descriptors: np.ndarray, n_regions: int) -> np.ndarray:
        """``(R, atoms)`` max-pooled ``|code|`` per region (rows for regions without keypoints are 0)."""
        out = np.zeros((n_regions, self.size), np.float32)
        if len(descriptors) == 0:
            return out
        idx, val = self.encode_sparse(descriptors)
        if idx.size:
            np.maximum.at(out, (np.repeat(owner - 1, idx.shape[1]), idx.ravel()), np.abs(val).ravel())
        norm = np.linalg.norm(out, axis=1, keepdims=True)
        return out / np.maximum(norm, 1e-9)
