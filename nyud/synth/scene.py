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

from nyud.synth import meshes as shapes
from nyud.synth.geometry import Box, Cylinder, Mesh, Primitive, Quad, oriented_box, yaw_matrix
from nyud.synth.objects import Piece, book_row, build_furniture, build_prop
from nyud.synth.scenetypes import TEMPLATE_OF, template
from nyud.synth.vocabulary import STRUCTURE_CLASS

#: gap left between furniture backs and the wall they stand against (m)
WALL_GAP = 0.01
#: props on a furniture top: at least ``[0]``, plus up to one per ``[1]`` m^2 of top (at most ``[2]`` more)
PROPS_PER_SURFACE = (3, 0.05, 12)
#: scale of the templates' floor clutter counts
FLOOR_CLUTTER_SCALE = 1.0
#: scale of the templates' wall cover (experiments)
WALL_COVER_SCALE = 1.0
#: distance (m) from the operator to the piece the view is aimed at
AIM_DISTANCE = (3.2, 5.0)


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


def part_from_dict(data: dict) -> Primitive:
    """The primitive a truth file's part record describes (the inverse of :func:`_part_dict`)."""
    kind = data["type"]
    if kind == "box":
        return Box(tuple(data["center"]), tuple(data["size"]), float(data["yaw"]))
    if kind == "cylinder":
        return Cylinder(tuple(data["center"]), float(data["radius"]), float(data["height"]))
    if kind == "mesh":
        return Mesh(data["kind"], np.asarray(data["vertices"], np.float64), np.asarray(data["triangles"], np.int64))
    return Quad(tuple(tuple(p) for p in data["points"]))


def _part_dict(part: Primitive) -> dict:
    if isinstance(part, Box):
        return {"type": "box", "center": list(part.center), "size": list(part.size), "yaw": part.yaw}
    if isinstance(part, Cylinder):
        return {"type": "cylinder", "center": list(part.center), "radius": part.radius, "height": part.height}
    if isinstance(part, Mesh):
        return {"type": "mesh", "kind": part.kind, "vertices": np.round(part.vertices, 5).tolist(),
                "triangles": np.asarray(part.triangles).tolist()}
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
    #: floor distance (m) from the stand to the near edge of the piece the view is aimed at (the
    #: operator tilts the rig down enough to keep its foot in frame), ``None``: no aimed piece
    subject_distance: float | None = None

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
    if name == "door":
        if rng.random() < 0.6:
            return Material(_colour(rng, _pick(rng, _WOODS), 0.05), _colour(rng, _pick(rng, _WOODS), 0.05),
                            "grain", _u(rng, 0.01, 0.03), specular=0.15)
        return Material(_colour(rng, (0.9, 0.9, 0.88), 0.03), specular=0.1)
    if name == "blinds":
        return Material(_colour(rng, _pick(rng, [(0.9, 0.9, 0.86), (0.8, 0.75, 0.65), (0.6, 0.45, 0.3)]), 0.03))
    if name in ("curtain", "towel", "bag", "shoe", "clothes", "shower curtain", "jacket", "backpack", "suitcase"):
        return Material(_colour(rng, _pick(rng, _FABRICS + _BRIGHT[:5])), _colour(rng, _pick(rng, _FABRICS)),
                        _pick(rng, ["fabric", "stripes"]), 0.04)
    if name in ("refridgerator", "toilet", "bathtub", "sink"):
        steel = name == "refridgerator" and rng.random() < 0.4
        return Material(_colour(rng, (0.7, 0.71, 0.72) if steel else (0.92, 0.92, 0.9), 0.02),
                        specular=0.75 if steel else 0.5)
    if name == "stove":
        return Material(_colour(rng, (0.25, 0.25, 0.26), 0.05), specular=0.5)
    if name in ("range hood", "toaster", "coffee machine"):
        dark = rng.random() < 0.4
        return Material(_colour(rng, (0.15, 0.15, 0.16) if dark else (0.72, 0.73, 0.74), 0.03), specular=0.6)
    if name in ("mouse", "speaker"):
        return Material(_colour(rng, (0.1, 0.1, 0.11), 0.03), specular=0.3, dark=rng.random() < 0.5)
    if name in ("garbage bin", "toy", "toilet paper", "bottle of soap"):
        return Material(_colour(rng, _pick(rng, _BRIGHT)), specular=0.3)
    if name == "books":
        return Material(_colour(rng, _pick(rng, _BRIGHT), 0.15), _colour(rng, _pick(rng, _BRIGHT), 0.15), "stripes",
                        _u(rng, 0.02, 0.05))
    if name in ("sofa", "pillow", "blanket", "bed"):
        pattern = _pick(rng, ["fabric", "stripes", "fabric"])
        return Material(_colour(rng, _pick(rng, _FABRICS)), _colour(rng, _pick(rng, _FABRICS)), pattern, 0.05)
    if name in ("table", "desk", "coffee table", "bookshelf", "shelves", "dresser", "night stand", "chair",
                "cabinet", "wardrobe"):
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


def _place(parts: list[Primitive], origin: np.ndarray, yaw: float) -> list[Primitive]:
    """Move local-frame parts: rotate by ``yaw`` about +y, then translate to ``origin`` (x, y, z)."""
    rot = yaw_matrix(yaw)
    origin = np.asarray(origin, dtype=np.float64)
    out: list[Primitive] = []
    for part in parts:
        if isinstance(part, Box):
            c = rot @ np.asarray(part.center) + origin
            out.append(Box(tuple(float(v) for v in c), part.size, part.yaw + yaw))
        elif isinstance(part, Cylinder):
            c = rot @ np.asarray(part.center) + origin
            out.append(Cylinder(tuple(float(v) for v in c), part.radius, part.height))
        elif isinstance(part, Mesh):
            out.append(part.moved(rot, origin))
        else:
            pts = np.asarray(part.points) @ rot.T + origin
            out.append(Quad(tuple(tuple(float(v) for v in p) for p in pts)))
    return out


# props per support owner (the owner's class name -> prop classes, repeated = likelier)
_PROPS = {
    "table": ["books", "box", "cup", "bowl", "plate", "book", "books", "vase", "bottle", "papers", "candle", "laptop", "box",
              "basket", "plant", "remote control", "cup", "bottle"],
    "coffee table": ["books", "box", "magazine", "cup", "remote control", "vase", "book", "books", "tissue box", "bowl", "plant",
                     "candle", "papers"],
    "desk": ["books", "box", "monitor", "keyboard", "mouse", "laptop", "papers", "book", "books", "cup", "box", "lamp", "bottle",
             "plant", "speaker", "papers", "books"],
    "night stand": ["books", "box", "lamp", "book", "books", "cup", "tissue box", "clock", "bottle", "remote control"],
    "dresser": ["books", "box", "lamp", "box", "vase", "television", "plant", "books", "basket", "bottle", "clock", "box",
                "television"],
    "wardrobe": ["box", "basket", "bag"],
    "cabinet": ["books", "box", "television", "box", "plant", "lamp", "vase", "books", "basket", "speaker", "bottle", "papers"],
    "counter": ["microwave", "pot", "bowl", "bottle", "jar", "plate", "cup", "box", "basket", "bottle of soap",
                "bottle", "jar", "bowl", "coffee machine", "toaster", "dish rack", "paper towel holder", "microwave",
                "dish rack"],
    "bookshelf": ["books", "books", "books", "box", "box", "basket", "vase", "plant", "book", "clock", "toy", "box", "bag"],
    "shelves": ["books", "vase", "candle", "box", "plant", "basket", "bottle", "toy", "box", "box", "basket"],
    "refridgerator": ["box", "basket", "bottle"],
    "toilet": ["toilet paper", "bottle of soap", "tissue box", "towel"],
    "bathtub": ["bottle of soap", "bottle"],
    "sink": ["bottle of soap", "cup"],
    "bed": ["book", "toy", "bag", "clothes", "clothes"],
    "sofa": ["remote control", "book", "magazine", "clothes", "bag", "clothes"],
    "book": ["cup", "book", "remote control"],
    "books": ["cup", "book", "books", "clock", "remote control", "vase"],
    "box": ["box", "book", "books", "basket"],
    "plate": ["cup"],
    "microwave": ["box", "bowl"],
}

#: prop classes too big for shelf boards and small surfaces
_NEEDS_ROOM = {"television", "microwave", "laptop", "monitor", "keyboard", "dish rack", "coffee machine"}

#: props of a bathroom's counter (a vanity), cabinets and shelves
_BATHROOM_PROPS = {
    "counter": ["bottle of soap", "bottle", "cup", "tissue box", "towel", "basket", "bottle", "box", "toilet paper",
                "bottle of soap", "vase", "jar"],
    "cabinet": ["towel", "toilet paper", "bottle", "basket", "box", "bottle of soap", "tissue box"],
    "shelves": ["towel", "toilet paper", "bottle", "basket", "bottle of soap", "jar", "box", "towel"],
}


@dataclass
class _Builder:
    rng: np.random.Generator
    room: Room
    objects: list[SceneObject] = field(default_factory=list)
    counts: dict[str, int] = field(default_factory=dict)
    footprints: list[tuple[float, float, float, float]] = field(default_factory=list)  # x0, z0, x1, z1
    keep_free: list[tuple[float, float, float, float]] = field(default_factory=list)  # the operator's spots
    wall_spans: dict[int, list[tuple[float, float, float, float]]] = field(default_factory=dict)  # s0,s1,y0,y1
    surfaces: list[Surface] = field(default_factory=list)
    wall_ids: list[int] = field(default_factory=list)
    behind: int | None = None  # the wall behind the operator
    windowed: set[int] = field(default_factory=set)  # walls with a window
    facing: int | None = None  # the wall the operator's view direction meets
    scene_type: str = ""
    #: floor pieces standing against a wall: (object, wall index, span start, span end along the wall)
    against: list = field(default_factory=list)

    def add(self, name: str, parts: list[Primitive], yaw: float, supporter: int | None,
            support_type: int | None) -> SceneObject:
        self.counts[name] = self.counts.get(name, 0) + 1
        obj = SceneObject(object_id=len(self.objects) + 1, name=name, instance=self.counts[name],
                          structure_class=STRUCTURE_CLASS[name], parts=parts, yaw=float(yaw),
                          supporter=supporter, support_type=support_type, material=_material_for(name, self.rng))
        self.objects.append(obj)
        return obj

    def free(self, rect) -> bool:
        x0, z0, x1, z1 = rect
        return all(x1 <= a0 or x0 >= a1 or z1 <= b0 or z0 >= b1 for a0, b0, a1, b1 in self.footprints + self.keep_free)


def _aabb(parts: list[Primitive]) -> tuple[float, float, float, float]:
    pts = np.concatenate([p.footprint() for p in parts])
    return float(pts[:, 0].min()), float(pts[:, 1].min()), float(pts[:, 0].max()), float(pts[:, 1].max())


def _room(rng: np.random.Generator, size: tuple[float, float]) -> Room:
    lo, hi = size
    w, d, h = _u(rng, lo, hi), _u(rng, lo, hi), _u(rng, 2.4, 3.0)
    w, d = round(w, 3), round(d, 3)
    if rng.random() < 0.3 and min(w, d) >= 3.5:  # L shape: cut the (+x, +z) corner away
        cw, cd = round(w * _u(rng, 0.3, 0.45), 3), round(d * _u(rng, 0.3, 0.45), 3)
        rects = [(0.0, 0.0, w, d - cd), (0.0, d - cd, w - cw, d)]
        outline = [(0.0, 0.0), (w, 0.0), (w, d - cd), (w - cw, d - cd), (w - cw, d), (0.0, d)]
    else:
        rects = [(0.0, 0.0, w, d)]
        outline = [(0.0, 0.0), (w, 0.0), (w, d), (0.0, d)]
    return Room(rects=rects, outline=outline, height=round(h, 3))


def build_scene(scene_id: str, scene_type: str, seed: int) -> Scene:
    """Generate the room of ``scene_type`` for ``seed`` (deterministic).

    ``scene_type`` is an NYU V2 scene type (:data:`nyud.synth.scenetypes.SCENE_TYPE_NAMES`) or
    a furnishing template's name.
    """
    rng = np.random.default_rng(seed)
    plan = template(scene_type)
    room = _room(rng, plan.size)
    b = _Builder(rng, room, scene_type=TEMPLATE_OF.get(scene_type, scene_type))
    h = room.height

    floor = b.add("floor", [Quad(((x0, 0, z0), (x1, 0, z0), (x1, 0, z1), (x0, 0, z1)))
                            for x0, z0, x1, z1 in room.rects], 0.0, None, None)
    walls = room.walls()
    for a, e, _n in walls:
        quad = Quad(((a[0], 0, a[1]), (e[0], 0, e[1]), (e[0], h, e[1]), (a[0], h, a[1])))
        b.wall_ids.append(b.add("wall", [quad], 0.0, floor.object_id, 1).object_id)
    b.add("ceiling", [Quad(((x0, h, z0), (x1, h, z0), (x1, h, z1), (x0, h, z1))) for x0, z0, x1, z1 in room.rects],
          0.0, b.wall_ids[0], 2)

    stand, view_yaw = _operator_stand(b, walls)
    # doors and windows first (as built), then furniture (not tall in front of a window), the rest
    wall_items = [name for name, p in plan.wall if rng.random() < p]
    _hang_wall_items(b, [n for n in wall_items if n in ("door", "window")], walls)
    _furnish(b, plan, floor.object_id, walls)
    stand, view_yaw, subject = _aim_view(b, stand, view_yaw, plan)
    b.keep_free.append((stand[0] - 0.45, stand[1] - 0.45, stand[0] + 0.45, stand[1] + 0.45))
    b.facing = _facing_wall(walls, stand, view_yaw)
    _hang_wall_items(b, [n for n in wall_items if n not in ("door", "window")], walls)
    _put_props(b)
    _floor_clutter(b, plan, floor.object_id, walls)
    # the built-in fixtures and the extra wall clutter come from a stream of their own, so that
    # adding them leaves the rest of the room (layout, viewpoint, props) as it was drawn
    main, b.rng = b.rng, np.random.default_rng([seed, 7])
    _fixtures(b, walls)
    _hang_wall_items(b, [name for name, p in plan.wall_clutter if b.rng.random() < p], walls)
    b.rng = main
    light = Light(position=(float(np.mean([p[0] for p in room.outline])), h - 0.05,
                            float(np.mean([p[1] for p in room.outline]))),
                  colour=_colour(rng, (1.0, 0.93, 0.82), 0.04), intensity=_u(rng, 0.5, 1.1), ambient=_u(rng, 0.06, 0.14))
    return Scene(scene_id, scene_type, seed, room, b.objects, light, (float(stand[0]), float(stand[1])), view_yaw,
                 subject)


def _operator_stand(b: _Builder, walls) -> tuple[np.ndarray, float]:
    """Where the operator stands and looks (thesis ch. 3: rooms "scanned from several locations
    including its corners and center"): in a corner looking along the diagonal, in the centre
    looking at a wall, or in front of a wall looking across the room (1/3 each)."""
    rng, room = b.rng, b.room

    def reach(point, direction) -> float:  # free distance across the room
        steps = np.arange(0.1, 10.0, 0.05)
        inside = room.contains(point[0] + steps * direction[0], point[1] + steps * direction[1])
        return float(steps[np.argmin(inside)] if not inside.all() else steps[-1])

    reaches = np.array([reach((a + e) / 2, n) for a, e, n in walls])
    best = np.flatnonzero(reaches >= reaches.max() - 0.3)
    b.behind = int(best[int(rng.integers(len(best)))])
    a, e, n = walls[b.behind]
    along = (e - a) / np.linalg.norm(e - a)
    mode = int(rng.choice(3, p=[0.5, 0.2, 0.3]))
    if mode == 0:  # a corner of the wall behind, looking diagonally across the room
        end = 0.0 if rng.random() < 0.5 else 1.0
        corner = a + along * (end * np.linalg.norm(e - a))
        inward = along * (1.0 if end == 0.0 else -1.0)
        stand = corner + inward * _u(rng, 0.6, 0.9) + n * _u(rng, 0.6, 0.9)
        look = n + inward * _u(rng, 0.6, 1.0)
    elif mode == 1:  # near the centre, looking at a wall across the room
        stand = (a + e) / 2 + n * min(reaches[b.behind] * _u(rng, 0.35, 0.5), 2.5)
        look = n
    else:  # in front of the wall, looking across
        stand = a + along * _u(rng, 0.35, 0.65) * np.linalg.norm(e - a) + n * _u(rng, 0.8, 1.1)
        look = n
    if not room.contains(*stand):
        stand = (a + e) / 2 + n * 0.9
        look = n
    look = look / np.linalg.norm(look)
    view_yaw = float(np.arctan2(look[0], look[1]))  # camera forward (x, z) = (sin yaw, cos yaw)
    # keep the operator's spot free (the hand-held path stays within ~0.25 m of it)
    b.keep_free.append((stand[0] - 0.55, stand[1] - 0.55, stand[0] + 0.55, stand[1] + 0.55))
    return stand, view_yaw


def _furnish(b: _Builder, plan, floor_id: int, walls) -> None:
    rng = b.rng
    names = []
    for name, lo, hi in plan.furniture:
        names += [name] * int(rng.integers(lo, hi + 1))
    names = names[:16]
    anchors: dict[str, list[SceneObject]] = {}
    for name in names:
        piece = build_furniture(name, rng)
        placed = None
        for _attempt in range(40):
            placed = _try_pose(b, piece, walls, anchors, rng)
            if placed is not None:
                break
        if placed is None:
            continue
        _commit_piece(b, name, piece, placed, floor_id, walls, anchors)
    _fill_walls(b, plan, floor_id, walls, anchors)
    if len([o for o in b.objects if o.structure_class in (2, 3) and o.name not in ("wall", "ceiling")]) < 3:
        # guarantee a minimum of 3 furniture pieces with small free-standing cabinets
        for _ in range(20):
            if len([o for o in b.objects if o.structure_class in (2, 3) and o.name not in ("wall", "ceiling")]) >= 3:
                break
            piece = build_furniture("cabinet", rng)
            pose = _try_pose(b, piece, walls, anchors, rng)
            if pose is not None:
                _commit_piece(b, "cabinet", piece, pose, floor_id, walls)


def _fill_walls(b: _Builder, plan, floor_id: int, walls, anchors) -> None:
    """Line the walls the camera faces with furniture (cabinets, dressers, shelves, ...) until a
    share ``plan.wall_cover`` of each wall's length is taken, as in lived-in rooms."""
    rng = b.rng
    for wi, (a, e, _n) in enumerate(walls):
        if wi == b.behind:
            continue
        length = float(np.linalg.norm(e - a))
        target = min(1.0, _u(rng, *plan.wall_cover) * WALL_COVER_SCALE) * length
        # most walls in view get a tall piece (wardrobes, bookshelves: what covers real rooms' walls)
        for _piece in range(int(length // 2.5) + 1 if plan.tall and rng.random() < 0.9 else 0):
            for _attempt in range(8):
                name = _pick(rng, list(plan.tall))
                piece = build_furniture(name, rng)
                pose = _try_pose(b, piece, walls, anchors, rng, wall=wi)
                if pose is None:
                    continue
                _commit_piece(b, name, piece, pose, floor_id, walls, anchors)
                break
        for _attempt in range(20):
            taken = sum(min(p1, length) - max(p0, 0.0) for p0, p1, _q0, _q1 in b.wall_spans.get(wi, []) if _q0 < 0.5)
            if taken >= target or len(b.objects) > 120:
                break
            name = _pick(rng, list(plan.fillers))
            piece = build_furniture(name, rng)
            # scan the wall for a gap the piece fits (in a random order of 5 cm steps); the piece's
            # footprint at another spot is its footprint at the first one, shifted along the wall
            steps = np.arange(piece.size[0] / 2 + 0.02, length - piece.size[0] / 2 - 0.02, 0.05)
            if steps.size == 0:
                continue
            along = (e - a) / length
            ref = float(steps[0])
            ref_pose = _against_wall(b, piece, walls, wi, rng, at=ref, windows=False)
            if ref_pose is None:
                continue
            ref_rect = _aabb(_place(piece.parts, ref_pose[0], ref_pose[1]))
            found = None
            for at in rng.permutation(steps):
                dx, dz = along * (at - ref)
                rect = (ref_rect[0] + dx, ref_rect[1] + dz, ref_rect[2] + dx, ref_rect[3] + dz)
                if _inside(b.room, rect) and b.free(rect) and not _under_window(b, wi, float(at), piece):
                    found = float(at), rect
                    break
            if found is None:
                continue
            at, rect = found
            origin, yaw, wall_index = ref_pose[0] + np.array([along[0], 0.0, along[1]]) * (at - ref), ref_pose[1], wi
            parts = _place(piece.parts, origin, yaw)
            obj = b.add(name, parts, yaw, floor_id, 1)
            b.footprints.append(rect)
            anchors.setdefault(name, []).append(obj)
            s0, s1 = _wall_span(walls[wall_index], rect)
            b.wall_spans.setdefault(wall_index, []).append((s0, s1, 0.0, piece.size[1]))
            b.against.append((obj, wall_index, s0, s1))
            _add_surfaces(b, obj, piece, origin, yaw)


#: the piece a scene type is photographed for (aimed at three times as often)
_MAIN_PIECE = {"bed": 3.0, "sofa": 3.0, "table": 2.0, "desk": 2.0, "counter": 2.0, "bookshelf": 1.5,
               "toilet": 2.0, "bathtub": 1.5}


def _aim_view(b: _Builder, stand: np.ndarray, view_yaw: float, plan=None) -> tuple[np.ndarray, float, float | None]:
    """Turn the operator towards the furniture and step up to it.

    The target is a piece ahead (within 75 degrees of the first view direction) chosen with
    probability proportional to its footprint area times ``_MAIN_PIECE`` (the scene type's main
    piece: beds, sofas, ...); the operator then stands 3.2-5.0 m from it on the line through it
    and the first stand, forwards or back (where 0.4 m around is free and inside the room, else as
    close to that as possible), looking at it give or take 0.15 rad.
    """
    rng = b.rng
    forward = np.array([np.sin(view_yaw), np.cos(view_yaw)])
    cands, weights, radii = [], [], []
    for obj in b.objects:
        if obj.structure_class not in (2, 3) or obj.name in ("wall", "ceiling") or obj.support_type != 1:
            continue
        x0, z0, x1, z1 = _aabb(obj.parts)
        centre = np.array([(x0 + x1) / 2, (z0 + z1) / 2])
        d = centre - stand
        dist = float(np.linalg.norm(d))
        if dist < 0.8 or d @ forward < np.cos(np.radians(75)) * dist:
            continue
        cands.append(centre)
        radii.append(0.5 * min(x1 - x0, z1 - z0))
        weights.append((x1 - x0) * (z1 - z0) * _MAIN_PIECE.get(obj.name, 1.0))
    if not cands:
        return stand, view_yaw, None
    pick = int(rng.choice(len(cands), p=np.asarray(weights) / np.sum(weights)))
    target, reach = cands[pick], radii[pick]
    d = target - stand
    unit = d / np.linalg.norm(d)
    # stand where the target is 3.2-5.0 m away along the line through it and the first stand (back
    # towards the wall behind, or forwards), keeping 0.4 m clear around the operator
    want = _u(rng, *AIM_DISTANCE)
    best, best_gap = stand, abs(float(np.linalg.norm(d)) - want)
    for dist in np.linspace(1.6, 6.0, 23):
        p = target - unit * dist
        rect = (p[0] - 0.4, p[1] - 0.4, p[0] + 0.4, p[1] + 0.4)
        if abs(dist - want) < best_gap and _inside(b.room, rect) and all(
                rect[2] <= a0 or rect[0] >= a1 or rect[3] <= b0 or rect[1] >= b1 for a0, b0, a1, b1 in b.footprints):
            best, best_gap = p, abs(dist - want)
    stand = best
    d = target - stand
    near = max(0.3, float(np.linalg.norm(d)) - reach)
    return stand, float(np.arctan2(d[0], d[1])) + _u(rng, -0.15, 0.15), near


def _add_surfaces(b: _Builder, obj: SceneObject, piece: Piece, origin: np.ndarray, yaw: float) -> None:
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


#: pieces that stand free in the room rather than against a wall
_FREE_STANDING = {"table", "coffee table", "chair"}


def _try_pose(b: _Builder, piece: Piece, walls, anchors, rng, wall: int | None = None):
    """One placement attempt: ``(parts, origin, yaw, wall index, footprint)`` of a candidate pose
    (:func:`_candidate_pose`) whose footprint lies inside the room on free floor, else ``None``."""
    cand = _candidate_pose(b, piece, walls, anchors, rng, wall=wall)
    if cand is None:
        return None
    origin, yaw, wall_index = cand
    parts = _place(piece.parts, origin, yaw)
    rect = _aabb(parts)
    if not _inside(b.room, rect) or not b.free(rect):
        return None
    return parts, origin, yaw, wall_index, rect


def _commit_piece(b: _Builder, name: str, piece: Piece, pose, floor_id: int, walls, anchors=None) -> None:
    """Add a placed piece (a :func:`_try_pose` result) on the floor: its footprint, its span of
    the wall it stands against, its support surfaces, and (``anchors`` given) its name's anchor."""
    parts, origin, yaw, wall_index, rect = pose
    obj = b.add(name, parts, yaw, floor_id, 1)
    b.footprints.append(rect)
    if anchors is not None:
        anchors.setdefault(name, []).append(obj)
    if wall_index is not None:
        s0, s1 = _wall_span(walls[wall_index], rect)
        b.wall_spans.setdefault(wall_index, []).append((s0, s1, 0.0, piece.size[1]))
        b.against.append((obj, wall_index, s0, s1))
    _add_surfaces(b, obj, piece, origin, yaw)


def _candidate_pose(b: _Builder, piece: Piece, walls, anchors, rng, wall: int | None = None):
    """A pose (origin, yaw, wall index or None) for a furniture piece: against a wall (``wall`` if
    given), by a partner, or free."""
    w, _h, d = piece.size
    name = piece.name
    if wall is not None:
        return _against_wall(b, piece, walls, wall, rng)
    # chairs go to a table or desk (front side), night stands touch the bed's side, coffee tables face sofas
    if name == "chair" and (anchors.get("table") or anchors.get("desk")) and rng.random() < 0.85:
        host = _pick(rng, (anchors.get("table") or []) + (anchors.get("desk") or []))
        box = oriented_box(host.parts, host.yaw)
        hw, hd = box["size"][0] / 2, box["size"][2] / 2
        side = int(rng.integers(4)) if host.name == "table" else 0
        offset = [(0, hd + d / 2 - 0.1), (0, -hd - d / 2 + 0.1), (hw + d / 2 - 0.05, 0), (-hw - d / 2 + 0.05, 0)][side]
        local = np.array([offset[0] + _u(rng, -0.3, 0.3) * hw * (side < 2), 0,
                          offset[1] + _u(rng, -0.3, 0.3) * hd * (side >= 2)])
        face_yaw = host.yaw + [np.pi, 0.0, -np.pi / 2, np.pi / 2][side]
        origin = yaw_matrix(host.yaw) @ local + np.array([box["center"][0], 0.0, box["center"][2]])
        return origin, face_yaw + _u(rng, -0.3, 0.3), None
    if name == "night stand" and anchors.get("bed"):
        bed = anchors["bed"][0]
        box = oriented_box(bed.parts, bed.yaw)
        side = 1 if rng.random() < 0.5 else -1
        local = np.array([side * (box["size"][0] / 2 + w / 2), 0, -box["size"][2] / 2 + d / 2 + 0.0])
        origin = yaw_matrix(bed.yaw) @ local + np.array([box["center"][0], 0.0, box["center"][2]])
        return origin, bed.yaw, None  # touching the bed
    if name == "coffee table" and anchors.get("sofa") and rng.random() < 0.8:
        sofa = anchors["sofa"][0]
        box = oriented_box(sofa.parts, sofa.yaw)
        local = np.array([_u(rng, -0.2, 0.2), 0, box["size"][2] / 2 + d / 2 + _u(rng, 0.35, 0.6)])
        origin = yaw_matrix(sofa.yaw) @ local + np.array([box["center"][0], 0.0, box["center"][2]])
        return origin, sofa.yaw + _u(rng, -0.05, 0.05), None
    free_standing = name in _FREE_STANDING or (name == "desk" and rng.random() < 0.4) or \
        (name in ("lamp", "plant", "garbage bin") and rng.random() < 0.3)
    if free_standing:
        x0, z0, x1, z1 = _pick(rng, b.room.rects)
        if x1 - x0 < 1.3 or z1 - z0 < 1.3:  # a narrow arm of an L-shaped room
            return None
        origin = np.array([_u(rng, x0 + 0.6, x1 - 0.6), 0.0, _u(rng, z0 + 0.6, z1 - 0.6)])
        yaw = float(rng.integers(4)) * np.pi / 2 + _u(rng, -0.08, 0.08)
        return origin, yaw, None
    wall_index = int(rng.integers(len(walls)))
    if wall_index == b.behind and rng.random() < 0.7:
        return None  # mostly furnish the walls the camera sees
    return _against_wall(b, piece, walls, wall_index, rng)


def _under_window(b: _Builder, wall_index: int, s: float, piece: Piece) -> bool:
    """Whether a piece at ``s`` along the wall would stand in front of a window taller than its sill."""
    w = piece.size[0]
    return any(q0 >= 0.3 and s + w / 2 > p0 and s - w / 2 < p1 and piece.size[1] > q0
               for p0, p1, q0, _q1 in b.wall_spans.get(wall_index, []))


def _against_wall(b: _Builder, piece: Piece, walls, wall_index: int, rng, at: float | None = None,
                  windows: bool = True):
    w, _h, d = piece.size
    a, e, n = walls[wall_index]
    length = float(np.linalg.norm(e - a))
    if length < w + 0.1:
        return None
    along = (e - a) / length
    # corners and next to other pieces first, as rooms are furnished
    spans = sorted(b.wall_spans.get(wall_index, []))
    choices = [w / 2 + 0.02, length - w / 2 - 0.02] + [p1 + w / 2 + 0.01 for _p0, p1, _q0, _q1 in spans] + \
              [p0 - w / 2 - 0.01 for p0, _p1, _q0, _q1 in spans]
    s = float(_pick(rng, choices)) if rng.random() < 0.6 else _u(rng, w / 2 + 0.02, length - w / 2 - 0.02)
    if piece.name == "bathtub":  # tubs stand in a corner (an alcove), the shower curtain's rod on the side wall
        s = choices[0] if s < length / 2 else choices[1]
    if at is not None:
        s = at
    if not w / 2 <= s <= length - w / 2:
        return None
    # nothing taller than a window's sill stands in front of it
    if windows and _under_window(b, wall_index, s, piece):
        return None
    p = a + along * s + n * (d / 2 + WALL_GAP)
    yaw = float(np.arctan2(n[0], n[1]))
    return np.array([p[0], 0.0, p[1]]), yaw, wall_index


def _wall_item_size(name: str, rng) -> tuple[float, float, float, float]:
    """Width, height, depth (off the wall) and centre height of a wall item."""
    if name == "window":
        return _u(rng, 0.7, 1.5), _u(rng, 0.9, 1.3), 0.04, _u(rng, 1.5, 1.75)
    if name == "door":
        return _u(rng, 0.8, 0.92), _u(rng, 2.0, 2.1), 0.04, 0.0
    if name == "whiteboard":
        return _u(rng, 1.2, 2.2), _u(rng, 0.9, 1.2), 0.02, _u(rng, 1.4, 1.6)
    if name == "mirror":
        return _u(rng, 0.4, 0.9), _u(rng, 0.6, 1.1), 0.02, _u(rng, 1.35, 1.6)
    if name == "clock":
        r = _u(rng, 0.13, 0.2)
        return 2 * r, 2 * r, 0.04, _u(rng, 1.8, 2.1)
    if name == "shelves":
        return _u(rng, 0.6, 1.1), 0.025, _u(rng, 0.2, 0.26), _u(rng, 1.1, 1.6)
    if name == "television":
        w = _u(rng, 0.8, 1.3)
        return w, w * 0.58, 0.06, _u(rng, 1.2, 1.5)
    if name == "cabinet":  # a wall cabinet (kitchens, bathrooms)
        return _u(rng, 0.6, 1.2), _u(rng, 0.6, 0.75), _u(rng, 0.24, 0.27), _u(rng, 1.75, 1.95)
    if name == "jacket":  # a coat on a hook
        return _u(rng, 0.4, 0.55), _u(rng, 0.6, 0.9), _u(rng, 0.08, 0.12), _u(rng, 1.25, 1.45)
    if name == "air conditioner":  # a wall-mounted split unit, high up
        return _u(rng, 0.75, 0.95), _u(rng, 0.26, 0.3), _u(rng, 0.2, 0.24), _u(rng, 2.0, 2.2)
    if name == "cork board":
        return _u(rng, 0.6, 1.2), _u(rng, 0.45, 0.9), 0.02, _u(rng, 1.3, 1.6)
    if name == "calendar":
        return _u(rng, 0.28, 0.4), _u(rng, 0.4, 0.6), 0.01, _u(rng, 1.3, 1.7)
    if name == "towel":
        return _u(rng, 0.35, 0.7), _u(rng, 0.5, 0.9), 0.04, _u(rng, 0.9, 1.3)  # bath towels folded over a rod
    return _u(rng, 0.25, 1.1), _u(rng, 0.2, 0.8), 0.025, _u(rng, 1.2, 1.9)  # picture


def _wall_item_parts(name: str, w: float, ht: float, depth: float, rng) -> list[Primitive]:
    """Local parts (x along the wall, y up from the item's centre, z off the wall from -depth/2)."""
    if name == "clock":  # a round face in a torus rim
        r = w / 2
        return [shapes.ellipsoid((0, 0, -depth / 2 + 0.008), (r * 0.92, r * 0.92, 0.008)),
                shapes.torus((0, 0, -depth / 2 + 0.02), r * 0.92, 0.02, vertical=True)]
    if name == "door":
        knob_y = 1.0 - ht / 2  # 1 m above the floor (the door's centre is at ht / 2)
        return [Box((0, 0, 0), (w, ht, depth)), shapes.sphere((w / 2 - 0.08, knob_y, depth / 2 + 0.03), 0.03)]
    if name == "whiteboard":
        return [Box((0, 0, 0), (w, ht, depth)), Box((0, -ht / 2 - 0.02, -depth / 2 + 0.04), (w * 0.9, 0.02, 0.08))]
    if name == "cabinet":
        parts: list[Primitive] = [Box((0, 0, -0.0075), (w, ht, depth - 0.015))]
        doors = max(1, int(w // 0.4))
        for k in range(doors):
            x = -w / 2 + (k + 0.5) * w / doors
            parts.append(Box((x, 0, depth / 2 - 0.0075), (w / doors - 0.01, ht - 0.02, 0.015)))
            parts.extend(shapes.capsule((x + (0.3 if k % 2 else -0.3) * w / doors, -ht / 2 + 0.1, depth / 2 + 0.012),
                                        0.008, 0.08, axis="y"))
        return parts
    if name == "jacket":  # the body and two sleeves hanging beside it, backs on the wall
        sleeve = 0.15 * w
        return [Box((0, 0, 0), (w - 2 * sleeve, ht, depth)),
                *[Box((sx * (w / 2 - sleeve / 2), -0.05 * ht, -depth / 2 + 0.3 * depth), (sleeve, 0.85 * ht, 0.6 * depth))
                  for sx in (-1, 1)]]
    if name == "air conditioner":  # the casing and the louvre strip along its underside
        return [Box((0, 0.02, 0), (w, ht - 0.04, depth)), Box((0, -ht / 2 + 0.02, -0.02), (w * 0.9, 0.04, depth - 0.04))]
    if name == "picture":  # a frame and the canvas set a little back in it
        return [Box((0, 0, 0), (w, ht, depth))]
    return [Box((0, 0, 0), (w, ht, depth))]


def _hang_wall_items(b: _Builder, items: list[str], walls) -> None:
    rng = b.rng
    h = b.room.height
    # doors and windows first (they need the most room), then the rest
    items = sorted(items, key=lambda n: (n not in ("door", "window"), 0))
    visible = np.array([0.15 if wi == b.behind else 1.0 for wi in range(len(walls))])
    visible /= visible.sum()
    for name in items:
        w, ht, depth, yc = _wall_item_size(name, rng)
        if name == "door":
            yc = ht / 2
        yc = min(yc, h - ht / 2 - 0.05)
        for _attempt in range(25):
            # mostly on the walls in view (the wall behind the operator gets a seventh of the chances);
            # a television mostly on the wall the operator faces (it faces the sofa or bed one looks from)
            wi = int(rng.choice(len(walls), p=visible))
            if name == "television" and b.facing is not None and _attempt < 12 and rng.random() < 0.7:
                wi = b.facing
            a, e, n = walls[wi]
            length = float(np.linalg.norm(e - a))
            margin = 0.35 if name == "window" else 0.15
            if length < w + 2 * margin:
                continue
            s = _u(rng, w / 2 + margin, length - w / 2 - margin)
            extra = {"shelves": 0.45, "window": 0.0}.get(name, 0.0)
            y0, y1 = yc - ht / 2, yc + ht / 2 + extra
            side = 0.3 if name == "window" else 0.05  # curtains beside windows
            if not _free_span(b, wi, s - w / 2 - side, s + w / 2 + side, y0, y1):
                continue
            if name == "door" and not _door_clear(b, walls[wi], s, w):
                continue
            if name == "window" and wi in b.windowed:  # one window a wall, the rest for furniture
                continue
            along = (e - a) / length
            p = a + along * s + n * (depth / 2)
            yaw = float(np.arctan2(n[0], n[1]))
            centre = np.array([p[0], yc, p[1]])
            obj = b.add(name, _place(_wall_item_parts(name, w, ht, depth, rng), centre, yaw), yaw, b.wall_ids[wi], 2)
            b.wall_spans.setdefault(wi, []).append((s - w / 2 - side, s + w / 2 + side, y0, y1))
            if name == "door":
                b.footprints.append(_aabb(_place([Box((0, 1.0, 0.45), (w, 2.0, 0.9))], centre * [1, 0, 1], yaw)))
            if name == "shelves":
                top = yaw_matrix(yaw) @ np.array([0, ht / 2, 0.0]) + centre
                b.surfaces.append(Surface(obj.object_id, top, (w - 0.04, depth - 0.04), yaw, 0.4))
            if name == "window":
                b.windowed.add(wi)
                _dress_window(b, wi, centre, yaw, w, ht, depth)
            break


def _wall_frame(walls, wall_index: int, s: float) -> tuple[np.ndarray, float, float]:
    """The wall point at ``s`` along wall ``wall_index`` (x, 0, z), the yaw of the wall items' local
    frame there (local +z = the wall's inward normal) and the sign of local +x along the wall."""
    a, e, n = walls[wall_index]
    along = (e - a) / np.linalg.norm(e - a)
    yaw = float(np.arctan2(n[0], n[1]))
    p = a + along * s
    sign = float(np.sign(np.array([n[1], -n[0]]) @ along))  # local x = (cos yaw, -sin yaw) = (n_z, -n_x)
    return np.array([p[0], 0.0, p[1]]), yaw, sign


def _free_span(b: _Builder, wall_index: int, s0: float, s1: float, y0: float, y1: float) -> bool:
    """Whether the wall's span ``s0..s1`` along it, ``y0..y1`` up, is clear of everything on it."""
    return not any(s1 > p0 and s0 < p1 and y1 > q0 and y0 < q1 for p0, p1, q0, q1 in b.wall_spans.get(wall_index, []))


def _fixtures(b: _Builder, walls) -> None:
    """What is built in above and around the pieces against the walls (their wall index known):
    upper cabinets above kitchen counters (a run of units 1.40-1.55 m up, as in fitted kitchens),
    a range hood above a stove, and a shower curtain on a rod along a bathtub's front edge when
    the tub stands in a corner (the rod fixed to the side wall)."""
    rng, h = b.rng, b.room.height
    for obj, wi, s0, s1 in list(b.against):
        if obj.name == "counter" and b.scene_type == "kitchen" and rng.random() < 0.85:
            y0 = _u(rng, 1.40, 1.55)
            ht = min(_u(rng, 0.65, 0.85), h - 0.05 - y0)
            depth = _u(rng, 0.25, 0.27)  # as the wall cabinets: handles within 0.3 m of the wall
            x = s0
            while ht > 0.3 and x < s1 - 0.35:
                w = min(_u(rng, 0.6, 1.0), s1 - x)
                if w >= 0.35 and _free_span(b, wi, x, x + w, y0, y0 + ht):
                    origin, yaw, _sign = _wall_frame(walls, wi, x + w / 2)
                    centre = origin + np.array([0.0, y0 + ht / 2, 0.0]) + yaw_matrix(yaw) @ np.array([0, 0, depth / 2])
                    b.add("cabinet", _place(_wall_item_parts("cabinet", w, ht, depth, rng), centre, yaw), yaw,
                          b.wall_ids[wi], 2)
                    b.wall_spans.setdefault(wi, []).append((x, x + w, y0, y0 + ht))
                x += w + 0.005
        elif obj.name == "stove" and rng.random() < 0.8:
            w = s1 - s0
            y0 = _u(rng, 1.55, 1.7)
            top = min(h - 0.02, y0 + 1.2)
            if top - y0 < 0.3 or not _free_span(b, wi, s0, s1, y0, top):
                continue
            origin, yaw, _sign = _wall_frame(walls, wi, (s0 + s1) / 2)
            depth = 0.28  # hoods are 0.3-0.5 m deep; within the 0.3 m of a wall item
            parts = [Box((0.0, y0 + 0.07, depth / 2), (w, 0.14, depth)),  # the hood
                     Box((0.0, (y0 + 0.14 + top) / 2, 0.12), (0.28, top - y0 - 0.14, 0.24))]  # the chimney
            b.add("range hood", _place(parts, origin, yaw), yaw, b.wall_ids[wi], 2)
            b.wall_spans.setdefault(wi, []).append((s0, s1, y0, top))
        elif obj.name == "bathtub":
            _shower_curtain(b, walls, obj, wi, s0, s1)


def _shower_curtain(b: _Builder, walls, tub: SceneObject, wi: int, s0: float, s1: float) -> None:
    """A shower curtain hanging from a rod along the tub's front edge, drawn over 40-100 % of its
    length from the side wall the rod is fixed to (the tub must touch that wall)."""
    rng, h = b.rng, b.room.height
    a, e, n = walls[wi]
    length = float(np.linalg.norm(e - a))
    if s0 < 0.05:
        side, start, direction = (wi - 1) % len(walls), 0.0, 1.0
    elif s1 > length - 0.05:
        side, start, direction = (wi + 1) % len(walls), length, -1.0
    else:
        return
    sa, se, sn = walls[side]
    if abs(float(sn @ ((e - a) / length))) < 0.99:  # the side wall is not across the tub's end
        return
    box = oriented_box(tub.parts, tub.yaw)
    front = WALL_GAP + box["size"][2]  # the tub's front edge, off the back wall
    rim = box["size"][1]
    rod_y = min(h - 0.1, _u(rng, 1.9, 2.05))
    drawn = (s1 - s0) * _u(rng, 0.4, 1.0)
    origin, yaw, sign = _wall_frame(walls, wi, start)
    # local x from the side wall into the room along the tub: sign * direction
    dx = sign * direction
    # the rod's end on the side wall's plane: where the tub's end is (the corner point, 0.00 m)
    parts: list[Primitive] = [Box((dx * (s1 - s0) / 2, rod_y, front), (s1 - s0, 0.02, 0.02))]
    folds = int(max(2, drawn // 0.18))
    fw = drawn / folds
    for k in range(folds):  # the curtain in folds, alternately 2 cm before and behind the rod
        parts.append(Box((dx * (k + 0.5) * fw, (rod_y - 0.03 + rim + 0.05) / 2, front + (0.02 if k % 2 else -0.02)),
                         (fw, rod_y - 0.03 - rim - 0.05, 0.015)))
    b.add("shower curtain", _place(parts, origin, yaw), yaw, b.wall_ids[side], 2)
    b.wall_spans.setdefault(wi, []).append((s0, s1, rim, rod_y))  # nothing hung behind the curtain


def _facing_wall(walls, stand, view_yaw: float) -> int | None:
    """Index of the wall the ray from ``stand`` along ``view_yaw`` meets first (``None``: none)."""
    o = np.asarray(stand, dtype=np.float64)
    f = np.array([np.sin(view_yaw), np.cos(view_yaw)])
    best, best_t = None, np.inf
    for wi, (a, e, _n) in enumerate(walls):
        d = e - a
        m = np.array([[f[0], -d[0]], [f[1], -d[1]]])
        if abs(np.linalg.det(m)) < 1e-9:
            continue
        t, u = np.linalg.solve(m, a - o)
        if t > 0 and 0 <= u <= 1 and t < best_t:
            best, best_t = wi, t
    return best


def _door_clear(b: _Builder, wall, s: float, w: float) -> bool:
    """Whether the floor in front of a door (its swing) is free of furniture."""
    a, e, n = wall
    along = (e - a) / np.linalg.norm(e - a)
    p = a + along * s + n * 0.45
    rect = (p[0] - 0.45, p[1] - 0.45, p[0] + 0.45, p[1] + 0.45)
    return b.free(rect)


def _dress_window(b: _Builder, wall_index: int, centre: np.ndarray, yaw: float, w: float, ht: float,
                  depth: float) -> None:
    """Blinds over the window (slats on two brackets against the wall) and/or curtains beside it."""
    rng = b.rng
    wall_id = b.wall_ids[wall_index]
    r = rng.random()
    if r < 0.35:  # blinds: slats 6 cm in front of the wall over the upper part of the window
        drop = ht * _u(rng, 0.3, 1.0)
        slats = int(drop / 0.05)
        parts: list[Primitive] = [Box((sx * (w / 2 + 0.02), ht / 2 - drop / 2 + 0.02, -depth / 2 + 0.04), (0.02, drop + 0.04, 0.08))
                                  for sx in (-1, 1)]
        parts.append(Box((0, ht / 2 + 0.03, -depth / 2 + 0.04), (w + 0.06, 0.05, 0.08)))  # head rail on the wall
        for k in range(slats):
            parts.append(Box((0, ht / 2 - 0.03 - k * 0.05, -depth / 2 + 0.06), (w, 0.004, 0.03), 0.0))
        b.add("blinds", _place(parts, centre, yaw), yaw, wall_id, 2)
    elif r < 0.9:  # a pair of curtains beside the window, hanging to near the floor
        bottom = max(0.02, centre[1] - ht / 2 - _u(rng, 0.3, 1.4))
        top = centre[1] + ht / 2 + 0.1
        cw = _u(rng, 0.25, 0.3)
        for sx in (-1, 1):
            folds = [Box((sx * (w / 2 + cw / 2 + 0.01), (bottom + top) / 2 - centre[1], -depth / 2 + 0.05), (cw, top - bottom, 0.1))]
            b.add("curtain", _place(folds, centre, yaw), yaw, wall_id, 2)


def _put_props(b: _Builder) -> None:
    rng = b.rng
    queue = list(b.surfaces)
    placed = 0
    while queue and placed < 200:
        surf = queue.pop(0)
        owner = b.objects[surf.owner - 1]
        if owner.name in ("bed", "sofa"):
            _pillows(b, surf, owner)
        options = (_BATHROOM_PROPS if b.scene_type == "bathroom" else {}).get(owner.name) or _PROPS.get(owner.name)
        if not options:
            continue
        area = surf.size[0] * surf.size[1]
        if owner.structure_class == 4:
            count = 1 if rng.random() < 0.8 else 0  # a chain continues mostly
        elif owner.name in ("bookshelf", "shelves"):
            count = int(rng.integers(3, 8))  # boards of lived-in shelves are full
        elif owner.name in ("bed", "sofa"):
            count = int(rng.integers(1, 4))
        else:
            count = int(rng.integers(PROPS_PER_SURFACE[0], PROPS_PER_SURFACE[0] + 2 + min(PROPS_PER_SURFACE[2],
                                                                                         int(area / PROPS_PER_SURFACE[1]))))
        for _ in range(count):
            name = _pick(rng, options)
            if owner.name in ("bookshelf", "shelves") and name == "books":
                if _book_row(b, surf, owner):
                    placed += 1
                continue
            if name in _NEEDS_ROOM and area < 0.2:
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
    shape = build_prop(name, rng, surf.clearance)
    height = max(p.top for p in shape.parts)
    if height > surf.clearance:
        return None
    radius = shape.radius
    half_w, half_d = surf.size[0] / 2 - radius, surf.size[1] / 2 - radius
    if owner.structure_class == 4 and radius <= 0.75 * max(surf.size):
        # on a prop (a cup on a book): the centre over the top face, the rim may overhang
        half_w, half_d = max(half_w, 0.0), max(half_d, 0.0)
    if half_w < 0 or half_d < 0:
        return None
    for _attempt in range(12):
        lx, lz = _u(rng, -half_w, half_w), _u(rng, -half_d, half_d)
        if all(np.hypot(lx - ox, lz - oz) >= radius + orad + 0.005 for ox, oz, orad in surf.occupied):
            break
    else:
        return None
    surf.occupied.append((lx, lz, radius))
    facing = name in ("television", "monitor", "laptop", "keyboard", "speaker", "microwave", "dish rack", "coffee machine")
    yaw_local = _u(rng, -0.25, 0.25) if facing else _u(rng, -np.pi, np.pi)
    origin = _local_to_world(surf, np.array([lx, lz]), float(surf.center[1]))
    yaw = surf.yaw + yaw_local
    world = _place(shape.parts, origin, yaw)
    obj = b.add(name, world, yaw, owner.object_id, 1)
    if shape.stack is None:
        return []
    (cx, cy, cz), size = shape.stack
    top = yaw_matrix(yaw) @ np.array([cx, cy, cz]) + origin
    return [Surface(obj.object_id, top, size, yaw, surf.clearance - cy)]


def _book_row(b: _Builder, surf: Surface, owner: SceneObject) -> bool:
    """A row of upright books touching each other on a shelf board: one "books" object."""
    rng = b.rng
    parts, width = book_row(rng, surf.size[0] - 0.02, surf.size[1], surf.clearance)
    if not parts:
        return False
    half_w = surf.size[0] / 2
    start = _u(rng, -half_w, half_w - width)
    mid = start + width / 2
    if any(abs(mid - ox) < width / 2 + orad + 0.005 for ox, _oz, orad in surf.occupied):
        return False
    surf.occupied.append((mid, 0.0, width / 2))
    origin = _local_to_world(surf, np.array([start, 0.0]), float(surf.center[1]))
    b.add("books", _place(parts, origin, surf.yaw), surf.yaw, owner.object_id, 1)
    return True


def _pillows(b: _Builder, surf: Surface, owner: SceneObject) -> None:
    """Rounded pillows (squashed ellipsoids) against the headboard / backrest, a blanket on beds."""
    rng = b.rng
    count = int(rng.integers(1, 4)) if owner.name == "bed" else int(rng.integers(1, 5))
    width = surf.size[0]
    for k in range(count):
        pw, ph, pd = min(_u(rng, 0.5, 0.72), width / count - 0.02), _u(rng, 0.15, 0.24), _u(rng, 0.3, 0.45)
        lx = -width / 2 + (k + 0.5) * width / count
        lz = -surf.size[1] / 2 + pd / 2 + 0.02  # against the headboard / backrest
        origin = _local_to_world(surf, np.array([lx, lz]), float(surf.center[1]))
        yaw = surf.yaw + _u(rng, -0.15, 0.15)
        shape = [shapes.ellipsoid((0, ph / 2, 0), (pw / 2, ph / 2, pd / 2))]
        b.add("pillow", _place(shape, origin, yaw), yaw, owner.object_id, 1)
        surf.occupied.append((lx, lz, min(pw, pd) / 2))
    if owner.name == "bed" and rng.random() < 0.7:
        bd = _u(rng, 0.8, 1.3)
        origin = _local_to_world(surf, np.array([0.0, surf.size[1] / 2 - bd / 2]), float(surf.center[1]))
        folds = [Box((0, 0.015, 0), (surf.size[0] + 0.08, 0.03, bd))]
        b.add("blanket", _place(folds, origin, surf.yaw), surf.yaw, owner.object_id, 1)
        surf.occupied.append((0.0, surf.size[1] / 2 - bd / 2, 10.0))  # nothing else on the blanket


def _floor_clutter(b: _Builder, plan, floor_id: int, walls) -> None:
    """Bags, boxes (some stacked), baskets, shoes, bins and toys on the floor, by walls and furniture."""
    rng = b.rng
    lo, hi = (int(round(v * FLOOR_CLUTTER_SCALE)) for v in plan.floor_props)
    fronts = [f for f in b.against if f[1] != b.behind and f[0].name not in ("bed", "sofa", "toilet", "bathtub")]
    for _ in range(int(rng.integers(lo, hi + 1))):
        name = _pick(rng, list(plan.floor_kinds))
        if name == "garbage bin":
            piece = build_furniture(name, rng)
            shape_parts, stack, radius = piece.parts, None, piece.size[0] / 2
        else:
            shape = build_prop(name, rng, 1.0 if name != "box" else 0.62)
            shape_parts, stack, radius = shape.parts, shape.stack, shape.radius
        for _attempt in range(15):
            # most floor clutter stands against a wall or in front of the furniture lining it (the
            # strip below and between the furniture), the rest a little out in the room
            r = rng.random()
            if r < 0.4 and fronts:
                obj, wi, s0, s1 = fronts[int(rng.integers(len(fronts)))]
                a, e, n = walls[wi]
                along = (e - a) / float(np.linalg.norm(e - a))
                depth = WALL_GAP + oriented_box(obj.parts, obj.yaw)["size"][2]
                p = a + along * _u(rng, s0 + radius, max(s0 + radius, s1 - radius)) + n * (depth + radius + _u(rng, 0.01, 0.05))
            else:
                wi = int(rng.integers(len(walls)))
                a, e, n = walls[wi]
                length = float(np.linalg.norm(e - a))
                along = (e - a) / length
                off = radius + _u(rng, 0.01, 0.05) if r < 0.75 else _u(rng, 0.2, 0.9)
                p = a + along * _u(rng, 0.3, length - 0.3) + n * off
            yaw = _u(rng, -np.pi, np.pi)
            world = _place(shape_parts, np.array([p[0], 0.0, p[1]]), yaw)
            rect = _aabb(world)
            if not _inside(b.room, rect) or not b.free(rect):
                continue
            obj = b.add(name, world, yaw, floor_id, 1)
            b.footprints.append(rect)
            if name == "box" and stack is not None and rng.random() < 0.7:  # a stack of boxes
                (cx, cy, cz), size = stack
                top = yaw_matrix(yaw) @ np.array([cx, cy, cz]) + np.array([p[0], 0.0, p[1]])
                surf, holder = Surface(obj.object_id, top, size, yaw, 1.0), obj
                for _k in range(int(rng.integers(1, 4))):
                    nxt = _try_prop(b, surf, holder, "box")
                    if not nxt:
                        break
                    surf = nxt[0]
                    holder = b.objects[surf.owner - 1]
            break
