"""Surface normals of an organised point image, vectorised with OpenCV box filters.

The normal at a pixel is the cross product of the point image's horizontal and vertical
derivatives after NaN-aware box smoothing (a ``window`` x ``window`` mean over valid points)::

    n = normalise( dP/du x dP/dv ),   oriented towards the camera (n . P < 0)

This is the "integral image" normal estimate (Holzer et al. 2012) that the NYU pipeline's
surface-normal images (thesis Figure 7.1) approximate; it runs in tens of milliseconds on a
640x480 frame, where a per-pixel PCA would take seconds.
"""

from __future__ import annotations

import cv2
import numpy as np


def _nan_box_mean(image: np.ndarray, valid: np.ndarray, window: int) -> np.ndarray:
    """Mean over each ``window`` x ``window`` neighbourhood of the valid pixels only."""
    weight = cv2.boxFilter(valid.astype(np.float32), -1, (window, window), normalize=False,
                           borderType=cv2.BORDER_REPLICATE)
    filled = np.where(valid[..., None], image, 0.0).astype(np.float32)
    total = cv2.boxFilter(filled, -1, (window, window), normalize=False, borderType=cv2.BORDER_REPLICATE)
    with np.errstate(invalid="ignore", divide="ignore"):
        return total / weight[..., None]


def estimate_normals(points: np.ndarray, window: int = 9) -> np.ndarray:
    """Unit surface normals ``(H, W, 3)`` float32 of a point image; NaN where undefined.

    Parameters
    ----------
    points
        ``(H, W, 3)`` camera-frame points, NaN where depth is missing.
    window
        Side of the smoothing window in pixels (odd). Larger windows give smoother normals
        and blur creases.
    """
    valid = np.isfinite(points[..., 2])
    smooth = _nan_box_mean(points, valid, window)
    # central differences over half a window: a longer baseline than neighbouring pixels,
    # so sensor quantisation does not dominate the direction
    step = max(1, window // 2)
    # edge padding makes the differences one-sided at the image border
    padded = np.pad(smooth, ((step, step), (step, step), (0, 0)), mode="edge")
    du = padded[step:-step, 2 * step:] - padded[step:-step, :-2 * step]
    dv = padded[2 * step:, step:-step] - padded[:-2 * step, step:-step]
    normal = np.cross(du, dv)
    norm = np.linalg.norm(normal, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        normal = normal / norm
    # orient towards the camera: the viewing ray is P itself
    flip = np.einsum("hwc,hwc->hw", normal, np.nan_to_num(points)) > 0
    normal[flip] *= -1
    normal[~valid] = np.nan
    normal[~np.isfinite(norm[..., 0]) | (norm[..., 0] == 0)] = np.nan
    return normal.astype(np.float32)


_PAIRS = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))


def smallest_eigenpair(xx, xy, xz, yy, yz, zz) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Smallest two eigenvalues and the smallest eigenvalue's unit eigenvector of symmetric 3x3
    matrices given by their six entries (arrays of one shape), in closed form.

    Eigenvalues by the trigonometric solution of the characteristic cubic (Smith, CACM 1961):
    with ``q = tr/3``, ``p = sqrt(|A - qI|_F^2 / 6)`` and ``r = det((A - qI)/p) / 2``,
    ``l = q + 2p cos(acos(r)/3 + 2 pi k / 3)``. The eigenvector is the largest cross product of
    two rows of ``A - l_min I``. Vectorised, it is ~20x faster than batched ``eigh``.
    """
    q = (xx + yy + zz) / 3.0
    a, d, f = xx - q, yy - q, zz - q
    off = xy * xy + xz * xz + yz * yz
    p = np.sqrt((a * a + d * d + f * f + 2.0 * off) / 6.0)
    safe = np.where(p > 0, p, 1.0)
    det = (a * (d * f - yz * yz) - xy * (xy * f - yz * xz) + xz * (xy * yz - d * xz)) / safe ** 3
    phi = np.arccos(np.clip(det / 2.0, -1.0, 1.0)) / 3.0
    lam_max = q + 2.0 * p * np.cos(phi)
    lam_min = q + 2.0 * p * np.cos(phi + 2.0 * np.pi / 3.0)
    lam_mid = 3.0 * q - lam_max - lam_min
    # rows of A - l_min I; their pairwise cross products written out (np.cross's formulas,
    # without stacking the rows)
    ax, by, cz = xx - lam_min, yy - lam_min, zz - lam_min
    best_vec, best_sq = None, None
    for (a0, a1, a2), (b0, b1, b2) in (((ax, xy, xz), (xy, by, yz)), ((ax, xy, xz), (xz, yz, cz)),
                                       ((xy, by, yz), (xz, yz, cz))):
        v = (a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0)
        sq = v[0] * v[0] + v[1] * v[1] + v[2] * v[2]
        if best_vec is None:
            best_vec, best_sq = list(v), sq
        else:
            better = sq > best_sq  # the first largest wins, as argmax
            for k in range(3):
                np.copyto(best_vec[k], v[k], where=better)
            np.copyto(best_sq, sq, where=better)
    length = np.sqrt(best_sq)
    with np.errstate(invalid="ignore", divide="ignore"):
        vec = np.stack(best_vec, axis=-1) / length[..., None]
    vec[~(length > 0)] = np.nan
    return lam_min, lam_mid, vec


#: the ECCV'12 code's plane-fitting parameters (``Params.m``: ``params.planes.blockWidths`` and
#: ``params.planes.relDepthThresh``; Silberman et al.'s release, public copy nazikus/nyu-seg)
REFERENCE_BLOCK_WIDTHS = (1, 3, 6, 9)
REFERENCE_REL_DEPTH_THRESH = 0.05


def local_plane_normals(points: np.ndarray, block_widths: tuple[int, ...] = REFERENCE_BLOCK_WIDTHS,
                        rel_depth_thresh: float = REFERENCE_REL_DEPTH_THRESH
                        ) -> tuple[np.ndarray, np.ndarray]:
    """Per-pixel local plane normals as the ECCV'12 code computes them, and their confidence.

    The neighbours of pixel ``(u, v)`` are the pixels ``(u + a, v + b)`` with ``a, b`` in
    ``{-w_k, ..., -w_1, 0, w_1, ..., w_k}`` (``block_widths`` ``w``; the reference's
    ``[1 3 6 9]`` gives a sparse 9 x 9 stencil spanning 19 x 19 pixels) whose depth differs from
    the pixel's by less than ``rel_depth_thresh`` times the pixel's depth, so a window never
    straddles a depth discontinuity. With at least 3 such points the normal is the direction of
    least variance of those points (their plane fit), and the confidence is
    ``1 - sqrt(l_0 / l_1)`` of the two smallest eigenvalues (thesis Figure 7.1; reference
    ``surfaces/compute_local_planes.m``, which reads the same two parameters). The reference
    fits homogeneous points ``[x y z 1]``; this fits the centred points (the geometric plane
    fit), which differs only in conditioning.

    Returns ``(H, W, 3)`` float32 unit normals oriented towards the camera (NaN where fewer
    than 3 neighbours pass) and ``(H, W)`` float32 confidences in ``[0, 1]`` (0 there).
    """
    h, w = points.shape[:2]
    z = points[..., 2]
    valid = np.isfinite(z)
    offsets = sorted({0, *block_widths, *(-b for b in block_widths)})
    pad = max(abs(o) for o in offsets)
    # missing points sit far away (finite, so masked differences stay finite) and never pass
    far = np.float32(1e6)
    centre = np.ascontiguousarray(np.moveaxis(np.where(valid[..., None], points, far), -1, 0),
                                  dtype=np.float32)
    p = np.pad(centre, ((0, 0), (pad, pad), (pad, pad)), constant_values=far)
    limit = np.where(valid, z * rel_depth_thresh, -1.0).astype(np.float32)
    normal = np.empty((h, w, 3), np.float32)
    conf = np.empty((h, w), np.float32)
    # strips of rows, so the ten moment planes and the work planes of a strip stay in cache over
    # all stencil offsets (the same arithmetic per pixel as one full-frame pass: equal results)
    for r0 in range(0, h, _STRIP_ROWS):
        r1 = min(h, r0 + _STRIP_ROWS)
        n_s, c_s = _stencil_fit(p, centre[:, r0:r1], limit[r0:r1], points[r0:r1], valid[r0:r1],
                                offsets, pad, r0)
        normal[r0:r1] = n_s
        conf[r0:r1] = c_s
    return normal, conf


#: rows per strip of :func:`local_plane_normals` (~1 MB of work planes at 640 columns)
_STRIP_ROWS = 24
#: the moment pairs as index arrays (one batched product per offset)
_PAIR_A = np.array([a for a, _ in _PAIRS])
_PAIR_B = np.array([b for _, b in _PAIRS])


def _stencil_fit(p, centre, limit, points, valid, offsets, pad, r0):
    """Normals and confidences of one strip of rows (``r0`` is its first row in the frame)."""
    _, h, w = centre.shape
    # moments of the neighbours relative to the centre point (small numbers: float32 is exact
    # enough): count, sum d, sum d d^T (xx, xy, xz, yy, yz, zz)
    acc = np.zeros((10, h, w), np.float32)
    d = np.empty((3, h, w), np.float32)
    prod = np.empty((6, h, w), np.float32)
    absz = np.empty((h, w), np.float32)
    ok = np.empty((h, w), bool)
    with np.errstate(invalid="ignore"):
        for dv in offsets:
            for du in offsets:
                np.subtract(p[:, pad + r0 + dv: pad + r0 + dv + h, pad + du: pad + du + w], centre, out=d)
                np.less(np.abs(d[2], out=absz), limit, out=ok)
                np.multiply(d, ok, out=d)
                np.add(acc[0], ok, out=acc[0])
                np.add(acc[1:4], d, out=acc[1:4])
                np.multiply(d[_PAIR_A], d[_PAIR_B], out=prod)
                np.add(acc[4:], prod, out=acc[4:])
    count = acc[0]
    enough = count >= 3
    n = np.maximum(count, 1)
    mean = acc[1:4] / n
    cov = [acc[4 + k].astype(np.float64) / n - mean[a] * mean[b] for k, (a, b) in enumerate(_PAIRS)]
    lam0, lam1, normal = smallest_eigenpair(*cov)
    flip = np.einsum("hwc,hwc->hw", normal, np.nan_to_num(points)) > 0
    normal[flip] *= -1
    with np.errstate(invalid="ignore", divide="ignore"):
        conf = 1.0 - np.sqrt(np.clip(lam0, 0, None) / np.maximum(lam1, 1e-300))
    conf = np.clip(np.nan_to_num(conf), 0.0, 1.0)
    bad = ~enough | ~valid
    normal[bad] = np.nan
    conf[bad] = 0.0
    return normal.astype(np.float32), conf.astype(np.float32)
