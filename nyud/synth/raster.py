"""Primary-ray casting of a camera's pixel grid by per-triangle image-space bounds (numba).

Every ray of a camera's grid leaves the camera centre, so the first hit of the ray through
normalised image point ``d = (x, y, 1)`` can be found triangle by triangle: a triangle with
camera-frame corners ``a, b, c`` is crossed by the line ``s d`` exactly when the three scalar
triple products

    w_a = d . (b x c),   w_b = d . (c x a),   w_c = d . (a x b)

share a sign (zero allowed: edges count as inside, as in Embree's robust mode), and then at

    s = det(a, b, c) / (d . n),   n = (b - a) x (c - a) = b x c + c x a + a x b,

so ``d . n = w_a + w_b + w_c``. Since ``d`` has z = 1, ``s`` is the depth along the optical axis
and equals the ray parameter open3d's ``cast_rays`` returns for the rotated ray (``|R d| = |d|``).
The hit is kept where ``0 < s`` and ``s`` is below the pixel's nearest so far (the first triangle
wins exact ties). Only the pixels inside a triangle's projected bounding box are tested: each
corner is projected (a triangle reaching behind the plane ``Z = NEAR`` is first clipped to
``Z >= NEAR``, so hits nearer than ``NEAR`` are not reported) and the box becomes a row and
column range through the grid's per-row ``y`` and per-column ``x`` extremes, made monotone
(a superset of the pixels whose rays can cross the box, for distorted grids too).

Each edge test is three multiply-adds per pixel, in float64 from the corners in float64, so a
shared edge gets exactly opposite products in its two triangles (``a x b = -(b x a)`` exactly):
no cracks inside a mesh. This is the same geometry as the Embree ray cast it replaces for the
camera grids (``tests/test_synth.py`` compares the two: ids, depth, normals), at a fraction of
the cost: a frame's triangles cover a few times the image in boxes, while Embree's per-ray
traversal costs ~140 ns even in an empty room.
"""

from __future__ import annotations

import numba
import numpy as np

#: camera-frame depth (m) below which triangle parts are clipped away (no surface comes closer)
NEAR = 1e-6
#: normalised-coordinate margin the projected boxes are grown by (float64 rounding is ~1e-16)
_BOX_MARGIN = 1e-9
#: tile side (pixels) of the per-tile culling: edge tests against the tile's box, farthest hit
TILE = 8
#: relative slack of the tile edge tests (float64 rounding of the box-corner evaluation)
_TILE_SLACK = 1e-12
#: ``primitive_ids`` of pixels that hit nothing (open3d's ``RTC_INVALID_GEOMETRY_ID``)
INVALID_PRIMITIVE = 2**32 - 1


class TriangleSoup:
    """All triangles of a scene in one table: float64 corners (from the float32 meshes the
    open3d scene holds), their object id (1-based), index within the object's mesh and unit
    geometric normal ``(v1 - v0) x (v2 - v0)`` (float32, open3d's ``primitive_normals``)."""

    def __init__(self, meshes: list[tuple[np.ndarray, np.ndarray]]) -> None:
        verts, tris, obj, prim, offset = [], [], [], [], 0
        for k, (v, t) in enumerate(meshes):
            verts.append(np.asarray(v, np.float32).astype(np.float64))
            tris.append(np.asarray(t, np.int64) + offset)
            obj.append(np.full(len(t), k + 1, np.int32))
            prim.append(np.arange(len(t), dtype=np.int64))
            offset += len(v)
        self.vertices = np.ascontiguousarray(np.concatenate(verts))
        self.triangles = np.ascontiguousarray(np.concatenate(tris))
        self.object_ids = np.concatenate(obj)
        self.primitive_ids = np.concatenate(prim)
        a, b, c = (self.vertices[self.triangles[:, i]] for i in range(3))
        n = np.cross(b - a, c - a)
        norm = np.linalg.norm(n, axis=1, keepdims=True)
        with np.errstate(invalid="ignore", divide="ignore"):
            self.normals = np.where(norm > 0, n / norm, 0.0).astype(np.float32)


_GRIDS: dict[int, tuple[np.ndarray, tuple]] = {}


def grid_tables(rays_cam: np.ndarray) -> tuple:
    """Per-grid tables (cached): the rays' ``x``, ``y`` in float64, tile-major ``(TY, TX, TILE *
    TILE)`` (a tile's pixels row by row, contiguous: the caster visits pixels tile by tile, and
    row-major images put a tile's rows a whole image row apart), the monotone per-row ``y`` and
    per-column ``x`` extremes the row and column ranges are searched in, the tiles' boxes and
    the caster's initial nearest hits (inf, -inf in the edge tiles' padding so that a tile's
    farthest hit ignores it); None for rays without z = 1 (not a camera grid this caster handles)."""
    key = id(rays_cam)
    hit = _GRIDS.get(key)
    if hit is None or hit[0] is not rays_cam:
        if rays_cam.ndim != 3 or rays_cam.shape[2] != 3 or not np.all(rays_cam[..., 2] == 1):
            _GRIDS[key] = (rays_cam, None)
            return None
        x64 = np.asarray(rays_cam[..., 0], np.float32).astype(np.float64)
        y64 = np.asarray(rays_cam[..., 1], np.float32).astype(np.float64)
        h, w = x64.shape
        ty, tx = -(-h // TILE), -(-w // TILE)
        tiles = np.empty((ty, tx, 4))  # each tile's pixel box: x min, x max, y min, y max
        for i in range(ty):
            for j in range(tx):
                bx = x64[i * TILE:(i + 1) * TILE, j * TILE:(j + 1) * TILE]
                by = y64[i * TILE:(i + 1) * TILE, j * TILE:(j + 1) * TILE]
                tiles[i, j] = bx.min(), bx.max(), by.min(), by.max()
        tables = (_tile_major(x64), _tile_major(y64),
                  np.maximum.accumulate(y64.max(axis=1)), np.minimum.accumulate(y64.min(axis=1)[::-1])[::-1].copy(),
                  np.maximum.accumulate(x64.max(axis=0)), np.minimum.accumulate(x64.min(axis=0)[::-1])[::-1].copy(),
                  tiles, _tile_major(np.full((h, w), np.inf), pad=-np.inf))
        if len(_GRIDS) > 8:
            _GRIDS.clear()
        _GRIDS[key] = hit = (rays_cam, tables)
    return hit[1]


def _tile_major(image: np.ndarray, pad: float = 0.0) -> np.ndarray:
    """``(H, W)`` as ``(TY, TX, TILE * TILE)``: tile ``(ti, tj)``'s pixel ``(i, j)`` at ``[ti, tj,
    (i % TILE) * TILE + j % TILE]``, the edge tiles padded with ``pad``."""
    h, w = image.shape
    ty, tx = -(-h // TILE), -(-w // TILE)
    padded = np.full((ty * TILE, tx * TILE), pad, image.dtype)
    padded[:h, :w] = image
    return np.ascontiguousarray(padded.reshape(ty, TILE, tx, TILE).transpose(0, 2, 1, 3).reshape(ty, tx, TILE * TILE))


def cast_grid(soup: TriangleSoup, rays_cam: np.ndarray, r_wc: np.ndarray, centre: np.ndarray):
    """First hits of a camera's pixel rays (z = 1) from ``centre`` with world rotation ``r_wc``.

    Returns ``z`` (float32, inf where nothing is hit), ``object_ids`` (int32, 0 = none),
    ``primitive_ids`` (int64, ``INVALID_PRIMITIVE`` = none) and ``normals`` (float32 ``(H, W, 3)``
    world unit normals as wound, 0 = none); None when the rays are not a grid with z = 1.
    """
    tables = grid_tables(rays_cam)
    if tables is None:
        return None
    x, y, row_hi, row_lo, col_hi, col_lo, tiles, start = tables
    h, w = rays_cam.shape[:2]
    cam = (soup.vertices - np.asarray(centre, np.float64)) @ np.asarray(r_wc, np.float64)
    z = np.empty((h, w), np.float32)
    ids = np.empty((h, w), np.int32)
    prims = np.empty((h, w), np.int64)
    normals = np.empty((h, w, 3), np.float32)
    # each triangle's nearest corner depth, and the triangles front to back (far tiles are then
    # skipped sooner); a stable sort, so ties keep the triangles' order (NumPy here: a sort
    # inside the kernel would double its compile time in every fresh worker)
    zmin = cam[:, 2][soup.triangles].min(axis=1)
    order = np.argsort(zmin, kind="stable")
    # the kernel's state (allocated here: np.full inside numba adds seconds to each fresh
    # worker's compile): nearest hit and its triangle per pixel, tile-major as x and y; each
    # tile's farthest hit so far (inf: some pixel has none)
    best = start.copy()
    owner = np.full(start.shape, -1, np.int32)
    far = np.full(tiles.shape[:2], np.inf)
    _cast(np.ascontiguousarray(cam), soup.triangles, zmin, order, x, y, row_hi, row_lo, col_hi, col_lo, tiles,
          soup.object_ids, soup.primitive_ids, soup.normals, best, owner, far, z, ids, prims, normals)
    return z, ids, prims, normals


@numba.njit(cache=True, nogil=True, boundscheck=False)
def _box(a, b, c):  # pragma: no cover - compiled
    """Projected bounding box ``(xmin, xmax, ymin, ymax)`` of the part of triangle ``abc`` at
    ``Z >= NEAR`` (camera frame); ``xmin > xmax`` when none of it is."""
    xmin, xmax, ymin, ymax = np.inf, -np.inf, np.inf, -np.inf
    for e in range(3):
        if e == 0:
            p, q = a, b
        elif e == 1:
            p, q = b, c
        else:
            p, q = c, a
        if p[2] >= NEAR:
            u, v = p[0] / p[2], p[1] / p[2]
            xmin, xmax, ymin, ymax = min(xmin, u), max(xmax, u), min(ymin, v), max(ymax, v)
        if (p[2] - NEAR) * (q[2] - NEAR) < 0:  # the edge crosses Z = NEAR
            t = (NEAR - p[2]) / (q[2] - p[2])
            u = (p[0] + t * (q[0] - p[0])) / NEAR
            v = (p[1] + t * (q[1] - p[1])) / NEAR
            xmin, xmax, ymin, ymax = min(xmin, u), max(xmax, u), min(ymin, v), max(ymax, v)
    return xmin - _BOX_MARGIN, xmax + _BOX_MARGIN, ymin - _BOX_MARGIN, ymax + _BOX_MARGIN


@numba.njit(cache=True, nogil=True, boundscheck=False, inline="always")
def _search_left(a, v):  # pragma: no cover - compiled
    """``np.searchsorted(a, v, "left")`` for sorted ``a``: the first index with ``a[i] >= v``
    (a plain bisection compiles in a fraction of numba's generic searchsorted)."""
    lo, hi = 0, a.size
    while lo < hi:
        mid = (lo + hi) >> 1
        if a[mid] < v:
            lo = mid + 1
        else:
            hi = mid
    return lo


@numba.njit(cache=True, nogil=True, boundscheck=False, inline="always")
def _search_right(a, v):  # pragma: no cover - compiled
    """``np.searchsorted(a, v, "right")`` for sorted ``a``: the first index with ``a[i] > v``."""
    lo, hi = 0, a.size
    while lo < hi:
        mid = (lo + hi) >> 1
        if a[mid] <= v:
            lo = mid + 1
        else:
            hi = mid
    return lo


@numba.njit(cache=True, nogil=True, boundscheck=False)
def _cast(cam, tris, zmin, order, xt, yt, row_hi, row_lo, col_hi, col_lo, tiles, tri_object, tri_prim, tri_normal,
          best, owner, far, z, ids, prims, normals):  # pragma: no cover - compiled
    h, w = z.shape
    for k in order:
        a, b, c = cam[tris[k, 0]], cam[tris[k, 1]], cam[tris[k, 2]]
        xmin, xmax, ymin, ymax = _box(a, b, c)
        if xmin > xmax:
            continue
        r0 = _search_left(row_hi, ymin)
        r1 = _search_right(row_lo, ymax)
        c0 = _search_left(col_hi, xmin)
        c1 = _search_right(col_lo, xmax)
        if r0 >= r1 or c0 >= c1:
            continue
        # edge planes through the camera centre: w = d . (p x q)
        ax, ay, az = a[0], a[1], a[2]
        bx, by, bz = b[0], b[1], b[2]
        cx, cy, cz = c[0], c[1], c[2]
        e0x, e0y, e0z = by * cz - bz * cy, bz * cx - bx * cz, bx * cy - by * cx  # b x c
        e1x, e1y, e1z = cy * az - cz * ay, cz * ax - cx * az, cx * ay - cy * ax  # c x a
        e2x, e2y, e2z = ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx  # a x b
        det = ax * e0x + ay * e0y + az * e0z  # a . (b x c)
        if det == 0.0:  # degenerate, or its plane holds the camera centre: no ray sees a face
            continue
        if det < 0.0:  # s = det / sum(w) > 0 needs every w <= 0: negate all (exactly)
            det = -det
            e0x, e0y, e0z, e1x, e1y, e1z, e2x, e2y, e2z = -e0x, -e0y, -e0z, -e1x, -e1y, -e1z, -e2x, -e2y, -e2z
        znear = zmin[k]
        for ti in range(r0 // TILE, (r1 - 1) // TILE + 1):
            for tj in range(c0 // TILE, (c1 - 1) // TILE + 1):
                if znear > far[ti, tj]:  # every pixel of the tile already hit something nearer
                    continue
                tx0, tx1, ty0, ty1 = tiles[ti, tj, 0], tiles[ti, tj, 1], tiles[ti, tj, 2], tiles[ti, tj, 3]
                # the largest w of each edge over the tile's box: below 0 = every pixel outside
                m0 = e0x * (tx1 if e0x > 0 else tx0) + e0y * (ty1 if e0y > 0 else ty0) + e0z
                m1 = e1x * (tx1 if e1x > 0 else tx0) + e1y * (ty1 if e1y > 0 else ty0) + e1z
                m2 = e2x * (tx1 if e2x > 0 else tx0) + e2y * (ty1 if e2y > 0 else ty0) + e2z
                slack = _TILE_SLACK * (abs(e0x) + abs(e0y) + abs(e0z) + abs(e1x) + abs(e1y) + abs(e1z)
                                       + abs(e2x) + abs(e2y) + abs(e2z))
                if m0 < -slack or m1 < -slack or m2 < -slack:
                    continue
                # the box's rows and columns within the tile
                i0, i1 = max(r0, ti * TILE) - ti * TILE, min(r1, ti * TILE + TILE) - ti * TILE
                j0, j1 = max(c0, tj * TILE) - tj * TILE, min(c1, tj * TILE + TILE) - tj * TILE
                bt = best[ti, tj]
                ot = owner[ti, tj]
                xs = xt[ti, tj]
                ys = yt[ti, tj]
                hit = False
                # the smallest w of each edge over the box: all above 0 = every pixel inside
                n0 = e0x * (tx0 if e0x > 0 else tx1) + e0y * (ty0 if e0y > 0 else ty1) + e0z
                n1 = e1x * (tx0 if e1x > 0 else tx1) + e1y * (ty0 if e1y > 0 else ty1) + e1z
                n2 = e2x * (tx0 if e2x > 0 else tx1) + e2y * (ty0 if e2y > 0 else ty1) + e2z
                if n0 > slack and n1 > slack and n2 > slack:
                    for i in range(i0, i1):
                        for j in range(j0, j1):
                            p = i * TILE + j
                            px = xs[p]
                            py = ys[p]
                            s = det / ((e0x * px + e0y * py + e0z) + (e1x * px + e1y * py + e1z)
                                       + (e2x * px + e2y * py + e2z))
                            if s < bt[p]:
                                bt[p] = s
                                ot[p] = k
                                hit = True
                    i0 = i1  # done: skip the tested loop below
                for i in range(i0, i1):
                    for j in range(j0, j1):
                        p = i * TILE + j
                        px = xs[p]
                        py = ys[p]
                        w0 = e0x * px + e0y * py + e0z
                        if w0 < 0.0:
                            continue
                        w1 = e1x * px + e1y * py + e1z
                        if w1 < 0.0:
                            continue
                        w2 = e2x * px + e2y * py + e2z
                        if w2 < 0.0:
                            continue
                        s = det / (w0 + w1 + w2)
                        if s < bt[p]:
                            bt[p] = s
                            ot[p] = k
                            hit = True
                if hit:
                    top = 0.0
                    for p in range(TILE * TILE):
                        top = max(top, bt[p])
                    far[ti, tj] = top
    for i in range(h):
        ti = i // TILE
        ii = (i - ti * TILE) * TILE
        for j in range(w):
            tj = j // TILE
            p = ii + (j - tj * TILE)
            k = owner[ti, tj, p]
            if k < 0:
                z[i, j] = np.inf
                ids[i, j] = 0
                prims[i, j] = 4294967295
                normals[i, j, 0] = 0.0
                normals[i, j, 1] = 0.0
                normals[i, j, 2] = 0.0
            else:
                z[i, j] = best[ti, tj, p]
                ids[i, j] = tri_object[k]
                prims[i, j] = tri_prim[k]
                normals[i, j, 0] = tri_normal[k, 0]
                normals[i, j, 1] = tri_normal[k, 1]
                normals[i, j, 2] = tri_normal[k, 2]
