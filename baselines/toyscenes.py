"""Small hand-made box-world scenes with obvious support, for tests, benchmarks and docs.

A scene is a list of axis-aligned boxes in a room frame (x right, y forward, z up, metres,
floor at z = 0) seen by a pinhole camera at ``camera_height`` pitched down by ``pitch_deg``.
Depth is ray-cast exactly (slab intersection, vectorised over all pixels); labels, instances,
colours and support relations come from the boxes. The default scene is the thesis's obvious
case: a cup on a table on the floor, a picture on a wall, the walls on the floor.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nyud.camera import Intrinsics
from nyud.capture.gravity import accel_sample_for
from nyud.records import (
    Annotation,
    Frame,
    RegionKey,
    SupportRelation,
    SupportType,
)

#: one vocabulary covering every box name used here
VOCABULARY = ("floor", "wall", "table", "cup", "picture", "bed")


@dataclass(frozen=True)
class Box:
    """An axis-aligned box ``lo``..``hi`` (room frame) with a class name and colour."""

    name: str
    lo: tuple[float, float, float]
    hi: tuple[float, float, float]
    colour: tuple[int, int, int]
    #: ``(name index among boxes, type)`` of the box supporting this one, None = hidden floor
    support: tuple[int | None, int] | None = None


def default_boxes() -> list[Box]:
    """Floor, back wall, left wall, table on the floor, cup on the table, picture on the wall."""
    return [
        Box("floor", (-3.0, 0.0, -0.05), (3.0, 6.0, 0.0), (150, 120, 90)),
        Box("wall", (-3.0, 4.0, 0.0), (3.0, 4.1, 3.0), (220, 220, 210), support=(0, 1)),
        Box("wall", (-2.1, 0.0, 0.0), (-2.0, 4.0, 3.0), (200, 205, 215), support=(0, 1)),
        Box("table", (-0.6, 2.2, 0.0), (0.6, 3.0, 0.75), (120, 70, 30), support=(0, 1)),
        Box("cup", (-0.05, 2.5, 0.75), (0.05, 2.6, 0.87), (30, 60, 200), support=(3, 1)),
        Box("picture", (0.8, 3.95, 1.2), (1.6, 4.0, 1.8), (200, 40, 40), support=(1, 2)),
    ]


def toy_intrinsics(width: int = 640, height: int = 480) -> Intrinsics:
    """Kinect-like RGB intrinsics scaled to the image size."""
    s = width / 640.0
    return Intrinsics(fx=518.9 * s, fy=519.5 * s, cx=(width - 1) / 2, cy=(height - 1) / 2,
                      width=width, height=height)


def camera_axes(pitch_deg: float) -> np.ndarray:
    """Rows: the camera's x (right), y (down), z (forward) axes in room coordinates."""
    p = np.radians(pitch_deg)
    forward = np.array([0.0, np.cos(p), -np.sin(p)])
    right = np.array([1.0, 0.0, 0.0])
    down = np.cross(forward, right)
    return np.stack([right, down, forward])


def render(boxes: list[Box], *, width: int = 640, height: int = 480, camera_height: float = 1.3,
           camera_x: float = 0.0, pitch_deg: float = 20.0, noise: float = 0.0, seed: int = 0,
           frame_id: str = "toy_0001/d-0.0-0",
           names: tuple[str, ...] | None = None) -> tuple[Frame, Annotation, Intrinsics]:
    """Ray-cast ``boxes`` into a frame, its annotation and the intrinsics used.

    ``names`` fixes the class vocabulary (default: the boxes' names in order of appearance);
    use :data:`VOCABULARY` to give several scenes one vocabulary. The accelerometer sample is the camera's up direction in the device convention of
    :func:`nyud.baselines.geometry.alignment.gravity_seed`.
    """
    rng = np.random.default_rng(seed)
    intr = toy_intrinsics(width, height)
    axes = camera_axes(pitch_deg)
    u = (np.arange(width) - intr.cx) / intr.fx
    v = (np.arange(height) - intr.cy) / intr.fy
    rays_cam = np.stack(np.broadcast_arrays(u[None, :], v[:, None], np.ones((1, 1))), axis=-1)
    rays = rays_cam @ axes  # room-frame direction of each pixel's ray (z component of cam = 1)
    origin = np.array([camera_x, 0.0, camera_height])
    best_t = np.full((height, width), np.inf)
    owner = np.full((height, width), -1)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / rays
        for k, box in enumerate(boxes):
            t1 = (np.array(box.lo) - origin) * inv
            t2 = (np.array(box.hi) - origin) * inv
            t_near = np.nanmax(np.minimum(t1, t2), axis=-1)
            t_far = np.nanmin(np.maximum(t1, t2), axis=-1)
            hit = (t_far >= t_near) & (t_far > 0) & (t_near > 0) & (t_near < best_t)
            best_t[hit] = t_near[hit]
            owner[hit] = k
    depth = best_t.astype(np.float32)  # camera z of the hit: ray's camera-z component is 1
    depth[~np.isfinite(depth)] = np.nan
    if noise:
        depth = depth + rng.normal(0, noise, depth.shape).astype(np.float32) * depth ** 2
    names = tuple(dict.fromkeys(b.name for b in boxes)) if names is None else tuple(names)
    labels = np.zeros((height, width), np.uint16)
    instances = np.zeros((height, width), np.uint16)
    rgb = np.zeros((height, width, 3), np.uint8)
    keys: list[RegionKey] = []
    seen: dict[str, int] = {}
    for k, box in enumerate(boxes):
        seen[box.name] = seen.get(box.name, 0) + 1
        keys.append(RegionKey(names.index(box.name) + 1, seen[box.name]))
        mask = owner == k
        labels[mask] = keys[-1].label
        instances[mask] = keys[-1].instance
        rgb[mask] = box.colour
    rgb = np.clip(rgb.astype(np.int16) + rng.integers(-12, 13, rgb.shape), 0, 255).astype(np.uint8)
    visible = {k for k in range(len(boxes)) if (owner == k).any()}
    relations = []
    for k, box in enumerate(boxes):
        if k not in visible or box.support is None:
            continue
        sup, kind = box.support
        supporter = keys[sup] if sup is not None and sup in visible else None
        relations.append(SupportRelation(keys[k], supporter, SupportType(kind)))
    down_cam = axes @ np.array([0.0, 0.0, -1.0])  # gravity in camera coordinates
    accel = accel_sample_for(down_cam)
    scene = frame_id.split("/")[0]
    frame = Frame(rgb=rgb, depth=depth, accel=accel, frame_id=frame_id, scene_id=scene, scene_type="toy")
    ann = Annotation(labels=labels, instances=instances, names=names, support=tuple(relations),
                     frame_id=frame_id)
    return frame, ann, intr


def random_scene(rng: np.random.Generator) -> list[Box]:
    """A randomised variant of :func:`default_boxes` (object positions, sizes, extra props)."""
    boxes = default_boxes()[:3]
    tx = rng.uniform(-1.0, 0.6)
    ty = rng.uniform(1.8, 2.8)
    th = rng.uniform(0.45, 0.9)
    tw, td = rng.uniform(0.6, 1.4), rng.uniform(0.5, 0.9)
    table = len(boxes)
    boxes.append(Box("table", (tx, ty, 0.0), (tx + tw, ty + td, th), tuple(int(c) for c in rng.integers(60, 160, 3)),
                     support=(0, 1)))
    for _ in range(int(rng.integers(1, 3))):
        cx = rng.uniform(tx + 0.05, tx + tw - 0.15)
        cy = rng.uniform(ty + 0.05, ty + td - 0.15)
        s = rng.uniform(0.06, 0.15)
        boxes.append(Box("cup", (cx, cy, th), (cx + s, cy + s, th + rng.uniform(0.08, 0.2)),
                         tuple(int(c) for c in rng.integers(0, 255, 3)), support=(table, 1)))
    px = rng.uniform(-1.5, 1.0)
    pz = rng.uniform(1.1, 1.6)
    boxes.append(Box("picture", (px, 3.95, pz), (px + rng.uniform(0.4, 0.9), 4.0, pz + rng.uniform(0.3, 0.6)),
                     tuple(int(c) for c in rng.integers(0, 255, 3)), support=(1, 2)))
    if rng.random() < 0.6:
        bx = rng.uniform(0.9, 1.6)
        boxes.append(Box("bed", (bx, 2.6, 0.0), (bx + 1.0, 3.9, 0.5), (90, 90, 160), support=(0, 1)))
    return boxes
