"""Run a baseline over a split and write a submission for ``nyud score``.

The layout is docs/ARCHITECTURE.md's "Submissions": ``manifest.json`` plus ``support.json``
(``{frame_id: [[supported, supporter, type], ...]}``), ``structure.json``
(``{frame_id: {"<region id>": class}}``) or one 16-bit PNG per frame for pixel tasks, in a
folder or a ``.zip``. Diagnostics (e.g. LP tightness per frame) are not part of a submission
(``nyud score`` accepts only the task's files); :func:`write_diagnostics` writes them apart.
The submission is assembled in a temporary folder and moved into place in one rename.
"""

from __future__ import annotations

import json
import shutil
import tempfile
import zipfile
from pathlib import Path

import numpy as np

from nyud.baselines.interface import Baseline, FramePrediction, TrainingSet
from nyud.errors import UserError
from nyud.metrics.tasks import get_task
from nyud.progress import track
from nyud.regions import region_map


def _frame_regions(model: Baseline, sample, segments: dict[str, np.ndarray] | None):
    if segments is not None and get_task(model.task).region_task:
        return segments[sample.frame.frame_id]
    if get_task(model.task).region_task or getattr(model, "uses_ground_truth", False):
        if sample.annotation is None:
            raise UserError("region tasks need annotated frames (ground-truth regions)",
                            frame=sample.frame.frame_id, field="annotation", expected="an annotation",
                            got=None)
        regions, _ = region_map(sample.annotation.labels, sample.annotation.instances)
        return regions
    return None


def _predict_frame(model: Baseline, load, frame_id: str, camera, regions) -> FramePrediction:
    sample = load(frame_id)
    if regions is None:
        regions = _frame_regions(model, sample, None)
    return model.predict(sample.frame, camera=camera, regions=regions)


def predict_split(model: Baseline, split: TrainingSet, *, segments: dict[str, np.ndarray] | None = None,
                  workers: int = 1, scheduler: str | None = None) -> dict[str, FramePrediction]:
    """Predict every frame of ``split``.

    Region tasks run on each frame's ground-truth regions, or on ``segments`` (``{frame_id:
    region map}``, :func:`nyud.baselines.segments.read_segments`) for the Segmentation columns.
    With ``workers > 1`` or a dask ``scheduler`` address the frames are predicted in parallel on
    dask (:func:`nyud.parallel.run_jobs`; the trained model is shipped to each worker, results
    come back in frame order, identical to a sequential run).
    """
    if workers > 1 or scheduler:
        from nyud.parallel import run_jobs

        if segments is not None and get_task(model.task).region_task:
            jobs = [(model, split.load, fid, split.camera, segments[fid]) for fid in split.frame_ids]
        else:
            jobs = [(model, split.load, fid, split.camera, None) for fid in split.frame_ids]
        done = run_jobs(_predict_frame, jobs, workers=workers, scheduler=scheduler,
                        desc=f"{model.name}: predict", key=f"predict-{model.name}")
        return dict(zip(split.frame_ids, done))
    out = {}
    for sample in track(split, total=len(split), desc=f"{model.name}: predict"):
        regions = _frame_regions(model, sample, segments)
        out[sample.frame.frame_id] = model.predict(sample.frame, camera=split.camera, regions=regions)
    return out


def submission_files(model: Baseline, split: TrainingSet, predictions: dict[str, FramePrediction], *,
                     segments: dict[str, np.ndarray] | None = None,
                     segmentation: str | None = None) -> dict[str, bytes]:
    """The submission's files as ``{relative path: bytes}`` (the task's writer,
    :meth:`nyud.metrics.tasks.Task.encode`, makes the payload).

    With ``segments`` (a region task predicted on a segmentation), the manifest says
    ``"regions": "segmentation"`` (and names the ``segmentation`` it came from) and each frame's
    region map goes in as ``<frame_id>.png`` (16-bit), as the scorer expects."""
    import dataclasses

    manifest = {"method": model.name, "task": model.task, "dataset": split.info.ref, "split": split.info.split,
                "split_set": split.info.split_set, "config": dataclasses.asdict(model.config)}
    from nyud.baselines.interface import protocol_note

    if (note := protocol_note(model)) is not None:
        # the one mark of a reduced/changed protocol: `nyud score` copies config into the result
        manifest["config"]["protocol"] = note
    if model.classes:
        manifest["classes"] = model.classes
    segmented = segments is not None and get_task(model.task).region_task
    if segmented:
        manifest["regions"] = "segmentation"
        if segmentation:
            manifest["segmentation"] = segmentation
    payload = get_task(model.task).encode(predictions, manifest=manifest)
    files = {"manifest.json": json.dumps(manifest, indent=2, sort_keys=True).encode() + b"\n", **payload}
    if segmented:
        import cv2

        for fid in predictions:
            ok, png = cv2.imencode(".png", np.asarray(segments[fid], dtype=np.uint16))
            files[f"{fid}.png"] = png.tobytes()
    return files


def write_diagnostics(path: str | Path, predictions: dict[str, FramePrediction]) -> None:
    """Per-frame diagnostics (``FramePrediction.info``) and their summary, as JSON."""
    from nyud.io import atomic_write_text

    body = {"summary": summarise(predictions), "frames": {fid: p.info for fid, p in predictions.items()}}
    atomic_write_text(path, json.dumps(body, indent=1, sort_keys=True) + "\n")


def summarise(predictions: dict[str, FramePrediction]) -> dict:
    summary = {"frames": len(predictions)}
    tight = [p.info["tight"] for p in predictions.values() if "tight" in p.info]
    if tight:
        summary["lp_tight_frames"] = int(sum(tight))
        summary["lp_tight_fraction"] = float(np.mean(tight))
    repairs = [p.info["hidden_floor_repairs"] for p in predictions.values() if "hidden_floor_repairs" in p.info]
    if repairs:
        summary["lp_repaired_frames"] = int(sum(r > 0 for r in repairs))
    return summary


def write_submission(path: str | Path, model: Baseline, split: TrainingSet,
                     predictions: dict[str, FramePrediction], *, segments: dict[str, np.ndarray] | None = None,
                     segmentation: str | None = None) -> dict:
    """Write the submission (folder, or zip if ``path`` ends in ``.zip``) atomically; return a summary."""
    path = Path(path)
    files = submission_files(model, split, predictions, segments=segments, segmentation=segmentation)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix == ".zip":
        import io

        from nyud.io import atomic_write_bytes

        buffer = io.BytesIO()
        with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as archive:
            for name, data in files.items():
                archive.writestr(name, data)
        atomic_write_bytes(path, buffer.getvalue())
    else:
        tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", dir=path.parent))
        try:
            for name, data in files.items():
                target = tmp / name
                target.parent.mkdir(parents=True, exist_ok=True)
                target.write_bytes(data)
            old = None
            if path.exists():
                old = path.with_name(f".{path.name}.old")
                shutil.rmtree(old, ignore_errors=True)
                path.rename(old)
            tmp.rename(path)
            if old is not None:
                shutil.rmtree(old, ignore_errors=True)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
    return summarise(predictions)
