"""Checkerboard sequences for calibrating both Kinect cameras (thesis section 3.2.1).

Each view places a planar checkerboard in front of the rig (0.55-1.1 m, tilted up to ~30 degrees,
aimed in turn at the 9 cells of a 3x3 grid over the image) so that it is fully visible to both cameras, and renders it with open3d ray casting through each
camera's distorted pixel rays (2x2 supersampled): ``OUT/calibration/rgb/rgb_NNNN.ppm`` (P6) and
``OUT/calibration/ir/ir_NNNN.pgm`` (8-bit P5, the IR stream with the projector covered) of the
same board pose, ``board.json`` with the pattern, and ``truth.json`` = the true
:meth:`CameraParams.to_dict` the images were rendered with.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from nyud.camera import CameraParams
from nyud.io import atomic_write_bytes
from nyud.rawdump import encode_rgb_ppm
from nyud.synth import rig
from nyud.synth.truthio import write_json

#: inner corners (columns, rows) and square size (m) of the board
PATTERN = (9, 6)
SQUARE = 0.035
MARGIN = 0.04


def _board_pose(rng: np.random.Generator, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Board-to-depth-camera rotation and centre; view ``k`` aims at cell ``k mod 9`` of a 3x3
    grid over the image, so the boards cover the corners where the distortion is strongest."""
    import cv2

    gx, gy = k % 3 - 1, (k // 3) % 3 - 1
    dist = rng.uniform(0.55, 1.1)
    centre = np.array([(gx * 0.28 + rng.uniform(-0.05, 0.05)) * dist,
                       (gy * 0.2 + rng.uniform(-0.04, 0.04)) * dist, dist])
    ax, ay, az = rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), rng.uniform(-0.3, 0.3)
    rot, _ = cv2.Rodrigues(np.array([ax, ay, az]))
    return rot, centre


def _board_corners(rot: np.ndarray, centre: np.ndarray) -> np.ndarray:
    w = (PATTERN[0] + 1) * SQUARE / 2 + MARGIN
    h = (PATTERN[1] + 1) * SQUARE / 2 + MARGIN
    local = np.array([[-w, -h, 0], [w, -h, 0], [w, h, 0], [-w, h, 0]])
    return local @ rot.T + centre


def _visible(points_d: np.ndarray, intr, rot_cam: np.ndarray, centre_cam: np.ndarray) -> bool:
    import cv2

    p = (points_d - centre_cam) @ rot_cam  # into the camera frame: rot_cam is camera-to-depth
    if np.any(p[:, 2] < 0.3):
        return False
    img, _ = cv2.projectPoints(p, np.zeros(3), np.zeros(3), intr.matrix, intr.distortion)
    img = img[:, 0, :]
    return bool(np.all((img[:, 0] > 15) & (img[:, 0] < intr.width - 15) & (img[:, 1] > 15)
                       & (img[:, 1] < intr.height - 15)))


def _render(scene, rays_cam: np.ndarray, rot_cam: np.ndarray, centre_cam: np.ndarray, rot_b, centre_b, nthreads: int,
            s: int) -> np.ndarray:
    import open3d as o3d

    dirs = rays_cam @ rot_cam.T
    rays = np.concatenate([np.broadcast_to(centre_cam, dirs.shape), dirs], -1).astype(np.float32)
    ans = scene.cast_rays(o3d.core.Tensor(rays), nthreads=nthreads)
    t = ans["t_hit"].numpy()
    gid = ans["geometry_ids"].numpy()
    hit = np.isfinite(t)
    pts = centre_cam + dirs * np.where(hit, t, 0)[..., None]
    local = (pts - centre_b) @ rot_b  # board frame
    gx = np.floor(local[..., 0] / SQUARE + (PATTERN[0] + 1) / 2)
    gy = np.floor(local[..., 1] / SQUARE + (PATTERN[1] + 1) / 2)
    in_grid = (gx >= 0) & (gx <= PATTERN[0]) & (gy >= 0) & (gy <= PATTERN[1])
    value = np.where(in_grid & ((gx + gy) % 2 == 0), 0.08, 0.92)
    value = np.where(hit & (gid == 0), value, 0.35)  # geometry 0 = board, 1 = background wall
    h, w = value.shape[0] // s, value.shape[1] // s
    return value.reshape(h, s, w, s).mean(axis=(1, 3))


def generate_calibration(out: str | Path, config) -> dict:
    """Write the calibration sequences for ``config.calibration_views`` board poses."""
    import open3d as o3d

    from nyud.synth.generator import tune_malloc

    tune_malloc()
    out = Path(out) / "calibration"
    camera = CameraParams.nyu_v2()
    q, c_rgb = rig.rgb_extrinsics(camera)
    rng = np.random.default_rng(np.random.SeedSequence([config.seed, 999_999]))
    s = 2
    ir_rays = rig.pixel_rays(camera.depth, True, s).astype(np.float32)
    rgb_rays = rig.pixel_rays(camera.rgb, True, s).astype(np.float32)
    poses = []
    attempts = 0
    while len(poses) < config.calibration_views:
        rot_b, centre_b = _board_pose(rng, len(poses) + (attempts // 50))
        attempts += 1
        corners = _board_corners(rot_b, centre_b)
        if _visible(corners, camera.depth, np.eye(3), np.zeros(3)) and _visible(corners, camera.rgb, q.T, c_rgb):
            poses.append((rot_b, centre_b))
    views = []
    for k, (rot_b, centre_b) in enumerate(poses):
        scene = o3d.t.geometry.RaycastingScene()
        corners = _board_corners(rot_b, centre_b).astype(np.float32)
        scene.add_triangles(o3d.core.Tensor(corners), o3d.core.Tensor(np.array([[0, 1, 2], [0, 2, 3]], np.uint32)))
        wall = np.array([[-20, -20, 4], [20, -20, 4], [20, 20, 4], [-20, 20, 4]], np.float32)
        scene.add_triangles(o3d.core.Tensor(wall), o3d.core.Tensor(np.array([[0, 1, 2], [0, 2, 3]], np.uint32)))
        ir = _render(scene, ir_rays, np.eye(3), np.zeros(3), rot_b, centre_b, config.nthreads, s)
        rgb = _render(scene, rgb_rays, q.T, c_rgb, rot_b, centre_b, config.nthreads, s)
        ir8 = np.clip(np.round(ir * 200 + rng.normal(0, 2, ir.shape)), 0, 255).astype(np.uint8)
        tint = np.array([1.0, 0.97, 0.9])
        rgb8 = np.clip(np.round((rgb[..., None] * tint) ** (1 / 2.2) * 235 + rng.normal(0, 1.5, rgb.shape + (3,))),
                       0, 255).astype(np.uint8)
        atomic_write_bytes(out / "ir" / f"ir_{k:04d}.pgm", b"P5 %d %d 255\n" % (ir8.shape[1], ir8.shape[0])
                           + ir8.tobytes())
        atomic_write_bytes(out / "rgb" / f"rgb_{k:04d}.ppm", encode_rgb_ppm(rgb8))
        views.append({"index": k, "board_rotation": rot_b.tolist(), "board_centre": centre_b.tolist()})
    write_json(out / "board.json", {"pattern": list(PATTERN), "square_size": SQUARE,
                                    "frame": "board poses in the depth (IR) camera frame, metres",
                                    "views": views})
    write_json(out / "truth.json", camera.to_dict())
    return {"calibration_views": len(views)}
