"""The per-frame tree pipeline shared by chapters 5-7: geometry pass, boundary cues, boundary map,
oversegmentation (moved down from ``baselines/segmentation/pipeline.py`` so that chapter 6 can
use it without importing chapter 5; that module re-exports these names).

Everything here is I/O at the edge of the shared rooms: :func:`frame_arrays` runs the geometry
pass (:mod:`nyud.baselines.geometry`) and the local cues (:mod:`nyud.baselines.features.boundaries`)
on a :class:`~nyud.records.Frame`; :func:`frame_inputs` adds the learned boundary map and the
initial regions (:func:`nyud.baselines.hierarchy.oversegment`). Frames are processed one by
one or frame-parallel on dask (:func:`map_frames`: ``workers`` local processes, or the
scheduler at ``scheduler``), with identical results.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from nyud.baselines.features.boundaries import (
    BoundaryClassifier,
    BoundaryClassifierConfig,
    boundary_targets,
    local_cues,
    sample_training_pixels,
)
from nyud.baselines.features.region_pairs import PixelData
from nyud.baselines.geometry.scene import GeometryConfig, analyse_frame
from nyud.baselines.hierarchy.greedy import GreedyFrame
from nyud.baselines.hierarchy.oversegment import OversegmentConfig, oversegment
from nyud.baselines.interface import Sample, TrainingSet
from nyud.errors import UserError
from nyud.regions import region_map


@dataclass(frozen=True)
class FrameArrays:
    """The learned-boundary-free part of one frame's inputs."""

    frame_id: str
    rgb: np.ndarray
    cues: np.ndarray
    points: np.ndarray | None
    normals: np.ndarray | None
    plane_map: np.ndarray | None
    truth: np.ndarray | None


def truth_regions(sample: Sample) -> np.ndarray | None:
    """The ground-truth instance region map (1..R, 0 = unlabelled) of an annotated sample."""
    if sample.annotation is None:
        return None
    regions, _ = region_map(sample.annotation.labels, sample.annotation.instances)
    return regions.astype(np.int64)


def frame_arrays(sample: Sample, camera, *, cue_set: str, geometry: GeometryConfig) -> FrameArrays:
    """Geometry pass (when the cue set uses depth) and local cues of one frame."""
    frame = sample.frame
    scene = None
    if cue_set != "rgb":
        scene = analyse_frame(frame, camera, geometry)
    cues = local_cues(frame.rgb, scene.depth if scene else None, scene.normals if scene else None, cue_set=cue_set)
    return FrameArrays(frame.frame_id, frame.rgb, cues,
                       scene.room_points if scene else None, scene.room_normals if scene else None,
                       scene.plane_map.astype(np.int64) if scene else None, truth_regions(sample))


def frame_inputs(arrays: FrameArrays, boundary: BoundaryClassifier, overseg: OversegmentConfig) -> GreedyFrame:
    """Boundary map and initial regions of one frame, as the greedy model's input."""
    prob = boundary.predict_map(arrays.cues)
    leaves = oversegment(prob, arrays.plane_map, overseg)
    data = PixelData(rgb=arrays.rgb.astype(np.float32) / 255.0, prob=prob, points=arrays.points,
                     normals=arrays.normals, plane_map=arrays.plane_map)
    return GreedyFrame(data=data, leaves=leaves, truth=arrays.truth)


def map_frames(fn: Callable, jobs: Sequence[tuple], *, workers: int = 1, scheduler: str = "",
               desc: str = "") -> list:
    """``[fn(*job) for job in jobs]``: sequential, or frame-parallel on dask (same results)."""
    if workers <= 1 and not scheduler:
        from nyud.parallel import call_and_release
        from nyud.progress import track

        return [call_and_release(fn, *job) for job in track(jobs, total=len(jobs), desc=desc)]
    from nyud.parallel import run_jobs

    return run_jobs(fn, jobs, workers=workers, scheduler=scheduler or None, desc=desc, key="frame")


def _arrays_job(load, frame_id: str, camera, cue_set: str, geometry: GeometryConfig) -> FrameArrays:
    return frame_arrays(load(frame_id), camera, cue_set=cue_set, geometry=geometry)


def split_arrays(split: TrainingSet, *, cue_set: str, geometry: GeometryConfig, workers: int = 1,
                 scheduler: str = "", annotated_only: bool = False) -> list[FrameArrays]:
    """:func:`frame_arrays` of every frame of a split."""
    jobs = [(split.load, fid, split.camera, cue_set, geometry) for fid in split.frame_ids]
    out = map_frames(_arrays_job, jobs, workers=workers, scheduler=scheduler, desc=f"cues ({cue_set})")
    return [a for a in out if a.truth is not None] if annotated_only else out


def fit_boundary_classifier(arrays: Sequence[FrameArrays], config: BoundaryClassifierConfig) -> BoundaryClassifier:
    """Learn ``P(boundary | cues)`` on the training frames' instance boundaries."""
    rng = np.random.default_rng(config.seed)
    xs, ys = [], []
    for a in arrays:
        if a.truth is None or not (a.truth > 0).any():
            continue
        x, y = sample_training_pixels(a.cues, a.truth, pixels=config.pixels_per_frame, rng=rng)
        xs.append(x)
        ys.append(y)
    if not xs:
        raise UserError("no annotated training frames for the boundary classifier", field="train",
                        expected=">= 1 annotated frame", got=0)
    return BoundaryClassifier(config).fit(np.vstack(xs), np.concatenate(ys))


def _usable_count_job(load, frame_id: str) -> int | None:
    """Usable boundary-training pixels of one frame; None when it has no labelled region."""
    truth = truth_regions(load(frame_id))
    if truth is None or not (truth > 0).any():
        return None
    return int(boundary_targets(truth)[1].sum())


def _training_rows_job(load, frame_id: str, camera, cue_set: str, geometry: GeometryConfig,
                       positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    arrays = frame_arrays(load(frame_id), camera, cue_set=cue_set, geometry=geometry)
    boundary, usable = boundary_targets(arrays.truth)
    take = np.flatnonzero(usable.ravel())[positions]
    return arrays.cues.reshape(-1, arrays.cues.shape[-1])[take], boundary.ravel()[take].astype(np.int8)


def fit_boundary_classifier_streamed(split: TrainingSet, config: BoundaryClassifierConfig, *, cue_set: str,
                                     geometry: GeometryConfig, workers: int = 1,
                                     scheduler: str = "") -> BoundaryClassifier:
    """:func:`fit_boundary_classifier` of the split's annotated frames, same classifier, without
    holding every frame's cues (36 MB a 640x480 frame; 11 GB for 228 frames).

    Pass 1 counts each frame's usable pixels from its ground truth alone; the training pixels
    are then drawn in frame order from one generator, the draws
    :func:`~nyud.baselines.features.boundaries.sample_training_pixels` makes (``Generator.choice``
    of an array takes the elements at the positions it draws for the array's length); pass 2
    makes each frame's cues and keeps only the drawn rows, frame-parallel.
    """
    counts = map_frames(_usable_count_job, [(split.load, fid) for fid in split.frame_ids], workers=workers,
                        scheduler=scheduler, desc="boundary pixels")
    rng = np.random.default_rng(config.seed)
    jobs = []
    for fid, n in zip(split.frame_ids, counts):
        if n:
            positions = np.sort(rng.choice(n, min(config.pixels_per_frame, n), replace=False))
            jobs.append((split.load, fid, split.camera, cue_set, geometry, positions))
    if not jobs:
        raise UserError("no annotated training frames for the boundary classifier", field="train",
                        expected=">= 1 annotated frame", got=0)
    rows = map_frames(_training_rows_job, jobs, workers=workers, scheduler=scheduler, desc=f"cues ({cue_set})")
    return BoundaryClassifier(config).fit(np.vstack([x for x, _ in rows]), np.concatenate([y for _, y in rows]))


def _training_frame_job(load, frame_id: str, camera, cue_set: str, geometry: GeometryConfig,
                        boundary: BoundaryClassifier, overseg: OversegmentConfig, feature_set: str):
    arrays = frame_arrays(load(frame_id), camera, cue_set=cue_set, geometry=geometry)
    if arrays.truth is None:
        return None
    return frame_inputs(arrays, boundary, overseg).for_training(feature_set)


def greedy_training_frames(split: TrainingSet, boundary: BoundaryClassifier, overseg: OversegmentConfig, *,
                           cue_set: str, feature_set: str, geometry: GeometryConfig, workers: int = 1,
                           scheduler: str = "") -> list:
    """The annotated frames of a split as :class:`~nyud.baselines.hierarchy.greedy.GreedyTrainingFrame`
    (leaf sums, no pixels), made frame by frame: what ``GreedyMerger.fit`` reads of
    ``[frame_inputs(a, boundary, overseg) for a in split_arrays(split, annotated_only=True)]``."""
    jobs = [(split.load, fid, split.camera, cue_set, geometry, boundary, overseg, feature_set)
            for fid in split.frame_ids]
    out = map_frames(_training_frame_job, jobs, workers=workers, scheduler=scheduler, desc="leaf sums")
    return [f for f in out if f is not None]


def _boundary_map_job(load, frame_id: str, camera, cue_set: str, geometry: GeometryConfig,
                      boundary: BoundaryClassifier) -> np.ndarray | None:
    arrays = frame_arrays(load(frame_id), camera, cue_set=cue_set, geometry=geometry)
    return None if arrays.truth is None else boundary.predict_map(arrays.cues)


def annotated_boundary_maps(split: TrainingSet, boundary: BoundaryClassifier, *, cue_set: str,
                            geometry: GeometryConfig, workers: int = 1, scheduler: str = "") -> list[np.ndarray]:
    """The learned boundary map of every annotated frame of a split, frame by frame."""
    jobs = [(split.load, fid, split.camera, cue_set, geometry, boundary) for fid in split.frame_ids]
    out = map_frames(_boundary_map_job, jobs, workers=workers, scheduler=scheduler, desc="boundary maps")
    return [p for p in out if p is not None]


def gt_boundary(truth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Ground-truth boundary pixels and the pixels that count (not next to unlabelled ground truth)."""
    return boundary_targets(truth)
