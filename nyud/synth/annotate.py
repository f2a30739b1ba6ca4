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
from xml.sax.saxutils import escape

import numpy as np

from nyud.synth.scene import Scene

#: pieces smaller than this many pixels are not labelled (slivers)
MIN_PIECE_PIXELS = 25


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


def polygons_for(mask: np.ndarray, rng: np.random.Generator, bias: float) -> list[np.ndarray]:
    """Annotator-like polygons ``(N, 2)`` (x, y) of the pieces of a boolean mask."""
    import cv2

    contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    out = []
    for contour in contours:
        area = cv2.contourArea(contour)
        if area < MIN_PIECE_PIXELS and len(contour) < 2 * MIN_PIECE_PIXELS:
            continue
        perimeter = cv2.arcLength(contour, True)
        eps = max(0.7, min(4.0, perimeter / 120.0))
        poly = cv2.approxPolyDP(contour, eps, True)[:, 0, :].astype(np.float64)
        if len(poly) < 3:
            continue
        centre = poly.mean(axis=0)
        direction = poly - centre
        norm = np.linalg.norm(direction, axis=1, keepdims=True) + 1e-9
        poly = poly + bias * direction / norm + rng.normal(0, 0.4, poly.shape)
        h, w = mask.shape
        poly[:, 0] = np.clip(poly[:, 0], 0, w - 1)
        poly[:, 1] = np.clip(poly[:, 1], 0, h - 1)
        out.append(np.round(poly, 1))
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
    import cv2

    n = len(pieces)
    h, w = depth.shape
    piece_map = np.zeros((h, w), np.int32)
    for k, m in enumerate(pieces):
        piece_map[m] = k + 1
    # cover[p, q] = |fill(p) & q|: pixels of q painted over by p's polygon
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


def annotate_frame(scene: Scene, object_ids: np.ndarray, depth: np.ndarray, rng: np.random.Generator):
    """LabelMe objects and support relations of one labelled frame.

    ``depth`` is the true per-pixel depth of the same image (any camera's Z: only its order
    along boundaries is used), which decides which of two touching objects occludes the other.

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
    import cv2

    objects, pieces, shell, labelled = [], [], [], {}
    for oid in sorted(names):
        mask = object_ids == oid
        polys = polygons_for(mask, rng, bias)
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
