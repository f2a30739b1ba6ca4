"""Single-frame scene completion (thesis chapter 8 on one frame: sections 8.2-8.4, Table 8.1).

The pipeline on one depth frame, in the camera-aligned voxel grid of the ``completion`` task
(:mod:`nyud.metrics.completion`, 5 cm cells):

1. **Volume.** The frame is fused into a TSDF (:class:`nyud.baselines.geometry.tsdf.TSDFVolume`,
   camera pose = identity), giving occupied / free / unknown cells.
2. **Planes** (section 8.2): the geometry pass levels the frame with the accelerometer and finds
   the floor (:func:`nyud.baselines.geometry.scene.analyse_scene`); planes are detected by the
   normal-voting Hough of :mod:`nyud.baselines.geometry.hough_planes` and **classified** into
   floor / wall / ceiling / internal by a random forest on 3D-only features
   (:func:`plane_features`), trained on the training split's planes labelled by the majority
   ground-truth name of their pixels.
3. **Scene boundary** (section 8.3.6): free cells and wall-plane points are projected onto the
   floor into a ternary top-down image (free ``1``, wall ``0``, unknown ``-1``, 5 cm cells); the
   CCRF (:mod:`nyud.baselines.inference.ccrf`, edge groups of
   :mod:`nyud.baselines.extent.edge_groups`) completes it into the room's interior.
4. **Plane extension** (section 8.3.7): every internal horizontal plane gets a PCA basis and a
   ternary image sampled from the volume on the plane and one cell above and below it
   (occupied ``1``, free at every sample ``0``, else ``-1``); the CCRF completes its extent.
5. **Augmentation** (section 8.4): the completed surfaces are written into the TSDF along their
   normals (:func:`augment_volume`; every voxel met, as the thesis does, or only unknown ones).

Predictions (``occupancy`` of the task, bool):

- ``completion-visible``: the observed occupied cells only (the reference point);
- ``completion-support-extrusion`` (ours, in the spirit of Guo & Hoiem — not their method):
  observed cells plus every detected internal horizontal surface extruded down to the floor,
  over its observed extent;
- ``completion-ccrf``: observed cells plus the CCRF-extended internal surfaces extruded to the
  floor, and every cell outside the completed room boundary (the room's solid outside).

and one score map (``scores``, float in [0, 1]): ``completion-support-scores``, the extrusion
softened by the plane classifier's confidence and a decay off the observed footprint
(:func:`extrusion_scores`), which Table 8.1 thresholds at ``completion-ccrf``'s false-positive
rate (section 8.5.2's comparison with Ruiqi & Hoiem's heat map).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nyud.baselines.extent.edge_groups import EdgeGroupConfig, build_edge_groups
from nyud.baselines.geometry.hough_planes import DetectedPlane, HoughPlaneConfig, detect_planes
from nyud.baselines.geometry.tsdf import FREE, OCCUPIED, UNKNOWN, Intrinsics, TSDFVolume, VolumeSpec
from nyud.baselines.inference.ccrf import EPSILON, CCRFProblem, solve_ccrf
from nyud.metrics.completion import GRID_ORIGIN, GRID_SHAPE, VOXEL_SIZE, voxel_centres

PLANE_CLASSES = ("floor", "wall", "ceiling", "internal")


@dataclass(frozen=True)
class CompletionConfig:
    """Pipeline settings (ours where the thesis gives none)."""

    #: CCRF weights (lambda = kappa: an unexplained edge costs the same in or out of a group)
    slope: float = 1.0
    cap: float = 6.0
    ising: float = 1.0
    bias: float = EPSILON
    #: a horizontal surface: |n_z| above this; an internal one at least this high (metres)
    horizontal: float = 0.95
    min_height: float = 0.15
    #: plane images grow this much beyond the observed plane on every side (metres)
    margin: float = 0.6
    #: smallest plane (points at ``stride``) for the Hough greedy (eq. 8.1's lambda / lambda_b)
    min_points: int = 150
    #: pixel stride of the points given to the plane Hough
    stride: int = 2
    max_configurations: int = 64


# ------------------------------------------------------------------------ 1. volume
def frame_states(depth: np.ndarray, intrinsics: Intrinsics) -> np.ndarray:
    """``(Z, Y, X)`` int8 voxel states of one frame in the completion grid (camera frame)."""
    nz, ny, nx = GRID_SHAPE
    side = max(GRID_SHAPE)
    spec = VolumeSpec(origin=GRID_ORIGIN, voxel=VOXEL_SIZE, resolution=side)
    states = TSDFVolume(spec).integrate(depth, intrinsics, np.eye(3), np.zeros(3)).states()
    return np.ascontiguousarray(states[:nx, :ny, :nz].transpose(2, 1, 0))


def grid_room_points(rotation: np.ndarray, floor_height: float) -> np.ndarray:
    """``(Z, Y, X, 3)`` room coordinates (z = height above the floor) of the grid's cell centres."""
    x, y, z = voxel_centres()
    zz, yy, xx = np.meshgrid(z, y, x, indexing="ij")
    cam = np.stack([xx, yy, zz], axis=-1)
    room = cam @ np.asarray(rotation, np.float64).T
    room[..., 2] -= floor_height
    return room


# ------------------------------------------------------------------------ 2. planes
def plane_features(plane: DetectedPlane, room_points: np.ndarray, pixel_rows: np.ndarray,
                   image_height: int, total_points: int) -> np.ndarray:
    """3D-only features of a plane (section 8.2.2): orientation, height, size, spread, position.

    ``[n_z, |n_z|, mean height, min height, max height, log #points, share of the frame's
    points, PCA spread along its two largest axes (m), mean row / image height]``.
    """
    pts = room_points[plane.points]
    centred = pts - pts.mean(axis=0)
    spread = np.sqrt(np.maximum(np.linalg.svd(centred, compute_uv=False)[:2] ** 2 / max(len(pts), 1), 0))
    h = pts[:, 2]
    return np.array([plane.normal[2], abs(plane.normal[2]), h.mean(), h.min(), h.max(), np.log(len(pts)),
                     len(pts) / max(total_points, 1), spread[0], spread[1] if len(spread) > 1 else 0.0,
                     pixel_rows[plane.points].mean() / image_height])


def plane_class_of(name: str) -> int:
    """Training label of a plane from the ground-truth name of most of its pixels."""
    return PLANE_CLASSES.index(name) if name in PLANE_CLASSES[:3] else PLANE_CLASSES.index("internal")


def rule_classes(features: np.ndarray) -> np.ndarray:
    """A hand-written classifier for tests and sanity checks (not a method): floor = horizontal
    near height 0, ceiling = horizontal above 2 m, wall = vertical and over 1 m tall, else
    internal."""
    out = np.full(len(features), 3, dtype=np.int64)
    for k, f in enumerate(features):
        horizontal, height = f[1] > 0.95, f[2]
        if horizontal and abs(height) < 0.1:
            out[k] = 0
        elif horizontal and height > 2.0:
            out[k] = 2
        elif f[1] < 0.2 and f[4] - f[3] > 1.0:
            out[k] = 1
    return out


# ------------------------------------------------------------------------ CCRF on a ternary image
def complete_ternary(observed: np.ndarray, config: CompletionConfig) -> np.ndarray:
    """The CCRF completion of a ternary image (bool)."""
    if not (observed == -1).any():
        return observed == 1
    groups = build_edge_groups(observed, EdgeGroupConfig(max_lines=6, max_parabolas=4))
    problem = CCRFProblem(observed, groups.groups, groups.hierarchies, slope=config.slope,
                          cap=config.cap, ising=config.ising, bias=config.bias)
    return solve_ccrf(problem, max_configurations=config.max_configurations).labels


# ------------------------------------------------------------------------ 3. scene boundary
@dataclass(frozen=True)
class TopDown:
    """A top-down grid over the room's floor: cell ``(r, c)`` covers room
    ``x in [x0 + c s, x0 + (c + 1) s)``, ``y in [y0 + r s, y0 + (r + 1) s)``."""

    x0: float
    y0: float
    step: float
    shape: tuple[int, int]

    def cells(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        c = np.floor((xy[..., 0] - self.x0) / self.step).astype(np.int64)
        r = np.floor((xy[..., 1] - self.y0) / self.step).astype(np.int64)
        inside = (r >= 0) & (r < self.shape[0]) & (c >= 0) & (c < self.shape[1])
        return np.stack([r, c], axis=-1), inside


def floor_plan_image(states: np.ndarray, room: np.ndarray, wall_points: np.ndarray,
                     *, step: float = VOXEL_SIZE, max_height: float = 2.2,
                     margin: float = 0.5) -> tuple[np.ndarray, TopDown]:
    """Section 8.3.6's projection: free space ``1``, walls ``0``, unknown ``-1``.

    The image spans the observed cells plus ``margin`` metres, and its one-cell border is set
    to ``0`` (outside): the room is assumed to end within the margin, so the fill bias cannot
    leak past a wall's end to the image border (ours; the thesis does not say how its image is
    bounded).
    """
    body = (room[..., 2] > 0.1) & (room[..., 2] < max_height)
    xy = room[..., :2][body & (states != UNKNOWN)]
    if len(xy) == 0:
        xy = room[..., :2].reshape(-1, 2)
    # cell edges half a cell off the extremes, so points on a regular grid (voxel centres seen
    # straight on) never fall on a cell edge and alias into empty stripes
    lo, hi = xy.min(axis=0) - margin - 0.5 * step, xy.max(axis=0) + margin + 0.5 * step
    shape = (int(np.ceil((hi[1] - lo[1]) / step)), int(np.ceil((hi[0] - lo[0]) / step)))
    grid = TopDown(float(lo[0]), float(lo[1]), step, shape)
    image = np.full(shape, -1, np.int8)
    (rc, inside) = grid.cells(room[..., :2][body & (states == FREE)])
    image[rc[inside, 0], rc[inside, 1]] = 1
    if len(wall_points):
        rc, inside = grid.cells(wall_points[:, :2])
        image[rc[inside, 0], rc[inside, 1]] = 0
    image[[0, -1], :] = 0
    image[:, [0, -1]] = 0
    return image, grid


# ------------------------------------------------------------------------ 4. plane extension
@dataclass(frozen=True)
class PlaneExtent:
    """A completed horizontal plane: height and the cells of its extent in the room's xy."""

    height: float
    centre: np.ndarray   # (2,) room xy
    axes: np.ndarray     # (2, 2) rows: the PCA axes in room xy
    step: float
    observed: np.ndarray  # ternary image
    extent: np.ndarray    # bool image, same shape

    def covers(self, xy: np.ndarray) -> np.ndarray:
        """Whether room points ``(..., 2)`` fall inside the completed extent."""
        rel = (xy - self.centre) @ self.axes.T / self.step
        h, w = self.extent.shape
        r = np.rint(rel[..., 1] + (h - 1) / 2).astype(np.int64)
        c = np.rint(rel[..., 0] + (w - 1) / 2).astype(np.int64)
        ok = (r >= 0) & (r < h) & (c >= 0) & (c < w)
        out = np.zeros(xy.shape[:-1], dtype=bool)
        out[ok] = self.extent[r[ok], c[ok]]
        return out


def extend_plane(points_xy: np.ndarray, height: float, states: np.ndarray, room: np.ndarray,
                 config: CompletionConfig, *, step: float = VOXEL_SIZE) -> PlaneExtent:
    """Section 8.3.7 for one horizontal plane (module docstring, step 4); ``step`` is the
    volume's cell size (the plane image samples it at that spacing)."""
    centre = points_xy.mean(axis=0)
    axes = np.linalg.svd(points_xy - centre, full_matrices=False)[2]
    rel = (points_xy - centre) @ axes.T
    half = np.abs(rel).max(axis=0) + config.margin
    w, h = (2 * np.ceil(half / step).astype(int) + 1)
    # sample the volume on the plane and one cell above and below it
    near = np.abs(room[..., 2] - height) <= 1.0 * step
    cells_xy, cell_states = room[..., :2][near], states[near]
    observed = np.full((h, w), -1, np.int8)
    if len(cells_xy):
        rel_cells = (cells_xy - centre) @ axes.T / step
        r = np.rint(rel_cells[:, 1] + (h - 1) / 2).astype(np.int64)
        c = np.rint(rel_cells[:, 0] + (w - 1) / 2).astype(np.int64)
        ok = (r >= 0) & (r < h) & (c >= 0) & (c < w)
        r, c, st = r[ok], c[ok], cell_states[ok]
        occupied = np.zeros((h, w), bool)
        free_seen = np.zeros((h, w), bool)
        any_unknown = np.zeros((h, w), bool)
        occupied[r[st == OCCUPIED], c[st == OCCUPIED]] = True
        free_seen[r[st == FREE], c[st == FREE]] = True
        any_unknown[r[st == UNKNOWN], c[st == UNKNOWN]] = True
        observed[free_seen & ~any_unknown] = 0
        observed[occupied] = 1
    # the plane's own points are on it
    rp = np.rint(rel[:, 1] / step + (h - 1) / 2).astype(np.int64)
    cp = np.rint(rel[:, 0] / step + (w - 1) / 2).astype(np.int64)
    observed[rp, cp] = 1
    return PlaneExtent(float(height), centre, axes, step, observed, complete_ternary(observed, config))


# ------------------------------------------------------------------------ 5. augmentation
def augment_volume(tsdf: np.ndarray, weight: np.ndarray, surface_voxels: np.ndarray,
                   normals: np.ndarray, *, trunc_voxels: int = 3, unknown_only: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Write completed surfaces into a TSDF (section 8.4) along Bresenham lines.

    For every surface voxel ``s`` with unit normal ``n``, the voxels on the line from ``s`` to
    ``s +- trunc_voxels n`` (the voxels :func:`skimage.draw.line_nd` draws, ``endpoint=True``)
    get the signed distance to the surface in units of the truncation (positive on the normal's
    side) and weight 1; where lines meet, the later surface (then the ``-n`` line) wins. The
    thesis updates every voxel it meets; ``unknown_only`` writes only voxels never observed
    (weight 0), our variant that never overwrites a measurement. Returns new arrays (inputs
    unchanged). All lines are drawn at once (:func:`_line_voxels`), not one by one.
    """
    out_t, out_w = np.array(tsdf, dtype=np.float64, copy=True), np.array(weight, dtype=np.float64, copy=True)
    s = np.asarray(surface_voxels, float).reshape(-1, 3)
    n = np.asarray(normals, float).reshape(-1, 3)
    if len(s) == 0:
        return out_t, out_w
    # line k = 2 * surface + (0 for +n, 1 for -n): the loop order the write order follows
    starts = np.repeat(s, 2, axis=0)
    ends = starts + np.tile([[1.0], [-1.0]], (len(s), 1)) * trunc_voxels * np.repeat(n, 2, axis=0)
    line, coords = _line_voxels(starts, ends)
    shape = np.array(out_t.shape)
    ok = np.all((coords >= 0) & (coords < shape), axis=1)
    line, coords = line[ok], coords[ok]
    dist = np.einsum("ij,ij->i", coords - starts[line], np.repeat(n, 2, axis=0)[line]) / trunc_voxels
    if unknown_only:
        keep = weight[tuple(coords.T)] == 0
        line, coords, dist = line[keep], coords[keep], dist[keep]
    flat = np.ravel_multi_index(tuple(coords.T), out_t.shape)
    # the last write to each voxel wins: unique over the reversed order keeps the last occurrence
    last = len(flat) - 1 - np.unique(flat[::-1], return_index=True)[1]
    out_t.reshape(-1)[flat[last]] = np.clip(dist[last], -1.0, 1.0)
    out_w.reshape(-1)[flat[last]] = 1.0
    return out_t, out_w


def _line_voxels(starts: np.ndarray, ends: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The voxels of ``skimage.draw.line_nd(start, end, endpoint=True)`` for many lines at once:
    ``(line index, (M, 3) int coordinates)`` in line order, then along each line.

    line_nd takes ``ceil(max |end - start|) + 1`` evenly spaced points (``np.linspace``) and
    rounds them, with floor instead of round-half-even when a coordinate starts on ``.5`` and
    steps by exactly 1 (its ``_round_safe``); the same arithmetic, vectorised per point count.
    """
    count = np.ceil(np.abs(ends - starts).max(axis=1)).astype(np.int64) + 1
    lines, blocks = [], []
    for num in np.unique(count):
        idx = np.flatnonzero(count == num)
        a, b = starts[idx], ends[idx]
        if num > 1:
            t = np.arange(num, dtype=np.float64)[None, :, None]
            pts = a[:, None, :] + t * ((b - a) / (num - 1))[:, None, :]
            pts[:, -1, :] = b
        else:
            pts = a[:, None, :]
        rounded = np.round(pts)
        if num > 1:
            half_start = (pts[:, 0, :] % 1 == 0.5) & (pts[:, 1, :] - pts[:, 0, :] == 1)
            rounded = np.where(half_start[:, None, :], np.floor(pts), rounded)
        lines.append(np.repeat(idx, num))
        blocks.append(rounded.reshape(-1, 3).astype(np.int64))
    line = np.concatenate(lines)
    coords = np.concatenate(blocks)
    order = np.argsort(line, kind="stable")
    return line[order], coords[order]


# ------------------------------------------------------------------------ the whole frame
@dataclass(frozen=True)
class FrameCompletion:
    visible: np.ndarray            # (Z, Y, X) bool: observed occupied cells
    extrusion: np.ndarray          # support-surface extrusion of the observed planes
    completed: np.ndarray          # the CCRF pipeline's occupancy
    plane_classes: tuple[int, ...]
    floor_plan: np.ndarray         # completed interior (top-down bool)
    floor_plan_observed: np.ndarray
    floor_grid: TopDown
    plane_extents: tuple[PlaneExtent, ...]
    info: dict
    #: (Z, Y, X) float32 in [0, 1]: the score map of :func:`extrusion_scores`
    extrusion_scores: np.ndarray | None = None

    def floor_cover(self, xy: np.ndarray) -> np.ndarray:
        """Whether room points ``(..., 2)`` lie inside the completed room boundary."""
        rc, inside = self.floor_grid.cells(xy)
        out = np.zeros(xy.shape[:-1], dtype=bool)
        out[inside] = self.floor_plan[rc[inside, 0], rc[inside, 1]]
        return out


@dataclass(frozen=True)
class FramePlanes:
    """The planes of one frame in its room frame, with their features and pixels."""

    points: np.ndarray          # (N, 3) room points of the valid pixels
    rows: np.ndarray            # (N,) their image rows
    cols: np.ndarray
    planes: tuple[DetectedPlane, ...]
    features: np.ndarray        # (P, F)


def frame_planes(geometry, config: CompletionConfig) -> FramePlanes:
    """Section 8.2's planes of one frame (Hough + greedy eq. 8.1) and their features.

    Every ``config.stride``-th pixel in each direction is used (the Hough and the greedy cost
    grow with the point count; a 640 x 480 frame at stride 2 keeps ~77k points), and
    ``min_points`` is counted on those.
    """
    s = config.stride
    valid = geometry.valid & np.all(np.isfinite(geometry.room_normals), axis=-1) \
        & np.all(np.isfinite(geometry.room_points), axis=-1)
    sub = np.zeros_like(valid)
    sub[::s, ::s] = valid[::s, ::s]
    pts = geometry.room_points[sub].astype(np.float64)
    nrm = geometry.room_normals[sub].astype(np.float64)
    rows, cols = np.nonzero(sub)
    small = (-(-valid.shape[0] // s), -(-valid.shape[1] // s))
    planes = detect_planes(pts, nrm, HoughPlaneConfig(min_points=config.min_points),
                           pixels=np.stack([rows // s, cols // s], axis=1), shape=small)
    feats = np.array([plane_features(p, pts, rows, valid.shape[0], len(pts)) for p in planes])
    return FramePlanes(pts, rows, cols, tuple(planes), feats.reshape(len(planes), -1))


def extrusion_scores(visible: np.ndarray, room: np.ndarray, top: TopDown, surfaces, *,
                     sigma: float) -> np.ndarray:
    """The score map of ``completion-support-scores`` (ours, after Guo & Hoiem's heat map).

    ``score(v) = 1`` for an observed occupied cell ``v``; elsewhere
    ``score(v) = max_s p_s exp(-d_s(v) / sigma)`` over the horizontal surfaces ``s`` with
    ``0 <= z(v) <= h_s``, where ``p_s`` is the plane classifier's probability that ``s`` is an
    internal surface, ``h_s`` its height and ``d_s(v)`` the top-down distance (metres, cell
    centres) from ``v``'s floor cell to the surface's observed footprint (0 inside it). So the
    map is the binary extrusion softened twice: by the classifier's confidence and by a
    footprint that may extend beyond what was seen. ``surfaces``: ``(height, footprint (top
    grid bool), p)`` triples; ``sigma`` is fixed (ours, not tuned: :data:`SCORE_SIGMA`).
    """
    from scipy.ndimage import distance_transform_edt

    scores = visible.astype(np.float32)
    (rc, inside) = top.cells(room[..., :2])
    z = room[..., 2]
    for height, footprint, p in surfaces:
        if p <= 0 or not footprint.any():
            continue
        dist = distance_transform_edt(~footprint) * top.step
        cell = np.zeros(visible.shape, np.float32)
        cell[inside] = np.exp(-dist[rc[inside, 0], rc[inside, 1]] / sigma)
        below = (z <= height) & (z >= 0)
        np.maximum(scores, np.where(below, np.float32(p) * cell, 0), out=scores)
    return scores


#: the decay length of :func:`extrusion_scores` (metres; two 5 cm cells, our choice)
SCORE_SIGMA = 0.1


def complete_frame(depth: np.ndarray, intrinsics, geometry, classify, config: CompletionConfig,
                   internal_probability=None) -> FrameCompletion:
    """Run the pipeline on one frame (module docstring).

    ``geometry``: the frame's :class:`~nyud.baselines.geometry.scene.SceneGeometry`;
    ``classify(features (P, F)) -> (P,) class indices`` into :data:`PLANE_CLASSES`;
    ``internal_probability(features) -> (P,)`` (optional): the classifier's probability of
    ``internal`` per plane; given, the result also carries the score map of
    :func:`extrusion_scores` (``None``: no score map is computed, ``extrusion_scores`` is None —
    the binary methods do not pay for it).
    """
    intr = Intrinsics(intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy,
                      int(depth.shape[1]), int(depth.shape[0]))
    states = frame_states(depth, intr)
    visible = states == OCCUPIED
    room = grid_room_points(geometry.alignment.rotation, geometry.floor_height)
    fp = frame_planes(geometry, config)
    pts, planes = fp.points, fp.planes
    classes = tuple(int(k) for k in classify(fp.features)) if planes else ()
    walls = [pts[p.points] for p, k in zip(planes, classes) if k == 1]
    wall_points = np.concatenate(walls) if walls else np.zeros((0, 3))
    plan_observed, top = floor_plan_image(states, room, wall_points)
    plan = complete_ternary(plan_observed, config)
    (rc, inside) = top.cells(room[..., :2])
    interior = np.zeros(GRID_SHAPE, bool)
    interior[inside] = plan[rc[inside, 0], rc[inside, 1]]
    interior &= (room[..., 2] > -VOXEL_SIZE)
    extrusion = visible.copy()
    completed = visible | ~interior
    extents = []
    scoring = internal_probability is not None
    p_internal = (np.asarray(internal_probability(fp.features), np.float64) if scoring and planes
                  else np.zeros(len(planes)))
    surfaces = []
    for plane, k, p in zip(planes, classes, p_internal):
        if k != 3 and not scoring:
            continue
        height = float(pts[plane.points, 2].mean())
        if abs(plane.normal[2]) < config.horizontal or height < config.min_height:
            continue
        xy = pts[plane.points, :2]
        # the observed extent: the top-down cells under the plane's observed points
        rc_obs, inside_obs = top.cells(xy)
        footprint = np.zeros(top.shape, bool)
        footprint[rc_obs[inside_obs, 0], rc_obs[inside_obs, 1]] = True
        surfaces.append((height, footprint, float(p)))
        if k != 3:
            continue
        below = (room[..., 2] <= height) & (room[..., 2] >= 0)
        covered = np.zeros(GRID_SHAPE, bool)
        covered[inside] = footprint[rc[inside, 0], rc[inside, 1]]
        extrusion |= covered & below
        ext = extend_plane(xy, height, states, room, config)
        extents.append(ext)
        completed |= ext.covers(room[..., :2]) & below
    scores = extrusion_scores(visible, room, top, surfaces, sigma=SCORE_SIGMA) if scoring else None
    return FrameCompletion(visible, extrusion, completed, classes, plan, plan_observed, top, tuple(extents),
                           {"planes": len(planes), "internal_planes": len(extents),
                            "camera_height": float(-geometry.floor_height),
                            "floor_found": bool(geometry.floor_found)}, scores)
