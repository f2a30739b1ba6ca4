"""Region features of thesis Table 7.2 (the "RGBD features" of Table 5.3), shared by chapters.

A region's feature is the 128-dimensional non-SIFT block below, followed by the bag of
sparse-coded dense SIFT (A1, :mod:`.sift`) pooled over the region. The non-SIFT block needs the
frame's geometry pass (:mod:`nyud.baselines.geometry.scene`); the SIFT bag needs a learned
:class:`~nyud.baselines.features.sift.SiftCodebook`.

====  ====  ============================================================================
C1    30    10-bin histogram of each RGB channel, normalised by the region's pixel count
C2    6     mean and standard deviation of each channel (/255)
A2    2     2D bounding box height and width, relative to the image
A3    3     3D box: larger and smaller horizontal extent, vertical extent (metres)
A4    78    normal-histogram pyramid, one of two forms (``normal_histogram``):
            ``"reference"``: the ECCV'12 code's (``numLevels = 2``, ``numInclinationBins = 5``,
            ``numAngleBins = 8``; :func:`spherical_normal_pyramid`): normals turned towards
            the viewer, as inclination (5 bins over [0, pi]) and azimuth (8 bins over
            [0, 2 pi)) in the room frame, histogrammed over a height pyramid (the region,
            its lower and upper half) and a length pyramid (the region, its two halves
            along the principal horizontal axis), each histogram normalised to sum 1:
            2 x 3 cells x (5 + 8) = 78;
            ``"axis"``: 6 direction bins (+-x, +-y, +-z of the room frame) over
            1 + 2x2 + 2x4 cells of the region's 2D box, each normalised by the region's size
A5    3     mean, median and max (98th percentile) |residual| of a least-squares plane fit
N1    2     distance from the region's centroid to the nearest wall: metres, and / room size
N2    2     mean and variance of relative depth (section 4.2)
N3    2     lowest and highest height above the floor (``H^b``, ``H^t``)
====  ====  ============================================================================

The depth-dependent entries (A3, A5, N1-N3, :data:`DEPTH_ENTRIES`) of a region without any
valid depth are NaN: unknown, not zero (a zero height reads as "on the floor"). Consumers
impute them (the support classifiers use the training mean, so such a region scores as an
average region).
"""

from __future__ import annotations

import numpy as np

from nyud.baselines.features.sift import SiftCodebook, compiled_kernels
from nyud.baselines.geometry.planes import fit_plane
from nyud.baselines.geometry.regions3d import RegionGeometry, sorted_median, sorted_percentiles
from nyud.baselines.geometry.scene import SceneGeometry

N_STRUCTURE = 128
#: the 1 + 2x2 + 2x4 cells of the normal-histogram pyramid
PYRAMID = ((1, 1), (2, 2), (2, 4))
#: entries of the 128-d block that need depth (A3, A5, N1, N2, N3)
DEPTH_ENTRIES = np.r_[38:41, 119:128]


def normal_bins(normals: np.ndarray) -> np.ndarray:
    """Direction bin 0..5 (+x, -x, +y, -y, +z, -z) of unit normals ``(N, 3)``; -1 if undefined.

    The axis is the first of the largest ``|n_k|`` (``argmax``'s tie rule), the sign that of
    that coordinate; computed column by column (a short-axis ``argmax`` is slow).
    """
    x, y, z = normals[:, 0], normals[:, 1], normals[:, 2]
    finite = np.isfinite(x) & np.isfinite(y) & np.isfinite(z)
    ax, ay, az = np.abs(x), np.abs(y), np.abs(z)
    is_x = (ax >= ay) & (ax >= az)
    is_y = ~is_x & (ay >= az)
    negative = np.where(is_x, x < 0, np.where(is_y, y < 0, z < 0))
    bins = np.where(is_x, 0, np.where(is_y, 2, 4)) + negative
    bins[~finite] = -1
    return bins


#: the reference's A4 bins (``Params.m``: ``numLevels``, ``numInclinationBins``, ``numAngleBins``)
REFERENCE_LEVELS, INCLINATION_BINS, ANGLE_BINS = 2, 5, 8


def viewer_facing(normals: np.ndarray, camera_points: np.ndarray) -> np.ndarray:
    """``normals`` with the sign that faces the camera (``n . p <= 0``, ``p`` the camera-frame
    point); the sign rule applied to camera-frame normals, so it may be applied to any
    rotation of them (``sign`` returned as ``(N,)`` +-1)."""
    facing = np.einsum("nk,nk->n", normals, camera_points)
    return np.where(facing > 0, -1.0, 1.0)


def spherical_angles(normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Inclination ``acos(n_z)`` in [0, pi] and azimuth ``atan2(n_y, n_x)`` in [0, 2 pi) of unit
    normals ``(N, 3)`` (room frame, z up)."""
    incl = np.arccos(np.clip(normals[:, 2], -1.0, 1.0))
    az = np.mod(np.arctan2(normals[:, 1], normals[:, 0]), 2 * np.pi)
    return incl, az


def _bin(value: np.ndarray, lo, width, count: int) -> np.ndarray:
    """Equal-width bin of ``value`` over ``[lo, lo + count * width]`` (the top edge in the last bin)."""
    with np.errstate(invalid="ignore", divide="ignore"):
        b = np.floor((value - lo) / width)
    return np.clip(np.nan_to_num(b, nan=0.0), 0, count - 1).astype(np.intp)


def spherical_normal_pyramid(normals: np.ndarray, room_points: np.ndarray, *, levels: int = REFERENCE_LEVELS,
                             inclination_bins: int = INCLINATION_BINS, angle_bins: int = ANGLE_BINS) -> np.ndarray:
    """The reference form of Table 7.2 A4 for one region: ``(2 * (2^levels - 1) * (inc + ang),)``.

    ``normals`` ``(N, 3)`` room-frame unit normals already turned to the viewer, ``room_points``
    ``(N, 3)`` their points (z up). Cells: level ``l`` splits the region's height range
    (``z``), and then its extent along the principal axis of its horizontal coordinates, into
    ``2^l`` equal parts; each non-empty cell holds its inclination histogram and its azimuth
    histogram, each normalised to sum 1 (empty cells are 0). Order: height pyramid (levels
    coarse to fine, cells bottom to top), then length pyramid.
    """
    cells = 2 ** levels - 1
    width = inclination_bins + angle_bins
    out = np.zeros(2 * cells * width)
    if len(normals) == 0:
        return out
    incl, az = spherical_angles(normals)
    ib = _bin(incl, 0.0, np.pi / inclination_bins, inclination_bins)
    ab = _bin(az, 0.0, 2 * np.pi / angle_bins, angle_bins)
    xy = room_points[:, :2] - room_points[:, :2].mean(axis=0)
    cov = xy.T @ xy
    _, vec = np.linalg.eigh(cov)
    axis = vec[:, -1] if (vec[0, -1], vec[1, -1]) >= (0.0, 0.0) else -vec[:, -1]   # sign: +x first
    along = xy @ axis
    pos = 0
    for coord in (room_points[:, 2], along):
        lo, span = coord.min(), coord.max() - coord.min()
        for level in range(levels):
            parts = 2 ** level
            cell = _bin(coord, lo, span / parts if span > 0 else 1.0, parts)
            for c in range(parts):
                sel = cell == c
                if sel.any():
                    out[pos: pos + inclination_bins] = np.bincount(ib[sel], minlength=inclination_bins) / sel.sum()
                    out[pos + inclination_bins: pos + width] = np.bincount(ab[sel], minlength=angle_bins) / sel.sum()
                pos += width
    return out


def spherical_bins(normals_x: np.ndarray, normals_y: np.ndarray, normals_z: np.ndarray, *,
                   inclination_bins: int = INCLINATION_BINS, angle_bins: int = ANGLE_BINS,
                   margin: float = 1e-9) -> tuple[np.ndarray, np.ndarray]:
    """Inclination and azimuth bins of finite normals (room frame), as
    :func:`spherical_angles` then ``min(count - 1, floor(angle * count / range))``.

    The bins come from comparisons instead of ``arccos``/``arctan2`` (the costly part): the
    inclination bin counts the bin edges ``cos(k pi / inc)`` above ``n_z``; for 8 azimuth bins
    the octant follows from the signs of ``n_x``, ``n_y`` and whether ``|n_y| > |n_x|``.
    Normals within ``margin`` of an edge (where rounding of the angle decides) are binned
    by the angle formula itself, so the bins are exactly the formula's (tested).
    """
    z = np.clip(normals_z, -1.0, 1.0)
    edges = np.cos(np.arange(1, inclination_bins) * np.pi / inclination_bins)
    ib = np.zeros(z.shape, np.int8)
    near = np.zeros(z.shape, bool)
    for e in edges:
        ib += z < e
        near |= np.abs(z - e) < margin
    fix = np.flatnonzero(near)
    if fix.size:
        ib[fix] = _fast_bin(np.arccos(z[fix]), 0.0, inclination_bins / np.pi, inclination_bins)
    ib = ib.astype(np.intp)
    if angle_bins != 8:
        az = np.mod(np.arctan2(normals_y, normals_x), 2 * np.pi)
        return ib, _fast_bin(az, 0.0, angle_bins / (2 * np.pi), angle_bins)
    x, y = normals_x, normals_y
    ax, ay = np.abs(x), np.abs(y)
    below = y < 0
    odd = (x < 0) ^ below                                 # quadrant (+,+) 0, (-,+) 1, (-,-) 2, (+,-) 3 is odd
    ab = below.view(np.int8) * np.int8(4) + odd.view(np.int8) * np.int8(2) + ((ay > ax) ^ odd).view(np.int8)
    r = (ax + ay) * margin
    fix = np.flatnonzero((ax <= r) | (ay <= r) | (np.abs(ax - ay) <= r))
    if fix.size:
        az = np.mod(np.arctan2(y[fix], x[fix]), 2 * np.pi)
        ab[fix] = _fast_bin(az, 0.0, angle_bins / (2 * np.pi), angle_bins)
    return ib, ab.astype(np.intp)


def spherical_pyramid_blocks(labels_flat: np.ndarray, n: int, room_normals: np.ndarray, room_points: np.ndarray,
                             sign: np.ndarray, *, levels: int = REFERENCE_LEVELS,
                             inclination_bins: int = INCLINATION_BINS, angle_bins: int = ANGLE_BINS,
                             index: list[np.ndarray] | None = None, compiled: bool = True) -> np.ndarray:
    """:func:`spherical_normal_pyramid` of every region ``1..n`` at once ``(n, 78)``.

    Flat per-pixel ``room_normals``/``room_points`` ``(H*W, 3)`` and the viewer-facing ``sign``
    ``(H*W,)``; pixels without a finite normal and point are left out. ``index``: each region's
    flat pixel indices, ascending (:func:`~nyud.baselines.geometry.regions3d.split_regions`; computed
    when not given). The pixels are processed sorted by region, so per-region minima and maxima
    are ``reduceat`` over contiguous runs; means and the principal axis (closed form of the
    2 x 2 covariance) come from ``bincount``; the bins from :func:`spherical_bins`. Every cell
    of every level is a sum of cells of the finest level (the cell edges halve exactly), so one
    joint (region, height cell, length cell, bin) count gives all histograms. The result
    equals the per-region definition (tested). ``compiled``: the counts by the numba kernels
    (:func:`_spherical_counts_compiled`; float32 normals and points, 8 azimuth bins) when numba
    is available, else in NumPy
    (:func:`_spherical_counts`); the two are equal bit for bit (tested).
    """
    cells = 2 ** levels - 1
    width = inclination_bins + angle_bins
    out = np.zeros((n, 2 * cells * width))
    if n == 0:
        return out
    if index is None:
        from nyud.baselines.geometry.regions3d import split_regions

        index = split_regions(labels_flat.reshape(1, -1), n)
    # the kernels take the frame's float32 arrays (one compiled signature)
    fits = angle_bins == 8 and room_normals.dtype == np.float32 and room_points.dtype == np.float32
    kernels = compiled_kernels(int(labels_flat.size)) if compiled and fits else None
    counts = (_spherical_counts_compiled(kernels, index, n, room_normals, room_points, sign, levels,
                                         inclination_bins, angle_bins) if kernels is not None
              else _spherical_counts(index, n, room_normals, room_points, sign, levels, inclination_bins, angle_bins))
    if counts is None:
        return out
    size, inc, azi = counts
    finest = 2 ** (levels - 1)
    pos = 0
    for axis in (2, 1):                                   # height cells: sum out the length cells, and back
        s_, i_, a_ = size.sum(axis=axis), inc.sum(axis=axis), azi.sum(axis=axis)     # (n, finest[, bins])
        for level in range(levels):
            parts, group = 2 ** level, finest // 2 ** level
            sz = s_.reshape(n, parts, group).sum(axis=2)
            hi_i = i_.reshape(n, parts, group, inclination_bins).sum(axis=2)
            hi_a = a_.reshape(n, parts, group, angle_bins).sum(axis=2)
            norm = np.maximum(sz.astype(np.float64), 1.0)[:, :, None]
            out[:, pos: pos + parts * width] = np.concatenate([hi_i / norm, hi_a / norm], axis=2).reshape(n, -1)
            pos += parts * width
    return out


def _spherical_counts(index, n, room_normals, room_points, sign, levels, inclination_bins, angle_bins):
    """The joint (region, height cell, length cell[, bin]) counts of :func:`spherical_pyramid_blocks`
    in NumPy (the reference form of the compiled :func:`_spherical_counts_compiled`); ``None``
    when no pixel has a finite normal and point."""
    pix = np.concatenate(index) if index else np.zeros(0, np.intp)
    reg = np.repeat(np.arange(n), [len(i) for i in index])
    nz = np.take(room_normals[:, 2], pix)
    px, py, pz = (np.take(room_points[:, k], pix) for k in range(3))
    # a NaN normal or point is NaN in every coordinate: one column decides (and is cheaper)
    ok = np.isfinite(nz) & np.isfinite(pz) & np.isfinite(px + py)
    if not ok.all():
        pix, reg, nz, px, py, pz = pix[ok], reg[ok], nz[ok], px[ok], py[ok], pz[ok]
    if pix.size == 0:
        return None
    s = np.take(sign, pix)
    ib, ab = spherical_bins(np.take(room_normals[:, 0], pix) * s, np.take(room_normals[:, 1], pix) * s, nz * s,
                            inclination_bins=inclination_bins, angle_bins=angle_bins)
    px, py, pz = px.astype(np.float64), py.astype(np.float64), pz.astype(np.float64)
    count = np.bincount(reg, minlength=n)
    cnt = count.astype(np.float64)
    safe = np.maximum(cnt, 1.0)
    mx = np.bincount(reg, weights=px, minlength=n) / safe
    my = np.bincount(reg, weights=py, minlength=n) / safe
    dx, dy = px - mx[reg], py - my[reg]
    sxx = np.bincount(reg, weights=dx * dx, minlength=n)
    syy = np.bincount(reg, weights=dy * dy, minlength=n)
    sxy = np.bincount(reg, weights=dx * dy, minlength=n)
    # principal eigenvector of [[sxx, sxy], [sxy, syy]] (angle in (-pi/2, pi/2]: +x first)
    theta = 0.5 * np.arctan2(2 * sxy, sxx - syy)
    along = dx * np.cos(theta)[reg] + dy * np.sin(theta)[reg]
    starts = np.concatenate([[0], np.cumsum(count)[:-1]])
    present = count > 0
    finest = 2 ** (levels - 1)
    joint = np.zeros(len(reg), np.intp) + reg * (finest * finest)
    for weight, coord in ((finest, pz), (1, along)):
        lo = np.zeros(n)
        hi = np.zeros(n)
        lo[present] = np.minimum.reduceat(coord, starts[present])
        hi[present] = np.maximum.reduceat(coord, starts[present])
        span = hi - lo
        if finest > 1:
            scale = np.where(span > 0, finest / np.where(span > 0, span, 1.0), 0.0)
            joint += weight * _fast_bin(coord - lo[reg], 0.0, scale[reg], finest)
    size = np.bincount(joint, minlength=n * finest * finest).reshape(n, finest, finest)
    inc = np.bincount(joint * inclination_bins + ib,
                      minlength=n * finest * finest * inclination_bins).reshape(n, finest, finest, inclination_bins)
    azi = np.bincount(joint * angle_bins + ab,
                      minlength=n * finest * finest * angle_bins).reshape(n, finest, finest, angle_bins)
    return size, inc, azi


def _spherical_counts_compiled(kernels, index, n, room_normals, room_points, sign, levels, inclination_bins,
                               angle_bins):
    """:func:`_spherical_counts` by the numba kernels (:mod:`._kernels`), equal bit for bit (tested):
    one pass bins each pixel and sums its region's moments, the principal axis comes from the same
    NumPy ``arctan2``/``cos``/``sin`` of the sums, a second pass counts the cells; the pixels
    within the margin of a bin edge are binned by the angle formula here, as in :func:`spherical_bins`."""
    sizes = np.array([len(i) for i in index], np.int64)
    pix = np.concatenate(index).astype(np.int64, copy=False) if index else np.zeros(0, np.int64)
    bounds = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    margin = 1e-9
    edges = np.cos(np.arange(1, inclination_bins) * np.pi / inclination_bins)
    nrm = np.ascontiguousarray(room_normals)
    pts = np.ascontiguousarray(room_points)
    keep, reg, ib, ab, fix_i, fix_a, pz, dx, dy, count, sxx, syy, sxy = kernels.spherical_pixels(
        pix, bounds, nrm, pts, np.ascontiguousarray(sign, np.float64), edges, margin)
    if keep.size == 0:
        return None
    fi = np.flatnonzero(fix_i)
    if fi.size:
        p = keep[fi]
        z = np.clip(nrm[p, 2] * sign[p], -1.0, 1.0)
        ib[fi] = _fast_bin(np.arccos(z), 0.0, inclination_bins / np.pi, inclination_bins)
    fa = np.flatnonzero(fix_a)
    if fa.size:
        p = keep[fa]
        az = np.mod(np.arctan2(nrm[p, 1] * sign[p], nrm[p, 0] * sign[p]), 2 * np.pi)
        ab[fa] = _fast_bin(az, 0.0, angle_bins / (2 * np.pi), angle_bins)
    theta = 0.5 * np.arctan2(2 * sxy, sxx - syy)
    return kernels.spherical_cells(reg, count, pz, dx, dy, np.cos(theta), np.sin(theta), ib, ab,
                                   2 ** (levels - 1), inclination_bins, angle_bins)


def _fast_bin(value: np.ndarray, lo, scale, count: int) -> np.ndarray:
    """:func:`_bin` for finite values ``>= lo`` given ``scale = count / range``: ``min(count - 1,
    floor((value - lo) * scale))`` (truncation is the floor there)."""
    b = ((value - lo) * scale).astype(np.intp)
    return np.minimum(b, count - 1)


def normal_pyramid(bins: np.ndarray, rows: np.ndarray, cols: np.ndarray,
                   bbox: tuple[int, int, int, int]) -> np.ndarray:
    """Table 7.2 A4: 6-bin normal histograms over the pyramid cells of the region's 2D box (78)."""
    r0, c0, r1, c1 = bbox
    total = max(len(bins), 1)
    parts = []
    ok = bins >= 0
    fr = (rows - r0) / max(r1 - r0 + 1, 1)
    fc = (cols - c0) / max(c1 - c0 + 1, 1)
    for ny, nx in PYRAMID:
        cell = np.minimum((fr * ny).astype(int), ny - 1) * nx + np.minimum((fc * nx).astype(int), nx - 1)
        hist = np.bincount(cell[ok] * 6 + bins[ok], minlength=ny * nx * 6)[: ny * nx * 6]
        parts.append(hist / total)
    return np.concatenate(parts)


def region_structure_features(rgb_flat: np.ndarray, idx: np.ndarray, rg: RegionGeometry, scene: SceneGeometry,
                              shape: tuple[int, int], bins_flat: np.ndarray, *,
                              normal_histogram: str = "axis") -> np.ndarray:
    """The 128-d non-SIFT block of one region (flat pixel indices ``idx``; see the module table)."""
    out = np.zeros(N_STRUCTURE, np.float32)
    raw = rgb_flat[idx]
    colours = raw.astype(np.float32)
    n = max(len(idx), 1)
    levels = np.minimum(raw // 26, 9).astype(np.intp)          # 10 bins of 26 levels (uint8 in)
    hist = [np.bincount(levels[:, c], minlength=10) / n for c in range(3)]
    out[0:30] = np.concatenate(hist)
    out[30:33] = colours.mean(axis=0) / 255.0
    out[33:36] = colours.std(axis=0) / 255.0
    r0, c0, r1, c1 = rg.bbox2d
    out[36] = (r1 - r0 + 1) / shape[0]
    out[37] = (c1 - c0 + 1) / shape[1]
    rows, cols = np.divmod(idx, shape[1])
    if normal_histogram == "reference":
        nrm = scene.room_normals.reshape(-1, 3)[idx]
        pts = scene.room_points.reshape(-1, 3)[idx]
        ok = np.isfinite(nrm).all(axis=1) & np.isfinite(pts).all(axis=1)
        sign = viewer_facing(scene.normals.reshape(-1, 3)[idx][ok], scene.points.reshape(-1, 3)[idx][ok])
        out[41:119] = spherical_normal_pyramid(nrm[ok] * sign[:, None], pts[ok].astype(np.float64))
    else:
        out[41:119] = normal_pyramid(bins_flat[idx], rows, cols, rg.bbox2d)
    if not rg.has_depth:
        out[DEPTH_ENTRIES] = np.nan
        return out
    _extent_planarity_and_wall(out, rg, scene.points.reshape(-1, 3)[idx], scene)
    rel = scene.relative_depth.ravel()[idx]
    rel = rel[np.isfinite(rel)]
    if rel.size:
        out[124] = rel.mean()
        out[125] = rel.var()
    out[126] = rg.bottom
    out[127] = rg.top
    return out


def room_normal_bins(scene: SceneGeometry) -> np.ndarray:
    """Flat ``(H * W,)`` direction bins of the frame's room-frame normals (:func:`normal_bins`)."""
    return normal_bins(scene.room_normals.reshape(-1, 3))


def _pixel_blocks(rgb_flat: np.ndarray, labels_flat: np.ndarray, n: int, geos: list[RegionGeometry],
                  shape: tuple[int, int], bins_flat: np.ndarray, relative: np.ndarray,
                  spherical: np.ndarray | None = None) -> np.ndarray:
    """C1, C2, A2, A4 and N2 of every region at once (per-pixel ``bincount`` over the whole
    image instead of one gather per region); the same quantities as
    :func:`region_structure_features` (C2's standard deviation and N2's variance as
    ``E[x^2] - E[x]^2`` in float64, equal to the two-pass form to ~1e-6)."""
    out = np.zeros((n, N_STRUCTURE), np.float64)
    on = labels_flat > 0
    reg = labels_flat[on].astype(np.intp) - 1
    pix = np.flatnonzero(on)
    size = np.bincount(reg, minlength=n).astype(np.float64)
    count = np.maximum(size, 1.0)
    # C1, C2 from one 256-level histogram per region and channel: the 10-bin histogram groups
    # its levels, the sums of v and v^2 are exact integers (so equal to summing the pixels)
    if rgb_flat.dtype != np.uint8:
        raise ValueError(f"rgb must be uint8 (the Frame contract), not {rgb_flat.dtype}")
    raw = np.take(rgb_flat, pix, axis=0)
    key = (reg[:, None] * 768 + np.array([0, 256, 512])) + raw
    levels256 = np.bincount(key.ravel(), minlength=n * 768).reshape(n, 3, 256)
    group = np.minimum(np.arange(256) // 26, 9)
    value = np.arange(256, dtype=np.float64)
    for c in range(3):
        h = levels256[:, c]
        hist = np.add.reduceat(h, np.searchsorted(group, np.arange(10)), axis=1)
        out[:, 10 * c: 10 * c + 10] = hist / count[:, None]
        mean = (h @ value) / count
        second = (h @ (value * value)) / count
        out[:, 30 + c] = mean / 255.0
        out[:, 33 + c] = np.sqrt(np.maximum(second - mean * mean, 0.0)) / 255.0
    box = np.array([g.bbox2d for g in geos], dtype=np.int64).reshape(n, 4)     # r0, c0, r1, c1
    out[:, 36] = (box[:, 2] - box[:, 0] + 1) / shape[0]
    out[:, 37] = (box[:, 3] - box[:, 1] + 1) / shape[1]
    if spherical is not None:
        out[:, 41:119] = spherical
    else:
        # A4: the normal pyramid, cells of each region's own 2D box
        rows, cols = np.divmod(pix, shape[1])
        fr = (rows - box[reg, 0]) / np.maximum(box[reg, 2] - box[reg, 0] + 1, 1)
        fc = (cols - box[reg, 1]) / np.maximum(box[reg, 3] - box[reg, 1] + 1, 1)
        bins = bins_flat[pix]
        ok = bins >= 0
        offset = 41
        for ny, nx in PYRAMID:
            cell = np.minimum((fr * ny).astype(int), ny - 1) * nx + np.minimum((fc * nx).astype(int), nx - 1)
            width = ny * nx * 6
            hist = np.bincount(reg[ok] * width + cell[ok] * 6 + bins[ok], minlength=n * width).reshape(n, width)
            out[:, offset: offset + width] = hist / count[:, None]
            offset += width
    # N2: relative depth over the pixels that have it
    rel = relative[pix]
    fin = np.isfinite(rel)
    k = np.bincount(reg[fin], minlength=n).astype(np.float64)
    mean = np.bincount(reg[fin], weights=rel[fin], minlength=n) / np.maximum(k, 1)
    second = np.bincount(reg[fin], weights=rel[fin] ** 2, minlength=n) / np.maximum(k, 1)
    out[:, 124] = np.where(k > 0, mean, 0.0)
    out[:, 125] = np.where(k > 0, np.maximum(second - mean * mean, 0.0), 0.0)
    return out


def _depth_block(out: np.ndarray, idx: np.ndarray, rg: RegionGeometry, scene: SceneGeometry,
                 flat_points: np.ndarray, points: np.ndarray | None = None) -> None:
    """A3, A5, N1 and N3 of one region into its row ``out`` (NaN without depth); ``points``: the
    region's rows of ``flat_points`` (``idx``), when already gathered."""
    if not rg.has_depth:
        out[DEPTH_ENTRIES] = np.nan
        return
    _extent_planarity_and_wall(out, rg, np.take(flat_points, idx, axis=0) if points is None else points, scene)
    out[126] = rg.bottom
    out[127] = rg.top


def structure_features(rgb: np.ndarray, regions: np.ndarray, scene: SceneGeometry, *,
                       geometry: tuple[list[RegionGeometry], list[np.ndarray]] | None = None,
                       bins_flat: np.ndarray | None = None, normal_histogram: str = "axis") -> np.ndarray:
    """``(R, 128)`` non-SIFT Table 7.2 features of regions ``1..R`` of ``regions`` (0 = none).

    ``normal_histogram`` picks A4's form (module table): ``"axis"`` or ``"reference"`` (the
    ECCV'12 code's 2 levels x 5 inclination x 8 azimuth bins).

    The per-pixel blocks (C1, C2, A2, A4, N2) are computed for all regions at once
    (:func:`_pixel_blocks`), the depth blocks region by region; the result equals stacking
    :func:`region_structure_features` (the per-region definition) to float32 precision.
    ``geometry`` (``scene.regions(regions)``) and ``bins_flat`` (:func:`room_normal_bins`) may be
    passed when the caller has computed them already.
    """
    geos, index = geometry if geometry is not None else scene.regions(regions)
    if not geos:
        return np.zeros((0, N_STRUCTURE), np.float32)
    bins_flat = room_normal_bins(scene) if bins_flat is None else bins_flat
    n = len(geos)
    if normal_histogram not in ("axis", "reference"):
        raise ValueError(f"normal_histogram must be 'axis' or 'reference', not {normal_histogram!r}")
    spherical = None
    if normal_histogram == "reference":
        sign = viewer_facing(scene.normals.reshape(-1, 3), scene.points.reshape(-1, 3))
        spherical = spherical_pyramid_blocks(regions.ravel(), n, scene.room_normals.reshape(-1, 3),
                                             scene.room_points.reshape(-1, 3), sign, index=index)
    out = _pixel_blocks(rgb.reshape(-1, 3), regions.ravel(), n, geos, regions.shape, bins_flat,
                        scene.relative_depth.ravel(), spherical)
    flat_points = scene.points.reshape(-1, 3)
    # every region's camera points in one gather (the same rows, sliced per region)
    bounds = np.cumsum([0] + [len(idx) for idx in index])
    gathered = np.take(flat_points, np.concatenate(index), axis=0)
    for r, (idx, g) in enumerate(zip(index, geos)):
        _depth_block(out[r], idx, g, scene, flat_points, gathered[bounds[r]:bounds[r + 1]])
        if g.n_pixels == 0:
            out[r, 30:36] = np.nan             # as the per-region form: no pixels, no colour statistics
    return out.astype(np.float32)


def sift_bag(book: SiftCodebook, owner: np.ndarray, descriptors: np.ndarray, n_regions: int) -> np.ndarray:
    """``(R, K)`` Table 7.2 A1: the region-pooled sparse codes of its dense SIFT (``book.pool``)."""
    return book.pool(owner, descriptors, n_regions)


def structure_class_features(structure: np.ndarray, bag: np.ndarray) -> np.ndarray:
    """The full Table 7.2 feature ``(R, 128 + K)``: the non-SIFT block followed by the SIFT bag."""
    return np.hstack([structure, bag])


def _extent_planarity_and_wall(out: np.ndarray, rg, pts: np.ndarray, scene) -> None:
    """Entries 38-40 (3D extent), 119-121 (plane-fit residual mean / median / 98th percentile,
    on at most 3,000 of the region's points, seeded by its id) and 122-123 (distance to the
    nearest wall, absolute and relative to the room) of a region's feature row, in place."""
    ext = rg.box_max - rg.box_min
    out[38:40] = sorted(ext[:2], reverse=True)
    out[40] = ext[2]
    pts = pts[np.isfinite(pts[:, 0] + pts[:, 1] + pts[:, 2])]
    if len(pts) >= 3:
        sample = pts if len(pts) <= 3000 else pts[np.random.default_rng(rg.region).choice(len(pts), 3000,
                                                                                         replace=False)]
        _, _, res = fit_plane(sample.astype(np.float64))
        res = np.abs(res)
        ranked = np.sort(res)        # one sort for the median and the 98th percentile (= numpy's)
        out[119:122] = (res.mean(), sorted_median(ranked), sorted_percentiles(ranked, [98.0])[0])
    wall = float(scene.wall_distance(rg.centroid[None, :])[0])
    if not np.isfinite(wall):
        wall = scene.room_size  # no wall found: as far as the room is wide
    out[122] = wall
    out[123] = wall / max(scene.room_size, 1e-3)
