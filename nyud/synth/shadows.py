"""A conservative pre-filter for the projector-shadow ray test, from the scene's geometry.

A valid depth pixel is in the projector's shadow when the segment from its surface point to the
IR projector hits the scene (:meth:`nyud.synth.render.SceneRenderer.occluded_from`, one ray per
pixel: the *exhaustive* test). That ray test costs about as much as the depth ray cast itself, so
:func:`shadow_candidates` first finds a superset of the shadowed pixels and only those get a ray.
The superset is provable: a pixel is dropped only when, for every part of every object, a
necessary condition for its segment to touch the part fails. (The image-space pre-filter this
replaces compared depths of neighbouring pixels and missed occluders thinner than a pixel and
millimetre contact shadows in concave corners: 30 of 551 shadow pixels on one kitchen view.)

Bounding polytopes. Every part is enclosed in a convex polytope ``{p : n_i . p <= d_i}`` (a box
is its own polytope; cylinders and meshes their world axis-aligned box; a quad its plane
thickened into a slab, cut by its edges' planes), every plane pushed out by ``TOLERANCE`` to
cover the float32 arithmetic of the ray caster (~1e-6 m). Two necessary conditions for the
segment from the ray's start ``P'`` (``OFFSET`` off the surface point ``P``) to the projector
``L`` to touch the polytope:

1. **Image-space bounds.** In the IR camera's frame ``L = (b, 0, 0)``. Every point ``S`` of the
   segment from ``P`` to ``L`` has the same normalised image row ``y = Y/Z`` as ``P``, an
   ``x = X/Z`` at least ``P``'s, and the same ``h = (b - X) / (b Z)`` (``S = (1 - s) P + s L``
   gives ``(b - X_S) / (b Z_S) = (1 - s)(b - X_P) / (b (1 - s) Z_P)``), and ``h_P = 1/z - x/b``
   from the pixel's depth ``z`` and ray. So a part can block only pixels with ``y`` and ``h`` in
   its ranges and ``x`` below its largest ``x``; these are linear-fractional in the point, so
   over a convex polytope with ``Z > 0`` their extremes are at its vertices. The segment from
   ``P'`` stays within ``OFFSET`` of the one from ``P``, so the bounds come from a box around the
   part grown by ``CULL_MARGIN``. A box reaching behind the camera plane is first clipped to
   ``Z >= r kappa``: a segment point at distance ``>= r`` (the box's distance) from ``L`` has
   depth ``>= r Z_P / |P - L| >= r kappa`` (``kappa`` bounds ``Z_P / |P - L|`` from below over
   the image). A part wholly behind that plane, or beyond every pixel, is skipped.
2. **Facing planes.** A plane of the polytope with the projector strictly outside separates
   every start point strictly outside it too (the segment stays outside the plane, the part
   inside): the pixel must lie inside every such plane. This drops, e.g., a part's own lit faces
   and everything in front of them.

Both are evaluated per part over the pixel rectangle its bounds allow, in one compiled pass
(:func:`_mark_parts`, numba) that skips pixels some earlier part already kept; a closed convex
mesh's own camera-facing pixels whose face has the projector more than ``TOLERANCE`` in front are
dropped for that mesh (the mesh lies behind the face's plane, the segment in front of it). The
quads of a convex room's shell (every quad on the projector's side of each of them) are handled
together: start points inside the box of their projector-side half-spaces are separated from all
of them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from nyud.synth.geometry import Box, Mesh, Primitive, Quad, yaw_matrix

#: metres each bounding plane is pushed out (float32 rounding of the ray caster is ~1e-6 m)
TOLERANCE = 1e-4
#: metres the shadow ray starts off the surface (as :meth:`SceneRenderer.occluded_from`)
OFFSET = 2e-3
#: metres the bounds' boxes are grown: OFFSET, the pushed-out planes' reach beyond a box around
#: the part (``TOLERANCE`` along a box's faces, at most a few at a quad's corners), and a
#: projector off the camera's x axis by up to 1e-5 m (it moves every segment point that much)
CULL_MARGIN = OFFSET + 10 * TOLERANCE
#: camera-frame depth below which a box vertex counts as behind the camera plane
_NEAR = 1e-3
#: normal components below this count as zero (a plane is axis-aligned); the dropped terms are
#: below 1e-8 m for coordinates under 10 m, far below ``TOLERANCE``
_AXIS_EPS = 1e-9


@dataclass(frozen=True)
class ShadowCasters:
    """Bounding polytopes of every part of a scene, in the world frame.

    ``planes`` ``(n, K, 4)`` rows ``(n_x, n_y, n_z, d)`` meaning ``n . p <= d`` (unit ``n``, ``d``
    already pushed out by ``TOLERANCE``; unused rows are ``(0, 0, 0, 1)``, always satisfied);
    ``aligned`` ``(n, K)`` whether a row's normal is along one axis ``axis`` ``(n, K)``, where it
    reads ``p[axis] <= bound`` (``positive``) or ``p[axis] >= bound``; ``corners`` ``(n, 8, 3)`` a
    box around each part grown by ``CULL_MARGIN``; ``quad`` which parts are quads (their first two
    rows are the slab's faces), ``quad_points`` all quads' corners.
    """

    planes: np.ndarray
    aligned: np.ndarray
    axis: np.ndarray
    positive: np.ndarray
    bound: np.ndarray
    corners: np.ndarray
    quad: np.ndarray
    quad_points: np.ndarray
    own_convex: np.ndarray
    part_object: np.ndarray
    part_triangles: np.ndarray

    @classmethod
    def of_objects(cls, objects: list[list[Primitive]]) -> ShadowCasters:
        """From the parts of each ray-caster geometry (geometry ``i`` = object id ``i + 1``)."""
        parts = [p for obj in objects for p in obj]
        planes, corners, own_convex, triangles = [], [], [], []
        for part in parts:
            if isinstance(part, Quad):
                triangles.append(len(part.points) - 2)
                own_convex.append(False)
            else:
                verts, tris = (part.vertices, part.triangles) if isinstance(part, Mesh) else part.triangles()
                triangles.append(len(tris))
                # a box's own faces are exact planes of its polytope already
                own_convex.append(not isinstance(part, Box) and _convex_outward(np.asarray(verts, np.float64),
                                                                                 np.asarray(tris)))
            if isinstance(part, Box):
                rot = yaw_matrix(part.yaw)
                half = np.asarray(part.size, np.float64) / 2
                centre = np.asarray(part.center, np.float64)
                rows = [[*(sign * rot[:, a]), sign * rot[:, a] @ centre + half[a] + TOLERANCE]
                        for a in range(3) for sign in (1.0, -1.0)]
                corners.append(_box_corners(centre, half + CULL_MARGIN, rot))
            elif isinstance(part, Quad):
                pts = np.asarray(part.points, np.float64)
                normal = np.cross(pts[1] - pts[0], pts[2] - pts[0])
                normal /= np.linalg.norm(normal)
                centroid = pts.mean(axis=0)
                d = float(normal @ centroid)
                rows = [[*normal, d + TOLERANCE], [*(-normal), -d + TOLERANCE]]
                for a, e in zip(pts, np.roll(pts, -1, axis=0)):
                    out = np.cross(e - a, normal)
                    out /= np.linalg.norm(out)
                    if out @ (centroid - a) > 0:
                        out = -out
                    rows.append([*out, out @ a + TOLERANCE])
                corners.append(_aabb_corners(pts, CULL_MARGIN))
            else:  # cylinders, meshes: the world axis-aligned box of the rendered mesh's vertices
                verts = part.vertices if isinstance(part, Mesh) else part.triangles()[0]
                lo, hi = np.min(verts, axis=0), np.max(verts, axis=0)
                rows = []
                for a in range(3):
                    e = np.eye(3)[a]
                    rows += [[*e, hi[a] + TOLERANCE], [*(-e), -lo[a] + TOLERANCE]]
                corners.append(_aabb_corners(np.stack([lo, hi]), CULL_MARGIN))
            planes.append(np.array(rows, np.float64))
        width = max(p.shape[0] for p in planes)
        padded = np.tile(np.array([0.0, 0.0, 0.0, 1.0]), (len(planes), width, 1))
        for k, p in enumerate(planes):
            padded[k, : p.shape[0]] = p
        normals = padded[..., :3]
        small = np.abs(normals) < _AXIS_EPS
        axis = np.argmax(np.abs(normals), axis=-1)
        along = np.take_along_axis(normals, axis[..., None], axis=-1)[..., 0]
        aligned = (small.sum(axis=-1) == 2)
        with np.errstate(divide="ignore", invalid="ignore"):
            bound = np.where(aligned, padded[..., 3] / np.where(aligned, along, 1.0), np.nan)
        quads = [np.asarray(p.points, np.float64) for p in parts if isinstance(p, Quad)]
        counts = np.array(triangles, np.int64)
        owner = np.repeat(np.arange(1, len(objects) + 1), [len(obj) for obj in objects])
        first = np.zeros(len(parts), np.int64)  # each part's first triangle within its object's mesh
        for i in range(1, len(parts)):
            first[i] = first[i - 1] + counts[i - 1] if owner[i] == owner[i - 1] else 0
        return cls(planes=padded, aligned=aligned, axis=axis, positive=along > 0, bound=bound,
                   corners=np.stack(corners), quad=np.array([isinstance(p, Quad) for p in parts], bool),
                   quad_points=np.concatenate(quads) if quads else np.zeros((0, 3)),
                   own_convex=np.array(own_convex, bool), part_object=owner.astype(np.int32),
                   part_triangles=np.stack([first, first + counts], axis=1))


def _convex_outward(verts: np.ndarray, tris: np.ndarray) -> bool:
    """Whether a closed triangle mesh is convex with outward winding: every vertex on the inner
    side (to 1e-7 m) of every triangle's plane, its normal taken from the winding."""
    a, b, c = verts[tris[:, 0]], verts[tris[:, 1]], verts[tris[:, 2]]
    normals = np.cross(b - a, c - a)
    norm = np.linalg.norm(normals, axis=1)
    keep = norm > 1e-12
    if not keep.any():
        return False
    normals = normals[keep] / norm[keep, None]
    offsets = np.einsum("ij,ij->i", normals, a[keep])
    return bool((verts @ normals.T - offsets).max() <= 1e-7)


def _box_corners(centre: np.ndarray, half: np.ndarray, rot: np.ndarray) -> np.ndarray:
    signs = np.array([[(i >> k & 1) * 2 - 1 for k in range(3)] for i in range(8)], np.float64)
    return centre + (signs * half) @ rot.T


def _aabb_corners(points: np.ndarray, grow: float) -> np.ndarray:
    lo, hi = np.min(points, axis=0) - grow, np.max(points, axis=0) + grow
    return _box_corners((lo + hi) / 2, (hi - lo) / 2, np.eye(3))


def shadow_candidates(casters: ShadowCasters, hits, projector: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Pixels whose projector segment may touch some part: a superset of the shadowed ones.

    Parameters
    ----------
    hits
        :class:`nyud.synth.render.Hits` of the IR camera (with ``rays_cam`` and ``r_wc``).
    projector
        World position of the projector; must lie on the camera's x axis (``(b, 0, 0)``, b > 0,
        in the camera frame, to 1e-5 m), else every valid pixel is returned.
    valid
        Pixels to consider.
    """

    z = hits.z
    r_wc = np.asarray(hits.r_wc, np.float64)
    centre = np.asarray(hits.centre, np.float64)
    projector = np.asarray(projector, np.float64)
    light = r_wc.T @ (projector - centre)
    b = float(light[0])
    if b <= 0 or np.hypot(light[1], light[2]) > 1e-5:
        return valid.copy()
    out = np.zeros(valid.shape, np.uint8)
    if not valid.any():
        return out.astype(bool)
    zv = z[valid]
    zmin, zmax = float(zv.min()), float(zv.max())
    starts = np.empty(z.shape + (3,), np.float32)
    xyh = np.empty(z.shape + (3,), np.float32)
    _start_points(z, hits.rays_cam, hits.rays, np.asarray(hits.centre, np.float32), hits.raw_normals, hits.sign,
                  valid, np.float32(1.0 / b), starts, xyh)
    row_lo, row_hi, col_lo, col_hi, ray_norm = _grid_bounds(hits.rays_cam)
    # Z_P / |P - L| >= z / (z |ray| + b), increasing in z; a little less covers P' for P
    kappa = (zmin - OFFSET) / (zmin * ray_norm + b + OFFSET)
    bounds = _cull_bounds((casters.corners - centre) @ r_wc, b, kappa, zmax)
    reached = ~np.isnan(bounds[:, 0])

    # the planes the projector is outside of: axis-aligned ones as per-axis ranges lo <= p <= hi
    facing = (casters.planes[..., :3] @ projector - casters.planes[..., 3]) > 0
    lo, hi = np.full((len(facing), 3), -np.inf), np.full((len(facing), 3), np.inf)
    for a in range(3):
        sel = facing & casters.aligned & (casters.axis == a)
        hi[:, a] = np.where(sel & casters.positive, casters.bound, np.inf).min(axis=1)
        lo[:, a] = np.where(sel & ~casters.positive, casters.bound, -np.inf).max(axis=1)
    general = facing & ~casters.aligned

    # a closed convex mesh cannot block its own pixels whose (outward, camera-facing) face has the
    # projector more than TOLERANCE in front: the mesh lies behind that face's plane, the segment
    # in front of it (from OFFSET to beyond TOLERANCE)
    group, side = _convex_shell(casters, facing, reached)
    if group.size:
        _shell(casters, group, side, lo, hi, general, bounds, starts, xyh, valid, out)
        reached[group] = False

    ks = np.flatnonzero(reached)
    ylo, yhi, hlo, hhi, xhi = bounds[ks].T
    xlo = b * (1.0 / zmax - hhi)  # h_P <= hhi with 1/z_P >= 1/zmax
    r0 = np.searchsorted(np.maximum.accumulate(row_hi), ylo, "left")
    r1 = np.searchsorted(np.minimum.accumulate(row_lo[::-1])[::-1], yhi, "right")
    c0 = np.searchsorted(np.maximum.accumulate(col_hi), xlo, "left")
    c1 = np.searchsorted(np.minimum.accumulate(col_lo[::-1])[::-1], xhi, "right")
    unbounded = np.isinf(ylo)  # the box holds the projector: no image bounds
    r0[unbounded], c0[unbounded] = 0, 0
    r1[unbounded], c1[unbounded] = valid.shape
    # each part's general (not axis-aligned) facing planes, padded with rows that always hold
    width = max(1, int(general.sum(axis=1).max(initial=0)))
    planes = np.tile(np.array([0.0, 0.0, 0.0, 1.0]), (len(ks), width, 1))
    for i, k in enumerate(ks):
        rows = casters.planes[k][general[k]]
        planes[i, : len(rows)] = rows
    rect = np.stack([r0, r1, c0, c1], axis=1).astype(np.int64)
    ranges = np.stack([np.full(len(ks), -np.inf), ylo, hlo, xhi, yhi, hhi], axis=1)
    triangles = casters.part_triangles[ks].astype(np.int64)
    _mark_parts(rect, ranges, lo[ks], hi[ks], planes, casters.own_convex[ks], casters.part_object[ks].astype(np.int64),
                triangles, xyh, starts, valid, hits.object_ids, hits.primitive_ids, hits.raw_normals, hits.sign, projector.astype(np.float32), out)
    return out.astype(bool)


@numba.njit(cache=True, nogil=True, boundscheck=False)
def _mark_parts(rect, ranges, lo, hi, planes, own_convex, part_object, part_triangles, xyh, starts, valid,
                object_ids, primitive_ids, raw_normals, sign, projector, out):  # pragma: no cover - compiled
    """Mark (``out = 255``) the valid pixels that pass every test of at least one part: ``x <= xhi``,
    ``ylo <= y <= yhi``, ``hlo <= h <= hhi``; the start point within the axis-aligned ranges
    ``lo <= P' <= hi`` and inside every general facing plane; and, for a closed convex mesh, not
    one of its own pixels whose camera-facing face has the projector more than TOLERANCE in front.
    Pixels already marked are skipped (the result is a union)."""
    for k in range(rect.shape[0]):
        obj = part_object[k]
        t0, t1 = part_triangles[k, 0], part_triangles[k, 1]
        for i in range(rect[k, 0], rect[k, 1]):
            for j in range(rect[k, 2], rect[k, 3]):
                if out[i, j] or not valid[i, j]:
                    continue
                x, y, h = xyh[i, j, 0], xyh[i, j, 1], xyh[i, j, 2]
                if not (x <= ranges[k, 3] and y >= ranges[k, 1] and y <= ranges[k, 4] and h >= ranges[k, 2]
                        and h <= ranges[k, 5]):
                    continue
                px, py, pz = starts[i, j, 0], starts[i, j, 1], starts[i, j, 2]
                if not (px >= lo[k, 0] and px <= hi[k, 0] and py >= lo[k, 1] and py <= hi[k, 1]
                        and pz >= lo[k, 2] and pz <= hi[k, 2]):
                    continue
                inside = True
                for g in range(planes.shape[1]):
                    if planes[k, g, 0] * px + planes[k, g, 1] * py + planes[k, g, 2] * pz > planes[k, g, 3]:
                        inside = False
                        break
                if not inside:
                    continue
                if own_convex[k] and object_ids[i, j] == obj and primitive_ids[i, j] >= t0 \
                        and primitive_ids[i, j] < t1 and sign[i, j] > 0:
                    # n . (L - P) with P = P' - OFFSET n: n . (L - P') + OFFSET (|n| = 1, sign = 1)
                    lit = (raw_normals[i, j, 0] * (projector[0] - px) + raw_normals[i, j, 1] * (projector[1] - py)
                           + raw_normals[i, j, 2] * (projector[2] - pz)) + OFFSET
                    if lit > TOLERANCE:
                        continue
                out[i, j] = 255


@numba.njit(cache=True, nogil=True, boundscheck=False)
def segment_rays(idx, z, rays, centre, raw_normals, sign, source, out):  # pragma: no cover - compiled
    """Shadow segments of the pixels ``idx`` (flat): ``out[k] = (P', source - P')``, ``P' = P +
    OFFSET n`` with ``P = centre + z ray`` and the camera-facing unit normal ``n = sign raw``,
    all in float32 as :meth:`nyud.synth.render.Hits.points_at` and ``normals_at`` compute them."""
    off = np.float32(OFFSET)
    for k in range(idx.size):
        p = idx[k]
        zz = z[p]
        sg = sign[p]
        for a in range(3):
            start = (centre[a] + rays[p, a] * zz) + (raw_normals[p, a] * sg) * off
            out[k, a] = start
            out[k, 3 + a] = source[a] - start


@numba.njit(cache=True, nogil=True, boundscheck=False)
def _start_points(z, rays_cam, rays, centre, raw_normals, sign, valid, inv_b, starts, xyh):  # pragma: no cover
    """Per pixel the shadow ray's start ``P' = P + OFFSET n`` (``P = centre + z ray``, 0 depth
    where nothing is hit; ``n = sign raw``) and ``(x, y, h)``, ``h = 1/z - x/b`` (NaN where not
    valid), in float32."""
    off = np.float32(OFFSET)
    h_, w_ = z.shape
    for i in range(h_):
        for j in range(w_):
            zz = z[i, j]
            if not np.isfinite(zz):
                zz = np.float32(0.0)
            sg = sign[i, j]
            for a in range(3):
                starts[i, j, a] = (rays[i, j, a] * zz + centre[a]) + (raw_normals[i, j, a] * sg) * off
            x = rays_cam[i, j, 0]
            xyh[i, j, 0] = x
            xyh[i, j, 1] = rays_cam[i, j, 1]
            xyh[i, j, 2] = np.float32(1.0) / z[i, j] - x * inv_b if valid[i, j] else np.float32(np.nan)


def _convex_shell(casters: ShadowCasters, facing: np.ndarray, reached: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Quads whose projector-side face is axis-aligned with every quad's corners on the projector's
    side of it (a convex room's floor, ceiling and walls; an L-shaped room's inner walls fail),
    and which of their two face rows that is."""
    out, rows = [], []
    for k in np.flatnonzero(reached & casters.quad):
        side = [j for j in (0, 1) if facing[k, j] and casters.aligned[k, j]]
        if not side:
            continue
        j = side[0]
        coord = casters.quad_points[:, casters.axis[k, j]]
        # the projector is outside n . p <= d: its side is p[axis] >= bound (positive) or <= bound
        if casters.positive[k, j]:
            ok = np.all(coord >= casters.bound[k, j] - TOLERANCE - 1e-6)
        else:
            ok = np.all(coord <= casters.bound[k, j] + TOLERANCE + 1e-6)
        if ok:
            out.append(k)
            rows.append(j)
    return np.array(out, int), np.array(rows, int)


def _shell(casters: ShadowCasters, group: np.ndarray, side: np.ndarray, lo: np.ndarray, hi: np.ndarray,
           general: np.ndarray, bounds: np.ndarray, starts: np.ndarray, xyh: np.ndarray, valid: np.ndarray,
           out: np.ndarray) -> None:
    """The convex shell's quads at once: start points strictly outside every quad's projector-side
    face (a box) are separated from all of them; the few others get each quad's tests."""
    import cv2

    box_lo, box_hi = np.full(3, -np.inf), np.full(3, np.inf)
    for k, j in zip(group, side):
        a, bound = casters.axis[k, j], casters.bound[k, j]
        if casters.positive[k, j]:  # outside: p[a] > bound
            box_lo[a] = max(box_lo[a], np.nextafter(bound, np.inf))
        else:  # outside: p[a] < bound
            box_hi[a] = min(box_hi[a], np.nextafter(bound, -np.inf))
    big = 1e30
    if np.all(box_lo < box_hi):
        inside = cv2.inRange(starts, tuple(np.maximum(box_lo, -big)), tuple(np.minimum(box_hi, big))) > 0
    else:
        inside = np.zeros(valid.shape, bool)
    rest = np.flatnonzero(valid & ~inside)
    if rest.size == 0:
        return
    p_rest = starts.reshape(-1, 3)[rest].astype(np.float64)
    c_rest = xyh.reshape(-1, 3)[rest]
    for k in group:
        ylo, yhi, hlo, hhi, xhi = bounds[k]
        keep = ((c_rest[:, 1] >= ylo) & (c_rest[:, 1] <= yhi) & (c_rest[:, 2] >= hlo) & (c_rest[:, 2] <= hhi)
                & (c_rest[:, 0] <= xhi))
        keep &= np.all((p_rest >= lo[k]) & (p_rest <= hi[k]), axis=1)
        for plane in casters.planes[k][general[k]]:
            keep &= p_rest @ plane[:3] <= plane[3]
        out.reshape(-1)[rest[keep]] = 255


def _cull_bounds(corners: np.ndarray, b: float, kappa: float, zmax: float) -> np.ndarray:
    """Image-space bounds ``(ylo, yhi, hlo, hhi, xhi)`` of each part's grown box, ``(n, 5)``.

    ``corners`` ``(n, 8, 3)`` in the camera frame. The box is clipped to ``Z >= max(r kappa,
    _NEAR)`` (``r`` its distance from the projector): its vertices there plus its edges' crossings
    of that plane. Rows of NaN: the box cannot be reached (wholly behind that plane or beyond
    every pixel); rows of -inf/inf: it holds the projector (no bound).
    """
    centre = corners.mean(axis=1)
    axes = (corners[:, [1, 2, 4]] - corners[:, [0]]) / 2  # half edge vectors (bits x, y, z)
    light = np.array([b, 0.0, 0.0])
    local = np.einsum("nai,ni->na", axes, light - centre) / np.einsum("nai,nai->na", axes, axes)
    closest = centre + np.einsum("na,nai->ni", np.clip(local, -1, 1), axes)
    dist = np.linalg.norm(light - closest, axis=1)
    z_clip = np.maximum(dist * kappa, _NEAR)[:, None]
    depth = corners[..., 2]
    i, j = np.array(_EDGES).T
    zi, zj = depth[:, i], depth[:, j]
    crossing = (zi - z_clip) * (zj - z_clip) < 0
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(crossing, (z_clip - zi) / (zj - zi), 0.0)
    cut = corners[:, i] + t[..., None] * (corners[:, j] - corners[:, i])
    pts = np.concatenate([corners, cut], axis=1)
    use = np.concatenate([depth >= z_clip, crossing], axis=1)
    zs = np.where(use, pts[..., 2], 1.0)
    x, y = pts[..., 0] / zs, pts[..., 1] / zs
    hv = (b - pts[..., 0]) / (b * zs)
    inf = np.inf
    out = np.stack([np.where(use, y, inf).min(1), np.where(use, y, -inf).max(1),
                    np.where(use, hv, inf).min(1), np.where(use, hv, -inf).max(1),
                    np.where(use, x, -inf).max(1)], axis=1)
    out[~use.any(axis=1) | (depth.min(axis=1) > zmax + 1.0)] = np.nan
    out[dist <= 0] = (-inf, inf, -inf, inf, inf)
    return out


#: the 12 edges of a box as corner-index pairs (corner index bits: x, y, z)
_EDGES = [(i, i | bit) for i in range(8) for bit in (1, 2, 4) if not i & bit]

_GRID_CACHE: dict[int, tuple[np.ndarray, tuple]] = {}


def _grid_bounds(rays_cam: np.ndarray) -> tuple:
    """Per-row ``y`` and per-column ``x`` extremes of a (distorted) ray grid and its largest ray
    norm (cached per grid)."""
    key = id(rays_cam)
    hit = _GRID_CACHE.get(key)
    if hit is None or hit[0] is not rays_cam:
        x, y = rays_cam[..., 0], rays_cam[..., 1]
        norm = float(np.sqrt((rays_cam.astype(np.float64) ** 2).sum(axis=-1)).max())
        bounds = (y.min(axis=1), y.max(axis=1), x.min(axis=0), x.max(axis=0), norm)
        if len(_GRID_CACHE) > 8:
            _GRID_CACHE.clear()
        _GRID_CACHE[key] = hit = (rays_cam, bounds)
    return hit[1]
