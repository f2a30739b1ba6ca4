"""Edge groups of the CCRF (thesis sections 8.3.3-8.3.4): lines, parabolas, hallucinated lines.

Input is a ternary image ``y`` (``1`` inside, ``0`` outside, ``-1`` unknown). An edge group is
a set of edges of the 4-connected grid (indices into
:func:`nyud.baselines.inference.grid.grid_edges`) that a curve crosses: edge ``(p, q)`` belongs
to the group of curve ``f(r, c) = 0`` when ``f`` changes sign between the two pixel centres
(and both lie in the curve's domain). Cutting the labelling along the curve cuts exactly these
edges.

**Lines** (section 8.3.3, footnote 3). The observed transitions are the grid edges between an
inside and an outside pixel. Each votes in a direction-aware Hough accumulator over
``(theta, rho, d)``: ``theta`` in 400 bins over ``[0, pi)``, ``rho = c cos(theta) + r sin(theta)``
in bins 1 pixel apart, and ``d`` the quaternary transition direction of the edge (horizontal
edge with the inside on the left / right, vertical edge with the inside above / below). An edge
votes only for lines it can lie on (``|n . (p_in - p_out)| >= min_alignment``). Peaks with at
least 10 votes (footnote 3) that are local maxima survive; non-maximum suppression then drops a
peak within ``nms_theta_deg`` / ``nms_rho`` of a stronger one (in any ``d``).

**Hallucinated lines** (section 8.3.4). For every line, parallel lines at offsets of
``hallucinate_step`` pixels on its inside (the side its inside pixels vote from) that cross at
least ``min_unknown_edges`` edges touching unknown pixels: the closure/symmetry hypotheses. A
line and its parallels form one hierarchy (the line is its own first child).

**Parabolas** (section 8.3.3, Algorithm 1). Contact points are contour pixels (inside pixels
with an outside 4-neighbour) that touch an unknown pixel (8-neighbourhood). Contact points of
the same occlusion region (8-connected component of unknown pixels) are paired with their
nearest neighbour. For a pair and every search radius ``tau``, the contour points within
``tau`` of either contact point are rotated so that the line joining the pair is the x-axis,
``y' = a x'^2 + b x' + c`` is fitted by least squares over them, and the group is the edges the
parabola crosses between the extreme x' of the points and the pair; its votes are the observed
transitions it contains, and the best radius wins (``BestParabola``). We fit the midpoints of the
contour's inside/outside edges (the boundary itself) rather than the contour pixels' centres,
which lie half a pixel inside. A contact point without
a partner, or whose pair gives fewer than ``min_votes`` votes, gets a one-sided parabola
fitted to its own neighbourhood in the frame of the contour's principal direction, continued
to the image border.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from nyud.baselines.inference.grid import GridEdges, grid_edges


@dataclass(frozen=True)
class EdgeGroupConfig:
    """Detection settings (thesis values where it gives them, ours otherwise)."""

    #: Hough angle bins over [0, pi) (footnote 3)
    theta_bins: int = 400
    #: Hough distance bin width in pixels (footnote 3)
    rho_step: float = 1.0
    #: fewest votes for a line (footnote 3)
    min_votes: int = 10
    #: an edge votes for a line only when its crossing direction is this aligned with the normal
    min_alignment: float = 0.2
    #: non-maximum suppression radius (ours)
    nms_theta_deg: float = 10.0
    nms_rho: float = 5.0
    #: at most this many lines (strongest first; ours)
    max_lines: int = 8
    #: hallucinated parallels: spacing in pixels and fewest unknown-touching edges (ours)
    hallucinate_step: int = 2
    min_unknown_edges: int = 3
    max_children: int = 64
    #: parabola search radii in pixels (the set T of Algorithm 1; ours)
    parabola_radii: tuple[int, ...] = (6, 12, 24)
    #: at most this many parabolas (ours)
    max_parabolas: int = 8


@dataclass(frozen=True)
class Line:
    theta: float     # normal angle, radians in [0, pi)
    rho: float       # c cos(theta) + r sin(theta) of the line's points
    direction: int   # quaternary transition direction d
    votes: int
    inside_sign: int  # +1 when the inside lies where c cos + r sin > rho


@dataclass(frozen=True)
class EdgeGroups:
    """Groups and hierarchies ready for :class:`CCRFProblem`."""

    groups: tuple[np.ndarray, ...]
    hierarchies: tuple[tuple[int, ...], ...]
    kinds: tuple[str, ...]          # "line" | "hallucinated" | "parabola" per group
    lines: tuple[Line, ...]


# ------------------------------------------------------------------------ observed boundary
def observed_transitions(observed: np.ndarray, edges: GridEdges) -> tuple[np.ndarray, np.ndarray]:
    """Indices of the 4-grid edges between an inside and an outside pixel, and their ``d``.

    ``d``: 0 horizontal edge with the inside on the left, 1 on the right; 2 vertical edge with
    the inside above, 3 below.
    """
    y = np.asarray(observed).reshape(-1)
    a, b = y[edges.i], y[edges.j]
    is_transition = ((a == 1) & (b == 0)) | ((a == 0) & (b == 1))
    index = np.flatnonzero(is_transition & (edges.kind < 2))
    low_inside = a[index] == 1  # i is left (horizontal) or above (vertical)
    d = np.where(edges.kind[index] == 0, np.where(low_inside, 0, 1), np.where(low_inside, 2, 3))
    return index, d.astype(np.int8)


def _inside_step(d: np.ndarray) -> np.ndarray:
    """``(n, 2)`` (row, col) step from the outside to the inside pixel of each transition."""
    step = np.zeros((d.size, 2))
    step[d == 0] = (0, -1)
    step[d == 1] = (0, 1)
    step[d == 2] = (-1, 0)
    step[d == 3] = (1, 0)
    return step


# ------------------------------------------------------------------------ curves -> groups
def line_group(edges: GridEdges, theta: float, rho: float) -> np.ndarray:
    """The 4-grid edges the line ``c cos(theta) + r sin(theta) = rho`` crosses."""
    return _sign_change_group(edges, lambda r, c: c * np.cos(theta) + r * np.sin(theta) - rho)


def _sign_change_group(edges: GridEdges, f, domain=None) -> np.ndarray:
    w = edges.shape[1]
    four = np.flatnonzero(edges.kind < 2)
    ri, ci = np.divmod(edges.i[four], w)
    rj, cj = np.divmod(edges.j[four], w)
    fi, fj = f(ri.astype(float), ci.astype(float)), f(rj.astype(float), cj.astype(float))
    crosses = (fi >= 0) != (fj >= 0)
    if domain is not None:
        crosses &= domain(ri.astype(float), ci.astype(float)) & domain(rj.astype(float), cj.astype(float))
    return four[crosses]


def parabola_group(edges: GridEdges, origin: np.ndarray, axis: np.ndarray, coeffs: np.ndarray,
                   x_range: tuple[float, float]) -> np.ndarray:
    """Edges crossed by ``y' = a x'^2 + b x' + c`` in the frame (origin, x-axis ``axis``).

    ``x' = (p - origin) . axis``, ``y' = (p - origin) . normal`` with ``normal`` the axis turned
    by +90 degrees; only edges with both ends in ``x_range`` count.
    """
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    normal = np.array([axis[1], -axis[0]])  # (row, col) turned by 90 degrees
    a, b, c = coeffs

    def coords(r, col):
        dr, dc = r - origin[0], col - origin[1]
        return dr * axis[0] + dc * axis[1], dr * normal[0] + dc * normal[1]

    def f(r, col):
        x, y = coords(r, col)
        return y - (a * x * x + b * x + c)

    def domain(r, col):
        x, _ = coords(r, col)
        return (x >= x_range[0]) & (x <= x_range[1])

    return _sign_change_group(edges, f, domain)


# ------------------------------------------------------------------------ lines
def detect_lines(observed: np.ndarray, edges: GridEdges, config: EdgeGroupConfig) -> list[Line]:
    """Direction-aware Hough lines of the observed transitions (module docstring)."""
    index, d = observed_transitions(observed, edges)
    if index.size < config.min_votes:
        return []
    mid = edges.midpoints()[index]
    step = _inside_step(d)
    thetas = np.arange(config.theta_bins) * (np.pi / config.theta_bins)
    cos, sin = np.cos(thetas), np.sin(thetas)
    h, w = edges.shape
    rho_max = float(np.hypot(h, w))
    n_rho = int(np.ceil(2 * rho_max / config.rho_step)) + 1
    rho = mid[:, 1:2] * cos[None, :] + mid[:, 0:1] * sin[None, :]            # (n, T)
    along = step[:, 1:2] * cos[None, :] + step[:, 0:1] * sin[None, :]        # n . (in - out)
    votes_ok = np.abs(along) >= config.min_alignment
    rho_bin = np.rint((rho + rho_max) / config.rho_step).astype(np.int64)
    theta_idx = np.broadcast_to(np.arange(config.theta_bins), rho.shape)
    d_idx = np.broadcast_to(d[:, None].astype(np.int64), rho.shape)
    flat = (d_idx * config.theta_bins + theta_idx) * n_rho + rho_bin
    acc = np.bincount(flat[votes_ok], minlength=4 * config.theta_bins * n_rho)
    acc = acc.reshape(4, config.theta_bins, n_rho)
    # the inside side of each (theta, rho, d) cell: the sign of n . (in - out) summed over voters
    side = np.bincount(flat[votes_ok], weights=np.sign(along[votes_ok]),
                       minlength=acc.size).reshape(acc.shape)
    peaks = (acc >= config.min_votes) & (acc == ndimage.maximum_filter(acc, size=(1, 5, 5), mode="constant"))
    dd, tt, rr = np.nonzero(peaks)
    order = np.argsort(-acc[dd, tt, rr], kind="stable")
    lines: list[Line] = []
    for k in order:
        theta, rho_value = thetas[tt[k]], rr[k] * config.rho_step - rho_max
        support = (d == dd[k]) & votes_ok[:, tt[k]] & (np.abs(rho[:, tt[k]] - rho_value) <= config.rho_step)
        theta, rho_value = _refine(mid[support], theta, rho_value)
        if any(_same_line(theta, rho_value, other, config) for other in lines):
            continue
        lines.append(Line(theta, rho_value, int(dd[k]), int(acc[dd[k], tt[k], rr[k]]),
                          1 if side[dd[k], tt[k], rr[k]] >= 0 else -1))
        if len(lines) >= config.max_lines:
            break
    return lines


def _refine(points: np.ndarray, theta: float, rho: float) -> tuple[float, float]:
    """Total-least-squares line through a peak's voters (Hough bins quantise short segments).

    Returns ``(theta, rho)`` with the normal kept on the side of the peak's normal.
    """
    if len(points) < 3:
        return float(theta), float(rho)
    centre = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - centre, full_matrices=False)
    normal_rc = vt[1]                      # (row, col) components of the fitted normal
    normal = np.array([normal_rc[1], normal_rc[0]])  # (cos, sin) order: (col, row)
    if normal @ np.array([np.cos(theta), np.sin(theta)]) < 0:
        normal = -normal
    fitted = float(np.arctan2(normal[1], normal[0]))
    fitted_rho = float(centre[1] * normal[0] + centre[0] * normal[1])
    if fitted < 0:  # keep theta in [0, pi): flip the normal and rho together
        fitted, fitted_rho = fitted + np.pi, -fitted_rho
    elif fitted >= np.pi:
        fitted, fitted_rho = fitted - np.pi, -fitted_rho
    return fitted, fitted_rho


def _same_line(theta: float, rho: float, other: Line, config: EdgeGroupConfig) -> bool:
    dtheta = abs(theta - other.theta)
    if dtheta > np.pi / 2:  # theta and theta - pi describe the same line with rho negated
        dtheta, rho = np.pi - dtheta, -rho
    return np.degrees(dtheta) < config.nms_theta_deg and abs(rho - other.rho) < config.nms_rho


def hallucinated_lines(observed: np.ndarray, edges: GridEdges, line: Line,
                       config: EdgeGroupConfig) -> list[np.ndarray]:
    """Parallel lines on the inside of ``line`` that cross unknown pixels (section 8.3.4).

    Offsets run from the line into its inside, ``hallucinate_step`` pixels apart, over the span
    of the unknown pixels' projections on the line's normal.
    """
    y = np.asarray(observed)
    unknown = np.argwhere(y == -1)
    if unknown.size == 0:
        return []
    flat = y.reshape(-1)
    unknown_edge = (flat[edges.i] == -1) | (flat[edges.j] == -1)
    cos, sin = np.cos(line.theta), np.sin(line.theta)
    w = edges.shape[1]
    four = np.flatnonzero(edges.kind < 2)
    ri, ci = np.divmod(edges.i[four], w)
    rj, cj = np.divmod(edges.j[four], w)
    pi, pj = ci * cos + ri * sin, cj * cos + rj * sin
    lo, hi = np.minimum(pi, pj), np.maximum(pi, pj)  # the edge is crossed by rho' iff lo < rho' <= hi
    reach = (unknown[:, 1] * cos + unknown[:, 0] * sin - line.rho) * line.inside_sign
    out = []
    k_max = int(np.floor(reach.max() / config.hallucinate_step)) if reach.max() > 0 else 0
    k_min = max(1, int(np.ceil(reach.min() / config.hallucinate_step)))
    for k in range(k_min, k_max + 1):
        offset = line.rho + line.inside_sign * k * config.hallucinate_step
        group = four[(lo < offset) & (hi >= offset)]
        if unknown_edge[group].sum() >= config.min_unknown_edges:
            out.append(group)
            if len(out) >= config.max_children:
                break
    return out


# ------------------------------------------------------------------------ parabolas
def contour_and_contact_points(observed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(contour, contact)`` bool maps (module docstring)."""
    y = np.asarray(observed)
    inside, outside, unknown = y == 1, y == 0, y == -1
    four = ndimage.generate_binary_structure(2, 1)
    eight = ndimage.generate_binary_structure(2, 2)
    contour = inside & ndimage.binary_dilation(outside, structure=four)
    contact = contour & ndimage.binary_dilation(unknown, structure=eight)
    return contour, contact


def _fit_parabola(points: np.ndarray, origin: np.ndarray, axis: np.ndarray) -> np.ndarray | None:
    axis = axis / np.linalg.norm(axis)
    normal = np.array([axis[1], -axis[0]])
    rel = points - origin
    x, y = rel @ axis, rel @ normal
    if x.size < 3 or np.ptp(x) < 2:
        return None
    coeffs, *_ = np.linalg.lstsq(np.stack([x * x, x, np.ones_like(x)], axis=1), y, rcond=None)
    return coeffs


def _x_of(points: np.ndarray, origin: np.ndarray, axis: np.ndarray) -> np.ndarray:
    return (points - origin) @ (axis / np.linalg.norm(axis))


def detect_parabolas(observed: np.ndarray, edges: GridEdges, config: EdgeGroupConfig) -> list[np.ndarray]:
    """Algorithm 1: parabola edge groups bridging occlusions (module docstring)."""
    contour, contact = contour_and_contact_points(observed)
    if not contact.any():
        return []
    transition_index = observed_transitions(observed, edges)[0]
    transitions = np.zeros(edges.count, dtype=bool)
    transitions[transition_index] = True
    # one contact point per 8-connected blob of contact pixels (its first pixel)
    blobs, n_blobs = ndimage.label(contact, structure=np.ones((3, 3)))
    points = np.array([np.argwhere(blobs == b)[0] for b in range(1, n_blobs + 1)], dtype=float)
    regions, _ = ndimage.label(np.asarray(observed) == -1, structure=np.ones((3, 3)))
    grown = ndimage.grey_dilation(regions, size=(3, 3))
    region_of = grown[points[:, 0].astype(int), points[:, 1].astype(int)]
    # the boundary itself: midpoints of the inside/outside edges next to the contour pixels
    # (fitting the contour pixels' centres would put the curve on them, half a pixel inside)
    contour_points = edges.midpoints()[transition_index]
    h, w = edges.shape
    diagonal = float(np.hypot(h, w))

    def best_over_radii(origin, axis, x_limits, centres):
        best_group, best_votes = None, -1
        for tau in config.parabola_radii:
            near = np.zeros(len(contour_points), dtype=bool)
            for centre in centres:
                near |= np.linalg.norm(contour_points - centre, axis=1) <= tau
            coeffs = _fit_parabola(contour_points[near], origin, axis)
            if coeffs is None:
                continue
            xs = _x_of(contour_points[near], origin, axis)
            lo = min(float(xs.min()), x_limits[0])
            hi = max(float(xs.max()), x_limits[1])
            group = parabola_group(edges, origin, axis, coeffs, (lo, hi))
            votes = int(transitions[group].sum())
            if votes > best_votes:
                best_group, best_votes = group, votes
        return best_group, best_votes

    groups: list[tuple[int, np.ndarray]] = []
    pairs: set[tuple[int, int]] = set()
    for region in np.unique(region_of[region_of > 0]):
        members = np.flatnonzero(region_of == region)
        for m in members:
            others = members[members != m]
            if others.size:
                partner = int(others[np.argmin(np.linalg.norm(points[others] - points[m], axis=1))])
                pairs.add((min(int(m), partner), max(int(m), partner)))
    bridged: set[int] = set()
    for a, b in sorted(pairs):
        vi, vj = points[a], points[b]
        axis = vj - vi
        if np.linalg.norm(axis) < 2:
            continue
        half = float(np.linalg.norm(axis) / 2)
        group, votes = best_over_radii((vi + vj) / 2, axis, (-half, half), (vi, vj))
        if group is not None and votes >= config.min_votes:
            groups.append((votes, group))
            bridged.update((a, b))
    # one-sided parabolas for the contact points without a good bridge
    for m in range(len(points)):
        if m in bridged:
            continue
        centre = points[m]
        near = np.linalg.norm(contour_points - centre, axis=1) <= max(config.parabola_radii)
        if near.sum() < 3:
            continue
        rel = contour_points[near] - centre
        axis = np.linalg.svd(rel - rel.mean(axis=0), full_matrices=False)[2][0]
        group, votes = best_over_radii(centre, axis, (-diagonal, diagonal), (centre,))
        if group is not None and votes >= config.min_votes:
            groups.append((votes, group))
    groups.sort(key=lambda item: -item[0])
    return [g for _, g in groups[: config.max_parabolas]]


# ------------------------------------------------------------------------ assembly
def build_edge_groups(observed: np.ndarray, config: EdgeGroupConfig | None = None,
                      *, parabolas: bool = True, hallucinate: bool = True) -> EdgeGroups:
    """All edge groups of a ternary image and their hierarchies (module docstring)."""
    config = config or EdgeGroupConfig()
    edges = grid_edges(np.asarray(observed).shape, connectivity=4)
    groups: list[np.ndarray] = []
    kinds: list[str] = []
    hierarchies: list[tuple[int, ...]] = []
    lines = detect_lines(observed, edges, config)
    line_groups = [line_group(edges, line.theta, line.rho) for line in lines]
    for line, own in zip(lines, line_groups):
        members = [len(groups)]
        groups.append(own)
        kinds.append("line")
        if hallucinate:
            for child in hallucinated_lines(observed, edges, line, config):
                # a parallel that runs along another detected line is that line: keeping both
                # would charge the same cut edges twice (eq. 8.6 sums over groups)
                if any(_overlap(child, other) > 0.5 for other in line_groups):
                    continue
                members.append(len(groups))
                groups.append(child)
                kinds.append("hallucinated")
        hierarchies.append(tuple(members))
    if parabolas:
        for group in detect_parabolas(observed, edges, config):
            hierarchies.append((len(groups),))
            groups.append(group)
            kinds.append("parabola")
    return EdgeGroups(tuple(groups), tuple(hierarchies), tuple(kinds), tuple(lines))


def _overlap(a: np.ndarray, b: np.ndarray) -> float:
    """Share of the smaller group's edges that the other also has."""
    if a.size == 0 or b.size == 0:
        return 0.0
    return float(np.intersect1d(a, b, assume_unique=True).size / min(a.size, b.size))
