"""Depth-to-RGB registration exactly as the NYU toolbox's ``project_depth_map.m`` does it.

Thesis section 3.2.1: the depth map is aligned to the RGB image with the calibrated intrinsics
and extrinsics of the two cameras. The toolbox's construction of the published ``rawDepths``
(nyu-formats.md sections 2-5) is reproduced step by step, quirks included:

1. RGB: every channel undistorted with the RGB intrinsics (:func:`undistort_image`, white
   border), rounded to uint8 as MATLAB's ``uint8`` does (half away from zero, saturating).
2. Noise mask: pixels equal to the frame's maximum raw value (normally 2047), scaled to 255 and
   *undistorted* with the depth intrinsics (white border, so the border counts as noise), then
   ``> 0``.
3. Depth: the raw values undistorted with :func:`undistort_depth`, passing that (already
   undistorted) noise mask as the mask of *source* pixels - literally what the toolbox does.
4. ``raw < 600`` and noise pixels become 2047; raw to metres ``351.3 / (1092.5 - raw)``
   clipped to ``[0, 10]`` (0 = invalid; section 3).
5. Back-projection with **1-based** pixel coordinates: ``X = (x - c_x) Z / f_x``,
   ``Y = (y - c_y) Z / f_y`` (the undistortion above is 0-based).
6. ``P_rgb = R P + T`` with ``R`` and ``T`` taken literally from
   :class:`~nyud.camera.CameraParams` (for NYU V2: ``R = inv(-M')``, det -1, and
   ``T = [t_x, t_z, t_y]``).
7. Projection ``x = X f_x / Z + c_x``, ``y = Y f_y / Z + c_y``, rounded half away from zero;
   kept if ``0 < x < W`` and ``0 < y < H`` (1-based, so the last column and row are never
   written). Invalid (Z = 0) points are projected too, as in the toolbox (they land at the
   projection of ``T``, normally outside the image).
8. Z-buffer: the points are written in order of decreasing depth (stable, MATLAB linear-index
   order among equal depths), so the *nearest* point wins; the written value is the depth
   camera's ``Z``, not the RGB camera's.
9. Clip to ``[0, 10]``; in nyud the toolbox's 0 = hole becomes NaN.

The result is what the labelled set's ``rawDepths`` holds. :data:`VALID_REGION` is the ECCV'12
projection mask (``get_projection_mask.m``), the 427 x 561 region where every pixel can
receive depth.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nyud.camera import CameraParams, Intrinsics
from nyud.capture.undistort import undistort_depth, undistort_image, undistort_map
from nyud.errors import ValidationError

#: raw values below this are treated as invalid after undistortion (``project_depth_map.m``)
MIN_RAW_DEPTH = 600
#: the toolbox's invalid raw value, written into noise / too-small pixels
TOOLBOX_INVALID_RAW = 2047
#: the ECCV'12 projection mask ``mask(45:471, 41:601)`` in NumPy slices (427 x 561)
VALID_REGION = (slice(44, 471), slice(40, 601))
#: height and width of :data:`VALID_REGION`
VALID_REGION_SHAPE = (427, 561)

MODES = ("toolbox",)


@dataclass
class RegisteredFrame:
    """Depth registered to the undistorted RGB image.

    Attributes
    ----------
    depth
        ``(H, W)`` float32 metres in the RGB image plane, NaN where no depth point landed
        (the toolbox's 0); values are clipped to ``camera.max_depth`` (10 m), which the toolbox
        keeps as a value (its filling code treats exactly 10 as missing).
    rgb
        ``(H, W, 3)`` uint8 undistorted RGB image (white where the undistortion has no source).
    noise_mask
        ``(H, W)`` bool, the undistorted noise mask of step 2 (in the depth image plane).
    """

    depth: np.ndarray
    rgb: np.ndarray
    noise_mask: np.ndarray

    @property
    def valid(self) -> np.ndarray:
        return np.isfinite(self.depth)


# -- small pure steps ---------------------------------------------------------------------------
def matlab_round(values: np.ndarray) -> np.ndarray:
    """MATLAB ``round``: to nearest, halves away from zero (NumPy rounds halves to even)."""
    rounded = np.round(values)
    with np.errstate(invalid="ignore"):
        frac = values - np.trunc(values)
        halves = np.abs(frac) == 0.5
    rounded[halves] = np.trunc(values[halves]) + np.sign(values[halves])
    return rounded


def to_uint8_matlab(values: np.ndarray) -> np.ndarray:
    """MATLAB ``uint8(double)``: round half away from zero and saturate to 0..255."""
    return np.clip(matlab_round(values), 0, 255).astype(np.uint8)


def undistort_rgb(rgb: np.ndarray, intr: Intrinsics) -> np.ndarray:
    """Step 1: undistort each channel of ``rgb`` (border 255) and round to uint8."""
    umap = undistort_map(intr, rgb.shape[:2])
    channels = [undistort_image(rgb[:, :, c], umap, init=255.0) for c in range(rgb.shape[2])]
    return to_uint8_matlab(np.stack(channels, axis=-1))


def depth_noise_mask(raw: np.ndarray, intr: Intrinsics) -> np.ndarray:
    """Step 2: pixels at the frame's maximum raw value, undistorted (border counts as noise)."""
    mask = 255.0 * (raw == raw.max())
    return undistort_image(mask, undistort_map(intr, raw.shape), init=255.0) > 0


def undistort_raw_depth(raw: np.ndarray, intr: Intrinsics, noise_mask: np.ndarray) -> np.ndarray:
    """Steps 3-4: undistorted raw depth (float64), with too-small and noise pixels set to 2047."""
    undistorted = undistort_depth(raw.astype(np.float64), undistort_map(intr, raw.shape), noise_mask)
    undistorted[undistorted < MIN_RAW_DEPTH] = TOOLBOX_INVALID_RAW
    undistorted[noise_mask] = TOOLBOX_INVALID_RAW
    return undistorted


def raw_to_metres_toolbox(raw: np.ndarray, camera: CameraParams) -> np.ndarray:
    """``depth_rel2depth_abs.m``: ``p1 / (p2 - raw)``, > max_depth -> max_depth, < 0 -> 0."""
    with np.errstate(divide="ignore"):
        metres = camera.depth_param1 / (camera.depth_param2 - raw)
    metres[metres > camera.max_depth] = camera.max_depth
    metres[metres < 0] = 0.0
    return metres


def back_project_1based(depth: np.ndarray, intr: Intrinsics) -> np.ndarray:
    """``depth_plane2depth_world.m``: ``(3, H*W)`` points with 1-based pixel coordinates.

    Points are ordered as MATLAB's ``X(:)`` (column-major linear index).
    """
    height, width = depth.shape
    yy, xx = np.mgrid[1:height + 1, 1:width + 1].astype(np.float64)
    z = depth.T.ravel()  # column-major order
    x = (xx.T.ravel() - intr.cx) * z / intr.fx
    y = (yy.T.ravel() - intr.cy) * z / intr.fy
    return np.stack([x, y, z])


def depth_to_rgb_world(points: np.ndarray, camera: CameraParams) -> np.ndarray:
    """``depth_world2rgb_world.m``: ``R @ P + T`` with the camera's R and T taken literally."""
    return camera.rotation @ points + camera.translation[:, None]


def project_to_rgb_plane(points: np.ndarray, intr: Intrinsics) -> tuple[np.ndarray, np.ndarray]:
    """``rgb_world2rgb_plane.m`` then ``round``: 1-based pixel coordinates (float, may be NaN)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        x = points[0] * intr.fx / points[2] + intr.cx
        y = points[1] * intr.fy / points[2] + intr.cy
    return matlab_round(x), matlab_round(y)


def zbuffer(x_proj: np.ndarray, y_proj: np.ndarray, depth: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Steps 7-8: write ``depth`` (column-major source order) at the projected pixels.

    Only points with ``0 < x < W`` and ``0 < y < H`` (1-based) are written; where several land on
    the same pixel the one written last by the toolbox wins: the nearest, and among equal
    depths the one with the largest linear index (MATLAB's ``sort`` is stable). Returns the
    toolbox's output (0 = nothing written), float64.
    """
    height, width = shape
    with np.errstate(invalid="ignore"):
        good = np.flatnonzero((x_proj > 0) & (x_proj < width) & (y_proj > 0) & (y_proj < height))
    values = depth[good]
    order = np.argsort(-values, kind="stable")  # toolbox: sort(-depth2(goodInds))
    target = ((y_proj[good] - 1) * width + (x_proj[good] - 1)).astype(np.intp)[order]
    # position in write order of the last write to every target pixel
    last = np.full(height * width, -1, dtype=np.intp)
    np.maximum.at(last, target, np.arange(target.size, dtype=np.intp))
    written = np.flatnonzero(last >= 0)
    out = np.zeros(height * width, dtype=np.float64)
    out[written] = values[order][last[written]]
    return out.reshape(height, width)


# -- the whole registration -------------------------------------------------------------------
def register_depth_to_rgb(raw_depth: np.ndarray, rgb: np.ndarray, camera: CameraParams | None = None,
                          mode: str = "toolbox") -> RegisteredFrame:
    """Register a raw Kinect depth frame to its RGB frame (toolbox ``project_depth_map.m``).

    Parameters
    ----------
    raw_depth
        ``(H, W)`` uint16 raw depth (11-bit, 2047 = none), as decoded from a ``d-*.pgm``.
    rgb
        ``(H, W, 3)`` uint8 RGB frame (distorted, as recorded).
    camera
        Camera parameters; default :meth:`CameraParams.nyu_v2`.
    mode
        ``"toolbox"``: reproduce the NYU toolbox (the only mode; see the module docstring).

    Returns
    -------
    RegisteredFrame
        Depth in metres in the undistorted RGB image (NaN holes) and the undistorted RGB.
    """
    if mode not in MODES:
        raise ValidationError("unknown registration mode", field="mode", expected=" | ".join(MODES), got=mode)
    camera = CameraParams.nyu_v2() if camera is None else camera
    raw_depth = np.asarray(raw_depth)
    rgb = np.asarray(rgb)
    if raw_depth.ndim != 2:
        raise ValidationError("raw depth must be a 2-D array", field="raw_depth", expected="(H, W)",
                              got=raw_depth.shape)
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise ValidationError("rgb must be an H x W x 3 uint8 array", field="rgb",
                              expected="uint8 (H, W, 3)", got=f"{rgb.dtype} {rgb.shape}")
    if rgb.shape[:2] != raw_depth.shape:
        raise ValidationError("rgb and raw depth must have the same height and width", field="rgb",
                              expected=raw_depth.shape, got=rgb.shape[:2])

    rgb_undistorted = undistort_rgb(rgb, camera.rgb)
    noise = depth_noise_mask(raw_depth, camera.depth)
    raw = undistort_raw_depth(raw_depth, camera.depth, noise)
    metres = raw_to_metres_toolbox(raw, camera)
    points = depth_to_rgb_world(back_project_1based(metres, camera.depth), camera)
    x_proj, y_proj = project_to_rgb_plane(points, camera.rgb)
    # back_project_1based orders points column-major; zbuffer works on that order
    out = zbuffer(x_proj, y_proj, metres.T.ravel(), raw_depth.shape)
    out[out > camera.max_depth] = camera.max_depth
    out[~(out > 0)] = np.nan  # toolbox: < 0 -> 0, NaN -> 0; nyud: no measurement = NaN
    return RegisteredFrame(depth=out.astype(np.float32), rgb=rgb_undistorted, noise_mask=noise)


# -- the valid region -----------------------------------------------------------------------------
def projection_mask(shape: tuple[int, int] = (480, 640)) -> np.ndarray:
    """The ECCV'12 ``get_projection_mask()``: True inside :data:`VALID_REGION`."""
    if tuple(shape) != (480, 640):
        raise ValidationError("the NYU projection mask is defined for 480 x 640 images", field="shape",
                              expected=(480, 640), got=tuple(shape))
    mask = np.zeros(shape, dtype=bool)
    mask[VALID_REGION] = True
    return mask


def crop_valid_region(image: np.ndarray) -> np.ndarray:
    """``crop_image.m``: the 427 x 561 valid region of a 480 x 640 image (any trailing dims)."""
    if image.shape[:2] != (480, 640):
        raise ValidationError("crop_valid_region expects a 480 x 640 image", field="image",
                              expected=(480, 640), got=image.shape[:2])
    return image[VALID_REGION]


def uncrop_valid_region(cropped: np.ndarray, fill=np.nan) -> np.ndarray:
    """Put a 427 x 561 crop back into a 480 x 640 image filled with ``fill`` elsewhere."""
    if cropped.shape[:2] != VALID_REGION_SHAPE:
        raise ValidationError("expected a crop of the valid region", field="image",
                              expected=VALID_REGION_SHAPE, got=cropped.shape[:2])
    out = np.full((480, 640) + cropped.shape[2:], fill, dtype=np.result_type(cropped.dtype, np.asarray(fill).dtype))
    out[VALID_REGION] = cropped
    return out


def crop_intrinsics(intr: Intrinsics) -> Intrinsics:
    """Intrinsics of the cropped image: principal point shifted by the crop's origin (40, 44).

    (The ECCV'12 code itself keeps the uncropped ``c_x, c_y``; use this for geometry on crops.)
    """
    from dataclasses import replace

    return replace(intr, cx=intr.cx - VALID_REGION[1].start, cy=intr.cy - VALID_REGION[0].start,
                   width=VALID_REGION_SHAPE[1], height=VALID_REGION_SHAPE[0])
