"""Scene-completion ground truth of the synthetic captures (the ``completion`` task, thesis 8.5.2).

For a labelled frame, every cell of the camera-aligned voxel grid of
:mod:`nyud.metrics.completion` (registered RGB camera coordinates, 5 cm cells, shape
``(Z, Y, X) = (128, 96, 128)``) is

- **occupied** when its centre is inside a solid part of an object (a closed primitive: boxes,
  cylinders and the generator's other closed meshes; open sheets such as the room's floor, wall
  and ceiling quads have no inside), or outside the room's interior (below the floor, above the
  ceiling, beyond a wall: the room is solid outside, so a water-tight completion is rewarded);
- **evaluated** when its centre lies in the camera's view frustum (projects inside the image
  with ``z > 0``) and inside the room: the score is about the room's contents, not about the
  solid beyond its walls.

Files (``write_completion(OUT)`` after ``nyud synth``; attached to a build with
``nyud build --completion DIR``)::

    OUT/completion/<scene_id>/<depth stem>.npz    keys "completion_occupied", "completion_evaluated"
                                                  (bool, (128, 96, 128))
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from nyud.errors import InputFormatError
from nyud.metrics.completion import GRID_SHAPE, voxel_centres
from nyud.synth.truthio import write_npz

KEYS = ("completion_occupied", "completion_evaluated")
STRUCTURE = ("floor", "wall", "ceiling")


def camera_grid_points() -> np.ndarray:
    """``(Z, Y, X, 3)`` camera-frame centres of the completion grid's cells."""
    x, y, z = voxel_centres()
    zz, yy, xx = np.meshgrid(z, y, x, indexing="ij")
    return np.stack([xx, yy, zz], axis=-1)


def frustum_mask(points_cam: np.ndarray, intrinsics, width: int, height: int) -> np.ndarray:
    """Cells whose centre projects inside the image (``z > 0``)."""
    x, y, z = points_cam[..., 0], points_cam[..., 1], points_cam[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = intrinsics.fx * x / z + intrinsics.cx
        v = intrinsics.fy * y / z + intrinsics.cy
    return (z > 0) & (u >= -0.5) & (u < width - 0.5) & (v >= -0.5) & (v < height - 0.5)


def room_interior(points_world: np.ndarray, room: dict) -> np.ndarray:
    """Inside the union of the floor-plan rectangles ``(x0, z0, x1, z1)``, between floor and ceiling."""
    x, y, z = points_world[..., 0], points_world[..., 1], points_world[..., 2]
    inside = np.zeros(x.shape, dtype=bool)
    for x0, z0, x1, z1 in room["rects"]:
        inside |= (x >= x0) & (x <= x1) & (z >= z0) & (z <= z1)
    return inside & (y > 0.0) & (y < float(room["height"]))


def solid_occupancy_camera(meshes_cam: list[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """Grid cells inside any closed mesh given in camera coordinates (``(Z, Y, X)`` bool).

    open3d ``RaycastingScene.compute_occupancy``, one mesh at a time over the cells of its
    bounding box only (overlapping solids must not cancel by parity, and most cells are far
    from any given part).
    """
    import open3d as o3d

    from nyud.metrics.completion import GRID_ORIGIN, VOXEL_SIZE

    occupied = np.zeros(GRID_SHAPE, dtype=bool)
    origin = np.asarray(GRID_ORIGIN)
    size_xyz = np.array(GRID_SHAPE[::-1])
    x, y, z = voxel_centres()
    for vertices, triangles in meshes_cam:
        lo = np.floor((vertices.min(axis=0) - origin) / VOXEL_SIZE).astype(int)
        hi = np.ceil((vertices.max(axis=0) - origin) / VOXEL_SIZE).astype(int)
        lo, hi = np.clip(lo, 0, size_xyz), np.clip(hi + 1, 0, size_xyz)
        if np.any(hi <= lo):
            continue
        zz, yy, xx = np.meshgrid(z[lo[2]:hi[2]], y[lo[1]:hi[1]], x[lo[0]:hi[0]], indexing="ij")
        query = np.stack([xx, yy, zz], axis=-1).reshape(-1, 3).astype(np.float32)
        scene = o3d.t.geometry.RaycastingScene()
        scene.add_triangles(o3d.core.Tensor(vertices.astype(np.float32)),
                            o3d.core.Tensor(triangles.astype(np.uint32)))
        inside = scene.compute_occupancy(o3d.core.Tensor(query)).numpy().reshape(zz.shape) > 0.5
        occupied[lo[2]:hi[2], lo[1]:hi[1], lo[0]:hi[0]] |= inside
    return occupied


def truth_objects(scene_dict: dict, path: Path | str = "scene.json") -> list[tuple[str, list]]:
    """``(name, parts)`` of every object of a capture's ``truth/<scene>/scene.json``, the parts
    rebuilt from their records (:func:`nyud.synth.scene.part_from_dict`): the capture's own
    geometry, whatever the current generator would make from the scene's seed."""
    from nyud.synth.scene import part_from_dict

    try:
        return [(str(obj["name"]), [part_from_dict(record) for record in obj["parts"]])
                for obj in scene_dict["objects"]]
    except (KeyError, TypeError, ValueError) as exc:
        raise InputFormatError("malformed object parts", path=path, field="objects", got=str(exc)) from None


def closed_part_meshes(scene) -> list[tuple[np.ndarray, np.ndarray]]:
    """The watertight part meshes of every non-structure object of a synth ``Scene`` (or of
    :func:`truth_objects`' ``(name, parts)`` list)."""
    import open3d as o3d

    from nyud.synth.geometry import Mesh

    objects = [(o.name, o.parts) for o in scene.objects] if hasattr(scene, "objects") else scene
    meshes = []
    for name, parts in objects:
        if name in STRUCTURE:
            continue
        for part in parts:
            # curved parts are Mesh records (arrays); boxes, cylinders and polygons build theirs
            vertices, triangles = (part.vertices, part.triangles) if isinstance(part, Mesh) else part.triangles()
            mesh = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(np.asarray(vertices, np.float64)),
                                             o3d.utility.Vector3iVector(np.asarray(triangles, np.int32)))
            mesh.remove_duplicated_vertices()
            if mesh.is_watertight():
                meshes.append((np.asarray(vertices, np.float32), np.asarray(triangles, np.uint32)))
    return meshes


def completion_truth(scene, room: dict, rotation: np.ndarray, centre: np.ndarray, intrinsics,
                     width: int, height: int, meshes=None) -> tuple[np.ndarray, np.ndarray]:
    """``(occupied, evaluated)`` of one view (module docstring); pose is camera-to-world."""
    cam = camera_grid_points()
    r, c = np.asarray(rotation, np.float64), np.asarray(centre, np.float64)
    world = cam @ r.T + c
    meshes = closed_part_meshes(scene) if meshes is None else meshes
    meshes_cam = [((v.astype(np.float64) - c) @ r, t) for v, t in meshes]
    interior = room_interior(world, room)
    occupied = ~interior | solid_occupancy_camera(meshes_cam)
    evaluated = frustum_mask(cam, intrinsics, width, height) & interior
    assert occupied.shape == GRID_SHAPE
    return occupied, evaluated


def write_scene_completion(out: str | Path, scene_id: str, frame_ids: list[str], *, camera=None) -> int:
    """Write the completion truth of one scene's labelled frames; returns the count.

    The geometry is the capture's own (:func:`truth_objects`), so the truth stays right for a
    capture made by an older generator."""
    from nyud.camera import CameraParams

    out = Path(out)
    truth = out / "truth" / scene_id
    try:
        scene_dict = json.loads((truth / "scene.json").read_text())
    except (OSError, ValueError) as exc:
        raise InputFormatError(f"unreadable scene truth ({exc.__class__.__name__})",
                               path=truth / "scene.json") from None
    camera = camera or CameraParams.nyu_v2()
    objects = truth_objects(scene_dict, truth / "scene.json")
    meshes = closed_part_meshes(objects)
    intr = camera.rgb
    count = 0
    for frame_id in frame_ids:
        stem = frame_id.split("/", 1)[1]
        info = json.loads((truth / f"{stem}.json").read_text())
        pose = info["rgb_pose"]
        occupied, evaluated = completion_truth(objects, scene_dict["room"], np.asarray(pose["rotation"]),
                                               np.asarray(pose["centre"]), intr, intr.width, intr.height,
                                               meshes=meshes)
        write_npz(out / "completion" / scene_id / f"{stem}.npz",
                  {KEYS[0]: occupied, KEYS[1]: evaluated})
        count += 1
    return count


def write_completion(out: str | Path, *, camera=None, scenes: list[str] | None = None) -> int:
    """Completion truth of every labelled frame of a finished ``nyud synth`` output (or of the
    named ``scenes``; an unknown one raises InputFormatError)."""
    out = Path(out)
    listed = json.loads((out / "scenes.json").read_text())["scenes"]
    if scenes is not None:
        unknown = sorted(set(scenes) - {s["id"] for s in listed})
        if unknown:
            raise InputFormatError("no such scene in the synthetic capture", path=out / "scenes.json",
                                   field="scenes", got=unknown)
        listed = [s for s in listed if s["id"] in set(scenes)]
    return sum(write_scene_completion(out, s["id"], s["labelled"], camera=camera) for s in listed)
