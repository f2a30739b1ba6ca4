"""Multi-scale cross-bilateral depth filling, as the NYU toolbox's ``cbf.cpp`` does it.

Thesis section 3.2.4: "we filtered each image using the cross-bilateral filter of Paris [...].
Using the RGB image intensities, it guides the diffusion of the observed depth values into the
missing shadow regions, respecting the edges in intensity." The toolbox's
``fill_depth_cross_bf.m`` + ``cbf.cpp`` (nyu-formats.md section 7) do this on a 3-level
pyramid:

1. Scale ``s`` has size ``floor(H / 2^s) x floor(W / 2^s)`` and samples depth, intensity and the
   missing mask of the full image at ``(int(y / h_s * H), int(x / w_s * W))`` (float32
   arithmetic, nearest).
2. From the coarsest scale to the finest, only *missing* pixels are filtered, over an 11 x 11
   window (``FILTER_RAD = 5``) clipped at the image border. A neighbour is used if it was
   measured or has been filled (at a coarser scale, inherited by upsampling; pixels filled in
   the current pass are not used in the same pass). With spatial weight
   ``w_s = exp(-(dx^2 + dy^2) / (2 sigma_s^2))`` (normalised over the full window) and range
   weight ``w_r = exp(-(I_q - I_p)^2 / (2 sigma_r^2))`` on the [0, 1] intensity::

       result_p = sum(w_s w_r d_q) / sum(w_s w_r)          (left unfilled if the sum is 0)

3. After a scale, every missing pixel of the next finer scale takes (nearest upsampling,
   ``int(y * h_src / h_dst)``) the coarse pixel's depth - its filtered result if it was
   missing there - and its "filled" flag.
4. Missing pixels of the finest scale get their result, the others keep their input.

Quirk kept: ``cbf.cpp`` walks windows with column-major linear offsets and only rejects a
neighbour whose row or column is more than 5 away, so on scales less than 11 pixels high a
window can wrap into the neighbouring column. :func:`cross_bilateral_fill` reproduces that
exactly (it only matters for images under 44 pixels high at 3 scales).

Computation: per scale, the missing pixels are processed together; for each of the 11 window
rows the 11 neighbours of every missing pixel are fetched as one contiguous block, so the work
is ``O(#missing * 121)`` array operations in float32, like the C++ code.
"""

from __future__ import annotations

import numpy as np
from numpy.lib.stride_tricks import as_strided

from nyud.errors import ValidationError

#: window radius of ``cbf.cpp``
FILTER_RAD = 5
#: intensity given to unusable neighbours: its range weight underflows to exactly 0
_UNUSABLE = np.float32(1.0e4)


def pyramid_sizes(height: int, width: int, num_scales: int) -> list[tuple[int, int]]:
    """``calc_pyr_sizes``: ``(int(H / 2^s), int(W / 2^s))`` for ``s = 0 .. num_scales-1``."""
    return [(int(height / 2.0 ** s), int(width / 2.0 ** s)) for s in range(num_scales)]


def _sample_indices(n_dst: int, n_src: int) -> np.ndarray:
    """``static_cast<int>(((float) i / n_dst) * n_src)`` in float32, as ``cbf.cpp`` does."""
    i = np.arange(n_dst, dtype=np.float32)
    return ((i / np.float32(n_dst)) * np.float32(n_src)).astype(np.intp)


def _upsample_indices(n_dst: int, n_src: int) -> np.ndarray:
    """``upsample_cpu``: ``static_cast<int>((float) i * n_src / n_dst)`` in float32."""
    i = np.arange(n_dst, dtype=np.float32)
    return ((i * np.float32(n_src)) / np.float32(n_dst)).astype(np.intp)


def spatial_kernel(sigma_s: float) -> np.ndarray:
    """``create_spatial_gaussian``: ``(11, 11)`` float32, normalised to sum 1."""
    offsets = np.arange(-FILTER_RAD, FILTER_RAD + 1)
    yy, xx = np.meshgrid(offsets, offsets, indexing="ij")
    sigma = np.float32(sigma_s)
    kernel = np.exp(-(xx * xx + yy * yy).astype(np.float32) / (np.float32(2) * sigma * sigma))
    return (kernel / kernel.sum(dtype=np.float32)).astype(np.float32)


def _filter_scale_fast(depth, intensity, missing, valid, sigma_s, sigma_r):
    """One filtering pass (images at least 11 pixels high: plain clipping at the borders)."""
    height, width = depth.shape
    rad = FILTER_RAD
    usable = ~missing | valid  # valid_in: the copy taken before the pass
    inten = np.full((height + 2 * rad, width + 2 * rad + 2 * rad), _UNUSABLE, dtype=np.float32)
    dep = np.zeros(inten.shape, dtype=np.float32)
    # extra right padding keeps every 11-wide block inside the padded row-major buffer
    inten[rad:rad + height, 2 * rad:2 * rad + width] = np.where(usable, intensity, _UNUSABLE)
    dep[rad:rad + height, 2 * rad:2 * rad + width] = depth
    stride_row = inten.shape[1]
    ys, xs = np.nonzero(missing)
    centre = (ys + rad) * stride_row + (xs + 2 * rad)
    flat_i, flat_d = inten.ravel(), dep.ravel()
    n = flat_i.size - 2 * rad
    block_i = as_strided(flat_i, shape=(n, 2 * rad + 1), strides=(4, 4), writeable=False)
    block_d = as_strided(flat_d, shape=(n, 2 * rad + 1), strides=(4, 4), writeable=False)
    centre_i = intensity[ys, xs].astype(np.float32)[:, None]
    kernel = spatial_kernel(sigma_s)
    scale = np.float32(-1.0) / (np.float32(2) * np.float32(sigma_r) * np.float32(sigma_r))
    num = np.zeros((ys.size, 2 * rad + 1), dtype=np.float32)
    den = np.zeros_like(num)
    for row, dy in enumerate(range(-rad, rad + 1)):
        start = centre + dy * stride_row - rad
        diff = block_i[start] - centre_i
        np.multiply(diff, diff, out=diff)
        diff *= scale
        range_w = np.exp(diff, out=diff)
        range_w *= kernel[row]  # w_s * w_r
        den += range_w
        range_w *= block_d[start]
        num += range_w
    weight = den.sum(axis=1)
    value = num.sum(axis=1)
    filled = weight > 0
    result = np.zeros(depth.shape, dtype=np.float32)
    result[ys[filled], xs[filled]] = value[filled] / weight[filled]
    new_valid = valid.copy()
    new_valid[ys[filled], xs[filled]] = True
    return result, new_valid


def _filter_scale_exact(depth, intensity, missing, valid, sigma_s, sigma_r):
    """One filtering pass with ``cbf.cpp``'s column-major window walk (any image size)."""
    height, width = depth.shape
    n = height * width
    rad = FILTER_RAD
    # column-major flat arrays, as in the MEX code
    d = depth.T.ravel()
    inten = intensity.T.ravel().astype(np.float32)
    miss = missing.T.ravel()
    usable = ~miss | valid.T.ravel()
    pix = np.flatnonzero(miss)
    p_y, p_x = pix % height, pix // height
    kernel = spatial_kernel(sigma_s)
    two_sr2 = np.float32(2) * np.float32(sigma_r) * np.float32(sigma_r)
    num = np.zeros(pix.size, dtype=np.float32)
    den = np.zeros(pix.size, dtype=np.float32)
    for row, dy in enumerate(range(-rad, rad + 1)):
        for col, dx in enumerate(range(-rad, rad + 1)):
            q = pix + dy + height * dx
            ok = (q >= 0) & (q < n)
            qc = np.where(ok, q, 0)
            ok &= (np.abs(p_y - qc % height) <= rad) & (np.abs(p_x - qc // height) <= rad) & usable[qc]
            diff = inten[qc] - inten[pix]
            range_w = np.exp(-(diff * diff) / two_sr2).astype(np.float32)
            w = np.where(ok, kernel[row, col] * range_w, np.float32(0))
            den += w
            num += np.where(ok, d[qc] * kernel[row, col] * range_w, np.float32(0))
    filled = den > 0
    result = np.zeros(n, dtype=np.float32)
    result[pix[filled]] = num[filled] / den[filled]
    new_valid = valid.T.ravel().copy()
    new_valid[pix[filled]] = True
    return result.reshape(width, height).T, new_valid.reshape(width, height).T


def cross_bilateral_fill(depth01: np.ndarray, intensity01: np.ndarray, missing: np.ndarray,
                         space_sigmas=(12.0, 5.0, 8.0), range_sigmas=(0.2, 0.08, 0.02)
                         ) -> tuple[np.ndarray, np.ndarray]:
    """The multi-scale filter of ``cbf.cpp`` on [0, 1] arrays.

    Parameters
    ----------
    depth01, intensity01
        ``(H, W)`` float32 depth and intensity in [0, 1] (the toolbox passes ``uint8 / 255``).
    missing
        ``(H, W)`` bool, the pixels to fill.
    space_sigmas, range_sigmas
        One per scale, finest first (the toolbox's defaults; number of scales = their length).

    Returns
    -------
    filled
        ``(H, W)`` float32: the input where not missing, the filter result where missing
        (0 where nothing could be filled, as ``cbf.cpp`` leaves it).
    unfilled
        ``(H, W)`` bool, missing pixels the filter could not reach.
    """
    if len(space_sigmas) != len(range_sigmas) or not space_sigmas:
        raise ValidationError("need one space and one range sigma per scale", field="sigmas",
                              expected="equal non-zero lengths", got=(len(space_sigmas), len(range_sigmas)))
    height, width = depth01.shape
    sizes = pyramid_sizes(height, width, len(space_sigmas))
    if min(min(s) for s in sizes) < 1:
        raise ValidationError("image too small for this many scales", field="depth",
                              expected=f">= {2 ** (len(sizes) - 1)} pixels per side", got=(height, width))
    depth01 = np.asarray(depth01, dtype=np.float32)
    intensity01 = np.asarray(intensity01, dtype=np.float32)
    missing = np.asarray(missing, dtype=bool)
    pyramid = [[depth01, intensity01, missing]]  # scale 0 is the image itself, not resampled
    for h, w in sizes[1:]:
        rows, cols = _sample_indices(h, height), _sample_indices(w, width)
        pyramid.append([depth01[np.ix_(rows, cols)], intensity01[np.ix_(rows, cols)],
                        missing[np.ix_(rows, cols)]])
    result = valid = None
    for scale in range(len(sizes) - 1, -1, -1):
        depth_s, inten_s, miss_s = pyramid[scale]
        if scale == len(sizes) - 1:
            valid = ~miss_s
        step = _filter_scale_fast if depth_s.shape[0] >= 2 * FILTER_RAD + 1 else _filter_scale_exact
        result, valid = step(depth_s, inten_s, miss_s, valid, space_sigmas[scale], range_sigmas[scale])
        if scale == 0:
            break
        # upsample into the next finer scale's missing pixels
        h_dst, w_dst = sizes[scale - 1]
        rows, cols = _upsample_indices(h_dst, sizes[scale][0]), _upsample_indices(w_dst, sizes[scale][1])
        coarse = np.where(miss_s, result, depth_s)[np.ix_(rows, cols)]
        coarse_valid = valid[np.ix_(rows, cols)]
        finer = pyramid[scale - 1]
        finer[0] = np.where(finer[2], coarse, finer[0])
        valid = np.where(finer[2], coarse_valid, ~finer[2])
    filled = np.where(missing, result, depth01)
    unfilled = missing & ~valid
    return filled.astype(np.float32), unfilled
