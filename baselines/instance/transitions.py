"""Table 6.2's transition features of the stage-2 assignment CRF (thesis §6.1.2, eq. 6.7).

Every feature is first defined on a *pixel pair* ``(p, q)`` of 4-neighbours and then averaged
over the pairs that cross the boundary between two adjacent sites (for pixel sites an edge is one
pair; for superpixels it is the mean along their shared boundary, as the boundary-probability row
already was). All features are ≥ 0, so the learned Potts weight ``max(0, w·g)`` of eq. 6.7 can
only grow with them.

The "exponential with several bandwidths" rows use the image-adaptive contrast term of
GrabCut (Rother, Kolmogorov & Blake 2004; the thesis gives no bandwidths):

    g_s(p, q) = exp(−Δ(p, q)² / (2 s² ⟨Δ²⟩)),   s ∈ :data:`BANDWIDTH_SCALES`,

where ``Δ(p, q)`` is the pair's difference and ``⟨Δ²⟩`` its mean over all 4-neighbour pairs of
the image (pairs with a finite ``Δ``). ``g`` is 1 for equal pixels and falls towards 0 across a
strong edge, the faster the smaller ``s``. A pair without a finite ``Δ`` (no depth) gets 0.

Columns (:data:`PAIR_FEATURES`):

- ``bias``; ``boundary`` (Table 6.2 M1: the mean learned RGB-D boundary probability of the
  segmentation-trees issue along the boundary, in place of Pb); ``lab_difference`` and
  ``depth_difference`` (ours, from earlier sessions: the absolute difference of the two sites'
  mean LAB colours /100 and mean room-``y`` coordinates);
- R1 ``dog{j}``: the difference of Gaussians ``D_j = G_{σ_j} * L − G_{σ_{j+1}} * L`` of the
  image's CIELAB lightness ``L/100`` (σ from :data:`DOG_SIGMAS`, ratio 1.6, the Marr–Hildreth
  approximation of the Laplacian of Gaussian, in pixels of a 480-pixel-high image: scaled with
  the image height; kernels truncated at 3σ), ``Δ = |D_j(p) − D_j(q)|`` with ``s = 1``: one
  bandwidth per DoG scale (colour edges are R2's; one channel keeps the cost at a third);
- R2 ``rgb_s{s}``: ``Δ = ‖I(p) − I(q)‖`` (RGB /255) at the three bandwidths;
- D1 ``depth_gradient_s{s}``: ``Δ = ‖∇r(p) − ∇r(q)‖``, the change of the depth gradient between
  the two pixels (``r = ‖P‖`` the range of the pixel's room-frame point, the camera sits at the
  origin; ``∇`` by central differences, ``numpy.gradient``), at the three bandwidths: near 1 on a
  smooth surface, small across a crease or a depth discontinuity;
- P1 ``below_top`` / P2 ``above_bottom``: the pair's mean height below the scene's highest point
  and above its lowest (metres; room ``z``, over the pixels with depth; 0 without depth).

Not built: Table 6.2 M2 "Structured Forest Contours" (no model available here).
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from nyud.baselines.hierarchy.adjacency import Adjacency, region_adjacency

#: Gaussian scales (pixels of a 480-pixel-high image) of the three R1 differences of Gaussians
#: (consecutive ratio 1.6; ours, the thesis gives none)
DOG_SIGMAS = (1.0, 1.6, 2.56, 4.096)
#: bandwidth multipliers ``s`` of the R2 and D1 exponentials (ours, the thesis gives none)
BANDWIDTH_SCALES = (0.5, 1.0, 2.0)

#: names of the columns of :func:`transition_features` (and their order)
PAIR_FEATURES = ("bias", "boundary", "lab_difference", "depth_difference",
                 *(f"dog{j}" for j in range(len(DOG_SIGMAS) - 1)),
                 *(f"rgb_s{s:g}" for s in BANDWIDTH_SCALES),
                 *(f"depth_gradient_s{s:g}" for s in BANDWIDTH_SCALES),
                 "below_top", "above_bottom")


def neighbour_pairs(shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """``(p, q)`` flat indices of every 4-neighbour pixel pair of an ``(H, W)`` image
    (horizontal pairs, then vertical)."""
    h, w = shape
    idx = np.arange(h * w).reshape(h, w)
    p = np.concatenate([idx[:, :-1].ravel(), idx[:-1, :].ravel()])
    q = np.concatenate([idx[:, 1:].ravel(), idx[1:, :].ravel()])
    return p, q


def _squared_differences(values: np.ndarray, p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """``(len(p),)`` ``‖v(p) − v(q)‖²`` of the per-pixel vectors ``values`` ``(H·W, C)``."""
    d = values[p] - values[q]
    return np.einsum("ec,ec->e", d, d)


def _contrast_scale(values: np.ndarray, shape: tuple[int, int]) -> float:
    """``⟨Δ²⟩`` over all 4-neighbour pairs with a finite difference (0 when there are none)."""
    h, w = shape
    v = values.reshape(h, w, -1)
    total, count = 0.0, 0
    for d in (v[:, 1:] - v[:, :-1], v[1:] - v[:-1]):
        d2 = np.einsum("hwc,hwc->hw", d, d)
        ok = np.isfinite(d2)
        total += float(d2[ok].sum())
        count += int(ok.sum())
    return total / count if count else 0.0


def contrast_features(values: np.ndarray, shape: tuple[int, int], p: np.ndarray, q: np.ndarray,
                      scales=BANDWIDTH_SCALES) -> np.ndarray:
    """``(len(p), len(scales))`` ``exp(−Δ² / (2 s² ⟨Δ²⟩))`` of the pixel pairs ``(p, q)`` (module
    docstring); 0 where ``Δ`` is not finite, 1 where ``Δ = 0`` (also when ``⟨Δ²⟩ = 0``)."""
    values = np.asarray(values, np.float64).reshape(shape[0] * shape[1], -1)
    mean = _contrast_scale(values, shape)
    d2 = _squared_differences(values, p, q)
    ok = np.isfinite(d2)
    d2 = np.where(ok, d2, 0.0)
    out = np.empty((d2.size, len(scales)))
    for k, s in enumerate(scales):
        with np.errstate(divide="ignore", invalid="ignore"):
            arg = np.where(d2 > 0, d2 / (2.0 * s * s * mean), 0.0) if mean > 0 else np.zeros_like(d2)
        out[:, k] = np.where(ok, np.exp(-arg), 0.0)
    return out


def difference_of_gaussians(image: np.ndarray, sigmas=DOG_SIGMAS) -> list[np.ndarray]:
    """``[D_j (H, W)]``: ``G_{σ_j} * I − G_{σ_{j+1}} * I`` of a one-channel image
    (``scipy.ndimage.gaussian_filter``, reflecting borders, kernels truncated at 3σ), σ in pixels."""
    img = np.asarray(image, np.float64)
    blurred = [ndimage.gaussian_filter(img, s, truncate=3.0) for s in sigmas]
    return [a - b for a, b in zip(blurred[:-1], blurred[1:])]


def depth_gradients(points: np.ndarray) -> np.ndarray:
    """``(H, W, 2)`` ``∇r`` (row, column central differences, ``numpy.gradient``) of the range
    ``r = ‖P‖``; NaN where ``r`` or a neighbour it uses has no depth (0 along an axis of one
    pixel)."""
    r = np.linalg.norm(np.asarray(points, np.float64), axis=2)
    missing = np.where(np.isfinite(r), 0.0, np.nan)
    grads = [np.gradient(r, axis=a) if r.shape[a] > 1 else missing for a in (0, 1)]
    return np.stack(grads, axis=2)


def _element_means(adj: Adjacency, values: np.ndarray) -> np.ndarray:
    """``(E, C)`` mean over each edge's boundary elements of the per-element ``values`` ``(M, C)``."""
    count = np.maximum(adj.boundary_length(), 1.0)
    return np.stack([np.bincount(adj.element_edge, values[:, c], minlength=adj.n_edges)
                     for c in range(values.shape[1])], axis=1) / count[:, None]


def _site_means(sp: np.ndarray, values: np.ndarray, n: int) -> np.ndarray:
    flat = sp.ravel()
    counts = np.maximum(np.bincount(flat, minlength=n), 1)
    v = values.reshape(flat.size, -1)
    return np.stack([np.bincount(flat, v[:, c], minlength=n) for c in range(v.shape[1])], axis=1) / counts[:, None]


def transition_features(superpixels: np.ndarray, rgb: np.ndarray, boundary: np.ndarray,
                        points: np.ndarray | None = None, *, lab: np.ndarray | None = None,
                        pixel_scale: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``(edges (F, 2), g (F, P))``: the adjacent sites of ``superpixels`` ``(H, W)`` 0..N-1 and
    their :data:`PAIR_FEATURES` (module docstring; all ≥ 0). ``rgb`` ``(H, W, 3)`` uint8;
    ``boundary`` ``(H, W)`` boundary probability; ``points`` ``(H, W, 3)`` room frame, NaN = no
    depth (None: the depth rows are 0); ``lab`` the image in CIELAB (computed when None);
    ``pixel_scale`` multiplies :data:`DOG_SIGMAS` (None: ``H / 480``)."""
    sp = np.asarray(superpixels, dtype=np.int64)
    shape = sp.shape
    n = int(sp.max()) + 1
    adj = region_adjacency(sp, n)
    edges = np.asarray(adj.edges, dtype=np.int64)
    col = {name: i for i, name in enumerate(PAIR_FEATURES)}
    g = np.zeros((len(edges), len(PAIR_FEATURES)))
    g[:, col["bias"]] = 1.0
    if not len(edges):
        return edges, g
    p, q = adj.element_p, adj.element_q
    g[:, col["boundary"]] = adj.boundary_mean(boundary)
    if lab is None:
        from skimage.color import rgb2lab

        lab = rgb2lab(np.asarray(rgb, dtype=np.float64) / 255.0)
    lab = np.asarray(lab, np.float64) / 100.0
    lab_means = _site_means(sp, lab, n)
    g[:, col["lab_difference"]] = np.abs(lab_means[edges[:, 0]] - lab_means[edges[:, 1]]).sum(axis=1)
    # R1: one DoG of the lightness per scale, the image-adaptive bandwidth (s = 1)
    scale = shape[0] / 480.0 if pixel_scale is None else float(pixel_scale)
    for j, dog in enumerate(difference_of_gaussians(lab[..., 0], tuple(s * scale for s in DOG_SIGMAS))):
        g[:, col[f"dog{j}"]] = _element_means(adj, contrast_features(dog, shape, p, q, (1.0,)))[:, 0]
    # R2: RGB differences at several bandwidths
    first = col[f"rgb_s{BANDWIDTH_SCALES[0]:g}"]
    g[:, first:first + len(BANDWIDTH_SCALES)] = _element_means(
        adj, contrast_features(np.asarray(rgb, np.float64) / 255.0, shape, p, q))
    if points is None:
        return edges, g
    pts = np.asarray(points, dtype=np.float64)
    forward = np.where(np.isfinite(pts[..., 1]), pts[..., 1], 0.0)[..., None]  # room y: forward
    dm = _site_means(sp, forward, n)[:, 0]
    g[:, col["depth_difference"]] = np.abs(dm[edges[:, 0]] - dm[edges[:, 1]])
    # D1: the change of the depth gradient across the pair, at several bandwidths
    first = col[f"depth_gradient_s{BANDWIDTH_SCALES[0]:g}"]
    g[:, first:first + len(BANDWIDTH_SCALES)] = _element_means(adj, contrast_features(depth_gradients(pts), shape, p, q))
    # P1-P2: the pair's height below the scene's top and above its bottom
    z = pts[..., 2].ravel()
    zok = np.isfinite(z)
    if zok.any():
        top, bottom = float(z[zok].max()), float(z[zok].min())
        pair_ok = zok[p] & zok[q]
        mid = np.where(pair_ok, 0.5 * (np.where(zok[p], z[p], 0.0) + np.where(zok[q], z[q], 0.0)), 0.0)
        sums = _element_means(adj, np.stack([pair_ok * (top - mid), pair_ok * (mid - bottom), pair_ok], axis=1))
        valid = np.maximum(sums[:, 2], 1e-12)
        g[:, col["below_top"]] = np.where(sums[:, 2] > 0, sums[:, 0] / valid, 0.0)
        g[:, col["above_bottom"]] = np.where(sums[:, 2] > 0, sums[:, 1] / valid, 0.0)
    return edges, g
