"""Whole-scene reconstruction and volume augmentation (thesis sections 8.1, 8.3.6, 8.3.7, 8.4).

The chapter's input is a KinectFusion volume of a whole scan. Here a scene's depth sequence is
fused into a dense TSDF (:func:`nyud.baselines.geometry.tsdf.fuse_sequence`) in the **world
frame** of the capture (y up, the floor at ``y = 0``), with either

- the **true poses** of the capture (the synthetic truth), or
- **tracked poses** (:func:`track_icp`): frame-to-frame point-to-plane ICP (open3d
  ``registration_icp``), KinectFusion's own tracking principle, anchored at the first frame's
  true pose: the realistic pose-error variant. (The issue suggests open3d's RGB-D odometry;
  the raw RGB stream is not registered to the depth frames, so we track on depth only.)

:func:`augment_scene` then runs the chapter on the fused volume:

1. planes of the fused surface (marching-cubes vertices and normals) by the Hough of section
   8.2, labelled floor / wall / ceiling / internal by the hand-written height rules of
   :func:`nyud.baselines.extent.completion.rule_classes` (the learned plane forest's features
   are per frame and do not apply to a fused scene; stated, not hidden);
2. the **scene boundary** (section 8.3.6): free space and wall points projected onto the floor,
   completed by the CCRF;
3. **plane extension** (section 8.3.7) of every internal horizontal plane;
4. **augmentation** (section 8.4): the completed boundary, sampled from floor to ceiling, and the
   extended plane cells are written into the TSDF along their normals
   (:func:`nyud.baselines.extent.completion.augment_volume`; every voxel met, or with
   ``unknown_only`` only never-observed voxels).

:func:`surface_report` measures a reconstruction against the true scene geometry: the distance
of the reconstructed surface to the true surfaces (accuracy) and the share of the true room
structure (floor, walls, ceiling) the reconstruction reaches within two voxels (coverage), so
augmentation's gain is a number.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from nyud.baselines.extent.completion import (
    CompletionConfig,
    augment_volume,
    complete_ternary,
    extend_plane,
    floor_plan_image,
    rule_classes,
)
from nyud.baselines.geometry.hough_planes import HoughPlaneConfig, detect_planes
from nyud.baselines.geometry.tsdf import Intrinsics, TSDFVolume, VolumeSpec

Pose = tuple[np.ndarray, np.ndarray]   # camera-to-world (rotation, centre)


# ------------------------------------------------------------------------ volume of a room
def room_volume_spec(rects: list[list[float]], height: float, voxel: float, *, margin: float = 0.2) -> VolumeSpec:
    """The cube of ``voxel`` cells covering a room's floor-plan rectangles ``(x0, z0, x1, z1)``
    and its height, plus ``margin`` metres on every side."""
    r = np.asarray(rects, np.float64).reshape(-1, 4)
    lo = np.array([r[:, 0].min(), 0.0, r[:, 1].min()]) - margin
    hi = np.array([r[:, 2].max(), float(height), r[:, 3].max()]) + margin
    resolution = int(np.ceil((hi - lo).max() / voxel))
    return VolumeSpec(origin=tuple(float(v) for v in lo), voxel=float(voxel), resolution=resolution)


# ------------------------------------------------------------------------ tracking
def backproject(depth: np.ndarray, intrinsics: Intrinsics, stride: int = 4) -> np.ndarray:
    """Camera-frame points ``(N, 3)`` of every ``stride``-th valid pixel of a depth map
    (:func:`nyud.baselines.geometry.pointcloud.backproject`, subsampled)."""
    from nyud.baselines.geometry.pointcloud import backproject as point_image

    pts = point_image(np.asarray(depth, np.float32), intrinsics)[::stride, ::stride].reshape(-1, 3)
    ok = np.isfinite(pts[:, 2]) & (pts[:, 2] > 0)
    return pts[ok].astype(np.float64)


def track_icp(depths: list[np.ndarray], intrinsics: Intrinsics, first_pose: Pose, *,
              max_distance: float = 0.1, stride: int = 4) -> list[Pose]:
    """Camera-to-world poses by frame-to-frame point-to-plane ICP (module docstring).

    Frame ``k``'s pose is frame ``k-1``'s composed with the ICP transform that aligns frame
    ``k``'s points to frame ``k-1``'s (initialised at identity: consecutive frames are close);
    errors accumulate as drift, as in any odometry.
    """
    import open3d as o3d

    reg = o3d.pipelines.registration
    poses = [(np.asarray(first_pose[0], np.float64), np.asarray(first_pose[1], np.float64))]
    previous = None
    for depth in depths:
        cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(backproject(depth, intrinsics, stride)))
        cloud.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=0.1, max_nn=30))
        if previous is not None:
            result = reg.registration_icp(cloud, previous, max_distance, np.eye(4),
                                          reg.TransformationEstimationPointToPlane())
            t = np.asarray(result.transformation)   # P_prev = t[:3,:3] P_k + t[:3, 3]
            r_prev, c_prev = poses[-1]
            poses.append((r_prev @ t[:3, :3], r_prev @ t[:3, 3] + c_prev))
        previous = cloud
    return poses


def pose_errors(estimated: list[Pose], true: list[Pose]) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame position error (metres) and rotation error (degrees) of estimated poses."""
    dist = np.array([np.linalg.norm(np.asarray(c) - np.asarray(ct)) for (_, c), (_, ct) in zip(estimated, true)])
    angles = []
    for (r, _), (rt, _) in zip(estimated, true):
        cos = (np.trace(np.asarray(rt).T @ np.asarray(r)) - 1.0) / 2.0
        angles.append(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))
    return dist, np.array(angles)


# ------------------------------------------------------------------------ augmentation
@dataclass(frozen=True)
class SceneAugmentation:
    tsdf: np.ndarray               # augmented (R, R, R), units of the truncation
    weight: np.ndarray
    floor_plan: np.ndarray         # completed interior, top-down bool (rows = world z)
    floor_plan_observed: np.ndarray
    plan_origin: tuple[float, float]   # world (x, z) of the top-down grid's corner
    plan_step: float
    planes: int
    internal_planes: int
    boundary_voxels: int
    plane_voxels: int
    info: dict = field(default_factory=dict)


def volume_room_points(spec: VolumeSpec) -> np.ndarray:
    """``(R, R, R, 3)`` room coordinates of the voxel centres: ``(x, z, y)`` of the world, so the
    third coordinate is the height above the floor as the chapter's functions expect."""
    centres = spec.centres()
    return centres[..., [0, 2, 1]]


def surface_points(volume: TSDFVolume, *, max_points: int = 200_000) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and unit vertex normals (towards free space) of the fused surface, world frame."""
    mesh = volume.mesh()
    mesh.compute_vertex_normals()
    pts, nrm = np.asarray(mesh.vertices), np.asarray(mesh.vertex_normals)
    if len(pts) > max_points:   # an even subsample keeps the Hough affordable
        keep = np.linspace(0, len(pts) - 1, max_points).astype(np.int64)
        pts, nrm = pts[keep], nrm[keep]
    return pts, nrm


def augment_scene(volume: TSDFVolume, config: CompletionConfig | None = None, *,
                  unknown_only: bool = False, ceiling_height: float | None = None) -> SceneAugmentation:
    """Sections 8.2-8.4 on a fused world-frame volume (module docstring)."""
    config = config or CompletionConfig()
    spec = volume.spec
    step = spec.voxel
    tsdf, weight = volume.tsdf_and_weight()
    states = volume.states()
    room = volume_room_points(spec)
    pts_w, nrm_w = surface_points(volume)
    pts, nrm = pts_w[:, [0, 2, 1]], nrm_w[:, [0, 2, 1]]
    planes = detect_planes(pts, nrm, HoughPlaneConfig(min_points=config.min_points)) if len(pts) else []
    feats = np.array([[p.normal[2], abs(p.normal[2]), pts[p.points, 2].mean(), pts[p.points, 2].min(),
                       pts[p.points, 2].max()] + [0.0] * 5 for p in planes]).reshape(len(planes), 10)
    classes = rule_classes(feats) if len(planes) else np.zeros(0, np.int64)
    walls = [pts[p.points] for p, k in zip(planes, classes) if k == 1]
    wall_points = np.concatenate(walls) if walls else np.zeros((0, 3))
    observed, top = floor_plan_image(states, room, wall_points, step=step)
    plan = complete_ternary(observed, config)
    observed_heights = pts[:, 2] if len(pts) else np.array([2.5])
    top_height = float(ceiling_height if ceiling_height is not None else np.percentile(observed_heights, 99.5))

    # 4a. the completed boundary, floor to ceiling: interior cells next to exterior ones
    inner = plan.copy()
    edge = np.zeros_like(plan)
    edge[1:-1, 1:-1] = inner[1:-1, 1:-1] & ~(inner[:-2, 1:-1] & inner[2:, 1:-1] & inner[1:-1, :-2] & inner[1:-1, 2:])
    er, ec = np.nonzero(edge)
    # inward normal: towards the interior (gradient of a smoothed interior indicator)
    from scipy import ndimage

    smooth = ndimage.gaussian_filter(plan.astype(np.float64), 1.5)
    gr, gc = np.gradient(smooth)
    g = np.stack([gc[er, ec], gr[er, ec]], 1)      # room (x, y) order
    g /= np.maximum(np.linalg.norm(g, axis=1, keepdims=True), 1e-9)
    xy = np.stack([top.x0 + (ec + 0.5) * top.step, top.y0 + (er + 0.5) * top.step], 1)
    heights = np.arange(step / 2, top_height, step)
    surf_room = [np.column_stack([np.repeat(xy, len(heights), 0), np.tile(heights, len(xy))])]
    surf_norm = [np.column_stack([np.repeat(g, len(heights), 0), np.zeros(len(xy) * len(heights))])]
    boundary_voxels = len(xy) * len(heights)

    # 4b. the extended internal horizontal planes, normal up
    plane_voxels, internal = 0, 0
    for plane, k in zip(planes, classes):
        height = float(pts[plane.points, 2].mean())
        if k != 3 or abs(plane.normal[2]) < config.horizontal or height < config.min_height:
            continue
        internal += 1
        ext = extend_plane(pts[plane.points, :2], height, states, room, config, step=step)
        rr, cc = np.nonzero(ext.extent & (ext.observed != 1))
        h, w = ext.extent.shape
        rel = np.stack([cc - (w - 1) / 2, rr - (h - 1) / 2], 1) * ext.step
        cells = ext.centre + rel @ ext.axes
        surf_room.append(np.column_stack([cells, np.full(len(cells), height)]))
        surf_norm.append(np.tile([0.0, 0.0, 1.0], (len(cells), 1)))
        plane_voxels += len(cells)

    surf = np.concatenate(surf_room)
    normals = np.concatenate(surf_norm)
    # room (x, z_world, y_world) -> voxel index [x, y, z] of the world-frame volume
    world = surf[:, [0, 2, 1]]
    index = (world - np.asarray(spec.origin)) / step - 0.5
    normals_index = normals[:, [0, 2, 1]]
    inside = np.all((index >= 0) & (index < spec.resolution), axis=1)
    trunc_voxels = max(1, int(round(spec.trunc / step)))
    new_t, new_w = augment_volume(tsdf, weight, index[inside], normals_index[inside],
                                  trunc_voxels=trunc_voxels, unknown_only=unknown_only)
    return SceneAugmentation(new_t, new_w, plan, observed == 1, (top.x0, top.y0), top.step, len(planes),
                             internal, boundary_voxels, plane_voxels,
                             {"ceiling_height": top_height, "classes": [int(k) for k in classes]})


def augmented_volume(volume: TSDFVolume, augmentation: SceneAugmentation) -> TSDFVolume:
    """A new volume holding the augmented values (the fused volume is unchanged)."""
    out = TSDFVolume(volume.spec)
    out.inject(augmentation.tsdf, augmentation.weight)
    out.frames = volume.frames
    return out


# ------------------------------------------------------------------------ measuring
def floor_plan_iou(augmentation: SceneAugmentation, plan: np.ndarray, resolution: float) -> float:
    """IoU of the completed interior with the true floor plan (``plan[z_cell, x_cell] > 0``
    inside the room, origin at world ``(0, 0)``), over the cells of our top-down grid."""
    h, w = augmentation.floor_plan.shape
    rows, cols = np.mgrid[:h, :w]
    x = augmentation.plan_origin[0] + (cols + 0.5) * augmentation.plan_step
    z = augmentation.plan_origin[1] + (rows + 0.5) * augmentation.plan_step
    pr, pc = np.floor(z / resolution).astype(np.int64), np.floor(x / resolution).astype(np.int64)
    ok = (pr >= 0) & (pr < plan.shape[0]) & (pc >= 0) & (pc < plan.shape[1])
    truth = np.zeros((h, w), bool)
    truth[ok] = plan[pr[ok], pc[ok]] > 0
    union = (truth | augmentation.floor_plan).sum()
    return float((truth & augmentation.floor_plan).sum() / union) if union else float("nan")


def surface_report(mesh, true_meshes: list[tuple[np.ndarray, np.ndarray]],
                   structure_meshes: list[tuple[np.ndarray, np.ndarray]], voxel: float, *,
                   samples: int = 50_000, seed: int = 0) -> dict:
    """Accuracy and structure coverage of a reconstructed ``mesh`` (open3d TriangleMesh).

    - ``accuracy_median`` / ``accuracy_p90``: distance (m) of the mesh's vertices to the nearest
      true surface (every object and the room);
    - ``structure_coverage``: share of ``samples`` points drawn uniformly (by area) on the true
      floor, walls and ceiling that lie within ``2 * voxel`` of the mesh.
    """
    import open3d as o3d

    def scene_of(meshes):
        scene = o3d.t.geometry.RaycastingScene()
        for v, t in meshes:
            scene.add_triangles(o3d.core.Tensor(np.asarray(v, np.float32)), o3d.core.Tensor(np.asarray(t, np.uint32)))
        return scene

    verts = np.asarray(mesh.vertices, np.float32)
    out = {"vertices": int(len(verts))}
    if len(verts):
        d = scene_of(true_meshes).compute_distance(o3d.core.Tensor(verts)).numpy()
        out["accuracy_median"], out["accuracy_p90"] = float(np.median(d)), float(np.percentile(d, 90))
    sample = sample_on_triangles(structure_meshes, samples, seed)
    if len(verts) and len(np.asarray(mesh.triangles)):
        recon = scene_of([(verts, np.asarray(mesh.triangles, np.uint32))])
        d = recon.compute_distance(o3d.core.Tensor(sample.astype(np.float32))).numpy()
        out["structure_coverage"] = float(np.mean(d <= 2 * voxel))
    else:
        out["structure_coverage"] = 0.0
    return out


def sample_on_triangles(meshes: list[tuple[np.ndarray, np.ndarray]], count: int, seed: int = 0) -> np.ndarray:
    """``count`` points uniform by area on the triangles of ``meshes`` (seeded)."""
    tris = np.concatenate([np.asarray(v, np.float64)[np.asarray(t)] for v, t in meshes])   # (T, 3, 3)
    area = 0.5 * np.linalg.norm(np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]), axis=1)
    rng = np.random.default_rng(seed)
    pick = rng.choice(len(tris), size=count, p=area / area.sum())
    a, b = rng.random(count), rng.random(count)
    flip = a + b > 1
    a[flip], b[flip] = 1 - a[flip], 1 - b[flip]
    t = tris[pick]
    return t[:, 0] + a[:, None] * (t[:, 1] - t[:, 0]) + b[:, None] * (t[:, 2] - t[:, 0])
