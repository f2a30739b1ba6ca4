"""Kinect calibration from checkerboard sequences with OpenCV (thesis §3.2.1).

NYU calibrated "both the depth and image cameras ... using a set of checkerboard images in
conjunction with the calibration tool of Burrus" (RGBDemo, which is OpenCV's calibration with
the 5-parameter distortion model ``k1 k2 p1 p2 k3``; nyu-formats.md §2). We do the same steps:

1. detect the inner corners of the board in every RGB and IR image
   (``cv2.findChessboardCorners`` + ``cv2.cornerSubPix``);
2. calibrate each camera alone (``cv2.calibrateCamera``: Zhang's method + Levenberg–Marquardt
   on the reprojection error) -> intrinsics and distortion;
3. calibrate the pair on the views where both cameras saw the board (``cv2.stereoCalibrate``
   with the intrinsics fixed) -> the rotation ``R`` and translation ``T`` with
   ``P_rgb = R @ P_ir + T``: the depth-to-RGB transform of :class:`nyud.camera.CameraParams`
   (in the natural ``[t_x, t_y, t_z]`` order; only the published NYU file has the toolbox's
   swapped order).

Input layout (``CALIB_DIR``): ``rgb/`` and ``ir/`` folders of images (PNG, PGM/PPM, JPEG;
8- or 16-bit), paired by the last number in the file name (``rgb_0003.ppm`` with
``ir_0003.pgm``; :func:`pair_key`), and optionally ``board.json``
``{"pattern": [columns, rows], "square_size": metres}`` giving the board's *inner* corner
counts and square size (or pass them explicitly). The raw-to-metres constants
(``depth_param1/2``) are not observable from checkerboards and are kept at the NYU values
unless given.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from nyud.camera import CameraParams, Intrinsics
from nyud.errors import InputFormatError, UserError

__all__ = [
    "Board",
    "Detection",
    "CameraCalibration",
    "CalibrationResult",
    "board_object_points",
    "detect_corners",
    "calibrate_single",
    "calibrate_stereo",
    "calibrate_folder",
    "compare_to_truth",
    "load_board",
]

IMAGE_SUFFIXES = (".png", ".pgm", ".ppm", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


@dataclass(frozen=True)
class Board:
    """A checkerboard: ``pattern`` = inner corners ``(columns, rows)``, square side in metres."""

    pattern: tuple[int, int]
    square_size: float

    def __post_init__(self) -> None:
        cols, rows = (int(v) for v in self.pattern)
        if cols < 2 or rows < 2:
            raise UserError("a checkerboard needs at least 2x2 inner corners", field="pattern",
                            expected=">= (2, 2)", got=self.pattern)
        if not self.square_size > 0:
            raise UserError("the checkerboard square size must be positive", field="square_size",
                            expected="> 0 metres", got=self.square_size)
        object.__setattr__(self, "pattern", (cols, rows))


def board_object_points(board: Board) -> np.ndarray:
    """3-D corner positions on the board plane ``Z = 0``, ``(cols*rows, 3)`` float32, in the
    row-major order ``findChessboardCorners`` returns them (x fastest)."""
    cols, rows = board.pattern
    grid = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2)
    pts = np.zeros((cols * rows, 3), np.float32)
    pts[:, :2] = grid * board.square_size
    return pts


@dataclass
class Detection:
    """The board corners found in one image (``corners`` is ``None`` if not found)."""

    path: Path
    corners: np.ndarray | None
    image_size: tuple[int, int]  # (width, height)
    reason: str = ""


def _to_gray8(image: np.ndarray) -> np.ndarray:
    import cv2

    if image.ndim == 3:
        image = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    if image.dtype != np.uint8:
        # IR frames are 10-bit in 16-bit containers: stretch to 8 bits for detection
        image = cv2.normalize(image.astype(np.float32), None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    return image


def detect_corners(image: np.ndarray, board: Board) -> np.ndarray | None:
    """Sub-pixel inner corners of ``board`` in ``image`` (``(N, 1, 2)`` float32) or ``None``."""
    import cv2

    gray = _to_gray8(np.asarray(image))
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    found, corners = cv2.findChessboardCorners(gray, board.pattern, flags=flags)
    if not found:
        return None
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-4)
    return cv2.cornerSubPix(gray, corners, (5, 5), (-1, -1), criteria)


def _read_image(path: Path) -> np.ndarray:
    import cv2

    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise InputFormatError("not a readable image", path=path)
    return image


def detect_folder(folder: Path, board: Board) -> list[Detection]:
    """Detect the board in every image of ``folder`` (sorted by name)."""
    out = []
    for path in sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES):
        try:
            image = _read_image(path)
        except InputFormatError as exc:
            out.append(Detection(path, None, (0, 0), str(exc)))
            continue
        size = (int(image.shape[1]), int(image.shape[0]))
        corners = detect_corners(image, board)
        out.append(Detection(path, corners, size, "" if corners is not None else "board not found"))
    return out


def pair_key(path: Path) -> str:
    """What pairs an RGB image with its IR image: the last number in the file stem
    (``rgb_0003.ppm`` <-> ``ir_0003.pgm``), or the whole stem if it has no digits."""
    numbers = re.findall(r"\d+", path.stem)
    return str(int(numbers[-1])) if numbers else path.stem


@dataclass
class CameraCalibration:
    """One camera's calibration and its fit."""

    intrinsics: Intrinsics
    rms: float
    views: int
    #: standard deviations of fx fy cx cy k1 k2 p1 p2 k3 from the fit's covariance
    std: dict[str, float] = field(default_factory=dict)
    #: RMS reprojection error of each view used, by file name
    per_view_rms: dict[str, float] = field(default_factory=dict)


def calibrate_single(detections: list[Detection], board: Board, *, name: str) -> CameraCalibration:
    """``cv2.calibrateCamera`` on the images where the board was found.

    Minimises the reprojection error ``Σ ||x_ij - π(K, dist, R_i, t_i, X_j)||²`` over K,
    ``(k1, k2, p1, p2, k3)`` and the board poses (Zhang 2000 initialisation).
    """
    import cv2

    good = [d for d in detections if d.corners is not None]
    if len(good) < 3:
        raise UserError(f"too few {name} images with a detected checkerboard", field=name,
                        expected=">= 3 views", got=f"{len(good)} of {len(detections)}")
    sizes = {d.image_size for d in good}
    if len(sizes) != 1:
        raise InputFormatError(f"{name} calibration images differ in size", field=name,
                               expected="one size", got=sorted(sizes))
    size = sizes.pop()
    obj = [board_object_points(board)] * len(good)
    rms, K, dist, _, _, std_intr, _, per_view = cv2.calibrateCameraExtended(
        obj, [d.corners for d in good], size, None, None)
    dist = np.ravel(dist)
    std_intr = np.ravel(std_intr)
    std = {key: float(std_intr[i]) for i, key in
           enumerate(("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3"))}
    intr = Intrinsics(fx=float(K[0, 0]), fy=float(K[1, 1]), cx=float(K[0, 2]), cy=float(K[1, 2]),
                      k1=float(dist[0]), k2=float(dist[1]), p1=float(dist[2]), p2=float(dist[3]),
                      k3=float(dist[4]), width=size[0], height=size[1])
    return CameraCalibration(intr, float(rms), len(good), std,
                             {d.path.name: float(e) for d, e in zip(good, np.ravel(per_view))})


def calibrate_stereo(ir: list[Detection], rgb: list[Detection], board: Board,
                     ir_cal: CameraCalibration, rgb_cal: CameraCalibration
                     ) -> tuple[np.ndarray, np.ndarray, float, int]:
    """``cv2.stereoCalibrate`` (intrinsics fixed) on the views both cameras saw.

    Returns ``(R, T, rms, pairs)`` with ``P_rgb = R @ P_ir + T`` (metres).
    """
    import cv2

    by_key = {pair_key(d.path): d for d in rgb if d.corners is not None}
    pairs = [(d, by_key[pair_key(d.path)]) for d in ir
             if d.corners is not None and pair_key(d.path) in by_key]
    if len(pairs) < 1:
        raise UserError("no view where both the RGB and the IR camera saw the checkerboard",
                        field="pairs", expected="images with the same name in rgb/ and ir/",
                        got="none")
    obj = [board_object_points(board)] * len(pairs)
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-7)
    ki, kr = ir_cal.intrinsics, rgb_cal.intrinsics
    rms, _, _, _, _, R, T, _, _ = cv2.stereoCalibrate(
        obj, [p[0].corners for p in pairs], [p[1].corners for p in pairs],
        ki.matrix, ki.distortion, kr.matrix, kr.distortion, (ki.width, ki.height),
        criteria=criteria, flags=cv2.CALIB_FIX_INTRINSIC)
    return np.asarray(R, float), np.ravel(T).astype(float), float(rms), len(pairs)


@dataclass
class CalibrationResult:
    """The calibrated rig and how well each fit went (RMS reprojection errors in pixels)."""

    camera: CameraParams
    rgb: CameraCalibration
    ir: CameraCalibration
    stereo_rms: float
    pairs: int
    rejected: list[tuple[str, str]] = field(default_factory=list)
    #: every detected corner per camera ("rgb", "depth"), ``(N, 2)`` pixels: the area the
    #: boards covered, where the fitted model is interpolated rather than extrapolated
    corners: dict[str, np.ndarray] = field(default_factory=dict)

    def coverage(self) -> dict[str, float]:
        """Fraction of each image inside the convex hull of the detected corners."""
        return {name: _hull_fraction(pts, cam.intrinsics)
                for name, pts, cam in (("rgb", self.corners.get("rgb"), self.rgb),
                                       ("depth", self.corners.get("depth"), self.ir))
                if pts is not None and len(pts) >= 3}

    def report(self) -> dict:
        cover = self.coverage()
        return {
            "rgb": {"views": self.rgb.views, "rms_px": self.rgb.rms,
                    "image_covered": cover.get("rgb"), "std": self.rgb.std,
                    "per_view_rms_px": self.rgb.per_view_rms},
            "ir": {"views": self.ir.views, "rms_px": self.ir.rms,
                   "image_covered": cover.get("depth"), "std": self.ir.std,
                   "per_view_rms_px": self.ir.per_view_rms},
            "stereo": {"pairs": self.pairs, "rms_px": self.stereo_rms},
            "rejected": [{"file": f, "reason": r} for f, r in self.rejected],
        }


def load_board(calib_dir: Path, pattern: tuple[int, int] | None,
               square_size: float | None) -> Board:
    """Board geometry from the arguments, else from ``calib_dir/board.json``."""
    if pattern is not None and square_size is not None:
        return Board(pattern, square_size)
    path = calib_dir / "board.json"
    if not path.is_file():
        raise UserError("the checkerboard geometry is unknown: give --pattern and --square, "
                        "or put board.json in the calibration folder", path=path)
    try:
        data = json.loads(path.read_text())
        pat = tuple(pattern or data["pattern"])
        size = float(square_size if square_size is not None else data["square_size"])
    except json.JSONDecodeError as exc:
        raise InputFormatError(f"not valid JSON ({exc.msg})", path=path) from None
    except (KeyError, TypeError, ValueError) as exc:
        raise InputFormatError("board.json needs 'pattern' [columns, rows] and 'square_size' "
                               f"metres ({exc})", path=path) from None
    return Board(pat, size)


def calibrate_folder(calib_dir: str | Path, *, pattern: tuple[int, int] | None = None,
                     square_size: float | None = None,
                     depth_params: tuple[float, float] | None = None,
                     ir_to_depth_offset: tuple[float, float] = (0.0, 0.0)) -> CalibrationResult:
    """Calibrate the RGB and IR cameras and their extrinsics from ``calib_dir/{rgb,ir}``.

    ``ir_to_depth_offset`` ``(dx, dy)`` pixels: where a pixel of the IR image appears in the
    depth image (a real Kinect's depth map is shifted by a few pixels against its IR image, a
    property of its disparity correlation window); the depth intrinsics are the IR ones with
    ``cx + dx, cy + dy``. 0 by default — the IR image *is* the depth image's camera, as in
    the synthetic rig.
    """
    calib_dir = Path(calib_dir)
    for sub in ("rgb", "ir"):
        if not (calib_dir / sub).is_dir():
            raise UserError(f"the calibration folder has no {sub}/ image folder",
                            path=calib_dir / sub)
    board = load_board(calib_dir, pattern, square_size)
    det_rgb = detect_folder(calib_dir / "rgb", board)
    det_ir = detect_folder(calib_dir / "ir", board)
    rgb = calibrate_single(det_rgb, board, name="rgb")
    ir = calibrate_single(det_ir, board, name="ir")
    R, T, rms, pairs = calibrate_stereo(det_ir, det_rgb, board, ir, rgb)
    p1, p2 = depth_params if depth_params is not None else (351.3, 1092.5)
    dx, dy = ir_to_depth_offset
    depth_intr = dataclasses.replace(ir.intrinsics, cx=ir.intrinsics.cx + dx, cy=ir.intrinsics.cy + dy)
    camera = CameraParams(rgb=rgb.intrinsics, depth=depth_intr, rotation=R, translation=T,
                          depth_param1=p1, depth_param2=p2)
    rejected = [(str(d.path), d.reason) for d in det_rgb + det_ir if d.corners is None]
    corners = {name: np.concatenate([d.corners.reshape(-1, 2) for d in dets if d.corners is not None])
               for name, dets in (("rgb", det_rgb), ("depth", det_ir))}
    return CalibrationResult(camera, rgb, ir, rms, pairs, rejected, corners)


def _proper(camera: CameraParams) -> tuple[np.ndarray, np.ndarray]:
    """``(R, T)`` with ``det R = +1`` that projects exactly like the camera's ``(R, T)``.

    The published NYU calibration has ``det R = -1`` (``R ≈ -I``, nyu-formats.md §2); since the
    pinhole projection is invariant to ``P -> -P``, ``(R, T)`` and ``(-R, -T)`` map every depth
    pixel to the same RGB pixel, so the comparison is made on the proper-rotation form.
    """
    if np.linalg.det(camera.rotation) < 0:
        return -camera.rotation, -camera.translation
    return camera.rotation, camera.translation


def _rotation_angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Angle of the rotation ``a @ b.T`` in degrees (0 = identical)."""
    cos = (np.trace(a @ b.T) - 1.0) / 2.0
    return math.degrees(math.acos(min(1.0, max(-1.0, cos))))


def compare_to_truth(camera: CameraParams, truth: CameraParams,
                     corners: dict[str, np.ndarray] | None = None) -> dict:
    """Errors of a calibration against the true parameters.

    Per camera: absolute errors of ``fx fy cx cy`` (pixels) and of ``k1 k2 p1 p2 k3``, and the
    maximum and RMS displacement (pixels) the whole model error causes over the image (both
    models applied to the same rays, with ``cv2.projectPoints``); for the
    extrinsics: the angle of ``R_est R_trueᵀ`` (degrees) and ``||T_est - T_true||`` (mm), both
    after bringing each ``(R, T)`` to its proper-rotation equivalent (:func:`_proper`).
    With ``corners`` (:attr:`CalibrationResult.corners`), the displacement is also given over
    the part of the image the boards covered (``covered_*``: grid points inside the convex hull
    of the detected corners), where the model is interpolated, not extrapolated.
    """
    out: dict = {}
    for name in ("rgb", "depth"):
        est, tru = getattr(camera, name), getattr(truth, name)
        errs = {key: abs(getattr(est, key) - getattr(tru, key))
                for key in ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3")}
        errs["max_pixel_displacement"], errs["rms_pixel_displacement"] = _model_displacement(est, tru)
        pts = (corners or {}).get(name)
        if pts is not None and len(pts) >= 3:
            errs["covered_max_pixel_displacement"], errs["covered_rms_pixel_displacement"] = \
                _model_displacement(est, tru, hull=pts)
        out[name] = errs
    r_est, t_est = _proper(camera)
    r_tru, t_tru = _proper(truth)
    out["extrinsics"] = {
        "rotation_deg": _rotation_angle_deg(r_est, r_tru),
        "translation_mm": float(np.linalg.norm(t_est - t_tru) * 1000.0),
    }
    return out


def _grid(intr: Intrinsics, hull: np.ndarray | None = None, n: tuple[int, int] = (33, 25)) -> np.ndarray:
    """A regular grid of pixel positions over the image (optionally only inside ``hull``'s
    convex hull), ``(N, 2)``."""
    import cv2

    xs, ys = np.meshgrid(np.linspace(0, intr.width - 1, n[0]), np.linspace(0, intr.height - 1, n[1]))
    pix = np.stack([xs.ravel(), ys.ravel()], axis=1)
    if hull is not None:
        poly = cv2.convexHull(np.asarray(hull, np.float32).reshape(-1, 1, 2))
        inside = [cv2.pointPolygonTest(poly, (float(x), float(y)), False) >= 0 for x, y in pix]
        pix = pix[np.array(inside, bool)]
    return pix


def _hull_fraction(points: np.ndarray, intr: Intrinsics) -> float:
    """Fraction of the image inside the convex hull of ``points`` (grid estimate)."""
    return len(_grid(intr, points)) / len(_grid(intr))


def _model_displacement(est: Intrinsics, tru: Intrinsics,
                        hull: np.ndarray | None = None) -> tuple[float, float]:
    """Max and RMS over a 33x25 grid spanning the image (or the part inside ``hull``) of
    ``|π_est(ray) - π_true(ray)|`` (pixels): where the estimated model puts the rays the true
    model sends to the grid."""
    import cv2

    pix = _grid(tru, hull)
    if len(pix) == 0:
        return float("nan"), float("nan")
    pix = pix.reshape(-1, 1, 2).astype(np.float64)
    rays = cv2.undistortPoints(pix, tru.matrix, tru.distortion).reshape(-1, 2)
    pts = np.concatenate([rays, np.ones((len(rays), 1))], axis=1)
    zero = np.zeros(3)
    p_est, _ = cv2.projectPoints(pts, zero, zero, est.matrix, est.distortion)
    p_tru, _ = cv2.projectPoints(pts, zero, zero, tru.matrix, tru.distortion)
    dist = np.linalg.norm(p_est.reshape(-1, 2) - p_tru.reshape(-1, 2), axis=1)
    return float(dist.max()), float(np.sqrt(np.mean(dist**2)))
