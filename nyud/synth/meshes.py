"""Curved parts from open3d's primitive meshes, in the generator's y-up local frame.

Each function returns one :class:`~nyud.synth.geometry.Mesh` standing in an object's local frame
(metres, y up): open3d builds the primitive (``TriangleMesh.create_sphere``, ``create_cone``,
``create_torus``, ``create_ellipsoid``-like scaled spheres), whose z-axis solids (cone, torus)
are turned so their axis is vertical or horizontal as asked. A *capsule* (open3d has none) is a
cylinder with two hemispherical caps: two spheres and a cylinder mesh. Resolutions are kept low
(tens to ~100 vertices) so ray casting stays fast and ``scene.json`` small.
"""

from __future__ import annotations

import functools

import numpy as np

from nyud.synth.geometry import Mesh

#: open3d resolutions: sphere latitude rings, cone/cylinder segments, torus rings x tube segments
SPHERE_RESOLUTION = 6
ROUND_RESOLUTION = 16
TORUS_RESOLUTION = (16, 6)

#: z-axis (open3d) -> y-axis (generator): x stays, z becomes y, y becomes -z
_Z_TO_Y = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


@functools.lru_cache(maxsize=64)
def _unit(kind: str, a: float = 0.0, b: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    import open3d as o3d

    if kind == "sphere":
        mesh = o3d.geometry.TriangleMesh.create_sphere(1.0, resolution=SPHERE_RESOLUTION)
    elif kind == "cone":
        mesh = o3d.geometry.TriangleMesh.create_cone(1.0, 1.0, resolution=ROUND_RESOLUTION)
    elif kind == "torus":
        mesh = o3d.geometry.TriangleMesh.create_torus(a, b, radial_resolution=TORUS_RESOLUTION[0],
                                                      tubular_resolution=TORUS_RESOLUTION[1])
    elif kind == "cylinder":
        mesh = o3d.geometry.TriangleMesh.create_cylinder(1.0, 1.0, resolution=ROUND_RESOLUTION, split=1)
    else:  # pragma: no cover - programming error
        raise ValueError(kind)
    v = np.asarray(mesh.vertices, np.float64)
    t = np.asarray(mesh.triangles, np.int64)
    v.setflags(write=False)
    t.setflags(write=False)
    return v, t


def _mesh(kind: str, vertices: np.ndarray, triangles: np.ndarray, center) -> Mesh:
    return Mesh(kind, vertices + np.asarray(center, np.float64), triangles)


def ellipsoid(center, radii) -> Mesh:
    """An ellipsoid (a sphere when the three radii agree) centred at ``center``."""
    v, t = _unit("sphere")
    return _mesh("ellipsoid", v * np.asarray(radii, np.float64), t, center)


def sphere(center, radius: float) -> Mesh:
    return ellipsoid(center, (radius, radius, radius))


def cone(base_center, radius: float, height: float, *, down: bool = False) -> Mesh:
    """A vertical cone with its base circle at ``base_center`` and its apex ``height`` above it
    (below with ``down=True``: a lamp shade's or a funnel's profile)."""
    v, t = _unit("cone")
    v = (v * [radius, radius, height]) @ _Z_TO_Y.T
    if down:
        v = v * [1.0, -1.0, 1.0]
        t = t[:, ::-1]
    return _mesh("cone", v, t, base_center)


def frustum(bottom_center, r_bottom: float, r_top: float, height: float) -> Mesh:
    """A vertical truncated cone (cup, bucket, lamp shade, vase body): a cylinder mesh whose top
    ring is scaled to ``r_top``."""
    v, t = _unit("cylinder")
    v = v @ _Z_TO_Y.T  # y in [-0.5, 0.5]
    s = np.where(v[:, 1] > 0, r_top, r_bottom)
    v = np.stack([v[:, 0] * s, (v[:, 1] + 0.5) * height, v[:, 2] * s], 1)
    return _mesh("frustum", v, t, bottom_center)


def torus(center, ring_radius: float, tube_radius: float, *, vertical: bool = False, yaw: float = 0.0) -> Mesh:
    """A torus lying flat (axis vertical), or standing (``vertical``: axis horizontal, turned by ``yaw``)."""
    from nyud.synth.geometry import yaw_matrix

    v, t = _unit("torus", round(ring_radius, 4), round(tube_radius, 4))
    if not vertical:
        v = v @ _Z_TO_Y.T
    else:
        v = v @ yaw_matrix(yaw).T
    return _mesh("torus", v, t, center)


def capsule(center, radius: float, length: float, *, axis: str = "y") -> list[Mesh]:
    """A capsule (a cylinder of ``length`` with hemispherical caps) along ``axis`` ('x', 'y' or 'z')."""
    v, t = _unit("cylinder")
    v = v * [radius, radius, length]  # along z
    perm = {"x": [2, 1, 0], "y": [0, 2, 1], "z": [0, 1, 2]}[axis]
    v = v[:, perm]
    if axis in ("x", "y"):
        t = t[:, ::-1]  # the axis swap mirrors the mesh; keep outward winding
    offset = np.zeros(3)
    offset["xyz".index(axis)] = length / 2
    c = np.asarray(center, np.float64)
    return [_mesh("capsule", v, t, c), sphere(c + offset, radius), sphere(c - offset, radius)]
