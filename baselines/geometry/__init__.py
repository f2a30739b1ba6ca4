"""Shared 3D scene geometry for every baseline (thesis Figure 7.1, sections 4.2 and 7.2).

One place for: back-projecting registered depth to a point cloud (:mod:`.pointcloud`), surface
normals (:mod:`.normals`), gravity / room alignment from three dominant orthogonal directions
seeded by the accelerometer (:mod:`.alignment`), RANSAC planes with point-to-plane and normal
agreement (:mod:`.planes`), and per-region 3D boxes, heights above the floor and footprints
(:mod:`.regions3d`). :func:`.scene.analyse_scene` runs the whole pass on one frame.
"""

from nyud.baselines.geometry.alignment import RoomAlignment, align_to_room, gravity_seed
from nyud.baselines.geometry.normals import estimate_normals
from nyud.baselines.geometry.planes import Plane, ransac_planes
from nyud.baselines.geometry.pointcloud import backproject, frame_depth
from nyud.baselines.geometry.regions3d import RegionGeometry, region_geometry
from nyud.baselines.geometry.scene import (
    GeometryConfig,
    SceneGeometry,
    analyse_frame,
    analyse_scene,
)

__all__ = [
    "GeometryConfig", "Plane", "RegionGeometry", "RoomAlignment", "SceneGeometry", "align_to_room",
    "analyse_frame", "analyse_scene",
    "backproject", "estimate_normals", "frame_depth", "gravity_seed", "ransac_planes",
    "region_geometry",
]
