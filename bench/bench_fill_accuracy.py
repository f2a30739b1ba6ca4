"""Accuracy of the depth fills inside the holes, against the true depth (docs/registration-and-filling.md).

Two sets of frames:

``structured``
    Ray-cast box rooms made here (``make_structured_frame``): exact per-pixel truth in the
    registered (RGB) image, RGB edges exactly at the depth edges, and Kinect-like *structured*
    holes - projector shadows left of every occluding edge (projector 7.5 cm to the right of
    the camera), large drop-outs on one dark/glossy object, drop-outs at depth edges, speckle -
    on top of disparity-quantised depth (``351.3 / (1092.5 - raw)``).
``synth``
    The labelled frames of ``nyud synth`` (2 scenes), registered with
    :func:`~nyud.capture.registration.register_depth_to_rgb` and compared with the generator's
    truth. That truth is rendered at the RGB frame's time while the depth frame is a few
    milliseconds apart with the camera moving, so even the *measured* pixels differ from it
    (this benchmark prints their error too): it measures the whole pipeline, not the fill alone.

These are the held-out frames (structured seeds 0-5, synth seed 0): the default-mode parameters
were chosen on other seeds (structured 200-205, synth 1-3; docs/registration-and-filling.md)
and ``tests/test_fill_accuracy.py`` uses a third set (structured 100-102 at 240 x 320).

Per method: RMSE and mean absolute relative error over the hole pixels (inside the valid
region), pooled over frames, and per frame. Baselines: nearest measured pixel and OpenCV ``inpaint`` (Telea, Navier-Stokes;
:func:`nyud.capture.fill.fill_opencv_inpaint`).

Run: ``.venv/bin/python -m pytest -q bench/bench_fill_accuracy.py --benchmark-only -s -p no:cacheprovider``
"""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from nyud.camera import CameraParams
from nyud.capture import fill
from nyud.capture.registration import VALID_REGION

# -- frames with exact truth and structured holes ---------------------------------------------------


def _ray_box(origin, dirs, lo, hi):
    """Entry distance of rays into an axis-aligned box (inf if missed), and the hit axis."""
    origin = origin.reshape(3, -1)
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (lo[:, None] - origin) / dirs
        t2 = (hi[:, None] - origin) / dirs
    tmin = np.minimum(t1, t2)
    tmax = np.maximum(t1, t2)
    t_enter = np.nanmax(tmin, axis=0)
    t_exit = np.nanmin(tmax, axis=0)
    hit = (t_enter <= t_exit) & (t_exit > 1e-6) & (t_enter > 1e-6)
    return np.where(hit, t_enter, np.inf), np.nanargmax(tmin, axis=0)


def _cast(origin, dirs, room, boxes):
    """First hit of rays (3, N): distance, surface id (0..5 room faces, 6+ boxes), normal axis."""
    origin = origin.reshape(3, -1)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_lo = (room[0][:, None] - origin) / dirs
        t_hi = (room[1][:, None] - origin) / dirs
    t_face = np.where(t_lo > 0, t_lo, np.inf), np.where(t_hi > 0, t_hi, np.inf)
    faces = np.concatenate(t_face)  # (6, N): -x, -y, -z, +x, +y, +z walls
    best_t = np.min(faces, axis=0)
    best_id = np.argmin(faces, axis=0)
    best_axis = best_id % 3
    for k, (lo, hi) in enumerate(boxes):
        t, axis = _ray_box(origin, dirs, lo, hi)
        closer = t < best_t
        best_t = np.where(closer, t, best_t)
        best_id = np.where(closer, 6 + k, best_id)
        best_axis = np.where(closer, axis, best_axis)
    return best_t, best_id, best_axis


def make_structured_frame(seed: int, height: int = 480, width: int = 640):
    """One frame: ``rgb`` uint8, measured ``depth`` (NaN holes), ``truth``, ``hole_kind``."""
    rng = np.random.default_rng(seed)
    k = CameraParams.nyu_v2().rgb
    fx, fy = k.fx * width / 640, k.fy * height / 480
    cx, cy = k.cx * width / 640, k.cy * height / 480
    v, u = np.mgrid[0:height, 0:width].astype(np.float64)
    dirs = np.stack([(u - cx) / fx, (v - cy) / fy, np.ones_like(u)]).reshape(3, -1)
    room = (np.array([-rng.uniform(1.8, 2.6), -1.6, -0.5]),
            np.array([rng.uniform(1.8, 2.6), rng.uniform(1.1, 1.4), rng.uniform(4.5, 6.5)]))
    floor = room[1][1]
    boxes = []
    for _ in range(rng.integers(4, 8)):
        size = rng.uniform([0.3, 0.3, 0.3], [1.0, 1.2, 0.8])
        centre = np.array([rng.uniform(room[0][0] + 0.4, room[1][0] - 0.4), floor - size[1] / 2,
                           rng.uniform(1.5, room[1][2] - 0.5)])
        boxes.append((centre - size / 2, centre + size / 2))
    table_top = np.array([rng.uniform(-0.8, 0.3), floor - 0.75, rng.uniform(1.6, 2.6)])
    boxes.append((table_top, table_top + np.array([1.2, 0.05, 0.7])))
    for dx, dz in ((0.05, 0.05), (1.1, 0.05), (0.05, 0.6), (1.1, 0.6)):
        leg = table_top + np.array([dx, 0.05, dz])
        boxes.append((leg, leg + np.array([0.05, 0.7, 0.05])))
    origin = np.zeros(3)
    t, sid, axis = _cast(origin, dirs, room, boxes)
    points = dirs * t
    truth = points[2].reshape(height, width)

    # RGB: per-surface colour, floor tiles, light texture, Lambertian shading
    palette = rng.uniform(40, 230, (6 + len(boxes), 3))
    palette[6 + len(boxes) - 5:] = rng.uniform(60, 110, 3)  # the table is one wood colour
    colour = palette[sid]
    tiles = ((np.floor(points[0] / 0.5) + np.floor(points[2] / 0.5)) % 2 == 0) & (sid == 4)
    colour[tiles] *= 0.7
    normal = np.zeros((3, t.size))
    normal[axis, np.arange(t.size)] = 1.0
    light = np.array([0.3, -0.8, -0.5]) / np.linalg.norm([0.3, -0.8, -0.5])
    shade = 0.55 + 0.45 * np.abs(light @ normal)
    texture = rng.normal(0, 4, (height, width)).ravel()
    rgb = np.clip(colour * shade[:, None] + texture[:, None], 0, 255).reshape(height, width, 3)
    rgb = rgb.astype(np.uint8)

    # measured depth: Kinect disparity quantisation
    raw = np.round(1092.5 - 351.3 / truth)
    depth = (351.3 / (1092.5 - raw)).astype(np.float32)
    kind = np.zeros((height, width), np.uint8)  # 0 measured, 1 shadow, 2 dark object, 3 edge, 4 speckle
    # 1: projector shadow - the hit point cannot see the projector 7.5 cm to the right
    projector = np.array([0.075, 0.0, 0.0])
    to_proj = projector[:, None] - points
    dist = np.linalg.norm(to_proj, axis=0)
    t_occ, _, _ = _cast(points + to_proj / dist * 1e-4, to_proj / dist, room, boxes)
    kind[(t_occ < dist - 2e-3).reshape(height, width)] = 1
    # 2: one dark/glossy object returns almost nothing (blobby drop-outs)
    dark = 6 + int(rng.integers(0, len(boxes) - 5))
    import cv2

    blobs = cv2.GaussianBlur(rng.normal(0, 1, (height, width)), (0, 0), 6)
    kind[((sid == dark).reshape(height, width)) & (blobs > -0.02) & (kind == 0)] = 2
    # 3: flicker at depth edges
    gy, gx = np.gradient(truth)
    edge = np.hypot(gx, gy) > 0.05 * truth
    edge = cv2.dilate(edge.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    kind[edge & (rng.random((height, width)) < 0.5) & (kind == 0)] = 3
    # 4: speckle
    kind[(rng.random((height, width)) < 0.01) & (kind == 0)] = 4
    depth[kind > 0] = np.nan
    return rgb, depth, truth.astype(np.float32), kind


# -- the comparison ----------------------------------------------------------------------------------------
METHODS = {
    "colorization (toolbox)": lambda rgb, d: fill.fill_depth(rgb, d, "colorization", "toolbox").depth,
    "colorization (default)": lambda rgb, d: fill.fill_depth(rgb, d, "colorization", "default").depth,
    "cross-bf (toolbox)": lambda rgb, d: fill.fill_depth(rgb, d, "cross-bf", "toolbox").depth,
    "cross-bf (default)": lambda rgb, d: fill.fill_depth(rgb, d, "cross-bf", "default").depth,
    "nearest (baseline)": lambda rgb, d: fill.fill_nearest(d),
    "inpaint Telea (baseline)": lambda rgb, d: fill.fill_opencv_inpaint(d, method="telea"),
    "inpaint NS (baseline)": lambda rgb, d: fill.fill_opencv_inpaint(d, method="ns"),
}


def evaluate(frames) -> dict:
    """Pooled RMSE / mean abs. rel. error inside the holes of ``(rgb, depth, truth, region)`` frames.

    Holes: pixels without measured depth (NaN) inside ``region`` where the truth is finite;
    every method gets the same input and is scored on the same pixels. Each row also lists the
    per-frame RMSE and abs. rel. (``frames``) to show how much single frames move the pooled
    figures.
    """
    sums = {name: [0, 0.0, 0.0, []] for name in METHODS}
    for rgb, depth, truth, region in frames:
        holes = ~np.isfinite(depth) & np.isfinite(truth) & region
        for name, method in METHODS.items():
            err = (method(rgb, depth) - truth)[holes].astype(np.float64)
            acc = sums[name]
            sq, rel = float(np.sum(err ** 2)), float(np.sum(np.abs(err) / truth[holes]))
            acc[0] += int(holes.sum())
            acc[1] += sq
            acc[2] += rel
            acc[3].append((round(float(np.sqrt(sq / holes.sum())), 3), round(rel / int(holes.sum()), 4)))
    return {name: {"rmse_m": round(float(np.sqrt(s / n)), 4), "abs_rel": round(float(r / n), 6), "pixels": n,
                   "frames": per}
            for name, (n, s, r, per) in sums.items()}


def _print(title, table):
    print(f"\n{title}")
    for name, row in table.items():
        print(f"  {name:26s} RMSE {row['rmse_m']:.4f} m   abs rel {row['abs_rel']:.5f}   ({row['pixels']} px)")
    print("  per frame (RMSE m / abs rel):")
    for name, row in table.items():
        print(f"  {name:26s} " + "  ".join(f"{r:.3f}/{a:.4f}" for r, a in row["frames"]))


def structured_frames(n=6):
    region = np.zeros((480, 640), bool)
    region[VALID_REGION] = True
    for seed in range(n):
        rgb, depth, truth, _ = make_structured_frame(seed)
        yield rgb, depth, truth, region


def synth_frames(folder):
    """Registered labelled frames of a ``nyud synth`` output and their truth (depth-camera Z)."""
    from nyud.capture.registration import register_depth_to_rgb
    from nyud.rawdump import read_depth_pgm, read_rgb_ppm

    region = np.zeros((480, 640), bool)
    region[VALID_REGION] = True
    for meta_path in sorted(folder.glob("truth/*/d-*.json")):
        meta = json.loads(meta_path.read_text())
        scene = folder / "scenes" / meta_path.parent.name
        reg = register_depth_to_rgb(read_depth_pgm(scene / meta["depth_file"]),
                                    read_rgb_ppm(scene / meta["rgb_file"]))
        truth = np.load(meta_path.with_suffix(".npz"))["depth"]
        yield reg.rgb, reg.depth, truth, region


def test_accuracy_structured_holes(benchmark):
    frames = list(structured_frames())
    table = benchmark.pedantic(evaluate, args=(frames,), rounds=1, iterations=1)
    _print("structured holes, exact truth (6 frames 640x480)", table)
    benchmark.extra_info.update(table)


def test_accuracy_synth_frames(benchmark, tmp_path):
    synth = pytest.importorskip("nyud.synth")
    t0 = time.perf_counter()
    synth.generate(tmp_path / "synth", synth.SynthConfig(scenes=2, seed=0, duration=0.2,
                                                         labelled_per_scene=3, calibration_views=0))
    frames = list(synth_frames(tmp_path / "synth"))
    measured = [np.abs(d - t)[np.isfinite(d) & np.isfinite(t) & r] for _, d, t, r in frames]
    measured = np.concatenate(measured)
    table = benchmark.pedantic(evaluate, args=(frames,), rounds=1, iterations=1)
    _print(f"nyud synth labelled frames ({len(frames)}, generated in {time.perf_counter() - t0:.0f} s); "
           f"measured pixels vs truth: RMSE {np.sqrt(np.mean(measured ** 2)):.3f} m, "
           f"median {np.median(measured):.3f} m", table)
    benchmark.extra_info.update(table)
