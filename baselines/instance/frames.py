"""Per-frame inputs of the chapter-6 methods, at the working resolution (I/O at the edge).

:func:`prepare_frames` turns a training split into :class:`ExemplarFrame` records (frame-parallel
on dask through :func:`nyud.baselines.hierarchy.pipeline.map_frames`, identical results):

1. each frame is resized by ``work_scale`` (:func:`nyud.baselines.geometry.work_scale.scaled_sample`:
   RGB area-averaged, depth and labels nearest, intrinsics scaled), then the geometry pass and the
   local RGB-D boundary cues run on it (:func:`nyud.baselines.hierarchy.pipeline.frame_arrays`);
2. the boundary classifier is trained on the training frames' cues;
3. each frame's learned boundary map gives its UCM segmentation tree
   (:func:`nyud.baselines.hierarchy.ucm.ucm_tree`) — the exemplar pool — and the exemplars'
   region features (:func:`region_features`).

Ground truth (regions and their ``inst20`` class,
:func:`nyud.baselines.learning.region_targets.region_classes`) is kept at the working resolution.

Region features (:data:`REGION_FEATURES`, ours — the thesis's exemplar features are the Table
7.2 region features, not wired here): bias, log of the region's share of the image, mean RGB
(/255), mean boundary probability inside the region, and with depth the mean and spread of the
room height ``z``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nyud.annotations.vocab import class_names
from nyud.baselines.geometry.scene import GeometryConfig
from nyud.baselines.geometry.work_scale import scaled_sample
from nyud.baselines.hierarchy.pipeline import (
    FrameArrays,
    fit_boundary_classifier,
    frame_arrays,
    map_frames,
)
from nyud.baselines.hierarchy.ucm import ucm_tree
from nyud.baselines.interface import Sample
from nyud.baselines.learning.region_targets import region_classes
from nyud.metrics.cub import SegmentationTree

INST20 = class_names("inst20")
REGION_FEATURES = ("bias", "log_area", "r", "g", "b", "boundary", "height_mean", "height_std")


def region_features(tree: SegmentationTree, rgb: np.ndarray, prob: np.ndarray,
                    points: np.ndarray | None) -> np.ndarray:
    """``(R, len(REGION_FEATURES))`` per tree node (module docstring), summed over its leaves."""
    leaf = np.asarray(tree.leaf_map).ravel()
    r = tree.num_nodes
    cols = [np.ones(leaf.size), np.asarray(rgb, float).reshape(-1, 3) / 255.0, np.asarray(prob, float).ravel()[:, None]]
    if points is not None:
        z = np.asarray(points, float)[..., 2].ravel()
        ok = np.isfinite(z)
        cols += [ok.astype(float)[:, None], np.where(ok, z, 0.0)[:, None], np.where(ok, z * z, 0.0)[:, None]]
    else:
        cols += [np.zeros((leaf.size, 3))]
    per_pixel = np.column_stack([c if c.ndim == 2 else c[:, None] for c in cols])
    leaf_sum = np.zeros((r, per_pixel.shape[1]))
    np.add.at(leaf_sum, leaf, per_pixel)
    node_sum = np.asarray(tree.ancestor_matrix() @ leaf_sum)
    area = np.maximum(node_sum[:, 0], 1.0)
    nz = np.maximum(node_sum[:, 5], 1.0)
    zmean = node_sum[:, 6] / nz
    zstd = np.sqrt(np.maximum(node_sum[:, 7] / nz - zmean ** 2, 0.0))
    return np.column_stack([np.ones(r), np.log(area / leaf.size), node_sum[:, 1:4] / area[:, None],
                            node_sum[:, 4] / area, zmean, zstd])


@dataclass
class ExemplarFrame:
    """One frame at the working resolution: image, 3D points, boundary map, exemplar tree, features.

    ``shape`` is the frame's full ``(H, W)`` (predictions are brought back to it); ``truth``
    ``(h, w)`` ground-truth regions 1..G (0 unlabelled) and ``truth_class`` ``(G + 1,)`` their
    inst20 classes, or None for an unannotated frame.
    """

    frame_id: str
    shape: tuple[int, int]
    rgb: np.ndarray
    points: np.ndarray | None
    prob: np.ndarray
    tree: SegmentationTree
    features: np.ndarray
    truth: np.ndarray | None = None
    truth_class: np.ndarray | None = None
    #: room-frame normals and the geometry pass's plane of each pixel (-1 none): Table 6.1's
    #: shape features (None: those features are 0)
    normals: np.ndarray | None = None
    plane_map: np.ndarray | None = None


def scaled_arrays(sample: Sample, camera, *, scale: float, geometry: GeometryConfig
                  ) -> tuple[FrameArrays, np.ndarray | None, tuple[int, int]]:
    """``(arrays, truth classes, full shape)`` of one frame resized by ``scale``."""
    shape = tuple(int(v) for v in sample.frame.rgb.shape[:2])
    small, intr = scaled_sample(sample, camera, scale)
    arrays = frame_arrays(small, intr, cue_set="rgbd", geometry=geometry)
    truth_class = None
    if small.annotation is not None:
        a = small.annotation
        _, truth_class = region_classes(a.labels, a.instances, a.names)
    return arrays, truth_class, shape


def exemplar_frame(arrays: FrameArrays, truth_class, shape, boundary, thresholds) -> ExemplarFrame:
    """Boundary map, UCM tree and region features of one frame's arrays."""
    prob = boundary.predict_map(arrays.cues)
    tree, _ = ucm_tree(prob, thresholds=tuple(thresholds))
    feats = region_features(tree, arrays.rgb, prob, arrays.points)
    return ExemplarFrame(arrays.frame_id, tuple(shape), arrays.rgb, arrays.points, prob, tree, feats,
                         arrays.truth, truth_class, arrays.normals, arrays.plane_map)


def _arrays_job(load, frame_id, camera, scale, geometry):
    return scaled_arrays(load(frame_id), camera, scale=scale, geometry=geometry)


def prepare_frames(split, *, scale: float, geometry: GeometryConfig, boundary_config, thresholds,
                   workers: int = 1, scheduler: str = "", boundary=None) -> tuple[list[ExemplarFrame], object]:
    """``(frames, boundary classifier)`` of the annotated frames of a training split (module
    docstring). ``boundary``: an already trained classifier (step 2 skipped; the frames are those
    that step 2 on the whole training split would give when it is that split's classifier)."""
    jobs = [(split.load, fid, split.camera, scale, geometry) for fid in split.frame_ids]
    done = map_frames(_arrays_job, jobs, workers=workers, scheduler=scheduler, desc="exemplar cues")
    done = [d for d in done if d[0].truth is not None]
    if boundary is None:
        boundary = fit_boundary_classifier([d[0] for d in done], boundary_config)
    jobs = [(a, tc, shape, boundary, tuple(thresholds)) for a, tc, shape in done]
    frames = map_frames(exemplar_frame, jobs, workers=workers, scheduler=scheduler, desc="exemplar trees")
    return frames, boundary


def validation_split(n: int, fraction: float, seed: int) -> tuple[list[int], list[int]]:
    """``(fit, validation)`` indices: a seeded random ``fraction`` of ``n`` training frames held
    out (none when ``fraction`` is 0 or fewer than 3 frames)."""
    if fraction <= 0 or n < 3:
        return list(range(n)), []
    k = min(n - 1, max(1, int(round(fraction * n))))
    val = set(np.random.default_rng(seed).permutation(n)[:k].tolist())
    return [i for i in range(n) if i not in val], sorted(val)
