"""Chapter-8 baselines: single-frame scene completion and CCRF-extended support extents.

Methods (entry points in ``pyproject.toml``):

- ``completion-visible``, ``completion-support-extrusion``, ``completion-ccrf`` (task
  ``completion``): the three occupancy predictions of :mod:`nyud.baselines.extent.completion`;
  ``completion-support-scores``: the extrusion as a score map
  (:func:`~nyud.baselines.extent.completion.extrusion_scores`), which Table 8.1 thresholds at
  ``completion-ccrf``'s false-positive rate as the thesis does with Ruiqi & Hoiem's heat map.
- ``extent-ccrf-planes`` (task ``extent``): the support extent in the image from the completed
  floor plan and the CCRF-extended horizontal surfaces — a pixel is in the extent when its ray
  meets the floor inside the completed room or a completed internal surface below the camera
  (docs/extent.md's definition, with surfaces completed instead of observed).

All five share one trained part: the random forest that classifies planes into floor / wall /
ceiling / internal (section 8.2.2), fitted on the training split's planes labelled by the
majority ground-truth name of their pixels. State: the forest, which the artifact stores as skops
bytes (no pickle).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nyud.baselines.extent.completion import (
    PLANE_CLASSES,
    CompletionConfig,
    FrameCompletion,
    complete_frame,
    frame_planes,
    plane_class_of,
)
from nyud.baselines.interface import Baseline, BaselineConfig, FramePrediction, TrainingSet
from nyud.camera import CameraParams
from nyud.records import Frame


@dataclass(frozen=True)
class ExtentPipelineConfig(BaselineConfig):
    cap: float = 6.0
    ising: float = 1.0
    min_points: int = 150
    #: training frames used for the plane classifier (the first N of the split; 0 = all)
    train_frames: int = 0
    trees: int = 100
    seed: int = 0

    def pipeline(self) -> CompletionConfig:
        return CompletionConfig(cap=self.cap, ising=self.ising, slope=self.ising, min_points=self.min_points)


def plane_training_set(train: TrainingSet, config: ExtentPipelineConfig) -> tuple[np.ndarray, np.ndarray]:
    """``(features, labels)`` of every plane of the training frames (module docstring)."""
    from nyud.baselines.geometry.scene import analyse_frame

    feats, labels = [], []
    ids = list(train.frame_ids)[: config.train_frames or None]
    for fid in ids:
        sample = train.load(fid)
        if sample.annotation is None:
            continue
        geometry = analyse_frame(sample.frame, train.camera)
        fp = frame_planes(geometry, config.pipeline())
        names = sample.annotation.names
        lab = sample.annotation.labels
        for plane, f in zip(fp.planes, fp.features):
            values = lab[fp.rows[plane.points], fp.cols[plane.points]]
            values = values[values > 0]
            if values.size == 0:
                continue
            name = names[int(np.bincount(values).argmax()) - 1]
            feats.append(f)
            labels.append(plane_class_of(name))
    return np.asarray(feats).reshape(len(feats), -1), np.asarray(labels, dtype=np.int64)


class _ExtentPipeline(Baseline):
    """Shared fit/state of the chapter-8 methods (the plane classifier)."""

    Config = ExtentPipelineConfig

    def fit(self, train: TrainingSet) -> None:
        from sklearn.ensemble import RandomForestClassifier

        x, y = plane_training_set(train, self.config)
        if len(y) == 0:
            from nyud.errors import UserError

            raise UserError("no labelled plane in the training frames", field="train",
                            expected="annotated frames with depth", got=len(train))
        self.forest_ = RandomForestClassifier(n_estimators=self.config.trees, random_state=self.config.seed)
        self.forest_.fit(x, y)
        self.training_planes_ = {PLANE_CLASSES[k]: int((y == k).sum()) for k in range(4)}

    def _classify(self, features: np.ndarray) -> np.ndarray:
        if not hasattr(self, "forest_"):
            raise RuntimeError(f"{self.name} is not fitted")
        return self.forest_.predict(features) if len(features) else np.zeros(0, np.int64)

    def _complete(self, frame: Frame, camera: CameraParams, *, scores: bool = False) -> FrameCompletion:
        from nyud.baselines.geometry.pointcloud import frame_depth
        from nyud.baselines.geometry.scene import analyse_frame

        geometry = analyse_frame(frame, camera)
        return complete_frame(frame_depth(frame), camera.rgb, geometry, self._classify, self.config.pipeline(),
                              internal_probability=self._internal_probability if scores else None)

    def _internal_probability(self, features: np.ndarray) -> np.ndarray:
        """The forest's probability of ``internal`` per plane (0 if it never saw one)."""
        if not len(features):
            return np.zeros(0)
        proba = self.forest_.predict_proba(features)
        where = np.flatnonzero(self.forest_.classes_ == PLANE_CLASSES.index("internal"))
        return proba[:, where[0]] if where.size else np.zeros(len(features))

    def state(self) -> dict:
        # the artifact stores the forest as skops bytes (nyud.baselines.serialization)
        return {"forest": self.forest_, "training_planes": dict(self.training_planes_)}

    def set_state(self, state: dict) -> None:
        self.forest_ = state["forest"]
        self.training_planes_ = {str(k): int(v) for k, v in state["training_planes"].items()}


def _info(result: FrameCompletion) -> dict:
    return {**result.info, "plane_classes": [PLANE_CLASSES[k] for k in result.plane_classes]}


class CompletionVisible(_ExtentPipeline):
    name = "completion-visible"
    task = "completion"
    summary = "observed occupied cells of the one-frame TSDF (no completion; the reference)"

    def predict(self, frame, *, camera, regions=None) -> FramePrediction:
        result = self._complete(frame, camera)
        return FramePrediction(occupancy=result.visible, info=_info(result))


class CompletionSupportExtrusion(_ExtentPipeline):
    name = "completion-support-extrusion"
    task = "completion"
    summary = "observed cells + detected internal horizontal surfaces extruded to the floor (ours, after Guo & Hoiem)"

    def predict(self, frame, *, camera, regions=None) -> FramePrediction:
        result = self._complete(frame, camera)
        return FramePrediction(occupancy=result.extrusion, info=_info(result))


class CompletionSupportScores(_ExtentPipeline):
    name = "completion-support-scores"
    task = "completion"
    #: Table 8.1 scores this map at that method's false-positive rate (nyud.reproduce)
    matched_fpr_of = "completion-ccrf"
    summary = ("score map: observed cells 1, horizontal surfaces extruded to the floor with the "
               "forest's internal-surface probability, decaying off their footprint (ours, after "
               "Guo & Hoiem's heat map; Table 8.1 compares it at completion-ccrf's FPR)")

    def predict(self, frame, *, camera, regions=None) -> FramePrediction:
        result = self._complete(frame, camera, scores=True)
        return FramePrediction(scores=result.extrusion_scores, info=_info(result))


class CompletionCCRF(_ExtentPipeline):
    name = "completion-ccrf"
    task = "completion"
    summary = "thesis ch.8 on one frame: Hough planes, RF classes, CCRF room boundary and plane extension"

    def predict(self, frame, *, camera, regions=None) -> FramePrediction:
        result = self._complete(frame, camera)
        return FramePrediction(occupancy=result.completed, info=_info(result))


def image_support_extent(result: FrameCompletion, rotation: np.ndarray, floor_height: float, intrinsics,
                         shape: tuple[int, int]) -> np.ndarray:
    """Pixels whose ray meets the completed floor or a completed internal surface below the camera.

    The ray of pixel ``(u, v)`` is ``R K^-1 [u, v, 1]`` in the room frame (camera at height
    ``-floor_height``); it meets the horizontal plane at height ``h`` at ``t = (h - c_z) / d_z``
    (``t > 0``), and the pixel counts when that point lies inside the completed extent.
    """
    h, w = shape
    v, u = np.mgrid[:h, :w].astype(np.float64)
    rays = np.stack([(u - intrinsics.cx) / intrinsics.fx, (v - intrinsics.cy) / intrinsics.fy,
                     np.ones_like(u)], axis=-1) @ np.asarray(rotation, np.float64).T
    cam_z = -float(floor_height)
    extent = np.zeros(shape, dtype=bool)
    surfaces = [(0.0, result.floor_cover)] + [(e.height, e.covers) for e in result.plane_extents]
    for height, covers in surfaces:
        if height >= cam_z:
            continue
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (height - cam_z) / rays[..., 2]
        ok = np.isfinite(t) & (t > 0)
        xy = np.where(ok[..., None], rays[..., :2] * t[..., None], 0.0)
        extent |= ok & covers(xy)
    return extent


class ExtentCCRFPlanes(_ExtentPipeline):
    name = "extent-ccrf-planes"
    task = "extent"
    summary = "support extent from the CCRF-completed floor plan and extended horizontal surfaces"

    def predict(self, frame, *, camera, regions=None) -> FramePrediction:
        from nyud.baselines.geometry.pointcloud import frame_depth
        from nyud.baselines.geometry.scene import analyse_frame

        geometry = analyse_frame(frame, camera)
        result = complete_frame(frame_depth(frame), camera.rgb, geometry, self._classify, self.config.pipeline())
        mask = image_support_extent(result, geometry.alignment.rotation, geometry.floor_height, camera.rgb,
                                    geometry.valid.shape)
        return FramePrediction(labels=mask.astype(np.uint16), info={**_info(result), "extent_pixels": int(mask.sum())})
