"""The capture generator: one scene = one raw dump + labelled frames + exact truth.

:func:`generate` builds ``N`` scenes in parallel with dask (one task per scene, plus one for the
calibration sequences) and writes the layout of docs/synthetic-capture.md. Every scene is a pure
function of ``(seed, scene index)``: its random streams come from
``numpy.random.SeedSequence([seed, index])``, so the output is byte-identical for any number of
workers.
"""

from __future__ import annotations

import datetime as _dt
import functools
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from nyud.camera import CameraParams, Intrinsics
from nyud.errors import UserError
from nyud.io import atomic_write_bytes, atomic_write_text
from nyud.parallel import tune_malloc
from nyud.rawdump import RawDumpWriter, parse_filename, read_rgb_ppm
from nyud.records import AccelSample
from nyud.synth import annotate, kernels, rig
from nyud.synth.render import SceneRenderer, shade
from nyud.synth.scene import Scene, build_scene
from nyud.synth.sensor import DepthModel, RgbModel, raw_depth, rgb_image
from nyud.synth.truthio import write_json, write_npz
from nyud.synth.vocabulary import CLASS_NAMES, class_label

#: capture start of scene 0 (Unix seconds; NYU V2 was recorded in 2011)
BASE_EPOCH = 1316653580.0


@dataclass(frozen=True)
class SynthConfig:
    """What to generate.

    Attributes
    ----------
    scenes, seed
        Number of scenes and the master seed.
    duration
        Seconds of capture per scene (about 30 depth and 30 RGB frames per second).
    labelled_per_scene
        At most this many labelled frames per scene (NYU V2: at most 3 per room).
    calibration_views
        Checkerboard views seen by both cameras, plus ``calibration_views // 3`` RGB-only views
        (0 = no calibration sequences).
    nthreads
        Threads open3d may use per task.
    per_type_frames
        Cap each scene's labelled frames further at its type's Table 3.2 frames per scene, rounded
        (bathrooms 2: :func:`labelled_count`). ``False`` (the ``benchmark`` and ``nyu-v2`` presets):
        every scene gets ``labelled_per_scene``, so 464 scenes give 464 x 3 = 1,392 frames, the most
        NYU's "at most 3 per scene" allows and the closest to the real 1,449 (with the cap: 1,306),
        and the benchmark's 150 scenes ask the issue's 450 (:func:`choose_labelled` finds 448
        distinct viewpoints at seed 0, and 1,386 of nyu-v2's 1,392; with the cap: 380).
    blurred_views
        When a fast pan blurs every pair of a capture over 4 px: ``True`` (the ``benchmark`` and
        ``nyu-v2`` presets) labels up to ``labelled_per_scene`` distinct viewpoints among the
        sharper half of the pairs (:func:`choose_labelled`); ``False`` (the demo, whose time budget
        is sized to its 29 frames) tells those pairs apart by position only, which mostly gives one.
    """

    scenes: int = 12
    seed: int = 0
    duration: float = 1.0
    labelled_per_scene: int = 3
    calibration_views: int = 18
    nthreads: int = 1
    per_type_frames: bool = True
    blurred_views: bool = False

    def __post_init__(self) -> None:
        if self.scenes < 0:
            raise UserError("the number of scenes cannot be negative", field="scenes", expected=">= 0",
                            got=self.scenes)
        if not 0.2 <= self.duration <= 120:
            raise UserError("capture duration out of range", field="duration", expected="0.2 .. 120 s",
                            got=self.duration)
        if not 0 <= self.labelled_per_scene <= 3:
            raise UserError("NYU V2 labels at most 3 frames per scene", field="labelled_per_scene",
                            expected="0..3", got=self.labelled_per_scene)


@dataclass(frozen=True)
class SceneSpec:
    index: int
    scene_id: str
    scene_type: str
    seed: int


#: named sizes (``nyud synth --preset``): the demo set, the benchmark set of the docs' tables,
#: and the real dataset's size (thesis Table 3.2: 464 scenes; at most 3 labelled frames each)
PRESETS: dict[str, dict] = {
    "demo": {"scenes": 12, "duration": 1.0, "labelled_per_scene": 3},
    "benchmark": {"scenes": 150, "duration": 1.0, "labelled_per_scene": 3, "per_type_frames": False,
                  "blurred_views": True},
    "nyu-v2": {"scenes": 464, "duration": 1.0, "labelled_per_scene": 3, "per_type_frames": False,
               "blurred_views": True},
}


def preset_config(name: str, **overrides) -> SynthConfig:
    """The :class:`SynthConfig` of a preset, with ``overrides`` (e.g. ``seed``) applied."""
    if name not in PRESETS:
        raise UserError("unknown synth preset", field="preset", expected=sorted(PRESETS), got=name)
    return SynthConfig(**{**PRESETS[name], **{k: v for k, v in overrides.items() if v is not None}})


def scene_specs(config: SynthConfig) -> list[SceneSpec]:
    """Scene ids, types and seeds: the types follow the NYU V2 scene-type frequencies (thesis
    Table 3.2) by :func:`nyud.synth.scenetypes.scene_types_for` (exactly the table for 464 scenes)."""
    from nyud.synth.scenetypes import scene_types_for

    types = scene_types_for(config.scenes, config.seed)
    specs, counts = [], {}
    for i in range(config.scenes):
        stype = types[i]
        counts[stype] = counts.get(stype, 0) + 1
        seed = int(np.random.SeedSequence([config.seed, i]).generate_state(1)[0])
        specs.append(SceneSpec(i, f"{stype}_{counts[stype]:04d}", stype, seed))
    return specs


@functools.lru_cache(maxsize=8)
def _rays(intr: Intrinsics, distorted: bool, supersample: int = 1) -> np.ndarray:
    return rig.pixel_rays(intr, distorted, supersample).astype(np.float32)


def undistort_rgb(rgb: np.ndarray, intr: Intrinsics) -> np.ndarray:
    """The labelled image: exactly the undistorted RGB ``nyud extract`` produces.

    One implementation, :func:`nyud.capture.registration.undistort_rgb` (the toolbox's ``rect``:
    bilinear, same K, white outside), so the LabelMe JPEG is the extracted frame's image.
    """
    from nyud.capture.registration import undistort_rgb as toolbox_undistort_rgb

    return toolbox_undistort_rgb(rgb, intr)


def synced_pairs(names: list[str]) -> dict[str, str]:
    """Depth file -> RGB file, as the toolbox's ``get_synched_frames`` pairs them (section 1).

    Lexicographically sorted names, depth primary, a monotone pointer over the RGB frames that
    advances while the next RGB host time is not farther from the depth host time.
    """
    names = sorted(names)
    depth = [n for n in names if n.startswith("d")]
    rgb = [n for n in names if n.startswith("r")]
    if not rgb:
        return {}
    t_rgb = [parse_filename(n).host_time for n in rgb]
    pairs, j = {}, 0
    for d in depth:
        t = parse_filename(d).host_time
        diff = abs(t - t_rgb[j])
        while j < len(rgb) - 1:
            nxt = abs(t - t_rgb[j + 1])
            if nxt > diff:
                break
            diff, j = nxt, j + 1
        pairs[d] = rgb[j]
    return pairs


class _Capture:
    """The per-scene state shared by the stream writers."""

    def __init__(self, scene: Scene, camera: CameraParams, config: SynthConfig, rng: np.random.Generator):
        self.scene, self.camera = scene, camera
        self.renderer = SceneRenderer(scene, nthreads=config.nthreads)
        self.q, self.c_rgb = rig.rgb_extrinsics(camera)
        self.ir_rays = _rays(camera.depth, True)
        self.rgb_rays = _rays(camera.rgb, True)
        self.path = rig.HandheldPath.random(rng, scene.stand, scene.view_yaw, config.duration,
                                               scene.subject_distance)
        self.exposure_time = float(rng.uniform(0.006, 0.016))
        self.rgb_model = RgbModel(exposure=float(rng.uniform(0.9, 1.5)))

    def depth_pose(self, t: float):
        return self.path.pose(t)

    def rgb_pose(self, t: float):
        r_wd, c_d = self.path.pose(t)
        return r_wd @ self.q.T, c_d + r_wd @ self.c_rgb

    def image_motion(self, t: float) -> tuple[float, float]:
        """Pixel motion of the image centre's scene point during the RGB exposure."""
        r0, c0 = self.rgb_pose(t - self.exposure_time / 2)
        r1, c1 = self.rgb_pose(t + self.exposure_time / 2)
        rm, cm = self.rgb_pose(t)
        point = cm + rm[:, 2] * 2.5  # a point 2.5 m ahead on the optical axis
        k = self.camera.rgb
        def project(r, c):
            p = r.T @ (point - c)
            return np.array([k.fx * p[0] / p[2], k.fy * p[1] / p[2]])
        d = project(r1, c1) - project(r0, c0)
        return float(d[0]), float(d[1])


def generate_scene(spec: SceneSpec, out: str | Path, config: SynthConfig) -> dict:
    """Generate one scene: dump, labelled frames, truth. Returns its ``scenes.json`` entry."""
    tune_malloc()
    # the render kernels, compiled in this worker or loaded from numba's cache, each worker
    # starting with another group (nyud.synth.kernels): a fresh clone's workers then share the
    # compile instead of each compiling everything; a no-op after a process's first scene
    kernels.warm(spec.index)
    out = Path(out)
    camera = CameraParams.nyu_v2()
    scene = build_scene(spec.scene_id, spec.scene_type, spec.seed)
    streams = np.random.SeedSequence([spec.seed, 1]).spawn(4)
    rng_path, rng_time, rng_sensor, rng_notes = (np.random.default_rng(s) for s in streams)
    cap = _Capture(scene, camera, config, rng_path)
    epoch = BASE_EPOCH + spec.index * 3607.0 + float(rng_time.uniform(0, 600))
    events = rig.stream_schedule(rng_time, config.duration, epoch)
    scene_dir = out / "scenes" / spec.scene_id
    depth_model = DepthModel()
    poses: dict[str, dict] = {}
    with RawDumpWriter(scene_dir) as writer:
        for ev in events:
            r_wd, c_d = cap.depth_pose(ev.capture_time)
            if ev.kind == "d":
                hits = cap.renderer.cast(cap.ir_rays, r_wd, c_d)
                projector = c_d + r_wd @ np.array([rig.PROJECTOR_BASELINE, 0.0, 0.0])
                raw = raw_depth(cap.renderer, hits, projector, rng_sensor, depth_model)
                path = writer.write_depth(ev.host_time, ev.device_timestamp, raw)
                poses[path.name] = _pose_entry(ev, r_wd, c_d)
            elif ev.kind == "r":
                r_wr, c_r = cap.rgb_pose(ev.capture_time)
                hits = cap.renderer.cast(cap.rgb_rays, r_wr, c_r)
                blur = cap.image_motion(ev.capture_time)
                rgb = rgb_image(shade(cap.renderer, hits), rng_sensor, cap.rgb_model, blur)
                path = writer.write_rgb(ev.host_time, ev.device_timestamp, rgb)
                poses[path.name] = {**_pose_entry(ev, r_wr, c_r), "blur_px": float(np.hypot(*blur))}
            else:
                counts = rig.accel_counts(r_wd, cap.path.acceleration(ev.capture_time))
                noisy = counts + np.round(rng_sensor.normal(0, 2.0, 3)).astype(int)
                sample = AccelSample(int(noisy[0]), int(noisy[1]), int(noisy[2]), 0, 0)
                path = writer.write_accel(ev.host_time, ev.device_timestamp, sample)
                poses[path.name] = {**_pose_entry(ev, r_wd, c_d), "true_counts": counts.tolist()}
    labelled = _labelled_frames(cap, spec, out, poses, config, rng_notes)
    truth = out / "truth" / spec.scene_id
    write_json(truth / "scene.json", {**scene.to_dict(), "stand": list(scene.stand), "class_names": list(CLASS_NAMES),
                                      "capture": {"duration": config.duration, "exposure_time": cap.exposure_time,
                                                  "epoch": epoch, "path": _path_dict(cap.path)}},
               compact=True)
    write_json(truth / "poses.json", poses, compact=True)
    plan, meta = floor_plan(scene)
    write_npz(truth / "floorplan.npz", {"object_ids": plan, "origin": np.array(meta["origin"]),
                                        "resolution": np.array(meta["resolution"])})
    # true support extents of the labelled frames (OUT/extents/, nyud.synth.extent), from the
    # truth just written
    from nyud.synth.extent import write_scene_extents

    write_scene_extents(out, spec.scene_id, labelled, camera=camera)
    return {"id": spec.scene_id, "type": spec.scene_type, "seed": spec.seed, "labelled": labelled,
            "frames": {"depth": sum(e.kind == "d" for e in events), "rgb": sum(e.kind == "r" for e in events),
                       "accel": sum(e.kind == "a" for e in events)}}


def _pose_entry(ev: rig.StreamEvent, r: np.ndarray, c: np.ndarray) -> dict:
    return {"capture_time": round(ev.capture_time, 9), "host_time": ev.host_time,
            "device_timestamp": ev.device_timestamp, "rotation": np.round(r, 12).tolist(),
            "centre": np.round(c, 12).tolist()}


def _path_dict(path: rig.HandheldPath) -> dict:
    from dataclasses import asdict

    return asdict(path)


def labelled_count(config: SynthConfig, spec: SceneSpec) -> int:
    """Frames to label in a scene: ``config.labelled_per_scene``, at most the scene type's Table 3.2
    frames per scene (:func:`nyud.synth.scenetypes.labelled_frames_per_scene`) unless
    ``config.per_type_frames`` is off (the ``nyu-v2`` preset)."""
    from nyud.synth.scenetypes import labelled_frames_per_scene

    if not config.per_type_frames:
        return config.labelled_per_scene
    return min(config.labelled_per_scene, labelled_frames_per_scene(spec.scene_type))


def choose_labelled(poses: dict, labelled_per_scene: int, blurred_views: bool = False) -> list[tuple[str, str]]:
    """The (depth file, RGB file) pairs to label: up to ``labelled_per_scene`` distinct viewpoints
    (yaw + position, greedily) among synchronised pairs within 25 ms and blurred under 4 px (when
    none is: with ``blurred_views`` among the pairs blurred at most the median, else among all
    pairs by position only)."""
    if labelled_per_scene == 0:
        return []
    pairs = synced_pairs(list(poses))
    def view(d, r):
        fwd = np.asarray(poses[r]["rotation"])[:, 2]
        return d, r, float(np.arctan2(fwd[0], fwd[2])), np.asarray(poses[r]["centre"])

    cands = [view(d, r) for d, r in pairs.items()
             if abs(poses[d]["host_time"] - poses[r]["host_time"]) <= 0.025 and poses[r]["blur_px"] <= 4.0]
    if not cands and pairs and blurred_views:
        # a fast pan blurs every pair: the sharper half of them (viewpoints told apart as above)
        limit = float(np.median([poses[r]["blur_px"] for r in pairs.values()]))
        cands = [view(d, r) for d, r in pairs.items() if poses[r]["blur_px"] <= limit]
    elif not cands:  # every pair, told apart by position only (SynthConfig.blurred_views)
        cands = [(d, r, 0.0, np.asarray(poses[r]["centre"])) for d, r in pairs.items()]
    chosen = [cands[0]]
    while len(chosen) < min(labelled_per_scene, len(cands)):
        def spread(c):
            return min(abs(c[2] - s[2]) + np.linalg.norm(c[3] - s[3]) for s in chosen)
        best = max(cands, key=spread)
        if spread(best) < 0.05:
            break
        chosen.append(best)
    chosen.sort(key=lambda c: c[0])
    return [(d, r) for d, r, _yaw, _c in chosen]


def _labelled_frames(cap: _Capture, spec: SceneSpec, out: Path, poses: dict, config: SynthConfig,
                     rng: np.random.Generator) -> list[str]:
    """Choose up to 3 distinct viewpoints and write their LabelMe, support and truth files."""
    ids = []
    for d, r in choose_labelled(poses, labelled_count(config, spec), config.blurred_views):
        ids.append(_write_labelled(cap, spec, out, d, r, poses, rng))
    return ids


def _write_labelled(cap: _Capture, spec: SceneSpec, out: Path, depth_name: str, rgb_name: str, poses: dict,
                    rng: np.random.Generator) -> str:
    import cv2

    stem = depth_name[:-4]
    frame_id = f"{spec.scene_id}/{stem}"
    t = poses[rgb_name]["capture_time"]
    r_wr, c_r = cap.rgb_pose(t)
    r_wd, c_d = cap.depth_pose(t)
    hits = cap.renderer.cast(_rays(cap.camera.rgb, False), r_wr, c_r)
    ids = hits.object_ids
    z_rgb = np.where(ids > 0, hits.z, np.nan).astype(np.float32)
    z_dcam = ((hits.points - c_d) @ r_wd[:, 2]).astype(np.float32)
    z_dcam[ids == 0] = np.nan
    raw_rgb = read_rgb_ppm(out / "scenes" / spec.scene_id / rgb_name)
    image = undistort_rgb(raw_rgb, cap.camera.rgb)
    ok, jpg = cv2.imencode(".jpg", image[:, :, ::-1], [cv2.IMWRITE_JPEG_QUALITY, 95])
    labelme_dir = out / "labelme" / spec.scene_id
    atomic_write_bytes(labelme_dir / f"{stem}.jpg", jpg.tobytes())
    objects, relations, names = annotate.annotate_frame(cap.scene, ids, z_rgb, rng)
    when = _dt.datetime(2012, 3, 1, 9, 0, 0) + _dt.timedelta(minutes=int(rng.integers(0, 60 * 24 * 60)))
    xml = annotate.labelme_xml(f"{stem}.jpg", spec.scene_id, objects, image.shape[:2], when)
    atomic_write_text(labelme_dir / f"{stem}.xml", xml)
    write_json(out / "support" / spec.scene_id / f"{stem}.json", {"frame_id": frame_id, "relations": relations})
    labels = np.zeros(ids.shape, np.uint16)
    instances = np.zeros(ids.shape, np.uint16)
    all_names = annotate.frame_names(cap.scene, ids)
    for oid, name in all_names.items():
        obj = cap.scene.object(oid)
        m = ids == oid
        labels[m] = class_label(obj.name)
        instances[m] = int(name[len(obj.name):])
    truth = out / "truth" / spec.scene_id
    write_npz(truth / f"{stem}.npz", {"depth": z_dcam, "depth_rgb": z_rgb, "object_ids": ids.astype(np.uint16),
                                      "labels": labels, "instances": instances,
                                      "normals": hits.normals.astype(np.float16)})
    write_json(truth / f"{stem}.json", {
        "frame_id": frame_id, "depth_file": depth_name, "rgb_file": rgb_name,
        "rgb_pose": {"rotation": r_wr.tolist(), "centre": c_r.tolist()},
        "depth_pose": {"rotation": r_wd.tolist(), "centre": c_d.tolist()},
        "objects": {name: {"object_id": oid, "class": cap.scene.object(oid).name,
                           "label": class_label(cap.scene.object(oid).name),
                           "instance": int(name[len(cap.scene.object(oid).name):]),
                           "structure_class": cap.scene.object(oid).structure_class,
                           "pixels": int((ids == oid).sum()), "labelled": oid in names}
                    for oid, name in all_names.items()},
        "relations": relations, "class_names": list(CLASS_NAMES)})
    return frame_id


def floor_plan(scene: Scene, resolution: float = 0.02) -> tuple[np.ndarray, dict]:
    """Top-down map ``(Z, X)`` of object ids: the tallest object over each cell, floor id if free, 0 outside."""
    import cv2

    xs = [p[0] for p in scene.room.outline]
    zs = [p[1] for p in scene.room.outline]
    nx, nz = int(np.ceil(max(xs) / resolution)) + 1, int(np.ceil(max(zs) / resolution)) + 1
    plan = np.zeros((nz, nx), np.uint16)
    height = np.full((nz, nx), -1.0)
    outline = (np.asarray(scene.room.outline) / resolution).round().astype(np.int32)
    floor_id = next(o.object_id for o in scene.objects if o.name == "floor")
    cv2.fillPoly(plan, [outline], floor_id)
    inside = plan > 0
    for obj in scene.objects:
        if obj.structure_class in (1,) or obj.name in ("wall", "ceiling"):
            continue
        layer = np.zeros_like(plan, np.uint8)
        for part in obj.parts:
            fp = (part.footprint() / resolution).round().astype(np.int32)
            cv2.fillConvexPoly(layer, cv2.convexHull(fp), 1)
        top = max(p.top for p in obj.parts)
        sel = (layer > 0) & inside & (top > height)
        plan[sel] = obj.object_id
        height[sel] = top
    return plan, {"origin": [0.0, 0.0], "resolution": resolution}


def generate(out: str | Path, config: SynthConfig, *, workers: int = 1, scheduler: str | None = None) -> dict:
    """Generate the whole synthetic capture set into ``out`` (see docs/synthetic-capture.md).

    Parameters
    ----------
    workers
        Local dask worker processes (1 = run in this process).
    scheduler
        Address of a running dask scheduler (``tcp://host:8786``); workers must see ``out``.
    """
    from nyud import progress
    from nyud.synth.calibration import generate_calibration

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    specs = scene_specs(config)
    jobs = [(generate_scene, (spec, str(out), config)) for spec in specs]
    if config.calibration_views:
        jobs.append((generate_calibration, (str(out), config)))
    results = _run(jobs, workers, scheduler, progress)
    order = {spec.scene_id: spec.index for spec in specs}
    scenes = sorted((r for r in results if "id" in r), key=lambda entry: order[entry["id"]])
    calibration = next((r for r in results if "calibration_views" in r), {"calibration_views": 0})
    summary = {"seed": config.seed, "duration": config.duration, "scenes": scenes,
               "calibration_views": calibration["calibration_views"],
               "class_names": list(CLASS_NAMES), "generator": "nyud.synth"}
    write_json(out / "scenes.json", summary)
    return summary


def _apply(fn, args):
    return fn(*args)


def _run(jobs, workers: int, scheduler: str | None, progress) -> list:
    """Run ``(fn, args)`` jobs in this process (one worker) or on dask; results in job order."""
    if scheduler is None and workers <= 1:
        return [fn(*args) for fn, args in progress.track(jobs, total=len(jobs), desc="synth")]
    from nyud.parallel import run_jobs

    return run_jobs(_apply, jobs, workers=workers, scheduler=scheduler, desc="synth", key="synth")
