"""Bag of sparse-coded SIFT for region classification (thesis Table 7.2, A1).

Dense SIFT descriptors (OpenCV ``SIFT.compute`` on a regular grid of keypoints, ``step`` pixels
apart, ``size`` pixels wide) are assigned to the region under each keypoint. A dictionary ``D``
of ``atoms`` unit vectors is learned from training descriptors with scikit-learn's
``MiniBatchDictionaryLearning``; each descriptor ``x`` is sparse-coded with orthogonal matching
pursuit (``min ||x - D a||`` s.t. ``||a||_0 <= nonzero``), and a region's feature is the max
pooling of ``|a|`` over its descriptors, L2-normalised (Yang et al., CVPR 2009). The thesis uses
1000 atoms; the default here is smaller so training fits the demo's time budget.

The support methods (chapter 7) use the ECCV'12 code's variant instead (facts from its
``Params.m``, ``get_sample_grid.m``, ``extract_sift.m`` and the structure-class feature code;
public copies: nazikus/nyu-seg, arron2003/rgbd2full3d ``NYUparser/``):

- the grid :func:`sample_grid` (``gridMargin = 15``, ``stride = 10``), descriptors of the grey
  image *and* of the per-image scaled depth, concatenated (256-d, :func:`rgbd_grid_descriptors`);
- the descriptor :func:`convolution_sift` (Lazebnik's dense SIFT in its convolution form,
  ``patchSize = 40``): 8 orientation channels with ``cos^9`` attenuation, a triangular spatial
  kernel as wide as a cell, 4 x 4 cells, ``+ 0.1`` then L2;
- non-negative lasso codes ``min 1/2 ||x - D a||^2 + lambda |a|_1, a >= 0`` with
  ``lambda = 0.1`` (the reference's ``mexLasso`` with ``pos = 1, mode = 2``;
  :func:`nonnegative_lasso`), summed over the region and L1-normalised (``pooling="sum"``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np


def compiled_kernels(pixels: int = 0):
    """The numba kernels of the features (:mod:`._kernels`, equal bit for bit to the NumPy forms),
    or ``None`` during the process's warm-up or without numba (:func:`nyud.baselines.compiled.kernels`)."""
    from nyud.baselines.compiled import kernels

    return kernels("nyud.baselines.features._kernels", pixels)


def dense_sift(gray: np.ndarray, *, step: int = 8, size: int = 16) -> tuple[np.ndarray, np.ndarray]:
    """Dense SIFT of a uint8 grey image: ``(N, 2)`` int keypoint ``(row, col)`` and ``(N, 128)`` uint8."""
    h, w = gray.shape
    half = size // 2
    rows = np.arange(half, h - half + 1, step)
    cols = np.arange(half, w - half + 1, step)
    if rows.size == 0 or cols.size == 0:
        return np.zeros((0, 2), int), np.zeros((0, 128), np.uint8)
    rr, cc = np.meshgrid(rows, cols, indexing="ij")
    keypoints = [cv2.KeyPoint(float(c), float(r), float(size)) for r, c in zip(rr.ravel(), cc.ravel())]
    sift = cv2.SIFT_create()
    keypoints, desc = sift.compute(gray, keypoints)
    if desc is None:
        return np.zeros((0, 2), int), np.zeros((0, 128), np.uint8)
    pos = np.array([[int(round(k.pt[1])), int(round(k.pt[0]))] for k in keypoints], dtype=int)
    return pos, np.clip(np.round(desc), 0, 255).astype(np.uint8)


def sample_grid(height: int, width: int, *, margin: int = 15, stride: int = 10) -> np.ndarray:
    """``(N, 2)`` int ``(row, col)`` grid points, ``stride`` apart, ``margin`` pixels from the
    top/left border and ``margin + 1`` from the bottom/right (0-based form of the reference's
    ``margin + 1 : stride : W - margin - 1``; 61 x 45 = 2745 points on 640 x 480)."""
    rows = np.arange(margin, height - margin - 1, stride)
    cols = np.arange(margin, width - margin - 1, stride)
    rr, cc = np.meshgrid(rows, cols, indexing="ij")
    return np.stack([rr.ravel(), cc.ravel()], axis=1).astype(np.int64)


def _derivative_of_gaussian(sigma: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """The ``(4 ceil(sigma) + 1)``-square derivative-of-Gaussian filters along x and y (central
    differences of the normalised Gaussian), each scaled so its absolute values sum to 2."""
    half = 2 * math.ceil(sigma)
    t = np.arange(-half, half + 1, dtype=np.float64)
    g = np.exp(-(t[:, None] ** 2 + t[None, :] ** 2) / (2 * sigma * sigma))
    g /= g.sum()
    gx, gy = np.gradient(g, axis=1), np.gradient(g, axis=0)
    return (gx * 2 / np.abs(gx).sum()).astype(np.float32), (gy * 2 / np.abs(gy).sum()).astype(np.float32)


def orientation_channels(image: np.ndarray, *, orientations: int = 8, attenuation: int = 9) -> np.ndarray:
    """``(orientations, H, W)`` float32 oriented gradient energy of a grey image.

    The image is scaled to max 1 and centred; gradients come from derivative-of-Gaussian filters
    (sigma 1, mirrored border); channel ``a`` holds ``max(0, cos(theta - theta_a))^attenuation
    * |grad|`` for the bin centres ``theta_a = 2 pi a / orientations`` (the reference's dense SIFT).
    """
    img = np.asarray(image, np.float32)
    top = float(img.max()) if img.size else 0.0
    img = img / top if top > 0 else np.zeros_like(img)
    img = img - img.mean()
    fx, fy = _derivative_of_gaussian()
    gx = cv2.filter2D(img, -1, fx, borderType=cv2.BORDER_REFLECT)
    gy = cv2.filter2D(img, -1, fy, borderType=cv2.BORDER_REFLECT)
    mag = np.sqrt(gx * gx + gy * gy)
    safe = np.where(mag > 0, mag, 1.0)
    cos_t, sin_t = gx / safe, gy / safe
    out = np.empty((orientations,) + img.shape, np.float32)
    c = np.empty_like(cos_t)
    t = np.empty_like(cos_t)
    for a in range(orientations):
        angle = 2 * math.pi * a / orientations
        # max(0, cos(theta - theta_a)) in place (the same products and sum as the formula)
        np.multiply(cos_t, np.float32(math.cos(angle)), out=c)
        np.multiply(sin_t, np.float32(math.sin(angle)), out=t)
        np.add(c, t, out=c)
        np.maximum(c, 0.0, out=c)
        np.multiply(_power(c, attenuation), mag, out=out[a])
    return out


def _power(x: np.ndarray, exponent: int) -> np.ndarray:
    """``x ** exponent`` for a positive integer exponent by repeated squaring (float ``**`` is slow)."""
    result, base, e = None, x, int(exponent)
    while e:
        if e & 1:
            result = base if result is None else result * base
        e >>= 1
        if e:
            base = base * base
    return result if result is not None else np.ones_like(x)


def _lattice_filter(length: int, centres: np.ndarray, kernel: np.ndarray) -> np.ndarray:
    """``(len(centres), length)`` matrix whose row ``i`` applies the centred ``kernel`` at
    position ``centres[i]`` (zero outside ``0..length-1``): the convolution evaluated only where
    it is read."""
    half = len(kernel) // 2
    out = np.zeros((len(centres), length), np.float32)
    for i, c in enumerate(centres):
        lo, hi = c - half, c + half + 1
        a, b = max(lo, 0), min(hi, length)
        out[i, a:b] = kernel[a - lo: len(kernel) - (hi - b)]
    return out


def cell_offsets(patch: float, bins: int = 4) -> np.ndarray:
    """The ``bins`` cell-centre offsets (pixels) from a keypoint along one axis: ``patch / bins``
    apart, symmetric (-15, -5, 5, 15 for the reference's 40-pixel patch)."""
    width = patch / bins
    return (np.arange(bins) - (bins - 1) / 2) * width


def triangle_kernel(width: float) -> np.ndarray:
    """1-D triangular (bilinear binning) weights ``max(0, 1 - |d| / width)`` over integer ``d``."""
    half = math.ceil(width) - 1
    d = np.arange(-half, half + 1, dtype=np.float64)
    return np.maximum(0.0, 1.0 - np.abs(d) / width).astype(np.float32)


def convolution_sift(image: np.ndarray, points: np.ndarray, *, patch: float = 40, orientations: int = 8,
                     bins: int = 4, attenuation: int = 9, contrast: float = 0.1) -> np.ndarray:
    """``(N, bins^2 * orientations)`` float32 dense SIFT of a grey image at ``(row, col)`` points.

    The convolution form of dense SIFT the ECCV'12 code uses (Lazebnik's spatial-pyramid SIFT):
    each :func:`orientation_channels` image is convolved with the separable triangular kernel of
    a cell's width ``patch / bins`` (zero outside the image), so its value at a cell centre is
    that cell's bilinearly weighted orientation histogram entry; the descriptor reads the
    ``bins x bins`` cell centres (:func:`cell_offsets`) around each point, cell-major, adds
    ``contrast`` to every entry and L2-normalises (the reference's ``normMethod = 1``).
    Equals the direct weighted sum over each cell's pixels (tested).
    """
    pts = np.asarray(points, np.int64).reshape(-1, 2)
    d = bins * bins * orientations
    if len(pts) == 0:
        return np.zeros((0, d), np.float32)
    channels = orientation_channels(image, orientations=orientations, attenuation=attenuation)
    k = triangle_kernel(patch / bins)
    h, w = channels.shape[1:]
    off = np.rint(cell_offsets(patch, bins)).astype(np.int64)
    rows = pts[:, 0, None] + off[None, :]                     # (N, bins)
    cols = pts[:, 1, None] + off[None, :]
    if rows.min() < 0 or cols.min() < 0 or rows.max() >= h or cols.max() >= w:
        raise ValueError(f"a SIFT cell centre falls outside the {h}x{w} image: keep points "
                         f"{int(off.max())} pixels from the border")
    # the separable triangular filter is evaluated only on the rows and columns cell centres
    # use: two small matrix products per channel instead of a full-image convolution
    urow, row_at = np.unique(rows, return_inverse=True)
    ucol, col_at = np.unique(cols, return_inverse=True)
    vert = _lattice_filter(h, urow, k)                        # (Ur, H)
    horz = _lattice_filter(w, ucol, k)                        # (Uc, W)
    smooth = np.matmul(np.matmul(vert[None], channels), horz.T[None])   # (O, Ur, Uc)
    row_at = row_at.reshape(rows.shape)
    col_at = col_at.reshape(cols.shape)
    rr = np.repeat(row_at, bins, axis=1)                      # cell (i, j) -> row i, col j
    cc = np.tile(col_at, (1, bins))
    out = np.moveaxis(smooth[:, rr, cc], 0, -1)               # (N, bins^2, O)
    out = out.reshape(len(pts), d) + np.float32(contrast)
    return out / np.linalg.norm(out, axis=1, keepdims=True)


def scaled_depth(depth: np.ndarray) -> np.ndarray:
    """Depth scaled to [0, 1] per image (``(d - min) / (max - min)``, the reference's relative depth
    image for depth SIFT); missing depth reads 0."""
    d = np.asarray(depth, np.float64)
    finite = np.isfinite(d)
    if not finite.any():
        return np.zeros(d.shape, np.float32)
    lo, hi = d[finite].min(), d[finite].max()
    scaled = (d - lo) / (hi - lo) if hi > lo else np.zeros_like(d)
    return np.where(finite, scaled, 0.0).astype(np.float32)


def rgbd_grid_descriptors(rgb: np.ndarray, depth: np.ndarray | None, regions: np.ndarray, *, margin: int = 15,
                          stride: int = 10, patch: float = 40) -> tuple[np.ndarray, np.ndarray]:
    """The reference's region descriptors: :func:`convolution_sift` of the grey image and (when
    ``depth`` is given) of :func:`scaled_depth`, concatenated, on :func:`sample_grid`; returns the
    region id under each kept point ``(N,)`` (points on region 0 are dropped) and ``(N, 128 or 256)``
    float32 descriptors (each part unit-length)."""
    h, w = regions.shape
    pts = sample_grid(h, w, margin=margin, stride=stride)
    owner = regions[pts[:, 0], pts[:, 1]] if len(pts) else np.zeros(0, np.int64)
    pts = pts[owner > 0]
    owner = owner[owner > 0].astype(np.int32)
    gray = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY).astype(np.float32) / 255.0
    parts = [convolution_sift(gray, pts, patch=patch)]
    if depth is not None:
        parts.append(convolution_sift(scaled_depth(depth), pts, patch=patch))
    return owner, np.hstack(parts)


def nonnegative_lasso(x: np.ndarray, atoms: np.ndarray, lam: float, *, gram: np.ndarray | None = None,
                      add: int = 8, tol: float = 1e-7, max_rounds: int = 60) -> tuple[np.ndarray, np.ndarray]:
    """Non-negative lasso codes of the rows of ``x`` ``(N, F)`` over ``atoms`` ``(K, F)``:
    ``min_a 1/2 ||x - a D||^2 + lam * sum(a)``, ``a >= 0`` (the reference's ``mexLasso``, ``pos``,
    ``mode = 2``), returned sparse as ``(N, s)`` atom indices and coefficients (unused slots 0).

    The problem is the non-negative quadratic program ``min 1/2 a G a - c a``, ``a >= 0`` with
    ``G = D D^T`` and ``c = D x - lam``, solved by Lawson and Hanson's active-set method batched
    over the rows: the passive (non-zero) set of each row is solved exactly
    (``a_P = G_PP^-1 c_P``, one batched ``solve`` for all rows); a row whose solution has a
    negative entry steps back to the boundary and drops it; otherwise up to ``add`` atoms with
    the largest positive gradient ``w = c - G a = D (x - a D) - lam`` join its set. It stops when
    no row has ``w_k > tol`` on an atom outside its set: the KKT conditions of the optimum.
    Tested against scikit-learn's ``Lasso(positive=True)``.
    """
    x = np.asarray(x, np.float64)
    d = np.asarray(atoms, np.float64)
    n, k = len(x), len(d)
    g = d @ d.T if gram is None else np.asarray(gram, np.float64)
    live = np.diag(g) > 1e-12
    if n == 0 or k == 0 or not live.any():
        return np.zeros((n, 0), np.int64), np.zeros((n, 0), np.float64)
    c_full = x @ d.T - lam                                    # (N, K)
    rows = np.arange(n)
    idx = np.zeros((n, 0), np.int64)                          # the passive sets, padded
    on = np.zeros((n, 0), bool)
    coef = np.zeros((n, 0))
    w = np.where(live[None, :], c_full, -np.inf)              # gradient at a = 0
    for _ in range(max_rounds):
        w[rows[:, None], idx] = np.where(on, -np.inf, w[rows[:, None], idx])
        top = min(add, k)
        cand = np.argpartition(-w, top - 1, axis=1)[:, :top] if top < k else np.tile(np.arange(k), (n, 1))
        gain = w[rows[:, None], cand]
        join = gain > tol
        if not join.any():
            break
        # new slots: the joining candidates (rows that add fewer get dead slots)
        idx = np.hstack([idx, np.where(join, cand, 0)])
        on = np.hstack([on, join])
        coef = np.hstack([coef, np.zeros(cand.shape)])
        # Lawson-Hanson inner loop: solve on the passive set, step back while it goes negative
        todo = np.ones(n, bool)
        for _inner in range(4 * idx.shape[1] + 8):
            r = np.flatnonzero(todo)
            if r.size == 0:
                break
            sub_idx, sub_on, a = idx[r], on[r], coef[r]
            both = sub_on[:, :, None] & sub_on[:, None, :]
            m = np.where(both, g[sub_idx[:, :, None], sub_idx[:, None, :]], 0.0)
            eye = np.eye(idx.shape[1])[None, :, :] * (~sub_on)[:, :, None]
            rhs = np.where(sub_on, c_full[r[:, None], sub_idx], 0.0)
            z = np.linalg.solve(m + eye, rhs[..., None])[..., 0]
            neg = sub_on & (z <= 0)
            fine = ~neg.any(axis=1)
            coef[r[fine]] = np.where(sub_on[fine], z[fine], 0.0)
            todo[r[fine]] = False
            bad = np.flatnonzero(~fine)
            if bad.size:
                ab, zb, nb = a[bad], z[bad], neg[bad]
                with np.errstate(divide="ignore", invalid="ignore"):
                    ratio = np.where(nb, ab / (ab - zb), np.inf)
                step = np.clip(ratio.min(axis=1), 0.0, 1.0)[:, None]
                new = ab + step * (zb - ab)
                hit = nb & (ratio <= step + 1e-12)           # the entries that reached 0 leave
                new = np.where(hit | ~sub_on[bad], 0.0, np.maximum(new, 0.0))
                coef[r[bad]] = new
                on[r[bad]] = sub_on[bad] & ~hit
        # the gradient on every atom: D (x - a D) - lam
        from scipy.sparse import csr_matrix

        code = csr_matrix((np.where(on, coef, 0.0).ravel(), (np.repeat(rows, idx.shape[1]), idx.ravel())),
                          shape=(n, k))
        w = (x - code @ d) @ d.T - lam
        w[:, ~live] = -np.inf
    coef = np.where(on, coef, 0.0)
    return idx, coef


def _octave_of(size: float, layers: int = 3, sigma: float = 1.6) -> int:
    """OpenCV's packed ``KeyPoint.octave`` of a keypoint of diameter ``size``: the pyramid octave
    and layer its detector would give it (``size = 2 sigma 2^(octave + layer / layers)``)."""
    x = math.log2(max(size, 2 * sigma) / (2 * sigma))
    octave, layer = int(math.floor(x)), int(round((x - math.floor(x)) * layers))
    if layer == 0 and octave > 0:
        octave, layer = octave - 1, layers
    return (octave & 255) | (max(layer, 1) << 8)


def sift_at(gray: np.ndarray, points: np.ndarray, *, size: int = 40) -> np.ndarray:
    """``(N, 128)`` float32 OpenCV SIFT descriptors of a uint8 grey image at given ``(row, col)``
    points, keypoint diameter ``size``, orientation 0 (upright, as dense SIFT).

    Each keypoint carries the pyramid octave/layer OpenCV's detector would assign to its size
    (:func:`_octave_of`), so the descriptor is computed on the Gaussian layer of its scale, as
    SIFT does; a bare ``KeyPoint(x, y, 40)`` (octave 0) samples the full-resolution image over
    the 40-pixel window instead, unsmoothed and ~50x slower. Any keypoint OpenCV drops raises
    ``ValueError`` rather than misaligning rows.
    """
    if len(points) == 0:
        return np.zeros((0, 128), np.float32)
    octave = _octave_of(float(size))
    keypoints = [cv2.KeyPoint(float(c), float(r), float(size), -1, 0, octave) for r, c in points]
    kept, desc = cv2.SIFT_create().compute(gray, keypoints)
    if desc is None or len(kept) != len(points):
        raise ValueError(f"OpenCV SIFT dropped {len(points) - len(kept or ())} of {len(points)} keypoints")
    return desc.astype(np.float32)


def region_descriptors(rgb: np.ndarray, regions: np.ndarray, *, step: int = 8,
                       size: int = 16) -> tuple[np.ndarray, np.ndarray]:
    """Dense SIFT of a frame with the region id under each keypoint (0 = none dropped)."""
    gray = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
    pos, desc = dense_sift(gray, step=step, size=size)
    owner = regions[pos[:, 0], pos[:, 1]] if len(pos) else np.zeros(0, int)
    keep = owner > 0
    return owner[keep].astype(np.int32), desc[keep]


def _normalise(desc: np.ndarray) -> np.ndarray:
    x = desc.astype(np.float32)
    n = np.linalg.norm(x, axis=1, keepdims=True)
    return x / np.maximum(n, 1e-6)


@dataclass
class SiftCodebook:
    """A learned SIFT dictionary and the region pooling that uses it.

    ``coding``: ``"omp"`` (``nonzero`` atoms per descriptor, :meth:`encode_sparse`) or
    ``"lasso"`` (:func:`nonnegative_lasso` with weight ``lam``, the ECCV'12 code's).
    ``pooling``: ``"max"`` (max of ``|code|`` per region, L2-normalised) or ``"sum"`` (sum of the
    codes per region, L1-normalised: the ECCV'12 code's, and eq. 4.3's reading in thesis-notes).
    """

    atoms: np.ndarray
    nonzero: int = 3
    coding: str = "omp"
    lam: float = 0.1
    pooling: str = "max"

    @property
    def size(self) -> int:
        return int(self.atoms.shape[0])

    @classmethod
    def learn(cls, descriptors: np.ndarray, *, atoms: int = 64, nonzero: int = 3, max_samples: int = 4000,
              epochs: int = 3, seed: int = 0, alpha: float = 0.5, fit_algorithm: str = "lars",
              coding: str = "omp", pooling: str = "max") -> SiftCodebook:
        """Learn ``atoms`` dictionary atoms from ``(N, 128)`` descriptors.

        Dictionary learning runs ``epochs`` passes of mini-batches over a random subsample of
        ``max_samples`` unit-normalised descriptors (its cost grows with both); ``alpha`` is the
        L1 weight of the learning objective (the ECCV'12 code uses 0.1). ``fit_algorithm`` is
        scikit-learn's lasso solver for the codes during learning: ``"lars"`` (default) or
        ``"cd"`` (coordinate descent: the same objective, about 2x faster at 256 atoms).
        With ``coding="lasso"`` the learning's codes are non-negative too (as the codes it is
        used with) and ``alpha`` is also the coding weight ``lam``.
        """
        import warnings

        from sklearn.decomposition import MiniBatchDictionaryLearning
        from sklearn.exceptions import ConvergenceWarning

        rng = np.random.default_rng(seed)
        x = _normalise(descriptors)
        if len(x) > max_samples:
            x = x[rng.choice(len(x), max_samples, replace=False)]
        n_atoms = max(1, min(atoms, len(x)))
        learner = MiniBatchDictionaryLearning(n_components=n_atoms, alpha=alpha, batch_size=256, max_iter=epochs,
                                              fit_algorithm=fit_algorithm, transform_algorithm="omp",
                                              positive_code=coding == "lasso", random_state=seed)
        with warnings.catch_warnings():  # "cd" warns when a batch's lasso stops short of tol 1e-8
            warnings.simplefilter("ignore", ConvergenceWarning)
            learner.fit(x)
        book = learner.components_.astype(np.float32)
        if n_atoms < atoms:  # too few descriptors: pad with zero atoms so feature sizes are fixed
            book = np.vstack([book, np.zeros((atoms - n_atoms, book.shape[1]), np.float32)])
        return cls(atoms=book, nonzero=nonzero, coding=coding, lam=alpha, pooling=pooling)

    def encode_sparse(self, descriptors: np.ndarray, *, compiled: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """OMP codes of ``(N, 128)`` descriptors as ``(N, s)`` atom indices and coefficients.

        Orthogonal matching pursuit, batched over descriptors: ``s = min(nonzero, live atoms)``
        rounds each pick the live atom most correlated with the residual (``argmax |r . d|``,
        already-picked atoms excluded), then refit all picked atoms by least squares (normal
        equations) and update the residual. The same greedy rule as scikit-learn's
        ``orthogonal_mp_gram``, in its Gram form: with ``b = D x`` and ``G = D D^T`` computed
        once, the residual correlations are ``b - c G_picked`` and the normal equations use
        ``G``'s picked block, so one matrix product codes all descriptors (what makes K = 1000
        atoms affordable). A descriptor whose residual vanishes early gets coefficient 0 for the
        remaining picks. ``compiled``: the picks after the first by the numba kernel (residual
        correlations and argmax in one pass, the same float32 arithmetic: equal bit for bit,
        tested) when numba is available.
        """
        live = np.flatnonzero(np.linalg.norm(self.atoms, axis=1) > 0)
        n = len(descriptors)
        steps = min(self.nonzero, live.size)
        if n == 0 or steps == 0:
            return np.zeros((n, 0), np.int64), np.zeros((n, 0), np.float32)
        x = _normalise(descriptors)
        d32 = np.ascontiguousarray(self.atoms[live], np.float32)
        gram = getattr(self, "_omp_gram", None)
        if gram is None or gram.shape[0] != live.size:
            d = d32.astype(np.float64)
            gram = d @ d.T
            object.__setattr__(self, "_omp_gram", gram)      # derived, not a stored field
            object.__setattr__(self, "_omp_gram32", None)
        gram32 = getattr(self, "_omp_gram32", None)
        if gram32 is None or gram32.shape != gram.shape:
            gram32 = gram.astype(np.float32)
            object.__setattr__(self, "_omp_gram32", gram32)
        # the selection products in float32 (a pick differs from float64's only on a tie within
        # ~1e-7), the least squares in float64
        b = x @ d32.T                                            # (N, K)
        rows = np.arange(n)
        picked = np.zeros((n, steps), np.int64)
        coef = np.zeros((n, 0))
        corr = np.abs(b)
        kernels = compiled_kernels() if compiled else None
        for k in range(steps):
            if k == 0 or kernels is None:
                corr[rows[:, None], picked[:, :k]] = -1.0
                picked[:, k] = np.argmax(corr, axis=1)
            sel = picked[:, : k + 1]
            sub = gram[sel[:, :, None], sel[:, None, :]] + 1e-12 * np.eye(k + 1)
            rhs = b[rows[:, None], sel].astype(np.float64)
            coef = np.linalg.solve(sub, rhs[..., None])[..., 0]
            if k + 1 < steps and kernels is not None:
                # the next pick, fused (the same float32 correlations and argmax; tested)
                kernels.omp_pick(b, gram32, picked, np.ascontiguousarray(coef, np.float32), k + 1)
            elif k + 1 < steps:
                # |b - sum_s c_s G[picked_s]|, accumulated over the picks in order, in place
                c32 = coef.astype(np.float32)
                corr = np.take(gram32, sel[:, 0], axis=0)
                corr *= c32[:, 0, None]
                for s in range(1, k + 1):
                    row = np.take(gram32, sel[:, s], axis=0)
                    row *= c32[:, s, None]
                    corr += row
                np.subtract(b, corr, out=corr)
                np.abs(corr, out=corr)
        return live[picked], coef.astype(np.float32)

    def codes(self, descriptors: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Sparse codes by the book's ``coding``: ``(N, s)`` atom indices and coefficients.

        Lasso codes the descriptors as given (the reference's: each SIFT part is unit-length
        already); OMP unit-normalises them first (:meth:`encode_sparse`).
        """
        if self.coding == "lasso":
            gram = getattr(self, "_gram", None)
            if gram is None or gram.shape[0] != self.size:
                d = self.atoms.astype(np.float64)
                gram = d @ d.T
                object.__setattr__(self, "_gram", gram)       # derived, not a stored field
            idx, val = nonnegative_lasso(descriptors, self.atoms, self.lam, gram=gram)
            return idx, val.astype(np.float32)
        if self.coding == "omp":
            return self.encode_sparse(descriptors)
        raise ValueError(f"unknown SIFT coding {self.coding!r} (expected 'omp' or 'lasso')")

    def encode(self, descriptors: np.ndarray) -> np.ndarray:
        """Dense sparse codes ``(N, atoms)`` by the book's ``coding`` (:meth:`codes`)."""
        idx, val = self.codes(descriptors)
        codes = np.zeros((len(descriptors), self.size), np.float32)
        if idx.size:
            codes[np.arange(len(descriptors))[:, None], idx] = val
        return codes

    def pool(self, owner: np.ndarray, descriptors: np.ndarray, n_regions: int) -> np.ndarray:
        """``(R, atoms)`` region-pooled codes by the book's ``pooling`` (rows for regions without
        keypoints are 0): max of ``|code|`` then L2, or sum of codes then L1."""
        out = np.zeros((n_regions, self.size), np.float32)
        if len(descriptors) == 0:
            return out
        idx, val = self.codes(descriptors)
        if not idx.size:
            return out
        where = (np.repeat(owner - 1, idx.shape[1]), idx.ravel())
        if self.pooling == "sum":
            np.add.at(out, where, val.ravel())
            total = np.abs(out).sum(axis=1, keepdims=True)
            return out / np.maximum(total, 1e-9)
        np.maximum.at(out, where, np.abs(val).ravel())
        norm = np.linalg.norm(out, axis=1, keepdims=True)
        return out / np.maximum(norm, 1e-9)
