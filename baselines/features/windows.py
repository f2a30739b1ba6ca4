"""Region windows for CNN features, exactly as thesis section 5.9.3 prepares them.

For each region mask (one object instance, or one node of a segmentation tree):

1. the tight bounding box of the mask, rows ``r0..r1`` and columns ``c0..c1`` (inclusive), of
   height ``h = r1 − r0 + 1`` and width ``w = c1 − c0 + 1``;
2. a margin of 10 % of the height and width: the box grows by ``0.1 h`` at the top and at the
   bottom and by ``0.1 w`` at the left and at the right (the thesis says "a small margin (10% of
   the height and width of the mask)"; nyud reads it as per side);
3. a box still smaller than 140 px in a dimension is grown to 140 px in that dimension, about
   the same centre ("if the bounding box is smaller than 140×140, we use a 140×140 bounding
   box");
4. at training time also the box scaled by 1.1, 1.3, 1.5 and 1.7 about its centre, and the
   horizontal reflection of every window;
5. the window is cut out (pixels outside the image take the fill colour, see below) and resized
   to 244×244 (as printed; bilinear, OpenCV);
6. regions whose tight box is smaller than 20×20 (both sides under 20 px) are skipped.

Masking (section 5.8), applied to the whole image before cutting:

- ``"normal"``: none;
- ``"masked"`` (Girshick et al.'s masking, [13]): pixels outside the mask take the mean colour,
  so they are zero after mean subtraction;
- ``"blurred"`` (mask-blurred windows): a blur whose radius grows with the Euclidean distance to
  the mask: ``σ(d) = min(d / blur_rate, blur_max)``, interpolated between Gaussian-blurred copies
  at ``σ ∈ {0, 1, 2, 4, 8, 16}``; pixels on the mask stay sharp.

Box coordinates are floats; the cut-out samples the box's pixel area exactly (an affine warp of
the box ``[x0, x1) × [y0, y1)`` onto the 244×244 grid).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import cv2
import numpy as np
from scipy import ndimage as ndi

from nyud.errors import ValidationError

MASKINGS = ("normal", "masked", "blurred")
WINDOW_SIZE = 244
MIN_BOX = 140
MIN_REGION = 20
MARGIN = 0.1
TRAIN_SCALES = (1.1, 1.3, 1.5, 1.7)
BLUR_SIGMAS = (0.0, 1.0, 2.0, 4.0, 8.0, 16.0)


@dataclass(frozen=True)
class WindowConfig:
    """Window settings (defaults: section 5.9.3)."""

    size: int = WINDOW_SIZE
    min_box: int = MIN_BOX
    min_region: int = MIN_REGION
    margin: float = MARGIN
    train_scales: tuple[float, ...] = TRAIN_SCALES
    blur_rate: float = 4.0
    blur_max: float = 16.0


@dataclass(frozen=True)
class Box:
    """A window box in pixel coordinates: ``[x0, x1) × [y0, y1)`` (floats)."""

    x0: float
    y0: float
    x1: float
    y1: float

    @property
    def width(self) -> float:
        return self.x1 - self.x0

    @property
    def height(self) -> float:
        return self.y1 - self.y0

    def scaled(self, factor: float) -> Box:
        cx, cy = (self.x0 + self.x1) / 2, (self.y0 + self.y1) / 2
        hw, hh = self.width * factor / 2, self.height * factor / 2
        return Box(cx - hw, cy - hh, cx + hw, cy + hh)


def tight_box(mask: np.ndarray) -> tuple[int, int, int, int] | None:
    """``(r0, r1, c0, c1)`` inclusive bounds of a mask, None if it is empty."""
    rows = np.flatnonzero(np.any(mask, axis=1))
    if rows.size == 0:
        return None
    cols = np.flatnonzero(np.any(mask, axis=0))
    return int(rows[0]), int(rows[-1]), int(cols[0]), int(cols[-1])


def region_box(mask: np.ndarray, config: WindowConfig = WindowConfig()) -> Box | None:
    """Steps 1-3 and 6 of the module docstring: the window box of a region, None if skipped."""
    bounds = tight_box(np.asarray(mask, dtype=bool))
    if bounds is None:
        return None
    r0, r1, c0, c1 = bounds
    h, w = r1 - r0 + 1, c1 - c0 + 1
    if h < config.min_region and w < config.min_region:
        return None
    x0, x1 = c0 - config.margin * w, c1 + 1 + config.margin * w
    y0, y1 = r0 - config.margin * h, r1 + 1 + config.margin * h
    if x1 - x0 < config.min_box:
        cx = (x0 + x1) / 2
        x0, x1 = cx - config.min_box / 2, cx + config.min_box / 2
    if y1 - y0 < config.min_box:
        cy = (y0 + y1) / 2
        y0, y1 = cy - config.min_box / 2, cy + config.min_box / 2
    return Box(x0, y0, x1, y1)


_LEVELS: dict = {}  # the last image's blurred copies (one entry)


def blur_levels(img: np.ndarray) -> np.ndarray:
    """``(L, H, W, 3)`` float32: ``img`` Gaussian-blurred at each of :data:`BLUR_SIGMAS` (σ = 0:
    the image). They do not depend on the mask, so the copies of the last image (recognised by
    a digest of its bytes) are reused for its next region: one set of blurs per image, not per
    region."""
    img = np.ascontiguousarray(img, dtype=np.float32)
    key = (img.shape, hashlib.blake2b(img.tobytes(), digest_size=16).digest())
    levels = _LEVELS.get(key)
    if levels is None:
        levels = np.stack([img if s == 0 else cv2.GaussianBlur(img, (0, 0), s) for s in BLUR_SIGMAS])
        _LEVELS.clear()
        _LEVELS[key] = levels
    return levels


def mask_image(image: np.ndarray, mask: np.ndarray, masking: str, *, mean: np.ndarray | None = None,
               config: WindowConfig = WindowConfig()) -> np.ndarray:
    """The image with one region's masking applied (module docstring); float32 ``(H, W, 3)``."""
    if masking not in MASKINGS:
        raise ValueError(f"masking must be one of {MASKINGS}, got {masking!r}")
    img = np.asarray(image, dtype=np.float32)
    if masking == "normal":
        return img
    mask = np.asarray(mask, dtype=bool)
    if masking == "masked":
        fill = img.reshape(-1, img.shape[-1]).mean(axis=0) if mean is None else np.asarray(mean, np.float32)
        return np.where(mask[..., None], img, fill[None, None, :]).astype(np.float32)
    dist = ndi.distance_transform_edt(~mask)
    sigma = np.minimum(dist / config.blur_rate, config.blur_max)
    sig = np.asarray(BLUR_SIGMAS)
    upper = np.clip(np.searchsorted(sig, sigma, side="left"), 1, len(sig) - 1)
    lower = upper - 1
    t = ((sigma - sig[lower]) / (sig[upper] - sig[lower]))[..., None].astype(np.float32)
    stack = blur_levels(img)  # (L, H, W, 3)
    rr, cc = np.indices(mask.shape)
    out = (1 - t) * stack[lower, rr, cc] + t * stack[upper, rr, cc]
    return out.astype(np.float32)


def cut_window(image: np.ndarray, box: Box, *, size: int = WINDOW_SIZE, flip: bool = False,
               fill: np.ndarray | None = None) -> np.ndarray:
    """The box resampled to ``size × size`` (float32 ``(size, size, 3)``), optionally mirrored.

    Pixels outside the image take ``fill`` (default the image's mean colour).
    """
    img = np.asarray(image, dtype=np.float32)
    fill = img.reshape(-1, img.shape[-1]).mean(axis=0) if fill is None else np.asarray(fill, np.float32)
    sx, sy = size / box.width, size / box.height
    # output pixel centre (u + 0.5) maps to input x0 + (u + 0.5) / sx; OpenCV samples centres at
    # integer coordinates, hence the -0.5 on both sides
    matrix = np.array([[sx, 0.0, -box.x0 * sx + 0.5 * sx - 0.5],
                       [0.0, sy, -box.y0 * sy + 0.5 * sy - 0.5]])
    out = cv2.warpAffine(img, matrix, (size, size), flags=cv2.INTER_LINEAR,
                         borderMode=cv2.BORDER_CONSTANT, borderValue=[float(v) for v in fill])
    return out[:, ::-1].copy() if flip else out


def region_windows(image: np.ndarray, mask: np.ndarray, masking: str = "masked", *, train: bool = False,
                   mean: np.ndarray | None = None, image_mean: np.ndarray | None = None,
                   config: WindowConfig = WindowConfig()) -> np.ndarray:
    """All windows of one region: ``(N, size, size, 3)`` float32, N = 0 when it is skipped.

    At test time one window; with ``train`` the box at scales 1 and ``config.train_scales``,
    each also mirrored (``2 (1 + len(train_scales))`` windows). ``mean``: the masking's fill
    colour (default: the image's mean colour; outside the image, the masked image's mean);
    ``image_mean``: the image's mean colour when the caller knows it (saves a pass over the
    image per region).
    """
    image = np.asarray(image)
    if image.ndim != 3 or image.shape[:2] != np.shape(mask):
        raise ValidationError("image and mask differ in size", field="mask",
                              expected=image.shape[:2], got=np.shape(mask))
    box = region_box(mask, config)
    if box is None:
        return np.zeros((0, config.size, config.size, 3), np.float32)
    scales = (1.0, *config.train_scales) if train else (1.0,)
    flips = (False, True) if train else (False,)
    if masking == "blurred":  # its fill is the mean of the whole blurred image: no crop
        img = mask_image(image, mask, masking, mean=mean, config=config)
        fill = img.reshape(-1, 3).mean(axis=0) if mean is None else np.asarray(mean, np.float32)
        return np.stack([cut_window(img, box.scaled(s), size=config.size, flip=f, fill=fill)
                         for s in scales for f in flips])
    # "normal" / "masked": only the pixels under the largest box are sampled, so the masking and
    # the warp work on that crop (a 2 px border keeps every bilinear neighbour); the fill of
    # pixels outside the image is the masked image's mean, from sums (same values, up to
    # float rounding, as masking the whole image)
    big = box.scaled(max((1.0, *config.train_scales)))  # (one crop at test and training time)
    h, w = mask.shape
    r0, r1 = max(0, int(np.floor(big.y0)) - 2), min(h, int(np.ceil(big.y1)) + 2)
    c0, c1 = max(0, int(np.floor(big.x0)) - 2), min(w, int(np.ceil(big.x1)) + 2)
    if mean is not None:
        image_mean = np.asarray(mean, np.float32)
    elif image_mean is None:
        image_mean = np.asarray(image, np.float32).reshape(-1, image.shape[-1]).mean(axis=0)
    image_mean = np.asarray(image_mean, np.float32)
    crop_mask = np.asarray(mask, bool)[r0:r1, c0:c1]  # (the whole mask: it lies in its box)
    crop = mask_image(np.asarray(image[r0:r1, c0:c1], np.float32), crop_mask, masking, mean=image_mean,
                      config=config)
    if mean is not None:
        fill = image_mean
    elif masking == "masked":
        inside = np.asarray(image)[r0:r1, c0:c1][crop_mask].sum(axis=0, dtype=np.float64)
        fill = ((inside + (h * w - crop_mask.sum()) * image_mean.astype(np.float64)) / (h * w)).astype(np.float32)
    else:
        fill = image_mean
    out = [cut_window(crop, _shifted(box.scaled(s), -c0, -r0), size=config.size, flip=f, fill=fill)
           for s in scales for f in flips]
    return np.stack(out)


def _shifted(box: Box, dx: float, dy: float) -> Box:
    return Box(box.x0 + dx, box.y0 + dy, box.x1 + dx, box.y1 + dy)
