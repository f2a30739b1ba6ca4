"""Calibration recovers known parameters from checkerboards rendered here (ray casting through
the true distortion model), so the answer is known independently of the code under test."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from nyud.camera import CameraParams, Intrinsics
from nyud.capture import calibration as cal
from nyud.cli import main
from nyud.errors import UserError

BOARD = cal.Board((8, 6), 0.05)
W, H = 640, 480


def _rotation(rx, ry, rz):
    return cv2.Rodrigues(np.radians([rx, ry, rz]))[0]


SUPERSAMPLE = 4
_RAYS: dict = {}


def _rays(intr: Intrinsics) -> np.ndarray:
    """Undistorted viewing rays of the supersampled pixel grid (cached: same for every view).

    The inverse distortion is solved exactly (iteratively) on a grid with one point per pixel
    plus a border, then interpolated bilinearly to the sub-pixel samples: the ray field is smooth,
    so the interpolation error is far below the corner detector's precision.
    """
    if intr not in _RAYS:
        ss = SUPERSAMPLE
        gx, gy = np.meshgrid(np.arange(-1, W + 1, dtype=np.float64), np.arange(-1, H + 1, dtype=np.float64))
        pix = np.stack([gx.ravel(), gy.ravel()], 1).reshape(-1, 1, 2)
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-12)
        grid = cv2.undistortPoints(pix, intr.matrix, intr.distortion, criteria=crit).reshape(H + 2, W + 2, 2)
        # sample positions in grid coordinates (grid index = pixel + 1)
        sx = (np.arange(W * ss) + 0.5) / ss - 0.5 + 1
        sy = (np.arange(H * ss) + 0.5) / ss - 0.5 + 1
        mx, my = np.meshgrid(sx.astype(np.float32), sy.astype(np.float32))
        rays = np.stack([cv2.remap(grid[..., k].astype(np.float32), mx, my, cv2.INTER_LINEAR)
                         for k in range(2)], -1).reshape(-1, 2)
        _RAYS[intr] = np.concatenate([rays, np.ones((len(rays), 1), np.float32)], 1)
    return _RAYS[intr]


def render_board(intr: Intrinsics, R: np.ndarray, t: np.ndarray, board: cal.Board) -> np.ndarray:
    """Gray image of a checkerboard with pose (R, t) (board -> camera), seen through ``intr``.

    For every pixel: undistort (iteratively) to a ray, intersect with the board plane, colour by
    the square parity; 4x4 supersampling for anti-aliasing. The board has one square of
    margin around the inner-corner grid, and a white border beyond that.
    """
    ss = SUPERSAMPLE
    rays = _rays(intr)
    n = R[:, 2].astype(np.float32)
    s = np.float32(n @ t) / (rays @ n)
    pts = (s[:, None] * rays - t.astype(np.float32)) @ R.astype(np.float32)  # board coords R^T (p - t)
    sq = board.square_size
    u, v = pts[:, 0] / sq + 1, pts[:, 1] / sq + 1  # +1: the margin square
    cols, rows = board.pattern
    inside = (u >= 0) & (u < cols + 1) & (v >= 0) & (v < rows + 1) & (s > 0)
    dark = ((np.floor(u) + np.floor(v)) % 2 == 0) & inside
    img = np.where(dark, 30.0, 220.0).reshape(H * ss, W * ss)
    img = img.reshape(H, ss, W, ss).mean(axis=(1, 3))
    return img.astype(np.uint8)


def truth_camera() -> CameraParams:
    rgb = Intrinsics(fx=520.0, fy=522.0, cx=324.0, cy=252.0, k1=0.12, k2=-0.25, p1=0.001,
                     p2=-0.0008, k3=0.1)
    ir = Intrinsics(fx=580.0, fy=581.0, cx=314.0, cy=240.0, k1=-0.08, k2=0.15, p1=0.0015,
                    p2=-0.001, k3=-0.05)
    return CameraParams(rgb=rgb, depth=ir, rotation=_rotation(0.3, -0.5, 0.2),
                        translation=np.array([0.025, 0.001, -0.0005]))


# (rx, ry, rz degrees, board-centre x, y, z metres): boards reaching into the image corners
# (the radial terms need the edge of the field of view) and tilted both ways
POSES = [(0, 0, 0, 0.0, 0.0, 0.8), (20, 0, 0, 0.0, 0.03, 0.9), (0, 20, 5, 0.02, 0.0, 0.85),
         (15, 15, 5, 0.15, 0.1, 0.72), (-15, 15, -5, -0.15, 0.1, 0.72),
         (15, -15, 5, 0.15, -0.1, 0.72), (-15, -15, -5, -0.15, -0.1, 0.72),
         (-10, 25, 0, 0.17, 0.0, 0.78), (10, -25, 0, -0.17, 0.0, 0.78),
         (25, 0, 10, 0.0, 0.12, 0.78), (-25, 0, -10, 0.0, -0.12, 0.78), (0, 0, 30, 0.0, 0.0, 0.65)]


@pytest.fixture(scope="module")
def calib_dir(tmp_path_factory):
    root = tmp_path_factory.mktemp("calib")
    cam = truth_camera()
    (root / "rgb").mkdir()
    (root / "ir").mkdir()
    cols, rows = BOARD.pattern
    centre = np.array([(cols - 1) * BOARD.square_size / 2, (rows - 1) * BOARD.square_size / 2, 0])
    for i, (rx, ry, rz, tx, ty, tz) in enumerate(POSES):
        R_ir = _rotation(rx, ry, rz)
        t_ir = np.array([tx, ty, tz]) - R_ir @ centre  # board centre at (tx, ty, tz)
        R_rgb, t_rgb = cam.rotation @ R_ir, cam.rotation @ t_ir + cam.translation
        cv2.imwrite(str(root / "rgb" / f"view{i:02d}.png"), render_board(cam.rgb, R_rgb, t_rgb, BOARD))
        ir = render_board(cam.depth, R_ir, t_ir, BOARD).astype(np.uint16) * 4  # 10-bit IR
        cv2.imwrite(str(root / "ir" / f"ir_{i:04d}.png"), ir)
    cv2.imwrite(str(root / "ir" / "blank.png"), np.full((H, W), 128, np.uint8))
    (root / "board.json").write_text(json.dumps({"pattern": list(BOARD.pattern),
                                                 "square_size": BOARD.square_size}))
    (root / "truth.json").write_text(json.dumps(cam.to_dict()))
    return root


def test_pair_key():
    from pathlib import Path

    assert cal.pair_key(Path("rgb_0003.ppm")) == cal.pair_key(Path("ir_3.pgm")) == "3"
    assert cal.pair_key(Path("view.png")) == "view"


def test_object_points_order():
    pts = cal.board_object_points(cal.Board((3, 2), 0.1))
    np.testing.assert_allclose(pts[:4], [[0, 0, 0], [0.1, 0, 0], [0.2, 0, 0], [0, 0.1, 0]])


def test_corners_found_where_projected(calib_dir):
    cam = truth_camera()
    img = cv2.imread(str(calib_dir / "rgb" / "view00.png"), cv2.IMREAD_GRAYSCALE)
    corners = cal.detect_corners(img, BOARD)
    assert corners is not None
    cols, rows = BOARD.pattern
    centre = np.array([(cols - 1) * BOARD.square_size / 2, (rows - 1) * BOARD.square_size / 2, 0])
    t_ir = np.array([0, 0, 0.8]) - centre
    rvec = cv2.Rodrigues(cam.rotation)[0]
    proj, _ = cv2.projectPoints(cal.board_object_points(BOARD), rvec,
                                cam.rotation @ t_ir + cam.translation, cam.rgb.matrix,
                                cam.rgb.distortion)
    err = np.linalg.norm(proj.reshape(-1, 2) - corners.reshape(-1, 2), axis=1)
    assert err.mean() < 0.15 and err.max() < 0.3  # sub-pixel corners on the rendered image
    assert cal.detect_corners(np.full((H, W), 128, np.uint8), BOARD) is None


def test_calibration_recovers_truth(calib_dir):
    result = cal.calibrate_folder(calib_dir)
    truth = CameraParams.load(calib_dir / "truth.json")
    err = cal.compare_to_truth(result.camera, truth, result.corners)
    cover = result.coverage()
    assert 0.3 < cover["rgb"] < 1 and 0.3 < cover["depth"] < 1
    assert result.report()["rgb"]["image_covered"] == cover["rgb"]
    assert result.rgb.views == len(POSES) and result.ir.views == len(POSES)
    assert result.pairs == len(POSES)
    assert [r[0].endswith("blank.png") for r in result.rejected] == [True]
    assert result.rgb.rms < 0.1 and result.ir.rms < 0.1
    assert set(result.rgb.per_view_rms) == {f"view{i:02d}.png" for i in range(len(POSES))}
    for name, fit in (("rgb", result.rgb), ("depth", result.ir)):
        # the errors are of the order the fit's own covariance predicts
        assert 0 < fit.std["cx"] < 1.0
        assert err[name]["cx"] < 5 * fit.std["cx"] + 0.1, (err[name]["cx"], fit.std["cx"])
    for name in ("rgb", "depth"):
        assert err[name]["fx"] < 1.0 and err[name]["fy"] < 1.0, err[name]
        assert err[name]["cx"] < 1.0 and err[name]["cy"] < 1.0, err[name]
        # the image corners are beyond every board view: extrapolated, hence the looser max
        assert err[name]["rms_pixel_displacement"] < 1.2, err[name]
        assert err[name]["max_pixel_displacement"] < 2.5, err[name]
        # 12 views with ~0.08 px corner noise: the intrinsics are known to ~1 px (checked by
        # calibrating exactly projected corners with 0.1 px noise: cx off by 1.2 px)
        assert err[name]["covered_rms_pixel_displacement"] < 1.5, err[name]
        assert err[name]["covered_max_pixel_displacement"] <= err[name]["max_pixel_displacement"]
    assert err["extrinsics"]["rotation_deg"] < 0.1
    assert err["extrinsics"]["translation_mm"] < 1.0
    # a wrong answer is detected: the NYU default is far from this truth
    # the NYU file's det -1 rotation is compared in its equivalent proper form (-R, -T)
    nyu = CameraParams.nyu_v2()
    flipped = CameraParams(rgb=nyu.rgb, depth=nyu.depth, rotation=-nyu.rotation,
                           translation=-nyu.translation)
    ex = cal.compare_to_truth(flipped, nyu)["extrinsics"]
    assert ex["rotation_deg"] < 1e-6 and ex["translation_mm"] < 1e-9
    assert cal.compare_to_truth(nyu, truth)["extrinsics"]["rotation_deg"] > 0.3
    same = cal.compare_to_truth(truth, truth)
    assert same["rgb"]["max_pixel_displacement"] < 1e-6 and same["extrinsics"]["translation_mm"] == 0
    import dataclasses
    shifted = dataclasses.replace(truth, rgb=dataclasses.replace(truth.rgb, cx=truth.rgb.cx + 3))
    moved = cal.compare_to_truth(shifted, truth)["rgb"]
    assert moved["rms_pixel_displacement"] == pytest.approx(3.0, abs=1e-6) and moved["cx"] == 3


def test_cli_writes_camera_and_errors(calib_dir, tmp_path, capsys):
    out = tmp_path / "cam.json"
    rep = tmp_path / "report.json"
    assert main(["--quiet", "calibrate", str(calib_dir), "-o", str(out), "--report", str(rep)]) == 0
    text = capsys.readouterr().out
    assert "extrinsics vs truth" in text
    cam = CameraParams.load(out)
    assert abs(cam.rgb.fx - 520.0) < 1.0
    report = json.loads(rep.read_text())
    assert report["rgb"]["views"] == len(POSES) and "errors_vs_truth" in report
    out2 = tmp_path / "cam2.json"
    assert main(["--quiet", "calibrate", str(calib_dir), "-o", str(out2),
                 "--ir-depth-offset=-4.5,2"]) == 0
    shifted = CameraParams.load(out2)
    assert shifted.depth.cx == pytest.approx(cam.depth.cx - 4.5)
    assert shifted.depth.cy == pytest.approx(cam.depth.cy + 2)


def test_bad_inputs(tmp_path, capsys):
    with pytest.raises(UserError):
        cal.calibrate_folder(tmp_path)
    (tmp_path / "rgb").mkdir()
    (tmp_path / "ir").mkdir()
    with pytest.raises(UserError, match="board.json"):
        cal.calibrate_folder(tmp_path)
    with pytest.raises(UserError, match="too few rgb"):
        cal.calibrate_folder(tmp_path, pattern=(8, 6), square_size=0.05)
    with pytest.raises(SystemExit) as exc:
        main(["calibrate", str(tmp_path), "-o", str(tmp_path / "c.json"), "--pattern", "8y"])
    assert exc.value.code == 2
    assert main(["calibrate", str(tmp_path / "nothing"), "-o", str(tmp_path / "c.json")]) == 2
    with pytest.raises(UserError):
        cal.Board((1, 5), 0.05)
