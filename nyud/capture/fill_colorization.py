"""Depth filling by colorization (Levin, Lischinski & Weiss 2004), as the NYU toolbox does it.

The labelled NYU V2 set's ``depths`` are the ``rawDepths`` in-painted with the toolbox's
``fill_depth_colorization.m`` (nyu-formats.md section 6): depth is propagated from the measured
pixels to the holes so that each pixel is a weighted average of its 3 x 3 neighbours, with
weights that are large between pixels of similar intensity (thesis section 3.2.4: filling
"respecting the edges in intensity").

The system (exact, per pixel ``p`` with gray value ``g_p`` and neighbours ``N(p)``, 8 or fewer
at the border):

.. math::

   \\sigma_p^2 &= \\max\\bigl(0.6\\,\\mathrm{var}(\\{g_q\\}_{q\\in N(p)\\cup\\{p\\}}),\\;
                 \\min_{q\\in N(p)} (g_q - g_p)^2 / \\ln 100,\\; 2\\cdot10^{-6}\\bigr)

   w_{pq} &= \\exp\\bigl(-(g_q - g_p)^2 / \\sigma_p^2\\bigr) \\Big/ \\sum_{q'} \\exp(\\dots)

   x_p - \\sum_{q \\in N(p)} w_{pq} x_q + \\alpha m_p x_p &= \\alpha m_p d_p

with ``var`` the population variance, ``m_p`` = 1 where depth is measured, ``d`` the depth
divided by its maximum measured value (and clipped to 1), gray = MATLAB ``rgb2gray`` of the RGB
scaled to [0, 1]. The solution times the maximum is the filled depth; measured pixels are soft
constraints (they are smoothed too).

The matrix is built with array operations (no loop over pixels) and solved with GMRES
preconditioned by an exact sparse LU (SuperLU) of the hole block and a Jacobi step on the
measured block; see :func:`solve_colorization_system`.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from nyud.errors import ValidationError

#: MATLAB ``rgb2gray`` weights (first row of the inverse NTSC matrix; 0.2989, 0.5870, 0.1140)
RGB2GRAY = np.array([0.298936021293775, 0.587043074451121, 0.114020904255103])

# the 8 neighbour offsets (di, dj) of the 3 x 3 window, in the toolbox's order (ii outer, jj inner)
_OFFSETS = [(di, dj) for di in (-1, 0, 1) for dj in (-1, 0, 1) if (di, dj) != (0, 0)]
#: ``mode="default"``: sigma_p^2 = this x the local colour variance (toolbox: 0.6 x gray variance)
DEFAULT_VARIANCE_FACTOR = 1.2


def rgb2gray(rgb01: np.ndarray) -> np.ndarray:
    """MATLAB ``rgb2gray`` of a float RGB image (no rounding)."""
    return np.asarray(rgb01, dtype=np.float64) @ RGB2GRAY


def neighbour_weights(gray: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The normalised affinities ``w_pq`` of every pixel to its 8 neighbours.

    Returns
    -------
    weights
        ``(8, H, W)`` float64, 0 for neighbours outside the image.
    inside
        ``(8, H, W)`` bool, whether the neighbour exists.
    """
    height, width = gray.shape
    padded = np.pad(gray, 1, mode="edge")
    inside = np.zeros((len(_OFFSETS), height, width), dtype=bool)
    nbrs = np.empty((len(_OFFSETS), height, width))
    for k, (di, dj) in enumerate(_OFFSETS):
        nbrs[k] = padded[1 + di:1 + di + height, 1 + dj:1 + dj + width]
        inside[k, max(0, -di):height - max(0, di), max(0, -dj):width - max(0, dj)] = True
    count = inside.sum(axis=0)
    nbrs[~inside] = 0.0
    mean = (nbrs.sum(axis=0) + gray) / (count + 1)
    dev = nbrs - mean
    dev[~inside] = 0.0
    var = ((dev * dev).sum(axis=0) + (gray - mean) ** 2) / (count + 1)
    diff2 = nbrs - gray
    diff2 *= diff2
    min_diff2 = np.where(inside, diff2, np.inf).min(axis=0)
    csig = np.maximum(var * 0.6, -min_diff2 / np.log(0.01))  # toolbox: if csig < -mgv/log(0.01)
    csig = np.maximum(csig, 2e-6)
    weights = np.exp(-diff2 / csig)
    weights[~inside] = 0.0
    weights /= weights.sum(axis=0)
    return weights, inside


def colour_neighbour_weights(rgb01: np.ndarray, variance_factor: float = DEFAULT_VARIANCE_FACTOR
                             ) -> tuple[np.ndarray, np.ndarray]:
    """``w_pq`` of ``mode="default"``: the toolbox's rule on RGB colour instead of gray.

    With ``I_p`` the RGB vector in [0, 1] and ``D_pq = mean_c (I_qc - I_pc)^2``:
    ``sigma_p^2 = max(f * mean_c var_c, min_q D_pq / ln 100, 2e-6)`` (``var_c`` the population
    variance of channel ``c`` over the 3 x 3 window) and ``w_pq ~ exp(-D_pq / sigma_p^2)``,
    normalised. For one channel and ``f = 0.6`` this is :func:`neighbour_weights`. Colour
    separates surfaces of equal luminance and different hue (gray maps them to one value);
    ``f = 1.2`` (toolbox 0.6, softer affinities) was chosen on tuning frames
    (docs/registration-and-filling.md).

    Parameters
    ----------
    rgb01
        ``(H, W, 3)`` float in [0, 1].
    variance_factor
        ``f`` above.
    """
    image = np.moveaxis(np.asarray(rgb01, dtype=np.float64), -1, 0)
    channels, height, width = image.shape
    padded = np.pad(image, ((0, 0), (1, 1), (1, 1)), mode="edge")
    inside = np.zeros((len(_OFFSETS), height, width), dtype=bool)
    for k, (di, dj) in enumerate(_OFFSETS):
        inside[k, max(0, -di):height - max(0, di), max(0, -dj):width - max(0, dj)] = True
    count = inside.sum(axis=0)
    total = image.copy()
    for k, (di, dj) in enumerate(_OFFSETS):
        total += padded[:, 1 + di:1 + di + height, 1 + dj:1 + dj + width] * inside[k]
    mean = total / (count + 1)
    var = (image - mean) ** 2
    diff2 = np.empty((len(_OFFSETS), height, width))
    for k, (di, dj) in enumerate(_OFFSETS):
        nbr = padded[:, 1 + di:1 + di + height, 1 + dj:1 + dj + width]
        var += (nbr - mean) ** 2 * inside[k]
        diff2[k] = ((nbr - image) ** 2).mean(axis=0)
    var = var.mean(axis=0) / (count + 1)
    min_diff2 = np.where(inside, diff2, np.inf).min(axis=0)
    csig = np.maximum(var * variance_factor, -min_diff2 / np.log(0.01))
    csig = np.maximum(csig, 2e-6)
    weights = np.exp(-diff2 / csig)
    weights[~inside] = 0.0
    weights /= weights.sum(axis=0)
    return weights, inside


def colorization_system(gray: np.ndarray, known: np.ndarray, depth01: np.ndarray,
                        alpha: float = 1.0, weights: np.ndarray | None = None) -> tuple[sp.csr_matrix, np.ndarray]:
    """The sparse system ``(A + G) x = b`` of the module docstring, pixels in row-major order.

    ``weights``: ``(8, H, W)`` affinities to use instead of the toolbox's from ``gray``.
    """
    height, width = gray.shape[:2]
    n = height * width
    if weights is None:
        weights, _ = neighbour_weights(gray)
    # one diagonal per neighbour offset: entry (p, p + di*W + dj) = -w
    offsets = [di * width + dj for di, dj in _OFFSETS]
    data = np.zeros((len(offsets) + 1, n))
    for k, off in enumerate(offsets):
        # dia_matrix stores A[i, i + off] at data[k, i + off]
        column = -weights[k].ravel()
        if off >= 0:
            data[k, off:] = column[: n - off]
        else:
            data[k, : n + off] = column[-off:]
    data[-1] = 1.0 + alpha * known.ravel()
    matrix = sp.dia_matrix((data, offsets + [0]), shape=(n, n)).tocsr()
    matrix.eliminate_zeros()
    b = alpha * known.ravel() * depth01.ravel()
    return matrix, b


def solve_colorization_system(matrix: sp.csr_matrix, b: np.ndarray, known: np.ndarray,
                              rtol: float = 1e-9) -> np.ndarray:
    """Solve the colorization system to (near) machine precision.

    The unknowns split into holes ``U`` and measured pixels ``K``. Rows of ``K`` are strongly
    diagonally dominant (diagonal ``1 + alpha``, off-diagonal sum 1), so the system is
    preconditioned by the block lower-triangular ``[[A_UU, 0], [A_KU, D_K]]``: an exact sparse
    LU of the (much smaller) hole block, where depth diffuses over long distances, and a Jacobi
    step on the measured block. GMRES then converges in 10-20 iterations regardless of hole
    size; on a typical frame (a quarter missing) this is ~4x faster than a direct LU of the whole
    9-point grid, and never much slower (all-random holes: about equal).
    """
    known = known.ravel()
    holes = np.flatnonzero(~known)
    measured = np.flatnonzero(known)
    diagonal = matrix.diagonal()
    if holes.size == 0:  # only measured pixels: Jacobi alone is a good preconditioner

        def precondition(r: np.ndarray) -> np.ndarray:
            return r / diagonal
    else:
        a_uu = matrix[holes][:, holes].tocsc()
        a_ku = matrix[measured][:, holes].tocsr()
        d_k = diagonal[measured]
        try:
            lu = spla.splu(a_uu, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                           options={"SymmetricMode": True})
        except RuntimeError:  # singular hole block (weights underflowed): let SuperLU pivot
            return spla.spsolve(matrix.tocsc(), b, permc_spec="MMD_AT_PLUS_A")

        def precondition(r: np.ndarray) -> np.ndarray:
            z = np.empty_like(r)
            z_u = lu.solve(r[holes])
            z[holes] = z_u
            z[measured] = (r[measured] - a_ku @ z_u) / d_k
            return z

    m = spla.LinearOperator(matrix.shape, matvec=precondition, dtype=np.float64)
    x0 = precondition(b)
    x, info = spla.gmres(matrix, b, x0=x0, M=m, rtol=rtol, atol=0.0, restart=60, maxiter=20)
    if info != 0:  # not converged (should not happen): fall back to a direct solve
        return spla.spsolve(matrix.tocsc(), b, permc_spec="MMD_AT_PLUS_A")
    return x


def colorize_depth(gray: np.ndarray, depth: np.ndarray, known: np.ndarray, alpha: float = 1.0,
                   weights: np.ndarray | None = None) -> np.ndarray:
    """The toolbox algorithm on arrays: ``depth`` in metres, ``known`` the measured mask.

    ``weights`` replaces the toolbox's gray affinities (e.g. :func:`colour_neighbour_weights`).
    Returns float64 metres (every pixel, measured ones smoothed).
    """
    if not known.any():
        raise ValidationError("no measured depth to fill from", field="depth",
                              expected="at least one measured pixel", got="none")
    max_depth = float(depth[known].max())
    depth01 = np.where(known, depth, 0.0) / max_depth
    depth01[depth01 > 1] = 1.0
    matrix, b = colorization_system(gray, known, depth01, alpha, weights)
    x = solve_colorization_system(matrix, b, known)
    return x.reshape(gray.shape) * max_depth


def cut_shadow_affinities(weights: np.ndarray, depth: np.ndarray, floor: np.ndarray) -> np.ndarray:
    """Affinities with the links from projector-shadow pixels to their occluder removed.

    A shadow pixel ``p`` (``floor_p > 0``, :func:`nyud.capture.fill_cross_bf.projector_shadow_floor`)
    lies on the far surface, so it must not be averaged with a measured neighbour ``q`` nearer
    than its floor: ``w_pq = 0`` for ``depth_q < floor_p``, the row renormalised (left as it
    was if nothing remains); rows without a floor are unchanged. ``depth`` is NaN where missing.
    """
    height, width = depth.shape
    padded = np.pad(np.where(np.isfinite(depth), depth, np.inf), 1, mode="constant", constant_values=np.inf)
    out = weights.copy()
    shadow = floor > 0
    for k, (di, dj) in enumerate(_OFFSETS):
        nbr = padded[1 + di:1 + di + height, 1 + dj:1 + dj + width]
        out[k][shadow & (nbr < floor)] = 0.0
    total = out.sum(axis=0)
    renorm = shadow & (total > 0)
    out[:, renorm] /= total[renorm]
    out[:, shadow & ~renorm] = weights[:, shadow & ~renorm]
    return out
