"""``nyud extract``: raw scene dumps -> registered frames, scene by scene on dask.

Per scene (:func:`extract_scene`, one dask task):

1. :func:`nyud.capture.reader.scan_scene` — inventory, every irregular file reported;
2. :func:`nyud.capture.sync.synchronise` — the toolbox's depth-primary matching (optionally
   with ``max_gap``);
3. frame selection (:mod:`nyud.capture.selection`): blur rejection first (variance of the
   Laplacian below ``reject_blur`` x the scene median), then the policy (all, every k seconds,
   NYU V2 distinct viewpoints, or the labelled subset);
4. per selected frame: decode (:mod:`nyud.rawdump`), register
   (:func:`nyud.capture.registration.register_depth_to_rgb`, thesis §3.2.4 / nyu-formats.md
   §4), and write ``FRAMES/<scene>/<stem>.npz`` + ``.json`` atomically
   (:func:`nyud.capture.frames.write_extracted_frame`).

Resuming: each frame's sidecar records an ``input_key`` — the sha256 of the source files'
contents, the camera parameters, the registration mode and the nyud version. A frame whose
sidecar has the same key and whose ``.npz`` matches its recorded hash is skipped. Frames of a
processed scene that the current selection no longer contains are removed (and counted), so
the folder always reflects the last run.

Results do not depend on the number of workers: each scene is processed by one task with no
shared state, and the files are written deterministically (see :mod:`nyud.capture.frames`).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from nyud import __version__, progress, rawdump
from nyud.camera import CameraParams
from nyud.capture import frames as frames_io
from nyud.capture import selection as sel
from nyud.capture.reader import DumpScan, RawFrame, find_scenes, read_raw_frame, scan_scene
from nyud.capture.sync import SyncedFrame, synchronise
from nyud.errors import DependencyError, InputFormatError, NyudError, UserError
from nyud.io import atomic_write_text
from nyud.records import Frame

__all__ = ["ExtractOptions", "extract", "extract_scene", "plan_scene", "REPORT_FILE"]

REPORT_FILE = "extract-report.json"
REPORT_SCHEMA = "nyud.extract-report/1"


@dataclass(frozen=True)
class ExtractOptions:
    """Everything that decides what ``nyud extract`` writes."""

    camera: CameraParams
    policy: sel.SelectionPolicy = sel.SelectionPolicy()
    max_gap: float | None = None
    order: str = "lexicographic"
    mode: str = "toolbox"


def read_sources(scene_dir: Path, frame: SyncedFrame) -> dict[str, tuple[str, bytes]]:
    """The bytes of a frame's source files, by kind (``depth``, ``rgb``, ``accel``), read once:
    both the resume key and the decoder use them."""
    out = {}
    for kind, name in (("depth", frame.depth), ("rgb", frame.rgb), ("accel", frame.accel)):
        if not name:
            continue
        try:
            out[kind] = (name, (scene_dir / name).read_bytes())
        except OSError as exc:
            raise InputFormatError(f"cannot read the source file ({exc.strerror or exc})",
                                   path=scene_dir / name) from None
    return out


def input_key_of(sources: dict[str, tuple[str, bytes]], options: ExtractOptions) -> str:
    """Hash of everything an extracted frame depends on (for resuming): the source files'
    names and contents, the camera, the registration mode and the nyud version."""
    record = {
        "sources": {kind: [name, hashlib.sha256(data).hexdigest()] for kind, (name, data) in sources.items()},
        "camera": options.camera.to_dict(),
        "mode": options.mode,
        "nyud": __version__,
    }
    return hashlib.sha256(json.dumps(record, sort_keys=True).encode()).hexdigest()


def input_key(scene_dir: Path, frame: SyncedFrame, options: ExtractOptions) -> str:
    """:func:`input_key_of` the frame's source files in ``scene_dir``."""
    return input_key_of(read_sources(Path(scene_dir), frame), options)


def decode_sources(scene_dir: Path, sources: dict[str, tuple[str, bytes]]) -> RawFrame:
    """Decode the bytes :func:`read_sources` read (errors name the file)."""
    depth_name, depth = sources["depth"]
    rgb_name, rgb = sources["rgb"]
    accel = sources.get("accel")
    return RawFrame(rawdump.decode_depth_pgm(depth, path=scene_dir / depth_name),
                    rawdump.decode_rgb_ppm(rgb, path=scene_dir / rgb_name),
                    rawdump.decode_accel_dump(accel[1], path=scene_dir / accel[0]) if accel else None)


def _register(raw: np.ndarray, rgb: np.ndarray, camera: CameraParams, mode: str):
    try:
        from nyud.capture.registration import register_depth_to_rgb
    except ImportError as exc:  # the registration module is a separate part of nyud
        raise DependencyError(f"depth registration is unavailable ({exc})",
                              field="nyud.capture.registration") from None
    return register_depth_to_rgb(raw, rgb, camera, mode=mode)


def plan_scene(scan: DumpScan, options: ExtractOptions) -> tuple[list[SyncedFrame], dict]:
    """Synchronise and select the frames of a scanned scene; returns them and a report part."""
    sync = synchronise(scan.names, max_gap=options.max_gap, order=options.order)
    candidates = list(sync.frames)
    policy = options.policy
    info: dict = {"sync": sync.summary(),
                  "sync_drops": [{"depth": d.depth, "stream": d.stream, "other": d.other,
                                  "gap": d.gap, "reason": d.reason} for d in sync.drops],
                  "unparsed_names": list(sync.unparsed)}
    unreadable: list[dict] = []
    if policy.needs_images and candidates:
        scores, descriptors, readable = [], [], []
        for f in candidates:
            try:
                raw = read_raw_frame(scan.scene_dir, f.depth, f.rgb, None)
            except NyudError as exc:
                unreadable.append({"frame": f.stem, "error": str(exc)})
                continue
            readable.append(f)
            scores.append(sel.sharpness(raw.rgb))
            if policy.kind == "distinct":
                depth = options.camera.raw_to_metres(raw.raw_depth)
                descriptors.append(sel.viewpoint_descriptor(raw.rgb, depth))
        candidates = readable
        if policy.reject_blur is not None:
            keep = sel.sharp_mask(scores, relative=policy.reject_blur)
            info["blurred"] = [{"frame": f.stem, "sharpness": s}
                               for f, s, k in zip(candidates, scores, keep) if not k]
            candidates = [f for f, k in zip(candidates, keep) if k]
            descriptors = [d for d, k in zip(descriptors, keep) if k]
        if policy.kind == "distinct":
            chosen = sel.select_distinct_viewpoints(np.array(descriptors), policy.count) if descriptors else []
            candidates = [candidates[i] for i in chosen]
    if policy.kind == "every":
        # capture order = host time (the toolbox's lexicographic order may differ)
        order = sorted(range(len(candidates)), key=lambda i: candidates[i].depth_time)
        keep_idx = sel.select_every([candidates[i].depth_time for i in order], policy.period)
        candidates = sorted((candidates[order[i]] for i in keep_idx), key=lambda f: f.depth)
    elif policy.kind == "labelled":
        stems = [f.stem for f in candidates]
        chosen = sel.select_labelled(scan.scene_id, stems, policy.folder)
        synced_stems = {f.stem for f in candidates}
        folder = Path(policy.folder) / scan.scene_id
        if folder.is_dir():
            # a labelled frame whose depth file is not in the synchronised dump is reported
            info["labelled_not_found"] = sorted(p.stem for p in folder.glob("*.xml")
                                                if p.stem not in synced_stems)
        candidates = [candidates[i] for i in chosen]
    info["unreadable_at_selection"] = unreadable
    info["selected"] = len(candidates)
    return candidates, info


def extract_scene(scene_dir: str, out_dir: str, options: ExtractOptions) -> dict:
    """Extract one scene into ``out_dir/<scene_id>/``; returns the scene's report."""
    scene_path, out = Path(scene_dir), Path(out_dir)
    scan = scan_scene(scene_path)
    report: dict = {"scene_id": scan.scene_id, "path": str(scene_path),
                    "dump_problems": scan.counts(),
                    "dump_problem_files": [p.to_dict() for p in scan.problems]}
    selected, info = plan_scene(scan, options)
    report.update(info)
    written, skipped, failed = [], [], []
    scene_type = frames_io.scene_type_of(scan.scene_id)
    for f in selected:
        frame_id = f"{scan.scene_id}/{f.stem}"
        try:
            sources = read_sources(scene_path, f)
            key = input_key_of(sources, options)
            paths = frames_io.frame_paths(out, frame_id)
            if paths.meta.is_file() and frames_io.verify_frame(out, frame_id):
                if json.loads(paths.meta.read_text()).get("input_key") == key:
                    skipped.append(f.stem)
                    continue
            raw = decode_sources(scene_path, sources)
            del sources  # the decoded arrays are all that is needed from here
            reg = _register(raw.raw_depth, raw.rgb, options.camera, options.mode)
            frame = Frame(rgb=reg.rgb, depth=reg.depth, raw_depth=raw.raw_depth, accel=raw.accel,
                          rgb_time=f.rgb_time, depth_time=f.depth_time,
                          accel_time=f.accel_time if raw.accel is not None else None,
                          frame_id=frame_id, scene_id=scan.scene_id, scene_type=scene_type)
            meta = {"sources": {"depth": f.depth, "rgb": f.rgb, "accel": f.accel},
                    "sync_gap": {"rgb": f.rgb_gap, "accel": f.accel_gap},
                    "input_key": key, "registration": {"mode": options.mode}}
            frames_io.write_extracted_frame(out, frame, meta=meta)
            written.append(f.stem)
        except DependencyError:
            raise
        except NyudError as exc:
            failed.append({"frame": frame_id, "error": str(exc)})
            # the folder reflects the last run: an earlier run's output of this frame must not
            # be mistaken for this run's (sidecar first, so no sidecar is left without arrays)
            old = frames_io.frame_paths(out, frame_id)
            old.meta.unlink(missing_ok=True)
            old.npz.unlink(missing_ok=True)
    keep = {f.stem for f in selected}
    removed = []
    scene_out = out / scan.scene_id
    if scene_out.is_dir():
        for meta_path in sorted(scene_out.glob("*.json")):
            if meta_path.stem in keep:
                continue
            try:
                old = json.loads(meta_path.read_text())
            except (OSError, json.JSONDecodeError):
                continue
            if isinstance(old, dict) and "input_key" in old:  # ours, from an earlier selection
                meta_path.unlink()
                meta_path.with_suffix(".npz").unlink(missing_ok=True)
                removed.append(meta_path.stem)
    report.update({"written": len(written), "skipped_verified": len(skipped),
                   "failed": failed, "removed_stale": removed})
    report["warnings"] = scene_warnings(report, scan, options.policy.describe())
    # the dump itself gave nothing usable (all depth files unusable, INDEX.txt only, nothing
    # matched): the exit status says so; a selection that chose none is only a warning
    report["unusable_dump"] = bool(report["warnings"]) and report["sync"]["frames"] == 0
    return report


def scene_warnings(report: dict, scan: DumpScan, select: str = "") -> list[str]:
    """Why a scene gave no frames, in words (empty when it gave some)."""
    if report["written"] + report["skipped_verified"]:
        return []
    depth_files = [p for p in scan.problems if p.file.startswith("d-")
                   and p.kind not in ("unlisted", "missing")]
    usable_depth = sum(1 for n in scan.names if n.startswith("d-"))
    if report["sync"]["frames"] == 0:
        if not scan.names and scan.index:
            why = (f"only INDEX.txt: none of its {len(scan.index)} listed files is usable "
                   f"({', '.join(f'{n} {k}' for k, n in scan.counts().items())})")
        elif usable_depth == 0 and depth_files:
            kinds = sorted({p.kind for p in depth_files})
            why = f"all {len(depth_files)} depth files are unusable ({', '.join(kinds)})"
        elif usable_depth == 0:
            why = "no depth files"
        else:
            why = "no depth frame could be matched with an RGB image"
    elif report["selected"] == 0:
        why = f"the selection ({select or 'policy'}) chose none of its {report['sync']['frames']} frames"
    else:
        why = f"all {len(report['failed'])} selected frames failed"
    return [f"scene {scan.scene_id} gave no frames: {why}"]


def check_output_outside_scenes(out: Path, folders: list[Path]) -> None:
    """Refuse an output folder that is, contains or lies inside an input folder: frames
    written there would land in (or next to) the raw dumps, which are never modified."""
    target = out.resolve()
    for folder in folders:
        src = folder.resolve()
        if target == src or src in target.parents or target in src.parents:
            raise UserError("the output folder must be outside the scenes folders (inputs are never "
                            "modified)", path=out, expected=f"a folder outside {folder}",
                            got=str(out))


def _run_on_dask(scenes: list[Path], out: Path, options: ExtractOptions, workers: int,
                 scheduler: str | None) -> list[dict]:
    from nyud.parallel import run_jobs

    # one local worker: a thread in this process (no process start-up); more: processes (the GIL)
    return run_jobs(extract_scene, [(str(s), str(out), options) for s in scenes], workers=workers,
                    scheduler=scheduler, processes=workers > 1, desc="extract", key="extract")


def extract(scenes_root: str | Path, out_dir: str | Path, options: ExtractOptions, *,
            workers: int = 1, scheduler: str | None = None, use_dask: bool = True) -> dict:
    """Extract every scene under ``scenes_root`` into ``out_dir``; returns and writes the report.

    ``use_dask=False`` runs the scenes in this process, in order (used by tests and for
    debugging; the outputs are identical).
    """
    try:
        from nyud.capture.registration import MODES
    except ImportError:
        MODES = ("toolbox",)
    if options.mode not in MODES:
        raise UserError("unknown registration mode", field="mode", expected=" | ".join(MODES),
                        got=options.mode)
    if use_dask and not scheduler and workers < 1:
        raise UserError("--workers must be at least 1", field="workers", expected=">= 1",
                        got=workers)
    scenes = find_scenes(scenes_root)
    out = Path(out_dir)
    check_output_outside_scenes(out, [Path(scenes_root), *scenes])
    out.mkdir(parents=True, exist_ok=True)
    frames_io.write_camera(out, options.camera)
    if use_dask:
        scene_reports = _run_on_dask(scenes, out, options, workers, scheduler)
    else:
        scene_reports = [extract_scene(str(s), str(out), options)
                         for s in progress.track(scenes, total=len(scenes), desc="extract")]
    totals = {
        "scenes": len(scene_reports),
        "selected": sum(r["selected"] for r in scene_reports),
        "written": sum(r["written"] for r in scene_reports),
        "skipped_verified": sum(r["skipped_verified"] for r in scene_reports),
        "failed": sum(len(r["failed"]) for r in scene_reports),
        "removed_stale": sum(len(r["removed_stale"]) for r in scene_reports),
        "sync_dropped_frames": sum(r["sync"]["dropped_frames"] for r in scene_reports),
        "scenes_without_frames": sum(bool(r["warnings"]) for r in scene_reports),
        "unusable_scenes": sum(r["unusable_dump"] for r in scene_reports),
        "dump_problems": {},
    }
    for r in scene_reports:
        for kind, n in r["dump_problems"].items():
            totals["dump_problems"][kind] = totals["dump_problems"].get(kind, 0) + n
    report = {"schema": REPORT_SCHEMA, "select": options.policy.describe(),
              "max_gap": options.max_gap, "order": options.order, "mode": options.mode,
              "totals": totals, "scenes": scene_reports}
    atomic_write_text(out / REPORT_FILE, json.dumps(report, indent=1) + "\n")
    return report
