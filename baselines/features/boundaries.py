"""Learned per-pixel boundary probability from local RGB-D cues (the thesis's Pb/gPb stand-in).

The thesis starts its trees from gPb (Pb for the greedy tree, section 5.2.1), which has no
Python implementation. nyud learns a boundary probability instead: local cues at every pixel,
then a gradient-boosted classifier (scikit-learn) trained on the training split's instance
boundaries.

Cues (:func:`local_cues`, columns named in :data:`CUE_NAMES` per cue set):

============  ==============================================================================
colour        CIE Lab L, a, b: Gaussian-derivative gradient at scales sigma = 1, 2, 4 px and
              orientations 0, 45, 90, 135 degrees; per channel and scale the maximum and the
              minimum over orientations (edge strength and its anisotropy) -> 18 columns
depth         gradient of log depth (relative depth discontinuity) at sigma = 1, 2, 4; the
              relative depth range (max - min) / median in a 5x5 window; missing depth nearby
normals       surface-normal gradient magnitude at sigma = 2, 4, and its convex and concave
              parts (the positive and negative divergence of the normal field in the image,
              after Gupta et al. CVPR'13's convex/concave normal gradients) -> 6 columns
============  ==============================================================================

Cue sets: ``rgb`` (colour), ``depth`` (depth + normals), ``rgbd`` (all). Depth is the
registered (filled) depth in metres, NaN = none.

Targets (:func:`boundary_targets`): a pixel is a boundary pixel when one of its 4-neighbours
belongs to another ground-truth instance region; pixels next to unlabelled ground truth are not
used for training.

Evaluation (:func:`boundary_prf`): thresholded probabilities are thinned (non-maximum
suppression across the cue orientation), then precision = share of predicted boundary pixels
with a ground-truth boundary pixel within ``tolerance`` pixels (Euclidean distance transform),
recall = share of ground-truth boundary pixels with a predicted one within ``tolerance``. This is
a tolerance match, not the one-to-one (bipartite) matching of the BSDS benchmark, so one
predicted pixel may explain several ground-truth pixels. F is reported at the best fixed
threshold over the split (ODS).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy import ndimage as ndi

from nyud.errors import ValidationError

CUE_SETS = ("rgb", "depth", "rgbd")
COLOUR_SCALES = (1.0, 2.0, 4.0)
DEPTH_SCALES = (1.0, 2.0, 4.0)
NORMAL_SCALES = (2.0, 4.0)
ORIENTATIONS_DEG = (0.0, 45.0, 90.0, 135.0)


def _colour_names() -> list[str]:
    return [f"{c}_s{s:g}_{k}" for c in "Lab" for s in COLOUR_SCALES for k in ("max", "min")]


def _depth_names() -> list[str]:
    names = [f"logdepth_grad_s{s:g}" for s in DEPTH_SCALES] + ["depth_range_5", "depth_missing_5"]
    for s in NORMAL_SCALES:
        names += [f"normal_grad_s{s:g}", f"normal_convex_s{s:g}", f"normal_concave_s{s:g}"]
    return names


#: column names of each cue set (the order of :func:`local_cues`' last axis)
CUE_NAMES: dict[str, tuple[str, ...]] = {
    "rgb": tuple(_colour_names()),
    "depth": tuple(_depth_names()),
    "rgbd": tuple(_colour_names() + _depth_names()),
}


def _gauss_derivatives(image: np.ndarray, sigma: float) -> tuple[np.ndarray, np.ndarray]:
    smooth = cv2.GaussianBlur(image, (0, 0), sigma, borderType=cv2.BORDER_REFLECT)
    gx = cv2.Sobel(smooth, cv2.CV_32F, 1, 0, ksize=3) / 8.0
    gy = cv2.Sobel(smooth, cv2.CV_32F, 0, 1, ksize=3) / 8.0
    return gx, gy


def _channels_last(cols: list[np.ndarray]) -> np.ndarray:
    """``(H, W, F)`` float32 view of the cue planes stored plane by plane, so that
    ``reshape(-1, F)`` is column-major without a copy (the layout tree prediction reads fastest)."""
    return np.stack(cols, axis=0).astype(np.float32, copy=False).transpose(1, 2, 0)


def _colour_planes(rgb: np.ndarray) -> list[np.ndarray]:
    lab = cv2.cvtColor(np.ascontiguousarray(rgb, dtype=np.uint8), cv2.COLOR_RGB2LAB).astype(np.float32) / 255.0
    cols = []
    half = np.float32(np.sqrt(0.5))
    for c in range(3):
        for s in COLOUR_SCALES:
            gx, gy = _gauss_derivatives(lab[..., c], s)
            # |cos t gx + sin t gy| at t = 0, 45, 90, 135 degrees
            o0, o90 = np.abs(gx), np.abs(gy)
            o45, o135 = np.abs(gx + gy) * half, np.abs(gy - gx) * half
            cols += [np.maximum(np.maximum(o0, o90), np.maximum(o45, o135)),
                     np.minimum(np.minimum(o0, o90), np.minimum(o45, o135))]
    return cols


def colour_cues(rgb: np.ndarray) -> np.ndarray:
    """``(H, W, 18)`` oriented Lab gradients (module docstring), float32."""
    return _channels_last(_colour_planes(rgb))


def depth_cues(depth: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """``(H, W, 11)`` depth-discontinuity and normal-gradient cues (module docstring), float32.

    ``depth``: ``(H, W)`` metres, NaN = none; ``normals``: ``(H, W, 3)`` unit camera-frame
    normals (NaN = none), e.g. :func:`nyud.baselines.geometry.estimate_normals`.
    """
    return _channels_last(_depth_planes(depth, normals))


def _depth_planes(depth: np.ndarray, normals: np.ndarray) -> list[np.ndarray]:
    depth = np.asarray(depth, dtype=np.float32)
    valid = np.isfinite(depth) & (depth > 0)
    fill = float(np.median(depth[valid])) if valid.any() else 1.0
    logd = np.log(np.where(valid, depth, fill)).astype(np.float32)
    cols = []
    for s in DEPTH_SCALES:
        gx, gy = _gauss_derivatives(logd, s)
        cols.append(np.hypot(gx, gy))
    d = np.where(valid, depth, fill).astype(np.float32)
    kernel = np.ones((5, 5), np.uint8)
    hi = cv2.dilate(d, kernel)
    lo = cv2.erode(d, kernel)
    cols.append((hi - lo) / np.maximum(cv2.medianBlur(d, 5), 1e-3))
    cols.append(cv2.blur((~valid).astype(np.float32), (5, 5)))
    nrm = np.where(np.isfinite(normals), normals, 0.0).astype(np.float32)
    for s in NORMAL_SCALES:
        dx = np.zeros(depth.shape, np.float32)
        mag = np.zeros(depth.shape, np.float32)
        for c in range(3):
            gx, gy = _gauss_derivatives(nrm[..., c], s)
            mag += gx * gx + gy * gy
            # divergence of the image-plane normal components: n_x grows to the right and
            # n_y downwards over a convex crease (normals spread apart), the reverse on a concave one
            if c == 0:
                dx += gx
            elif c == 1:
                dx += gy
        cols += [np.sqrt(mag), np.maximum(dx, 0.0), np.maximum(-dx, 0.0)]
    return cols


def local_cues(rgb: np.ndarray, depth: np.ndarray | None, normals: np.ndarray | None, *,
               cue_set: str = "rgbd") -> np.ndarray:
    """Every cue column of ``cue_set`` (:data:`CUE_NAMES`) at every pixel, ``(H, W, F)`` float32."""
    if cue_set not in CUE_SETS:
        raise ValidationError("unknown boundary cue set", field="cue_set", expected=CUE_SETS, got=cue_set)
    planes = []
    if cue_set in ("rgb", "rgbd"):
        planes += _colour_planes(rgb)
    if cue_set in ("depth", "rgbd"):
        if depth is None or normals is None:
            raise ValidationError("depth cues need depth and normals", field="depth", expected="(H, W) depth",
                                  got=None)
        planes += _depth_planes(depth, normals)
    return _channels_last(planes)


def boundary_targets(regions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Ground-truth boundary pixels of a region map (0 = unlabelled) and the pixels usable for training.

    Returns ``(boundary, usable)``, both ``(H, W)`` bool: ``boundary`` marks pixels with a
    4-neighbour in another labelled region; ``usable`` excludes unlabelled pixels and their
    4-neighbours (their true class is unknown).
    """
    r = np.asarray(regions)
    boundary = np.zeros(r.shape, bool)
    near_void = r == 0
    # horizontal neighbours (columns c, c+1), then vertical ones (rows r, r+1)
    a, b = r[:, :-1], r[:, 1:]
    diff, void = (a != b) & (a > 0) & (b > 0), (a == 0) | (b == 0)
    boundary[:, :-1] |= diff
    boundary[:, 1:] |= diff
    near_void[:, :-1] |= void
    near_void[:, 1:] |= void
    a, b = r[:-1, :], r[1:, :]
    diff, void = (a != b) & (a > 0) & (b > 0), (a == 0) | (b == 0)
    boundary[:-1, :] |= diff
    boundary[1:, :] |= diff
    near_void[:-1, :] |= void
    near_void[1:, :] |= void
    return boundary, ~near_void


def require_fitted(model, attribute: str) -> None:
    """Refuse an unfitted model (scikit-learn's ``NotFittedError``)."""
    if not hasattr(model, attribute):
        from sklearn.exceptions import NotFittedError

        raise NotFittedError(f"{type(model).__name__} is not fitted yet: call fit() first")


@dataclass(frozen=True)
class BoundaryClassifierConfig:
    """The boundary classifier (scikit-learn ``HistGradientBoostingClassifier``)."""

    cue_set: str = "rgbd"
    #: boosting rounds and leaves per tree (prediction on 307,200 pixels costs ~rounds x depth)
    rounds: int = 30
    max_leaf_nodes: int = 15
    learning_rate: float = 0.15
    #: training pixels per frame, drawn uniformly from the usable pixels (so the probability is
    #: calibrated to the true boundary rate, which the UCM thresholds rely on)
    pixels_per_frame: int = 6000
    seed: int = 0


class BoundaryClassifier:
    """``P(boundary | local cues)`` per pixel (scikit-learn estimator conventions).

    ``fit(cues, targets)`` on stacked ``(N, F)`` cue rows and 0/1 targets; :meth:`predict_map`
    on a ``(H, W, F)`` cue image returns the ``(H, W)`` float32 boundary probability.
    """

    def __init__(self, config: BoundaryClassifierConfig | None = None) -> None:
        self.config = config or BoundaryClassifierConfig()

    def fit(self, x: np.ndarray, y: np.ndarray) -> BoundaryClassifier:
        from sklearn.ensemble import HistGradientBoostingClassifier

        cfg = self.config
        x = np.asarray(x, np.float32)
        y = np.asarray(y).astype(np.int64)
        if x.ndim != 2 or x.shape[1] != len(CUE_NAMES[cfg.cue_set]) or len(x) != len(y):
            raise ValidationError("cue rows do not match the cue set", field="x",
                                  expected=f"(N, {len(CUE_NAMES[cfg.cue_set])})", got=x.shape)
        if np.unique(y).size < 2:
            raise ValidationError("boundary training needs boundary and non-boundary pixels", field="y",
                                  expected="both 0 and 1", got=np.unique(y).tolist())
        model = HistGradientBoostingClassifier(max_iter=cfg.rounds, max_leaf_nodes=cfg.max_leaf_nodes,
                                               learning_rate=cfg.learning_rate, early_stopping=False,
                                               random_state=cfg.seed)
        self.model_ = model.fit(x, y)
        return self

    def predict_proba(self, x: np.ndarray) -> np.ndarray:
        require_fitted(self, "model_")
        # column-major float64: scikit-learn's tree predictor reads it about twice as fast as
        # row-major (measured on 307,200 x 29 cue rows), and converts to float64 anyway
        return self.model_.predict_proba(np.asfortranarray(x, dtype=np.float64))[:, 1].astype(np.float32)

    def predict_map(self, cues: np.ndarray) -> np.ndarray:
        h, w, f = cues.shape
        return self.predict_proba(cues.reshape(-1, f)).reshape(h, w)

    def state(self) -> dict:
        return {"model_": self.model_}


def sample_training_pixels(cues: np.ndarray, regions: np.ndarray, *, pixels: int,
                           rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Training rows of one frame: ``pixels`` usable pixels drawn uniformly (no class balancing)."""
    boundary, usable = boundary_targets(regions)
    pool = np.flatnonzero(usable.ravel())
    take = np.sort(rng.choice(pool, min(pixels, pool.size), replace=False)) if pool.size else pool
    flat = cues.reshape(-1, cues.shape[-1])
    return flat[take], boundary.ravel()[take].astype(np.int8)


def thin_boundaries(prob: np.ndarray) -> np.ndarray:
    """Non-maximum suppression of a boundary map across its local gradient direction (4 directions).

    A pixel is kept when its value is at least that of both neighbours across the edge
    direction estimated from the map's own gradient (as in Canny / BSDS ``nonmax``).
    """
    p = cv2.GaussianBlur(prob.astype(np.float32), (0, 0), 1.0)
    gx = cv2.Sobel(p, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(p, cv2.CV_32F, 0, 1, ksize=3)
    angle = (np.degrees(np.arctan2(gy, gx)) + 180.0) % 180.0
    sector = np.round(angle / 45.0).astype(np.int64) % 4  # 0: x, 1: diagonal, 2: y, 3: anti-diagonal
    pad = np.pad(prob, 1, mode="constant")
    h, w = prob.shape
    keep = np.zeros(prob.shape, bool)
    for k, (dy, dx) in enumerate(((0, 1), (1, 1), (1, 0), (1, -1))):
        a = pad[1 + dy:1 + dy + h, 1 + dx:1 + dx + w]
        b = pad[1 - dy:1 - dy + h, 1 - dx:1 - dx + w]
        keep |= (sector == k) & (prob >= a) & (prob >= b)
    return keep


@dataclass(frozen=True)
class BoundaryCounts:
    """Tolerance-matched boundary pixel counts at each threshold (sum over frames for ODS)."""

    thresholds: np.ndarray
    matched_pred: np.ndarray   # predicted pixels with a ground-truth pixel within tolerance
    pred: np.ndarray           # predicted pixels
    matched_gt: np.ndarray     # ground-truth pixels with a predicted pixel within tolerance
    gt: np.ndarray             # ground-truth pixels (same at every threshold)

    def __add__(self, other: BoundaryCounts) -> BoundaryCounts:
        return BoundaryCounts(self.thresholds, self.matched_pred + other.matched_pred, self.pred + other.pred,
                              self.matched_gt + other.matched_gt, self.gt + other.gt)

    def summary(self) -> dict:
        """Precision, recall and F at the best threshold (ODS) and the curve."""
        with np.errstate(invalid="ignore", divide="ignore"):
            precision = np.where(self.pred > 0, self.matched_pred / np.maximum(self.pred, 1), 1.0)
            recall = self.matched_gt / np.maximum(self.gt, 1)
            f = np.where(precision + recall > 0, 2 * precision * recall / (precision + recall), 0.0)
        best = int(np.argmax(f))
        return {"precision": float(precision[best]), "recall": float(recall[best]), "f": float(f[best]),
                "threshold": float(self.thresholds[best]),
                "curve": {"threshold": self.thresholds.tolist(), "precision": precision.tolist(),
                          "recall": recall.tolist()}}


def boundary_prf(prob: np.ndarray, gt_boundary: np.ndarray, *, tolerance: float = 2.0,
                 thresholds: np.ndarray | None = None, usable: np.ndarray | None = None) -> BoundaryCounts:
    """Tolerance-matched counts of one frame (module docstring), at each threshold.

    ``usable`` (default all) masks the pixels that count (e.g. outside unlabelled ground truth).
    """
    thresholds = np.linspace(0.05, 0.95, 19) if thresholds is None else np.asarray(thresholds, float)
    usable = np.ones(prob.shape, bool) if usable is None else usable
    gt = gt_boundary & usable
    dist_to_gt = ndi.distance_transform_edt(~gt) if gt.any() else np.full(prob.shape, np.inf)
    thin = thin_boundaries(prob) & usable
    mp, np_, mg = [], [], []
    for t in thresholds:
        pred = thin & (prob >= t)
        np_.append(int(pred.sum()))
        mp.append(int((pred & (dist_to_gt <= tolerance)).sum()))
        if pred.any():
            dist_to_pred = ndi.distance_transform_edt(~pred)
            mg.append(int((gt & (dist_to_pred <= tolerance)).sum()))
        else:
            mg.append(0)
    n_gt = int(gt.sum())
    return BoundaryCounts(thresholds, np.array(mp), np.array(np_), np.array(mg), np.full(len(thresholds), n_gt))
