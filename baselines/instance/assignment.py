"""Stage 2 of the two-stage model: superpixel (or pixel) assignment to exemplars (thesis §6.1.2,
eqs. 6.5–6.7; Tables 6.1, 6.2).

Labels are the exemplars selected by stage 1 (``y_i ∈ 0..M-1``, exemplar ``m`` of class
``c_m``). With ``w = [W^{un} (K × D), w^{pair} (P,)]`` the score is::

    S(y) = Σ_i W^{un}_{c_{y_i}} · f_{i, y_i} − Σ_{ij} max(0, w^{pair} · g_{ij}) [y_i ≠ y_j]

(class-specific unary weights on the pixel-to-exemplar features ``f``, a learned Potts term on
the transition features ``g ≥ 0``). Inference is alpha-expansion
(:func:`nyud.baselines.inference.expansion.alpha_expansion`, the one shared implementation) on
the cost ``−S``; the Potts weight is clipped at 0 because expansion needs a metric (while
``w^{pair} · g ≥ 0`` the joint feature is exact; where clipping acts, the oracle is approximate
and BCFW counts it as inexact through the result's status). Trained as a structured SVM
(:func:`nyud.baselines.learning.bcfw.fit_bcfw`) with the Hamming loss over superpixels, weighted
unweighted (the thesis does not say whether superpixels are weighted by size).

Features (:func:`assignment_features`), per superpixel ``i`` and exemplar ``m`` — the subset of
Table 6.1 built here: bias; the fraction of ``i`` inside ``m``; the 2D distance from ``i``'s pixels
to ``m`` (pixels, divided by the image diagonal); the absolute mean RGB and LAB differences
between ``i`` and ``m`` (SLIC/other superpixels give ``i``); with 3D points, the mean distance of
``i``'s points to ``m``'s least-squares plane (metres) and how far ``i`` lies above ``m``'s top
and below its bottom (room ``z``). Transition features (:func:`transition_features`, Table 6.2
subset): bias, the mean learned boundary probability along the shared boundary (in place of Pb),
the absolute mean LAB difference and, with 3D points, the absolute mean depth difference.
Not built: normals/cuboid shape features, several Felzenszwalb superpixelations, and the
"Structured Forest Contours" transition feature (no model available here).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from nyud.baselines.hierarchy.adjacency import region_adjacency
from nyud.baselines.inference.expansion import alpha_expansion
from nyud.baselines.inference.potts import PottsEnergy
from nyud.baselines.inference.result import SolveResult

#: names of the columns of :func:`assignment_features` (and their order)
UNARY_FEATURES = ("bias", "inside", "distance_2d", "rgb_r", "rgb_g", "rgb_b", "lab_l", "lab_a", "lab_b",
                  "plane_distance", "above_top", "below_bottom")
#: names of the columns of :func:`transition_features`
PAIR_FEATURES = ("bias", "boundary", "lab_difference", "depth_difference")


def _means(sp: np.ndarray, values: np.ndarray, n: int) -> np.ndarray:
    """``(n, C)`` mean of ``values`` ``(H, W, C)`` over each superpixel (NaN-free values)."""
    flat = sp.ravel()
    counts = np.maximum(np.bincount(flat, minlength=n), 1)
    v = values.reshape(flat.size, -1)
    return np.stack([np.bincount(flat, v[:, c], minlength=n) for c in range(v.shape[1])], axis=1) / counts[:, None]


def _lab(rgb: np.ndarray) -> np.ndarray:
    from skimage.color import rgb2lab

    return rgb2lab(np.asarray(rgb, dtype=np.float64) / 255.0)


def assignment_features(superpixels: np.ndarray, exemplars: np.ndarray, rgb: np.ndarray,
                        points: np.ndarray | None = None, *,
                        colour_segments: np.ndarray | None = None) -> np.ndarray:
    """``(N, M, D)`` pixel-to-exemplar features (module docstring, :data:`UNARY_FEATURES`).

    ``superpixels`` ``(H, W)`` int 0..N-1 (the sites: superpixels, or every pixel its own site);
    ``exemplars`` ``(M, H, W)`` bool masks; ``rgb`` ``(H, W, 3)`` uint8; ``points`` ``(H, W, 3)``
    room coordinates (z up), NaN = no depth. ``colour_segments`` ``(H, W)``: when given, a
    pixel's colour is the mean colour of its segment (Table 6.1 C1: "pixel's SLIC superpixel")
    before the sites' means are taken — the pixel-site model's colour features.
    """
    sp = np.asarray(superpixels, dtype=np.int64)
    masks = np.asarray(exemplars, dtype=bool)
    n, m = int(sp.max()) + 1, masks.shape[0]
    h, w = sp.shape
    out = np.zeros((n, m, len(UNARY_FEATURES)))
    out[..., 0] = 1.0
    colour = np.concatenate([np.asarray(rgb, np.float64) / 255.0, _lab(rgb) / 100.0], axis=2)
    if colour_segments is not None:
        seg = np.asarray(colour_segments, dtype=np.int64)
        colour = _means(seg, colour, int(seg.max()) + 1)[seg]
    sp_colour = _means(sp, colour, n)
    sizes = np.maximum(np.bincount(sp.ravel(), minlength=n), 1)
    diag = float(np.hypot(h, w))
    have_3d = points is not None
    if have_3d:
        pts = np.asarray(points, dtype=np.float64)
        valid = np.all(np.isfinite(pts), axis=2)
        flat_pts = np.where(valid[..., None], pts, 0.0).reshape(-1, 3)
        vcount = np.bincount(sp.ravel(), valid.ravel().astype(float), minlength=n)
    for j in range(m):
        mask = masks[j]
        if not mask.any():
            out[:, j, 2] = 1.0
            continue
        out[:, j, 1] = np.bincount(sp.ravel(), mask.ravel().astype(float), minlength=n) / sizes
        dist = ndimage.distance_transform_edt(~mask) / diag
        out[:, j, 2] = np.bincount(sp.ravel(), dist.ravel(), minlength=n) / sizes
        out[:, j, 3:9] = np.abs(sp_colour - colour[mask].mean(axis=0))
        if have_3d:
            inside = mask & valid
            if inside.sum() >= 3:
                p = pts[inside]
                centre = p.mean(axis=0)
                normal = np.linalg.svd(p - centre, full_matrices=False)[2][-1]
                d = np.abs((flat_pts - centre) @ normal) * valid.ravel()
                out[:, j, 9] = np.bincount(sp.ravel(), d, minlength=n) / np.maximum(vcount, 1)
                top, bottom = p[:, 2].max(), p[:, 2].min()
                z = np.bincount(sp.ravel(), flat_pts[:, 2], minlength=n) / np.maximum(vcount, 1)
                out[:, j, 10] = np.where(vcount > 0, np.maximum(z - top, 0.0), 0.0)
                out[:, j, 11] = np.where(vcount > 0, np.maximum(bottom - z, 0.0), 0.0)
    return out


def transition_features(superpixels: np.ndarray, rgb: np.ndarray, boundary: np.ndarray,
                        points: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``(edges (F, 2), g (F, P))``: adjacent superpixels and their :data:`PAIR_FEATURES` (all ≥ 0)."""
    sp = np.asarray(superpixels, dtype=np.int64)
    n = int(sp.max()) + 1
    adj = region_adjacency(sp, n)
    edges = np.asarray(adj.edges, dtype=np.int64)
    g = np.zeros((len(edges), len(PAIR_FEATURES)))
    g[:, 0] = 1.0
    g[:, 1] = adj.boundary_mean(boundary)
    lab = _means(sp, _lab(rgb) / 100.0, n)
    g[:, 2] = np.abs(lab[edges[:, 0]] - lab[edges[:, 1]]).sum(axis=1)
    if points is not None:
        z = np.asarray(points, dtype=np.float64)
        depth = np.where(np.isfinite(z[..., 1]), z[..., 1], 0.0)[..., None]  # room y: forward
        dm = _means(sp, depth, n)[:, 0]
        g[:, 3] = np.abs(dm[edges[:, 0]] - dm[edges[:, 1]])
    return edges, g


@dataclass(frozen=True)
class AssignmentInput:
    """One image's stage-2 input: features of superpixels × selected exemplars."""

    features: np.ndarray          # (N, M, D)
    exemplar_classes: np.ndarray  # (M,) classes 1..K
    edges: np.ndarray             # (F, 2)
    pair_features: np.ndarray     # (F, P), >= 0


@dataclass(frozen=True)
class AssignmentModel:
    """The §6.1.2 CRF as a BCFW structured model (module docstring)."""

    num_classes: int
    num_features: int = len(UNARY_FEATURES)
    num_pair_features: int = len(PAIR_FEATURES)
    max_cycles: int = 10

    @property
    def size(self) -> int:
        return self.num_classes * self.num_features + self.num_pair_features

    def split(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        w = np.asarray(w, dtype=np.float64)
        k, d = self.num_classes, self.num_features
        return w[: k * d].reshape(k, d), w[k * d:]

    def unary_score(self, x: AssignmentInput, w: np.ndarray) -> np.ndarray:
        """``(N, M)`` ``W^{un}_{c_m} · f_{i,m}``."""
        wun, _ = self.split(w)
        return np.einsum("nmd,md->nm", np.asarray(x.features, float), wun[np.asarray(x.exemplar_classes) - 1])

    def potts(self, x: AssignmentInput, w: np.ndarray) -> np.ndarray:
        _, wp = self.split(w)
        return np.maximum(np.asarray(x.pair_features, float) @ wp, 0.0)

    def score(self, x: AssignmentInput, w: np.ndarray, y: np.ndarray) -> float:
        """``S(y)`` of the module docstring, evaluated directly."""
        y = np.asarray(y, dtype=np.int64)
        s = float(self.unary_score(x, w)[np.arange(y.size), y].sum())
        if len(x.edges):
            s -= float(self.potts(x, w)[y[x.edges[:, 0]] != y[x.edges[:, 1]]].sum())
        return s

    def joint_feature(self, x: AssignmentInput, y: np.ndarray) -> np.ndarray:
        y = np.asarray(y, dtype=np.int64)
        f = np.asarray(x.features, float)[np.arange(y.size), y]          # (N, D)
        un = np.zeros((self.num_classes, self.num_features))
        np.add.at(un, np.asarray(x.exemplar_classes)[y] - 1, f)
        pair = np.zeros(self.num_pair_features)
        if len(x.edges):
            cut = y[x.edges[:, 0]] != y[x.edges[:, 1]]
            pair = -np.asarray(x.pair_features, float)[cut].sum(axis=0)
        return np.concatenate([un.ravel(), pair])

    def loss(self, y_true: np.ndarray, y_pred: np.ndarray) -> float:
        """Hamming loss over superpixels, ``(1/N) Σ_i [y_i ≠ ŷ_i]``."""
        y_true, y_pred = np.asarray(y_true), np.asarray(y_pred)
        return float(np.mean(y_true != y_pred)) if y_true.size else 0.0

    def infer(self, x: AssignmentInput, w: np.ndarray, y_true: np.ndarray | None = None) -> SolveResult:
        score = self.unary_score(x, w)
        if y_true is not None:
            score = score + (1.0 / score.shape[0]) * (np.arange(score.shape[1])[None, :] != np.asarray(y_true)[:, None])
        energy = PottsEnergy(-score, np.asarray(x.edges).reshape(-1, 2), self.potts(x, w))
        res = alpha_expansion(energy, max_cycles=self.max_cycles)
        clipped = bool(np.any(np.asarray(x.pair_features, float) @ self.split(w)[1] < 0))
        return SolveResult(res.labels, res.energy, res.bound, res.status, res.iterations, res.seconds,
                           res.trace, {**res.info, "solver": "alpha-expansion", "potts_clipped": clipped})

    def loss_augmented(self, x: AssignmentInput, y_true: np.ndarray, w: np.ndarray) -> SolveResult:
        return self.infer(x, w, y_true)

    def predict(self, x: AssignmentInput, w: np.ndarray) -> np.ndarray:
        return self.infer(x, w).labels
