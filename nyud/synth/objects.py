"""Object shapes of the generator, composed from primitives in each object's local frame.

Local frame: metres, y up, the object stands on ``y = 0`` centred on ``x = z = 0``; furniture's
front faces ``+z`` (wall pieces stand with their back at ``z = -depth / 2``). Boxes and vertical
cylinders are :mod:`nyud.synth.geometry` primitives; curved parts (sphere caps, cones, tori,
ellipsoids, capsules, truncated cones) are open3d meshes from :mod:`nyud.synth.meshes`, so chairs,
lamps, bottles, plants, sofas and beds have the silhouettes and depth profiles of real objects,
and thin parts (chair legs, lamp stems, plant stalks, blinds' slats, handles) occur.

:func:`build_furniture` returns a :class:`Piece` (parts, footprint size, the surfaces other
objects can stand on); :func:`build_prop` returns a :class:`PropShape` (parts, footprint radius,
an optional surface on top for the next link of a support chain).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nyud.synth import meshes as shapes
from nyud.synth.geometry import Box, Cylinder, Primitive


def _u(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(rng.uniform(lo, hi))


@dataclass
class Piece:
    """A furniture piece: parts, footprint ``size`` (width x, height y, depth z) and surfaces
    ``(centre, size (x, z), clearance)`` things can be put on."""

    name: str
    parts: list[Primitive]
    size: tuple[float, float, float]
    surfaces: list[tuple[tuple[float, float, float], tuple[float, float], float]]


@dataclass
class PropShape:
    """A prop: parts, footprint radius, and the surface on its top (``(centre, size)``) or None."""

    parts: list[Primitive]
    radius: float
    stack: tuple[tuple[float, float, float], tuple[float, float]] | None = None


def _legs(w: float, d: float, h: float, t: float = 0.05, inset: float = 0.02) -> list[Primitive]:
    xs, zs = w / 2 - t / 2 - inset, d / 2 - t / 2 - inset
    return [Box((sx * xs, h / 2, sz * zs), (t, h, t)) for sx in (-1, 1) for sz in (-1, 1)]


def _drawers(w: float, h: float, d: float, rows: int, cols: int, bottom: float = 0.06) -> list[Primitive]:
    """Drawer fronts (1.5 cm proud of the body's front) with a round knob each."""
    parts: list[Primitive] = []
    gap = 0.015
    fh = (h - bottom - gap * (rows + 1)) / rows
    fw = (w - gap * (cols + 1)) / cols
    for r in range(rows):
        y = bottom + gap + r * (fh + gap) + fh / 2
        for c in range(cols):
            x = -w / 2 + gap + c * (fw + gap) + fw / 2
            parts.append(Box((x, y, d / 2 + 0.0075), (fw, fh, 0.015)))
            parts.append(shapes.sphere((x, y, d / 2 + 0.015 + 0.012), 0.012))
    return parts


def build_furniture(name: str, rng: np.random.Generator) -> Piece:  # noqa: C901 - one table of shapes
    """The shape of a furniture piece (or large floor object) of class ``name``."""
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
                     shapes.frustum((0, 0, 0), 0.3, 0.08, 0.06)]
            return Piece(name, parts, (2 * r, h, 2 * r), [((0, h, 0), (1.3 * r, 1.3 * r), 1.0)])
        top = Box((0, h - 0.02, 0), (w, 0.04, d))
        if name == "desk":
            ped_w = min(0.42, w * 0.35)
            sides = [Box((-(w / 2 - 0.015), (h - 0.04) / 2, 0), (0.03, h - 0.04, d - 0.02)),
                     Box((w / 2 - ped_w / 2, (h - 0.04) / 2, 0), (ped_w, h - 0.04, d - 0.04))]
            drawers = _shift_all(_drawers(ped_w, h - 0.04, d - 0.04, 3, 1), w / 2 - ped_w / 2, 0, 0)
            parts = [top, *sides, *drawers]
        else:
            parts = [top, *_legs(w, d, h - 0.04)]
            if rng.random() < 0.5:  # a stretcher between the legs
                parts.append(Box((0, 0.15, 0), (w - 0.1, 0.03, 0.03)))
        return Piece(name, parts, (w, h, d + (0.03 if name == "desk" else 0.0)), [((0, h, 0), (w - 0.1, d - 0.1), 1.0)])
    if name == "chair":
        if rng.random() < 0.2:  # an armchair: upholstered seat, back and arms
            w, d, sh = _u(rng, 0.75, 0.95), _u(rng, 0.75, 0.9), _u(rng, 0.4, 0.46)
            parts = [Box((0, sh / 2, 0.04), (w - 0.3, sh, d - 0.08)),
                     Box((0, (sh + 0.45) / 2, -d / 2 + 0.09), (w, sh + 0.45, 0.18))]
            for sx in (-1, 1):
                parts.append(Box((sx * (w / 2 - 0.075), (sh + 0.12) / 2, 0.0), (0.15, sh + 0.12, d)))
            return Piece(name, parts, (w, sh + 0.45, d), [])
        if rng.random() < 0.35:  # an office chair: seat, back, gas lift, five-star base on casters
            sh = _u(rng, 0.45, 0.52)
            w = _u(rng, 0.46, 0.52)
            parts: list[Primitive] = [Box((0, sh - 0.04, 0), (w, 0.08, w)),
                                      Box((0, sh + 0.3, -w / 2 + 0.03), (w * 0.95, 0.5, 0.06)),
                                      Cylinder((0, (sh - 0.08 + 0.08) / 2, 0), 0.025, sh - 0.16)]
            reach = 0.22
            for k in range(5):
                a = 2 * np.pi * k / 5 + 0.3
                sa, ca = float(np.sin(a)), float(np.cos(a))
                parts.append(Box((sa * reach / 2, 0.07, ca * reach / 2), (0.035, 0.03, reach), a))
                parts.append(shapes.sphere((sa * reach, 0.025, ca * reach), 0.025))
            return Piece(name, parts, (0.5, sh + 0.55, 0.5), [])
        w, d, sh = _u(rng, 0.42, 0.5), _u(rng, 0.42, 0.5), _u(rng, 0.43, 0.47)
        seat = Box((0, sh - 0.02, 0), (w, 0.04, d))
        posts = [Box((sx * (w / 2 - 0.02), sh + 0.22, -d / 2 + 0.02), (0.035, 0.44, 0.035)) for sx in (-1, 1)]
        slats = [Box((0, sh + 0.1 + 0.12 * k, -d / 2 + 0.02), (w - 0.05, 0.05, 0.02)) for k in range(3)]
        return Piece(name, [seat, *posts, *slats, *_legs(w, d, sh - 0.04, 0.035)], (w, sh + 0.44, d), [])
    if name == "bed":
        w, d = _u(rng, 1.0, 1.8), _u(rng, 1.95, 2.1)
        fh, mh = _u(rng, 0.25, 0.35), _u(rng, 0.18, 0.25)
        head_h = _u(rng, 0.9, 1.1)
        frame = Box((0, fh / 2, 0.03), (w, fh, d - 0.06))
        mattress = Box((0, fh + mh / 2, 0.05), (w - 0.04, mh, d - 0.14))
        head = Box((0, head_h / 2, -d / 2 + 0.03), (w, head_h, 0.06))
        parts = [frame, mattress, head]
        if rng.random() < 0.5:  # a footboard
            parts.append(Box((0, (fh + 0.25) / 2, d / 2 - 0.03), (w, fh + 0.25, 0.05)))
        return Piece(name, parts, (w, head_h, d), [((0, fh + mh, 0.05), (w - 0.1, d - 0.24), 0.6)])
    if name == "sofa":
        w, d, sh = _u(rng, 1.5, 2.2), _u(rng, 0.8, 0.95), _u(rng, 0.4, 0.46)
        arm = 0.18
        base = Box((0, sh / 2, 0.05), (w - 2 * arm, sh, d - 0.1))
        back = Box((0, (sh + 0.42) / 2 + 0.02, -d / 2 + 0.1), (w, sh + 0.42 + 0.04, 0.2))
        arm_h = sh + 0.18
        arms = []
        for sx in (-1, 1):  # rounded arms: a box under a capsule along the depth
            arms.append(Box((sx * (w / 2 - arm / 2), (arm_h - 0.06) / 2, 0.0), (arm, arm_h - 0.06, d)))
            arms.extend(shapes.capsule((sx * (w / 2 - arm / 2), arm_h - 0.09, 0.0), arm / 2, d - arm, axis="z"))
        seat_d = d - 0.2
        return Piece(name, [base, back, *arms], (w, sh + 0.46, d),
                     [((0, sh, 0.1), (w - 2 * arm - 0.06, seat_d - 0.08), 0.5)])
    if name in ("cabinet", "dresser", "night stand"):
        if name == "dresser":
            w, h, d = _u(rng, 1.0, 1.5), _u(rng, 0.75, 1.0), _u(rng, 0.45, 0.55)
            rows, cols = int(rng.integers(3, 5)), 2
        elif name == "night stand":
            w, h, d = _u(rng, 0.4, 0.55), _u(rng, 0.5, 0.65), _u(rng, 0.35, 0.45)
            rows, cols = int(rng.integers(1, 3)), 1
        else:
            w, h, d = _u(rng, 0.5, 1.2), _u(rng, 0.6, 1.0), _u(rng, 0.4, 0.6)
            rows, cols = int(rng.integers(1, 4)), int(rng.integers(1, 3))
        body = Box((0, h / 2, -0.015), (w, h, d - 0.03))
        return Piece(name, [body, *_shift_all(_drawers(w, h, d - 0.03, rows, cols), 0, 0, -0.015)], (w, h, d),
                     [((0, h, -0.015), (w - 0.06, d - 0.09), 1.0)])
    if name == "counter":
        w, h, d = _u(rng, 1.4, 3.0), _u(rng, 0.88, 0.94), _u(rng, 0.58, 0.65)
        body = Box((0, (h - 0.04) / 2, -0.03), (w - 0.04, h - 0.04, d - 0.06))
        top = Box((0, h - 0.02, 0), (w, 0.04, d))
        doors = int(max(1, w // 0.5))
        fronts = []
        for k in range(doors):
            x = -w / 2 + 0.02 + (k + 0.5) * (w - 0.04) / doors
            fronts.append(Box((x, (h - 0.12) / 2 + 0.04, d / 2 - 0.03 + 0.0075), ((w - 0.04) / doors - 0.02, h - 0.2, 0.015)))
            fronts.extend(shapes.capsule((x + 0.15 * (w - 0.04) / doors, h - 0.2, d / 2 - 0.01), 0.008, 0.1, axis="y"))
        return Piece(name, [body, top, *fronts], (w, h, d), [((0, h, 0), (w - 0.08, d - 0.1), 0.6)])
    if name in ("bookshelf", "shelves"):
        w, h, d = _u(rng, 0.6, 1.2), _u(rng, 1.5, 2.2), _u(rng, 0.28, 0.38)
        if name == "shelves":
            h = _u(rng, 0.8, 1.4)
        t = 0.02
        n_boards = int(rng.integers(3, 6)) if name == "bookshelf" else int(rng.integers(2, 4))
        parts = [Box((sx * (w / 2 - t / 2), h / 2, 0), (t, h, d)) for sx in (-1, 1)]
        parts.append(Box((0, h / 2, -d / 2 + t / 2), (w - 2 * t, h, t)))  # back panel
        levels = np.linspace(0.05, h - t, n_boards + 1)
        surfaces = []
        for k, y in enumerate(levels):
            parts.append(Box((0, y - t / 2, t / 2), (w - 2 * t, t, d - t)))
            if k < n_boards:
                surfaces.append(((0, y, t / 2), (w - 2 * t - 0.01, d - t - 0.03), levels[k + 1] - y - t - 0.01))
        surfaces.append(((0, levels[-1], t / 2), (w - 2 * t - 0.01, d - t - 0.03), 0.5))  # the top board
        return Piece(name, parts, (w, h, d), surfaces)
    if name == "wardrobe":  # a tall cupboard: body, two or three doors with long handles, a plinth
        w, h, d = _u(rng, 0.8, 1.5), _u(rng, 1.8, 2.15), _u(rng, 0.5, 0.62)
        doors = int(rng.integers(2, 4))
        parts = [Box((0, h / 2, -0.01), (w, h, d - 0.02))]
        for k in range(doors):
            x = -w / 2 + (k + 0.5) * w / doors
            parts.append(Box((x, h / 2 + 0.04, d / 2 - 0.01 + 0.0075), (w / doors - 0.012, h - 0.1, 0.015)))
            hx = x + (0.4 if k % 2 == 0 else -0.4) * w / doors
            parts.extend(shapes.capsule((hx, h * 0.52, d / 2 + 0.02), 0.01, 0.3, axis="y"))
        return Piece(name, parts, (w, h, d + 0.03), [((0, h, -0.01), (w - 0.06, d - 0.08), 0.4)])
    if name == "refridgerator":  # (sic: the NYU V2 vocabulary's spelling)
        w, h, d = _u(rng, 0.6, 0.85), _u(rng, 1.65, 1.85), _u(rng, 0.6, 0.72)
        split = h * _u(rng, 0.3, 0.4)
        body = Box((0, h / 2, -0.02), (w, h, d - 0.04))
        doors = [Box((0, split / 2 + 0.01, d / 2 - 0.02), (w - 0.01, split - 0.02, 0.04)),
                 Box((0, (h + split) / 2, d / 2 - 0.02), (w - 0.01, h - split - 0.01, 0.04))]
        handles = [*shapes.capsule((w / 2 - 0.07, split - 0.2, d / 2 + 0.02), 0.012, 0.25, axis="y"),
                   *shapes.capsule((w / 2 - 0.07, split + 0.25, d / 2 + 0.02), 0.012, 0.35, axis="y")]
        return Piece(name, [body, *doors, *handles], (w, h, d + 0.04), [((0, h, -0.02), (w - 0.06, d - 0.1), 0.3)])
    if name == "stove":
        w, h, d = _u(rng, 0.6, 0.76), _u(rng, 0.88, 0.92), _u(rng, 0.6, 0.65)
        body = Box((0, h / 2, 0), (w, h, d))
        back = Box((0, h + 0.08, -d / 2 + 0.04), (w, 0.16, 0.08))
        burners = [shapes.torus((sx * w / 4, h + 0.012, sz * d / 4.5), 0.07, 0.012) for sx in (-1, 1) for sz in (-1, 1)]
        door = Box((0, h * 0.45, d / 2 + 0.0075), (w - 0.06, h * 0.55, 0.015))
        handle = shapes.capsule((0, h * 0.76, d / 2 + 0.04), 0.012, w - 0.15, axis="x")
        return Piece(name, [body, back, door, *burners, *handle], (w, h + 0.16, d + 0.05), [])
    if name == "toilet":
        r = _u(rng, 0.17, 0.2)
        tank_h = _u(rng, 0.35, 0.42)
        parts = [shapes.frustum((0, 0, 0.08), 0.11, 0.14, 0.3),
                 shapes.frustum((0, 0.3, 0.1), r * 0.9, r, 0.1),
                 shapes.torus((0, 0.41, 0.1), r * 0.8, 0.025),
                 Box((0, 0.41 + tank_h / 2, -0.18), (0.42, tank_h, 0.18))]
        return Piece(name, parts, (0.44, 0.41 + tank_h, 0.7), [((0, 0.41 + tank_h, -0.18), (0.36, 0.14), 0.4)])
    if name == "bathtub":
        w, h, d = _u(rng, 1.5, 1.75), _u(rng, 0.5, 0.6), _u(rng, 0.7, 0.8)
        t = 0.07
        parts = [Box((0, 0.04, 0), (w, 0.08, d)),
                 Box((0, h / 2, -d / 2 + t / 2), (w, h, t)), Box((0, h / 2, d / 2 - t / 2), (w, h, t)),
                 Box((-w / 2 + t / 2, h / 2, 0), (t, h, d - 2 * t)), Box((w / 2 - t / 2, h / 2, 0), (t, h, d - 2 * t))]
        return Piece(name, parts, (w, h, d), [((-w / 2 + t / 2, h, 0), (t - 0.01, d - 2 * t - 0.05), 0.5)])
    if name == "sink":  # a pedestal washbasin
        w, d = _u(rng, 0.45, 0.6), _u(rng, 0.38, 0.46)
        parts = [shapes.frustum((0, 0, 0), 0.1, 0.07, 0.68),
                 Box((0, 0.74, 0), (w, 0.12, d)),
                 *shapes.capsule((0, 0.86, -d / 2 + 0.05), 0.012, 0.12, axis="y"),
                 *shapes.capsule((0, 0.92, -d / 2 + 0.1), 0.01, 0.1, axis="z")]
        return Piece(name, parts, (w, 0.93, d), [((0, 0.8, -d / 2 + 0.05), (w - 0.1, 0.06), 0.3)])
    if name == "lamp":  # a floor lamp: heavy base, long thin stem, conical shade
        h = _u(rng, 1.3, 1.7)
        r = _u(rng, 0.16, 0.22)
        parts = [shapes.frustum((0, 0, 0), 0.14, 0.12, 0.03), Cylinder((0, 0.03 + (h - 0.3) / 2, 0), 0.012, h - 0.3),
                 shapes.frustum((0, h - 0.3, 0), r, r * 0.55, 0.3)]
        return Piece(name, parts, (2 * r, h, 2 * r), [])
    if name == "plant":  # a floor plant: a big pot, a few stalks, irregular foliage
        pr = _u(rng, 0.14, 0.22)
        ph = pr * 1.5
        parts = [shapes.frustum((0, 0, 0), pr * 0.75, pr, ph)]
        top = ph + _u(rng, 0.4, 0.9)
        for _ in range(int(rng.integers(3, 7))):
            a = _u(rng, 0, 2 * np.pi)
            rr = _u(rng, 0.05, pr * 1.2)
            y = _u(rng, ph + 0.2, top)
            x, z = float(np.cos(a) * rr), float(np.sin(a) * rr)
            parts.append(Cylinder((x * 0.4, (ph + y) / 2, z * 0.4), 0.008, y - ph))
            s = _u(rng, 0.1, 0.2)
            parts.append(shapes.ellipsoid((x, y, z), (s, s * 0.7, s)))
        return Piece(name, parts, (2 * pr * 1.8, top + 0.15, 2 * pr * 1.8), [])
    if name == "garbage bin":
        r, h = _u(rng, 0.13, 0.2), _u(rng, 0.3, 0.55)
        return Piece(name, [shapes.frustum((0, 0, 0), r * 0.8, r, h)], (2 * r, h, 2 * r), [])
    raise ValueError(f"no furniture builder for {name!r}")


def _shift(part: Primitive, dx: float, dy: float, dz: float) -> Primitive:
    from nyud.synth.geometry import Mesh

    if isinstance(part, Box):
        return Box((part.center[0] + dx, part.center[1] + dy, part.center[2] + dz), part.size, part.yaw)
    if isinstance(part, Cylinder):
        return Cylinder((part.center[0] + dx, part.center[1] + dy, part.center[2] + dz), part.radius, part.height)
    if isinstance(part, Mesh):
        return part.moved(np.eye(3), (dx, dy, dz))
    raise TypeError(type(part).__name__)


def _shift_all(parts: list[Primitive], dx: float, dy: float, dz: float) -> list[Primitive]:
    return [_shift(p, dx, dy, dz) for p in parts]


def build_prop(name: str, rng: np.random.Generator, clearance: float) -> PropShape:  # noqa: C901
    """The shape of a prop of class ``name`` that must fit under ``clearance`` (m)."""
    def box(w, h, d, stack=True):
        return PropShape([Box((0, h / 2, 0), (w, h, d))], 0.5 * float(np.hypot(w, d)),
                         ((0, h, 0), (w - 0.04, d - 0.04)) if stack and w > 0.1 and d > 0.1 else None)

    if name == "book":
        return box(_u(rng, 0.14, 0.24), _u(rng, 0.02, 0.05), _u(rng, 0.2, 0.3))
    if name == "books":  # a stack of books lying flat, each slightly turned
        n = int(rng.integers(2, 6))
        parts, y = [], 0.0
        w0, d0 = _u(rng, 0.15, 0.24), _u(rng, 0.2, 0.3)
        for _ in range(n):
            t = _u(rng, 0.015, 0.05)
            w, d = w0 * _u(rng, 0.8, 1.0), d0 * _u(rng, 0.8, 1.0)
            parts.append(Box((_u(rng, -0.01, 0.01), y + t / 2, _u(rng, -0.01, 0.01)), (w, t, d), _u(rng, -0.15, 0.15)))
            y += t
        return PropShape(parts, 0.5 * float(np.hypot(w0, d0)) + 0.02, ((0, y, 0), (w0 * 0.6, d0 * 0.6)))
    if name in ("magazine", "papers", "paper"):
        return box(_u(rng, 0.2, 0.3), _u(rng, 0.003, 0.012), _u(rng, 0.28, 0.32), stack=False)
    if name == "box":
        s = _u(rng, 0.15, min(0.6, max(0.16, clearance - 0.02)))
        return box(s * _u(rng, 0.8, 1.4), s, s * _u(rng, 0.8, 1.3))
    if name == "tissue box":
        return box(0.24, 0.09, 0.12, stack=False)
    if name == "remote control":
        return box(0.05, 0.02, 0.17, stack=False)
    if name == "keyboard":
        return box(0.44, 0.03, 0.14, stack=False)
    if name == "mouse":
        return PropShape([shapes.ellipsoid((0, 0.018, 0), (0.03, 0.018, 0.055))], 0.06)
    if name == "microwave":
        # placed facing the room (yaw within 0.25 rad), so its footprint radius is about its half depth
        return PropShape([Box((0, 0.135, 0), (0.45, 0.27, 0.32)), Box((0.1, 0.135, 0.1675), (0.2, 0.2, 0.015))], 0.2,
                         ((0, 0.27, 0), (0.35, 0.22)))
    if name in ("television", "monitor"):
        w = _u(rng, 0.6, 1.0) if name == "television" else _u(rng, 0.45, 0.6)
        sh = w * 0.6
        stand = shapes.frustum((0, 0, 0), w * 0.15, w * 0.12, 0.02)
        neck = Box((0, 0.07, -0.03), (0.05, 0.1, 0.03))
        screen = Box((0, 0.1 + sh / 2, -0.03), (w, sh, 0.05))
        return PropShape([stand, neck, screen], 0.5 * float(np.hypot(w, 0.2)))
    if name == "coffee machine":  # a base with the drip tray, a tower at the back, the head over the tray
        w = _u(rng, 0.2, 0.28)
        return PropShape([Box((0, 0.025, 0.02), (w, 0.05, 0.3)), Box((0, 0.2, -0.09), (w, 0.4, 0.12)),
                          Box((0, 0.36, 0.04), (w, 0.08, 0.22)), Cylinder((0, 0.11, 0.06), 0.045, 0.12)],
                         0.18)  # placed facing the room, as a microwave
    if name == "toaster":
        w, h, d = _u(rng, 0.26, 0.34), _u(rng, 0.17, 0.21), _u(rng, 0.15, 0.2)
        return PropShape([Box((0, h / 2, 0), (w, h, d)), Box((w / 2 + 0.01, h * 0.6, 0), (0.02, 0.03, 0.03))],
                         0.5 * float(np.hypot(w + 0.04, d)))
    if name == "dish rack":  # a tray with plates standing in a row and a cup holder
        w, d = _u(rng, 0.4, 0.5), _u(rng, 0.3, 0.36)
        parts = [Box((0, 0.02, 0), (w, 0.04, d))]
        for k in range(int(rng.integers(3, 8))):
            r = _u(rng, 0.1, 0.13)
            parts.append(Box((-w / 2 + 0.05 + k * 0.045, 0.04 + r, 0), (0.012, 2 * r, 2 * r)))
        parts.append(shapes.frustum((w / 2 - 0.07, 0.04, 0), 0.05, 0.06, 0.12))
        # placed square to the counter's edge (yaw within 0.25 rad, like a microwave): about its half depth
        return PropShape(parts, d / 2 + 0.02)
    if name == "paper towel holder":  # a roll on a stand
        return PropShape([Cylinder((0, 0.005, 0), 0.08, 0.01), Cylinder((0, 0.01 + 0.14, 0), 0.06, 0.28)], 0.08)
    if name == "laptop":
        return PropShape([Box((0, 0.01, 0), (0.33, 0.02, 0.23)), Box((0, 0.02 + 0.11, -0.11), (0.33, 0.22, 0.01))], 0.2)
    if name == "lamp":  # a table lamp: round base, thin stem, conical shade
        stem_h = _u(rng, 0.25, 0.45)
        r = _u(rng, 0.12, 0.2)
        parts = [shapes.frustum((0, 0, 0), 0.08, 0.06, 0.03), Cylinder((0, 0.03 + stem_h / 2, 0), 0.01, stem_h),
                 shapes.frustum((0, 0.03 + stem_h - 0.04, 0), r, r * 0.6, 0.18)]
        return PropShape(parts, r + 0.01)
    if name == "plant":  # a pot with a few leaf clumps on thin stalks
        pr = _u(rng, 0.07, 0.12)
        ph = pr * 1.4
        parts: list[Primitive] = [shapes.frustum((0, 0, 0), pr * 0.75, pr, ph)]
        for _ in range(int(rng.integers(2, 5))):
            a, rr = _u(rng, 0, 2 * np.pi), _u(rng, 0, pr)
            top = ph + _u(rng, 0.1, 0.3)
            x, z = np.cos(a) * rr, np.sin(a) * rr
            parts.append(Cylinder((x * 0.5, (ph + top) / 2, z * 0.5), 0.005, top - ph))
            s = _u(rng, 0.07, 0.12)
            parts.append(shapes.ellipsoid((x, top, z), (s, s * 0.6, s)))
        return PropShape(parts, pr + 0.13)
    if name == "bottle":
        h, r = _u(rng, 0.18, 0.3), _u(rng, 0.03, 0.045)
        parts = [Cylinder((0, h * 0.35, 0), r, h * 0.7), shapes.cone((0, h * 0.7, 0), r, h * 0.2),
                 Cylinder((0, h * 0.95, 0), r * 0.35, h * 0.15)]
        return PropShape(parts, r)
    if name == "cup":  # a mug: truncated cone with a torus handle
        r, h = _u(rng, 0.035, 0.045), _u(rng, 0.08, 0.1)
        return PropShape([shapes.frustum((0, 0, 0), r * 0.85, r, h),
                          shapes.torus((r + 0.018, h / 2, 0), 0.025, 0.006, vertical=True)], r + 0.04)
    if name == "bowl":
        r, h = _u(rng, 0.07, 0.12), _u(rng, 0.05, 0.08)
        return PropShape([shapes.frustum((0, 0, 0), r * 0.5, r, h)], r)
    if name == "vase":
        r, h = _u(rng, 0.05, 0.08), _u(rng, 0.15, min(0.35, max(0.16, clearance - 0.02)))
        return PropShape([shapes.ellipsoid((0, h * 0.35, 0), (r, h * 0.35, r)), Cylinder((0, h * 0.8, 0), r * 0.45, h * 0.4)], r)
    if name == "clock":
        r = _u(rng, 0.06, 0.1)
        return PropShape([Box((0, r, 0), (2 * r, 2 * r, 0.05))], r + 0.03)
    if name == "bag":  # a soft bag: a squashed ellipsoid body with a torus handle
        w, h, d = _u(rng, 0.35, 0.6), _u(rng, 0.3, 0.5), _u(rng, 0.18, 0.3)
        return PropShape([shapes.ellipsoid((0, h / 2, 0), (w / 2, h / 2, d / 2)),
                          shapes.torus((0, h, 0), w * 0.22, 0.012, vertical=True)], 0.5 * float(np.hypot(w, d)))
    if name == "laundry basket":  # a tall open hamper
        r, h = _u(rng, 0.2, 0.28), _u(rng, 0.4, 0.6)
        return PropShape([shapes.frustum((0, 0, 0), r * 0.85, r, h)], r)
    if name == "suitcase":  # standing on its end, a handle on top
        w, h, d = _u(rng, 0.4, 0.5), _u(rng, 0.55, 0.75), _u(rng, 0.2, 0.28)
        return PropShape([Box((0, h / 2, 0), (w, h, d)), Box((0, h + 0.015, 0), (0.15, 0.03, 0.03))],
                         0.5 * float(np.hypot(w, d)))
    if name == "backpack":  # the body and a front pocket
        w, h, d = _u(rng, 0.3, 0.38), _u(rng, 0.4, 0.5), _u(rng, 0.16, 0.22)
        return PropShape([shapes.ellipsoid((0, h / 2, 0), (w / 2, h / 2, d / 2)),
                          shapes.ellipsoid((0, h * 0.3, d / 2 - 0.02), (w * 0.35, h * 0.18, 0.05))],
                         0.5 * float(np.hypot(w, d + 0.06)))
    if name == "shoe":  # a pair of shoes
        parts = []
        for sx in (-1, 1):
            parts.append(shapes.ellipsoid((sx * 0.06, 0.045, 0), (0.045, 0.045, 0.13)))
        return PropShape(parts, 0.16)
    if name == "clothes":  # a heap of clothes: a few flattened, overlapping ellipsoids
        parts = []
        for _ in range(int(rng.integers(2, 5))):
            rx, rz, ry = _u(rng, 0.18, 0.38), _u(rng, 0.18, 0.38), _u(rng, 0.04, 0.1)
            parts.append(shapes.ellipsoid((_u(rng, -0.1, 0.1), ry, _u(rng, -0.1, 0.1)), (rx, ry, rz)))
        return PropShape(parts, 0.5)
    if name == "towel":
        return box(_u(rng, 0.25, 0.35), _u(rng, 0.05, 0.1), _u(rng, 0.2, 0.3), stack=False)
    if name == "toilet paper":
        return PropShape([Cylinder((0, 0.05, 0), 0.055, 0.1)], 0.06)
    if name == "bottle of soap":
        return PropShape([Cylinder((0, 0.06, 0), 0.03, 0.12), Cylinder((0, 0.135, 0), 0.006, 0.03)], 0.035)
    if name == "toy":
        return PropShape([shapes.sphere((0, 0.06, 0), 0.06), shapes.sphere((0, 0.15, 0), 0.04)], 0.07)
    if name == "basket":
        r, h = _u(rng, 0.15, 0.25), _u(rng, 0.15, 0.35)
        return PropShape([shapes.frustum((0, 0, 0), r * 0.8, r, h)], r)
    cylinders = {"plate": (0.1, 0.13, 0.015, 0.02), "jar": (0.04, 0.06, 0.1, 0.15), "pot": (0.09, 0.12, 0.1, 0.14),
                 "candle": (0.025, 0.035, 0.08, 0.2), "speaker": (0.05, 0.07, 0.15, 0.25)}
    r0, r1, h0, h1 = cylinders[name]
    r, h = _u(rng, r0, r1), _u(rng, h0, min(h1, max(h0 + 0.001, clearance - 0.01)))
    parts = [Cylinder((0, h / 2, 0), r, h)]
    if name == "pot":
        parts.append(shapes.capsule((r + 0.06, h * 0.8, 0), 0.012, 0.12, axis="x")[0])
    return PropShape(parts, r + (0.13 if name == "pot" else 0.0), ((0, h, 0), (r, r)) if name == "plate" else None)


def book_row(rng: np.random.Generator, width: float, depth: float, clearance: float) -> tuple[list[Primitive], float]:
    """Upright books side by side (touching) along x, backs at ``z = -depth / 2``: parts, row width."""
    n = int(rng.integers(3, 12))
    parts: list[Primitive] = []
    x = 0.0
    for _ in range(n):
        t = _u(rng, 0.015, 0.05)
        if x + t > width:
            break
        bh = _u(rng, 0.15, max(0.151, min(0.3, clearance - 0.01)))
        bd = _u(rng, 0.13, max(0.131, min(0.24, depth)))
        parts.append(Box((x + t / 2, bh / 2, -depth / 2 + bd / 2), (t, bh, bd)))
        x += t
    return parts, x
