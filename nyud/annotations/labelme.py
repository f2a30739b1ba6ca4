"""Parse MIT LabelMe XML and labelme JSON files and rasterise them to label/instance maps.

Formats (nyu-formats.md section 13; real samples in ``shared/anchors/labelme``):

- **MIT LabelMe XML** (CSAILVision/LabelMeAnnotationTool): ``<annotation>`` with ``<object>``
  elements (``<name>``, ``<deleted>``, ``<polygon>`` of ``<pt><x/><y/></pt>``, or ``<segm>``
  with a ``<mask>`` PNG in ``Masks/<folder>/``) and ``<imagesize><nrows/><ncols/>``. Element
  order varies; ``<occluded>``, ``<attributes>``, ``<parts>``, ``<date>``, ``<verified>``,
  ``<type>`` are tolerated and ignored; ``<deleted>1</deleted>`` objects are skipped.
- **labelme JSON** (wkentaro/labelme, 2018 to v5): ``shapes`` of ``{label, points, group_id,
  shape_type}`` with shape types polygon, rectangle (2 corners), circle (centre + rim point),
  line, linestrip, point, mask; ``imagePath``, optional base64 ``imageData``,
  ``imageHeight``/``imageWidth``.

Rasterisation (:func:`shape_mask`) uses OpenCV. Coordinates are truncated to integers first
(``floor``), as PIL's ``ImageDraw.polygon`` does in labelme's reference ``labelme2voc``;
``cv2.fillPoly`` (8-connected edges) then covers every pixel PIL covers plus, on some edges, a
one-pixel rim (measured on the real sample 2011_000003: +0.4 % to +0.7 % of each polygon's
area; see tests/test_labelme_import.py). Lines and line strips are drawn 10 px wide and points as
discs of radius 5, labelme's ``shape_to_mask`` defaults (OpenCV's thick lines have round caps,
PIL's flat ones: a line gains about a half disc at each end). Self-intersecting polygons are filled
by the even-odd rule (both OpenCV and PIL do) and reported as a warning.

Overlap (:func:`rasterize`): ``"later"`` (default) paints shapes in file order, so the later one
is on top, as LabelMe draws them; ``"smaller"`` paints larger shapes first, so the smaller one
is on top (ties keep file order). Pixels no shape covers are 0 (unlabelled).
"""

from __future__ import annotations

import base64
import binascii
import json
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import cv2
import numpy as np

#: labelme ``shape_to_mask`` defaults
LINE_WIDTH = 10
POINT_RADIUS = 5
#: names that mean "not an object": painted as unlabelled (0), never reported as unknown
IGNORE_NAMES = frozenset({"__ignore__", "_background_", "background", "unlabeled", "unlabelled",
                          "void"})
SHAPE_KINDS = ("polygon", "rectangle", "circle", "line", "linestrip", "point", "mask")
IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".ppm", ".bmp")
OVERLAP_RULES = ("later", "smaller")
#: larger images are refused (a typo in <imagesize> must not allocate gigabytes)
MAX_PIXELS = 200_000_000


@dataclass(frozen=True)
class Problem:
    """One problem found while importing: which file, which object, what.

    ``severity`` is ``"error"`` (the object or file was skipped) or ``"warning"`` (it was
    repaired: clipped, filled by the even-odd rule, ...).
    """

    path: str
    message: str
    object: str | None = None
    severity: str = "error"

    def __str__(self) -> str:
        where = f"{self.path}: {self.object}" if self.object else self.path
        return f"{where}: {self.severity}: {self.message}"

    def to_dict(self) -> dict:
        return {"path": self.path, "object": self.object, "severity": self.severity,
                "message": self.message}


@dataclass
class Shape:
    """One drawn object of a LabelMe file.

    Attributes
    ----------
    name
        The name as written (``<name>`` or ``label``).
    kind
        One of :data:`SHAPE_KINDS`.
    points
        ``(N, 2)`` float64 ``(x, y)`` pixel coordinates.
    where
        How messages name the object, e.g. ``'object 3 "cup2"'``.
    group
        labelme ``group_id`` (shapes with equal label and group are one instance), or ``None``.
    own_instance
        True for labelme JSON shapes with ``group_id: null`` (labelme makes each its own
        instance); False where equal names mean one instance (XML, legacy JSON).
    mask
        For ``kind == "mask"``: boolean mask whose top-left pixel is at ``points[0]``.
    """

    name: str
    kind: str
    points: np.ndarray
    where: str
    group: object = None
    own_instance: bool = False
    mask: np.ndarray | None = None


@dataclass
class ParsedFile:
    """A parsed LabelMe file: the image size, its shapes and the problems found."""

    path: Path
    height: int | None
    width: int | None
    shapes: list[Shape] = field(default_factory=list)
    problems: list[Problem] = field(default_factory=list)
    deleted: int = 0

    def problem(self, message: str, obj: str | None = None, severity: str = "error") -> None:
        self.problems.append(Problem(str(self.path), message, obj, severity))


# ----------------------------------------------------------------------------- parsing


def parse_file(path: str | Path) -> ParsedFile:
    """Parse a ``.xml`` (MIT LabelMe) or ``.json`` (labelme) file; never raises on bad content.

    File-level problems (empty, malformed, no image size) leave ``shapes`` empty and are
    listed in ``problems``; object-level problems skip or repair the object.
    """
    path = Path(path)
    parsed = ParsedFile(path, None, None)
    try:
        data = path.read_bytes()
    except OSError as exc:
        parsed.problem(f"cannot read file ({exc.strerror or exc})")
        return parsed
    if not data.strip():
        parsed.problem("empty file")
        return parsed
    if path.suffix.lower() == ".json":
        _parse_json(data, parsed)
    else:
        _parse_xml(data, parsed)
    if parsed.height is not None:
        _check_shapes(parsed)
    return parsed


def _text(element: ET.Element | None, tag: str) -> str | None:
    child = element.find(tag) if element is not None else None
    return None if child is None or child.text is None else child.text.strip()


def _parse_xml(data: bytes, parsed: ParsedFile) -> None:
    try:
        root = ET.fromstring(data)
    except ET.ParseError as exc:
        parsed.problem(f"malformed XML ({exc})")
        return
    if root.tag != "annotation":
        parsed.problem(f"not a LabelMe annotation (root element <{root.tag}>, expected <annotation>)")
        return
    size = root.find("imagesize")
    declared = None
    if size is not None:
        rows, cols = _text(size, "nrows"), _text(size, "ncols")
        try:
            declared = (int(float(rows)), int(float(cols)))
        except (TypeError, ValueError, OverflowError):
            parsed.problem(f"<imagesize> is not numeric (nrows={rows!r}, ncols={cols!r})",
                           severity="warning")
    image = _xml_image(parsed.path, _text(root, "folder"), _text(root, "filename"))
    _set_size(parsed, declared, image, "<imagesize>")
    if parsed.height is None:
        return
    for index, obj in enumerate(root.iter("object")):
        name = _text(obj, "name") or ""
        where = f'object {_text(obj, "id") or index} "{name}"'
        if (_text(obj, "deleted") or "0") == "1":
            parsed.deleted += 1
            continue
        if not name:
            parsed.problem("object has no <name>", where)
            continue
        polygon, segm = obj.find("polygon"), obj.find("segm")
        if polygon is not None:
            points = _xml_points(polygon, where, parsed)
            if points is not None:
                parsed.shapes.append(Shape(name, "polygon", points, where))
        elif segm is not None:
            shape = _xml_segm(segm, name, where, parsed, root)
            if shape is not None:
                parsed.shapes.append(shape)
        else:
            parsed.problem("object has neither <polygon> nor <segm>", where)


def _xml_points(polygon: ET.Element, where: str, parsed: ParsedFile) -> np.ndarray | None:
    texts = [(pt.findtext("x"), pt.findtext("y")) for pt in polygon.iter("pt")]
    try:
        array = np.array(texts, dtype=np.float64).reshape(-1, 2)  # numpy parses the strings
    except (TypeError, ValueError):
        for k, (x, y) in enumerate(texts):  # find the culprit for the message
            try:
                float(x), float(y)
            except (TypeError, ValueError):
                parsed.problem(f"point {k} is not numeric (x={x!r}, y={y!r})", where)
                return None
        parsed.problem("points are not numeric", where)
        return None
    if not np.isfinite(array).all():
        parsed.problem("point coordinates must be finite numbers", where)
        return None
    return array


def _xml_segm(segm: ET.Element, name: str, where: str, parsed: ParsedFile,
              root: ET.Element) -> Shape | None:
    mask_name = _text(segm, "mask")
    if not mask_name:
        parsed.problem("<segm> object has no <mask> file", where)
        return None
    folder = _text(root, "folder") or ""
    candidates = [parsed.path.parent / mask_name]
    if parsed.path.parent.parent.name == "Annotations":
        candidates.insert(0, parsed.path.parent.parent.parent / "Masks" / folder / mask_name)
    for candidate in candidates:
        if candidate.is_file():
            image = cv2.imread(str(candidate), cv2.IMREAD_UNCHANGED)
            if image is None:
                parsed.problem(f"mask file {candidate} is not a readable image", where)
                return None
            # RGBA masks: alpha marks the object; grey/RGB masks: any non-zero value
            mask = image[..., 3] > 0 if image.ndim == 3 and image.shape[2] == 4 else (
                image.reshape(image.shape[0], image.shape[1], -1).max(axis=2) > 0)
            if mask.shape != (parsed.height, parsed.width):
                parsed.problem(f"mask {candidate} is {mask.shape[1]}x{mask.shape[0]}, the image "
                               f"{parsed.width}x{parsed.height}", where)
                return None
            return Shape(name, "mask", np.zeros((1, 2)), where, mask=mask)
    parsed.problem(f"mask file {mask_name} not found (looked in {', '.join(map(str, candidates))})",
                   where)
    return None


def _xml_image(path: Path, folder: str | None, filename: str | None) -> Path | None:
    # the image an XML annotates: LabelMe's Images/<folder>/<filename>, or next to the XML
    candidates = []
    if filename:
        if path.parent.parent.name == "Annotations":
            candidates.append(path.parent.parent.parent / "Images" / (folder or "") / filename)
        candidates.append(path.parent / filename)
    candidates += [path.with_suffix(s) for s in IMAGE_SUFFIXES]
    return next((c for c in candidates if c.is_file()), None)


def _image_size(path: Path) -> tuple[int, int] | None:
    # header-only read where possible (PIL), else a full OpenCV decode
    try:
        from PIL import Image

        with Image.open(path) as image:
            return image.height, image.width
    except Exception:  # noqa: BLE001 - any unreadable image: fall back to OpenCV
        image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        return None if image is None else (int(image.shape[0]), int(image.shape[1]))


def _set_size(parsed: ParsedFile, declared: tuple[int, int] | None, image: Path | None,
              field_name: str, embedded: tuple[int, int] | None = None) -> None:
    """Decide the image size: the image itself wins; a declared size that differs is an error."""
    actual = embedded
    source = "embedded imageData"
    if actual is None and image is not None:
        actual = _image_size(image)
        source = f"image {image}"
        if actual is None:
            parsed.problem(f"image {image} is not readable", severity="warning")
    if declared is not None and (declared[0] <= 0 or declared[1] <= 0):
        parsed.problem(f"{field_name} must be positive, got {declared[0]}x{declared[1]} (rows x cols)")
        declared = None
    if declared is not None and actual is not None and declared != actual:
        parsed.problem(f"image size mismatch: {field_name} says {declared[0]}x{declared[1]} "
                       f"(rows x cols) but {source} is {actual[0]}x{actual[1]}; using the image's")
    size = actual or declared
    if size is None:
        parsed.problem(f"no image size: neither {field_name} nor a readable image")
        return
    if size[0] * size[1] > MAX_PIXELS:
        parsed.problem(f"implausible image size {size[0]}x{size[1]} (rows x cols; at most "
                       f"{MAX_PIXELS} pixels)")
        return
    parsed.height, parsed.width = size


def _parse_json(data: bytes, parsed: ParsedFile) -> None:
    try:
        doc = json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        parsed.problem(f"malformed JSON ({exc})")
        return
    except RecursionError:
        parsed.problem("malformed JSON (nested too deeply)")
        return
    if not isinstance(doc, dict) or not isinstance(doc.get("shapes"), list):
        parsed.problem("not a labelme file (expected an object with a 'shapes' list)")
        return
    declared = None
    if doc.get("imageHeight") is not None or doc.get("imageWidth") is not None:
        try:
            declared = (int(doc["imageHeight"]), int(doc["imageWidth"]))
        except (KeyError, TypeError, ValueError, OverflowError):
            parsed.problem(f"imageHeight/imageWidth not numeric ({doc.get('imageHeight')!r}, "
                           f"{doc.get('imageWidth')!r})", severity="warning")
    embedded = None
    if doc.get("imageData"):
        image = _decode_base64_image(doc["imageData"])
        if image is None:
            parsed.problem("imageData is not a base64-encoded image", severity="warning")
        else:
            embedded = (int(image.shape[0]), int(image.shape[1]))
    image_path = None
    if embedded is None and isinstance(doc.get("imagePath"), str) and doc["imagePath"]:
        # imagePath is relative to the JSON file (Windows separators occur in old files)
        candidate = parsed.path.parent / doc["imagePath"].replace("\\", "/")
        image_path = candidate if candidate.is_file() else None
    if embedded is None and image_path is None:
        image_path = next((c for c in (parsed.path.with_suffix(s) for s in IMAGE_SUFFIXES)
                           if c.is_file()), None)
    _set_size(parsed, declared, image_path, "imageHeight/imageWidth", embedded)
    if parsed.height is None:
        return
    for index, raw in enumerate(doc["shapes"]):
        shape = _json_shape(raw, index, parsed)
        if shape is not None:
            parsed.shapes.append(shape)


def _decode_base64_image(text: object) -> np.ndarray | None:
    """A base64-encoded PNG/JPEG as an array, or None if it is not one."""
    if not isinstance(text, str) or not text:
        return None
    try:
        data = np.frombuffer(base64.b64decode(text, validate=False), np.uint8)
        return cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if data.size else None
    except (binascii.Error, ValueError, TypeError, cv2.error):
        return None


def _json_shape(raw: object, index: int, parsed: ParsedFile) -> Shape | None:
    if not isinstance(raw, dict):
        parsed.problem("shape is not an object", f"shape {index}")
        return None
    name = raw.get("label")
    where = f'shape {index} "{name}"'
    if not isinstance(name, str) or not name.strip():
        parsed.problem("shape has no label", where)
        return None
    kind = raw.get("shape_type") or "polygon"  # 2018 files have no shape_type
    if kind not in SHAPE_KINDS:
        parsed.problem(f"unknown shape_type {kind!r} (expected one of {', '.join(SHAPE_KINDS)})", where)
        return None
    try:
        points = np.array(raw.get("points"), dtype=np.float64)
    except (TypeError, ValueError):
        parsed.problem(f"points are not numeric ({str(raw.get('points'))[:60]})", where)
        return None
    if points.ndim != 2 or points.shape[1] != 2 or points.shape[0] == 0:
        parsed.problem(f"points must be a list of [x, y] pairs, got shape {points.shape}", where)
        return None
    if not np.isfinite(points).all():
        parsed.problem("point coordinates must be finite numbers", where)
        return None
    mask = None
    if kind == "mask":
        image = _decode_base64_image(raw.get("mask"))
        if image is None:
            parsed.problem("mask shape without a decodable base64 PNG 'mask'", where)
            return None
        mask = image.reshape(image.shape[0], image.shape[1], -1).max(axis=2) > 0
    # labelme >= 3 writes group_id; null means "its own instance"
    own = "group_id" in raw and raw.get("group_id") is None
    return Shape(name, kind, points, where, group=raw.get("group_id"), own_instance=own, mask=mask)


# ----------------------------------------------------------------------------- checks


#: minimum points per shape kind
_MIN_POINTS = {"polygon": 3, "rectangle": 2, "circle": 2, "line": 2, "linestrip": 2,
               "point": 1, "mask": 1}


def _check_shapes(parsed: ParsedFile) -> None:
    """Drop shapes that cannot be drawn, clip the ones that leave the image, report both."""
    height, width = parsed.height, parsed.width
    kept = []
    for shape in parsed.shapes:
        need = _MIN_POINTS[shape.kind]
        if shape.kind != "mask" and len(shape.points) < need:
            parsed.problem(f"{shape.kind} needs at least {need} points, got {len(shape.points)}",
                           shape.where)
            continue
        if shape.kind == "mask":
            kept.append(shape)
            continue
        x, y = shape.points[:, 0], shape.points[:, 1]
        outside = (x < 0) | (x > width) | (y < 0) | (y > height)
        if outside.any():
            k = int(np.argmax(outside))
            parsed.problem(f"{int(outside.sum())} point(s) outside the {width}x{height} image "
                           f"(first: point {k} at ({x[k]:g}, {y[k]:g})); clipped to the image",
                           shape.where, severity="warning")
            if outside.all() and not _bbox_overlaps(shape.points, width, height):
                parsed.problem("shape lies entirely outside the image", shape.where)
                continue
        if shape.kind == "polygon":
            if _collinear(shape.points):
                parsed.problem("polygon has zero area (all points on a line)", shape.where,
                               severity="warning")
            crossing = first_self_intersection(shape.points)
            if crossing is not None:
                parsed.problem(f"self-intersecting polygon (edges {crossing[0]} and {crossing[1]} "
                               "cross); filled by the even-odd rule", shape.where, severity="warning")
        kept.append(shape)
    parsed.shapes = kept


def _collinear(points: np.ndarray) -> bool:
    """All points on one line (or one point): the polygon has no interior."""
    rel = points - points[0]
    ref = rel[int(np.argmax(np.abs(rel).sum(axis=1)))]
    scale = max(float(np.abs(ref).sum()), 1e-12)
    return bool(np.all(np.abs(rel[:, 0] * ref[1] - rel[:, 1] * ref[0]) <= 1e-9 * scale * scale))


def _bbox_overlaps(points: np.ndarray, width: int, height: int) -> bool:
    return bool(points[:, 0].max() >= 0 and points[:, 0].min() <= width
                and points[:, 1].max() >= 0 and points[:, 1].min() <= height)


def first_self_intersection(points: np.ndarray) -> tuple[int, int] | None:
    """The first pair of non-adjacent polygon edges ``(i, j)``, ``i < j``, that properly cross.

    Edge ``i`` joins point ``i`` to point ``i + 1`` (the last edge closes the polygon). Two
    segments properly cross when each one's endpoints lie strictly on opposite sides of the
    other's line (orientation test); touching endpoints and collinear overlaps are not counted.
    All pairs at once: with ``d_i = b_i - a_i`` the orientation of point ``q`` against edge ``i``
    is ``d_i x q - d_i x a_i``, so the four orientation matrices are outer products.
    """
    p = np.asarray(points, dtype=np.float64)
    n = len(p)
    if n < 4:
        return None
    ax, ay = p[:, 0], p[:, 1]
    q = np.concatenate([p[1:], p[:1]])
    bx, by = q[:, 0], q[:, 1]
    dx, dy = (bx - ax)[:, None], (by - ay)[:, None]
    c = dx * ay[:, None] - dy * ax[:, None]  # d_i x a_i
    side_a = dx * ay - dy * ax - c  # a_j against edge i
    side_b = dx * by - dy * bx - c  # b_j against edge i
    cross = (side_a * side_b < 0) & (side_a.T * side_b.T < 0) & _pair_mask(n)
    if not cross.any():
        return None
    i, j = np.unravel_index(int(np.argmax(cross)), cross.shape)
    return int(i), int(j)


@lru_cache(maxsize=256)
def _pair_mask(n: int) -> np.ndarray:
    # non-adjacent edge pairs i < j (edges 0 and n-1 share point 0)
    mask = np.triu(np.ones((n, n), dtype=bool), k=2)
    mask[0, n - 1] = False
    return mask


# ----------------------------------------------------------------------------- rasterisation


def draw_shape(canvas: np.ndarray, shape: Shape, value: int) -> None:
    """Paint one shape into ``canvas`` (uint8 or int32 ``(H, W)``) with ``value``, in place.

    The rules are the module docstring's; drawing straight into an index canvas avoids one
    full-size mask per shape.
    """
    height, width = canvas.shape
    if shape.kind == "mask":
        mask = shape.mask
        if mask.shape == (height, width):
            canvas[mask] = value
            return
        x0, y0 = (int(math.floor(v)) for v in shape.points[0])
        h, w = mask.shape
        ys, xs = slice(max(y0, 0), min(y0 + h, height)), slice(max(x0, 0), min(x0 + w, width))
        if ys.start < ys.stop and xs.start < xs.stop:
            part = mask[ys.start - y0: ys.stop - y0, xs.start - x0: xs.stop - x0]
            canvas[ys, xs][part] = value
        return
    # truncate like PIL (labelme's reference rasteriser); clip far-away points to keep OpenCV's
    # fixed-point arithmetic in range (a margin of 4 image sizes leaves the visible part intact
    # for all but absurdly long, thin shapes)
    margin = 4 * max(height, width)
    pts = np.clip(np.floor(shape.points), -margin, margin).astype(np.int32)
    colour = int(value)
    if shape.kind == "polygon":
        cv2.fillPoly(canvas, [pts], colour, lineType=cv2.LINE_8)
    elif shape.kind == "rectangle":
        # two opposite corners (labelme), or four corners in some exporters: their bounding box
        (x1, y1), (x2, y2) = pts.min(axis=0), pts.max(axis=0)
        cv2.rectangle(canvas, (int(x1), int(y1)), (int(x2), int(y2)), colour, thickness=cv2.FILLED)
    elif shape.kind == "circle":
        centre = shape.points[0]
        radius = float(np.hypot(*(shape.points[1] - centre)))
        if np.all(np.abs(pts[0]) < margin) and radius <= margin:
            cv2.circle(canvas, (int(pts[0][0]), int(pts[0][1])), int(round(radius)), colour,
                       thickness=cv2.FILLED)
        else:  # beyond OpenCV's fixed-point range: the disc clipped to the image, exactly
            cx, cy = np.floor(centre)
            ys, xs = np.ogrid[:height, :width]
            r = round(radius)
            inside = (xs - cx) ** 2 + (ys - cy) ** 2 <= float(r) * float(r)
            canvas[inside] = colour
    elif shape.kind in ("line", "linestrip"):
        cv2.polylines(canvas, [pts], False, colour, thickness=LINE_WIDTH)
    elif shape.kind == "point":
        cv2.circle(canvas, (int(pts[0][0]), int(pts[0][1])), POINT_RADIUS, colour,
                   thickness=cv2.FILLED)


def shape_mask(shape: Shape, height: int, width: int) -> np.ndarray:
    """Boolean ``(height, width)`` mask of one shape (see the module docstring for the rules)."""
    canvas = np.zeros((height, width), dtype=np.uint8)
    draw_shape(canvas, shape, 1)
    return canvas.astype(bool)


def shape_area(shape: Shape, height: int, width: int) -> int:
    """Pixels a shape covers inside the image (what ``"smaller"`` compares)."""
    canvas = np.zeros((height, width), dtype=np.uint8)
    draw_shape(canvas, shape, 1)
    return int(np.count_nonzero(canvas))


def paint_order(areas: list[int], overlap: str = "later") -> list[int]:
    """Indices of shapes in painting order (the last painted is on top).

    ``"later"``: file order. ``"smaller"``: by decreasing pixel area (stable, so equal areas keep
    file order and the later one stays on top).
    """
    if overlap not in OVERLAP_RULES:
        raise ValueError(f"overlap must be one of {OVERLAP_RULES}, got {overlap!r}")
    order = list(range(len(areas)))
    if overlap == "smaller":
        order.sort(key=lambda k: -areas[k])
    return order


def _lookup(index: np.ndarray, keys: list[tuple[int, int]]) -> tuple[np.ndarray, np.ndarray]:
    table = np.zeros((2, len(keys) + 1), dtype=np.uint16)
    if keys:
        table[:, 1:] = np.asarray(keys, dtype=np.uint16).reshape(-1, 2).T
    # 1-D takes from contiguous tables (much faster than 2-D fancy indexing)
    return np.take(table[0], index), np.take(table[1], index)


def rasterize(shapes: list[Shape], keys: list[tuple[int, int]], height: int, width: int,
              overlap: str = "later") -> tuple[np.ndarray, np.ndarray]:
    """Label and instance maps (uint16) of shapes with ``keys[k] = (label, instance)``.

    Each shape is drawn into an int32 canvas of shape indices in painting order
    (:func:`paint_order`), then indices are looked up in the key table. ``(0, 0)`` paints
    unlabelled: ignored or unknown objects still cover what lies below them.
    """
    areas = [shape_area(s, height, width) for s in shapes] if overlap == "smaller" else [0] * len(shapes)
    order = paint_order(areas, overlap)
    index = np.zeros((height, width), dtype=np.int32)
    if all(label < 32768 for label, _ in keys):
        # paint label * 65536 + instance directly (fits int32), split with two shifts/masks
        for k in order:
            draw_shape(index, shapes[k], (keys[k][0] << 16) | keys[k][1])
        return (index >> 16).astype(np.uint16), (index & 0xFFFF).astype(np.uint16)
    for k in order:
        draw_shape(index, shapes[k], k + 1)
    return _lookup(index, keys)


def composite(masks: list[np.ndarray], keys: list[tuple[int, int]], height: int, width: int,
              overlap: str = "later") -> tuple[np.ndarray, np.ndarray]:
    """Like :func:`rasterize`, for shapes already given as boolean masks."""
    index = np.zeros((height, width), dtype=np.int32)
    for k in paint_order([int(m.sum()) for m in masks], overlap):
        index[masks[k]] = k + 1
    return _lookup(index, keys)


# ----------------------------------------------------------------------------- writing


def labelme_xml(objects: list[tuple[str, np.ndarray]], height: int, width: int,
                filename: str = "", folder: str = "") -> bytes:
    """MIT LabelMe XML for ``(name, (N, 2) x/y points)`` polygons, as the LabelMe webtool writes.

    Used to hand annotations back to LabelMe for correction, and by tests and benchmarks.
    """
    root = ET.Element("annotation")
    ET.SubElement(root, "filename").text = filename
    ET.SubElement(root, "folder").text = folder
    source = ET.SubElement(root, "source")
    ET.SubElement(source, "sourceImage").text = "nyud"
    ET.SubElement(source, "sourceAnnotation").text = "nyud"
    for k, (name, points) in enumerate(objects):
        obj = ET.SubElement(root, "object")
        ET.SubElement(obj, "name").text = name
        ET.SubElement(obj, "deleted").text = "0"
        ET.SubElement(obj, "verified").text = "0"
        ET.SubElement(obj, "occluded").text = "no"
        ET.SubElement(obj, "attributes")
        parts = ET.SubElement(obj, "parts")
        ET.SubElement(parts, "hasparts")
        ET.SubElement(parts, "ispartof")
        ET.SubElement(obj, "id").text = str(k)
        polygon = ET.SubElement(obj, "polygon")
        ET.SubElement(polygon, "username").text = "nyud"
        for x, y in np.asarray(points, dtype=np.float64).reshape(-1, 2):
            pt = ET.SubElement(polygon, "pt")
            ET.SubElement(pt, "x").text = f"{x:g}"
            ET.SubElement(pt, "y").text = f"{y:g}"
    size = ET.SubElement(root, "imagesize")
    ET.SubElement(size, "nrows").text = str(int(height))
    ET.SubElement(size, "ncols").text = str(int(width))
    return ET.tostring(root, encoding="utf-8")
