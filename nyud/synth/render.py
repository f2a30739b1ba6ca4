"""Ray casting of a generated scene with open3d, and simple shading of the hits.

:class:`SceneRenderer` puts every object's triangle mesh into one
``open3d.t.geometry.RaycastingScene`` (geometry id ``k`` = object id ``k + 1``) and casts a
camera's pixel rays: per-pixel object id, depth along the optical axis, world hit point and
surface normal. :func:`shade` turns hits into linear radiance: class-typical procedural textures
(planks, tiles, grain, stripes, fabric) on tri-planar texture coordinates, Lambertian light from
one ceiling lamp plus ambient light, Blinn-Phong highlights on specular materials, emissive windows.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nyud.synth.geometry import mesh_of
from nyud.synth.scene import Scene

_PATTERNS = ("plain", "planks", "tiles", "grain", "stripes", "fabric", "screen", "glass", "checker")


@dataclass
class Hits:
    """Result of casting one camera's rays (``(H, W)`` unless noted).

    ``z`` is the depth along the camera's optical axis (inf where nothing is hit), ``object_ids``
    the 1-based object id (0 = none), ``points``/``normals`` ``(H, W, 3)`` world hit points and unit
    normals facing the camera, ``cos_incidence`` ``|n . ray|`` of the unit ray.
    """

    z: np.ndarray
    object_ids: np.ndarray
    points: np.ndarray
    normals: np.ndarray
    cos_incidence: np.ndarray
    directions: np.ndarray


class SceneRenderer:
    """An open3d ray-casting scene of all objects of ``scene``, plus per-object material tables."""

    def __init__(self, scene: Scene, nthreads: int = 1, extra_meshes: list | None = None) -> None:
        import open3d as o3d

        self.o3d = o3d
        self.nthreads = nthreads
        self.raycaster = o3d.t.geometry.RaycastingScene()
        for expected, obj in enumerate(scene.objects):
            verts, tris = mesh_of(obj.parts)
            gid = self.raycaster.add_triangles(o3d.core.Tensor(verts), o3d.core.Tensor(tris))
            if gid != expected:  # ids are sequential in open3d; our id tables rely on it
                raise RuntimeError(f"open3d geometry id {gid} != {expected}")
        n = len(scene.objects) + 1
        self.albedo = np.zeros((n, 3), np.float32)
        self.albedo2 = np.zeros((n, 3), np.float32)
        self.pattern = np.zeros(n, np.int8)
        self.scale = np.ones(n, np.float32)
        self.specular = np.zeros(n, np.float32)
        self.dark = np.zeros(n, bool)
        self.transparent = np.zeros(n, bool)
        self.emissive = np.zeros(n, np.float32)
        for obj in scene.objects:
            m, i = obj.material, obj.object_id
            self.albedo[i], self.albedo2[i] = m.albedo, m.albedo2
            self.pattern[i] = _PATTERNS.index(m.pattern)
            self.scale[i], self.specular[i] = m.scale, m.specular
            self.dark[i], self.transparent[i], self.emissive[i] = m.dark, m.transparent, m.emissive
        self.light = scene.light

    def cast(self, rays_cam: np.ndarray, r_wc: np.ndarray, centre: np.ndarray) -> Hits:
        """Cast camera-frame rays (z = 1) from a camera at ``centre`` with world rotation ``r_wc``."""
        o3d = self.o3d
        dirs = rays_cam @ r_wc.T.astype(np.float32)
        centre = np.asarray(centre, np.float32)
        rays = np.empty(dirs.shape[:-1] + (6,), np.float32)
        rays[..., :3] = centre
        rays[..., 3:] = dirs
        ans = self.raycaster.cast_rays(o3d.core.Tensor(rays), nthreads=self.nthreads)
        z = ans["t_hit"].numpy()  # in units of the direction, whose camera z is 1: depth along the axis
        gid = ans["geometry_ids"].numpy()
        hit = np.isfinite(z)
        ids = np.where(hit, gid.astype(np.int64) + 1, 0).astype(np.int32)
        normals = ans["primitive_normals"].numpy()
        unit = dirs / np.sqrt(np.einsum('...i,...i->...', dirs, dirs))[..., None]
        facing = np.einsum('...i,...i->...', normals, unit)
        normals = np.where((facing > 0)[..., None], -normals, normals)
        zz = np.where(hit, z, 0.0)
        points = centre + dirs * zz[..., None]
        return Hits(z=z, object_ids=ids, points=points.astype(np.float32), normals=normals,
                    cos_incidence=np.abs(facing), directions=unit.astype(np.float32))

    def occluded_from(self, points: np.ndarray, normals: np.ndarray, source: np.ndarray,
                      mask: np.ndarray) -> np.ndarray:
        """Whether the segment from each masked hit point to ``source`` is blocked (shadow test)."""
        o3d = self.o3d
        origins = points[mask] + normals[mask] * 2e-3  # step off the surface
        rays = np.concatenate([origins, source - origins], axis=1).astype(np.float32)
        blocked = self.raycaster.test_occlusions(o3d.core.Tensor(rays), tnear=1e-4, tfar=1.0 - 1e-4,
                                                 nthreads=self.nthreads).numpy()
        out = np.zeros(mask.shape, bool)
        out[mask] = blocked
        return out


def _hash01(a: np.ndarray, b: np.ndarray, seed: int = 0) -> np.ndarray:
    """Deterministic pseudo-random values in [0, 1) for integer lattice coordinates."""
    h = (a.astype(np.int64) * 73856093) ^ (b.astype(np.int64) * 19349663) ^ (seed * 83492791)
    h = (h ^ (h >> 13)) * 1274126177
    return ((h ^ (h >> 16)) & 0xFFFF).astype(np.float32) / 65536.0


def texture_coordinates(points: np.ndarray, normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Tri-planar coordinates: the two world axes most parallel to the surface."""
    ax = np.argmax(np.abs(normals), axis=-1)
    x, y, z = points[..., 0], points[..., 1], points[..., 2]
    s = np.where(ax == 0, z, x)
    t = np.where(ax == 1, z, y)
    return s, t


def albedo_map(r: SceneRenderer, hits: Hits) -> np.ndarray:
    """Per-pixel albedo ``(H, W, 3)`` from each object's procedural pattern."""
    ids = hits.object_ids
    base, second = r.albedo[ids], r.albedo2[ids]
    pattern, scale = r.pattern[ids], r.scale[ids]
    s, t = texture_coordinates(hits.points, hits.normals)
    s, t = s / scale, t / scale
    mix = np.zeros(ids.shape, np.float32)
    shade = np.ones(ids.shape, np.float32)
    code = {name: k for k, name in enumerate(_PATTERNS)}
    planks = pattern == code["planks"]
    if planks.any():
        board = np.floor(s)
        mix = np.where(planks, _hash01(board, np.floor(t / 8), 1), mix)
        grain = 0.06 * np.sin(t * 9.0 + 2.0 * np.sin(s * 3.0 + board))
        seam = (s - board) < 0.04
        shade = np.where(planks, (1 + grain) * np.where(seam, 0.6, 1.0), shade)
    tiles = pattern == code["tiles"]
    if tiles.any():
        fs, ft = s - np.floor(s), t - np.floor(t)
        grout = (fs < 0.03) | (ft < 0.03)
        checker = ((np.floor(s) + np.floor(t)) % 2).astype(np.float32)
        mix = np.where(tiles, np.where(grout, 1.0, checker * 0.3), mix)
    grain_m = pattern == code["grain"]
    if grain_m.any():
        g = 0.5 + 0.5 * np.sin(s * 2.0 + 1.5 * np.sin(t * 0.3))
        mix = np.where(grain_m, 0.35 * g, mix)
    stripes = pattern == code["stripes"]
    if stripes.any():
        mix = np.where(stripes, (np.sin(s * np.pi) > 0.3).astype(np.float32), mix)
    fabric = pattern == code["fabric"]
    if fabric.any():
        n = _hash01(np.floor(s), np.floor(t), 2)
        shade = np.where(fabric, 0.85 + 0.3 * n, shade)
    out = base * (1 - mix[..., None]) + second * mix[..., None]
    return out * shade[..., None]


def shade(r: SceneRenderer, hits: Hits) -> np.ndarray:
    """Linear radiance ``(H, W, 3)`` of the hits (before exposure and the camera's response)."""
    ids = hits.object_ids
    alb = albedo_map(r, hits)
    light = r.light
    to_light = np.asarray(light.position, np.float32) - hits.points
    dist2 = np.sum(to_light * to_light, axis=-1)
    to_light /= np.sqrt(dist2)[..., None] + 1e-9
    ndl = np.clip(np.sum(hits.normals * to_light, axis=-1), 0, None)
    falloff = light.intensity / (1.0 + 0.08 * dist2)
    colour = np.asarray(light.colour, np.float32)
    radiance = alb * (light.ambient + falloff * ndl)[..., None] * colour
    spec = r.specular[ids]
    if np.any(spec > 0):
        half = to_light - hits.directions
        half /= np.linalg.norm(half, axis=-1, keepdims=True) + 1e-9
        ndh = np.clip(np.sum(hits.normals * half, axis=-1), 0, None)
        radiance += (spec * falloff * ndh ** 40)[..., None] * colour
    emissive = r.emissive[ids]
    radiance += alb * emissive[..., None]
    radiance[ids == 0] = 0
    return radiance
