"""Solid primitives (boxes, vertical cylinders, quads, triangle meshes) and their meshes and planes.

World frame of the generator: metres, ``y`` up, the floor is ``y = 0``; ``x`` and ``z`` span the
floor plan. A primitive's ``yaw`` rotates it about the vertical axis (radians, counter-clockwise
seen from above, i.e. from +y).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: segments of a cylinder's side
CYLINDER_SEGMENTS = 24


def yaw_matrix(yaw: float) -> np.ndarray:
    """Rotation about +y by ``yaw`` radians (maps local x towards -z for positive yaw)."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


@dataclass(frozen=True)
class Box:
    """An axis-aligned (up to ``yaw``) box: ``center`` (x, y, z), ``size`` (width x, height y, depth z)."""

    center: tuple[float, float, float]
    size: tuple[float, float, float]
    yaw: float = 0.0

    @property
    def bottom(self) -> float:
        return float(self.center[1] - self.size[1] / 2)

    @property
    def top(self) -> float:
        return float(self.center[1] + self.size[1] / 2)

    def corners(self) -> np.ndarray:
        """The 8 corners, ``(8, 3)``, bit i of the index selecting +/- half-size on axis i."""
        half = np.asarray(self.size) / 2
        signs = np.array([[(i >> k & 1) * 2 - 1 for k in range(3)] for i in range(8)], dtype=np.float64)
        return np.asarray(self.center) + (signs * half) @ yaw_matrix(self.yaw).T

    def triangles(self) -> tuple[np.ndarray, np.ndarray]:
        v = self.corners()
        # faces as corner-index quads (outward winding); corner index = x | y<<1 | z<<2
        quads = [(0, 4, 6, 2), (1, 3, 7, 5), (0, 1, 5, 4), (2, 6, 7, 3), (0, 2, 3, 1), (4, 5, 7, 6)]
        tris = [(a, b, c) for a, b, c, d in quads] + [(a, c, d) for a, b, c, d in quads]
        return v, np.array(tris, dtype=np.int64)

    def planes(self) -> list[dict]:
        """The six faces as planes with their rectangular extent (corners in order)."""
        v = self.corners()
        quads = [(0, 4, 6, 2), (1, 3, 7, 5), (0, 1, 5, 4), (2, 6, 7, 3), (0, 2, 3, 1), (4, 5, 7, 6)]
        return [_plane(v[list(q)], np.asarray(self.center)) for q in quads]

    def footprint(self) -> np.ndarray:
        """Floor-plan corners ``(4, 2)`` as (x, z)."""
        v = self.corners()
        return v[[0, 1, 5, 4]][:, [0, 2]]


@dataclass(frozen=True)
class Cylinder:
    """A vertical cylinder: ``center`` of its axis's midpoint, ``radius``, ``height``."""

    center: tuple[float, float, float]
    radius: float
    height: float

    @property
    def bottom(self) -> float:
        return float(self.center[1] - self.height / 2)

    @property
    def top(self) -> float:
        return float(self.center[1] + self.height / 2)

    def _rings(self) -> tuple[np.ndarray, np.ndarray]:
        angles = np.arange(CYLINDER_SEGMENTS) * (2 * np.pi / CYLINDER_SEGMENTS)
        ring = np.stack([np.cos(angles) * self.radius, np.zeros_like(angles), np.sin(angles) * self.radius], 1)
        c = np.asarray(self.center, dtype=np.float64)
        return c + ring - [0, self.height / 2, 0], c + ring + [0, self.height / 2, 0]

    def corners(self) -> np.ndarray:
        low, high = self._rings()
        return np.concatenate([low, high])

    def triangles(self) -> tuple[np.ndarray, np.ndarray]:
        n = CYLINDER_SEGMENTS
        low, high = self._rings()
        c = np.asarray(self.center, dtype=np.float64)
        v = np.concatenate([low, high, [c - [0, self.height / 2, 0], c + [0, self.height / 2, 0]]])
        i = np.arange(n)
        j = (i + 1) % n
        side = np.concatenate([np.stack([i, n + i, n + j], 1), np.stack([i, n + j, j], 1)])
        caps = np.concatenate([np.stack([np.full(n, 2 * n), i, j], 1), np.stack([np.full(n, 2 * n + 1), n + j, n + i], 1)])
        return v, np.concatenate([side, caps]).astype(np.int64)

    def planes(self) -> list[dict]:
        low, high = self._rings()
        c = np.asarray(self.center, dtype=np.float64)
        return [_plane(low[::-1], c), _plane(high, c)]

    def footprint(self) -> np.ndarray:
        low, _ = self._rings()
        return low[:, [0, 2]]


@dataclass(frozen=True)
class Quad:
    """A planar polygon given by its corners (a wall, the floor or ceiling piece); one-sided in truth only."""

    points: tuple[tuple[float, float, float], ...]

    @property
    def bottom(self) -> float:
        return float(min(p[1] for p in self.points))

    @property
    def top(self) -> float:
        return float(max(p[1] for p in self.points))

    def corners(self) -> np.ndarray:
        return np.asarray(self.points, dtype=np.float64)

    def triangles(self) -> tuple[np.ndarray, np.ndarray]:
        v = self.corners()
        tris = [(0, k, k + 1) for k in range(1, len(v) - 1)]  # convex fan
        return v, np.array(tris, dtype=np.int64)

    def planes(self) -> list[dict]:
        return [_plane(self.corners(), None)]

    def footprint(self) -> np.ndarray:
        return self.corners()[:, [0, 2]]


@dataclass(frozen=True, eq=False)
class Mesh:
    """A closed triangle mesh in world (or local) coordinates: spheres, cones, tori, ellipsoids, ...

    Built from open3d's primitive meshes by :mod:`nyud.synth.meshes` (``kind`` names which one);
    ``vertices`` ``(N, 3)`` float64, ``triangles`` ``(M, 3)`` int64 with outward winding. Curved
    meshes have no planar faces; flat horizontal ones (caps, lids) are :meth:`planes`.
    """

    kind: str
    vertices: np.ndarray
    triangles: np.ndarray

    @property
    def bottom(self) -> float:
        return float(self.vertices[:, 1].min())

    @property
    def top(self) -> float:
        return float(self.vertices[:, 1].max())

    def corners(self) -> np.ndarray:
        return np.asarray(self.vertices, dtype=np.float64)

    def planes(self) -> list[dict]:
        """The mesh's flat horizontal faces (a lid, a base, a cylinder cap) as convex polygons:
        coplanar triangles with a vertical normal, grouped by height; curved surfaces have none.
        Whatever rests on such a face rests on a plane (support extent truth, plane truth)."""
        v = np.asarray(self.vertices, dtype=np.float64)
        tri = v[np.asarray(self.triangles)]
        normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        length = np.linalg.norm(normal, axis=1)
        ok = length > 1e-12
        ny = np.zeros(len(tri))
        ny[ok] = normal[ok, 1] / length[ok]
        flat = np.abs(ny) > 1 - 1e-9
        out = []
        centre = v.mean(axis=0)
        for side in (1.0, -1.0):
            faces = tri[flat & (np.sign(ny) == side)]
            if len(faces) == 0:
                continue
            heights = np.round(faces[:, 0, 1], 6)
            for h in np.unique(heights):
                pts = faces[heights == h].reshape(-1, 3)
                hull = _convex_hull_xz(pts[:, [0, 2]])
                if len(hull) >= 3:
                    polygon = np.column_stack([hull[:, 0], np.full(len(hull), float(h)), hull[:, 1]])
                    out.append(_plane(polygon, centre))
        return out

    def footprint(self) -> np.ndarray:
        return self.corners()[:, [0, 2]]

    def moved(self, rotation: np.ndarray, origin: np.ndarray) -> Mesh:
        """The mesh rotated by ``rotation`` (3 x 3) about the origin, then translated to ``origin``."""
        return Mesh(self.kind, np.asarray(self.vertices) @ np.asarray(rotation).T + np.asarray(origin), self.triangles)


Primitive = Box | Cylinder | Quad | Mesh


def _convex_hull_xz(points: np.ndarray) -> np.ndarray:
    """Counter-clockwise convex hull of 2-D points (scipy's Qhull), ``(K, 2)``; fewer than three
    distinct points or a degenerate set give what there is."""
    from scipy.spatial import ConvexHull, QhullError

    pts = np.unique(np.round(np.asarray(points, np.float64), 9), axis=0)
    if len(pts) < 3:
        return pts
    try:
        return pts[ConvexHull(pts).vertices]
    except QhullError:   # collinear
        return pts[:0]


def _plane(polygon: np.ndarray, inside: np.ndarray | None) -> dict:
    """Plane ``n . p = d`` through ``polygon``; ``n`` points away from ``inside`` when given."""
    centroid = polygon.mean(axis=0)
    normal = np.cross(polygon[1] - polygon[0], polygon[2] - polygon[0])
    normal /= np.linalg.norm(normal)
    if inside is not None and np.dot(normal, centroid - inside) < 0:
        normal = -normal
    return {"normal": normal.tolist(), "offset": float(normal @ centroid), "polygon": polygon.tolist()}


def mesh_of(parts: list[Primitive]) -> tuple[np.ndarray, np.ndarray]:
    """Concatenate the triangle meshes of ``parts``: float32 vertices, uint32 triangles."""
    verts, tris, offset = [], [], 0
    for part in parts:
        v, t = (part.vertices, part.triangles) if isinstance(part, Mesh) else part.triangles()
        verts.append(v)
        tris.append(t + offset)
        offset += len(v)
    return np.concatenate(verts).astype(np.float32), np.concatenate(tris).astype(np.uint32)


def oriented_box(parts: list[Primitive], yaw: float = 0.0) -> dict:
    """The tightest box of the given ``yaw`` around ``parts``: center, size, yaw (truth 3-D box)."""
    points = np.concatenate([p.corners() for p in parts])
    rot = yaw_matrix(yaw)
    local = points @ rot  # into the box frame
    low, high = local.min(axis=0), local.max(axis=0)
    center = rot @ ((low + high) / 2)
    return {"center": center.tolist(), "size": (high - low).tolist(), "yaw": float(yaw)}
