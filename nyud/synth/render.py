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
from nyud.synth.raster import TriangleSoup, cast_grid
from nyud.synth.scene import Scene
from nyud.synth.shadows import OFFSET, ShadowCasters, segment_rays

_PATTERNS = ("plain", "planks", "tiles", "grain", "stripes", "fabric", "screen", "glass", "checker")


@dataclass
class Hits:
    """Result of casting one camera's rays (``(H, W)`` unless noted).

    ``z`` is the depth along the camera's optical axis (inf where nothing is hit), ``object_ids``
    the 1-based object id (0 = none), ``cos_incidence`` ``|n . ray|`` of the unit ray; ``rays``
    ``(H, W, 3)`` the world ray directions (camera z = 1) from ``centre``. World hit points,
    unit normals facing the camera and unit ray directions are computed on first use; ``rays_cam``
    and ``r_wc`` are the camera-frame rays and the camera-to-world rotation they were cast with,
    ``primitive_ids`` the hit triangle's index within its object's mesh.
    """

    z: np.ndarray
    object_ids: np.ndarray
    raw_normals: np.ndarray
    sign: np.ndarray
    cos_incidence: np.ndarray
    rays: np.ndarray
    centre: np.ndarray
    inv_norm: np.ndarray
    rays_cam: np.ndarray | None = None
    r_wc: np.ndarray | None = None
    primitive_ids: np.ndarray | None = None
    _points: np.ndarray | None = None
    _normals: np.ndarray | None = None

    @property
    def points(self) -> np.ndarray:
        """World hit points ``(H, W, 3)``."""
        if self._points is None:
            z = np.where(np.isfinite(self.z), self.z, np.float32(0))
            self._points = _affine(_scale_rows(self.rays, z), np.eye(3), self.centre)
        return self._points

    @property
    def normals(self) -> np.ndarray:
        """Unit normals ``(H, W, 3)`` turned towards the camera."""
        if self._normals is None:
            self._normals = self.raw_normals * self.sign[..., None]
        return self._normals

    @property
    def directions(self) -> np.ndarray:
        """Unit ray directions ``(H, W, 3)``."""
        return self.rays * self.inv_norm[..., None]

    def points_at(self, flat_index: np.ndarray) -> np.ndarray:
        """World hit points of the pixels with the given flat indices, ``(n, 3)``."""
        z = self.z.ravel()[flat_index]
        return self.centre + np.take(self.rays.reshape(-1, 3), flat_index, axis=0) * z[:, None]

    def shadow_starts(self) -> np.ndarray:
        """Where the shadow rays start, ``P + OFFSET n`` (2 mm off the surface), ``(H, W, 3)``."""
        import cv2

        return cv2.scaleAdd(self.normals, float(OFFSET), self.points)

    def normals_at(self, flat_index: np.ndarray) -> np.ndarray:
        """Camera-facing unit normals of the given pixels, ``(n, 3)``."""
        sign = self.sign.ravel()[flat_index]
        return np.take(self.raw_normals.reshape(-1, 3), flat_index, axis=0) * sign[:, None]


class SceneRenderer:
    """An open3d ray-casting scene of all objects of ``scene``, plus per-object material tables."""

    def __init__(self, scene: Scene, nthreads: int = 1, extra_meshes: list | None = None,
                 caster: str = "grid") -> None:
        import open3d as o3d

        if caster not in ("grid", "embree"):
            raise ValueError(f"unknown caster {caster!r}")
        self.o3d = o3d
        self.nthreads = nthreads
        #: camera grids are cast by nyud.synth.raster ("grid") or open3d's Embree ("embree");
        #: shadow segments always by Embree
        self.caster = caster
        self.raycaster = o3d.t.geometry.RaycastingScene()
        meshes = []
        for expected, obj in enumerate(scene.objects):
            verts, tris = mesh_of(obj.parts)
            meshes.append((verts, tris))
            gid = self.raycaster.add_triangles(o3d.core.Tensor(verts), o3d.core.Tensor(tris))
            if gid != expected:  # ids are sequential in open3d; our id tables rely on it
                raise RuntimeError(f"open3d geometry id {gid} != {expected}")
        self.soup = TriangleSoup(meshes)
        #: bounding polytopes of every part, for the shadow test's pre-filter
        self.casters = ShadowCasters.of_objects([obj.parts for obj in scene.objects])
        n = len(scene.objects) + 1
        self.albedo = np.zeros((n, 3), np.float32)
        self.albedo2 = np.zeros((n, 3), np.float32)
        self.pattern = np.zeros(n, np.int8)
        self.scale = np.ones(n, np.float32)
        self.specular = np.zeros(n, np.float32)
        self.dark = np.zeros(n, bool)
        self.transparent = np.zeros(n, bool)
        self.emissive = np.zeros(n, np.float32)
        #: patterns that need texture coordinates
        self.textured = np.array([p in ("planks", "tiles", "grain", "stripes", "fabric") for p in _PATTERNS])
        for obj in scene.objects:
            m, i = obj.material, obj.object_id
            self.albedo[i], self.albedo2[i] = m.albedo, m.albedo2
            self.pattern[i] = _PATTERNS.index(m.pattern)
            self.scale[i], self.specular[i] = m.scale, m.specular
            self.dark[i], self.transparent[i], self.emissive[i] = m.dark, m.transparent, m.emissive
        self.light = scene.light

    def cast(self, rays_cam: np.ndarray, r_wc: np.ndarray, centre: np.ndarray) -> Hits:
        """Cast camera-frame rays (z = 1) from a camera at ``centre`` with world rotation ``r_wc``.

        The ``"grid"`` caster (:func:`nyud.synth.raster.cast_grid`) needs a grid of rays from one
        centre with z = 1 exactly, as every camera here has; ``"embree"`` casts any rays.
        """
        rays_cam = np.asarray(rays_cam, np.float32)
        centre = np.asarray(centre, np.float32)
        # contiguous world directions: every later per-pixel operation reads them
        dirs = _rotate(rays_cam, r_wc)
        # the camera centre as the float32 value Embree would start the rays from
        grid = cast_grid(self.soup, rays_cam, r_wc, centre.astype(np.float64)) if self.caster == "grid" else None
        z, ids, prim_ids, normals = grid if grid is not None else self._cast_embree(rays_cam, dirs, centre)
        inv_norm = _inverse_norms(rays_cam)  # |R d| = |d|
        facing = _dot(normals, dirs) * inv_norm
        sign = np.where(facing > 0, np.float32(-1), np.float32(1))
        return Hits(z=z, object_ids=ids, raw_normals=normals, sign=sign, cos_incidence=np.abs(facing),
                    rays=dirs, centre=centre, inv_norm=inv_norm, rays_cam=rays_cam,
                    r_wc=np.asarray(r_wc, np.float64), primitive_ids=prim_ids)

    def _cast_embree(self, rays_cam: np.ndarray, dirs: np.ndarray, centre: np.ndarray) -> tuple:
        """open3d's ``cast_rays``: depth, object ids, primitive ids, unit normals (as wound)."""
        o3d = self.o3d
        rays = np.empty(rays_cam.shape[:-1] + (6,), np.float32)
        rays[..., :3] = centre
        rays[..., 3:] = dirs
        ans = self.raycaster.cast_rays(o3d.core.Tensor.from_numpy(rays), nthreads=self.nthreads)
        z = ans["t_hit"].numpy()  # in units of the direction, whose camera z is 1: depth along the axis
        gid = ans["geometry_ids"].numpy()
        ids = (gid + np.uint32(1)).astype(np.int32)  # INVALID_ID (2**32 - 1) wraps to 0 = no object
        return z, ids, ans["primitive_ids"].numpy().astype(np.int64), ans["primitive_normals"].numpy()

    def occluded_from(self, hits: Hits, source: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """Whether the segment from each masked hit point to ``source`` is blocked (shadow test)."""
        o3d = self.o3d
        idx = np.flatnonzero(mask.ravel())
        out = np.zeros(mask.size, bool)
        if idx.size == 0:
            return out.reshape(mask.shape)
        rays = np.empty((idx.size, 6), np.float32)
        # start P + OFFSET n (off the surface), direction source - start: float32, as
        # points_at/normals_at compute them, in one compiled gather
        segment_rays(idx, hits.z.ravel(), hits.rays.reshape(-1, 3), np.asarray(hits.centre, np.float32),
                     hits.raw_normals.reshape(-1, 3), hits.sign.ravel(), np.asarray(source, np.float32), rays)
        blocked = self.raycaster.test_occlusions(o3d.core.Tensor.from_numpy(rays), tnear=1e-4, tfar=1.0 - 1e-4,
                                                 nthreads=self.nthreads).numpy()
        out[idx] = blocked
        return out.reshape(mask.shape)


def _rotate(vectors: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """``vectors @ rotation.T`` for ``(H, W, 3)`` float32 vectors (OpenCV's SIMD transform:
    ~10x faster than ``np.matmul`` with an inner dimension of 3)."""
    import cv2

    if vectors.ndim == 3 and vectors.flags.c_contiguous and vectors.shape[1] < 2**15:
        return cv2.transform(vectors, np.asarray(rotation, np.float32))
    return np.matmul(vectors, np.asarray(rotation, np.float32).T)


def _image_of_vectors(a: np.ndarray) -> bool:
    return a.ndim == 3 and a.shape[2] == 3 and a.dtype == np.float32 and a.flags.c_contiguous and a.shape[1] < 2**15


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Per-pixel dot product of two ``(H, W, 3)`` float32 images, ``(H, W)``.

    OpenCV (multiply, then the channel sum as a 1x3 transform): NumPy's ``einsum``/broadcasting
    over a last axis of length 3 runs 3-element inner loops, several times slower."""
    import cv2

    if _image_of_vectors(a) and _image_of_vectors(b):
        return cv2.transform(cv2.multiply(a, b), np.ones((1, 3), np.float32))
    return np.einsum("...i,...i->...", a, b)


def _scale_rows(a: np.ndarray, s: np.ndarray) -> np.ndarray:
    """``a * s[..., None]`` for an ``(H, W, 3)`` float32 image and ``(H, W)`` scale."""
    import cv2

    if _image_of_vectors(a) and s.dtype == np.float32:
        return cv2.multiply(a, cv2.merge([s, s, s]))
    return a * s[..., None]


def _affine(a: np.ndarray, m: np.ndarray, t: np.ndarray) -> np.ndarray:
    """``a @ m.T + t`` per pixel of an ``(H, W, 3)`` float32 image (OpenCV's affine transform)."""
    import cv2

    if _image_of_vectors(a):
        return cv2.transform(a, np.hstack([np.asarray(m, np.float32), np.asarray(t, np.float32).reshape(3, 1)]))
    return a @ np.asarray(m, np.float32).T + np.asarray(t, np.float32)


_NORM_CACHE: dict[int, tuple[np.ndarray, np.ndarray]] = {}


def _inverse_norms(rays_cam: np.ndarray) -> np.ndarray:
    """``1 / |ray|`` per pixel, cached per ray grid (the grids are reused for every frame)."""
    key = id(rays_cam)
    hit = _NORM_CACHE.get(key)
    if hit is None or hit[0] is not rays_cam:
        inv = (1.0 / np.sqrt(np.einsum("...i,...i->...", rays_cam, rays_cam))).astype(np.float32)
        if len(_NORM_CACHE) > 8:
            _NORM_CACHE.clear()
        _NORM_CACHE[key] = hit = (rays_cam, inv)
    return hit[1]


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
    # np.take(..., axis=0) rather than fancy indexing: ~3x faster row gathers of (N, 3) tables
    ids = hits.object_ids.ravel()
    out = np.take(r.albedo, ids, axis=0)
    pattern = r.pattern[ids]
    code = {name: k for k, name in enumerate(_PATTERNS)}
    textured = np.flatnonzero(r.textured[pattern])
    if textured.size == 0:
        return out.reshape(hits.object_ids.shape + (3,))
    # texture coordinates once for every textured pixel (only |n| matters for the axes)
    points = np.take(hits.points.reshape(-1, 3), textured, axis=0)
    normals = np.take(hits.raw_normals.reshape(-1, 3), textured, axis=0)
    s_all, t_all = texture_coordinates(points, normals)
    sub_all = ids[textured]
    scale = r.scale[sub_all]
    s_all, t_all = s_all / scale, t_all / scale
    pat_all = pattern[textured]
    for name in ("planks", "tiles", "grain", "stripes", "fabric"):
        sel = np.flatnonzero(pat_all == code[name])
        if sel.size == 0:
            continue
        idx, sub, s, t = textured[sel], sub_all[sel], s_all[sel], t_all[sel]
        shade_ = None
        if name == "planks":
            board = np.floor(s)
            mix = _hash01(board, np.floor(t / 8), 1)
            grain = 0.06 * np.sin(t * 9.0 + 2.0 * np.sin(s * 3.0 + board))
            shade_ = (1 + grain) * np.where((s - board) < 0.04, 0.6, 1.0)
        elif name == "tiles":
            fs, ft = np.floor(s), np.floor(t)
            checker = ((fs + ft) % 2) * 0.3
            mix = np.where(((s - fs) < 0.03) | ((t - ft) < 0.03), 1.0, checker)
        elif name == "grain":
            mix = 0.35 * (0.5 + 0.5 * np.sin(s * 2.0 + 1.5 * np.sin(t * 0.3)))
        elif name == "stripes":
            mix = (np.sin(s * np.pi) > 0.3).astype(np.float32)
        else:
            mix = None
            shade_ = 0.85 + 0.3 * _hash01(np.floor(s), np.floor(t), 2)
        col = np.take(out, idx, axis=0)
        if mix is not None:
            mix = mix.astype(np.float32)[:, None]
            col = col + (np.take(r.albedo2, sub, axis=0) - col) * mix
        if shade_ is not None:
            col *= shade_.astype(np.float32)[:, None]
        out[idx] = col
    return out.reshape(hits.object_ids.shape + (3,))


def shade(r: SceneRenderer, hits: Hits) -> np.ndarray:
    """Linear radiance ``(H, W, 3)`` of the hits (before exposure and the camera's response).

    ``L = albedo * (ambient + I cos(theta) / (1 + 0.08 d^2)) * colour`` + Blinn-Phong
    ``specular * I (n . h)^40 / (1 + 0.08 d^2) * colour`` + ``albedo * emissive``, the albedo from
    each object's procedural pattern (:func:`albedo_map`). One compiled pass per pixel
    (:func:`nyud.synth._shade_kernels.shade_pixels`); :func:`shade_reference` is the same in
    NumPy/OpenCV.
    """
    from nyud.synth._shade_kernels import shade_pixels

    light = r.light
    out = np.empty(hits.object_ids.shape + (3,), np.float32)
    shade_pixels(hits.object_ids, hits.z, hits.rays, hits.inv_norm, hits.raw_normals, hits.sign,
                 np.asarray(hits.centre, np.float32), r.albedo, r.albedo2, r.pattern, r.scale, r.specular,
                 r.emissive, np.asarray(light.position, np.float32), np.asarray(light.colour, np.float64),
                 float(light.intensity), float(light.ambient), out)
    return out


def shade_reference(r: SceneRenderer, hits: Hits) -> np.ndarray:
    """:func:`shade` in NumPy/OpenCV, whole-image array operations (the reference)."""
    ids = hits.object_ids
    alb = albedo_map(r, hits)
    light = r.light
    colour = np.asarray(light.colour, np.float32)
    emissive = r.emissive[ids]
    glow = np.flatnonzero(emissive.ravel() > 0)
    glow_term = alb.reshape(-1, 3)[glow] * emissive.ravel()[glow][:, None] if glow.size else None
    to_light = _affine(hits.points, -np.eye(3), np.asarray(light.position, np.float32))
    dist2 = _dot(to_light, to_light)
    inv_dist = 1.0 / (np.sqrt(dist2) + np.float32(1e-9))
    ndl = _dot(hits.raw_normals, to_light) * (inv_dist * hits.sign)
    falloff = light.intensity / (1.0 + np.float32(0.08) * dist2)
    field = light.ambient + falloff * np.maximum(ndl, 0)
    import cv2

    radiance = alb  # *= field * colour, as one contiguous 3-channel product (OpenCV)
    cv2.multiply(radiance, cv2.merge([field * colour[0], field * colour[1], field * colour[2]]), dst=radiance)
    flat = radiance.reshape(-1, 3)
    spec = r.specular[ids]
    if spec.any():
        # Blinn-Phong over the whole image at once (a third or more of the pixels are usually
        # shiny, and whole-image OpenCV products beat gathering them): h = l/|l| - d/|d|
        half = cv2.subtract(_scale_rows(to_light, inv_dist), _scale_rows(hits.rays, hits.inv_norm))
        ndh = _dot(hits.raw_normals, half) * hits.sign / (np.sqrt(_dot(half, half)) + np.float32(1e-9))
        np.maximum(ndh, 0, out=ndh)
        ndh8 = ndh * ndh
        ndh8 *= ndh8
        ndh8 *= ndh8
        ndh40 = ndh8 * ndh8
        ndh40 *= ndh40
        ndh40 *= ndh8  # (n.h)^40 = ((n.h)^8)^5
        amount = spec * falloff * ndh40  # 0 where the material is matte
        cv2.add(radiance, cv2.merge([amount * colour[0], amount * colour[1], amount * colour[2]]), dst=radiance)
    if glow_term is not None:
        flat[glow] += glow_term
    radiance[ids == 0] = 0
    return radiance
