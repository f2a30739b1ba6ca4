"""numba kernels of the geometry room (imported on first use; compiled code cached on disk).

The same arithmetic as the NumPy form each replaces, in the same order and floating-point types
(no fast-math): equal bit for bit (tested against the NumPy forms, which stay as the reference
and the fallback).

- :func:`inside_counts`: the half-plane test of
  :func:`nyud.baselines.geometry.regions3d.fractions_inside`.
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, nogil=True, boundscheck=False)
def inside_counts(xs, ys, owner, n_samples, hull, eps):  # pragma: no cover - compiled
    """Per sample set, how many of its points lie inside (or on) the convex ``hull`` ``(K, 2)``:
    every cross product ``(y - a_y) e_x - (x - a_x) e_y`` with the edges ``e = a_next - a`` is
    ``>= -eps``, or every one ``<= eps`` (float32, the NumPy form's arithmetic)."""
    out = np.zeros(n_samples, np.int64)
    kk = hull.shape[0]
    for q in range(xs.size):
        x = xs[q]
        y = ys[q]
        pos = True
        neg = True
        for e in range(kk):
            ax = hull[e, 0]
            ay = hull[e, 1]
            nxt = e + 1 if e + 1 < kk else 0
            ex = hull[nxt, 0] - ax
            ey = hull[nxt, 1] - ay
            cross = (y - ay) * ex - (x - ax) * ey
            if not (cross >= -eps):
                pos = False
            if not (cross <= eps):
                neg = False
            if not pos and not neg:
                break
        if pos or neg:
            out[owner[q]] += 1
    return out


@numba.njit(cache=True, nogil=True, boundscheck=False)
def region_sums(pts, ok, bounds):  # pragma: no cover - compiled
    """Per region ``r`` (rows ``bounds[r]:bounds[r+1]`` of ``pts`` ``(N, 3)`` float32) the sum of
    its rows with ``ok``, accumulated in float32 in row order: ``pts[ok].sum(axis=0)`` as NumPy's
    reduction along the rows does it (``np.mean``'s numerator)."""
    n = bounds.size - 1
    out = np.zeros((n, 3), np.float32)
    for r in range(n):
        s0 = np.float32(0.0)
        s1 = np.float32(0.0)
        s2 = np.float32(0.0)
        first = True
        for q in range(bounds[r], bounds[r + 1]):
            if ok[q]:
                if first:
                    s0 = pts[q, 0]
                    s1 = pts[q, 1]
                    s2 = pts[q, 2]
                    first = False
                else:
                    s0 = s0 + pts[q, 0]
                    s1 = s1 + pts[q, 1]
                    s2 = s2 + pts[q, 2]
        out[r, 0] = s0
        out[r, 1] = s1
        out[r, 2] = s2
    return out
