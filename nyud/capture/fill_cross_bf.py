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


# -- default mode: the refined filter ---------------------------------------------------------------
#: parameters of the refined filter (``mode="default"``), chosen on tuning frames that are not
#: the benchmark's (docs/registration-and-filling.md, "How the default parameters were chosen")
REFINED_SPACE_SIGMAS = (6.0, 5.0, 5.0, 5.0, 5.0)
REFINED_RANGE_SIGMAS = (0.04, 0.12, 0.12, 0.12, 0.12)
#: weight of a value inherited from a coarser scale relative to a measured one
REFINED_FALLBACK_WEIGHT = 0.02
#: window radius for pixels with no measurement within FILTER_RAD (they only refine the coarser
#: scale's estimate)
REFINED_FAR_RADIUS = 2
#: missing pixels farther than this (px, Euclidean distance transform) from every measurement take
#: the coarser scales' estimate bilinearly (not nearest) upsampled; ``None`` = nearest everywhere
REFINED_SMOOTH_DISTANCE: float | None = 8.0


def _refined_pass(values, guide, confidence, targets, sigma_s, sigma_r, rad=FILTER_RAD, floor=None):
    """One weighted pass over ``(2 rad + 1)^2`` windows at the ``targets`` pixels.

    ``w_pq = c_q exp(-|dx|^2 / (2 sigma_s^2)) exp(-sum_c (I_qc - I_pc)^2 / (2 C sigma_r^2))``
    (``C`` = 3 colour channels), result ``sum w d / sum w`` (NaN where the sum is 0).

    Computation as in :func:`_filter_scale_fast` (one contiguous block per window row and
    target); the cost is the gathers, so planes are packed in pairs as complex64 - red + i
    green, ``c d`` + i ``c`` - and fetched together: 3 gathers per row instead of 5.
    """
    height, width = values.shape
    k = 2 * rad + 1
    row_len = width + 4 * rad  # extra right padding keeps every k-wide block inside the buffer
    inner = (slice(rad, rad + height), slice(2 * rad, 2 * rad + width))
    pairs = np.zeros((2, height + 2 * rad, row_len), np.complex64)  # 0 outside: confidence 0
    pairs[0][inner] = guide[0] + 1j * guide[1]
    pairs[1][inner] = confidence * values + 1j * confidence
    blue = np.zeros((height + 2 * rad, row_len), np.float32)
    blue[inner] = guide[2]
    ys, xs = np.nonzero(targets)
    centre = (ys + rad) * row_len + (xs + 2 * rad)
    n = blue.size - 2 * rad
    block_rg, block_vc = (as_strided(p.ravel(), shape=(n, k), strides=(8, 8), writeable=False) for p in pairs)
    block_b = as_strided(blue.ravel(), shape=(n, k), strides=(4, 4), writeable=False)
    if floor is not None:
        # projector-shadow targets: sources nearer than the target's floor depth get weight 0
        vals = np.zeros((height + 2 * rad, row_len), np.float32)  # 0 outside: below any floor
        vals[inner] = values
        block_v = as_strided(vals.ravel(), shape=(n, k), strides=(4, 4), writeable=False)
        floor_t = floor[ys, xs][:, None].astype(np.float32)
    centre_rg = pairs[0].ravel()[centre][:, None]
    centre_b = blue.ravel()[centre][:, None]
    offsets = np.arange(-rad, rad + 1, dtype=np.float32)
    range_scale = np.float32(-1.0 / (2.0 * sigma_r * sigma_r * 3))
    acc = np.zeros((ys.size, k), np.complex64)  # sum w c d + i sum w c
    diff_rg = np.empty_like(acc)
    expo = np.empty((ys.size, k), np.float32)
    for dy in range(-rad, rad + 1):
        rows = centre + dy * row_len - rad
        np.subtract(block_b[rows], centre_b, out=expo)
        expo *= expo
        np.subtract(block_rg[rows], centre_rg, out=diff_rg)
        np.multiply(diff_rg, diff_rg.conj(), out=diff_rg)  # |red diff|^2 + |green diff|^2, real
        expo += diff_rg.real
        expo *= range_scale
        expo += -(offsets * offsets + np.float32(dy * dy)) / np.float32(2.0 * sigma_s * sigma_s)
        np.exp(expo, out=expo)
        if floor is not None:
            expo *= block_v[rows] >= floor_t
        acc += expo * block_vc[rows]
    total = acc.imag.sum(axis=1)
    out = np.full(values.shape, np.nan, np.float32)
    ok = total > 0
    out[ys[ok], xs[ok]] = acc.real.sum(axis=1)[ok] / total[ok]
    return out


def _upsample_linear(values: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Bilinear upsampling that ignores NaN (normalised: ``resize(v m) / resize(m)``, NaN where 0)."""
    import cv2

    finite = np.isfinite(values)
    num = cv2.resize(np.where(finite, values, 0.0).astype(np.float32), size, interpolation=cv2.INTER_LINEAR)
    den = cv2.resize(finite.astype(np.float32), size, interpolation=cv2.INTER_LINEAR)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den > 1e-6, num / den, np.nan).astype(np.float32)


def _shadow_aware_pass(values, guide, confidence, sigma_s, sigma_r, floor, targets, rad):
    """:func:`_refined_pass`; targets with a shadow floor (> 0) only use sources at or beyond it.

    A shadow target none of whose sources lie beyond its floor keeps the unrestricted result.
    """
    if floor is None:
        return _refined_pass(values, guide, confidence, targets, sigma_s, sigma_r, rad)
    shadow = targets & (floor > 0)
    out = _refined_pass(values, guide, confidence, targets & ~shadow, sigma_s, sigma_r, rad)
    if shadow.any():
        restricted = _refined_pass(values, guide, confidence, shadow, sigma_s, sigma_r, rad, floor=floor)
        lost = shadow & ~np.isfinite(restricted)
        if lost.any():
            restricted = np.where(lost, _refined_pass(values, guide, confidence, lost, sigma_s, sigma_r, rad),
                                  restricted)
        out = np.where(shadow, restricted, out)
    return out


def refined_fill(depth: np.ndarray, guide: np.ndarray, missing: np.ndarray,
                 space_sigmas=REFINED_SPACE_SIGMAS, range_sigmas=REFINED_RANGE_SIGMAS,
                 fallback_weight: float = REFINED_FALLBACK_WEIGHT, far_radius: int = REFINED_FAR_RADIUS,
                 shadow_floor: np.ndarray | None = None,
                 smooth_distance: float | None = REFINED_SMOOTH_DISTANCE) -> tuple[np.ndarray, np.ndarray]:
    """The multi-scale cross-bilateral fill of ``mode="default"`` (what differs from ``cbf.cpp``).

    Same scheme as :func:`cross_bilateral_fill` (coarse to fine, each scale filters its missing
    pixels over 11 x 11 windows, spatial x range weights), changed where the toolbox loses
    accuracy (measured in docs/registration-and-filling.md):

    * float depth in metres (the toolbox quantises to 8 bits);
    * the range weight uses the RGB *colour* distance, ``mean_c (I_qc - I_pc)^2`` on [0, 1]
      channels, not 8-bit gray: surfaces of equal luminance but different hue are told apart;
    * a tight range sigma (0.04) and a compact spatial sigma (6 px) at the finest scale instead
      of ``cbf.cpp``'s 0.2 / 12 px, which average across depth edges; 0.12 at the coarser
      scales, which fill the large holes, where nearness matters more than an exact colour
      match (shading, motion blur, the RGB/depth time offset) - chosen on tuning frames;
    * the pyramid is area-averaged (a coarse pixel is measured if more than half of its fine
      pixels are, with their mean depth), not point-sampled;
    * a value inherited from a coarser scale counts ``fallback_weight`` (0.02) of a measured
      one: each pixel is filled from the finest scale's measurements where there are any, the
      coarse estimate only matters where there are none (``cbf.cpp`` weighs both equally);
    * 5 scales (the coarsest 11 x 11 window spans 176 px) instead of 3 (44 px): fewer pixels
      are left to the nearest-value completion of :func:`nyud.capture.fill.fill_depth`;
    * pixels with no measurement in their 11 x 11 window only refine the upsampled coarse
      estimate (joint-bilateral upsampling), over a ``2 far_radius + 1`` window (5 x 5): the
      same accuracy on the tuning frames at a third of the cost.
    * pixels farther than ``smooth_distance`` (8 px, Euclidean distance transform) from every
      measurement take the coarser scales' estimate *bilinearly* upsampled (NaN-aware,
      :func:`_upsample_linear`) instead of nearest: there the fill is the coarse scales' value
      alone, and nearest upsampling leaves it blocky (steps of a coarse pixel's size, up to
      16 px, in large holes at the image border or around near objects); nearer pixels, filled
      from the finest scales' measurements, are unchanged. Chosen on the tuning frames (synth
      abs. rel. -3.7 %, docs/registration-and-filling.md).
    * projector shadows (``shadow_floor``, :func:`projector_shadow_floor`): a shadow pixel lies
      on the far side of a depth edge, so at every scale its sources nearer than its floor get
      weight 0 (if none remain, the unrestricted result is kept): it is filled from the
      background, not averaged with the occluder.

    Parameters
    ----------
    depth
        ``(H, W)`` metres (any value where ``missing``).
    guide
        ``(3, H, W)`` float32 RGB in [0, 1] (``rgb / 255``, channels first).
    missing
        ``(H, W)`` bool, the pixels to fill.
    space_sigmas, range_sigmas
        One per scale, finest first.
    shadow_floor
        ``(H, W)`` float32 minimum source depth per pixel (0 = no restriction), or ``None``.
    smooth_distance
        Missing pixels farther than this (px) from every measurement get the bilinearly
        upsampled coarse estimate; ``None``: nearest upsampling everywhere (as ``cbf.cpp``).

    Returns
    -------
    filled
        ``(H, W)`` float32: the input where measured, the filter result where missing
        (NaN where nothing could be reached).
    unfilled
        ``(H, W)`` bool, missing pixels farther than the coarsest window from any measurement.
    """
    import cv2

    if len(space_sigmas) != len(range_sigmas) or not space_sigmas:
        raise ValidationError("need one space and one range sigma per scale", field="sigmas",
                              expected="equal non-zero lengths", got=(len(space_sigmas), len(range_sigmas)))
    height, width = depth.shape
    scales = len(space_sigmas)
    if min(height, width) >> (scales - 1) < 1:
        raise ValidationError("image too small for this many scales", field="depth",
                              expected=f">= {2 ** (scales - 1)} pixels per side", got=(height, width))
    if guide.shape != (3, height, width):
        raise ValidationError("the guide must be the RGB image, channels first", field="guide",
                              expected=(3, height, width), got=guide.shape)
    measured = ~np.asarray(missing, dtype=bool)
    values = np.where(measured, depth, 0.0).astype(np.float32)
    guide = np.asarray(guide, dtype=np.float32)
    mask = measured.astype(np.float32)
    estimate = None  # the coarser scales' result at full resolution (NaN = not reached)
    smooth = None  # pixels whose estimate is upsampled bilinearly
    if smooth_distance is not None:
        dist = cv2.distanceTransform((~measured).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
        smooth = dist > smooth_distance
    for scale in range(scales - 1, -1, -1):
        if scale:
            size = (width >> scale, height >> scale)  # cv2 sizes are (width, height)
            share = cv2.resize(mask, size, interpolation=cv2.INTER_AREA)
            total = cv2.resize(values, size, interpolation=cv2.INTER_AREA)
            guide_s = np.stack([cv2.resize(g, size, interpolation=cv2.INTER_AREA) for g in guide])
            meas_s = share > 0.5
            vals_s = np.where(meas_s, total / np.maximum(share, 1e-6), 0.0).astype(np.float32)
        else:
            size, meas_s, vals_s, guide_s = (width, height), measured, values, guide
        confidence = meas_s.astype(np.float32)
        if estimate is not None:
            inherited = estimate if not scale else cv2.resize(estimate, size, interpolation=cv2.INTER_NEAREST)
            fallback = ~meas_s & np.isfinite(inherited)
            vals_s = np.where(fallback, inherited, vals_s).astype(np.float32)
            confidence[fallback] = fallback_weight
        targets = ~meas_s
        floor_s = None
        if shadow_floor is not None:
            floor_s = shadow_floor if not scale else cv2.resize(shadow_floor, size, interpolation=cv2.INTER_NEAREST)
        args = (vals_s, guide_s, confidence, space_sigmas[scale], range_sigmas[scale], floor_s)
        if far_radius < FILTER_RAD:
            # no measurement in the window: the pass only refines the coarser estimate (edge-aware
            # upsampling), for which a (2 far_radius + 1)^2 window suffices
            near = cv2.dilate(meas_s.astype(np.uint8), np.ones((2 * FILTER_RAD + 1,) * 2, np.uint8)) > 0
            result = _shadow_aware_pass(*args, targets & near, FILTER_RAD)
            far = _shadow_aware_pass(*args, targets & ~near, far_radius)
            result = np.where(near, result, far)
        else:
            result = _shadow_aware_pass(*args, targets, FILTER_RAD)
        result = np.where(meas_s, vals_s, result).astype(np.float32)
        if scale:
            up = cv2.resize(result, (width, height), interpolation=cv2.INTER_NEAREST)
            if smooth is not None and smooth.any():
                up = np.where(smooth, _upsample_linear(result, (width, height)), up)
            estimate = up if estimate is None else np.where(np.isfinite(up), up, estimate)
    filled = np.where(measured, depth, result).astype(np.float32)
    unfilled = ~measured & ~np.isfinite(filled)
    return filled, unfilled


# -- projector shadows ------------------------------------------------------------------------------
#: NYU Kinect: RGB focal length (px) x IR projector - camera baseline (m), the shadow width scale
SHADOW_FOCAL_BASELINE = 518.86 * 0.075
#: a hole's right and left measured neighbours in a row differ by more than this depth ratio:
#: the hole spans a depth discontinuity
SHADOW_MIN_RATIO = 1.1
#: a run of missing pixels is taken for a shadow if it is at most this many times the width the
#: projector geometry predicts
SHADOW_MAX_WIDTH_FACTOR = 2.5
#: a shadow pixel's squared colour distance to the far side is at most this times the one to the
#: near side (else it is taken for the occluder's own edge)
SHADOW_COLOUR_MARGIN = 0.25


def projector_shadow_floor(depth: np.ndarray, guide: np.ndarray | None = None,
                           min_ratio: float = SHADOW_MIN_RATIO, max_width_factor: float = SHADOW_MAX_WIDTH_FACTOR,
                           colour_margin: float = SHADOW_COLOUR_MARGIN,
                           focal_baseline: float = SHADOW_FOCAL_BASELINE) -> np.ndarray:
    """Per missing pixel, the depth below which a source cannot be its surface (0 = no rule).

    The Kinect's IR projector sits ``b`` = 7.5 cm to the right of the IR camera (nyu-formats.md,
    docs/synthetic-capture.md): right of the camera's view of an occluding edge, the projector
    cannot light the *background* just left of the edge, which therefore has no depth - the
    shadow lies on the far surface, left of the near object (thesis section 3.2.4). Along an
    image row, a run of missing pixels whose measured neighbours are ``Z_L`` on the left and
    ``Z_R`` on the right is taken as such a shadow when

    * ``Z_L > min_ratio * Z_R`` (the near surface is on its right), and
    * its length is at most ``max_width_factor`` times the shadow width the geometry predicts,
      ``f b (1 / Z_R - 1 / Z_L)`` pixels (longer runs are drop-outs, not shadows), and
    * (with ``guide``) the pixel's colour is nearer the far end's: squared RGB distance to the
      left end pixel at most ``colour_margin`` times that to the right end pixel (depth-edge
      flicker on the occluder itself is coloured like the occluder).

    Its pixels get the floor ``sqrt(Z_L Z_R)`` (the geometric midpoint of the discontinuity):
    a fill should take them from the far surface, not average the occluder into them.

    Parameters
    ----------
    depth
        ``(H, W)`` metres, NaN = missing (registered to the RGB image: ``f`` is its focal length).
    guide
        ``(3, H, W)`` RGB in [0, 1], or ``None`` for no colour test.
    min_ratio, max_width_factor, colour_margin
        The thresholds above (1.1, 2.5, 0.25: chosen on the tuning frames,
        docs/registration-and-filling.md).
    focal_baseline
        ``f b`` in pixel metres (NYU: 518.86 px x 0.075 m).

    Returns
    -------
    numpy.ndarray
        ``(H, W)`` float32, ``sqrt(Z_L Z_R)`` at shadow pixels, 0 elsewhere.
    """
    height, width = depth.shape
    measured = np.isfinite(depth)
    floor = np.zeros((height, width), np.float32)
    cols = np.arange(width, dtype=np.int32)
    # nearest measured column left / right of every pixel in its row (-1 / width: none)
    left = np.maximum.accumulate(np.where(measured, cols, np.int32(-1)), axis=1)
    right = np.minimum.accumulate(np.where(measured, cols, np.int32(width))[:, ::-1], axis=1)[:, ::-1]
    ys, xs = np.nonzero(~measured)
    lx, rx = left[ys, xs], right[ys, xs]
    inside = (lx >= 0) & (rx < width)
    ys, lx, rx = ys[inside], lx[inside], rx[inside]
    xs = xs[inside]
    z_left, z_right = depth[ys, lx].astype(np.float64), depth[ys, rx].astype(np.float64)
    predicted = focal_baseline * (1.0 / z_right - 1.0 / z_left)
    shadow = (z_left > min_ratio * z_right) & (rx - lx - 1 <= max_width_factor * predicted)
    ys, xs, lx, rx, z_left, z_right = (a[shadow] for a in (ys, xs, lx, rx, z_left, z_right))
    if guide is not None:
        # a pixel coloured like the near side is the occluder's own edge (flicker), not shadow
        centre = guide[:, ys, xs]
        d_left = ((centre - guide[:, ys, lx]) ** 2).sum(axis=0)
        d_right = ((centre - guide[:, ys, rx]) ** 2).sum(axis=0)
        keep = d_left <= colour_margin * d_right
        ys, xs, z_left, z_right = ys[keep], xs[keep], z_left[keep], z_right[keep]
    floor[ys, xs] = np.sqrt(z_left * z_right)
    return floor
