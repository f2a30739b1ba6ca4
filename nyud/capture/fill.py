"""Depth in-painting (NYU ``depths`` from ``rawDepths``): the two toolbox methods and baselines.

Thesis section 3.2.4 and nyu-formats.md sections 6-7. Depth is float32 metres with NaN holes in
and out (nyud's convention); the toolbox's "0 or 10 m = noise" convention is applied only inside
``mode="toolbox"``:

========================  ============================================  ========================
function                  method                                        modes
========================  ============================================  ========================
fill_depth_colorization   Levin et al. colorization (labelled ``depths``)  toolbox, default
fill_depth_cross_bf       multi-scale cross-bilateral filter (``cbf.cpp``)  toolbox, default
fill_nearest              nearest measured pixel (baseline)             -
fill_opencv_inpaint       OpenCV ``inpaint`` Telea / Navier-Stokes (baseline)  -
========================  ============================================  ========================

``mode="toolbox"`` reproduces the toolbox: holes are NaN *and* exactly ``max_depth`` (10 m,
what the toolbox's registration clips far readings to); the cross-bilateral fill quantises
depth to 8 bits (``uint8(depth / max * 255)``) before filtering and truncates its result to 8
bits. ``mode="default"`` treats only NaN as missing (a 10 m reading is a measurement), returns
measured pixels unchanged, and improves each method where that measurably helps inside the
holes: colorization with RGB-colour affinities
(:func:`~nyud.capture.fill_colorization.colour_neighbour_weights`), the cross-bilateral fill
with :func:`~nyud.capture.fill_cross_bf.refined_fill` (float depth, colour range weights,
5 area-averaged scales, coarse scales only as fallback); both fill projector shadows
(:func:`~nyud.capture.fill_cross_bf.projector_shadow_floor`) from the far side of the edge. Parameters and the measured gains:
docs/registration-and-filling.md (chosen on tuning frames, reported on held-out ones).

The toolbox's cross-bilateral filter leaves pixels farther than its coarsest window from any
measurement unfilled (0); these are NaN here, and :func:`fill_depth` (used by ``nyud fill``)
completes them - and nothing else - with the nearest filled value.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nyud.capture.fill_colorization import (
    colorize_depth,
    colour_neighbour_weights,
    cut_shadow_affinities,
)
from nyud.capture.fill_colorization import rgb2gray as _rgb2gray_float
from nyud.capture.fill_cross_bf import (
    REFINED_RANGE_SIGMAS,
    REFINED_SPACE_SIGMAS,
    cross_bilateral_fill,
    projector_shadow_floor,
    refined_fill,
)
from nyud.errors import ValidationError

MODES = ("toolbox", "default")
METHODS = ("colorization", "cross-bf")
#: the toolbox's clip value, treated as "noise" by its filling code
TOOLBOX_MAX_DEPTH = 10.0


@dataclass(frozen=True)
class FillResult:
    """A filled depth map and what it took.

    Attributes
    ----------
    depth
        ``(H, W)`` float32 metres, finite everywhere.
    holes
        ``(H, W)`` bool, the pixels that were treated as missing.
    completed
        ``(H, W)`` bool, pixels the method could not reach, set to the nearest filled value.
    """

    depth: np.ndarray
    holes: np.ndarray
    completed: np.ndarray


# -- edges: validation and the toolbox conventions ------------------------------------------------
def _check_inputs(rgb: np.ndarray, depth: np.ndarray, mode: str) -> None:
    if mode not in MODES:
        raise ValidationError("unknown fill mode", field="mode", expected=" | ".join(MODES), got=mode)
    if not isinstance(rgb, np.ndarray) or rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise ValidationError("rgb must be an H x W x 3 uint8 array", field="rgb", expected="uint8 (H, W, 3)",
                              got=f"{getattr(rgb, 'dtype', type(rgb).__name__)} {getattr(rgb, 'shape', '')}")
    if not isinstance(depth, np.ndarray) or depth.shape != rgb.shape[:2]:
        raise ValidationError("depth must have the rgb image's height and width", field="depth",
                              expected=rgb.shape[:2], got=getattr(depth, "shape", None))


def missing_mask(depth: np.ndarray, mode: str = "default", max_depth: float = TOOLBOX_MAX_DEPTH) -> np.ndarray:
    """Pixels to fill: NaN (and, in toolbox mode, exactly ``max_depth``, the toolbox's noise)."""
    missing = ~np.isfinite(depth)
    if mode == "toolbox":
        missing |= depth == max_depth
    return missing


def _measured(depth: np.ndarray, missing: np.ndarray) -> float:
    if missing.all():
        raise ValidationError("the frame has no measured depth to fill from", field="depth",
                              expected="at least one measured pixel", got="all missing")
    return float(np.max(depth[~missing]))


def matlab_uint8(values: np.ndarray) -> np.ndarray:
    """MATLAB ``uint8(double)``: round half away from zero, saturate (inputs >= 0 here)."""
    return np.clip(np.floor(np.asarray(values, dtype=np.float64) + 0.5), 0, 255).astype(np.uint8)


def rgb2gray_uint8(rgb: np.ndarray) -> np.ndarray:
    """MATLAB ``rgb2gray`` of a uint8 image (computed in double, rounded to uint8)."""
    return matlab_uint8(_rgb2gray_float(rgb.astype(np.float64)))


# -- the two methods --------------------------------------------------------------------------------
def fill_depth_colorization(rgb: np.ndarray, depth: np.ndarray, alpha: float = 1.0,
                            mode: str = "toolbox") -> np.ndarray:
    """Fill holes by colorization (toolbox ``fill_depth_colorization.m``, nyu-formats.md 6).

    Parameters
    ----------
    rgb
        ``(H, W, 3)`` uint8; scaled to [0, 1] as the toolbox requires.
    depth
        ``(H, W)`` metres, NaN = missing.
    alpha
        Weight of the measured values (soft constraints), 1 in the toolbox.
    mode
        ``"toolbox"``: the toolbox exactly (holes: NaN or exactly 10 m; gray affinities;
        measured pixels come back smoothed). ``"default"``: holes are NaN only, affinities on
        RGB colour (:func:`~nyud.capture.fill_colorization.colour_neighbour_weights`) without
        the links from projector-shadow pixels to their nearer occluder
        (:func:`~nyud.capture.fill_colorization.cut_shadow_affinities`: a shadow lies on the
        far surface), and measured pixels are returned unchanged (the solve only fills the
        holes).

    Returns
    -------
    numpy.ndarray
        ``(H, W)`` float32 metres, finite everywhere.
    """
    _check_inputs(rgb, depth, mode)
    missing = missing_mask(depth, mode)
    _measured(depth, missing)
    rgb01 = rgb.astype(np.float64) / 255.0
    gray = _rgb2gray_float(rgb01)
    weights = None
    if mode == "default":
        # colour affinities, minus the links from projector-shadow pixels to their occluder
        floor = projector_shadow_floor(np.where(missing, np.nan, depth), rgb01.transpose(2, 0, 1))
        weights = cut_shadow_affinities(colour_neighbour_weights(rgb01)[0], np.where(missing, np.nan, depth), floor)
    filled = colorize_depth(gray, np.where(missing, 0.0, depth.astype(np.float64)), ~missing, alpha, weights)
    if mode == "default":
        filled = np.where(missing, filled, depth)
    return filled.astype(np.float32)


def fill_depth_cross_bf(rgb: np.ndarray, depth: np.ndarray, space_sigmas=None, range_sigmas=None,
                        mode: str = "toolbox") -> np.ndarray:
    """Fill holes with the multi-scale cross-bilateral filter (``fill_depth_cross_bf.m``, section 7).

    Parameters
    ----------
    rgb
        ``(H, W, 3)`` uint8. Toolbox mode: the guide is its MATLAB ``rgb2gray`` (uint8); default
        mode: the RGB colour scaled to [0, 1].
    depth
        ``(H, W)`` metres, NaN = missing.
    space_sigmas, range_sigmas
        Per scale, finest first; ``None``: the toolbox's ``(12, 5, 8)`` / ``(0.2, 0.08, 0.02)``
        in toolbox mode, :data:`~nyud.capture.fill_cross_bf.REFINED_SPACE_SIGMAS` /
        ``REFINED_RANGE_SIGMAS`` (5 scales) in default mode.
    mode
        ``"toolbox"``: ``cbf.cpp`` exactly, on 8-bit depth (holes: NaN or 10 m);
        ``"default"``: :func:`~nyud.capture.fill_cross_bf.refined_fill` on float depth
        (holes: NaN only), projector-shadow pixels filled only from sources beyond their
        :func:`~nyud.capture.fill_cross_bf.projector_shadow_floor`.

    Returns
    -------
    numpy.ndarray
        ``(H, W)`` float32 metres; NaN where the filter could not reach (see :func:`fill_depth`).
    """
    _check_inputs(rgb, depth, mode)
    missing = missing_mask(depth, mode)
    max_obs = _measured(depth, missing)
    if mode == "default":
        guide = (rgb.astype(np.float32) / np.float32(255)).transpose(2, 0, 1)
        floor = projector_shadow_floor(np.where(missing, np.nan, depth), guide)
        metres, _ = refined_fill(np.where(missing, 0.0, depth).astype(np.float32), guide, missing,
                                 space_sigmas or REFINED_SPACE_SIGMAS, range_sigmas or REFINED_RANGE_SIGMAS,
                                 shadow_floor=floor)
        return metres
    space_sigmas = space_sigmas or (12.0, 5.0, 8.0)
    range_sigmas = range_sigmas or (0.2, 0.08, 0.02)
    gray01 = (rgb2gray_uint8(rgb) / 255.0).astype(np.float32)
    ratio = np.where(missing, 0.0, np.minimum(depth.astype(np.float64) / max_obs, 1.0))
    depth8 = matlab_uint8(ratio * 255)
    filled01, unfilled = cross_bilateral_fill((depth8 / 255.0).astype(np.float32), gray01, missing,
                                              space_sigmas, range_sigmas)
    # cbf.cpp: result = static_cast<uint8_t>(value * 255) at missing pixels
    out8 = np.where(missing, (filled01 * np.float32(255)).astype(np.uint8), depth8)
    metres = (out8 / 255.0 * max_obs).astype(np.float32)
    metres[unfilled] = np.nan
    return metres


# -- baselines --------------------------------------------------------------------------------------
def fill_nearest(depth: np.ndarray) -> np.ndarray:
    """Every missing (NaN) pixel takes the value of the nearest measured pixel (Euclidean)."""
    from scipy.ndimage import distance_transform_edt

    missing = ~np.isfinite(depth)
    _measured(depth, missing)
    _, (rows, cols) = distance_transform_edt(missing, return_indices=True)
    return depth[rows, cols].astype(np.float32)


def fill_opencv_inpaint(depth: np.ndarray, radius: float = 5.0, method: str = "telea") -> np.ndarray:
    """OpenCV ``inpaint`` (Telea or Navier-Stokes) of the NaN pixels of a depth map (baseline).

    Telea runs on millimetres as uint16: OpenCV's float32 Telea returns garbage (alternating
    values, checked with OpenCV 4.x/5.x on a ramp); Navier-Stokes runs on float32 metres.
    """
    import cv2

    missing = ~np.isfinite(depth)
    _measured(depth, missing)
    mask = missing.astype(np.uint8)
    if method == "telea":
        src = np.where(missing, 0, np.round(depth.astype(np.float64) * 1000)).clip(0, 65535).astype(np.uint16)
        return (cv2.inpaint(src, mask, float(radius), cv2.INPAINT_TELEA) / 1000.0).astype(np.float32)
    if method == "ns":
        src = np.where(missing, 0, depth).astype(np.float32)
        return cv2.inpaint(src, mask, float(radius), cv2.INPAINT_NS).astype(np.float32)
    raise ValidationError("unknown inpaint method", field="method", expected="telea | ns", got=method)


# -- what nyud fill uses -----------------------------------------------------------------------------
def fill_depth(rgb: np.ndarray, depth: np.ndarray, method: str = "colorization", mode: str = "toolbox") -> FillResult:
    """Fill with ``method`` and complete any unreachable pixel with the nearest filled value."""
    if method == "colorization":
        filled = fill_depth_colorization(rgb, depth, mode=mode)
    elif method == "cross-bf":
        filled = fill_depth_cross_bf(rgb, depth, mode=mode)
    else:
        raise ValidationError("unknown fill method", field="method", expected=" | ".join(METHODS), got=method)
    completed = ~np.isfinite(filled)
    if completed.any():
        filled = fill_nearest(filled)
    return FillResult(depth=filled, holes=missing_mask(depth, mode), completed=completed)


# -- a whole frames folder (nyud fill) --------------------------------------------------------------
FILL_REPORT = "fill-report.json"
_STANDARD_META = ("schema", "frame_id", "scene_id", "scene_type", "depth_time", "rgb_time", "accel_time",
                  "accel", "arrays", "npz_sha256")


def fill_one_frame(frames_dir: str, output_dir: str, frame_id: str, method: str, mode: str) -> dict:
    """Fill one extracted frame of ``frames_dir`` into ``output_dir``; returns its report entry.

    Skipped (``status`` ``"skipped"``) when ``output_dir`` already holds it from the same input
    (hash) with the same method and mode and its arrays verify. A frame that cannot be read or
    filled (no depth, no measured pixel, corrupt file) is ``status`` ``"failed"`` with the
    error, and an earlier run's output of it is removed, so the other frames go on (as
    ``nyud extract`` does). One dask task in :func:`fill_frames`.
    """
    from nyud.capture import frames as frames_io
    from nyud.errors import NyudError

    try:
        return _fill_one_frame(frames_dir, output_dir, frame_id, method, mode)
    except NyudError as exc:
        try:
            old = frames_io.frame_paths(output_dir, frame_id)
            old.meta.unlink(missing_ok=True)  # sidecar first: never a sidecar without arrays
            old.npz.unlink(missing_ok=True)
        except (NyudError, OSError):
            pass
        return {"frame": frame_id, "status": "failed", "error": str(exc)}


def _fill_one_frame(frames_dir: str, output_dir: str, frame_id: str, method: str, mode: str) -> dict:
    import dataclasses
    import time

    from threadpoolctl import threadpool_limits

    from nyud import __version__
    from nyud.capture import frames as frames_io
    from nyud.errors import NyudError

    meta_in = frames_io.read_frame_meta(frames_dir, frame_id)
    settings = {"method": method, "mode": mode, "input_npz_sha256": meta_in.get("npz_sha256")}
    if _already_filled(frames_io, output_dir, frame_id, settings):
        return {"frame": frame_id, "status": "skipped"}
    frame = frames_io.read_extracted_frame(frames_dir, frame_id, verify=True)
    t0 = time.perf_counter()
    try:
        # one BLAS thread: the solver's vector operations gain nothing from more, and several
        # workers on a shared machine would oversubscribe the cores
        with threadpool_limits(1):
            result = fill_depth(frame.rgb, frame.depth, method=method, mode=mode)
    except NyudError as exc:
        raise type(exc)(exc.message, path=frames_io.frame_paths(frames_dir, frame_id).npz,
                        frame=frame_id, field=exc.field, expected=exc.expected, got=exc.got) from None
    seconds = time.perf_counter() - t0
    frame = dataclasses.replace(frame, filled_depth=result.depth)
    info = dict(settings, holes=int(result.holes.sum()), completed=int(result.completed.sum()),
                seconds=round(seconds, 4), nyud_version=__version__)
    extra = {k: v for k, v in meta_in.items() if k not in _STANDARD_META}
    extra["fill"] = info
    frames_io.write_extracted_frame(output_dir, frame, meta=extra)
    return {"frame": frame_id, "status": "filled", "holes": info["holes"], "completed": info["completed"],
            "seconds": info["seconds"]}


def fill_frames(frames_dir, output_dir, method: str = "colorization", mode: str = "toolbox", *,
                workers: int = 1, scheduler: str | None = None) -> dict:
    """Fill every extracted frame of ``frames_dir`` into ``output_dir`` (``nyud fill``).

    Each frame is read with :func:`nyud.capture.frames.read_extracted_frame`, gets
    ``filled_depth`` (:func:`fill_depth`) and is written with ``write_extracted_frame`` under the
    same frame id, keeping the input sidecar's extra keys and adding ``fill`` (method, mode,
    input hash, hole and completed pixel counts). ``camera.json`` is copied. The input folder
    is never written to. A frame already in ``output_dir`` from the same input with the same
    method and mode, whose arrays verify, is skipped (re-runs resume). ``workers > 1`` runs the
    frames on a local dask cluster of that many processes, ``scheduler`` on a running dask
    scheduler (its workers must see both folders); the outputs are identical. Returns the
    report also written to ``output_dir/fill-report.json``.
    """
    import json
    import time
    from pathlib import Path

    from nyud import progress
    from nyud.capture import frames as frames_io
    from nyud.errors import UserError
    from nyud.io import atomic_write_bytes, atomic_write_text

    frames_dir, output_dir = Path(frames_dir), Path(output_dir)
    if method not in METHODS:
        raise ValidationError("unknown fill method", field="method", expected=" | ".join(METHODS), got=method)
    if mode not in MODES:
        raise ValidationError("unknown fill mode", field="mode", expected=" | ".join(MODES), got=mode)
    if workers < 1:
        raise UserError("--workers must be at least 1", field="workers", expected=">= 1", got=workers)
    if not frames_dir.is_dir():
        raise UserError("the frames folder does not exist", path=frames_dir)
    if output_dir.resolve() == frames_dir.resolve() or frames_dir.resolve() in output_dir.resolve().parents:
        raise UserError("the output folder must be outside the input frames folder (inputs are never "
                        "modified)", path=output_dir, expected=f"a folder outside {frames_dir}", got=str(output_dir))
    ids = frames_io.list_frame_ids(frames_dir)
    if not ids:
        raise UserError("no extracted frames found (expected <scene>/<stem>.npz + .json)", path=frames_dir)
    output_dir.mkdir(parents=True, exist_ok=True)
    camera_file = frames_dir / frames_io.CAMERA_FILE
    if camera_file.is_file():
        atomic_write_bytes(output_dir / frames_io.CAMERA_FILE, camera_file.read_bytes())

    start = time.perf_counter()
    args = (str(frames_dir), str(output_dir))
    if workers == 1 and not scheduler:
        entries = [fill_one_frame(*args, frame_id, method, mode)
                   for frame_id in progress.track(ids, total=len(ids), desc=f"fill ({method})")]
    else:
        entries = _fill_on_dask(args, ids, method, mode, workers, scheduler)
    report = {
        "schema": "nyud.fill-report/1", "input": str(frames_dir), "method": method, "mode": mode,
        "frames": entries,
        "totals": {"frames": len(entries),
                   "filled": sum(e["status"] == "filled" for e in entries),
                   "skipped": sum(e["status"] == "skipped" for e in entries),
                   "failed": sum(e["status"] == "failed" for e in entries),
                   "completed_pixels": sum(e.get("completed", 0) for e in entries),
                   "seconds": round(time.perf_counter() - start, 3)},
    }
    atomic_write_text(output_dir / FILL_REPORT, json.dumps(report, indent=1) + "\n")
    return report


def _fill_on_dask(args, ids, method, mode, workers, scheduler) -> list[dict]:
    from nyud.parallel import run_jobs

    return run_jobs(fill_one_frame, [(*args, frame_id, method, mode) for frame_id in ids],
                    workers=workers, scheduler=scheduler, desc=f"fill ({method})", key="fill")


def _already_filled(frames_io, output_dir, frame_id: str, settings: dict) -> bool:
    from nyud.errors import NyudError

    try:
        meta = frames_io.read_frame_meta(output_dir, frame_id)
    except NyudError:
        return False
    fill_info = meta.get("fill") or {}
    same = all(fill_info.get(k) == v for k, v in settings.items()) and settings["input_npz_sha256"] is not None
    return same and "filled_depth" in meta.get("arrays", []) and frames_io.verify_frame(output_dir, frame_id)
