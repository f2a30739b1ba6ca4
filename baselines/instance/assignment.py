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

Features (:func:`exemplar_features` from a frame's :func:`site_table`; :func:`assignment_features`
for exemplars given as masks), per site ``i`` (a superpixel, or a pixel) and exemplar ``m``, by
Table 6.1 row; for a superpixel site a per-pixel quantity is averaged over its pixels, and the
3D rows use the site's point/normal moments:

- bias; D1 the fraction of ``i`` inside ``m``; D2 the 2D distance ``d`` from ``i``'s pixels to
  ``m`` (EDT, on ``distance_step`` cells) as ``d/diag``, ``√(d/diag)`` and
  ``log(1+d)/log(1+diag)`` (``diag``: the image diagonal in pixels; 1 for an empty exemplar);
- C1 the absolute mean RGB (/255) and LAB (/100) differences per channel between ``i`` (its
  SLIC superpixel's colour for pixel sites) and ``m``; and for each of the four EGBS
  (Felzenszwalb–Huttenlocher, :data:`EGBS_SCALES`) superpixelations the Euclidean RGB and LAB
  distances between ``m``'s mean colour and the mean over ``i``'s pixels of their EGBS
  segment's mean colour;
- E1 the RMS planar disparity ``√E_i[(n_m·p − d_m)²]`` (metres) of ``i``'s points to ``m``'s
  least-squares plane (exact from the second moments; a pixel site's is its own ``|n·p − d|``),
  E2 whether it is below each of :data:`PLANE_THRESHOLDS`; E3 the distance in the ground plane
  (room ``x, y``) from ``i``'s mean point to ``m``'s axis-aligned footprint (min/max of its
  points); E4 the same distance to ``m``'s footprint "minus outlying points": per axis, the
  interval from the ``⌊qn⌋+1``-th to the ``(n−⌊qn⌋)``-th smallest of its ``n`` points'
  coordinates (``q`` = :data:`TRIM_FRACTION`, ours), read from per-leaf histograms of
  :data:`GROUND_BIN` and rounded outwards to the bin edges (the distance is at most one bin·√2
  short of the exact one);
- S1 ``1 − E_i[(n_p·n_m)²]``, the mean squared sine of the angle between ``i``'s normals and
  ``m``'s plane normal; S2 the fraction of ``i`` on ``m``'s dominant horizontal and dominant
  vertical detected plane (the geometry pass's RANSAC planes, :func:`plane_kinds`; the plane
  with most of ``m``'s pixels); S3 the fraction of ``i`` on any horizontal or vertical plane;
  S4 ``[m forms a cuboid] · [i's mean point in m's room-axis box ± 5 cm]``, where ``m`` forms a
  cuboid when its dominant horizontal and vertical planes each hold ≥ 15 % of its points and
  together ≥ 50 % (ours: the thesis gives no rule);
- P1/P2 (as earlier sessions built them): how far ``i``'s mean height lies above ``m``'s top and
  below its bottom.

3D features are 0 where the site or the exemplar (fewer than 3 points) has no depth. Not built:
the thesis's exact EGBS
parameters (its footnotes are lost), and the "Structured Forest Contours" transition feature (no
model available here). Transition features (Table 6.2): :mod:`~nyud.baselines.instance.transitions`.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from nyud.baselines.inference.expansion import alpha_expansion
from nyud.baselines.inference.potts import PottsEnergy
from nyud.baselines.inference.result import SolveResult
from nyud.baselines.instance.transitions import PAIR_FEATURES, transition_features

__all__ = ["UNARY_FEATURES", "PAIR_FEATURES", "transition_features", "site_table", "exemplar_features",
           "exemplar_feature_blocks", "assignment_features", "AssignmentInput", "LazyAssignmentInput",
           "AssignmentModel"]

#: Felzenszwalb–Huttenlocher scales ``k`` of the four EGBS superpixelations of Table 6.1 C1 (the
#: thesis's footnotes with its values are lost; ours), run on the image halved when it is at least
#: 240 pixels high (:func:`egbs_segments`)
EGBS_SCALES = (100, 200, 400, 800)
#: thresholds (metres) of the planar-disparity indicators (Table 6.1 E2; the thesis gives no values)
PLANE_THRESHOLDS = (0.02, 0.05, 0.1, 0.2, 0.5)
#: a plane with ``|n_z| ≥ cos 20°`` is horizontal, with ``|n_z| ≤ sin 20°`` vertical (room frame)
PLANE_TILT = np.deg2rad(20.0)
#: margin (metres) of the exemplar's box in the cuboid feature (S4)
CUBOID_MARGIN = 0.05
#: E4's outlying points: the fraction of the exemplar's points dropped at each end of each
#: ground-plane axis (ours: the thesis gives no rule)
TRIM_FRACTION = 0.05
#: E4's quantiles are read from histograms of this bin width (metres; wider when the frame's
#: extent needs more than :data:`MAX_GROUND_BINS` bins)
GROUND_BIN = 0.01
MAX_GROUND_BINS = 4096

#: names of the columns of :func:`exemplar_features` (and their order)
UNARY_FEATURES = ("bias", "inside", "distance_2d", "distance_2d_sqrt", "distance_2d_log",
                  "rgb_r", "rgb_g", "rgb_b", "lab_l", "lab_a", "lab_b",
                  *(f"egbs{j}_{c}" for j in range(len(EGBS_SCALES)) for c in ("rgb", "lab")),
                  "plane_distance", *(f"plane_under_{t:g}" for t in PLANE_THRESHOLDS), "ground_distance",
                  "ground_distance_trimmed",
                  "normal_angle", "dominant_horizontal_plane", "dominant_vertical_plane", "any_plane", "cuboid",
                  "above_top", "below_bottom")


def _grouping(index: np.ndarray, n: int):
    """``(n, P)`` sparse 0/1 matrix of the groups ``index`` ``(P,)``: ``G @ values`` sums by group."""
    from scipy import sparse

    index = np.asarray(index, dtype=np.int64).ravel()
    return sparse.csr_matrix((np.ones(index.size), (index, np.arange(index.size))), shape=(n, index.size))


def _sums(index, values: np.ndarray, n: int) -> np.ndarray:
    """``(n, C)`` sums of the columns of ``values`` ``(P, C)`` grouped by ``index`` ``(P,)`` (or
    by a :func:`_grouping` matrix: one sparse product, reading ``values`` row by row)."""
    g = _grouping(index, n) if isinstance(index, np.ndarray) else index
    return np.asarray(g @ np.asarray(values, dtype=np.float64).reshape(g.shape[1], -1))


def _lab(rgb: np.ndarray) -> np.ndarray:
    from skimage.color import rgb2lab

    return rgb2lab(np.asarray(rgb, dtype=np.float64) / 255.0)


def egbs_segments(rgb: np.ndarray, scales=EGBS_SCALES) -> list[np.ndarray]:
    """Felzenszwalb–Huttenlocher superpixelations (scikit-image ``felzenszwalb``, σ = 0.8), one
    per scale ``k``. At 240 pixels high or more they run on the 2×2 area-averaged image (a
    tenth of the full-resolution cost; ``min_size`` 20 there, 50 at full size) and are brought back
    by pixel repetition."""
    from skimage.segmentation import felzenszwalb

    img = np.asarray(rgb, dtype=np.float64)
    h, w = img.shape[:2]
    half = h >= 240
    if half:
        img = img[: h // 2 * 2, : w // 2 * 2].reshape(h // 2, 2, w // 2, 2, 3).mean(axis=(1, 3))
    out = []
    for k in scales:
        seg = felzenszwalb(img / 255.0, scale=float(k), sigma=0.8, min_size=20 if half else 50)
        if half:
            seg = np.repeat(np.repeat(seg, 2, axis=0), 2, axis=1)
            seg = np.pad(seg, ((0, h - seg.shape[0]), (0, w - seg.shape[1])), mode="edge")
        out.append(seg.astype(np.int64))
    return out


def plane_kinds(plane_map: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """``(Pl,)`` 1 horizontal, 2 vertical, 0 neither: each plane of ``plane_map`` (-1 = none) by
    the mean room-frame normal of its pixels (:data:`PLANE_TILT`)."""
    pm = np.asarray(plane_map, dtype=np.int64).ravel()
    npl = int(pm.max()) + 1 if pm.size else 0
    if npl <= 0:
        return np.zeros(0, np.int64)
    nrm = np.asarray(normals, np.float64).reshape(-1, 3)
    ok = (pm >= 0) & np.all(np.isfinite(nrm), axis=1)
    mean = _sums(pm[ok], nrm[ok], npl)
    nz = np.abs(mean[:, 2]) / np.maximum(np.linalg.norm(mean, axis=1), 1e-12)
    return np.where(nz >= np.cos(PLANE_TILT), 1, np.where(nz <= np.sin(PLANE_TILT), 2, 0)).astype(np.int64)


@dataclass(frozen=True)
class SiteTable:
    """The exemplar-independent part of Table 6.1's features for one frame and its sites.

    Exemplars are unions of the *leaves* of a segmentation (the tree's leaf regions), so every
    exemplar statistic is a sum of per-leaf sums (``membership @ leaf_sums``) and every
    site-exemplar overlap a product of the site × leaf intersection counts with the membership:
    no per-exemplar pass over the pixels. Only the 2D distance needs a distance transform per
    exemplar, on ``step × step`` cells (exact at ``step = 1``).
    """

    num_sites: int
    num_leaves: int
    site_size: np.ndarray          # (N,) pixels per site
    site_leaf: object              # (N, R) sparse |site ∩ leaf|
    diag: float                    # image diagonal (pixels)
    step: int
    grid: tuple[int, int]          # (hc, wc) cells
    cell_leaf: object              # (C, R) sparse |cell ∩ leaf|
    site_cell: object              # (N, C) sparse: fraction of the site's pixels in each cell
    leaf_count: np.ndarray         # (R,) pixels per leaf
    leaf_colour: np.ndarray        # (R, 6) sums of RGB/255 and LAB/100
    site_colour: np.ndarray        # (N, 6) mean colour (through ``colour_segments`` when given)
    site_egbs: np.ndarray          # (N, E, 6) mean of the pixels' EGBS-segment colours
    has_3d: bool = False
    leaf_moments: np.ndarray | None = None   # (R, 13) valid count, Σp, Σpp^T
    leaf_lo: np.ndarray | None = None        # (R, 3) min of valid points (+inf: none)
    leaf_hi: np.ndarray | None = None        # (R, 3) max (-inf: none)
    leaf_plane: np.ndarray | None = None     # (R, Pl) pixels on each plane
    plane_kind: np.ndarray | None = None     # (Pl,) 1 horizontal, 2 vertical, 0 other
    site_valid: np.ndarray | None = None     # (N,) pixels with depth
    site_mean: np.ndarray | None = None      # (N, 3) mean point
    site_pp: np.ndarray | None = None        # (N, 3, 3) mean of p p^T
    site_normals: np.ndarray | None = None   # (N,) pixels with a normal
    site_nn: np.ndarray | None = None        # (N, 3, 3) mean of n n^T
    site_plane: np.ndarray | None = None     # (N, Pl) fraction of the site's pixels on each plane
    ground_hist: tuple | None = None         # ((R, Bx), (R, By)) sparse per-leaf histograms of room x, y
    ground_origin: np.ndarray | None = None  # (2,) lower edge of the first bin
    ground_bin: float = GROUND_BIN


def site_table(sites: np.ndarray, leaf_map: np.ndarray, rgb: np.ndarray, points: np.ndarray | None = None,
               normals: np.ndarray | None = None, plane_map: np.ndarray | None = None, *,
               colour_segments: np.ndarray | None = None, distance_step: int = 1,
               egbs: list[np.ndarray] | None = None, lab: np.ndarray | None = None,
               num_leaves: int | None = None) -> SiteTable:
    """:class:`SiteTable` of the sites ``(H, W)`` 0..N-1 and the leaf regions ``leaf_map``
    ``(H, W)`` 0..R-1 (a tree's leaf map: its node ids). ``egbs``: the EGBS superpixelations
    (None: :func:`egbs_segments`); the other arguments as :func:`assignment_features`."""
    from scipy import sparse

    sp = np.asarray(sites, dtype=np.int64).ravel()
    leaf = np.asarray(leaf_map, dtype=np.int64).ravel()
    h, w = np.asarray(sites).shape
    npix = h * w
    n = int(sp.max()) + 1
    r = int(num_leaves if num_leaves is not None else leaf.max() + 1)
    ones = np.ones(npix)
    site_size = np.bincount(sp, minlength=n).astype(np.float64)
    site_leaf = sparse.csr_matrix((ones, (sp, leaf)), shape=(n, r))
    step = max(1, int(distance_step))
    hc, wc = -(-h // step), -(-w // step)
    yy, xx = np.divmod(np.arange(npix), w)
    cell = (yy // step) * wc + xx // step
    cell_leaf = sparse.csr_matrix((ones, (cell, leaf)), shape=(hc * wc, r))
    site_cell = sparse.csr_matrix((1.0 / site_size[sp], (sp, cell)), shape=(n, hc * wc))
    lab = _lab(rgb) if lab is None else lab
    colour = np.concatenate([np.asarray(rgb, np.float64) / 255.0, lab / 100.0], axis=2).reshape(npix, 6)
    leaf_count = np.bincount(leaf, minlength=r).astype(np.float64)
    by_leaf, by_site = _grouping(leaf, r), _grouping(sp, n)
    leaf_colour = _sums(by_leaf, colour, r)

    def smoothed(seg):  # each pixel's colour replaced by its segment's mean colour
        seg = np.asarray(seg, dtype=np.int64).ravel()
        k = int(seg.max()) + 1
        return (_sums(seg, colour, k) / np.maximum(np.bincount(seg, minlength=k), 1)[:, None])[seg]

    per_site = lambda v: _sums(by_site, v, n) / site_size[:, None]  # noqa: E731
    site_colour = per_site(colour if colour_segments is None else smoothed(colour_segments))
    egbs = egbs_segments(rgb) if egbs is None else egbs
    site_egbs = np.stack([per_site(smoothed(s)) for s in egbs], axis=1) if len(egbs) else np.zeros((n, 0, 6))
    table = dict(num_sites=n, num_leaves=r, site_size=site_size, site_leaf=site_leaf, diag=float(np.hypot(h, w)),
                 step=step, grid=(hc, wc), cell_leaf=cell_leaf, site_cell=site_cell, leaf_count=leaf_count,
                 leaf_colour=leaf_colour, site_colour=site_colour, site_egbs=site_egbs)
    if points is None:
        return SiteTable(**table)
    pts = np.asarray(points, dtype=np.float64).reshape(npix, 3)
    valid = np.all(np.isfinite(pts), axis=1)
    pts = np.where(valid[:, None], pts, 0.0)
    pp = (pts[:, :, None] * pts[:, None, :]).reshape(npix, 9)
    moments = np.concatenate([valid[:, None].astype(np.float64), pts, pp], axis=1)
    leaf_moments = _sums(by_leaf, moments, r)
    order = np.argsort(leaf[valid], kind="stable")
    vl, vp = leaf[valid][order], pts[valid][order]
    leaf_lo, leaf_hi = np.full((r, 3), np.inf), np.full((r, 3), -np.inf)
    if vl.size:
        starts = np.flatnonzero(np.r_[True, vl[1:] != vl[:-1]])
        leaf_lo[vl[starts]] = np.minimum.reduceat(vp, starts, axis=0)
        leaf_hi[vl[starts]] = np.maximum.reduceat(vp, starts, axis=0)
    site_valid = np.bincount(sp, valid.astype(np.float64), minlength=n)
    dv = np.maximum(site_valid, 1.0)[:, None]
    sm = _sums(by_site, moments[:, 1:], n) / dv
    if normals is not None:
        nrm = np.asarray(normals, dtype=np.float64).reshape(npix, 3)
        nok = np.all(np.isfinite(nrm), axis=1)
        nrm = np.where(nok[:, None], nrm, 0.0)
        site_normals = np.bincount(sp, nok.astype(np.float64), minlength=n)
        site_nn = _sums(by_site, (nrm[:, :, None] * nrm[:, None, :]).reshape(npix, 9), n) / np.maximum(site_normals, 1)[:, None]
    else:
        site_normals, site_nn = np.zeros(n), np.zeros((n, 9))
    if plane_map is not None and normals is not None and np.max(plane_map) >= 0:
        pm = np.asarray(plane_map, dtype=np.int64).ravel()
        kind = plane_kinds(pm, normals)
        npl = kind.size
        on = pm >= 0
        leaf_plane = sparse.csr_matrix((np.ones(int(on.sum())), (leaf[on], pm[on])), shape=(r, npl)).toarray()
        site_plane = sparse.csr_matrix((np.ones(int(on.sum())), (sp[on], pm[on])), shape=(n, npl)).toarray()
        site_plane /= site_size[:, None]
    else:
        kind, leaf_plane, site_plane = np.zeros(0, np.int64), np.zeros((r, 0)), np.zeros((n, 0))
    hist, origin, width = ground_histograms(leaf[valid], pts[valid, :2], r)
    return SiteTable(**table, has_3d=True, leaf_moments=leaf_moments, leaf_lo=leaf_lo, leaf_hi=leaf_hi,
                     leaf_plane=leaf_plane, plane_kind=kind, site_valid=site_valid, site_mean=sm[:, :3],
                     site_pp=sm[:, 3:].reshape(n, 3, 3), site_normals=site_normals, site_nn=site_nn.reshape(n, 3, 3),
                     site_plane=site_plane, ground_hist=hist, ground_origin=origin, ground_bin=width)


def ground_histograms(leaf: np.ndarray, xy: np.ndarray, num_leaves: int):
    """``((R, Bx), (R, By)) sparse counts, origin (2,), bin width``: per leaf, how many of its
    points ``xy`` ``(P, 2)`` (room ground-plane coordinates, all finite) fall in each bin of
    each axis (E4)."""
    from scipy import sparse

    if not xy.shape[0]:
        empty = sparse.csr_matrix((num_leaves, 1))
        return (empty, empty), np.zeros(2), GROUND_BIN
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    width = max(GROUND_BIN, float((hi - lo).max()) / (MAX_GROUND_BINS - 1))
    origin = np.floor(lo / width) * width
    hists = []
    for a in range(2):
        b = np.clip(np.floor((xy[:, a] - origin[a]) / width).astype(np.int64), 0, None)
        hists.append(sparse.csr_matrix((np.ones(b.size), (leaf, b)), shape=(num_leaves, int(b.max()) + 1)))
    return tuple(hists), origin, width


def trimmed_extent(table: SiteTable, membership) -> tuple[np.ndarray, np.ndarray]:
    """``(lo (S, 2), hi (S, 2))``: each exemplar's ground-plane footprint without its outlying
    points (E4, module docstring), from the per-leaf histograms; NaN for an exemplar without
    points."""
    lo, hi = np.full((membership.shape[0], 2), np.nan), np.full((membership.shape[0], 2), np.nan)
    for a in range(2):
        counts = np.asarray((membership @ table.ground_hist[a]).todense())      # (S, B)
        cum = np.cumsum(counts, axis=1)
        n = cum[:, -1]
        k = np.floor(TRIM_FRACTION * n)
        has = n > 0
        first = np.argmax(cum > k[:, None], axis=1)             # the bin of the (k+1)-th smallest
        last = np.argmax(cum >= (n - k)[:, None], axis=1)        # the bin of the (n-k)-th smallest
        lo[has, a] = table.ground_origin[a] + first[has] * table.ground_bin
        hi[has, a] = table.ground_origin[a] + (last[has] + 1) * table.ground_bin
    return lo, hi


def _row_reduce(ufunc, membership, values: np.ndarray, empty: float) -> np.ndarray:
    """``(S, C)`` ``ufunc``-reduction of ``values`` ``(R, C)`` over each membership row's leaves."""
    m = membership.tocsr()
    out = np.full((m.shape[0], values.shape[1]), empty)
    nonempty = np.diff(m.indptr) > 0
    if nonempty.any():
        red = ufunc.reduceat(values[m.indices], m.indptr[:-1][nonempty], axis=0)
        out[nonempty] = red
    return out


#: sites per block of :func:`exemplar_feature_blocks` (a block's ``(B, S, D)`` features stay in
#: cache-sized memory; the pixel model's frames have 307,200 sites)
FEATURE_BLOCK = 8192


def exemplar_features(table: SiteTable, membership) -> np.ndarray:
    """``(N, S, D)`` Table 6.1 features (:data:`UNARY_FEATURES`, module docstring) of every site
    and the exemplars ``membership`` ``(S, R)`` (0/1, sparse or dense: exemplar ``s`` is the
    union of the leaves ``r`` with ``membership[s, r] = 1``, e.g. rows of
    :meth:`~nyud.metrics.cub.SegmentationTree.ancestor_matrix`)."""
    from scipy import sparse

    mem = sparse.csr_matrix(membership, dtype=np.float64)
    if table.num_sites <= FEATURE_BLOCK:  # one block: no copy
        return _site_block(table, _exemplar_side(table, mem), np.arange(table.num_sites))
    out = np.empty((table.num_sites, mem.shape[0], len(UNARY_FEATURES)))
    for rows, block in exemplar_feature_blocks(table, mem):
        out[rows] = block
    return out


def exemplar_feature_blocks(table: SiteTable, membership, rows: np.ndarray | None = None,
                            block: int = FEATURE_BLOCK):
    """Yield ``(slice, (B, S, D) features)`` of :func:`exemplar_features` for the sites ``rows``
    (None: all), ``block`` sites at a time, in order: the slice indexes ``rows``. The exemplars'
    own quantities (distance transforms, planes, boxes) are computed once; every feature is
    row-wise in the sites, so the blocks equal the rows of the full array exactly."""
    from scipy import sparse

    mem = sparse.csr_matrix(membership, dtype=np.float64)
    rows = np.arange(table.num_sites) if rows is None else np.asarray(rows, dtype=np.int64)
    ex = _exemplar_side(table, mem)
    for start in range(0, rows.size, max(1, int(block))):
        part = slice(start, min(start + int(block), rows.size))
        yield part, _site_block(table, ex, rows[part])


def _exemplar_side(table: SiteTable, mem) -> dict:
    """The exemplar-level quantities of :func:`exemplar_feature_blocks` (one pass per exemplar set)."""
    s = mem.shape[0]
    ex = {"s": s}
    if s == 0:
        return ex
    count = mem @ table.leaf_count                                   # (S,)
    ex["empty"] = count == 0
    ex["mem_t"] = mem.T.tocsr()
    # 2D distance (D1-D2): one distance transform per exemplar, on cells
    hc, wc = table.grid
    cells = np.asarray((table.cell_leaf @ mem.T).todense()) > 0      # (C, S)
    dist = np.empty(cells.shape)
    for j in range(s):
        dist[:, j] = ndimage.distance_transform_edt(~cells[:, j].reshape(hc, wc)).ravel() if cells[:, j].any() else np.inf
    dist *= table.step / table.diag
    dist = np.minimum(dist, 1.0)
    ex["dist"] = (dist, np.sqrt(dist), np.log1p(dist * table.diag) / np.log1p(table.diag))
    ex["colour"] = (mem @ table.leaf_colour) / np.maximum(count, 1)[:, None]             # (S, 6)
    if not table.has_3d:
        return ex
    # the exemplar's least-squares plane from its points' moments (E1-E2, S1)
    mom = mem @ table.leaf_moments                                   # (S, 13)
    cnt = mom[:, 0]
    ok = cnt >= 3
    centre = mom[:, 1:4] / np.maximum(cnt, 1)[:, None]
    cov = mom[:, 4:].reshape(s, 3, 3) / np.maximum(cnt, 1)[:, None, None] - centre[:, :, None] * centre[:, None, :]
    normal = np.linalg.eigh(np.where(ok[:, None, None], cov, np.eye(3)))[1][:, :, 0]     # (S, 3)
    ex.update(ok=ok, normal=normal, offset=(normal * centre).sum(axis=1))
    # the exemplar's box (room axes) from its leaves' extents (E3, S4, P1-P2), E4's trimmed footprint
    ex["lo"] = _row_reduce(np.minimum, mem, table.leaf_lo, np.inf)
    ex["hi"] = _row_reduce(np.maximum, mem, table.leaf_hi, -np.inf)
    ex["tlo"], ex["thi"] = trimmed_extent(table, mem)
    # planes (S2-S3) and cuboids (S4)
    kind = table.plane_kind
    if kind.size:
        on_plane = mem @ table.leaf_plane                             # (S, Pl) pixels of each plane
        dominant, best_plane = {}, {}
        for k in (1, 2):
            counts = np.where((kind == k)[None, :], on_plane, 0.0)
            best = np.argmax(counts, axis=1)
            has = counts[np.arange(s), best] > 0
            dominant[k] = np.where(has, counts[np.arange(s), best], 0.0)
            best_plane[k] = (best, has)
        valid_m = np.maximum(cnt, 1)
        ex["cuboid"] = ok & (dominant[1] >= 0.15 * valid_m) & (dominant[2] >= 0.15 * valid_m) & \
            (dominant[1] + dominant[2] >= 0.5 * valid_m)
        ex["best_plane"] = best_plane
    return ex


def _site_block(table: SiteTable, ex: dict, rows: np.ndarray) -> np.ndarray:
    """``(len(rows), S, D)`` features of the sites ``rows`` against the exemplars of ``ex``."""
    n, s = rows.size, ex["s"]
    col = {name: i for i, name in enumerate(UNARY_FEATURES)}
    out = np.zeros((n, s, len(UNARY_FEATURES)))
    out[..., 0] = 1.0
    if s == 0:
        return out
    size = table.site_size[rows]
    out[..., col["inside"]] = np.asarray((table.site_leaf[rows] @ ex["mem_t"]).todense()) / size[:, None]
    site_cell = table.site_cell[rows]
    for name, f in zip(("distance_2d", "distance_2d_sqrt", "distance_2d_log"), ex["dist"]):
        out[..., col[name]] = site_cell @ f
    # colour (C1): the exemplar's mean colour against the site's, and its EGBS-smoothed colours
    ex_colour = ex["colour"]
    out[..., col["rgb_r"]:col["lab_b"] + 1] = np.abs(table.site_colour[rows][:, None, :] - ex_colour[None, :, :])
    site_egbs = table.site_egbs[rows]
    for e in range(site_egbs.shape[1]):
        diff = site_egbs[:, e, None, :] - ex_colour[None, :, :]                         # (B, S, 6)
        out[..., col[f"egbs{e}_rgb"]] = np.linalg.norm(diff[..., :3], axis=2)
        out[..., col[f"egbs{e}_lab"]] = np.linalg.norm(diff[..., 3:], axis=2)
    out[:, ex["empty"], 5:col["egbs0_rgb"] + 2 * site_egbs.shape[1]] = 0.0
    if not table.has_3d:
        return out
    ok, normal, offset = ex["ok"], ex["normal"], ex["offset"]
    has_depth = table.site_valid[rows] > 0
    both = has_depth[:, None] & ok[None, :]
    sx = table.site_mean[rows]
    # E_i[(n·p - d)^2] = n^T E_i[p p^T] n - 2 d n·E_i[p] + d^2: the RMS planar disparity, exactly
    msq = (np.einsum("sa,nab,sb->ns", normal, table.site_pp[rows], normal) - 2 * offset[None, :] * (sx @ normal.T)
           + offset[None, :] ** 2)
    rms = np.sqrt(np.maximum(msq, 0.0))
    out[..., col["plane_distance"]] = np.where(both, rms, 0.0)
    for t in PLANE_THRESHOLDS:
        out[..., col[f"plane_under_{t:g}"]] = both & (rms < t)
    has_normal = table.site_normals[rows] > 0
    sin2 = 1.0 - np.einsum("sa,nab,sb->ns", normal, table.site_nn[rows], normal)
    out[..., col["normal_angle"]] = np.where(has_normal[:, None] & ok[None, :], np.clip(sin2, 0.0, 1.0), 0.0)
    lo, hi = ex["lo"], ex["hi"]
    gap = np.maximum(np.maximum(lo[None, :, :2] - sx[:, None, :2], sx[:, None, :2] - hi[None, :, :2]), 0.0)
    out[..., col["ground_distance"]] = np.where(both, np.linalg.norm(gap, axis=2), 0.0)
    gap = np.maximum(np.maximum(ex["tlo"][None] - sx[:, None, :2], sx[:, None, :2] - ex["thi"][None]), 0.0)
    out[..., col["ground_distance_trimmed"]] = np.where(both, np.linalg.norm(np.nan_to_num(gap), axis=2), 0.0)
    out[..., col["above_top"]] = np.where(both, np.maximum(sx[:, None, 2] - hi[None, :, 2], 0.0), 0.0)
    out[..., col["below_bottom"]] = np.where(both, np.maximum(lo[None, :, 2] - sx[:, None, 2], 0.0), 0.0)
    kind = table.plane_kind
    if kind.size:
        onsite = table.site_plane[rows]                               # (B, Pl)
        out[..., col["any_plane"]] = onsite[:, kind > 0].sum(axis=1)[:, None]
        for k, name in ((1, "dominant_horizontal_plane"), (2, "dominant_vertical_plane")):
            best, has = ex["best_plane"][k]
            out[..., col[name]] = np.where(has[None, :], onsite[:, best], 0.0)
        inside = np.all((sx[:, None, :] >= lo[None] - CUBOID_MARGIN) & (sx[:, None, :] <= hi[None] + CUBOID_MARGIN), axis=2)
        out[..., col["cuboid"]] = has_depth[:, None] & ex["cuboid"][None, :] & inside
    return out


def mask_leaves(masks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(leaf_map (H, W), membership (M, R))`` of possibly overlapping masks ``(M, H, W)``: the
    leaves are the pixels' distinct membership patterns, so each mask is a union of leaves."""
    masks = np.asarray(masks, dtype=bool)
    m = masks.shape[0]
    flat = masks.reshape(m, -1).T                                     # (P, M)
    patterns, leaf = np.unique(flat, axis=0, return_inverse=True)
    return leaf.reshape(masks.shape[1:]).astype(np.int64), patterns.T.astype(np.float64)


def assignment_features(superpixels: np.ndarray, exemplars: np.ndarray, rgb: np.ndarray,
                        points: np.ndarray | None = None, normals: np.ndarray | None = None,
                        plane_map: np.ndarray | None = None, *,
                        colour_segments: np.ndarray | None = None, distance_step: int = 1,
                        egbs: list[np.ndarray] | None = None, lab: np.ndarray | None = None) -> np.ndarray:
    """``(N, M, D)`` pixel-to-exemplar features (module docstring, :data:`UNARY_FEATURES`) of
    exemplars given as masks.

    ``superpixels`` ``(H, W)`` int 0..N-1 (the sites: superpixels, or every pixel its own site);
    ``exemplars`` ``(M, H, W)`` bool masks; ``rgb`` ``(H, W, 3)`` uint8; ``points`` and
    ``normals`` ``(H, W, 3)`` room frame (z up), NaN = no depth; ``plane_map`` ``(H, W)`` the
    detected plane of each pixel (-1 none). ``colour_segments`` ``(H, W)``: when given, a
    pixel's colour is the mean colour of its segment (Table 6.1 C1: "pixel's SLIC superpixel")
    before the sites' means are taken — the pixel-site model's colour features.
    ``distance_step``: the 2D distance on ``step × step`` cells (a cell is in the exemplar if one
    of its pixels is; error at most ``step·√2`` pixels; 1 = exact). ``egbs``: the EGBS
    superpixelations (None: :func:`egbs_segments`). Tree exemplars go through
    :func:`site_table` and :func:`exemplar_features` directly (their leaves are the tree's).
    """
    leaf_map, membership = mask_leaves(exemplars)
    table = site_table(superpixels, leaf_map, rgb, points, normals, plane_map, colour_segments=colour_segments,
                       distance_step=distance_step, egbs=egbs, lab=lab)
    return exemplar_features(table, membership)


@dataclass(frozen=True)
class AssignmentInput:
    """One image's stage-2 input: features of superpixels × selected exemplars."""

    features: np.ndarray          # (N, M, D)
    exemplar_classes: np.ndarray  # (M,) classes 1..K
    edges: np.ndarray             # (F, 2)
    pair_features: np.ndarray     # (F, P), >= 0


@dataclass(frozen=True, eq=False)
class LazyAssignmentInput:
    """A stage-2 input whose features are computed when used and not kept: the pixel model's
    (a 640×480 frame has 307,200 sites; its ``(N, M, D)`` features take about 1 GB at ten
    exemplars, so a training set of them cannot be held).

    ``parts()`` returns the frame's ``(SiteTable, edges, transition features)`` over all its
    sites; ``rows`` are the sites used, in order (None: all), and the edges kept are those
    between two used sites, renumbered into ``rows``. The most recently used input's parts are
    kept (one frame: a BCFW oracle call uses one input three times); the features go through
    :func:`exemplar_feature_blocks`, :data:`FEATURE_BLOCK` sites at a time, so
    :class:`AssignmentModel` gives exactly the scores and joint features of the equivalent
    :class:`AssignmentInput`.
    """

    parts: object                 # () -> (SiteTable, edges (F, 2), g (F, P)) of all sites
    membership: object            # (M, R) exemplars as unions of leaves
    exemplar_classes: np.ndarray  # (M,) classes 1..K
    num_sites: int
    rows: np.ndarray | None = None
    block: int = FEATURE_BLOCK

    @property
    def edges(self) -> np.ndarray:
        return _lazy_parts(self)[1]

    @property
    def pair_features(self) -> np.ndarray:
        return _lazy_parts(self)[2]

    def feature_blocks(self):
        """Yield ``(slice of the sites, (B, M, D) features)`` (:func:`exemplar_feature_blocks`)."""
        yield from exemplar_feature_blocks(_lazy_parts(self)[0], self.membership, self.rows, self.block)

    @property
    def features(self) -> np.ndarray:
        """The whole ``(N, M, D)`` array (small inputs only: it is what this class avoids)."""
        out = np.empty((self.num_sites, len(self.exemplar_classes), len(UNARY_FEATURES)))
        for part, blk in self.feature_blocks():
            out[part] = blk
        return out


@functools.lru_cache(maxsize=1)
def _lazy_parts(x: LazyAssignmentInput):
    table, edges, g = x.parts()
    if x.rows is not None:
        index = np.full(table.num_sites, -1)
        index[x.rows] = np.arange(len(x.rows))
        keep = (index[edges[:, 0]] >= 0) & (index[edges[:, 1]] >= 0)
        edges, g = index[edges[keep]], g[keep]
    return table, edges, g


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
        wsel = wun[np.asarray(x.exemplar_classes) - 1]
        if isinstance(x, LazyAssignmentInput):
            out = np.empty((x.num_sites, wsel.shape[0]))
            for part, blk in x.feature_blocks():
                out[part] = np.einsum("nmd,md->nm", blk, wsel)
            return out
        return np.einsum("nmd,md->nm", np.asarray(x.features, float), wsel)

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
        cls = np.asarray(x.exemplar_classes)
        un = np.zeros((self.num_classes, self.num_features))
        if isinstance(x, LazyAssignmentInput):
            for part, blk in x.feature_blocks():
                yp = y[part]
                np.add.at(un, cls[yp] - 1, blk[np.arange(yp.size), yp])
        else:
            np.add.at(un, cls[y] - 1, np.asarray(x.features, float)[np.arange(y.size), y])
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
