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


def _site_average(sp: np.ndarray, n: int, weight: np.ndarray | None = None):
    """``(n, P)`` sparse matrix averaging a per-pixel quantity over each site (``weight``: only
    those pixels count, e.g. the pixels with depth)."""
    from scipy import sparse

    flat = sp.ravel()
    wt = np.ones(flat.size) if weight is None else np.asarray(weight, dtype=np.float64).ravel()
    total = np.bincount(flat, wt, minlength=n)
    vals = wt / np.maximum(total, 1e-12)[flat]
    return sparse.csr_matrix((vals, (flat, np.arange(flat.size))), shape=(n, flat.size)), total


def _distance_maps(masks: np.ndarray, step: int) -> np.ndarray:
    """``(S, H, W)`` Euclidean distance (pixels) from every pixel to each mask (scipy's EDT).

    ``step > 1``: the EDT runs on ``step × step`` cells (a cell is in the mask if any of its
    pixels is), scaled back by ``step``; pixels inside the mask stay exactly 0. The error is at
    most ``step·√2`` pixels (``5.7`` at step 4: 0.7 % of a 640×480 diagonal), for a
    ``step²``-times smaller transform.
    """
    s, h, w = masks.shape
    if step <= 1:
        return np.stack([ndimage.distance_transform_edt(~m) for m in masks])
    hc, wc = -(-h // step), -(-w // step)
    pad = np.zeros((s, hc * step, wc * step), dtype=bool)
    pad[:, :h, :w] = masks
    coarse = pad.reshape(s, hc, step, wc, step).any(axis=(2, 4))
    out = np.empty((s, h, w))
    for j in range(s):
        d = ndimage.distance_transform_edt(~coarse[j]) * step
        out[j] = np.repeat(np.repeat(d, step, axis=0), step, axis=1)[:h, :w]
    out[masks] = 0.0
    return out


def assignment_features(superpixels: np.ndarray, exemplars: np.ndarray, rgb: np.ndarray,
                        points: np.ndarray | None = None, *,
                        colour_segments: np.ndarray | None = None, distance_step: int = 1,
                        chunk: int = 16, lab: np.ndarray | None = None) -> np.ndarray:
    """``(N, M, D)`` pixel-to-exemplar features (module docstring, :data:`UNARY_FEATURES`).

    ``superpixels`` ``(H, W)`` int 0..N-1 (the sites: superpixels, or every pixel its own site);
    ``exemplars`` ``(M, H, W)`` bool masks; ``rgb`` ``(H, W, 3)`` uint8; ``points`` ``(H, W, 3)``
    room coordinates (z up), NaN = no depth. ``colour_segments`` ``(H, W)``: when given, a
    pixel's colour is the mean colour of its segment (Table 6.1 C1: "pixel's SLIC superpixel")
    before the sites' means are taken — the pixel-site model's colour features.
    ``distance_step``: the 2D distance on a coarser grid (:func:`_distance_maps`; 1 = exact).
    ``lab``: the image in CIELAB (``skimage.color.rgb2lab``), when already computed.

    Every per-site mean is one sparse averaging product over ``chunk`` exemplars at a time; the
    exemplar's plane (least squares through its points) is the smallest-eigenvalue eigenvector
    of its points' covariance, from the same products.
    """
    sp = np.asarray(superpixels, dtype=np.int64)
    masks = np.asarray(exemplars, dtype=bool)
    n, m = int(sp.max()) + 1, masks.shape[0]
    h, w = sp.shape
    npix = h * w
    out = np.zeros((n, m, len(UNARY_FEATURES)))
    out[..., 0] = 1.0
    lab = _lab(rgb) if lab is None else lab
    colour = np.concatenate([np.asarray(rgb, np.float64) / 255.0, lab / 100.0], axis=2)
    if colour_segments is not None:
        seg = np.asarray(colour_segments, dtype=np.int64)
        colour = _means(seg, colour, int(seg.max()) + 1)[seg]
    colour = colour.reshape(npix, 6)
    avg, _ = _site_average(sp, n)
    sp_colour = avg @ colour
    diag = float(np.hypot(h, w))
    have_3d = points is not None
    if have_3d:
        pts = np.asarray(points, dtype=np.float64).reshape(npix, 3)
        valid = np.all(np.isfinite(pts), axis=1)
        pts = np.where(valid[:, None], pts, 0.0)
        avg_valid, vcount = _site_average(sp, n, valid)
        site_z = avg_valid @ pts[:, 2]
        has_depth = vcount > 0
        # per-pixel moments for the exemplars' centres and covariances
        moments = np.concatenate([valid[:, None].astype(float), pts,
                                  (pts[:, :, None] * pts[:, None, :]).reshape(npix, 9)], axis=1)
    flat_masks = masks.reshape(m, npix)
    for lo in range(0, m, chunk):
        idx = np.arange(lo, min(m, lo + chunk))
        mk = flat_masks[idx]                                   # (S, P) bool
        mkf = mk.astype(np.float64)
        size = mkf.sum(axis=1)
        empty = size == 0
        out[:, idx, 1] = (avg @ mkf.T)
        dist = _distance_maps(masks[idx], distance_step).reshape(idx.size, npix) / diag
        out[:, idx, 2] = avg @ dist.T
        out[:, idx[empty], 2] = 1.0
        mean_colour = (mkf @ colour) / np.maximum(size, 1)[:, None]
        out[:, idx, 3:9] = np.abs(sp_colour[:, None, :] - mean_colour[None, :, :])
        out[:, idx[empty], 3:9] = 0.0
        if not have_3d:
            continue
        mom = mkf @ moments                                    # (S, 13): count, Σp, Σpp^T
        cnt = mom[:, 0]
        ok = cnt >= 3
        if not ok.any():
            continue
        centre = mom[:, 1:4] / np.maximum(cnt, 1)[:, None]
        cov = mom[:, 4:].reshape(-1, 3, 3) / np.maximum(cnt, 1)[:, None, None] - centre[:, :, None] * centre[:, None, :]
        normal = np.linalg.eigh(np.where(ok[:, None, None], cov, np.eye(3)))[1][:, :, 0]   # (S, 3)
        d = np.abs(pts @ normal.T - (centre * normal).sum(axis=1)[None, :])                # (P, S)
        out[:, idx[ok], 9] = (avg_valid @ d)[:, ok]
        zin = np.where(mk & valid[None, :], pts[:, 2][None, :], np.nan)
        with np.errstate(all="ignore"):
            top, bottom = np.nanmax(zin, axis=1), np.nanmin(zin, axis=1)
        out[:, idx[ok], 10] = np.where(has_depth[:, None], np.maximum(site_z[:, None] - top[ok][None, :], 0.0), 0.0)
        out[:, idx[ok], 11] = np.where(has_depth[:, None], np.maximum(bottom[ok][None, :] - site_z[:, None], 0.0), 0.0)
    return out


def transition_features(superpixels: np.ndarray, rgb: np.ndarray, boundary: np.ndarray,
                        points: np.ndarray | None = None, *,
                        lab: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``(edges (F, 2), g (F, P))``: adjacent superpixels and their :data:`PAIR_FEATURES` (all ≥ 0)."""
    sp = np.asarray(superpixels, dtype=np.int64)
    n = int(sp.max()) + 1
    adj = region_adjacency(sp, n)
    edges = np.asarray(adj.edges, dtype=np.int64)
    g = np.zeros((len(edges), len(PAIR_FEATURES)))
    g[:, 0] = 1.0
    g[:, 1] = adj.boundary_mean(boundary)
    lab = _means(sp, (_lab(rgb) if lab is None else lab) / 100.0, n)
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
