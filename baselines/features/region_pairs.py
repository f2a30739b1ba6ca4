"""Table 5.1: features of a pair of adjacent regions, for the greedy merge classifiers (section 5.2).

Every pair of 4-adjacent regions gets the columns below (:data:`FEATURES`: name -> width, in
order; :func:`feature_slices` gives each name's columns). "diff" is an absolute difference;
"min/max" of a per-region quantity sorts the pair's two values so the features do not depend
on which region is first. 3D quantities are in the room frame of the geometry pass (metres, z
= height above the floor); boxes are axis-aligned boxes of each region's points (min/max).

==========  ====  =======================================================================
B1 (1)            mean boundary probability along the shared boundary
B2 (3)            perimeters of the two regions (min/max, in image diagonals); shared
                  boundary length / the smaller perimeter
B3 (1)            smoothness: boundary length / L1 distance between its ends; the ends' L1
                  distance is taken as the row extent + column extent of the boundary (exact
                  for a monotone curve)
B4 (2)            continuity: at each junction of the boundary (a 2x2 pixel block holding
                  three or more regions), the smallest orientation difference between this
                  boundary and another boundary meeting there; min and max over its
                  junctions (pi/2 when it has none). Orientations are the principal axes
                  of the boundaries
B5 (1)            long range: number of initial (leaf-level) boundaries chained into this one
R1 (1)            RGB histogram entropy (8x8x8 bins) of the merged region minus the
                  area-weighted entropy of the two regions
R2 (16)           diff of RGB mean and std, near the shared border (the pixels touching it)
                  and over the whole regions, per channel and their RMS: {border, region} x
                  {mean, std} x {R, G, B, RMS}
R3 (2)            area of each region as a fraction of the image (min/max)
S1 (1)            angle between the normals of least-squares planes fit to the two regions
S2 (8)            diff of the normal histograms: 4 inclination bins (angle from up, 0..pi)
                  and 4 azimuth bins (-pi..pi)
S3 (1)            plane labels differ: 0 when both regions' majority RANSAC plane is the same
                  plane, else 1
S4 (3)            mean/median/max distance of each region's sample points to the other
                  region's fitted plane (both directions pooled)
S5 (3)            mean/median/max angle between each region's sample normals and the other
                  region's plane normal (pooled)
P1 (2)            3D box intersection / smaller box volume; smaller / larger volume
P2 (2)            minimum distance between the 3D boxes; 3D centroid distance
P3 (1)            floor-plane (XY) box intersection / smaller XY box area
P4 (2)            minimum distance between the XY boxes; XY centroid distance
P5 (2)            shape: height / sqrt(XY box area) of each region (min/max)
P6 (2)            diff of the lowest and of the highest heights above the ground
P7 (2)            the thesis prints P7 with P6's text; nyud's reading: the merged region's
                  lowest and highest heights above the ground
P8 (1)            diff of point densities (pixels / box volume, volume at least 1e-4 m^3)
==========  ====  =======================================================================

Regions without depth get NaN 3D features (the boosted trees route missing values).

Computation: the features of any grouping of the initial regions (leaves) follow from sums kept
per leaf and per leaf boundary (:class:`LeafSums`), made once per frame from the pixels; each
greedy stage merges those sums instead of going back to the pixels. The S4/S5 points of a merged
region are drawn from its leaves' samples (see :class:`LeafSums`).

Feature sets (Figure 5.3): ``rgb`` = B + R (the Hoiem et al. ICCV'07 features without
geometric context), ``depth`` = B + R3 + S + P, ``rgbd`` = all 57 columns. The B features use
the boundary map of the same cue set.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nyud.baselines.hierarchy.adjacency import region_adjacency, relabel_sequential
from nyud.errors import ValidationError

#: Table 5.1, in column order: (name, width)
FEATURES: tuple[tuple[str, int], ...] = (
    ("B1", 1), ("B2", 3), ("B3", 1), ("B4", 2), ("B5", 1),
    ("R1", 1), ("R2", 16), ("R3", 2),
    ("S1", 1), ("S2", 8), ("S3", 1), ("S4", 3), ("S5", 3),
    ("P1", 2), ("P2", 2), ("P3", 1), ("P4", 2), ("P5", 2), ("P6", 2), ("P7", 2), ("P8", 1),
)
#: feature groups of each feature set
FEATURE_SETS: dict[str, tuple[str, ...]] = {
    "rgb": ("B1", "B2", "B3", "B4", "B5", "R1", "R2", "R3"),
    "depth": ("B1", "B2", "B3", "B4", "B5", "R3", "S1", "S2", "S3", "S4", "S5",
              "P1", "P2", "P3", "P4", "P5", "P6", "P7", "P8"),
    "rgbd": tuple(name for name, _ in FEATURES),
}
#: sample points per region for S4/S5
SAMPLES = 64


def feature_slices() -> dict[str, slice]:
    """Column slice of each Table 5.1 feature in the full (``rgbd``) matrix."""
    out, start = {}, 0
    for name, width in FEATURES:
        out[name] = slice(start, start + width)
        start += width
    return out


def feature_columns(feature_set: str) -> np.ndarray:
    """Indices of ``feature_set``'s columns in the full matrix."""
    if feature_set not in FEATURE_SETS:
        raise ValidationError("unknown feature set", field="feature_set", expected=sorted(FEATURE_SETS),
                              got=feature_set)
    sl = feature_slices()
    return np.concatenate([np.arange(sl[n].start, sl[n].stop) for n in FEATURE_SETS[feature_set]])


N_FEATURES = sum(w for _, w in FEATURES)


@dataclass(frozen=True)
class PixelData:
    """Per-pixel inputs of the pair features of one frame.

    ``rgb`` ``(H, W, 3)`` float in [0, 1]; ``prob`` ``(H, W)`` boundary probability;
    ``points``/``normals`` ``(H, W, 3)`` room-frame points (z above the floor) and unit normals
    (NaN = none); ``plane_map`` ``(H, W)`` RANSAC plane per pixel (-1 none).
    """

    rgb: np.ndarray
    prob: np.ndarray
    points: np.ndarray | None = None
    normals: np.ndarray | None = None
    plane_map: np.ndarray | None = None

    @property
    def shape(self) -> tuple[int, int]:
        return self.prob.shape


def _angle_diff(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Difference of undirected orientations (mod pi), in [0, pi/2]."""
    d = np.abs(a - b) % np.pi
    return np.minimum(d, np.pi - d)


def _sparse_entropy(hist) -> np.ndarray:
    """Row entropies (bits) of a sparse count matrix: ``log2 N - sum(c log2 c) / N``."""
    total = np.asarray(hist.sum(axis=1), np.float64).ravel()
    d = np.asarray(hist.data, np.float64)
    clogc = type(hist)((np.where(d > 0, d * np.log2(np.where(d > 0, d, 1)), 0.0), hist.indices, hist.indptr),
                       shape=hist.shape)
    s = np.asarray(clogc.sum(axis=1)).ravel()
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(total > 0, np.log2(np.maximum(total, 1)) - s / np.maximum(total, 1), 0.0)


def _nan_stats(v: np.ndarray) -> np.ndarray:
    """``(N, 3)`` mean, median and max of each row ignoring NaN (NaN for an all-NaN row)."""
    srt = np.sort(v, axis=1)  # NaN last
    k = np.isfinite(srt).sum(axis=1)
    rows = np.arange(len(v))
    lo = srt[rows, np.maximum((k - 1) // 2, 0)]
    hi = srt[rows, np.minimum(k // 2, max(v.shape[1] - 1, 0))]
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.nansum(v, axis=1) / k
    median = np.where(k % 2 == 1, lo, 0.5 * (lo + hi))
    mx = srt[rows, np.maximum(k - 1, 0)]
    none = k == 0
    return np.stack([np.where(none, np.nan, mean), np.where(none, np.nan, median), np.where(none, np.nan, mx)],
                    axis=1)


# -- per-leaf sums --------------------------------------------------------------------------------
def _group_sum(group: np.ndarray, n: int, values: np.ndarray) -> np.ndarray:
    """Row sums of ``values`` (``(L, ...)``) per group (``(L,)`` in ``0..n-1``)."""
    values = np.asarray(values)
    if values.ndim == 1:
        return np.bincount(group, values, minlength=n)
    from scipy import sparse

    flat = values.reshape(len(values), -1).astype(np.float64)
    m = sparse.csr_matrix((np.ones(len(group)), (group, np.arange(len(group)))), shape=(n, len(group)))
    return np.asarray(m @ flat).reshape((n, *values.shape[1:]))


def _group_min(group: np.ndarray, n: int, values: np.ndarray) -> np.ndarray:
    out = np.full((n, *values.shape[1:]), np.inf)
    np.minimum.at(out, group, values)
    return out


def _group_max(group: np.ndarray, n: int, values: np.ndarray) -> np.ndarray:
    out = np.full((n, *values.shape[1:]), -np.inf)
    np.maximum.at(out, group, values)
    return out


@dataclass(frozen=True)
class LeafSums:
    """Everything Table 5.1 needs about one frame, summed once per leaf and per leaf boundary.

    Every feature of a grouping of the leaves into regions follows from these sums (counts,
    sums, sums of squares and products, histograms, minima and maxima are all additive over
    leaves), so the five greedy stages never go back to the pixels: :meth:`features` merges the
    sums of each stage's regions and evaluates the features on them (:func:`pair_features` is
    the same computation with the pixel regions as the grouping). The one exception is the
    S4/S5 sample: a merged region's points are drawn, spread evenly, from its leaves' samples
    (each leaf keeps :data:`SAMPLES` evenly spread valid pixels) instead of from all its pixels;
    for a region of one leaf, or of leaves with at most :data:`SAMPLES` valid pixels each, the
    two are the same.

    Per leaf (``L`` leaves): ``area``, ``border`` (image-border pixels, corners twice),
    ``rgb_sum``/``rgb_sq`` ``(L, 3)``, ``hist`` ``(L, 512)`` RGB histogram; 3D (``None``
    without depth): ``cnt`` valid points, ``p_sum`` ``(L, 3)``, ``p_prod`` ``(L, 3, 3)``,
    ``incl``/``azim`` ``(L, 4)`` normal histograms, ``plane_hist`` ``(L, P + 1)``,
    ``box_lo``/``box_hi`` ``(L, 3)``, and the sample pool ``sample_leaf``/``sample_pixel``
    (sorted by leaf, then pixel) with ``sample_points``/``sample_normals``.
    Per leaf boundary (``M`` adjacent leaf pairs ``edges``, ``a < b``): ``length``,
    ``prob_sum`` (sum over its elements of ``(prob[p] + prob[q]) / 2``), ``side_sum`` /
    ``side_sq`` ``(M, 2, 3)`` RGB on the ``a`` and ``b`` sides, ``moments`` ``(M, 5)`` sums of
    the element midpoints ``r, c, r^2, c^2, r c``, ``vertical`` (elements between vertical
    neighbours), ``extent`` ``(M, 4)`` row min, row max, column min, column max. ``junctions``
    ``(J, 4)``: the sorted leaf labels of every distinct 2x2 pixel block holding three or more
    leaves (only these can be junctions of coarser regions).
    """

    shape: tuple[int, int]
    n_leaves: int
    feature_set: str
    area: np.ndarray
    border: np.ndarray
    edges: np.ndarray
    length: np.ndarray
    prob_sum: np.ndarray
    moments: np.ndarray
    vertical: np.ndarray
    extent: np.ndarray
    junctions: np.ndarray
    rgb_sum: np.ndarray | None = None
    rgb_sq: np.ndarray | None = None
    hist: np.ndarray | None = None
    side_sum: np.ndarray | None = None
    side_sq: np.ndarray | None = None
    cnt: np.ndarray | None = None
    p_sum: np.ndarray | None = None
    p_prod: np.ndarray | None = None
    incl: np.ndarray | None = None
    azim: np.ndarray | None = None
    plane_hist: np.ndarray | None = None
    box_lo: np.ndarray | None = None
    box_hi: np.ndarray | None = None
    sample_leaf: np.ndarray | None = None
    sample_pixel: np.ndarray | None = None
    sample_points: np.ndarray | None = None
    sample_normals: np.ndarray | None = None

    @classmethod
    def from_pixels(cls, leaves: np.ndarray, data: PixelData, *, feature_set: str = "rgbd") -> LeafSums:
        """The sums of the leaves ``leaves`` (``(H, W)`` ints ``0..L-1``, all present) of one frame."""
        feature_columns(feature_set)  # validates the name
        groups = set(FEATURE_SETS[feature_set])
        leaves = np.asarray(leaves, np.int64)
        h, w = leaves.shape
        n = int(leaves.max()) + 1
        flat = leaves.ravel()
        adj = region_adjacency(leaves, n)
        m = adj.n_edges
        e = adj.element_edge
        border = (np.bincount(leaves[0, :], minlength=n) + np.bincount(leaves[-1, :], minlength=n)
                  + np.bincount(leaves[:, 0], minlength=n) + np.bincount(leaves[:, -1], minlength=n))
        prob = np.asarray(data.prob, np.float64).ravel()
        # each element at its top/left pixel (whichever side's region is numbered first)
        top_left = np.minimum(adj.element_p, adj.element_q)
        rows, cols = top_left // w, top_left % w
        vert = adj.element_vertical
        # midpoint of each pixel edge
        r = rows + np.where(vert, 0.5, 0.0)
        c = cols + np.where(vert, 0.0, 0.5)
        moments = np.stack([np.bincount(e, v, m) for v in (r, c, r * r, c * c, r * c)], axis=1)
        extent = np.stack([_group_min(e, m, rows.astype(float)), _group_max(e, m, (rows + vert).astype(float)),
                           _group_min(e, m, cols.astype(float)), _group_max(e, m, (cols + ~vert).astype(float))],
                          axis=1)
        out = dict(shape=(h, w), n_leaves=n, feature_set=feature_set,
                   area=np.bincount(flat, minlength=n).astype(np.float64), border=border.astype(np.float64),
                   edges=adj.edges, length=adj.boundary_length(),
                   prob_sum=np.bincount(e, 0.5 * (prob[adj.element_p] + prob[adj.element_q]), m),
                   moments=moments, vertical=np.bincount(e, vert.astype(float), m), extent=extent,
                   junctions=_junction_blocks(leaves))
        if groups & {"R1", "R2"}:
            rgb = np.asarray(data.rgb, np.float64).reshape(-1, 3)
            q = np.minimum((rgb * 8).astype(np.int64), 7)
            bins = q[:, 0] * 64 + q[:, 1] * 8 + q[:, 2]
            from scipy import sparse

            out["hist"] = sparse.csr_matrix((np.ones(flat.size, np.float64), (flat, bins)), shape=(n, 512))
            out["rgb_sum"] = np.stack([np.bincount(flat, rgb[:, k], n) for k in range(3)], axis=1)
            out["rgb_sq"] = np.stack([np.bincount(flat, rgb[:, k] ** 2, n) for k in range(3)], axis=1)
            side = []
            for pix in (adj.element_p, adj.element_q):  # p: the a side, q: the b side
                v = rgb[pix]
                side.append((np.stack([np.bincount(e, v[:, k], m) for k in range(3)], axis=1),
                             np.stack([np.bincount(e, v[:, k] ** 2, m) for k in range(3)], axis=1)))
            out["side_sum"] = np.stack([side[0][0], side[1][0]], axis=1)
            out["side_sq"] = np.stack([side[0][1], side[1][1]], axis=1)
        if groups & {"S1", "P1"} and data.points is not None:
            out.update(_leaf_3d_sums(flat, n, data))
        return cls(**out)

    def region_edges(self, group: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Adjacent region pairs of the grouping ``group`` (``(L,)`` region of each leaf, ``0..R-1``).

        Returns ``(edges (E, 2) sorted, a < b; crossing (K,) the leaf boundaries between two
        regions; inverse (K,) their region edge; swapped (K,) leaf a lies in region b)``.
        """
        n = int(group.max()) + 1
        ga, gb = group[self.edges[:, 0]], group[self.edges[:, 1]]
        crossing = np.flatnonzero(ga != gb)
        ga, gb = ga[crossing], gb[crossing]
        lo, hi = np.minimum(ga, gb), np.maximum(ga, gb)
        uniq, inverse = np.unique(lo * n + hi, return_inverse=True)
        edges = np.stack([uniq // n, uniq % n], axis=1).astype(np.int64) if uniq.size else np.zeros((0, 2), np.int64)
        return edges, crossing, inverse.astype(np.int64), ga > gb

    def features(self, group: np.ndarray, *, feature_set: str | None = None) -> tuple[RegionPairs, np.ndarray]:
        """Table 5.1 features of every adjacent region pair of the grouping ``group`` of the leaves.

        ``group``: ``(L,)`` region (``0..R-1``, all present) of each leaf. Returns the region
        pairs and ``(E, F)`` float64 features of ``feature_set``'s columns (default: the set
        the sums were made for).
        """
        feature_set = feature_set or self.feature_set
        cols = feature_columns(feature_set)
        groups = set(FEATURE_SETS[feature_set])
        group = np.asarray(group, np.int64)
        if group.shape != (self.n_leaves,):
            raise ValidationError("one region per leaf", field="group", expected=(self.n_leaves,), got=group.shape)
        n = int(group.max()) + 1
        h, w = self.shape
        edges, crossing, inv, swapped = self.region_edges(group)
        E = len(edges)
        a, b = edges[:, 0], edges[:, 1]
        x = np.full((E, N_FEATURES), np.nan)
        sl = feature_slices()
        diag = float(np.hypot(h, w))
        area = _group_sum(group, n, self.area)
        length = np.bincount(inv, self.length[crossing], E)
        pairs = RegionPairs(n, edges, length)

        # ---- boundary
        x[:, sl["B1"]] = (np.bincount(inv, self.prob_sum[crossing], E) / np.maximum(length, 1))[:, None]
        perimeter = _group_sum(group, n, self.border) + np.bincount(a, length, n) + np.bincount(b, length, n)
        pa, pb = perimeter[a], perimeter[b]
        x[:, sl["B2"]] = np.stack([np.minimum(pa, pb) / diag, np.maximum(pa, pb) / diag,
                                   length / np.maximum(np.minimum(pa, pb), 1)], axis=1)
        ext = self.extent[crossing]
        rlo, rhi = _group_min(inv, E, ext[:, 0]), _group_max(inv, E, ext[:, 1])
        clo, chi = _group_min(inv, E, ext[:, 2]), _group_max(inv, E, ext[:, 3])
        x[:, sl["B3"]] = (length / np.maximum((rhi - rlo) + (chi - clo), 1))[:, None]
        theta = _orientation(length, _group_sum(inv, E, self.moments[crossing]),
                             np.bincount(inv, self.vertical[crossing], E))
        x[:, sl["B4"]] = junction_continuity(group[self.junctions], edges, n, theta)
        # B5: the leaf boundaries chained into each boundary
        x[:, sl["B5"]] = np.bincount(inv, minlength=E)[:, None]

        # ---- region
        if groups & {"R1", "R2"}:
            from scipy import sparse

            indicator = sparse.csr_matrix((np.ones(self.n_leaves), (group, np.arange(self.n_leaves))),
                                          shape=(n, self.n_leaves))
            hist = (indicator @ self.hist).tocsr()
            ent = _sparse_entropy(hist)
            merged = _sparse_entropy((hist[a] + hist[b]).tocsr())
            x[:, sl["R1"]] = (merged - (area[a] * ent[a] + area[b] * ent[b]) / (area[a] + area[b]))[:, None]
            mean = _group_sum(group, n, self.rgb_sum) / area[:, None]
            std = np.sqrt(np.maximum(_group_sum(group, n, self.rgb_sq) / area[:, None] - mean ** 2, 0))
            # border statistics: side 0 is the region a side; a leaf boundary whose leaf a lies in
            # region b contributes its sides the other way round
            side = self.side_sum[crossing]
            sq = self.side_sq[crossing]
            side = np.where(swapped[:, None, None], side[:, ::-1], side)
            sq = np.where(swapped[:, None, None], sq[:, ::-1], sq)
            ln = np.maximum(length, 1)[:, None]
            mp, mq = _group_sum(inv, E, side[:, 0]) / ln, _group_sum(inv, E, side[:, 1]) / ln
            sp_ = np.sqrt(np.maximum(_group_sum(inv, E, sq[:, 0]) / ln - mp ** 2, 0))
            sq_ = np.sqrt(np.maximum(_group_sum(inv, E, sq[:, 1]) / ln - mq ** 2, 0))

            def four(d):
                d = np.abs(d)
                return np.hstack([d, np.sqrt((d ** 2).mean(axis=1, keepdims=True))])

            x[:, sl["R2"]] = np.hstack([four(mp - mq), four(sp_ - sq_), four(mean[a] - mean[b]),
                                        four(std[a] - std[b])])
        fa, fb = area[a] / (h * w), area[b] / (h * w)
        x[:, sl["R3"]] = np.stack([np.minimum(fa, fb), np.maximum(fa, fb)], axis=1)

        # ---- 3D
        if groups & {"S1", "P1"} and self.cnt is not None:
            _features_3d(self, group, n, edges, area, x, sl)
        return pairs, x[:, cols]


@dataclass(frozen=True)
class RegionPairs:
    """The adjacent region pairs of a grouping: ``edges`` ``(E, 2)`` (``a < b``, sorted) and the
    length of each shared boundary (boundary elements)."""

    n_regions: int
    edges: np.ndarray
    length: np.ndarray

    @property
    def n_edges(self) -> int:
        return int(self.edges.shape[0])


def _leaf_3d_sums(flat: np.ndarray, n: int, data: PixelData) -> dict:
    pts = np.asarray(data.points, np.float64).reshape(-1, 3)
    nrm = np.asarray(data.normals, np.float64).reshape(-1, 3)
    valid = np.isfinite(pts).all(axis=1) & np.isfinite(nrm).all(axis=1)
    lv = flat[valid]
    p = pts[valid]
    out = {"cnt": np.bincount(lv, minlength=n).astype(np.float64),
           "p_sum": np.stack([np.bincount(lv, p[:, i], n) for i in range(3)], axis=1)}
    prod = np.zeros((n, 3, 3))
    for i in range(3):
        for j in range(i, 3):
            prod[:, i, j] = prod[:, j, i] = np.bincount(lv, p[:, i] * p[:, j], n)
    out["p_prod"] = prod
    nv = nrm[valid]
    incl = np.arccos(np.clip(nv[:, 2], -1, 1))
    azim = np.arctan2(nv[:, 1], nv[:, 0])
    bi = np.minimum((incl / np.pi * 4).astype(np.int64), 3)
    ba = np.minimum(((azim + np.pi) / (2 * np.pi) * 4).astype(np.int64), 3)
    out["incl"] = np.bincount(lv * 4 + bi, minlength=n * 4).reshape(n, 4).astype(float)
    out["azim"] = np.bincount(lv * 4 + ba, minlength=n * 4).reshape(n, 4).astype(float)
    if data.plane_map is not None:
        pm = np.asarray(data.plane_map, np.int64).ravel() + 1
        k = int(pm.max()) + 1
        out["plane_hist"] = np.bincount(flat * k + pm, minlength=n * k).reshape(n, k).astype(float)
    index = np.arange(n)
    smp, order, starts = _samples(flat, valid, n, SAMPLES, sorted_valid=True)
    # boxes: min / max of each leaf's valid points, over the points sorted by leaf
    ps = pts[order]
    full = out["cnt"] > 0
    lo = np.full((n, 3), np.inf)
    hi = np.full((n, 3), -np.inf)
    if full.any():
        lo[full] = np.minimum.reduceat(ps, starts[full], axis=0)
        hi[full] = np.maximum.reduceat(ps, starts[full], axis=0)
    out["box_lo"], out["box_hi"] = lo, hi
    ok = smp >= 0
    out["sample_leaf"] = np.repeat(index, ok.sum(axis=1))
    out["sample_pixel"] = smp[ok]
    out["sample_points"] = pts[smp[ok]]
    out["sample_normals"] = nrm[smp[ok]]
    return out


def _region_samples(sums: LeafSums, group: np.ndarray, n: int) -> np.ndarray:
    """``(R, k)`` rows of the sample pool: up to :data:`SAMPLES` per region, spread evenly in pixel
    order over its leaves' samples (-1 pads)."""
    reg = group[sums.sample_leaf]
    order = np.lexsort((sums.sample_pixel, reg))
    reg = reg[order]
    starts = np.searchsorted(reg, np.arange(n))
    counts = np.bincount(reg, minlength=n)
    k = SAMPLES
    step = np.maximum(counts / k, 1.0)
    pos = (np.arange(k)[None, :] * step[:, None]).astype(np.int64)
    take = pos < counts[:, None]
    out = np.full((n, k), -1, np.int64)
    out[take] = order[np.minimum((starts[:, None] + pos)[take], max(len(order) - 1, 0))]
    return out


def _features_3d(sums: LeafSums, group: np.ndarray, n: int, edges: np.ndarray, area: np.ndarray,
                 x: np.ndarray, sl: dict) -> None:
    a, b = edges[:, 0], edges[:, 1]
    cnt = _group_sum(group, n, sums.cnt)
    c1 = np.maximum(cnt, 1)
    mean = _group_sum(group, n, sums.p_sum) / c1[:, None]
    cov = _group_sum(group, n, sums.p_prod) / c1[:, None, None] - mean[:, :, None] * mean[:, None, :]
    _, vecs = np.linalg.eigh(cov)
    normal = vecs[:, :, 0]
    offset = -(normal * mean).sum(axis=1)
    normal[cnt < 3] = np.nan
    offset[cnt < 3] = np.nan
    centroid = np.where((cnt == 0)[:, None], np.nan, mean)
    cosang = np.abs((normal[a] * normal[b]).sum(axis=1))
    x[:, sl["S1"]] = np.arccos(np.clip(cosang, 0, 1))[:, None]
    hi_ = _group_sum(group, n, sums.incl)
    ha_ = _group_sum(group, n, sums.azim)
    hi_ /= np.maximum(hi_.sum(axis=1, keepdims=True), 1)
    ha_ /= np.maximum(ha_.sum(axis=1, keepdims=True), 1)
    s2 = np.hstack([np.abs(hi_[a] - hi_[b]), np.abs(ha_[a] - ha_[b])])
    s2[(cnt[a] == 0) | (cnt[b] == 0)] = np.nan
    x[:, sl["S2"]] = s2
    if sums.plane_hist is not None:
        major = _group_sum(group, n, sums.plane_hist).argmax(axis=1) - 1
        x[:, sl["S3"]] = np.where((major[a] == major[b]) & (major[a] >= 0), 0.0, 1.0)[:, None]
    smp = _region_samples(sums, group, n)
    has = smp >= 0
    if len(sums.sample_points):
        sample_p = sums.sample_points[np.maximum(smp, 0)]   # (R, k, 3)
        sample_n = sums.sample_normals[np.maximum(smp, 0)]
    else:
        sample_p = sample_n = np.zeros((*smp.shape, 3))

    def to_plane(src, dst):
        nd = normal[dst]
        dist = np.abs(np.einsum("ekc,ec->ek", sample_p[src], nd) + offset[dst][:, None])
        ang = np.arccos(np.clip(np.abs(np.einsum("ekc,ec->ek", sample_n[src], nd)), 0, 1))
        ok = has[src]
        return np.where(ok, dist, np.nan), np.where(ok, ang, np.nan)

    d1, a1 = to_plane(a, b)
    d2, a2 = to_plane(b, a)
    dist = np.hstack([d1, d2])
    ang = np.hstack([a1, a2])
    with np.errstate(all="ignore"), _quiet():
        x[:, sl["S4"]] = _nan_stats(dist)
        x[:, sl["S5"]] = _nan_stats(ang)
    lo = _group_min(group, n, sums.box_lo)
    hi = _group_max(group, n, sums.box_hi)
    lo[cnt == 0] = np.nan
    hi[cnt == 0] = np.nan
    vol = np.prod(hi - lo, axis=1)
    inter = _box_inter(lo[a], hi[a], lo[b], hi[b])
    with np.errstate(all="ignore"):
        x[:, sl["P1"]] = np.stack([inter / np.maximum(np.minimum(vol[a], vol[b]), 1e-9),
                                   np.minimum(vol[a], vol[b]) / np.maximum(np.maximum(vol[a], vol[b]), 1e-9)], 1)
        x[:, sl["P2"]] = np.stack([_box_gap(lo[a], hi[a], lo[b], hi[b]),
                                   np.linalg.norm(centroid[a] - centroid[b], axis=1)], 1)
        xy_area = np.prod(hi[:, :2] - lo[:, :2], axis=1)
        xy_inter = _box_inter(lo[a, :2], hi[a, :2], lo[b, :2], hi[b, :2])
        x[:, sl["P3"]] = (xy_inter / np.maximum(np.minimum(xy_area[a], xy_area[b]), 1e-9))[:, None]
        x[:, sl["P4"]] = np.stack([_box_gap(lo[a, :2], hi[a, :2], lo[b, :2], hi[b, :2]),
                                   np.linalg.norm(centroid[a, :2] - centroid[b, :2], axis=1)], 1)
        shape = (hi[:, 2] - lo[:, 2]) / np.sqrt(np.maximum(xy_area, 1e-6))
        x[:, sl["P5"]] = np.stack([np.minimum(shape[a], shape[b]), np.maximum(shape[a], shape[b])], 1)
        x[:, sl["P6"]] = np.stack([np.abs(lo[a, 2] - lo[b, 2]), np.abs(hi[a, 2] - hi[b, 2])], 1)
        x[:, sl["P7"]] = np.stack([np.minimum(lo[a, 2], lo[b, 2]), np.maximum(hi[a, 2], hi[b, 2])], 1)
        density = area / np.maximum(vol, 1e-4)
        x[:, sl["P8"]] = np.abs(density[a] - density[b])[:, None]
    missing = (cnt[a] == 0) | (cnt[b] == 0)
    for name in ("S1", "S4", "S5", "P1", "P2", "P3", "P4", "P5", "P6", "P7", "P8"):
        x[missing, sl[name]] = np.nan


def _orientation(length: np.ndarray, moments: np.ndarray, vertical: np.ndarray) -> np.ndarray:
    """Principal-axis orientation (radians, image x to the right, y down) of each boundary, from
    the sums of its element midpoints ``(r, c, r^2, c^2, r c)``."""
    n = np.maximum(length, 1)
    mr, mc = moments[:, 0] / n, moments[:, 1] / n
    crr = moments[:, 2] / n - mr ** 2
    ccc = moments[:, 3] / n - mc ** 2
    crc = moments[:, 4] / n - mr * mc
    theta = 0.5 * np.arctan2(2 * crc, ccc - crr)
    # a boundary of one or two elements: the element's own direction (vertical pair -> horizontal edge)
    short = length < 3
    theta[short] = np.where(vertical[short] / n[short] >= 0.5, 0.0, np.pi / 2)
    return theta


def _junction_blocks(labels: np.ndarray) -> np.ndarray:
    """Sorted labels of every distinct 2x2 block of ``labels`` holding three or more labels."""
    blocks = np.stack([labels[:-1, :-1].ravel(), labels[:-1, 1:].ravel(),
                       labels[1:, :-1].ravel(), labels[1:, 1:].ravel()], axis=1)
    s = np.sort(blocks, axis=1)
    distinct = 1 + (s[:, 1:] != s[:, :-1]).sum(axis=1)
    return _unique_rows(s[distinct >= 3])


def _unique_rows(rows: np.ndarray) -> np.ndarray:
    """Distinct rows of a ``(J, 4)`` array of non-negative labels (sorted)."""
    if not rows.size:
        return np.zeros((0, 4), np.int64)
    n = int(rows.max()) + 1
    if n ** 4 >= 2 ** 62:
        return np.unique(rows, axis=0)
    key = ((rows[:, 0] * n + rows[:, 1]) * n + rows[:, 2]) * n + rows[:, 3]
    _, first = np.unique(key, return_index=True)
    return rows[first]


#: the (i, j, k) position triples of a 4-block: the pair (i, j) and a third position k
_TRIPLES = np.array([(i, j, k) for i in range(4) for j in range(i + 1, 4) for k in range(4) if k not in (i, j)])


def junction_continuity(blocks: np.ndarray, edges: np.ndarray, n: int, theta: np.ndarray) -> np.ndarray:
    """B4: ``(E, 2)`` min and max over junctions of the best orientation continuation.

    ``blocks``: ``(J, 4)`` region labels of the candidate 2x2 blocks (any order; those with
    fewer than three distinct labels are skipped); a junction is a distinct set of three or four
    regions meeting in a block. At a junction, boundary ``a|b`` continues into ``a|c`` or
    ``b|c`` for another region ``c`` there; its continuity is the smallest orientation
    difference to those. Boundaries without junctions get pi/2.
    """
    E = len(edges)
    lo = np.full(E, np.inf)
    hi = np.full(E, -np.inf)
    s = np.sort(np.asarray(blocks, np.int64).reshape(-1, 4), axis=1)
    distinct = 1 + (s[:, 1:] != s[:, :-1]).sum(axis=1)
    s = s[distinct >= 3]
    if s.size and E:
        s = _unique_rows(s)
        # each junction's distinct regions, padded with -1
        first = np.ones(s.shape, bool)
        first[:, 1:] = s[:, 1:] != s[:, :-1]
        u = np.where(first, s, -1)
        t = u[:, _TRIPLES]  # (J, 12, 3)
        ok = (t >= 0).all(axis=2)
        junction_id = np.broadcast_to(np.arange(len(u))[:, None], ok.shape)[ok]
        t = t[ok]
        keys = edges[:, 0] * n + edges[:, 1]

        def edge_index(p, q):
            k = np.minimum(p, q) * n + np.maximum(p, q)
            pos = np.clip(np.searchsorted(keys, k), 0, E - 1)
            return np.where(keys[pos] == k, pos, -1)

        e_ab = edge_index(t[:, 0], t[:, 1])
        e_ac = edge_index(t[:, 0], t[:, 2])
        e_bc = edge_index(t[:, 1], t[:, 2])
        big = np.pi
        d1 = np.where(e_ac >= 0, _angle_diff(theta[np.maximum(e_ab, 0)], theta[np.maximum(e_ac, 0)]), big)
        d2 = np.where(e_bc >= 0, _angle_diff(theta[np.maximum(e_ab, 0)], theta[np.maximum(e_bc, 0)]), big)
        d = np.minimum(d1, d2)
        keep = (e_ab >= 0) & (d < big)
        # per (edge, junction): min over its third regions; then min/max over junctions
        key = e_ab[keep] * len(u) + junction_id[keep]
        uk, inv = np.unique(key, return_inverse=True)
        best = np.full(uk.size, np.inf)
        np.minimum.at(best, inv, d[keep])
        edge_of = uk // len(u)
        np.minimum.at(lo, edge_of, best)
        np.maximum.at(hi, edge_of, best)
    none = ~np.isfinite(lo)
    lo[none] = np.pi / 2
    hi[none] = np.pi / 2
    return np.stack([lo, hi], axis=1)


def _samples(labels: np.ndarray, valid: np.ndarray, n: int, k: int, *, sorted_valid: bool = False):
    """``(R, k)`` flat pixel indices of up to ``k`` valid pixels per region (-1 pads), spread evenly.

    ``sorted_valid``: also return the valid pixels sorted by region (then pixel) and each
    region's first position in that order.
    """
    idx = np.flatnonzero(valid)
    lab = labels[idx]
    # stable: pixels stay in order within a region (radix sort for 16-bit labels)
    order = np.argsort(lab.astype(np.uint16) if n <= 65536 else lab, kind="stable")
    idx, lab = idx[order], lab[order]
    starts = np.searchsorted(lab, np.arange(n))
    counts = np.bincount(lab, minlength=n)
    out = np.full((n, k), -1, np.int64)
    step = np.maximum(counts / k, 1.0)
    j = np.arange(k)
    pos = (j[None, :] * step[:, None]).astype(np.int64)
    take = pos < counts[:, None]
    flat_pos = starts[:, None] + pos
    out[take] = idx[np.minimum(flat_pos[take], len(idx) - 1)]
    return (out, idx, starts) if sorted_valid else out


def _box_gap(lo_a, hi_a, lo_b, hi_b):
    gap = np.maximum(0.0, np.maximum(lo_b - hi_a, lo_a - hi_b))
    return np.sqrt((gap ** 2).sum(axis=1))


def _box_inter(lo_a, hi_a, lo_b, hi_b):
    return np.prod(np.maximum(0.0, np.minimum(hi_a, hi_b) - np.maximum(lo_a, lo_b)), axis=1)


def pair_features(labels: np.ndarray, data: PixelData, *, leaves: np.ndarray | None = None,
                  feature_set: str = "rgbd") -> tuple[RegionPairs, np.ndarray]:
    """Table 5.1 features of every adjacent region pair of ``labels`` (``0..R-1``).

    ``leaves``: the initial oversegmentation, which ``labels`` must group (B5 counts the leaf
    boundaries chained into each boundary; default ``labels`` itself). The sums of the leaves
    (:class:`LeafSums`) grouped by ``labels``. Returns the region pairs and ``(E, F)`` float64
    features of ``feature_set``'s columns (:func:`feature_columns`).
    """
    labels = np.asarray(labels, np.int64)
    leaves = labels if leaves is None else np.asarray(leaves, np.int64)
    if leaves.shape != labels.shape:
        raise ValidationError("leaves and labels differ in size", field="leaves", expected=labels.shape,
                              got=leaves.shape)
    leaves, n_leaves = relabel_sequential(leaves)
    group = np.zeros(n_leaves, np.int64)
    group[leaves.ravel()] = labels.ravel()
    if not np.array_equal(group[leaves], labels):
        raise ValidationError("labels split a leaf", field="labels", expected="unions of leaves",
                              got="a leaf in two regions")
    sums = LeafSums.from_pixels(leaves, data, feature_set=feature_set)
    return sums.features(group)


class _quiet:
    """Silence numpy's all-NaN slice warnings for regions without samples."""

    def __enter__(self):
        import warnings

        self._ctx = warnings.catch_warnings()
        self._ctx.__enter__()
        warnings.simplefilter("ignore", RuntimeWarning)

    def __exit__(self, *exc):
        return self._ctx.__exit__(*exc)
