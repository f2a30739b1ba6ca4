"""True *support extent* of the labelled synthetic frames (thesis section 8.5, Fig. 8.5(b)).

The scene-completion experiments of the thesis (chapter 8) extend the visible parts of support
planes — the floor inside the room boundary, table tops, beds — behind the objects that hide
them, and score the extended extent in the image with the boundary-band (trimap) error of
section 8.5.1 (:mod:`nyud.metrics.extent`). Fig. 8.5(b) shows the ground truth of that task,
the "ground truth support extent": every pixel of the image that *looks at a support surface*,
whether or not something stands in front of it.

Definition (also in docs/extent.md). For a labelled frame with undistorted pinhole RGB camera
``K`` and pose ``P_world = R @ P_cam + C`` (world y up, camera OpenCV x right, y down, z
forward; docs/synthetic-capture.md), pixel ``(u, v)`` (0-based centres) has the ray
``C + t R K^-1 [u, v, 1]^T``, ``t > 0``. The pixel is in the **support extent** iff its ray
meets a **support surface**, *considering only the support surfaces* (every other object is
transparent, so hidden parts count). Support surfaces are the horizontal (``|n_y| >= cos 10°``),
upward-facing planar faces (``OUT/truth/<scene>/scene.json`` ``planes``) of

* the floor (structure class 1: its polygons are the room's floor-plan rectangles, so the floor
  is bounded by the room outline);
* furniture (structure class 3: tables, desks, beds, sofas, chairs, shelves, ...) and counters
  (:data:`SUPPORT_CLASSES`) — every horizontal top face, shelf boards included;
* props that hold another object from below in the scene (a book under a cup, a plate, a box
  on a box): their top faces.

"Upward-facing" means the outward normal of a solid's face points up (box tops, cylinder caps);
a polygon sheet (the floor) is one-sided upwards. A surface counts only when the camera centre is
above it: an upward face can be met from above only, so a bookshelf top above the camera, seen
from below, is not in the extent.

The rays are cast with open3d's ``RaycastingScene`` over the triangulated support polygons (all
generated polygons are convex: rectangles, 24-gon cylinder caps), with exactly the float32 pixel
rays the generator rendered the truth with (:func:`nyud.synth.rig.pixel_rays`), so the visible
floor of the truth labels lies inside the extent pixel for pixel.

Files: :func:`write_extents` reads a finished ``nyud synth`` output folder ``OUT`` and writes
``OUT/extents/<scene_id>/<depth stem>.npz`` (key ``extent``, bool ``(H, W)``) for every labelled
frame, atomically; :func:`write_scene_extents` does one scene (for the generator's per-scene
task, once ``truth/<scene_id>/`` is written); ``nyud build --extents OUT/extents`` stores them
with the frames.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from nyud.camera import CameraParams, Intrinsics
from nyud.errors import InputFormatError

#: class names whose horizontal top faces are support surfaces (NYU 894-vocabulary names):
#: the floor, every piece of furniture of the generator (structure class 3) and counters
SUPPORT_CLASSES: frozenset[str] = frozenset({
    "floor", "counter", "table", "desk", "coffee table", "night stand", "dresser", "cabinet",
    "bookshelf", "shelves", "bed", "sofa", "chair", "wardrobe", "refridgerator", "toilet", "bathtub",
    "garbage bin",
})

#: a face is horizontal when its unit normal's vertical component is at least this (10 degrees)
HORIZONTAL_COS = math.cos(math.radians(10.0))

#: folder (under the synth output) and npz key of the extent files
EXTENTS_DIR = "extents"
EXTENT_KEY = "extent"

#: planes per part type in ``scene.json`` (``SceneObject.to_dict`` concatenates parts' planes)
_PLANES_PER_PART = {"box": 6, "cylinder": 2, "polygon": 1}


@dataclass(frozen=True)
class SupportSurface:
    """One horizontal, upward-facing support polygon of a scene (world coordinates)."""

    object_id: int
    name: str
    height: float
    polygon: np.ndarray  # (N, 3) corners in order

    @property
    def area(self) -> float:
        """Area of the polygon in the floor plane (shoelace formula over x, z)."""
        x, z = self.polygon[:, 0], self.polygon[:, 2]
        return float(abs(np.dot(x, np.roll(z, -1)) - np.dot(z, np.roll(x, -1))) / 2)


# -- which faces are support surfaces (pure) ----------------------------------------------------

def _part_kinds(obj: dict) -> list[str]:
    """The part type of each of ``obj["planes"]``, in order (solid faces vs one-sided sheets)."""
    kinds: list[str] = []
    for part in obj.get("parts", []):
        kinds += [part["type"]] * _PLANES_PER_PART.get(part["type"], 0)
    if len(kinds) != len(obj["planes"]):  # unknown layout: treat every plane as a solid face
        return ["box"] * len(obj["planes"])
    return kinds


def supporting_objects(scene: dict) -> set[int]:
    """Object ids whose horizontal top faces are support surfaces (see the module docstring)."""
    objects = scene["objects"]
    below = {o["supporter"] for o in objects
             if o.get("supporter") is not None and o.get("support_type") == 1}
    return {o["object_id"] for o in objects
            if o["structure_class"] == 1 or o["name"] in SUPPORT_CLASSES or o["object_id"] in below}


def support_surfaces(scene: dict, *, path: str | Path | None = None) -> list[SupportSurface]:
    """All support polygons of a ``scene.json`` (any camera; see :func:`visible_from`).

    Raises
    ------
    InputFormatError
        An object lacks ``planes`` or has a malformed or non-convex support polygon (naming
        ``path`` and the object).
    """
    out: list[SupportSurface] = []
    try:
        chosen = supporting_objects(scene)
    except (KeyError, TypeError) as exc:
        raise InputFormatError(f"scene objects lack a field: {exc}", path=path,
                               field="objects") from None
    for obj in scene["objects"]:
        if obj["object_id"] not in chosen:
            continue
        try:
            planes = obj["planes"]
            kinds = _part_kinds(obj)
            for plane, kind in zip(planes, kinds):
                normal = np.asarray(plane["normal"], dtype=np.float64)
                polygon = np.asarray(plane["polygon"], dtype=np.float64)
                if polygon.ndim != 2 or polygon.shape[1] != 3 or len(polygon) < 3:
                    raise ValueError(f"polygon of shape {polygon.shape}")
                # solids: outward normal up; sheets (the floor's polygons) are one-sided upwards
                vertical = normal[1] if kind != "polygon" else abs(normal[1])
                if vertical < HORIZONTAL_COS:
                    continue
                fan_triangles(polygon)  # convex, or a ValueError naming the object below
                out.append(SupportSurface(int(obj["object_id"]), str(obj["name"]),
                                          float(polygon[:, 1].mean()), polygon))
        except (KeyError, TypeError, ValueError) as exc:
            raise InputFormatError(f"malformed plane of object {obj.get('object_id')} "
                                   f"({obj.get('name')}): {exc}", path=path,
                                   field="objects.planes") from None
    return out


def visible_from(surfaces: Iterable[SupportSurface], centre: np.ndarray) -> list[SupportSurface]:
    """The surfaces an upward ray can meet from ``centre``: those strictly below the camera."""
    cy = float(np.asarray(centre)[1])
    return [s for s in surfaces if s.height < cy]


def fan_triangles(polygon: np.ndarray) -> np.ndarray:
    """Triangles ``(N-2, 3)`` of a convex polygon as a fan from its first corner.

    Raises
    ------
    ValueError
        The polygon is not convex (its turn directions change sign).
    """
    p = np.asarray(polygon, dtype=np.float64)
    n = len(p)
    normal = np.cross(p[1] - p[0], p[2] - p[0])
    turns = np.array([np.dot(np.cross(p[(i + 1) % n] - p[i], p[(i + 2) % n] - p[(i + 1) % n]), normal)
                      for i in range(n)])
    if np.any(turns < -1e-9 * max(1.0, float(np.abs(turns).max()))):
        raise ValueError("support polygon is not convex")
    k = np.arange(1, n - 1)
    return np.stack([np.zeros_like(k), k, k + 1], 1)


# -- ray casting --------------------------------------------------------------------------------

def camera_rays(intr: Intrinsics) -> np.ndarray:
    """Undistorted pinhole rays ``(H, W, 3)`` float32, camera z = 1, at 0-based pixel centres."""
    from nyud.synth.rig import pixel_rays

    return pixel_rays(intr, distorted=False).astype(np.float32)


def support_extent(surfaces: list[SupportSurface], rotation: np.ndarray, centre: np.ndarray,
                   intr: Intrinsics, rays: np.ndarray | None = None) -> np.ndarray:
    """Boolean ``(H, W)``: which pixels' rays meet one of ``surfaces`` (thesis Fig. 8.5(b)).

    Parameters
    ----------
    surfaces
        Support polygons (:func:`support_surfaces`); those not below the camera are ignored.
    rotation, centre
        Camera pose, ``P_world = rotation @ P_cam + centre``.
    intr
        Pinhole intrinsics of the (undistorted) image.
    rays
        Optional precomputed :func:`camera_rays` of ``intr``.
    """
    import open3d as o3d

    rotation = np.asarray(rotation, dtype=np.float64)
    centre = np.asarray(centre, dtype=np.float64)
    rays_cam = camera_rays(intr) if rays is None else rays
    shape = rays_cam.shape[:2]
    usable = visible_from(surfaces, centre)
    if not usable:
        return np.zeros(shape, dtype=bool)
    verts, tris, offset = [], [], 0
    for s in usable:
        t = fan_triangles(s.polygon)
        verts.append(s.polygon)
        tris.append(t + offset)
        offset += len(s.polygon)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(np.concatenate(verts).astype(np.float32)),
                        o3d.core.Tensor(np.concatenate(tris).astype(np.uint32)))
    # the same float32 arithmetic as the generator's renderer, so the rays are bit-identical
    buf = np.empty(shape + (6,), np.float32)
    np.matmul(rays_cam, rotation.T.astype(np.float32), out=buf[..., 3:])
    buf[..., :3] = centre.astype(np.float32)
    hit = scene.cast_rays(o3d.core.Tensor.from_numpy(buf), nthreads=1)["t_hit"].numpy()
    return np.isfinite(hit)


# -- files --------------------------------------------------------------------------------------

def _read_json(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise InputFormatError("file not found (is this a finished `nyud synth` output?)",
                               path=path) from None
    except (OSError, ValueError) as exc:
        raise InputFormatError(f"unreadable JSON: {exc}", path=path) from None


def synth_camera(out_dir: str | Path) -> CameraParams:
    """``OUT/calibration/truth.json`` (the rendering camera), else NYU V2's, which the generator
    always renders with (the file is absent when no calibration views were generated)."""
    path = Path(out_dir) / "calibration" / "truth.json"
    if path.is_file():
        return CameraParams.from_dict(_read_json(path), path=path)
    return CameraParams.nyu_v2()


def labelled_frames(out_dir: str | Path) -> Iterator[tuple[str, str]]:
    """``(scene_id, frame_id)`` of every labelled frame listed in ``OUT/scenes.json``."""
    path = Path(out_dir) / "scenes.json"
    index = _read_json(path)
    try:
        for scene in index["scenes"]:
            for frame_id in scene["labelled"]:
                yield scene["id"], frame_id
    except (KeyError, TypeError) as exc:
        raise InputFormatError("scenes.json lacks the scene list", path=path,
                               field=str(exc)) from None


def frame_pose(out_dir: str | Path, frame_id: str) -> tuple[np.ndarray, np.ndarray]:
    """``(rotation, centre)`` of the RGB camera of a labelled frame (``truth/<id>.json``)."""
    path = Path(out_dir) / "truth" / f"{frame_id}.json"
    data = _read_json(path)
    try:
        pose = data["rgb_pose"]
        rotation = np.asarray(pose["rotation"], dtype=np.float64)
        centre = np.asarray(pose["centre"], dtype=np.float64)
    except (KeyError, TypeError, ValueError) as exc:
        raise InputFormatError("frame truth lacks the RGB pose", path=path, frame=frame_id,
                               field=f"rgb_pose ({exc})") from None
    if rotation.shape != (3, 3) or centre.shape != (3,):
        raise InputFormatError("malformed RGB pose", path=path, frame=frame_id, field="rgb_pose",
                               expected="rotation 3x3, centre 3", got=(rotation.shape, centre.shape))
    return rotation, centre


def scene_surfaces(out_dir: str | Path, scene_id: str) -> list[SupportSurface]:
    """Support polygons of ``OUT/truth/<scene_id>/scene.json``."""
    path = Path(out_dir) / "truth" / scene_id / "scene.json"
    return support_surfaces(_read_json(path), path=path)


def frame_extent(out_dir: str | Path, frame_id: str, *, camera: CameraParams | None = None,
                 surfaces: list[SupportSurface] | None = None) -> np.ndarray:
    """The true support extent of one labelled frame of a synth output, bool ``(H, W)``."""
    camera = camera or synth_camera(out_dir)
    if surfaces is None:
        surfaces = scene_surfaces(out_dir, frame_id.partition("/")[0])
    rotation, centre = frame_pose(out_dir, frame_id)
    return support_extent(surfaces, rotation, centre, camera.rgb)


def extent_path(folder: str | Path, frame_id: str) -> Path:
    """``<folder>/<scene_id>/<depth stem>.npz``."""
    return Path(folder) / f"{frame_id}.npz"


def write_scene_extents(out_dir: str | Path, scene_id: str, frame_ids: Iterable[str] | None = None,
                        dest: str | Path | None = None, *, camera: CameraParams | None = None,
                        rays: np.ndarray | None = None) -> int:
    """Write the support extents of one scene's labelled frames (what a per-scene task can call).

    ``frame_ids`` default to the scene's frame truth files ``truth/<scene_id>/d-*.json``, so this
    needs neither ``scenes.json`` nor the other scenes. Returns the number of files written.
    """
    from nyud.io import atomic_write_bytes, npz_bytes

    out_dir = Path(out_dir)
    dest = out_dir / EXTENTS_DIR if dest is None else Path(dest)
    camera = camera or synth_camera(out_dir)
    rays = camera_rays(camera.rgb) if rays is None else rays
    if frame_ids is None:
        frame_ids = [f"{scene_id}/{p.stem}" for p in sorted((out_dir / "truth" / scene_id).glob("d-*.json"))]
    surfaces = scene_surfaces(out_dir, scene_id)
    count = 0
    for frame_id in frame_ids:
        rotation, centre = frame_pose(out_dir, frame_id)
        mask = support_extent(surfaces, rotation, centre, camera.rgb, rays=rays)
        atomic_write_bytes(extent_path(dest, frame_id), npz_bytes({EXTENT_KEY: mask}))
        count += 1
    return count


def write_extents(out_dir: str | Path, dest: str | Path | None = None, *,
                  camera: CameraParams | None = None) -> int:
    """Write the support extent of every labelled frame of a ``nyud synth`` output.

    Parameters
    ----------
    out_dir
        A finished synth output folder (``scenes.json``, ``truth/``); only read.
    dest
        Output folder (default ``out_dir/extents``); files ``<scene>/<stem>.npz`` with key
        ``extent`` (bool), each written atomically, overwriting an earlier run's files.
    camera
        The rendering camera (default: ``calibration/truth.json``, else NYU V2's).

    Returns
    -------
    int
        The number of extent files written.
    """
    from nyud.progress import track

    out_dir = Path(out_dir)
    camera = camera or synth_camera(out_dir)
    rays = camera_rays(camera.rgb)
    by_scene: dict[str, list[str]] = {}
    for scene_id, frame_id in labelled_frames(out_dir):
        by_scene.setdefault(scene_id, []).append(frame_id)
    count = 0
    for scene_id, frame_ids in track(list(by_scene.items()), total=len(by_scene), desc="extents"):
        count += write_scene_extents(out_dir, scene_id, frame_ids, dest, camera=camera, rays=rays)
    return count
