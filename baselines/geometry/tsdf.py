"""TSDF fusion of depth maps (thesis section 8.1's KinectFusion input), on open3d.

A :class:`TSDFVolume` is an accumulator: ``integrate(depth, intrinsics, pose)`` fuses one
depth map (float metres, NaN = no measurement) seen from ``pose`` (camera-to-world rotation
``R`` and centre ``C``: ``P_world = R P_cam + C``, camera x right, y down, z forward — the
synthetic truth's convention), and ``states()`` reads the voxel states the chapter works with:

- **occupied** (``1``): observed (weight > 0) and at or behind a surface (``tsdf <= 0``),
- **free** (``0``): observed in front of every surface (``tsdf > 0``),
- **unknown** (``-1``): never observed (weight 0).

The volume is a dense cube (open3d ``UniformTSDFVolume``: ``resolution``^3 voxels of side
``voxel``, lower corner ``origin``) because the chapter reads and writes every voxel (plane
sampling, section 8.3.7; augmentation, section 8.4). Arrays are indexed ``[x, y, z]`` in the
volume's frame. KinectFusion's truncation is ours to choose: ``sdf_trunc`` defaults to three
voxels.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

OCCUPIED, FREE, UNKNOWN = 1, 0, -1


@dataclass(frozen=True)
class Intrinsics:
    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int


@dataclass(frozen=True)
class VolumeSpec:
    """A cube of ``resolution``^3 voxels of side ``voxel`` metres with lower corner ``origin``."""

    origin: tuple[float, float, float]
    voxel: float
    resolution: int
    sdf_trunc: float | None = None   # default: 3 voxels

    @property
    def trunc(self) -> float:
        return float(self.sdf_trunc if self.sdf_trunc is not None else 3 * self.voxel)

    def centres(self) -> np.ndarray:
        """``(R, R, R, 3)`` voxel centres, indexed ``[x, y, z]``."""
        axis = (np.arange(self.resolution) + 0.5) * self.voxel
        gx, gy, gz = np.meshgrid(axis + self.origin[0], axis + self.origin[1], axis + self.origin[2],
                                 indexing="ij")
        return np.stack([gx, gy, gz], axis=-1)


class TSDFVolume:
    """Dense TSDF accumulator (module docstring)."""

    def __init__(self, spec: VolumeSpec) -> None:
        import open3d as o3d

        self.spec = spec
        self._o3d = o3d
        self._volume = o3d.pipelines.integration.UniformTSDFVolume(
            length=spec.voxel * spec.resolution, resolution=spec.resolution, sdf_trunc=spec.trunc,
            color_type=o3d.pipelines.integration.TSDFVolumeColorType.NoColor,
            origin=np.asarray(spec.origin, dtype=np.float64).reshape(3, 1))
        self.frames = 0

    def integrate(self, depth: np.ndarray, intrinsics: Intrinsics, rotation: np.ndarray,
                  centre: np.ndarray, *, max_depth: float = 10.0) -> TSDFVolume:
        """Fuse one depth map (NaN = none) seen from camera-to-world ``(rotation, centre)``."""
        o3d = self._o3d
        d = np.nan_to_num(np.asarray(depth, dtype=np.float32), nan=0.0)
        if d.shape != (intrinsics.height, intrinsics.width):
            raise ValueError(f"depth is {d.shape}, intrinsics say {(intrinsics.height, intrinsics.width)}")
        colour = o3d.geometry.Image(np.zeros((*d.shape, 3), np.uint8))
        rgbd = o3d.geometry.RGBDImage.create_from_color_and_depth(
            colour, o3d.geometry.Image(np.ascontiguousarray(d)), depth_scale=1.0, depth_trunc=max_depth,
            convert_rgb_to_intensity=False)
        intr = o3d.camera.PinholeCameraIntrinsic(intrinsics.width, intrinsics.height, intrinsics.fx,
                                                 intrinsics.fy, intrinsics.cx, intrinsics.cy)
        r = np.asarray(rotation, dtype=np.float64)
        extrinsic = np.eye(4)
        extrinsic[:3, :3] = r.T
        extrinsic[:3, 3] = -r.T @ np.asarray(centre, dtype=np.float64)
        self._volume.integrate(rgbd, intr, extrinsic)
        self.frames += 1
        return self

    def tsdf_and_weight(self) -> tuple[np.ndarray, np.ndarray]:
        """``(tsdf, weight)`` arrays ``(R, R, R)`` indexed ``[x, y, z]`` (tsdf in units of ``sdf_trunc``)."""
        raw = np.asarray(self._volume.extract_volume_tsdf())
        n = self.spec.resolution
        # open3d stores voxel (x, y, z) at x * n * n + y * n + z
        return raw[:, 0].reshape(n, n, n), raw[:, 1].reshape(n, n, n)

    def states(self) -> np.ndarray:
        """int8 ``(R, R, R)``: OCCUPIED, FREE or UNKNOWN per voxel (module docstring)."""
        tsdf, weight = self.tsdf_and_weight()
        return voxel_states(tsdf, weight)

    def inject(self, tsdf: np.ndarray, weight: np.ndarray) -> None:
        """Replace the volume's values (augmentation, section 8.4)."""
        n = self.spec.resolution
        values = np.stack([np.asarray(tsdf, np.float64).reshape(n ** 3),
                           np.asarray(weight, np.float64).reshape(n ** 3)], axis=1)
        self._volume.inject_volume_tsdf(self._o3d.utility.Vector2dVector(values))

    def mesh(self):
        """The zero level set by marching cubes (an open3d ``TriangleMesh``)."""
        return self._volume.extract_triangle_mesh()


def voxel_states(tsdf: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """OCCUPIED where observed and ``tsdf <= 0``, FREE where observed and ``tsdf > 0``, else UNKNOWN."""
    states = np.full(np.shape(tsdf), UNKNOWN, dtype=np.int8)
    seen = np.asarray(weight) > 0
    states[seen & (np.asarray(tsdf) <= 0)] = OCCUPIED
    states[seen & (np.asarray(tsdf) > 0)] = FREE
    return states


def fuse_sequence(depths, poses, intrinsics: Intrinsics, spec: VolumeSpec) -> TSDFVolume:
    """Fuse a depth sequence with known camera-to-world poses ``[(R, C), ...]`` into one dense
    :class:`TSDFVolume` (KinectFusion's role in section 8.1; its ``mesh()`` is the
    marching-cubes surface)."""
    volume = TSDFVolume(spec)
    for depth, (rotation, centre) in zip(depths, poses):
        volume.integrate(depth, intrinsics, rotation, centre)
    return volume


def integrate_numpy(tsdf: np.ndarray, weight: np.ndarray, spec: VolumeSpec, depth: np.ndarray,
                    intrinsics: Intrinsics, rotation: np.ndarray, centre: np.ndarray) -> None:
    """The obvious dense TSDF update in numpy (every voxel projected into the depth map), in
    place; the benchmark's reference for :meth:`TSDFVolume.integrate`."""
    pts = spec.centres().reshape(-1, 3)
    cam = (pts - np.asarray(centre)) @ np.asarray(rotation)
    z = cam[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.rint(intrinsics.fx * cam[:, 0] / z + intrinsics.cx).astype(np.int64)
        v = np.rint(intrinsics.fy * cam[:, 1] / z + intrinsics.cy).astype(np.int64)
    ok = (z > 0) & (u >= 0) & (u < intrinsics.width) & (v >= 0) & (v < intrinsics.height)
    d = np.full(len(pts), np.nan)
    d[ok] = depth[v[ok], u[ok]]
    sdf = d - z
    live = np.isfinite(sdf) & (sdf > -spec.trunc)
    t = np.clip(sdf[live] / spec.trunc, -1, 1)
    flat_t, flat_w = tsdf.reshape(-1), weight.reshape(-1)
    flat_t[live] = (flat_t[live] * flat_w[live] + t) / (flat_w[live] + 1)
    flat_w[live] += 1
