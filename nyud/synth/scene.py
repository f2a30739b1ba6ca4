"""Procedural indoor rooms: floor plan, structure, furniture, props and their support relations.

A room is a rectangular or L-shaped floor plan (3-8 m a side) with floor, walls and ceiling;
furniture (3-15 pieces, by scene type) stands on the floor against walls or free; props stand on
furniture tops and on other props (support chains such as cup on book on table), pillows on beds
and sofas; pictures, windows, mirrors, whiteboards, clocks and wall shelves hang on walls
(supported from behind). Every object gets an NYU class name, an instance index within its class,
the structure class of that name and its supporter with the support type (thesis sections 3.2.6
and 7.1: 1 = from below, 2 = from behind).

Everything is drawn from one :class:`numpy.random.Generator`, so a scene is a pure function of
its seed.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from nyud.synth.geometry import Box, Cylinder, Primitive, Quad, oriented_box, yaw_matrix
from nyud.synth.vocabulary import STRUCTURE_CLASS

#: gap left between furniture backs and the wall they stand against (m)
WALL_GAP = 0.01


@dataclass(frozen=True)
class Material:
    """Surface appearance and the sensor behaviour it causes.

    ``pattern`` is one of plain, planks, tiles, grain, stripes, fabric, screen, glass, checker.
    ``specular`` (0..1) adds highlights and, above 0.5, depth holes near mirror incidence;
    ``dark`` surfaces (low albedo) and ``transparent`` ones (glass) return no depth.
    """

    albedo: tuple[float, float, float]
    albedo2: tuple[float, float, float] = (0.0, 0.0, 0.0)
    pattern: str = "plain"
    scale: float = 0.1
    specular: float = 0.0
    dark: bool = False
    transparent: bool = False
    emissive: float = 0.0


@dataclass
class Surface:
    """A horizontal rectangle things can be put on: centre (top), size (x, z) and yaw, free height."""

    owner: int
    center: np.ndarray
    size: tuple[float, float]
    yaw: float
    clearance: float
    occupied: list = field(default_factory=list)  # (x, z, radius) of props already there


@dataclass
class SceneObject:
    """One object of a scene, with its truth.

    Attributes
    ----------
    object_id
        1-based id within the scene (the per-pixel ``object_ids`` of the truth files).
    name
        NYU class name (``cup``, ``night stand``, ...).
    instance
        Index within its class in the scene (1st cup = 1).
    structure_class
        1 ground, 2 structure, 3 furniture, 4 prop.
    parts
        World-frame primitives making up the object.
    yaw
        Orientation of the object about the vertical axis (its 3-D box's yaw).
    supporter, support_type
        Object id of the supporter and 1 (from below) / 2 (from behind); ``None`` for the floor.
    """

    object_id: int
    name: str
    instance: int
    structure_class: int
    parts: list[Primitive]
    yaw: float
    supporter: int | None
    support_type: int | None
    material: Material

    def to_dict(self) -> dict:
        from dataclasses import asdict

        return {
            "object_id": self.object_id, "name": self.name, "instance": self.instance,
            "structure_class": self.structure_class, "supporter": self.supporter,
            "support_type": self.support_type, "yaw": self.yaw,
            "box": oriented_box(self.parts, self.yaw),
            "parts": [_part_dict(p) for p in self.parts],
            "planes": [pl for p in self.parts for pl in p.planes()],
            "material": asdict(self.material),
        }


def _part_dict(part: Primitive) -> dict:
    if isinstance(part, Box):
        return {"type": "box", "center": list(part.center), "size": list(part.size), "yaw": part.yaw}
    if isinstance(part, Cylinder):
        return {"type": "cylinder", "center": list(part.center), "radius": part.radius, "height": part.height}
    return {"type": "polygon", "points": [list(p) for p in part.points]}


@dataclass
class Room:
    """Floor plan as the union of axis-aligned rectangles ``(x0, z0, x1, z1)`` and its outline."""

    rects: list[tuple[float, float, float, float]]
    outline: list[tuple[float, float]]
    height: float

    def contains(self, x: np.ndarray, z: np.ndarray) -> np.ndarray:
        """Whether floor-plan points (x, z) lie inside the room."""
        x, z = np.asarray(x), np.asarray(z)
        inside = np.zeros(np.broadcast(x, z).shape, dtype=bool)
        for x0, z0, x1, z1 in self.rects:
            inside |= (x >= x0) & (x <= x1) & (z >= z0) & (z <= z1)
        return inside

    def walls(self) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """Wall segments ``(start, end, inward unit normal)`` in the floor plane (x, z)."""
        out = []
        pts = [np.asarray(p, dtype=np.float64) for p in self.outline]
        for i, a in enumerate(pts):
            b = pts[(i + 1) % len(pts)]
            d = (b - a) / np.linalg.norm(b - a)
            n = np.array([-d[1], d[0]])
            mid = (a + b) / 2
            if not self.contains(*(mid + 0.05 * n)):
                n = -n
            out.append((a, b, n))
        return out

    def wall_distance(self, x: np.ndarray, z: np.ndarray) -> np.ndarray:
        """Distance from (x, z) to the nearest wall segment."""
        p = np.stack(np.broadcast_arrays(np.asarray(x, float), np.asarray(z, float)), -1)
        best = np.full(p.shape[:-1], np.inf)
        pts = [np.asarray(q, dtype=np.float64) for q in self.outline]
        for i, a in enumerate(pts):
            b = pts[(i + 1) % len(pts)]
            ab = b - a
            t = np.clip(((p - a) @ ab) / (ab @ ab), 0, 1)
            best = np.minimum(best, np.linalg.norm(p - (a + t[..., None] * ab), axis=-1))
        return best


@dataclass
class Light:
    position: tuple[float, float, float]
    colour: tuple[float, float, float]
    intensity: float
    ambient: float


@dataclass
class Scene:
    """A generated room with everything in it, plus where the camera operator stands."""

    scene_id: str
    scene_type: str
    seed: int
    room: Room
    objects: list[SceneObject]
    light: Light
    stand: tuple[float, float]
    view_yaw: float

    def object(self, object_id: int) -> SceneObject:
        return self.objects[object_id - 1]

    def to_dict(self) -> dict:
        from dataclasses import asdict

        return {
            "scene_id": self.scene_id, "scene_type": self.scene_type, "seed": self.seed,
            "room": {"rects": [list(r) for r in self.room.rects], "outline": [list(p) for p in self.room.outline],
                     "height": self.room.height},
            "light": asdict(self.light),
            "objects": [o.to_dict() for o in self.objects],
        }


# -- building blocks --------------------------------------------------------------------------------
def _u(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(rng.uniform(lo, hi))


def _colour(rng, base, spread=0.08) -> tuple[float, float, float]:
    c = np.clip(np.asarray(base) + rng.normal(0, spread, 3), 0.02, 0.98)
    return tuple(float(v) for v in c)


_WOODS = [(0.55, 0.36, 0.2), (0.42, 0.27, 0.15), (0.7, 0.55, 0.38), (0.3, 0.2, 0.13)]
_PAINTS = [(0.85, 0.83, 0.78), (0.78, 0.8, 0.82), (0.86, 0.8, 0.7), (0.7, 0.76, 0.7), (0.8, 0.72, 0.72)]
_FABRICS = [(0.45, 0.2, 0.2), (0.25, 0.3, 0.45), (0.5, 0.48, 0.42), (0.3, 0.4, 0.3), (0.6, 0.55, 0.5)]
_BRIGHT = [(0.8, 0.15, 0.1), (0.1, 0.35, 0.7), (0.85, 0.7, 0.1), (0.15, 0.55, 0.25), (0.6, 0.2, 0.55),
           (0.9, 0.9, 0.88), (0.2, 0.2, 0.22)]


def _pick(rng, options):
    return options[int(rng.integers(len(options)))]


def _material_for(name: str, rng: np.random.Generator) -> Material:
    """Class-typical appearance: wood furniture, painted walls, fabric sofas, glass windows..."""
    if name == "floor":
        kind = _pick(rng, ["planks", "tiles", "fabric"])
        if kind == "planks":
            return Material(_colour(rng, _pick(rng, _WOODS), 0.04), _colour(rng, _pick(rng, _WOODS), 0.04),
                            "planks", _u(rng, 0.12, 0.2))
        if kind == "tiles":
            return Material(_colour(rng, (0.75, 0.73, 0.7), 0.05), _colour(rng, (0.55, 0.53, 0.5), 0.05),
                            "tiles", _u(rng, 0.3, 0.6), specular=0.2)
        return Material(_colour(rng, _pick(rng, _FABRICS), 0.05), pattern="fabric", scale=0.01)
    if name == "wall":
        return Material(_colour(rng, _pick(rng, _PAINTS), 0.03))
    if name == "ceiling":
        return Material(_colour(rng, (0.9, 0.9, 0.88), 0.02))
    if name == "window":
        return Material((0.75, 0.85, 0.95), pattern="glass", specular=0.8, transparent=True, emissive=0.6)
    if name in ("mirror",):
        return Material((0.6, 0.62, 0.65), pattern="glass", specular=0.95)
    if name in ("television", "monitor", "laptop"):
        return Material((0.04, 0.04, 0.05), pattern="screen", specular=0.6, dark=True)
    if name in ("sofa", "pillow", "blanket", "bed"):
        pattern = _pick(rng, ["fabric", "stripes", "fabric"])
        return Material(_colour(rng, _pick(rng, _FABRICS)), _colour(rng, _pick(rng, _FABRICS)), pattern, 0.05)
    if name in ("table", "desk", "coffee table", "bookshelf", "shelves", "dresser", "night stand", "chair",
                "cabinet"):
        if rng.random() < 0.7:
            return Material(_colour(rng, _pick(rng, _WOODS), 0.05), _colour(rng, _pick(rng, _WOODS), 0.05),
                            "grain", _u(rng, 0.01, 0.03), specular=0.15)
        return Material(_colour(rng, _pick(rng, _PAINTS + [(0.15, 0.15, 0.16)]), 0.03), specular=0.1)
    if name == "counter":
        return Material(_colour(rng, (0.6, 0.6, 0.58), 0.1), _colour(rng, (0.3, 0.3, 0.3), 0.05), "tiles", 0.05,
                        specular=0.4)
    if name in ("whiteboard",):
        return Material((0.92, 0.92, 0.92), specular=0.7)
    if name in ("picture",):
        return Material(_colour(rng, _pick(rng, _BRIGHT), 0.1), _colour(rng, _pick(rng, _BRIGHT), 0.1), "stripes",
                        _u(rng, 0.03, 0.1))
    if name in ("cup", "bowl", "plate", "vase", "jar"):
        dark = rng.random() < 0.15
        return Material((0.05, 0.05, 0.06) if dark else _colour(rng, _pick(rng, _BRIGHT)), specular=0.6, dark=dark)
    if name in ("bottle",):
        return Material((0.3, 0.55, 0.35), pattern="glass", specular=0.8, transparent=rng.random() < 0.5)
    if name == "plant":
        return Material(_colour(rng, (0.15, 0.4, 0.12), 0.05), pattern="fabric", scale=0.02)
    if name in ("book", "magazine", "box", "papers", "tissue box", "basket"):
        return Material(_colour(rng, _pick(rng, _BRIGHT), 0.12), _colour(rng, (0.9, 0.9, 0.85), 0.05),
                        _pick(rng, ["plain", "stripes"]), 0.02)
    if name in ("keyboard", "remote control", "pot", "microwave"):
        return Material(_colour(rng, (0.12, 0.12, 0.13), 0.03), specular=0.3, dark=rng.random() < 0.4)
    return Material(_colour(rng, _pick(rng, _BRIGHT)), specular=0.2)


# furniture in a local frame: centred on (0, 0) in the floor plane, standing on y = 0, front = +z
@dataclass
class _Piece:
    name: str
    parts: list[Primitive]
    size: tuple[float, float, float]  # footprint width (x), height (y), depth (z)
    surfaces: list[tuple[tuple[float, float, float], tuple[float, float], float]]  # centre, size, clearance


def _legs(w: float, d: float, h: float, t: float = 0.05) -> list[Primitive]:
    xs, zs = w / 2 - t / 2 - 0.02, d / 2 - t / 2 - 0.02
    return [Box((sx * xs, h / 2, sz * zs), (t, h, t)) for sx in (-1, 1) for sz in (-1, 1)]


def _build_furniture(name: str, rng: np.random.Generator) -> _Piece:
    if name in ("table", "desk", "coffee table"):
        if name == "coffee table":
            w, d, h = _u(rng, 0.8, 1.2), _u(rng, 0.5, 0.7), _u(rng, 0.4, 0.48)
        elif name == "desk":
            w, d, h = _u(rng, 1.0, 1.6), _u(rng, 0.6, 0.8), _u(rng, 0.72, 0.76)
        else:
            w, d, h = _u(rng, 0.9, 1.8), _u(rng, 0.7, 1.0), _u(rng, 0.72, 0.78)
        if name == "table" and rng.random() < 0.35:  # round table on a pedestal
            r = _u(rng, 0.4, 0.6)
            parts = [Cylinder((0, h - 0.02, 0), r, 0.04), Cylinder((0, (h - 0.04) / 2, 0), 0.06, h - 0.04),
                     Cylinder((0, 0.015, 0), 0.3, 0.03)]
            return _Piece(name, parts, (2 * r, h, 2 * r), [((0, h, 0), (1.3 * r, 1.3 * r), 1.0)])
        top = Box((0, h - 0.02, 0), (w, 0.04, d))
        if name == "desk":
            sides = [Box((sx * (w / 2 - 0.015), (h - 0.04) / 2, 0), (0.03, h - 0.04, d - 0.02)) for sx in (-1, 1)]
            parts = [top, *sides]
        else:
            parts = [top, *_legs(w, d, h - 0.04)]
        return _Piece(name, parts, (w, h, d), [((0, h, 0), (w - 0.1, d - 0.1), 1.0)])
    if name == "chair":
        w, d, sh = _u(rng, 0.42, 0.5), _u(rng, 0.42, 0.5), _u(rng, 0.43, 0.47)
        seat = Box((0, sh - 0.02, 0), (w, 0.04, d))
        back = Box((0, sh + 0.22, -d / 2 + 0.02), (w, 0.44, 0.04))
        return _Piece(name, [seat, back, *_legs(w, d, sh - 0.04, 0.035)], (w, sh + 0.44, d), [])
    if name == "bed":
        w, d = _u(rng, 1.0, 1.8), _u(rng, 1.95, 2.1)
        fh, mh = _u(rng, 0.25, 0.35), _u(rng, 0.18, 0.25)
        frame = Box((0, fh / 2, 0.03), (w, fh, d - 0.06))
        mattress = Box((0, fh + mh / 2, 0.05), (w - 0.04, mh, d - 0.14))
        head = Box((0, _u(rng, 0.45, 0.55), -d / 2 + 0.03), (w, 1.0, 0.06))
        head = Box((0, head.center[1], head.center[2]), (w, 2 * head.center[1], 0.06))
        return _Piece(name, [frame, mattress, head], (w, 2 * head.center[1], d),
                      [((0, fh + mh, 0.05), (w - 0.1, d - 0.24), 0.6)])
    if name == "sofa":
        w, d, sh = _u(rng, 1.5, 2.2), _u(rng, 0.8, 0.95), _u(rng, 0.4, 0.46)
        arm = 0.18
        base = Box((0, sh / 2, 0.05), (w - 2 * arm, sh, d - 0.1))
        back = Box((0, (sh + 0.42) / 2 + 0.02, -d / 2 + 0.1), (w, sh + 0.42 + 0.04, 0.2))
        arms = [Box((sx * (w / 2 - arm / 2), (sh + 0.2) / 2, 0.0), (arm, sh + 0.2, d)) for sx in (-1, 1)]
        seat_d = d - 0.2
        return _Piece(name, [base, back, *arms], (w, sh + 0.46, d),
                      [((0, sh, 0.05 + 0.05), (w - 2 * arm - 0.06, seat_d - 0.08), 0.5)])
    if name in ("cabinet", "dresser", "night stand"):
        if name == "dresser":
            w, h, d = _u(rng, 1.0, 1.5), _u(rng, 0.75, 1.0), _u(rng, 0.45, 0.55)
        elif name == "night stand":
            w, h, d = _u(rng, 0.4, 0.55), _u(rng, 0.5, 0.65), _u(rng, 0.35, 0.45)
        else:
            w, h, d = _u(rng, 0.5, 1.2), _u(rng, 0.6, 1.0), _u(rng, 0.4, 0.6)
        body = Box((0, h / 2, 0), (w, h, d))
        return _Piece(name, [body], (w, h, d), [((0, h, 0), (w - 0.06, d - 0.06), 1.0)])
    if name == "counter":
        w, h, d = _u(rng, 1.4, 3.0), _u(rng, 0.88, 0.94), _u(rng, 0.58, 0.65)
        body = Box((0, (h - 0.04) / 2, -0.02), (w - 0.04, h - 0.04, d - 0.04))
        top = Box((0, h - 0.02, 0), (w, 0.04, d))
        return _Piece(name, [body, top], (w, h, d), [((0, h, 0), (w - 0.08, d - 0.1), 0.6)])
    if name == "bookshelf":
        w, h, d = _u(rng, 0.6, 1.2), _u(rng, 1.2, 2.0), _u(rng, 0.28, 0.38)
        t = 0.02
        n_boards = int(rng.integers(3, 6))
        parts: list[Primitive] = [Box((sx * (w / 2 - t / 2), h / 2, 0), (t, h, d)) for sx in (-1, 1)]
        parts.append(Box((0, h / 2, -d / 2 + t / 2), (w - 2 * t, h, t)))  # back panel
        levels = np.linspace(0.05, h - t, n_boards + 1)
        surfaces = []
        for k, y in enumerate(levels):
            parts.append(Box((0, y - t / 2, t / 2), (w - 2 * t, t, d - t)))
            if k < n_boards:
                surfaces.append(((0, y, t / 2), (w - 2 * t - 0.01, d - t - 0.03), levels[k + 1] - y - t - 0.01))
        return _Piece(name, parts, (w, h, d), surfaces)
    raise ValueError(f"no furniture builder for {name!r}")


def _build_prop(name: str, rng: np.random.Generator, clearance: float):
    """A prop in its local frame standing on y = 0: parts, footprint radius, stack surface or None."""
    def box(w, h, d):
        return [Box((0, h / 2, 0), (w, h, d))], 0.5 * np.hypot(w, d), h, (w, d)

    if name == "book":
        parts, r, h, (w, d) = box(_u(rng, 0.14, 0.24), _u(rng, 0.02, 0.05), _u(rng, 0.2, 0.3))
        return parts, r, ((0, h, 0), (w - 0.04, d - 0.04))
    if name in ("magazine", "papers"):
        parts, r, h, _ = box(0.21, _u(rng, 0.004, 0.01), _u(rng, 0.28, 0.3))
        return parts, r, None
    if name == "box":
        s = _u(rng, 0.12, min(0.4, max(0.13, clearance - 0.02)))
        parts, r, h, (w, d) = box(s * _u(rng, 0.8, 1.3), s, s * _u(rng, 0.8, 1.3))
        return parts, r, ((0, h, 0), (w - 0.04, d - 0.04))
    if name == "tissue box":
        return box(0.24, 0.09, 0.12)[:2] + (None,)
    if name == "remote control":
        return box(0.05, 0.02, 0.17)[:2] + (None,)
    if name == "keyboard":
        return box(0.44, 0.03, 0.14)[:2] + (None,)
    if name == "microwave":
        parts, r, h, (w, d) = box(0.48, 0.28, 0.36)
        return parts, r, ((0, h, 0), (w - 0.1, d - 0.1))
    if name in ("television", "monitor"):
        w = _u(rng, 0.6, 1.0) if name == "television" else _u(rng, 0.45, 0.6)
        sh = w * 0.6
        stand = Box((0, 0.01, 0), (w * 0.4, 0.02, 0.2))
        neck = Box((0, 0.06, -0.03), (0.05, 0.1, 0.03))
        screen = Box((0, 0.1 + sh / 2, -0.03), (w, sh, 0.05))
        return [stand, neck, screen], 0.5 * np.hypot(w, 0.2), None
    if name == "laptop":
        base = Box((0, 0.01, 0), (0.33, 0.02, 0.23))
        lid = Box((0, 0.02 + 0.11, -0.11), (0.33, 0.22, 0.01))
        return [base, lid], 0.2, None
    if name == "lamp":
        base = Cylinder((0, 0.015, 0), 0.08, 0.03)
        stem_h = _u(rng, 0.2, 0.35)
        stem = Cylinder((0, 0.03 + stem_h / 2, 0), 0.012, stem_h)
        shade = Cylinder((0, 0.03 + stem_h + 0.08, 0), _u(rng, 0.1, 0.14), 0.16)
        return [base, stem, shade], 0.14, None
    if name == "plant":
        pot = Cylinder((0, 0.06, 0), 0.08, 0.12)
        leaves = Cylinder((0, 0.12 + 0.1, 0), 0.13, 0.2)
        return [pot, leaves], 0.13, None
    if name == "bottle":
        h = _u(rng, 0.2, 0.3)
        return [Cylinder((0, h / 2, 0), 0.035, h), Cylinder((0, h + 0.035, 0), 0.013, 0.07)], 0.035, None
    cylinders = {"cup": (0.035, 0.045, 0.08, 0.1), "bowl": (0.07, 0.12, 0.05, 0.08),
                 "plate": (0.1, 0.13, 0.015, 0.02), "vase": (0.05, 0.08, 0.15, 0.3),
                 "jar": (0.04, 0.06, 0.1, 0.15), "pot": (0.09, 0.12, 0.1, 0.14),
                 "candle": (0.025, 0.035, 0.08, 0.2), "basket": (0.12, 0.18, 0.12, 0.22)}
    r0, r1, h0, h1 = cylinders[name]
    r, h = _u(rng, r0, r1), _u(rng, h0, min(h1, max(h0 + 0.001, clearance - 0.01)))
    stack = ((0, h, 0), (r, r)) if name == "plate" else None
    return [Cylinder((0, h / 2, 0), r, h)], r, stack


def _place(parts: list[Primitive], origin: np.ndarray, yaw: float) -> list[Primitive]:
    """Move local-frame parts: rotate by ``yaw`` about +y, then translate to ``origin`` (x, y, z)."""
    rot = yaw_matrix(yaw)
    out: list[Primitive] = []
    for part in parts:
        if isinstance(part, Box):
            c = rot @ np.asarray(part.center) + origin
            out.append(Box(tuple(float(v) for v in c), part.size, part.yaw + yaw))
        elif isinstance(part, Cylinder):
            c = rot @ np.asarray(part.center) + origin
            out.append(Cylinder(tuple(float(v) for v in c), part.radius, part.height))
        else:
            pts = np.asarray(part.points) @ rot.T + origin
            out.append(Quad(tuple(tuple(float(v) for v in p) for p in pts)))
    return out


# what each scene type contains: furniture (name, min, max), wall items, props per support owner
_FURNITURE = {
    "bedroom": [("bed", 1, 1), ("night stand", 0, 2), ("dresser", 0, 1), ("cabinet", 0, 1), ("desk", 0, 1),
                ("bookshelf", 0, 1), ("chair", 0, 1)],
    "kitchen": [("counter", 1, 2), ("table", 0, 1), ("chair", 0, 4), ("cabinet", 0, 2)],
    "living_room": [("sofa", 1, 2), ("coffee table", 0, 1), ("cabinet", 0, 1), ("bookshelf", 0, 2),
                    ("table", 0, 1), ("chair", 0, 2)],
    "office": [("desk", 1, 3), ("chair", 1, 3), ("bookshelf", 0, 2), ("cabinet", 0, 2), ("table", 0, 1)],
    "dining_room": [("table", 1, 1), ("chair", 2, 6), ("cabinet", 0, 1), ("dresser", 0, 1)],
    "home_office": [("desk", 1, 1), ("chair", 1, 2), ("bookshelf", 1, 2), ("cabinet", 0, 1), ("sofa", 0, 1)],
    "study": [("desk", 1, 2), ("chair", 1, 2), ("bookshelf", 1, 3), ("table", 0, 1)],
    "classroom": [("desk", 3, 8), ("chair", 2, 6), ("cabinet", 0, 1), ("bookshelf", 0, 1)],
}
_WALL_ITEMS = {
    "bedroom": ["picture", "picture", "window", "mirror", "shelves", "clock"],
    "kitchen": ["window", "clock", "picture", "shelves"],
    "living_room": ["picture", "picture", "window", "clock", "shelves"],
    "office": ["whiteboard", "picture", "window", "clock"],
    "dining_room": ["picture", "picture", "window", "mirror"],
    "home_office": ["picture", "window", "shelves", "clock"],
    "study": ["picture", "window", "shelves"],
    "classroom": ["whiteboard", "window", "clock", "picture"],
}
_PROPS = {
    "table": ["cup", "bowl", "plate", "book", "vase", "bottle", "papers", "candle"],
    "coffee table": ["magazine", "cup", "remote control", "vase", "book", "tissue box"],
    "desk": ["monitor", "keyboard", "laptop", "papers", "book", "cup", "box", "lamp"],
    "night stand": ["lamp", "book", "cup", "tissue box"],
    "dresser": ["lamp", "box", "vase", "television", "plant", "book"],
    "cabinet": ["television", "box", "plant", "lamp", "vase"],
    "counter": ["microwave", "pot", "bowl", "bottle", "jar", "plate", "cup"],
    "bookshelf": ["book", "book", "book", "box", "vase", "plant"],
    "shelves": ["book", "vase", "candle", "box", "plant"],
    "book": ["cup", "book"],
    "box": ["box", "book"],
    "plate": ["cup"],
    "microwave": ["box", "bowl"],
}


@dataclass
class _Builder:
    rng: np.random.Generator
    room: Room
    objects: list[SceneObject] = field(default_factory=list)
    counts: dict[str, int] = field(default_factory=dict)
    footprints: list[tuple[float, float, float, float]] = field(default_factory=list)  # x0, z0, x1, z1
    wall_spans: dict[int, list[tuple[float, float, float, float]]] = field(default_factory=dict)  # s0,s1,y0,y1
    surfaces: list[Surface] = field(default_factory=list)
    wall_ids: list[int] = field(default_factory=list)
    behind: int | None = None  # the wall behind the operator

    def add(self, name: str, parts: list[Primitive], yaw: float, supporter: int | None,
            support_type: int | None) -> SceneObject:
        self.counts[name] = self.counts.get(name, 0) + 1
        obj = SceneObject(object_id=len(self.objects) + 1, name=name, instance=self.counts[name],
                          structure_class=STRUCTURE_CLASS[name], parts=parts, yaw=float(yaw),
                          supporter=supporter, support_type=support_type, material=_material_for(name, self.rng))
        self.objects.append(obj)
        return obj

    def free(self, rect, ignore: int | None = None) -> bool:
        x0, z0, x1, z1 = rect
        return all(x1 <= a0 or x0 >= a1 or z1 <= b0 or z0 >= b1 for a0, b0, a1, b1 in self.footprints)


def _aabb(parts: list[Primitive]) -> tuple[float, float, float, float]:
    pts = np.concatenate([p.footprint() for p in parts])
    return float(pts[:, 0].min()), float(pts[:, 1].min()), float(pts[:, 0].max()), float(pts[:, 1].max())


def _room(rng: np.random.Generator) -> Room:
    w, d, h = _u(rng, 3.0, 8.0), _u(rng, 3.0, 8.0), _u(rng, 2.4, 3.0)
    w, d = round(w, 3), round(d, 3)
    if rng.random() < 0.35 and min(w, d) >= 3.5:  # L shape: cut the (+x, +z) corner away
        cw, cd = round(w * _u(rng, 0.3, 0.45), 3), round(d * _u(rng, 0.3, 0.45), 3)
        rects = [(0.0, 0.0, w, d - cd), (0.0, d - cd, w - cw, d)]
        outline = [(0.0, 0.0), (w, 0.0), (w, d - cd), (w - cw, d - cd), (w - cw, d), (0.0, d)]
    else:
        rects = [(0.0, 0.0, w, d)]
        outline = [(0.0, 0.0), (w, 0.0), (w, d), (0.0, d)]
    return Room(rects=rects, outline=outline, height=round(h, 3))


def build_scene(scene_id: str, scene_type: str, seed: int) -> Scene:
    """Generate the room of ``scene_type`` for ``seed`` (deterministic)."""
    rng = np.random.default_rng(seed)
    room = _room(rng)
    b = _Builder(rng, room)
    h = room.height

    floor = b.add("floor", [Quad(((x0, 0, z0), (x1, 0, z0), (x1, 0, z1), (x0, 0, z1)))
                            for x0, z0, x1, z1 in room.rects], 0.0, None, None)
    walls = room.walls()
    for a, e, _n in walls:
        quad = Quad(((a[0], 0, a[1]), (e[0], 0, e[1]), (e[0], h, e[1]), (a[0], h, a[1])))
        b.wall_ids.append(b.add("wall", [quad], 0.0, floor.object_id, 1).object_id)
    b.add("ceiling", [Quad(((x0, h, z0), (x1, h, z0), (x1, h, z1), (x0, h, z1))) for x0, z0, x1, z1 in room.rects],
          0.0, b.wall_ids[0], 2)

    # where the operator stands: ~1 m in front of the longest wall, looking across the room
    def reach(wall) -> float:  # free distance across the room from the wall's middle
        a, e, n = wall
        mid = (a + e) / 2
        steps = np.arange(0.1, 10.0, 0.05)
        inside = room.contains(mid[0] + steps * n[0], mid[1] + steps * n[1])
        return float(steps[np.argmin(inside)] if not inside.all() else steps[-1])

    reaches = np.array([reach(w) for w in walls])
    best = np.flatnonzero(reaches >= reaches.max() - 0.3)
    b.behind = int(best[int(rng.integers(len(best)))])
    a, e, n = walls[b.behind]
    along = (e - a) / np.linalg.norm(e - a)
    s = _u(rng, 0.35, 0.65) * np.linalg.norm(e - a)
    stand = a + along * s + n * _u(rng, 0.8, 1.1)
    view_yaw = float(np.arctan2(n[0], n[1]))  # camera forward (x, z) = (sin yaw, cos yaw)
    # keep a clear area around the operator and in front of them
    keep = (stand[0] - 0.9, stand[1] - 0.9, stand[0] + 0.9, stand[1] + 0.9)
    b.footprints.append(keep)
    front = stand + n * 1.3
    b.footprints.append((front[0] - 0.5, front[1] - 0.5, front[0] + 0.5, front[1] + 0.5))

    _furnish(b, scene_type, floor.object_id, walls)
    _hang_wall_items(b, scene_type, walls)
    _put_props(b)
    light = Light(position=(float(np.mean([p[0] for p in room.outline])), h - 0.05,
                            float(np.mean([p[1] for p in room.outline]))),
                  colour=_colour(rng, (1.0, 0.93, 0.82), 0.04), intensity=_u(rng, 0.5, 1.1), ambient=_u(rng, 0.06, 0.14))
    return Scene(scene_id, scene_type, seed, room, b.objects, light, (float(stand[0]), float(stand[1])), view_yaw)


def _furnish(b: _Builder, scene_type: str, floor_id: int, walls) -> None:
    rng = b.rng
    plan = []
    for name, lo, hi in _FURNITURE[scene_type]:
        plan += [name] * int(rng.integers(lo, hi + 1))
    plan = plan[:15]
    anchors: dict[str, list[SceneObject]] = {}
    for name in plan:
        piece = _build_furniture(name, rng)
        placed = None
        for _attempt in range(40):
            cand = _candidate_pose(b, piece, walls, anchors, rng)
            if cand is None:
                continue
            origin, yaw, wall_index = cand
            parts = _place(piece.parts, origin, yaw)
            rect = _aabb(parts)
            if not _inside(b.room, rect) or not b.free(rect):
                continue
            placed = (parts, origin, yaw, wall_index, rect)
            break
        if placed is None:
            continue
        parts, origin, yaw, wall_index, rect = placed
        obj = b.add(name, parts, yaw, floor_id, 1)
        b.footprints.append(rect)
        anchors.setdefault(name, []).append(obj)
        if wall_index is not None:
            s0, s1 = _wall_span(walls[wall_index], rect)
            b.wall_spans.setdefault(wall_index, []).append((s0, s1, 0.0, piece.size[1]))
        for centre, size, clearance in piece.surfaces:
            c = yaw_matrix(yaw) @ np.asarray(centre, dtype=np.float64) + origin
            b.surfaces.append(Surface(obj.object_id, c, size, yaw, clearance))
    if len([o for o in b.objects if o.structure_class in (2, 3) and o.name not in ("wall", "ceiling")]) < 3:
        # guarantee the minimum of 3 furniture pieces with small free-standing cabinets
        for _ in range(20):
            if len([o for o in b.objects if o.name not in ("floor", "wall", "ceiling")]) >= 3:
                break
            piece = _build_furniture("cabinet", rng)
            cand = _candidate_pose(b, piece, walls, anchors, rng)
            if cand is None:
                continue
            origin, yaw, wall_index = cand
            parts = _place(piece.parts, origin, yaw)
            rect = _aabb(parts)
            if _inside(b.room, rect) and b.free(rect):
                obj = b.add("cabinet", parts, yaw, floor_id, 1)
                b.footprints.append(rect)
                for centre, size, clearance in piece.surfaces:
                    c = yaw_matrix(yaw) @ np.asarray(centre, dtype=np.float64) + origin
                    b.surfaces.append(Surface(obj.object_id, c, size, yaw, clearance))


def _inside(room: Room, rect) -> bool:
    x0, z0, x1, z1 = rect
    xs, zs = np.array([x0, x1, x0, x1, (x0 + x1) / 2]), np.array([z0, z0, z1, z1, (z0 + z1) / 2])
    return bool(room.contains(xs, zs).all())


def _wall_span(wall, rect) -> tuple[float, float]:
    a, e, _n = wall
    along = (e - a) / np.linalg.norm(e - a)
    x0, z0, x1, z1 = rect
    s = [(np.array([x, z]) - a) @ along for x in (x0, x1) for z in (z0, z1)]
    return float(min(s)), float(max(s))


def _candidate_pose(b: _Builder, piece: _Piece, walls, anchors, rng):
    """A pose (origin, yaw, wall index or None) for a furniture piece: against a wall, by a partner, or free."""
    w, _h, d = piece.size
    name = piece.name
    # chairs go to a table or desk (front side), night stands touch the bed's side
    if name == "chair" and (anchors.get("table") or anchors.get("desk")) and rng.random() < 0.8:
        host = _pick(rng, (anchors.get("table") or []) + (anchors.get("desk") or []))
        box = oriented_box(host.parts, host.yaw)
        hw, hd = box["size"][0] / 2, box["size"][2] / 2
        side = int(rng.integers(4))
        offset = [(0, hd + d / 2 + 0.05), (0, -hd - d / 2 - 0.05), (hw + d / 2 + 0.05, 0), (-hw - d / 2 - 0.05, 0)][side]
        local = np.array([offset[0] + _u(rng, -0.2, 0.2) * (side < 2), 0, offset[1] + _u(rng, -0.2, 0.2) * (side >= 2)])
        face_yaw = host.yaw + [np.pi, 0.0, -np.pi / 2, np.pi / 2][side]
        origin = yaw_matrix(host.yaw) @ local + np.array([box["center"][0], 0.0, box["center"][2]])
        return origin, face_yaw + _u(rng, -0.15, 0.15), None
    if name == "night stand" and anchors.get("bed"):
        bed = anchors["bed"][0]
        box = oriented_box(bed.parts, bed.yaw)
        side = 1 if rng.random() < 0.5 else -1
        local = np.array([side * (box["size"][0] / 2 + w / 2), 0, -box["size"][2] / 2 + d / 2 + 0.0])
        origin = yaw_matrix(bed.yaw) @ local + np.array([box["center"][0], 0.0, box["center"][2]])
        return origin, bed.yaw, None  # touching the bed
    free_standing = name in ("table", "coffee table") or (name == "desk" and rng.random() < 0.4) or name == "chair"
    if free_standing:
        x0, z0, x1, z1 = _pick(rng, b.room.rects)
        if x1 - x0 < 1.3 or z1 - z0 < 1.3:  # a narrow arm of an L-shaped room
            return None
        origin = np.array([_u(rng, x0 + 0.6, x1 - 0.6), 0.0, _u(rng, z0 + 0.6, z1 - 0.6)])
        yaw = float(rng.integers(4)) * np.pi / 2 + _u(rng, -0.08, 0.08)
        return origin, yaw, None
    wall_index = int(rng.integers(len(walls)))
    if wall_index == b.behind and rng.random() < 0.85:
        return None  # mostly furnish the walls the camera sees
    a, e, n = walls[wall_index]
    length = float(np.linalg.norm(e - a))
    if length < w + 0.1:
        return None
    along = (e - a) / length
    s = _u(rng, w / 2 + 0.02, length - w / 2 - 0.02)
    p = a + along * s + n * (d / 2 + WALL_GAP)
    yaw = float(np.arctan2(n[0], n[1]))
    return np.array([p[0], 0.0, p[1]]), yaw, wall_index


def _hang_wall_items(b: _Builder, scene_type: str, walls) -> None:
    rng = b.rng
    h = b.room.height
    items = [name for name in _WALL_ITEMS[scene_type] if rng.random() < 0.75]
    for name in items:
        if name == "window":
            w, ht, depth, yc = _u(rng, 0.8, 1.6), _u(rng, 0.8, 1.3), 0.04, _u(rng, 1.35, 1.6)
        elif name == "whiteboard":
            w, ht, depth, yc = _u(rng, 1.2, 2.0), _u(rng, 0.9, 1.2), 0.02, _u(rng, 1.4, 1.6)
        elif name == "mirror":
            w, ht, depth, yc = _u(rng, 0.4, 0.8), _u(rng, 0.6, 1.0), 0.02, _u(rng, 1.3, 1.6)
        elif name == "clock":
            w = ht = _u(rng, 0.25, 0.4)
            depth, yc = 0.04, _u(rng, 1.8, 2.1)
        elif name == "shelves":
            w, ht, depth, yc = _u(rng, 0.6, 1.0), 0.025, _u(rng, 0.2, 0.26), _u(rng, 1.2, 1.6)
        else:
            w, ht, depth, yc = _u(rng, 0.3, 0.9), _u(rng, 0.25, 0.7), 0.02, _u(rng, 1.3, 1.8)
        yc = min(yc, h - ht / 2 - 0.1)
        for _attempt in range(20):
            wi = int(rng.integers(len(walls)))
            a, e, n = walls[wi]
            length = float(np.linalg.norm(e - a))
            if length < w + 0.4:
                continue
            s = _u(rng, w / 2 + 0.2, length - w / 2 - 0.2)
            y0, y1 = yc - ht / 2, yc + ht / 2 + (0.45 if name == "shelves" else 0.0)
            spans = b.wall_spans.get(wi, [])
            if any(s + w / 2 > p0 - 0.05 and s - w / 2 < p1 + 0.05 and y1 > q0 and y0 < q1 for p0, p1, q0, q1 in spans):
                continue
            along = (e - a) / length
            p = a + along * s + n * (depth / 2)
            yaw = float(np.arctan2(n[0], n[1]))
            parts = _place([Box((0, 0, 0), (w, ht, depth))], np.array([p[0], yc, p[1]]), yaw)
            obj = b.add(name, parts, yaw, b.wall_ids[wi], 2)
            b.wall_spans.setdefault(wi, []).append((s - w / 2, s + w / 2, y0, y1))
            if name == "shelves":
                top = yaw_matrix(yaw) @ np.array([0, ht / 2, 0.0]) + np.array([p[0], yc, p[1]])
                b.surfaces.append(Surface(obj.object_id, top, (w - 0.04, depth - 0.04), yaw, 0.4))
            break


def _put_props(b: _Builder) -> None:
    rng = b.rng
    queue = list(b.surfaces)
    placed = 0
    while queue and placed < 60:
        surf = queue.pop(0)
        owner = b.objects[surf.owner - 1]
        if owner.name in ("bed", "sofa"):
            _pillows(b, surf, owner)
            continue
        if owner.name == "chair":
            continue
        options = _PROPS.get(owner.name)
        if not options:
            continue
        area = surf.size[0] * surf.size[1]
        if owner.structure_class == 4:
            count = 1 if rng.random() < 0.55 else 0  # a chain continues now and then
        elif owner.name == "bookshelf":
            count = int(rng.integers(0, 4))
        else:
            count = int(rng.integers(1, 2 + min(5, int(area / 0.25))))
        for _ in range(count):
            name = _pick(rng, options)
            if owner.name == "bookshelf" and name == "book":
                if _book_row(b, surf, owner):
                    placed += 1
                continue
            prop = _try_prop(b, surf, owner, name)
            if prop is not None:
                placed += 1
                queue.extend(prop)


def _local_to_world(surf: Surface, local_xz: np.ndarray, y: float) -> np.ndarray:
    rot = yaw_matrix(surf.yaw)
    return rot @ np.array([local_xz[0], 0.0, local_xz[1]]) + np.array([surf.center[0], y, surf.center[2]])


def _try_prop(b: _Builder, surf: Surface, owner: SceneObject, name: str) -> list[Surface] | None:
    rng = b.rng
    parts, radius, stack = _build_prop(name, rng, surf.clearance)
    height = max(p.top for p in parts)
    if height > surf.clearance:
        return None
    half_w, half_d = surf.size[0] / 2 - radius, surf.size[1] / 2 - radius
    if half_w < 0 or half_d < 0:
        return None
    for _attempt in range(12):
        lx, lz = _u(rng, -half_w, half_w), _u(rng, -half_d, half_d)
        if all(np.hypot(lx - ox, lz - oz) >= radius + orad + 0.01 for ox, oz, orad in surf.occupied):
            break
    else:
        return None
    surf.occupied.append((lx, lz, radius))
    yaw_local = _u(rng, -np.pi, np.pi) if name not in ("television", "monitor", "laptop", "keyboard") else _u(rng, -0.2, 0.2)
    origin = _local_to_world(surf, np.array([lx, lz]), float(surf.center[1]))
    yaw = surf.yaw + yaw_local
    world = _place(parts, origin, yaw)
    obj = b.add(name, world, yaw, owner.object_id, 1)
    if stack is None:
        return []
    (cx, cy, cz), size = stack
    top = yaw_matrix(yaw) @ np.array([cx, cy, cz]) + origin
    new = Surface(obj.object_id, top, size, yaw, surf.clearance - cy)
    return [new]


def _book_row(b: _Builder, surf: Surface, owner: SceneObject) -> bool:
    """Upright books side by side (touching) on a shelf board."""
    rng = b.rng
    n = int(rng.integers(2, 8))
    thick = [_u(rng, 0.02, 0.05) for _ in range(n)]
    width = sum(thick)
    half_w = surf.size[0] / 2
    if width > surf.size[0] - 0.02:
        return False
    start = _u(rng, -half_w, half_w - width)
    mid = start + width / 2
    if any(abs(mid - ox) < width / 2 + orad + 0.01 for ox, _oz, orad in surf.occupied):
        return False
    surf.occupied.append((mid, 0.0, width / 2))
    x = start
    for t in thick:
        bh = _u(rng, 0.15, max(0.151, min(0.3, surf.clearance - 0.01)))
        bd = _u(rng, 0.13, max(0.131, min(0.24, surf.size[1])))
        local = Box((0, bh / 2, 0), (t, bh, bd))
        origin = _local_to_world(surf, np.array([x + t / 2, -surf.size[1] / 2 + bd / 2]), float(surf.center[1]))
        b.add("book", _place([local], origin, surf.yaw), surf.yaw, owner.object_id, 1)
        x += t
    return True


def _pillows(b: _Builder, surf: Surface, owner: SceneObject) -> None:
    rng = b.rng
    count = int(rng.integers(1, 4))
    width = surf.size[0]
    for k in range(count):
        pw, ph, pd = min(_u(rng, 0.45, 0.6), width / count - 0.02), _u(rng, 0.1, 0.15), _u(rng, 0.3, 0.4)
        lx = -width / 2 + (k + 0.5) * width / count
        lz = -surf.size[1] / 2 + pd / 2 + 0.02  # against the headboard / backrest
        origin = _local_to_world(surf, np.array([lx, lz]), float(surf.center[1]))
        yaw = surf.yaw + _u(rng, -0.1, 0.1)
        b.add("pillow", _place([Box((0, ph / 2, 0), (pw, ph, pd))], origin, yaw), yaw, owner.object_id, 1)
    if owner.name == "bed" and rng.random() < 0.6:
        bd = _u(rng, 0.8, 1.2)
        origin = _local_to_world(surf, np.array([0.0, surf.size[1] / 2 - bd / 2]), float(surf.center[1]))
        b.add("blanket", _place([Box((0, 0.015, 0), (surf.size[0], 0.03, bd))], origin, surf.yaw), surf.yaw,
              owner.object_id, 1)
