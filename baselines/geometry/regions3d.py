"""Per-region 3D geometry: boxes, heights above the floor, footprints (thesis section 7.2).

For region ``i`` the support model needs its lowest and highest points above the ground
(``H_i^b``, ``H_i^t`` of equation 7.6), its 3D extent, its footprint on the floor plane (the
convex hull of its points projected along gravity; Table 7.1 G5) and the footprint of its
horizontal points only (G6). All quantities are in the room frame of :mod:`.alignment` (z up,
metres above the floor). Extremes are robust percentiles (``low``/``high``, default 2 and 98)
so single noisy depth pixels do not move a box.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

#: a normal within this angle of up counts as horizontal surface, within it of 90 degrees as vertical
SURFACE_ANGLE_DEG = 20.0


def compiled_kernels():
    """The numba kernels of the geometry room (:mod:`._kernels`), or ``None`` during the process's
    warm-up or without numba (:func:`nyud.baselines.compiled.kernels`)."""
    from nyud.baselines.compiled import kernels

    return kernels("nyud.baselines.geometry._kernels")


def stable_order(flat: np.ndarray, n: int) -> np.ndarray:
    """``np.argsort(flat, kind="stable")`` of region ids ``0..n``; as 16-bit keys when they fit
    (NumPy sorts those by radix, ~3x faster; a stable sort of the same keys is the same order)."""
    if 0 <= n < 1 << 16 and flat.size and int(flat.min()) >= 0:
        return np.argsort(flat.astype(np.uint16), kind="stable")
    return np.argsort(flat, kind="stable")


def split_regions(regions: np.ndarray, n_regions: int | None = None) -> list[np.ndarray]:
    """Flat pixel indices of each region ``1..R`` of a region map (0 = none), in one sort."""
    flat = regions.ravel()
    n = int(flat.max()) if n_regions is None else n_regions
    order = stable_order(flat, max(n, int(flat.max()) if flat.size else 0))
    counts = np.bincount(flat, minlength=n + 1)
    bounds = np.cumsum(counts)
    return [order[bounds[r - 1]:bounds[r]] for r in range(1, n + 1)]


def sorted_percentiles(values: np.ndarray, q) -> np.ndarray:
    """``np.percentile(values, q, axis=0)`` (``q`` a sequence, linear method) of ``values``
    already sorted along axis 0, bit for bit: numpy's virtual index ``(n - 1) q / 100``, its
    bounds and its two-sided interpolation (tested against it). A vectorised sort is about twice
    as fast as the partition ``np.percentile`` runs, and one sort serves several percentiles."""
    values = np.asanyarray(values)
    n = values.shape[0]
    virtual = (n - 1) * np.true_divide(np.asanyarray(q, np.float64), 100)
    previous = np.floor(virtual)
    following = previous + 1
    above = virtual >= n - 1
    previous[above] = -1
    following[above] = -1
    below = virtual < 0
    previous[below] = 0
    following[below] = 0
    previous, following = previous.astype(np.intp), following.astype(np.intp)
    gamma = np.asanyarray(virtual - previous, dtype=virtual.dtype).reshape(virtual.shape + (1,) * (values.ndim - 1))
    a, b = values[previous], values[following]
    diff = b - a
    out = np.add(a, diff * gamma)
    np.subtract(b, diff * (1 - gamma), out=out, where=gamma >= 0.5, casting="unsafe", dtype=out.dtype)
    return out


def sorted_median(values: np.ndarray) -> float:
    """``np.median`` of a sorted 1-D array without NaN, bit for bit (the middle value, or the
    mean of the two middle values)."""
    n = len(values)
    half = n // 2
    return float(values[half]) if n % 2 else float(np.mean(values[half - 1: half + 1]))


def convex_hull_2d(xy: np.ndarray) -> np.ndarray:
    """Convex hull ``(K, 2)`` of 2-D points (OpenCV), or the points themselves if fewer than 3."""
    if len(xy) < 3:
        return xy.astype(np.float32)
    hull = cv2.convexHull(xy.astype(np.float32))
    return hull.reshape(-1, 2)


@dataclass
class RegionGeometry:
    """3D summary of one image region.

    Attributes
    ----------
    region
        Region id (1-based, as in the region map).
    n_pixels, n_valid
        Pixels in the region, and those with depth.
    bbox2d
        ``(row_min, col_min, row_max, col_max)`` in the image.
    box_min, box_max
        Robust room-frame box corners (x, y horizontal; z = height above the floor).
    centroid
        Mean room-frame point (z above the floor).
    bottom, top
        ``H^b`` and ``H^t``: lowest and highest height above the floor.
    n_horizontal, n_vertical
        Pixels whose normal is within 20 degrees of up (horizontal surface) / of horizontal.
    footprint
        Convex hull ``(K, 2)`` of the region's points projected on the floor plane.
    horizontal_footprint
        The same for its horizontal points only (empty if none).
    sample_xy
        Up to 64 of its floor-plane points (for containment tests).
    depths
        Up to 256 of its depths, sorted (for "farther than" fractions).
    """

    region: int
    n_pixels: int
    n_valid: int
    bbox2d: tuple[int, int, int, int]
    box_min: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    box_max: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    centroid: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    n_horizontal: int = 0
    n_vertical: int = 0
    footprint: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), np.float32))
    horizontal_footprint: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), np.float32))
    sample_xy: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), np.float32))
    depths: np.ndarray = field(default_factory=lambda: np.zeros(0, np.float32))

    @property
    def bottom(self) -> float:
        return float(self.box_min[2])

    @property
    def top(self) -> float:
        return float(self.box_max[2])

    @property
    def has_depth(self) -> bool:
        return self.n_valid > 0

    @property
    def median_depth(self) -> float:
        d = self.depths
        if d.size and not np.isnan(d[-1]):           # sorted, NaN last: the sorted form is np.median's
            return sorted_median(d)
        return float(np.median(d)) if d.size else float("nan")


def region_geometry(index: np.ndarray, region: int, *, shape: tuple[int, int], room_points: np.ndarray,
                    room_normals: np.ndarray, depth: np.ndarray, low: float = 2.0, high: float = 98.0,
                    rng: np.random.Generator | None = None) -> RegionGeometry:
    """Summarise one region given its flat pixel ``index`` (see :func:`split_regions`).

    ``room_points`` / ``room_normals`` are ``(H*W, 3)`` room-frame arrays whose z is already the
    height above the floor; ``depth`` is ``(H*W,)`` metres (NaN = none).
    """
    rows, cols = np.divmod(index, shape[1])
    bbox = (int(rows.min()), int(cols.min()), int(rows.max()), int(cols.max())) if index.size else (0, 0, -1, -1)
    return _summarise(region, bbox, room_points[index], room_normals[index, 2], depth[index], low=low, high=high,
                      rng=rng)


def _summarise(region: int, bbox: tuple[int, int, int, int], pts: np.ndarray, nz: np.ndarray, depths: np.ndarray,
               *, low: float, high: float, rng: np.random.Generator | None = None,
               ok: np.ndarray | None = None, row_sum: np.ndarray | None = None) -> RegionGeometry:
    """:class:`RegionGeometry` of one region from its pixels' room points ``(N, 3)``, room-normal
    z ``(N,)`` and depths ``(N,)`` (``ok``: which points are finite, if known; ``row_sum``: the
    float32 sum of the finite points in row order, if known, for the centroid)."""
    rng = np.random.default_rng(region) if rng is None else rng
    # finite in every coordinate (an elementwise sum: a short-axis .all(axis=1) is far slower)
    ok = np.isfinite(pts[:, 0] + pts[:, 1] + pts[:, 2]) if ok is None else ok
    geo = RegionGeometry(region=region, n_pixels=int(len(pts)), n_valid=int(ok.sum()), bbox2d=bbox)
    if not geo.n_valid:
        return geo
    every = geo.n_valid == len(pts)
    pts = pts if every else pts[ok]
    geo.box_min, geo.box_max = sorted_percentiles(np.sort(pts, axis=0), [low, high])    # = np.percentile
    if row_sum is not None and pts.dtype == np.float32:
        # np.mean's float32 sum along the rows, then its true_divide by the count (in float64)
        geo.centroid = (row_sum.astype(np.float64) / np.intp(len(pts))).astype(np.float32)
    else:
        geo.centroid = pts.mean(axis=0)
    nz = nz if every else nz[ok]
    cos_t = np.cos(np.radians(SURFACE_ANGLE_DEG))
    horizontal = nz > cos_t
    geo.n_horizontal = int(horizontal.sum())
    geo.n_vertical = int((np.abs(nz) < np.sin(np.radians(SURFACE_ANGLE_DEG))).sum())
    xy = pts[:, :2]
    hull_on = xy if len(xy) <= 2000 else xy[rng.choice(len(xy), 2000, replace=False)]
    geo.footprint = convex_hull_2d(hull_on)
    if geo.n_horizontal:
        hxy = xy[horizontal]
        hxy = hxy if len(hxy) <= 2000 else hxy[rng.choice(len(hxy), 2000, replace=False)]
        geo.horizontal_footprint = convex_hull_2d(hxy)
    geo.sample_xy = (xy if len(xy) <= 64 else xy[rng.choice(len(xy), 64, replace=False)]).astype(np.float32)
    d = depths if every else depths[ok]
    geo.depths = np.sort(d if len(d) <= 256 else d[rng.choice(len(d), 256, replace=False)]).astype(np.float32)
    return geo


def region_geometries(regions: np.ndarray, *, room_points: np.ndarray, room_normals: np.ndarray, depth: np.ndarray,
                      n_regions: int | None = None, low: float = 2.0,
                      high: float = 98.0) -> tuple[list[RegionGeometry], list[np.ndarray]]:
    """:func:`region_geometry` of every region ``1..R`` of a region map, and their flat pixel
    indices (:func:`split_regions`).

    The same summaries (bit for bit: the same values in the same order reach the same calls,
    tested): the pixels are sorted by region once and every per-pixel array is gathered once in
    that order (``np.take`` rows), so each region reads contiguous slices instead of gathering
    from the whole frame; its 2D box comes from the sorted indices (rows ascend within a region).
    """
    flat = regions.ravel()
    n = int(flat.max()) if n_regions is None else n_regions
    if flat.size == 0 or n == 0:
        return [], []
    order = stable_order(flat, max(n, int(flat.max())))
    counts = np.bincount(flat, minlength=n + 1)
    bounds = np.cumsum(counts)
    first = int(bounds[0])
    pix = order[first:]
    pts = np.take(room_points, pix, axis=0)
    nz = np.take(room_normals[:, 2], pix)
    dep = np.take(depth, pix)
    ok = np.isfinite(pts[:, 0] + pts[:, 1] + pts[:, 2])
    rows, cols = np.divmod(pix, regions.shape[1])
    kernels = compiled_kernels() if pts.dtype == np.float32 else None
    sums = None
    if kernels is not None:        # every region's float32 row sums in one pass (np.mean's, exactly)
        sums = kernels.region_sums(pts, ok, (bounds[: n + 1] - first).astype(np.int64))
    geos, index = [], []
    for r in range(1, n + 1):
        a, b = int(bounds[r - 1]) - first, int(bounds[r]) - first
        index.append(pix[a:b])
        bbox = (int(rows[a]), int(cols[a:b].min()), int(rows[b - 1]), int(cols[a:b].max())) if b > a \
            else (0, 0, -1, -1)
        geos.append(_summarise(r, bbox, pts[a:b], nz[a:b], dep[a:b], low=low, high=high, ok=ok[a:b],
                               row_sum=None if sums is None else sums[r - 1]))
    return geos, index


def fraction_inside(points_xy: np.ndarray, hull: np.ndarray) -> float:
    """Fraction of ``(N, 2)`` points inside (or on) a convex polygon ``(K, 2)``; 0 if degenerate.

    Vectorised half-plane test: a point is inside a counter-clockwise or clockwise convex polygon
    when the cross products with every edge share one sign.
    """
    if len(points_xy) == 0 or len(hull) < 3:
        return 0.0
    a = hull
    b = np.roll(hull, -1, axis=0)
    edge = b - a
    rel = points_xy[:, None, :] - a[None, :, :]
    cross = edge[None, :, 0] * rel[..., 1] - edge[None, :, 1] * rel[..., 0]
    eps = 1e-9
    inside = (cross >= -eps).all(axis=1) | (cross <= eps).all(axis=1)
    return float(inside.mean())


def fractions_inside(samples: list[np.ndarray], hulls: list[np.ndarray], *, compiled: bool = True) -> np.ndarray:
    """``(R, J)`` matrix of :func:`fraction_inside`: ``out[i, j]`` = fraction of ``samples[i]``
    inside ``hulls[j]`` (0 for an empty sample or a degenerate hull).

    All samples are tested against one hull in a single vectorised pass (``J`` passes instead
    of ``R x J`` calls), with the same half-plane test and tolerance as :func:`fraction_inside`.
    ``compiled``: float32 points and hulls are tested by the numba kernel (the same float32
    arithmetic, equal bit for bit; tested) when numba is available.
    """
    out = np.zeros((len(samples), len(hulls)))
    sizes = np.array([len(p) for p in samples], dtype=np.int64)
    if sizes.sum() == 0:
        return out
    points = np.concatenate([p.reshape(-1, 2) for p in samples])
    owner = np.repeat(np.arange(len(samples)), sizes)
    xs, ys = np.ascontiguousarray(points[:, 0]), np.ascontiguousarray(points[:, 1])
    eps = 1e-9
    kernels = compiled_kernels() if compiled else None
    for j, hull in enumerate(hulls):
        if len(hull) < 3:
            continue
        if kernels is not None and xs.dtype == np.float32 and hull.dtype == np.float32:
            inside = kernels.inside_counts(xs, ys, owner, len(samples), np.ascontiguousarray(hull), np.float32(eps))
            out[:, j] = inside / np.maximum(sizes, 1)
            continue
        a = hull
        edge = np.roll(a, -1, axis=0) - a                   # the same arithmetic, dtype and order
        # cross[k, m] = edge_k x (p_m - a_k), edges along the first axis so the all-signs
        # test reduces across long rows (as min / max: the same test)
        cross = (ys[None, :] - a[:, 1, None]) * edge[:, 0, None] - (xs[None, :] - a[:, 0, None]) * edge[:, 1, None]
        inside = (cross.min(axis=0) >= -eps) | (cross.max(axis=0) <= eps)
        out[:, j] = np.bincount(owner, weights=inside, minlength=len(samples)) / np.maximum(sizes, 1)
    return out


def box_gaps(box_min: np.ndarray, box_max: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pairwise minimum vertical and horizontal distances between axis-aligned room boxes.

    ``box_min``/``box_max`` are ``(R, 3)``; returns ``(R, R)`` vertical gaps (0 if the height
    intervals overlap) and horizontal gaps (Euclidean distance between the boxes' floor-plane
    rectangles, 0 if they overlap): Table 7.1 G1 and ``V(i, j)`` of equation 7.6.
    """
    lo_i, hi_i = box_min[:, None, :], box_max[:, None, :]
    lo_j, hi_j = box_min[None, :, :], box_max[None, :, :]
    gap = np.maximum(0.0, np.maximum(lo_j - hi_i, lo_i - hi_j))
    vertical = gap[..., 2]
    horizontal = np.hypot(gap[..., 0], gap[..., 1])
    return vertical, horizontal
