"""Crowd-like annotations of labelled frames: MIT LabelMe XML polygons and NYU-style support labels.

Polygons come from the true instance masks in the undistorted RGB image (what registration
outputs), with the imperfections of the NYU V2 Mechanical Turk labelling (thesis section 3.2.5):
each connected visible piece of an instance is traced (``cv2.findContours``), simplified to tens
of vertices (``cv2.approxPolyDP``), offset by a small per-annotator bias and jittered; pieces
under ~25 pixels are left unlabelled (slivers); an occluded object split into pieces gets several
polygons with the same name (``cup2``). Polygons are listed so that painting them in file order
(later over earlier, the LabelMe convention and the importer's default) gives back the true masks:
every occluder comes after what it occludes, and whatever shows through an outline (the floor
between table legs, a picture inside a wall's outline) comes after that outline
(:func:`paint_order`). Support labels (section 3.2.6) name the same LabelMe objects.
"""

from __future__ import annotations

import datetime as _dt
from dataclasses import dataclass
from xml.sax.saxutils import escape

import numpy as np

from nyud.synth.scene import Scene

#: pieces smaller than this many pixels are not labelled (slivers)
MIN_PIECE_PIXELS = 25
#: most vertices of one polygon
MAX_VERTICES = 150


def frame_names(scene: Scene, object_ids: np.ndarray) -> dict[int, str]:
    """Per-frame LabelMe names ``<class><k>`` of the visible objects (k counts within the frame)."""
    visible = [int(i) for i in np.unique(object_ids) if i > 0]
    counts: dict[str, int] = {}
    names = {}
    for oid in visible:
        cls = scene.object(oid).name
        counts[cls] = counts.get(cls, 0) + 1
        names[oid] = f"{cls}{counts[cls]}"
    return names


def polygons_for(mask: np.ndarray, rng: np.random.Generator, bias: float, margin: float = 0.0) -> list[np.ndarray]:
    """Annotator-like polygons ``(N, 2)`` (x, y) of the pieces of a boolean mask.

    Vertices are clamped to ``margin`` pixels inside the image border (annotators stop short of
    the image edge, leaving a thin unlabelled frame as in the NYU V2 label maps)."""
    import cv2

    contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    out = []
    for contour in contours:
        area = cv2.contourArea(contour)
        if area < MIN_PIECE_PIXELS and len(contour) < 2 * MIN_PIECE_PIXELS:
            continue
        perimeter = cv2.arcLength(contour, True)
        # simplify by up to 4 px, but by at most a quarter of the piece's mean width, so thin
        # parts (a lamp's stem, a chair's leg) keep their outline
        width = 2.0 * max(area, 1.0) / max(perimeter, 1.0)
        eps = max(0.7, min(4.0, perimeter / 120.0, width / 4.0))
        poly = cv2.approxPolyDP(contour, eps, True)
        while len(poly) > MAX_VERTICES:  # annotators click tens of vertices, not hundreds
            eps *= 1.5
            poly = cv2.approxPolyDP(contour, eps, True)
        poly = poly[:, 0, :].astype(np.float64)
        if len(poly) < 3:
            continue
        centre = poly.mean(axis=0)
        direction = poly - centre
        norm = np.linalg.norm(direction, axis=1, keepdims=True) + 1e-9
        poly = poly + bias * direction / norm + rng.normal(0, 0.4, poly.shape)
        h, w = mask.shape
        poly[:, 0] = np.clip(poly[:, 0], margin, w - 1 - margin)
        poly[:, 1] = np.clip(poly[:, 1], margin, h - 1 - margin)
        poly = np.round(poly, 1)
        if np.ptp(poly[:, 0]) < 1.0 or np.ptp(poly[:, 1]) < 1.0:  # nothing left inside the margin
            continue
        out.append(poly)
    return out


def labelme_xml(filename: str, folder: str, objects: list[tuple[str, np.ndarray, bool]],
                size: tuple[int, int], when: _dt.datetime, username: str = "turker") -> str:
    """MIT LabelMe annotation XML (nyu-formats.md section 13) for ``(name, polygon, deleted)`` objects.

    ``<occluded>`` is ``yes`` for objects drawn as several polygons (split by an occluder).
    """
    parts = ["<annotation>", f"<filename>{escape(filename)}</filename>", f"<folder>{escape(folder)}</folder>",
             "<source><sourceImage>nyud synthetic capture</sourceImage>"
             "<sourceAnnotation>LabelMe Webtool</sourceAnnotation></source>"]
    pieces: dict[str, int] = {}
    for name, _poly, deleted in objects:
        if not deleted:
            pieces[name] = pieces.get(name, 0) + 1
    for k, (name, poly, deleted) in enumerate(objects):
        stamp = (when + _dt.timedelta(seconds=37 * k)).strftime("%d-%b-%Y %H:%M:%S")
        pts = "".join(f"<pt><x>{_num(x)}</x><y>{_num(y)}</y></pt>" for x, y in poly)
        parts.append(
            f"<object><name>{escape(name)}</name><deleted>{int(deleted)}</deleted><verified>0</verified>"
            f"<occluded>{'yes' if pieces.get(name, 0) > 1 else 'no'}</occluded><attributes></attributes><parts><hasparts></hasparts><ispartof></ispartof>"
            f"</parts><date>{stamp}</date><id>{k}</id><polygon><username>{escape(username)}</username>{pts}"
            f"</polygon></object>")
        if k == 0:
            parts.append(f"<imagesize><nrows>{size[0]}</nrows><ncols>{size[1]}</ncols></imagesize>")
    if not objects:
        parts.append(f"<imagesize><nrows>{size[0]}</nrows><ncols>{size[1]}</ncols></imagesize>")
    parts.append("</annotation>")
    return "".join(parts) + "\n"


def _num(v: float) -> str:
    return str(int(v)) if float(v).is_integer() else f"{v:.1f}"


#: names drawn first when nothing else decides (the room's shell, as annotators start with it)
STRUCTURE_NAMES = ("floor", "ceiling", "wall")


def cover_matrix(pieces: list[np.ndarray], polys: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Piece map (``k + 1`` = piece ``k``) and ``cover[p, q] = |fill(p) & q|``, the pixels of
    piece ``q`` inside polygon ``p``'s outline (diagonal zeroed)."""
    import cv2

    n = len(pieces)
    h, w = pieces[0].shape if pieces else (0, 0)
    piece_map = np.zeros((h, w), np.int32)
    for k, m in enumerate(pieces):
        piece_map[m] = k + 1
    cover = np.zeros((n, n), np.int64)
    for p, poly in enumerate(polys):
        pts = np.round(poly).astype(np.int32)
        x0, y0 = np.maximum(pts.min(axis=0), 0)
        x1, y1 = np.minimum(pts.max(axis=0) + 1, (w, h))
        fill = np.zeros((y1 - y0, x1 - x0), np.uint8)
        cv2.fillPoly(fill, [pts - (x0, y0)], 1)
        under = piece_map[y0:y1, x0:x1][fill > 0]
        cover[p] = np.bincount(under, minlength=n + 1)[1:]
    np.fill_diagonal(cover, 0)
    return piece_map, cover


def paint_order(pieces: list[np.ndarray], polys: list[np.ndarray], depth: np.ndarray,
                shell: list[bool]) -> list[int]:
    """Order in which to list polygons so that painting them later-over-earlier recovers the masks.

    For two pieces ``p``, ``q`` (boolean true masks ``pieces``, traced polygons ``polys``),
    listing ``p`` before ``q`` loses the pixels of ``p`` inside ``q``'s polygon,
    ``|fill(q) & p|``, and the other order loses ``|fill(p) & q|``. These areas are large when one
    piece shows through the other's outline (a picture inside a wall's outline, the floor between
    table legs: the inner piece must come later) and about (bias x boundary length) along a plain
    shared boundary, where the true per-pixel ``depth`` decides as the scene does: each
    4-neighbour boundary pixel pair whose depths differ by more than 1 % votes for the nearer
    piece (the occluder) to come later. The evidence ``s(p, q)`` = pixels saved + votes gives an
    edge ``p -> q`` when positive; the order is a topological sort of these edges (Kahn's
    algorithm taking, among the free pieces, the room's shell (``shell``) first and then the
    farthest median depth) and a cycle is broken at the remaining piece with the least evidence
    against going next (ties: farthest median depth).
    """

    n = len(pieces)
    piece_map, cover = cover_matrix(pieces, polys)
    # occlusion votes along shared boundaries: near[p, q] = pairs where p is nearer than q
    near = np.zeros((n, n), np.int64)
    z = np.where(np.isfinite(depth), depth, np.inf)
    for a, b, za, zb in ((piece_map[:, :-1], piece_map[:, 1:], z[:, :-1], z[:, 1:]),
                         (piece_map[:-1], piece_map[1:], z[:-1], z[1:])):
        sel = (a != b) & (a > 0) & (b > 0)
        a, b, za, zb = a[sel] - 1, b[sel] - 1, za[sel], zb[sel]
        closer = za < zb * 0.99
        farther = zb < za * 0.99
        np.add.at(near, (a[closer], b[closer]), 1)
        np.add.at(near, (b[farther], a[farther]), 1)
    # evidence that p goes before q: q's outline covers less of p than p's covers of q, q is nearer
    evidence = cover - cover.T + near.T - near
    median = np.array([float(np.median(depth[m])) if m.any() else 0.0 for m in pieces])
    remaining = set(range(n))
    order = []
    while remaining:
        free = [p for p in remaining if not any(evidence[q, p] > 0 for q in remaining)]
        if free:
            nxt = min(free, key=lambda p: (not shell[p], -median[p], p))
        else:  # a cycle: take the piece with the least evidence against it going next
            nxt = min(remaining, key=lambda p: (sum(max(evidence[q, p], 0) for q in remaining), -median[p], p))
        order.append(nxt)
        remaining.discard(nxt)
    return order


def painted_names(objects: list[tuple[str, np.ndarray, bool]], shape: tuple[int, int]) -> dict[str, int]:
    """Pixels each name owns after filling the non-deleted polygons in order (later over earlier)."""
    import cv2

    canvas = np.zeros(shape, np.int32)
    index = {}
    for name, poly, deleted in objects:
        if deleted:
            continue
        value = index.setdefault(name, len(index) + 1)
        cv2.fillPoly(canvas, [np.round(poly).astype(np.int32)], value)
    counts = np.bincount(canvas.ravel(), minlength=len(index) + 1)
    return {name: int(counts[v]) for name, v in index.items()}


@dataclass(frozen=True)
class AnnotatorModel:
    """What a crowd annotator leaves unlabelled (NYU V2 LabelMe / Mechanical Turk, thesis 3.2.5).

    Real NYU V2 label maps leave 17 % of the pixels unlabelled: a frame of a few pixels along the
    image border, tiny objects, clutter and hard-to-name things, thin structures, and parts of
    regions cut by the image border. The model draws, per frame, a border ``margin`` (pixels,
    uniform in ``margin_px``) that no polygon crosses, and leaves out each object with
    probability ``p = base + size term + clutter + thin + border`` (capped at ``max_skip``),
    where the size term is ``tiny`` below ``tiny_px`` pixels and ``small`` below ``small_px``.
    Only objects whose pixels no other object's polygon covers can be left out (an object
    inside another's outline, a picture on a wall, would otherwise take that label), so the
    LabelMe round trip stays exact on the labelled pixels. The floor and walls are always
    labelled; the ceiling is left out with probability ``ceiling``.
    """

    margin_px: tuple[float, float] = (3.0, 12.0)
    base: float = 0.05
    tiny_px: int = 400
    tiny: float = 0.55
    small_px: int = 2500
    small: float = 0.2
    clutter: float = 0.3
    thin: float = 0.35
    border: float = 0.15
    ceiling: float = 0.3
    max_skip: float = 0.95
    max_covered: float = 0.05  # at most this share of the object's pixels under other outlines


#: hard-to-name clutter annotators often leave out
CLUTTER_CLASSES = frozenset({"papers", "magazine", "remote control", "mouse", "toy", "bag", "shoe", "box", "basket",
                             "bottle of soap", "toilet paper", "candle", "speaker", "towel", "tissue box", "blanket",
                             "jar", "plate", "bowl", "cup", "calendar", "backpack"})


def skip_probability(name: str, pixels: int, mean_width: float, at_border: bool, model: AnnotatorModel) -> float:
    """Probability that the annotator leaves an object of class ``name`` unlabelled (see :class:`AnnotatorModel`)."""
    if name in ("floor", "wall"):
        return 0.0
    if name == "ceiling":
        return model.ceiling
    p = model.base
    p += model.tiny if pixels < model.tiny_px else model.small if pixels < model.small_px else 0.0
    p += model.clutter * (name in CLUTTER_CLASSES)
    p += model.thin * (mean_width < 4.0)
    p += model.border * at_border
    return min(p, model.max_skip)


def annotate_frame(scene: Scene, object_ids: np.ndarray, depth: np.ndarray, rng: np.random.Generator,
                   model: AnnotatorModel = AnnotatorModel()):
    """LabelMe objects and support relations of one labelled frame.

    ``depth`` is the true per-pixel depth of the same image (any camera's Z: only its order
    along boundaries is used), which decides which of two touching objects occludes the other.
    The annotator leaves some objects and a border frame unlabelled (:class:`AnnotatorModel`).

    Returns
    -------
    objects
        ``(name, polygon, deleted)`` in painting order (:func:`paint_order`: later on top).
    relations
        ``[{"supported", "supporter", "type"}]`` between the LabelMe names; ``supporter`` is None
        when the supporting object is not labelled in this frame (hidden, usually the floor).
    names
        object id -> LabelMe name of every labelled object.
    """
    names = frame_names(scene, object_ids)
    bias = rng.uniform(-0.4, 1.2)  # this annotator's tendency to draw outside (+) or inside (-)
    margin = float(rng.uniform(*model.margin_px))
    import cv2

    h, w = object_ids.shape
    objects, pieces, shell, owners, labelled = [], [], [], [], {}
    for oid in sorted(names):
        mask = object_ids == oid
        polys = polygons_for(mask, rng, bias, margin)
        if not polys:
            continue
        labelled[oid] = names[oid]
        # each polygon's own piece of the mask: the connected components its outline holds
        count, comp = cv2.connectedComponents(mask.astype(np.uint8), connectivity=8)
        for poly in polys:
            fill = np.zeros(mask.shape, np.uint8)
            cv2.fillPoly(fill, [np.round(poly).astype(np.int32)], 1)
            hit = np.unique(comp[(fill > 0) & mask])
            pieces.append(mask & np.isin(comp, hit[hit > 0]))
            objects.append((names[oid], poly, False))
            shell.append(scene.object(oid).name in STRUCTURE_NAMES)
            owners.append(oid)
    # the annotator leaves some objects out: only those no other outline covers
    if pieces:
        _, cover = cover_matrix(pieces, [o[1] for o in objects])
        owners_arr = np.asarray(owners)
        skip = set()
        for oid in labelled:
            mine = np.flatnonzero(owners_arr == oid)
            pixels = int(sum(pieces[k].sum() for k in mine))
            others = owners_arr != oid
            covered = int(sum(cover[others][:, k].sum() for k in mine))
            if pixels == 0 or covered > model.max_covered * pixels:
                continue
            mask = object_ids == oid
            perimeter = float(np.count_nonzero(mask[:, 1:] != mask[:, :-1]) + np.count_nonzero(mask[1:] != mask[:-1]))
            mean_width = 2.0 * pixels / max(perimeter, 1.0)
            ys, xs = np.nonzero(mask)
            at_border = bool(ys.min() <= margin or xs.min() <= margin or ys.max() >= h - 1 - margin
                             or xs.max() >= w - 1 - margin)
            if rng.random() < skip_probability(scene.object(oid).name, pixels, mean_width, at_border, model):
                skip.add(oid)
        keep = [k for k, oid in enumerate(owners) if oid not in skip]
        objects, pieces, shell = [objects[k] for k in keep], [pieces[k] for k in keep], [shell[k] for k in keep]
        labelled = {oid: name for oid, name in labelled.items() if oid not in skip}
    objects = [objects[k] for k in paint_order(pieces, [o[1] for o in objects], depth, shell)]
    # keep only objects that still own pixels once the polygons are painted in file order
    # (NYU's MIN_PIXELS_PER_REGION = 10), so every support relation names a real region
    surviving = painted_names(objects, object_ids.shape)
    labelled = {oid: name for oid, name in labelled.items() if surviving.get(name, 0) >= 10}
    if objects and rng.random() < 0.3:  # a polygon the annotator deleted again (readers must skip it)
        name, poly, _ = objects[int(rng.integers(len(objects)))]
        objects.append((name, poly + rng.normal(0, 8, poly.shape).round(1), True))
    relations = []
    for oid, name in labelled.items():
        obj = scene.object(oid)
        if obj.supporter is None:
            continue  # the floor needs no support
        relations.append({"supported": name, "supporter": labelled.get(obj.supporter),
                          "type": int(obj.support_type)})
    return objects, relations, labelled
