"""Boundary-band error of binary extent images (thesis section 8.5.1; trimap evaluation of
Kohli, Ladický and Torr, "Robust higher order potentials", CVPR 2008 — the thesis's [22]).

Only pixels near the true boundary are evaluated, for a range of band widths: a pixel ``p`` is
in the band of width ``w`` when its Euclidean distance to the nearest *boundary pixel* is below
``w``, a boundary pixel being one with a 4-neighbour of the other class in the target (both
sides of the contour; distance 0). ``w = 1`` is therefore the two-pixel-wide strip along the
contour, and the band grows by one pixel on each side per unit of ``w``::

    error(w) = |{p in band(w): prediction_p != target_p}| / |band(w)|

An image without boundary has empty bands (error NaN; nothing is counted). Over a dataset the
error and band counts are summed (pooled) — integers, so merging is exact.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy import ndimage

from nyud.errors import ValidationError

DEFAULT_WIDTHS = (1, 2, 3, 4, 6, 8, 10, 12, 16, 20)


def _binary(x: np.ndarray, name: str) -> np.ndarray:
    x = np.asarray(x)
    if x.ndim != 2:
        raise ValidationError("extent images are 2-D", field=name, expected="(H, W)", got=x.shape)
    if x.dtype != bool:
        values = np.unique(x)
        if not np.all(np.isin(values, (0, 1))):
            raise ValidationError("extent images are binary", field=name, expected="0 or 1",
                                  got=values[~np.isin(values, (0, 1))][:5].tolist())
        x = x.astype(bool)
    return x


def boundary_pixels(target: np.ndarray) -> np.ndarray:
    """Pixels with a 4-neighbour of the other class (both sides of the contour)."""
    t = _binary(target, "target")
    edge = np.zeros_like(t)
    dv = t[1:, :] != t[:-1, :]
    dh = t[:, 1:] != t[:, :-1]
    edge[1:, :] |= dv
    edge[:-1, :] |= dv
    edge[:, 1:] |= dh
    edge[:, :-1] |= dh
    return edge


def boundary_distance(target: np.ndarray) -> np.ndarray:
    """Exact Euclidean distance of every pixel to the nearest boundary pixel (inf if none)."""
    edge = boundary_pixels(target)
    if not edge.any():
        return np.full(edge.shape, np.inf)
    return ndimage.distance_transform_edt(~edge)


def _check_widths(widths: Sequence[int]) -> np.ndarray:
    """``widths`` as a 1-D float64 array of positive integers, else :class:`ValidationError`."""
    try:
        values = np.asarray(widths, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValidationError("band widths are positive integers", field="widths",
                              expected="e.g. (1, 2, 4, 8)", got=widths) from None
    if values.ndim != 1 or not values.size or not np.all(np.isfinite(values)) \
            or np.any(values <= 0) or np.any(values != np.round(values)):
        got = list(widths) if values.ndim == 1 else widths
        raise ValidationError("band widths are positive integers", field="widths",
                              expected="e.g. (1, 2, 4, 8)", got=got)
    return values


def band_counts(prediction: np.ndarray, target: np.ndarray,
                widths: Sequence[int] = DEFAULT_WIDTHS) -> tuple[np.ndarray, np.ndarray]:
    """``(errors, band_sizes)`` int64 per width of one image.

    Raises
    ------
    ValidationError
        The images are not binary 2-D arrays of one size, or a width is not a positive integer.
    """
    p, t = _binary(prediction, "prediction"), _binary(target, "target")
    if p.shape != t.shape:
        raise ValidationError("prediction and target differ in size", field="prediction",
                              expected=t.shape, got=p.shape)
    widths = _check_widths(widths)
    dist = boundary_distance(t).ravel()
    wrong = (p != t).ravel()
    finite = np.isfinite(dist)
    d, e = dist[finite], wrong[finite]
    order = np.argsort(d, kind="stable")
    d, e = d[order], e[order]
    cum_err = np.concatenate([[0], np.cumsum(e, dtype=np.int64)])
    n_in = np.searchsorted(d, widths, side="left")  # distance < w
    return cum_err[n_in].astype(np.int64), n_in.astype(np.int64)


def boundary_band_error(prediction: np.ndarray, target: np.ndarray,
                        widths: Sequence[int] = DEFAULT_WIDTHS) -> dict[int, float]:
    """Pixel error rate in the band of each width around the true boundary (one image)."""
    errors, sizes = band_counts(prediction, target, widths)
    return {int(w): (float(e / s) if s else float("nan")) for w, e, s in zip(widths, errors, sizes)}


class BoundaryBandAccumulator:
    """Pools band errors over images: ``Σ errors / Σ band pixels`` per width."""

    def __init__(self, widths: Sequence[int] = DEFAULT_WIDTHS) -> None:
        self.widths = tuple(int(w) for w in widths)
        self.errors = np.zeros(len(self.widths), dtype=np.int64)
        self.sizes = np.zeros(len(self.widths), dtype=np.int64)
        self.images = 0

    def update(self, prediction: np.ndarray, target: np.ndarray) -> dict[int, float]:
        errors, sizes = band_counts(prediction, target, self.widths)
        self.add(errors, sizes)
        return {w: (float(e / s) if s else float("nan")) for w, e, s in zip(self.widths, errors, sizes)}

    def add(self, errors: np.ndarray, sizes: np.ndarray) -> None:
        self.errors += errors
        self.sizes += sizes
        self.images += 1

    def merge(self, other: BoundaryBandAccumulator) -> BoundaryBandAccumulator:
        if other.widths != self.widths:
            raise ValueError("cannot merge boundary-band accumulators with different widths")
        self.errors += other.errors
        self.sizes += other.sizes
        self.images += other.images
        return self

    def compute(self) -> dict:
        """``{"boundary_band_error": {width: error}}`` (width keys as strings for JSON)."""
        return {"boundary_band_error": {
            str(w): (float(e / s) if s else None) for w, e, s in zip(self.widths, self.errors, self.sizes)}}
