"""Crowd-like annotations of labelled frames: MIT LabelMe XML polygons and NYU-style support labels.

Polygons come from the true instance masks in the undistorted RGB image (what registration
outputs), with the imperfections of the NYU V2 Mechanical Turk labelling (thesis section 3.2.5):
each connected visible piece of an instance is traced (``cv2.findContours``), simplified to tens
of vertices (``cv2.approxPolyDP``), offset by a small per-annotator bias and jittered; pieces
under ~25 pixels are left unlabelled (slivers); an occluded object split into pieces gets several
polygons with the same name (``cup2``). Polygons are listed largest region first, so painting
them in file order (later over earlier) keeps small objects on top of what surrounds them.
Support labels (section 3.2.6) name the same LabelMe objects.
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


def annotate_frame(scene: Scene, object_ids: np.ndarray, rng: np.random.Generator):
    """LabelMe objects and support relations of one labelled frame.

    Returns
    -------
    objects
        ``(name, polygon, deleted)`` in painting order (largest region first).
    relations
        ``[{"supported", "supporter", "type"}]`` between the LabelMe names; ``supporter`` is None
        when the supporting object is not labelled in this frame (hidden, usually the floor).
    names
        object id -> LabelMe name of every labelled object.
    """
    names = frame_names(scene, object_ids)
    bias = rng.uniform(-0.4, 1.2)  # this annotator's tendency to draw outside (+) or inside (-)
    # painting order: large regions first, so smaller ones inside their outlines (a cup on the
    # table, a picture on the wall) are drawn over them, as annotators layer polygons
    order = sorted(names, key=lambda oid: (-int(np.count_nonzero(object_ids == oid)), oid))
    objects, labelled = [], {}
    for oid in order:
        polys = polygons_for(object_ids == oid, rng, bias)
        if not polys:
            continue
        labelled[oid] = names[oid]
        objects += [(names[oid], p, False) for p in polys]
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
