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

Feature sets (Figure 5.3): ``rgb`` = B + R (the Hoiem et al. ICCV'07 features without
geometric context), ``depth`` = B + R3 + S + P, ``rgbd`` = all 57 columns. The B features use
the boundary map of the same cue set.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage as ndi

from nyud.baselines.hierarchy.adjacency import Adjacency, region_adjacency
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


def _by_region(values: np.ndarray, labels: np.ndarray, n: int, weights: np.ndarray | None = None) -> np.ndarray:
    return np.bincount(labels, values if weights is None else values * weights, minlength=n)


def _angle_diff(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Difference of undirected orientations (mod pi), in [0, pi/2]."""
    d = np.abs(a - b) % np.pi
    return np.minimum(d, np.pi - d)


def _entropy(hist: np.ndarray) -> np.ndarray:
    total = hist.sum(axis=1, keepdims=True)
    p = hist / np.maximum(total, 1)
    with np.errstate(divide="ignore", invalid="ignore"):
        logs = np.where(p > 0, np.log2(np.where(p > 0, p, 1)), 0.0)
    return -(p * logs).sum(axis=1)


def _boundary_orientation(adj: Adjacency, width: int) -> np.ndarray:
    """Principal-axis orientation (radians, image x to the right, y down) of each boundary."""
    e = adj.element_edge
    rows = adj.element_p // width
    cols = adj.element_p % width
    # midpoint of the pixel edge
    r = rows + np.where(adj.element_vertical, 0.5, 0.0)
    c = cols + np.where(adj.element_vertical, 0.0, 0.5)
    n = np.maximum(adj.boundary_length(), 1)
    k = adj.n_edges
    mr, mc = np.bincount(e, r, k) / n, np.bincount(e, c, k) / n
    crr = np.bincount(e, r * r, k) / n - mr ** 2
    ccc = np.bincount(e, c * c, k) / n - mc ** 2
    crc = np.bincount(e, r * c, k) / n - mr * mc
    theta = 0.5 * np.arctan2(2 * crc, ccc - crr)
    # a boundary of one or two elements: the element's own direction (vertical pair -> horizontal edge)
    short = adj.boundary_length() < 3
    frac_vertical = np.bincount(e, adj.element_vertical.astype(float), k) / n
    theta[short] = np.where(frac_vertical[short] >= 0.5, 0.0, np.pi / 2)
    return theta


def _junction_continuity(labels: np.ndarray, adj: Adjacency, theta: np.ndarray) -> np.ndarray:
    """B4: ``(E, 2)`` min and max over junctions of the best orientation continuation."""
    n = adj.n_regions
    blocks = np.stack([labels[:-1, :-1].ravel(), labels[:-1, 1:].ravel(),
                       labels[1:, :-1].ravel(), labels[1:, 1:].ravel()], axis=1)
    s = np.sort(blocks, axis=1)
    distinct = 1 + (s[:, 1:] != s[:, :-1]).sum(axis=1)
    junctions = s[distinct >= 3]
    lo = np.full(adj.n_edges, np.inf)
    hi = np.full(adj.n_edges, -np.inf)
    if junctions.size:
        junctions = np.unique(junctions, axis=0)
        keys = adj.edges[:, 0] * n + adj.edges[:, 1]
        order = np.argsort(keys)
        sorted_keys = keys[order]

        def edge_index(a, b):
            k = np.minimum(a, b) * n + np.maximum(a, b)
            pos = np.clip(np.searchsorted(sorted_keys, k), 0, len(sorted_keys) - 1)
            found = sorted_keys[pos] == k
            return np.where(found, order[pos], -1)

        labs = [np.unique(row) for row in junctions]
        triples = []
        for u in labs:
            m = len(u)
            for i in range(m):
                for j in range(i + 1, m):
                    for k in range(m):
                        if k != i and k != j:
                            triples.append((u[i], u[j], u[k]))
        t = np.array(triples, dtype=np.int64)
        e_ab = edge_index(t[:, 0], t[:, 1])
        e_ac = edge_index(t[:, 0], t[:, 2])
        e_bc = edge_index(t[:, 1], t[:, 2])
        big = np.pi
        d1 = np.where(e_ac >= 0, _angle_diff(theta[e_ab], theta[np.maximum(e_ac, 0)]), big)
        d2 = np.where(e_bc >= 0, _angle_diff(theta[e_ab], theta[np.maximum(e_bc, 0)]), big)
        d = np.minimum(d1, d2)
        ok = (e_ab >= 0) & (d < big)
        # per (edge, junction): min over its third regions; then min/max over junctions
        junction_id = np.repeat(np.arange(len(labs)), [len(u) * (len(u) - 1) * (len(u) - 2) // 2 for u in labs])
        key = e_ab[ok] * len(labs) + junction_id[ok]
        uk, inv = np.unique(key, return_inverse=True)
        best = np.full(uk.size, np.inf)
        np.minimum.at(best, inv, d[ok])
        edge_of = uk // len(labs)
        np.minimum.at(lo, edge_of, best)
        np.maximum.at(hi, edge_of, best)
    none = ~np.isfinite(lo)
    lo[none] = np.pi / 2
    hi[none] = np.pi / 2
    return np.stack([lo, hi], axis=1)


def _plane_fits(points: np.ndarray, labels: np.ndarray, n: int):
    """Least-squares plane (unit normal, offset) of each region's points; NaN without 3 points."""
    ok = np.isfinite(points).all(axis=1)
    lab = labels[ok]
    p = points[ok].astype(np.float64)
    cnt = np.bincount(lab, minlength=n).astype(np.float64)
    mean = np.stack([np.bincount(lab, p[:, i], n) for i in range(3)], axis=1) / np.maximum(cnt, 1)[:, None]
    cov = np.zeros((n, 3, 3))
    for i in range(3):
        for j in range(i, 3):
            v = np.bincount(lab, p[:, i] * p[:, j], n) / np.maximum(cnt, 1) - mean[:, i] * mean[:, j]
            cov[:, i, j] = cov[:, j, i] = v
    _, vecs = np.linalg.eigh(cov)
    normal = vecs[:, :, 0]
    offset = -(normal * mean).sum(axis=1)
    bad = cnt < 3
    normal[bad] = np.nan
    offset[bad] = np.nan
    mean[cnt == 0] = np.nan
    return normal, offset, mean, cnt


def _samples(labels: np.ndarray, valid: np.ndarray, n: int, k: int) -> np.ndarray:
    """``(R, k)`` flat pixel indices of up to ``k`` valid pixels per region (-1 pads), spread evenly."""
    idx = np.flatnonzero(valid)
    lab = labels[idx]
    order = np.argsort(lab, kind="stable")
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
    return out


def _box_gap(lo_a, hi_a, lo_b, hi_b):
    gap = np.maximum(0.0, np.maximum(lo_b - hi_a, lo_a - hi_b))
    return np.sqrt((gap ** 2).sum(axis=1))


def _box_inter(lo_a, hi_a, lo_b, hi_b):
    return np.prod(np.maximum(0.0, np.minimum(hi_a, hi_b) - np.maximum(lo_a, lo_b)), axis=1)


def pair_features(labels: np.ndarray, data: PixelData, *, leaves: np.ndarray | None = None,
                  feature_set: str = "rgbd") -> tuple[Adjacency, np.ndarray]:
    """Table 5.1 features of every adjacent region pair of ``labels`` (``0..R-1``).

    ``leaves``: the initial oversegmentation (for B5; default ``labels`` itself). Returns the
    adjacency and ``(E, F)`` float64 features of ``feature_set``'s columns (:func:`feature_columns`).
    """
    cols = feature_columns(feature_set)
    labels = np.asarray(labels, np.int64)
    h, w = labels.shape
    n = int(labels.max()) + 1
    adj = region_adjacency(labels, n)
    E = adj.n_edges
    a, b = adj.edges[:, 0], adj.edges[:, 1]
    flat = labels.ravel()
    x = np.full((E, N_FEATURES), np.nan)
    sl = feature_slices()
    groups = set(FEATURE_SETS[feature_set])
    diag = float(np.hypot(h, w))
    area = np.bincount(flat, minlength=n).astype(np.float64)
    length = adj.boundary_length()

    # ---- boundary
    x[:, sl["B1"]] = adj.boundary_mean(data.prob)[:, None]
    border = np.zeros(n)
    border += np.bincount(labels[0, :], minlength=n) + np.bincount(labels[-1, :], minlength=n)
    border += np.bincount(labels[:, 0], minlength=n) + np.bincount(labels[:, -1], minlength=n)
    perimeter = border + np.bincount(a, length, n) + np.bincount(b, length, n)
    pa, pb = perimeter[a], perimeter[b]
    x[:, sl["B2"]] = np.stack([np.minimum(pa, pb) / diag, np.maximum(pa, pb) / diag,
                               length / np.maximum(np.minimum(pa, pb), 1)], axis=1)
    e = adj.element_edge
    rows = adj.element_p // w
    cols_ = adj.element_p % w
    rr = np.full(E, np.inf), np.full(E, -np.inf)
    cc = np.full(E, np.inf), np.full(E, -np.inf)
    np.minimum.at(rr[0], e, rows)
    np.maximum.at(rr[1], e, rows + adj.element_vertical)
    np.minimum.at(cc[0], e, cols_)
    np.maximum.at(cc[1], e, cols_ + ~adj.element_vertical)
    l1 = (rr[1] - rr[0]) + (cc[1] - cc[0])
    x[:, sl["B3"]] = (length / np.maximum(l1, 1))[:, None]
    theta = _boundary_orientation(adj, w)
    x[:, sl["B4"]] = _junction_continuity(labels, adj, theta)
    leaf = flat if leaves is None else np.asarray(leaves, np.int64).ravel()
    nl = int(leaf.max()) + 1
    lp, lq = leaf[adj.element_p], leaf[adj.element_q]
    chain_key = np.unique(e * nl * nl + np.minimum(lp, lq) * nl + np.maximum(lp, lq))
    x[:, sl["B5"]] = np.bincount(chain_key // (nl * nl), minlength=E)[:, None]

    # ---- region
    rgb = np.asarray(data.rgb, np.float64).reshape(-1, 3)
    if groups & {"R1", "R2"}:
        q = np.minimum((rgb * 8).astype(np.int64), 7)
        bins = q[:, 0] * 64 + q[:, 1] * 8 + q[:, 2]
        hist = np.bincount(flat * 512 + bins, minlength=n * 512).reshape(n, 512).astype(np.float64)
        ent = _entropy(hist)
        merged = _entropy(hist[a] + hist[b])
        x[:, sl["R1"]] = (merged - (area[a] * ent[a] + area[b] * ent[b]) / (area[a] + area[b]))[:, None]
        mean = np.stack([np.bincount(flat, rgb[:, c], n) for c in range(3)], axis=1) / area[:, None]
        sq = np.stack([np.bincount(flat, rgb[:, c] ** 2, n) for c in range(3)], axis=1) / area[:, None]
        std = np.sqrt(np.maximum(sq - mean ** 2, 0))
        # border statistics: the p-side pixels belong to a, the q-side to b
        cp, cq = rgb[adj.element_p], rgb[adj.element_q]
        ln = np.maximum(length, 1)[:, None]
        mp = np.stack([np.bincount(e, cp[:, c], E) for c in range(3)], axis=1) / ln
        mq = np.stack([np.bincount(e, cq[:, c], E) for c in range(3)], axis=1) / ln
        sp_ = np.sqrt(np.maximum(np.stack([np.bincount(e, cp[:, c] ** 2, E) for c in range(3)], 1) / ln - mp ** 2, 0))
        sq_ = np.sqrt(np.maximum(np.stack([np.bincount(e, cq[:, c] ** 2, E) for c in range(3)], 1) / ln - mq ** 2, 0))

        def four(d):
            d = np.abs(d)
            return np.hstack([d, np.sqrt((d ** 2).mean(axis=1, keepdims=True))])

        x[:, sl["R2"]] = np.hstack([four(mp - mq), four(sp_ - sq_), four(mean[a] - mean[b]), four(std[a] - std[b])])
    fa, fb = area[a] / (h * w), area[b] / (h * w)
    x[:, sl["R3"]] = np.stack([np.minimum(fa, fb), np.maximum(fa, fb)], axis=1)

    # ---- 3D
    if groups & {"S1", "P1"} and data.points is not None:
        pts = np.asarray(data.points, np.float64).reshape(-1, 3)
        nrm = np.asarray(data.normals, np.float64).reshape(-1, 3)
        valid = np.isfinite(pts).all(axis=1) & np.isfinite(nrm).all(axis=1)
        pts_v = np.where(valid[:, None], pts, np.nan)
        normal, offset, centroid, cnt = _plane_fits(pts_v, flat, n)
        cosang = np.abs((normal[a] * normal[b]).sum(axis=1))
        x[:, sl["S1"]] = np.arccos(np.clip(cosang, 0, 1))[:, None]
        incl = np.arccos(np.clip(nrm[valid, 2], -1, 1))
        azim = np.arctan2(nrm[valid, 1], nrm[valid, 0])
        bi = np.minimum((incl / np.pi * 4).astype(np.int64), 3)
        ba = np.minimum(((azim + np.pi) / (2 * np.pi) * 4).astype(np.int64), 3)
        lv = flat[valid]
        hi_ = np.bincount(lv * 4 + bi, minlength=n * 4).reshape(n, 4).astype(float)
        ha_ = np.bincount(lv * 4 + ba, minlength=n * 4).reshape(n, 4).astype(float)
        hi_ /= np.maximum(hi_.sum(axis=1, keepdims=True), 1)
        ha_ /= np.maximum(ha_.sum(axis=1, keepdims=True), 1)
        s2 = np.hstack([np.abs(hi_[a] - hi_[b]), np.abs(ha_[a] - ha_[b])])
        s2[(cnt[a] == 0) | (cnt[b] == 0)] = np.nan
        x[:, sl["S2"]] = s2
        if data.plane_map is not None:
            pm = np.asarray(data.plane_map, np.int64).ravel() + 1
            n_planes = int(pm.max()) + 1
            ph = np.bincount(flat * n_planes + pm, minlength=n * n_planes).reshape(n, n_planes)
            major = ph.argmax(axis=1) - 1
            x[:, sl["S3"]] = np.where((major[a] == major[b]) & (major[a] >= 0), 0.0, 1.0)[:, None]
        smp = _samples(flat, valid, n, SAMPLES)

        def to_plane(src, dst):
            idx = smp[src]
            ok = idx >= 0
            p = pts[np.maximum(idx, 0)]
            nn = nrm[np.maximum(idx, 0)]
            dist = np.abs((p * normal[dst][:, None, :]).sum(axis=2) + offset[dst][:, None])
            ang = np.arccos(np.clip(np.abs((nn * normal[dst][:, None, :]).sum(axis=2)), 0, 1))
            return np.where(ok, dist, np.nan), np.where(ok, ang, np.nan)

        d1, a1 = to_plane(a, b)
        d2, a2 = to_plane(b, a)
        dist = np.hstack([d1, d2])
        ang = np.hstack([a1, a2])
        with np.errstate(all="ignore"), _quiet():
            x[:, sl["S4"]] = np.stack([np.nanmean(dist, 1), np.nanmedian(dist, 1), np.nanmax(dist, 1)], axis=1)
            x[:, sl["S5"]] = np.stack([np.nanmean(ang, 1), np.nanmedian(ang, 1), np.nanmax(ang, 1)], axis=1)
        # boxes
        index = np.arange(n)
        lab_v = np.where(valid, flat, -1)
        lo = np.stack([ndi.minimum(pts[:, i], lab_v, index) for i in range(3)], axis=1).astype(float)
        hi = np.stack([ndi.maximum(pts[:, i], lab_v, index) for i in range(3)], axis=1).astype(float)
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
    return adj, x[:, cols]


class _quiet:
    """Silence numpy's all-NaN slice warnings for regions without samples."""

    def __enter__(self):
        import warnings

        self._ctx = warnings.catch_warnings()
        self._ctx.__enter__()
        warnings.simplefilter("ignore", RuntimeWarning)

    def __exit__(self, *exc):
        return self._ctx.__exit__(*exc)
