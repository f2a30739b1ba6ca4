"""Transition potentials of thesis section 4.5: a spatially varying Potts model (eqs. 4.4-4.5).

.. math::

   \\psi_{ij}(y_i, y_j) = \\eta(i, j)\\,[y_i \\ne y_j], \\qquad
   \\eta(i, j) = \\eta_0\\, e^{-\\alpha \\max(|I(i) - I(j)| - t,\\ 0)}, \\quad \\eta_0 = 100

=================  ===========================================================================
variant            eta on a pixel pair (i, j)
=================  ===========================================================================
``none``           1
``rgb``            eq. 4.5 on the grey intensity in [0, 1] (OpenCV RGB->grey / 255), alpha 40, t 0.04
``depth``          eq. 4.5 on depth in metres, alpha 30, t 0.1
``rgb-depth``      ``beta eta_rgb + (1 - beta) eta_depth``, beta 0.8
``sp``             1 across a superpixel boundary, eta0 inside a superpixel
``sp-rgb``         eq. 4.5 on ``|I(i) - I(j)| * boundary(i, j)`` (rgb)
``sp-depth``       eq. 4.5 on ``|D(i) - D(j)| * boundary(i, j)`` (depth)
=================  ===========================================================================

The thesis gives neither the intensity scale nor the depth units (thesis-notes.md); [0, 1]
intensity and metres are our reading. Depth holes (NaN, when no filled depth exists) count as no
depth difference. Pairs are the edges of :func:`nyud.baselines.inference.potts.grid_edges`
(4-connected by default); with 8-connectivity the diagonal pairs' weights are divided by sqrt 2
(their length), our choice. The superpixel boundary mask uses S_RGBD.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

from nyud.baselines.inference.potts import GRID_OFFSETS, grid_pairs


@dataclass(frozen=True)
class TransitionConfig:
    eta0: float = 100.0
    rgb_alpha: float = 40.0
    rgb_threshold: float = 0.04
    depth_alpha: float = 30.0
    depth_threshold: float = 0.1
    beta: float = 0.8
    connectivity: int = 4


def eta(gradient: np.ndarray, *, alpha: float, threshold: float, eta0: float) -> np.ndarray:
    """Eq. 4.5: ``eta0 * exp(-alpha * max(gradient - t, 0))``.

    >>> float(eta(np.array(0.14), alpha=40.0, threshold=0.04, eta0=100.0))  # 100 e^-4
    1.8315638888734178
    """
    return eta0 * np.exp(-alpha * np.maximum(np.asarray(gradient, np.float64) - threshold, 0.0))


def intensity(rgb: np.ndarray) -> np.ndarray:
    """Grey intensity in [0, 1] (OpenCV's RGB -> grey weights)."""
    return cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY).astype(np.float64) / 255.0


def pair_differences(image: np.ndarray, connectivity: int) -> np.ndarray:
    """``|I(i) - I(j)|`` per grid edge (NaN differences -> 0)."""
    parts = [np.abs(a.astype(np.float64) - b).ravel() for a, b in grid_pairs(image, connectivity=connectivity)]
    return np.nan_to_num(np.concatenate(parts), nan=0.0)


def boundary_mask(superpixels: np.ndarray, connectivity: int) -> np.ndarray:
    """1.0 for grid edges joining two superpixels, 0.0 inside one."""
    return np.concatenate([(a != b).ravel() for a, b in grid_pairs(superpixels, connectivity=connectivity)]
                          ).astype(np.float64)


def _diagonal_scale(shape: tuple[int, int], connectivity: int) -> np.ndarray:
    h, w = shape
    scale = [np.full((h - dr) * (w - abs(dc)), 1.0 / np.hypot(dr, dc)) for dr, dc in GRID_OFFSETS[connectivity]]
    return np.concatenate(scale)


@dataclass(frozen=True)
class EdgeInputs:
    """What the variants read: grey intensity [0, 1], depth (m), superpixels (S_RGBD)."""

    intensity: np.ndarray
    depth: np.ndarray
    superpixels: np.ndarray


def _none(x: EdgeInputs, c: TransitionConfig) -> np.ndarray:
    return np.ones(len(pair_differences(x.intensity, c.connectivity)))


def _rgb(x: EdgeInputs, c: TransitionConfig, mask: np.ndarray | float = 1.0) -> np.ndarray:
    g = pair_differences(x.intensity, c.connectivity) * mask
    return eta(g, alpha=c.rgb_alpha, threshold=c.rgb_threshold, eta0=c.eta0)


def _depth(x: EdgeInputs, c: TransitionConfig, mask: np.ndarray | float = 1.0) -> np.ndarray:
    g = pair_differences(x.depth, c.connectivity) * mask
    return eta(g, alpha=c.depth_alpha, threshold=c.depth_threshold, eta0=c.eta0)


def _rgb_depth(x: EdgeInputs, c: TransitionConfig) -> np.ndarray:
    return c.beta * _rgb(x, c) + (1.0 - c.beta) * _depth(x, c)


def _sp(x: EdgeInputs, c: TransitionConfig) -> np.ndarray:
    return np.where(boundary_mask(x.superpixels, c.connectivity) > 0, 1.0, c.eta0)


def _sp_rgb(x: EdgeInputs, c: TransitionConfig) -> np.ndarray:
    return _rgb(x, c, boundary_mask(x.superpixels, c.connectivity))


def _sp_depth(x: EdgeInputs, c: TransitionConfig) -> np.ndarray:
    return _depth(x, c, boundary_mask(x.superpixels, c.connectivity))


#: variant name -> eta per grid edge (before the diagonal scaling)
VARIANTS: dict[str, Callable[[EdgeInputs, TransitionConfig], np.ndarray]] = {
    "none": _none, "rgb": _rgb, "depth": _depth, "rgb-depth": _rgb_depth,
    "sp": _sp, "sp-rgb": _sp_rgb, "sp-depth": _sp_depth,
}


def edge_weights(variant: str, inputs: EdgeInputs, config: TransitionConfig = TransitionConfig()) -> np.ndarray:
    """``(E,)`` Potts weights eta(i, j) of ``variant`` in ``grid_edges`` order (module docstring)."""
    if variant not in VARIANTS:
        raise ValueError(f"unknown transition variant {variant!r}; one of {sorted(VARIANTS)}")
    weights = VARIANTS[variant](inputs, config)
    if config.connectivity == 8:
        weights = weights * _diagonal_scale(inputs.intensity.shape[:2], 8)
    return weights
