"""Checkerboard sequences for calibrating both Kinect cameras (thesis section 3.2.1).

Each view places a planar checkerboard in front of the rig (0.6-1.15 m, tilted up to ~37 degrees)
and slides it from the optical axis towards, in turn, an image corner, an edge middle or the
centre until it nearly touches the border, so that the boards' corners together cover the image
up to its corners and edges (where the distortion is strongest; a calibration only interpolates
inside the area its corners cover). It renders the board with open3d ray casting through each
camera's distorted pixel rays (2x2 supersampled): ``OUT/calibration/rgb/rgb_NNNN.ppm`` (P6) and
``OUT/calibration/ir/ir_NNNN.pgm`` (8-bit P5, the IR stream with the projector covered) of the
same board pose, fully visible to both cameras; plus ``calibration_views // 3`` RGB-only and as
many IR-only views aimed at the corners and edges, which the paired views cannot reach (near an
image corner the other camera, with its other field of view and distortion, loses the board
first). ``board.json`` has the pattern and every
view's pose and cameras, and ``truth.json`` = the true :meth:`CameraParams.to_dict` the images
were rendered with.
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
#: white margin around the squares (m): the detector's quiet zone
MARGIN = 0.025


#: where view ``k`` puts its board, in turn: the 4 image corners, the 4 edge middles, the centre
#: (as -1/0/+1 in x and y); the boards are pushed out until they nearly touch the image border
ANCHORS = ((-1, -1), (1, 1), (1, -1), (-1, 1), (0, -1), (0, 1), (-1, 0), (1, 0), (0, 0))
#: keep the board's outline at least this many pixels inside the image (the white margin
#: around the squares is the detector's quiet zone)
BORDER_PX = 4


def _board_pose(rng: np.random.Generator, k: int, fits) -> tuple[np.ndarray, np.ndarray]:
    """Board-to-depth-camera rotation and centre of view ``k``.

    The board is tilted (up to ~37 degrees about each in-plane axis, ~17 about the normal), put
    0.6-1.15 m away, and moved from the optical axis towards anchor ``ANCHORS[k mod 9]`` as far
    as ``fits(corners)`` (the board visible in the cameras that must see it) allows (bisection),
    so that all views' corners together cover the image up to its corners and edges, where the
    lens distortion is strongest and calibrations otherwise extrapolate (thesis section 3.2.1).
    """
    import cv2

    gx, gy = ANCHORS[k % len(ANCHORS)]
    dist = rng.uniform(0.6, 1.15)
    ax, ay, az = rng.uniform(-0.65, 0.65), rng.uniform(-0.65, 0.65), rng.uniform(-0.3, 0.3)
    rot, _ = cv2.Rodrigues(np.array([ax, ay, az]))
    centre = np.array([0.0, 0.0, dist])
    if not fits(_board_corners(rot, centre)):
        return rot, centre  # not even centred: the caller draws another pose
    # slide towards the anchor diagonally, then along x, then y, then x again, each as far as the
    # board still fits: a board aimed at a corner ends up in the corner rather than stopped by
    # the nearer border
    for step in (np.array([gx * 0.75, gy * 0.6, 0.0]), np.array([gx * 0.75, 0.0, 0.0]),
                 np.array([0.0, gy * 0.6, 0.0]), np.array([gx * 0.75, 0.0, 0.0])):
        if not step.any():
            continue
        lo, hi = 0.0, dist
        start = centre.copy()
        for _ in range(14):
            mid = (lo + hi) / 2
            if fits(_board_corners(rot, start + mid * step)):
                lo = mid
            else:
                hi = mid
        centre = start + lo * step
    return rot, centre


def _board_corners(rot: np.ndarray, centre: np.ndarray, per_edge: int = 8) -> np.ndarray:
    """Points along the board's outline (white margin included), ``(4 per_edge, 3)``: the edges
    are sampled, not just the corners, because the lens distortion bends them in the image."""
    w = (PATTERN[0] + 1) * SQUARE / 2 + MARGIN
    h = (PATTERN[1] + 1) * SQUARE / 2 + MARGIN
    corners = np.array([[-w, -h, 0], [w, -h, 0], [w, h, 0], [-w, h, 0]])
    t = np.linspace(0, 1, per_edge, endpoint=False)[:, None]
    local = np.concatenate([corners[i] + t * (corners[(i + 1) % 4] - corners[i]) for i in range(4)])
    return local @ rot.T + centre


def _outline(rot: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """The board's 4 outline corners (the rendered quad)."""
    return _board_corners(rot, centre, per_edge=1)


def _visible(points_d: np.ndarray, intr, rot_cam: np.ndarray, centre_cam: np.ndarray) -> bool:
    import cv2

    p = (points_d - centre_cam) @ rot_cam  # into the camera frame: rot_cam is camera-to-depth
    if np.any(p[:, 2] < 0.3):
        return False
    img, _ = cv2.projectPoints(p, np.zeros(3), np.zeros(3), intr.matrix, intr.distortion)
    img = img[:, 0, :]
    b = BORDER_PX
    return bool(np.all((img[:, 0] > b) & (img[:, 0] < intr.width - 1 - b) & (img[:, 1] > b)
                       & (img[:, 1] < intr.height - 1 - b)))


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

    from nyud.parallel import tune_malloc

    tune_malloc()
    out = Path(out) / "calibration"
    camera = CameraParams.nyu_v2()
    q, c_rgb = rig.rgb_extrinsics(camera)
    rng = np.random.default_rng(np.random.SeedSequence([config.seed, 999_999]))
    s = 2
    ir_rays = rig.pixel_rays(camera.depth, True, s).astype(np.float32)
    rgb_rays = rig.pixel_rays(camera.rgb, True, s).astype(np.float32)
    def fits_ir(corners):
        return _visible(corners, camera.depth, np.eye(3), np.zeros(3))

    def fits_rgb(corners):
        return _visible(corners, camera.rgb, q.T, c_rgb)

    def fits_both(corners):
        return fits_ir(corners) and fits_rgb(corners)

    # paired views (both cameras see the whole board), then single-camera views aimed at the
    # corners and edges: near the image corners the other camera (other field of view, other
    # distortion) would lose the board first, so paired views stop short of them
    n = config.calibration_views
    wanted = [("rgb", "ir")] * n + [("rgb",)] * (n // 3) + [("ir",)] * (n // 3)
    fits_for = {("rgb", "ir"): fits_both, ("rgb",): fits_rgb, ("ir",): fits_ir}
    poses = []
    while len(poses) < len(wanted):
        cams = wanted[len(poses)]
        fits = fits_for[cams]
        first = wanted.index(cams)
        k = len(poses) - first
        # single-camera views cycle through the 8 border anchors only (not the centre)
        rot_b, centre_b = _board_pose(rng, k if len(cams) == 2 else k % (len(ANCHORS) - 1), fits)
        if fits(_board_corners(rot_b, centre_b)):
            poses.append((rot_b, centre_b, cams))
    views = []
    for k, (rot_b, centre_b, cams) in enumerate(poses):
        scene = o3d.t.geometry.RaycastingScene()
        corners = _outline(rot_b, centre_b).astype(np.float32)
        scene.add_triangles(o3d.core.Tensor(corners), o3d.core.Tensor(np.array([[0, 1, 2], [0, 2, 3]], np.uint32)))
        wall = np.array([[-20, -20, 4], [20, -20, 4], [20, 20, 4], [-20, 20, 4]], np.float32)
        scene.add_triangles(o3d.core.Tensor(wall), o3d.core.Tensor(np.array([[0, 1, 2], [0, 2, 3]], np.uint32)))
        if "rgb" in cams:
            rgb = _render(scene, rgb_rays, q.T, c_rgb, rot_b, centre_b, config.nthreads, s)
            tint = np.array([1.0, 0.97, 0.9])
            rgb8 = np.clip(np.round((rgb[..., None] * tint) ** (1 / 2.2) * 235
                                    + rng.normal(0, 1.5, rgb.shape + (3,))), 0, 255).astype(np.uint8)
            atomic_write_bytes(out / "rgb" / f"rgb_{k:04d}.ppm", encode_rgb_ppm(rgb8))
        if "ir" in cams:
            ir = _render(scene, ir_rays, np.eye(3), np.zeros(3), rot_b, centre_b, config.nthreads, s)
            ir8 = np.clip(np.round(ir * 200 + rng.normal(0, 2, ir.shape)), 0, 255).astype(np.uint8)
            atomic_write_bytes(out / "ir" / f"ir_{k:04d}.pgm", b"P5 %d %d 255\n" % (ir8.shape[1], ir8.shape[0])
                               + ir8.tobytes())
        views.append({"index": k, "cameras": list(cams), "board_rotation": rot_b.tolist(),
                      "board_centre": centre_b.tolist()})
    write_json(out / "board.json", {"pattern": list(PATTERN), "square_size": SQUARE,
                                    "frame": "board poses in the depth (IR) camera frame, metres",
                                    "views": views})
    write_json(out / "truth.json", camera.to_dict())
    return {"calibration_views": len(views)}
