"""Sensor models: the Kinect's raw 11-bit depth and the webcam's RGB.

Depth (thesis section 3.2.1 and 3.2.4; nyu-formats.md section 3). The true depth ``Z`` along the
IR camera's axis becomes the raw value through the inverse of the toolbox's conversion
``Z = 351.3 / (1092.5 - raw)``::

    raw = round(1092.5 - 351.3 / Z + n),   n ~ N(0, sigma_raw)

so quantisation and noise live in the disparity domain: one raw step is ``Z^2 / 351.3`` metres
(about 1 mm at 0.6 m, 4.6 cm at 4 m) and the depth noise grows with ``Z^2``. Raw 2047 ("no
measurement") is written outside the range limits, where the projector cannot see the surface
(shadows on the left of objects, the projector being 7.5 cm to the right), on transparent,
dark (low albedo) and mirror-like specular surfaces, at grazing incidence, in the sensor's
invalid 8 right-most columns and in sparse speckle. Flying pixels (a mix of foreground and
background depth) appear at depth edges.

RGB: exposure, a gamma response, motion blur along the image motion during the exposure,
vignetting and signal-dependent noise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from nyud.records import RAW_DEPTH_INVALID
from nyud.synth.render import Hits, SceneRenderer
from nyud.synth.shadows import shadow_candidates


@dataclass(frozen=True)
class DepthModel:
    """Parameters of the raw-depth simulation (``noise=False`` gives the pure quantiser)."""

    param1: float = 351.3
    param2: float = 1092.5
    min_range: float = 0.5
    max_range: float = 8.0
    sigma_raw: float = 0.45
    noise: bool = True
    shadows: bool = True
    material_holes: bool = True
    flying_pixels: bool = True
    flying_rate: float = 0.35
    grazing_cos: float = 0.08
    invalid_right_columns: int = 8
    speckle_rate: float = 0.002
    baseline: float = 0.075

    def quantise(self, z: np.ndarray, noise: np.ndarray | float = 0.0) -> np.ndarray:
        """``round(param2 - param1 / Z + noise)`` as float (before range checks)."""
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.round(self.param2 - self.param1 / z + noise)


def _blobs(rng: np.random.Generator, shape: tuple[int, int], cell: int = 8) -> np.ndarray:
    """A smooth random field in [0, 1] (clumpy holes rather than salt-and-pepper)."""
    import cv2

    coarse = rng.random((shape[0] // cell + 2, shape[1] // cell + 2)).astype(np.float32)
    big = cv2.resize(coarse, (coarse.shape[1] * cell, coarse.shape[0] * cell), interpolation=cv2.INTER_LINEAR)
    return big[cell: cell + shape[0], cell: cell + shape[1]]


def raw_depth(renderer: SceneRenderer, hits: Hits, projector: np.ndarray, rng: np.random.Generator,
              model: DepthModel = DepthModel()) -> np.ndarray:
    """Simulate the raw 11-bit depth image of the IR camera from its ray-cast ``hits``.

    Parameters
    ----------
    hits
        Hits of the raw (distorted) IR camera rays.
    projector
        World position of the IR projector.
    """
    import cv2

    z = hits.z.astype(np.float64)
    hit = np.isfinite(z)
    shape = z.shape
    if model.flying_pixels:
        zf = np.where(hit, hits.z, np.float32(50.0))
        k = np.ones((3, 3), np.uint8)
        zmax, zmin = cv2.dilate(zf, k), cv2.erode(zf, k)
        edge = np.flatnonzero((hit & ((zmax - zmin) > 0.05 * zf) & (zmax < 49)).ravel())
        fly = edge[rng.random(edge.size) < model.flying_rate]
        mixw = rng.uniform(0.2, 0.8, fly.size)
        flat = z.ravel()
        flat[fly] = zmin.ravel()[fly] + mixw * (zmax.ravel()[fly] - zmin.ravel()[fly])
    noise = _gaussian(rng, shape) * np.float32(model.sigma_raw) if model.noise else 0.0
    raw = model.quantise(z, noise)
    invalid = ~((z >= model.min_range) & (z <= model.max_range) & (raw >= 0) & (raw < model.param2 - 1))
    if model.shadows:
        # the exact ray test on a provable superset of the shadowed pixels (nyud.synth.shadows)
        candidates = shadow_candidates(renderer.casters, hits, projector, ~invalid)
        invalid |= renderer.occluded_from(hits, projector, candidates)
    ids = hits.object_ids
    if model.material_holes:
        invalid |= renderer.transparent[ids]
        dark = renderer.dark[ids]
        if dark.any():
            invalid |= dark & (_blobs(rng, shape) < 0.8)
        spec = renderer.specular[ids]
        invalid |= spec >= 0.9  # mirrors reflect the pattern away
        shiny = (spec >= 0.5) & (spec < 0.9)
        if shiny.any():
            invalid |= shiny & ((hits.cos_incidence > 0.97) | (_blobs(rng, shape, 16) < 0.25))
        invalid |= hits.cos_incidence < model.grazing_cos
        speckle = rng.integers(0, z.size, rng.binomial(z.size, model.speckle_rate))
        invalid.ravel()[speckle] = True
    if model.invalid_right_columns:
        invalid[:, -model.invalid_right_columns:] = True
    raw[invalid] = RAW_DEPTH_INVALID
    return raw.astype(np.uint16)


@dataclass(frozen=True)
class RgbModel:
    """Webcam response: exposure scale, gamma, noise levels, vignetting strength."""

    exposure: float = 1.0
    gamma: float = 2.2
    read_noise: float = 1.5
    shot_noise: float = 0.25
    vignetting: float = 0.25
    noise: bool = True


def motion_blur_kernel(dx: float, dy: float) -> np.ndarray | None:
    """Normalised line kernel for an image motion of ``(dx, dy)`` pixels, or None below 1.5 px."""
    length = float(np.hypot(dx, dy))
    if length < 1.5:
        return None
    import cv2

    size = int(np.ceil(length)) | 1
    kernel = np.zeros((size, size), np.float32)
    c = size // 2
    ux, uy = dx / length, dy / length
    cv2.line(kernel, (int(round(c - ux * length / 2)), int(round(c - uy * length / 2))),
             (int(round(c + ux * length / 2)), int(round(c + uy * length / 2))), 1.0, 1, cv2.LINE_AA)
    return kernel / kernel.sum()


_VIGNETTE: dict[tuple[int, int, float, float], np.ndarray] = {}
_GAMMA: dict[float, np.ndarray] = {}
_LUT_SIZE = 4096


def _vignette(h: int, w: int, strength: float, exposure: float = 1.0) -> np.ndarray:
    """``exposure * (1 - strength r^2)`` per pixel (float32), repeated over 3 channels (cached)."""
    key = (h, w, strength, exposure)
    if key not in _VIGNETTE:
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
        r2 = ((xx - w / 2) ** 2 + (yy - h / 2) ** 2) / ((w / 2) ** 2 + (h / 2) ** 2)
        gain = np.float32(exposure) * (1 - strength * r2).astype(np.float32)
        if len(_VIGNETTE) > 8:
            _VIGNETTE.clear()
        _VIGNETTE[key] = np.ascontiguousarray(np.repeat(gain[..., None], 3, axis=2))
    return _VIGNETTE[key]


def _gamma_lut(gamma: float) -> np.ndarray:
    if gamma not in _GAMMA:
        _GAMMA[gamma] = ((np.arange(_LUT_SIZE, dtype=np.float64) / (_LUT_SIZE - 1)) ** (1 / gamma) * 255).astype(np.float32)
    return _GAMMA[gamma]


def _gaussian(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    """Standard normal float32 noise via OpenCV's generator seeded from ``rng`` (3x faster).

    ``cv2.randn`` uses a per-thread generator; seeding it from ``rng`` right before the call keeps
    the output a deterministic function of ``rng``.
    """
    import cv2

    out = np.empty(shape, np.float32)
    cv2.setRNGSeed(int(rng.integers(0, 2**31 - 1)))
    channels = shape[-1] if len(shape) == 3 else 1
    cv2.randn(out, (0.0,) * channels, (1.0,) * channels)
    return out


def rgb_image(radiance: np.ndarray, rng: np.random.Generator, model: RgbModel = RgbModel(),
              blur: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """Camera response: exposure, vignetting, motion blur, gamma, noise; returns uint8 RGB.

    ``value = 255 * clip(exposure * vignette * radiance, 0, 1) ** (1 / gamma) + n`` with
    ``n ~ N(0, read + shot * sqrt(value))``; the gamma curve is a 4096-entry table.
    """
    import cv2

    h, w = radiance.shape[:2]
    # in-place float32 arithmetic throughout: this runs for every RGB frame
    img = cv2.multiply(np.ascontiguousarray(radiance, np.float32), _vignette(h, w, model.vignetting, model.exposure))
    kernel = motion_blur_kernel(*blur)
    if kernel is not None:
        img = cv2.filter2D(img, -1, kernel, borderType=cv2.BORDER_REFLECT)
    gauss = _gaussian(rng, img.shape) if model.noise else None
    out = np.empty(img.shape, np.uint8)
    _respond(img.reshape(-1), _gamma_lut(model.gamma), gauss.reshape(-1) if gauss is not None else img.reshape(-1),
             gauss is not None, np.float32(model.shot_noise), np.float32(model.read_noise), out.reshape(-1))
    return out


@numba.njit(cache=True, nogil=True, boundscheck=False, error_model="numpy")
def _respond(img, lut, gauss, noise, shot, read, out):  # pragma: no cover - compiled
    """Per value, in float32: the table index ``trunc(clip(v (N - 1) + 0.5, 0.5, N - 0.5))`` (=
    ``round(clip(v, 0, 1) (N - 1))``), ``g = lut[index]``, ``g += n (read + shot sqrt(g))`` with the
    standard normal ``n`` when ``noise``, then ``uint8(clip(g + 0.5, 0, 255))``."""
    scale = np.float32(lut.size - 1)
    lo, hi = np.float32(0.5), np.float32(lut.size - 0.5)
    half, top, zero = np.float32(0.5), np.float32(255.0), np.float32(0.0)
    if noise:
        for k in range(img.size):
            g = lut[np.int32(min(max(img[k] * scale + half, lo), hi))]
            g += ((np.sqrt(g) * shot) + read) * gauss[k]
            out[k] = np.uint8(np.int32(min(max(g + half, zero), top)))
    else:
        for k in range(img.size):
            g = lut[np.int32(min(max(img[k] * scale + half, lo), hi))]
            out[k] = np.uint8(np.int32(min(max(g + half, zero), top)))
