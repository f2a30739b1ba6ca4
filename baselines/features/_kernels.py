"""numba kernels of the support features (imported on first use; compiled code cached on disk).

Each kernel is the same arithmetic as the NumPy form it replaces, in the same order and the same
floating-point types (no fast-math, so no reassociation or fused multiply-add): the results are
equal bit for bit (tested against the NumPy forms, which stay as the reference and the
fallback). What the kernels save is NumPy's passes over whole-frame temporaries: one loop over
the pixels or descriptors instead of tens of array operations.

- :func:`spherical_pixels`, :func:`spherical_cells`: the per-pixel part of
  :func:`nyud.baselines.features.regions.spherical_pyramid_blocks` (bins, moments, cell counts);
- :func:`omp_pick`: one greedy pick of :meth:`nyud.baselines.features.sift.SiftCodebook.encode_sparse`
  (residual correlations and their argmax, fused);
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, nogil=True, boundscheck=False)
def spherical_pixels(pix, bounds, nrm, pts, sign, edges, margin):  # pragma: no cover - compiled
    """Per pixel of the region-sorted ``pix`` (region ``r`` = ``pix[bounds[r]:bounds[r+1]]``):
    drop non-finite normals/points, bin the viewer-facing normal (inclination: edges above
    ``z``; azimuth: octant), flag pixels within ``margin`` of a bin edge (binned by the angle
    formula by the caller), and the per-region sums of the centred horizontal moments.

    Returns compact ``(kept pixel, region, ib, ab, fix_incl, fix_azim, pz, dx, dy)`` and per
    region ``(count, sxx, syy, sxy)``."""
    n = bounds.size - 1
    m = pix.size
    keep = np.empty(m, np.int64)
    reg = np.empty(m, np.int64)
    ib = np.empty(m, np.int64)
    ab = np.empty(m, np.int64)
    fix_i = np.zeros(m, np.bool_)
    fix_a = np.zeros(m, np.bool_)
    pz = np.empty(m, np.float64)
    dx = np.empty(m, np.float64)
    dy = np.empty(m, np.float64)
    count = np.zeros(n, np.int64)
    sxx = np.zeros(n, np.float64)
    syy = np.zeros(n, np.float64)
    sxy = np.zeros(n, np.float64)
    k = 0
    for r in range(n):
        first = k
        sx = 0.0
        sy = 0.0
        for q in range(bounds[r], bounds[r + 1]):
            p = pix[q]
            nz = nrm[p, 2]
            x0 = pts[p, 0]
            y0 = pts[p, 1]
            z0 = pts[p, 2]
            if not (np.isfinite(nz) and np.isfinite(z0) and np.isfinite(x0 + y0)):
                continue
            s = sign[p]
            x = np.float64(nrm[p, 0]) * s
            y = np.float64(nrm[p, 1]) * s
            z = np.float64(nz) * s
            if z < -1.0:
                z = -1.0
            if z > 1.0:
                z = 1.0
            b = 0
            near = False
            for e in edges:
                if z < e:
                    b += 1
                if abs(z - e) < margin:
                    near = True
            ib[k] = b
            fix_i[k] = near
            ax = abs(x)
            ay = abs(y)
            below = y < 0
            odd = (x < 0) != below
            a = 4 * below + 2 * odd + ((ay > ax) != odd)
            ab[k] = a
            rr = (ax + ay) * margin
            fix_a[k] = (ax <= rr) or (ay <= rr) or (abs(ax - ay) <= rr)
            keep[k] = p
            reg[k] = r
            px = np.float64(x0)
            py = np.float64(y0)
            pz[k] = np.float64(z0)
            dx[k] = px
            dy[k] = py
            sx += px
            sy += py
            k += 1
        c = k - first
        count[r] = c
        safe = max(np.float64(c), 1.0)
        mx = sx / safe
        my = sy / safe
        a_xx = 0.0
        a_yy = 0.0
        a_xy = 0.0
        for q in range(first, k):
            ddx = dx[q] - mx
            ddy = dy[q] - my
            dx[q] = ddx
            dy[q] = ddy
            a_xx += ddx * ddx
            a_yy += ddy * ddy
            a_xy += ddx * ddy
        sxx[r] = a_xx
        syy[r] = a_yy
        sxy[r] = a_xy
    return (keep[:k], reg[:k], ib[:k], ab[:k], fix_i[:k], fix_a[:k], pz[:k], dx[:k], dy[:k],
            count, sxx, syy, sxy)


@numba.njit(cache=True, nogil=True, boundscheck=False)
def spherical_cells(reg, count, pz, dx, dy, cos_t, sin_t, ib, ab, finest, n_incl, n_azim):  # pragma: no cover
    """Each pixel's position along its region's principal axis ``dx cos + dy sin``, its cell
    (``finest`` equal parts of the region's height and length ranges) and the joint counts
    ``(n, finest, finest)``, ``(..., n_incl)``, ``(..., n_azim)`` of
    :func:`~nyud.baselines.features.regions.spherical_pyramid_blocks`."""
    n = count.size
    m = reg.size
    along = np.empty(m, np.float64)
    lo_z = np.zeros(n)
    hi_z = np.zeros(n)
    lo_a = np.zeros(n)
    hi_a = np.zeros(n)
    start = 0
    for r in range(n):
        c = cos_t[r]
        s = sin_t[r]
        for q in range(start, start + count[r]):
            v = dx[q] * c + dy[q] * s
            along[q] = v
            z = pz[q]
            if q == start:
                lo_z[r] = z
                hi_z[r] = z
                lo_a[r] = v
                hi_a[r] = v
            else:
                lo_z[r] = min(lo_z[r], z)
                hi_z[r] = max(hi_z[r], z)
                lo_a[r] = min(lo_a[r], v)
                hi_a[r] = max(hi_a[r], v)
        start += count[r]
    size = np.zeros((n, finest, finest), np.int64)
    inc = np.zeros((n, finest, finest, n_incl), np.int64)
    azi = np.zeros((n, finest, finest, n_azim), np.int64)
    for q in range(m):
        r = reg[q]
        bz = 0
        ba = 0
        if finest > 1:
            span = hi_z[r] - lo_z[r]
            scale = finest / span if span > 0 else 0.0
            bz = min(np.int64((pz[q] - lo_z[r]) * scale), finest - 1)
            span = hi_a[r] - lo_a[r]
            scale = finest / span if span > 0 else 0.0
            ba = min(np.int64((along[q] - lo_a[r]) * scale), finest - 1)
        size[r, bz, ba] += 1
        inc[r, bz, ba, ib[q]] += 1
        azi[r, bz, ba, ab[q]] += 1
    return size, inc, azi


@numba.njit(cache=True, nogil=True, boundscheck=False)
def omp_pick(b, gram32, picked, coef32, k):  # pragma: no cover - compiled
    """Pick ``k`` of OMP for every row: the argmax (NumPy's rule: first maximum, first NaN) of
    ``|b - sum_s coef32[:, s] gram32[picked[:, s]]|`` (float32, accumulated in pick order) over
    the atoms not yet picked (``picked[:, :k]``, scored -1), written to ``picked[:, k]``."""
    n, size = b.shape
    row = np.empty(size, np.float32)
    for i in range(n):
        g = gram32[picked[i, 0]]
        c = coef32[i, 0]
        for j in range(size):
            row[j] = g[j] * c
        for s in range(1, k):
            g = gram32[picked[i, s]]
            c = coef32[i, s]
            for j in range(size):
                row[j] = row[j] + g[j] * c
        bi = b[i]
        for j in range(size):
            row[j] = abs(bi[j] - row[j])
        for s in range(k):
            row[picked[i, s]] = -1.0
        best = 0
        top = row[0]
        nan = top != top
        if not nan:
            for j in range(1, size):
                v = row[j]
                if v > top:
                    top = v
                    best = j
                elif v != v:
                    best = j
                    break
        picked[i, k] = best
    return picked
