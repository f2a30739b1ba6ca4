"""The full geometry pass on one frame: points, normals, room alignment, planes, floor, walls.

:func:`analyse_scene` is what every baseline calls first (thesis Figure 7.1, left half):

1. back-project the registered depth (``filled_depth`` if present) with the RGB intrinsics;
2. estimate normals (:mod:`.normals`);
3. align to the room, seeded by the accelerometer (:mod:`.alignment`);
4. RANSAC planes on a subsample of points with normals (:mod:`.planes`);
5. the floor: the lowest large horizontal plane near the bottom of the point cloud (else the
   1st height percentile); heights are measured from it;
6. walls: large vertical planes;
7. relative depth (thesis section 4.2): each column's depth divided by that column's maximum,
   so the room's boundary has relative depth 1.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from nyud.baselines.geometry.alignment import RoomAlignment, align_to_room
from nyud.baselines.geometry.normals import (
    REFERENCE_BLOCK_WIDTHS,
    REFERENCE_REL_DEPTH_THRESH,
    estimate_normals,
    local_plane_normals,
)
from nyud.baselines.geometry.planes import Plane, ransac_planes
from nyud.baselines.geometry.pointcloud import backproject, frame_depth
from nyud.baselines.geometry.regions3d import RegionGeometry, region_geometries
from nyud.camera import CameraParams, Intrinsics
from nyud.records import Frame


@dataclass(frozen=True)
class GeometryConfig:
    """Parameters of the geometry pass (defaults suit 640x480 Kinect frames)."""

    #: "local-planes" (the ECCV'12 code's stencil fit, :func:`.normals.local_plane_normals`) or
    #: "box" (box-filtered derivatives, :func:`.normals.estimate_normals`, ``normal_window``)
    normal_method: str = "local-planes"
    block_widths: tuple[int, ...] = REFERENCE_BLOCK_WIDTHS
    rel_depth_thresh: float = REFERENCE_REL_DEPTH_THRESH
    #: the focal length (pixels) the block widths are given for: the reference's 640x480 NYU
    #: frames (fx = 518.86). With a shorter focal length (a downscaled frame) they shrink in
    #: proportion, so the stencil spans the same angle; a crop keeps them
    block_widths_for_focal: float = 518.8579
    normal_window: int = 9
    #: point-to-plane inlier distance (metres) when ``plane_distance_per_metre`` is None
    plane_distance: float = 0.03
    #: inlier distance proportional to depth, ``0.0075 * Z`` as in the ECCV'12 code's
    #: ``xyz2planes_ransac.m`` (the Kinect's depth noise grows with depth)
    plane_distance_per_metre: float | None = 0.0075
    #: largest angle between a point's normal and its plane's: the reference's
    #: ``1 - |n . n_p| < 0.1``, i.e. acos(0.9) = 25.84 degrees
    plane_angle_deg: float = 25.84
    max_planes: int = 12
    #: smallest plane, as a fraction of the frame's valid points (the reference keeps planes
    #: of at least 2500 of a 640x480 frame's points: 0.81 %)
    min_plane_fraction: float = 2500 / (640 * 480)
    #: points used for RANSAC (the planes' final inliers are counted on all points)
    ransac_points: int = 60000
    #: a floor plane must lie within this height of the lowest points (metres)
    floor_tolerance: float = 0.25
    #: smallest wall plane, as a fraction of the valid points
    min_wall_fraction: float = 0.01
    #: a wall is a room boundary (the reference's ``interpret_planes.m``): in its image
    #: columns at least ``wall_column_coverage`` of the pixels lie on or in front of it ...
    wall_column_coverage: float = 0.9
    #: ... and it is vertical: ``|n_z| < 0.1`` (the reference's ``isVertical``, ``n_y^2 < 0.01``)
    wall_max_up: float = 0.1
    #: ... in at least this fraction of the image's columns
    min_wall_columns: float = 0.02
    seed: int = 0


@dataclass
class SceneGeometry:
    """Everything the geometry pass computes for one frame (arrays are ``(H, W, ...)``).

    ``room_points[..., 2]`` is the height above the floor; ``plane_map`` is the index of the
    RANSAC plane each pixel belongs to (-1 none); ``walls`` holds room-frame
    ``(normal, offset)`` pairs of the wall planes.
    """

    points: np.ndarray
    normals: np.ndarray
    depth: np.ndarray
    alignment: RoomAlignment
    room_points: np.ndarray
    room_normals: np.ndarray
    floor_height: float
    floor_found: bool
    planes: list[Plane]
    plane_map: np.ndarray
    walls: list[tuple[np.ndarray, float]] = field(default_factory=list)
    relative_depth: np.ndarray | None = None
    room_size: float = 0.0

    @property
    def shape(self) -> tuple[int, int]:
        return self.depth.shape

    @property
    def valid(self) -> np.ndarray:
        return np.isfinite(self.depth)

    def wall_distance(self, points: np.ndarray) -> np.ndarray:
        """Distance of ``(N, 3)`` room points to the nearest wall plane (inf if no wall)."""
        if not self.walls:
            return np.full(len(points), np.inf)
        d = np.stack([np.abs(points @ n + o) for n, o in self.walls], axis=1)
        return d.min(axis=1)

    def regions(self, regions: np.ndarray) -> tuple[list[RegionGeometry], list[np.ndarray]]:
        """3D summaries of every region ``1..R`` of a region map, and their flat pixel indices."""
        n = int(regions.max()) if regions.size else 0
        geos, index = region_geometries(regions, room_points=self.room_points.reshape(-1, 3),
                                        room_normals=self.room_normals.reshape(-1, 3), depth=self.depth.ravel(),
                                        n_regions=n)
        return geos, index


def scaled_block_widths(widths: tuple[int, ...], focal: float, reference_focal: float = 518.8579
                        ) -> tuple[int, ...]:
    """Block widths for a camera of focal length ``focal`` (pixels), given for
    ``reference_focal`` (never enlarged; at least 1, duplicates merged): ``[1 3 6 9]`` at the
    NYU frames' focal length is ``[1 2]`` at a quarter of it."""
    scale = min(1.0, focal / reference_focal)
    return tuple(sorted({max(1, int(round(b * scale))) for b in widths}))


def is_room_boundary(plane: Plane, points: np.ndarray, tolerance: np.ndarray, shape: tuple[int, int], *,
                     coverage: float = 0.9, min_columns: float = 0.02) -> bool:
    """Whether a plane bounds the room: nothing is seen behind it over enough image columns.

    A wall broken up by cabinets, shelves and pictures has few inliers, but everything in its
    image columns is on it or in front of it (camera side). Following the ECCV'12 code's
    ``interpret_planes.m`` (which tests the plane's extent, inliers plus occluders, for columns
    covering 90 % of the image height), a column counts when at least ``coverage`` of its valid
    points are no more than ``tolerance`` (per point) behind the plane; the plane is a boundary
    when such columns, among those holding its inliers, make up ``min_columns`` of the width.
    ``points`` are the ``(H * W, 3)`` room-frame points in the frame the plane was fitted in.
    """
    h, w = shape
    signed = points @ plane.normal + plane.offset
    # positive = the camera's side of the plane (the camera sits at the origin)
    side = np.sign(plane.offset) if plane.offset != 0 else 1.0
    valid = np.isfinite(signed)
    not_behind = (np.where(valid, signed * side, 0.0) > -2 * tolerance) & valid
    valid = valid.reshape(h, w)
    frac = not_behind.reshape(h, w).sum(axis=0) / np.maximum(valid.sum(axis=0), 1)
    own = np.zeros(h * w, bool)
    own[plane.inliers] = True
    has_inliers = own.reshape(h, w).sum(axis=0) >= max(3, int(0.02 * h))
    return int((has_inliers & (frac >= coverage)).sum()) >= max(1, int(np.ceil(min_columns * w)))


def relative_depth(depth: np.ndarray) -> np.ndarray:
    """Thesis section 4.2: depth divided by the farthest depth of its image column (NaN kept)."""
    with np.errstate(invalid="ignore", divide="ignore"):
        col_max = np.nanmax(np.where(np.isfinite(depth), depth, -np.inf), axis=0)
        col_max = np.where(col_max > 0, col_max, np.nan)
        return depth / col_max[None, :]


def analyse_scene(depth: np.ndarray, intrinsics: Intrinsics, accel=None,
                  config: GeometryConfig | None = None, camera: CameraParams | None = None) -> SceneGeometry:
    """Run the geometry pass on a depth map (see the module docstring).

    Parameters
    ----------
    depth
        ``(H, W)`` registered depth, metres, NaN = missing.
    intrinsics
        RGB-camera intrinsics (registered depth is in the RGB image plane).
    accel
        :class:`nyud.records.AccelSample` or ``None``.
    camera
        Full camera parameters, for referring the accelerometer's gravity to the RGB camera.
    """
    config = config or GeometryConfig()
    rng = np.random.default_rng(config.seed)
    points = backproject(depth, intrinsics)
    if config.normal_method == "box":
        normals = estimate_normals(points, config.normal_window)
    else:
        widths = scaled_block_widths(config.block_widths, intrinsics.fx, config.block_widths_for_focal)
        normals, _ = local_plane_normals(points, widths, config.rel_depth_thresh)
    alignment = align_to_room(normals, accel, camera=camera, rng=rng)
    room_points = alignment.to_room(points).astype(np.float32)
    room_normals = alignment.to_room(normals).astype(np.float32)

    flat_pts = room_points.reshape(-1, 3)
    flat_n = room_normals.reshape(-1, 3)
    usable = np.flatnonzero(np.isfinite(flat_pts).all(axis=1) & np.isfinite(flat_n).all(axis=1))
    n_valid = int(np.isfinite(depth).sum())
    ransac_on = usable if usable.size <= config.ransac_points else rng.choice(usable, config.ransac_points, replace=False)
    scale = ransac_on.size / max(usable.size, 1)
    min_inliers = max(50, int(config.min_plane_fraction * n_valid * scale))
    flat_depth = depth.ravel()
    if config.plane_distance_per_metre is None:
        inlier_distance = np.full(flat_depth.shape, config.plane_distance, np.float32)
    else:
        inlier_distance = (config.plane_distance_per_metre * np.nan_to_num(flat_depth)).astype(np.float32)
    found = ransac_planes(flat_pts[ransac_on], flat_n[ransac_on], max_planes=config.max_planes,
                          distance=inlier_distance[ransac_on], max_angle_deg=config.plane_angle_deg,
                          min_inliers=min_inliers, rng=rng)
    # recount each plane's inliers on all pixels (first plane wins a pixel)
    plane_map = np.full(flat_pts.shape[0], -1, dtype=np.int16)
    cos_t = np.cos(np.radians(config.plane_angle_deg))
    planes: list[Plane] = []
    # the usable rows gathered once (the products are the same per row as on any subset)
    pts_u = flat_pts[usable].astype(np.float64)
    nrm_u = flat_n[usable].astype(np.float64)
    dist_u = inlier_distance[usable]
    free = np.ones(usable.size, bool)
    for k, p in enumerate(found):
        close = free & (np.abs(pts_u @ p.normal + p.offset) < dist_u) & (np.abs(nrm_u @ p.normal) > cos_t)
        free &= ~close
        plane_map[usable[close]] = k
        planes.append(Plane(normal=p.normal, offset=p.offset, inliers=usable[close]))

    z = flat_pts[usable, 2] if usable.size else np.zeros(1)
    z_low = float(np.percentile(z, 1.0))
    floor_height, floor_found = z_low, False
    horizontal = [p for p in planes if p.normal[2] ** 2 > cos_t ** 2]
    candidates = [-p.offset / p.normal[2] for p in horizontal]
    candidates = [h for h in candidates if h <= z_low + config.floor_tolerance]
    if candidates:
        floor_height, floor_found = float(min(candidates)), True
    room_points[..., 2] -= floor_height

    walls = []
    for p in planes:
        if abs(p.normal[2]) < config.wall_max_up and \
                p.size >= config.min_wall_fraction * n_valid and \
                is_room_boundary(p, flat_pts, inlier_distance, depth.shape, coverage=config.wall_column_coverage,
                                 min_columns=config.min_wall_columns):
            # the offset moves with the floor shift: n.(p - f e_z) + o' = 0
            walls.append((p.normal.copy(), float(p.offset + p.normal[2] * floor_height)))
    extent = np.nanpercentile(flat_pts[usable, :2], [2, 98], axis=0) if usable.size else np.zeros((2, 2))
    room_size = float(np.hypot(*(extent[1] - extent[0])))
    return SceneGeometry(points=points, normals=normals, depth=depth, alignment=alignment,
                         room_points=room_points, room_normals=room_normals,
                         floor_height=floor_height, floor_found=floor_found, planes=planes,
                         plane_map=plane_map.reshape(depth.shape), walls=walls,
                         relative_depth=relative_depth(depth), room_size=room_size)


@dataclass
class SceneRecord:
    """The costly part of a :class:`SceneGeometry`, from which :func:`scene_from_record` rebuilds
    the whole scene exactly (a per-frame cache entry: arrays + JSON, no pickles; ~5 MB at
    640 x 480 instead of ~18 MB for the full scene).

    Stored: the camera-frame normals (the local-plane fit is most of the pass's cost), the room
    alignment, the RANSAC planes (normal, offset; their inliers are the pixels ``plane_map``
    gives them: each pixel belongs to at most one plane, the first that claims it), the floor,
    the walls and the room size. Rebuilt from the frame's depth: the points (back-projection),
    the room-frame points and normals (the same rotation and floor shift as
    :func:`analyse_scene`) and the relative depth.
    """

    normals: np.ndarray
    alignment: RoomAlignment
    floor_height: float
    floor_found: bool
    plane_normals: np.ndarray
    plane_offsets: np.ndarray
    plane_map: np.ndarray
    wall_normals: np.ndarray
    wall_offsets: np.ndarray
    room_size: float


def scene_record(scene: SceneGeometry) -> SceneRecord:
    """The :class:`SceneRecord` of a scene (what a cache stores)."""
    return SceneRecord(
        normals=scene.normals, alignment=scene.alignment, floor_height=float(scene.floor_height),
        floor_found=bool(scene.floor_found),
        plane_normals=np.array([p.normal for p in scene.planes], np.float64).reshape(-1, 3),
        plane_offsets=np.array([p.offset for p in scene.planes], np.float64),
        plane_map=scene.plane_map,
        wall_normals=np.array([n for n, _ in scene.walls], np.float64).reshape(-1, 3),
        wall_offsets=np.array([o for _, o in scene.walls], np.float64), room_size=float(scene.room_size))


def scene_from_record(record: SceneRecord, depth: np.ndarray, intrinsics: Intrinsics) -> SceneGeometry:
    """The :class:`SceneGeometry` :func:`analyse_scene` computed for ``depth`` (the same frame's
    depth and RGB intrinsics), rebuilt from its :class:`SceneRecord`: equal array for array
    (tested)."""
    points = backproject(depth, intrinsics)
    room_points = record.alignment.to_room(points).astype(np.float32)
    room_normals = record.alignment.to_room(record.normals).astype(np.float32)
    room_points[..., 2] -= record.floor_height
    flat_map = record.plane_map.ravel()
    planes = [Plane(normal=record.plane_normals[k], offset=float(record.plane_offsets[k]),
                    inliers=np.flatnonzero(flat_map == k)) for k in range(len(record.plane_offsets))]
    walls = [(record.wall_normals[k], float(record.wall_offsets[k])) for k in range(len(record.wall_offsets))]
    return SceneGeometry(points=points, normals=record.normals, depth=depth, alignment=record.alignment,
                         room_points=room_points, room_normals=room_normals,
                         floor_height=record.floor_height, floor_found=record.floor_found, planes=planes,
                         plane_map=record.plane_map, walls=walls, relative_depth=relative_depth(depth),
                         room_size=record.room_size)


def analyse_frame(frame: Frame, camera: CameraParams | Intrinsics,
                  config: GeometryConfig | None = None) -> SceneGeometry:
    """:func:`analyse_scene` on a :class:`~nyud.records.Frame` (its filled depth if present).

    ``camera``: the dataset's :class:`~nyud.camera.CameraParams` (its RGB intrinsics are used),
    or bare RGB intrinsics.
    """
    if isinstance(camera, CameraParams):
        return analyse_scene(frame_depth(frame), camera.rgb, frame.accel, config, camera)
    return analyse_scene(frame_depth(frame), camera, frame.accel, config)
