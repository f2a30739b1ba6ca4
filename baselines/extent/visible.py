"""``extent-visible-planes``: the visible horizontal support surfaces, with no completion.

The reference point for extent reasoning (thesis chapter 8): a method that completes support
surfaces behind occluders (section 8.3) must beat predicting only what the camera sees. This
baseline predicts, for each pixel, "inside the support extent" when

1. its surface normal, in the gravity-aligned room frame of the geometry pass
   (:func:`nyud.baselines.geometry.scene.analyse_frame`), faces up within ``max_tilt_deg``
   (``n_z >= cos(max_tilt_deg)``): a horizontal surface seen from above, and
2. it lies at least ``below_camera`` below the camera (support surfaces one can stand things
   on are below the eye; this drops the ceiling's rare up-facing noise).

Nothing hidden is filled in, so its boundary-band error (section 8.5.1) measures how much of the
extent is occluded. It needs no training; ``fit`` only records the dataset.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nyud.baselines.geometry.scene import GeometryConfig, analyse_frame
from nyud.baselines.interface import Baseline, BaselineConfig, FramePrediction, TrainingSet
from nyud.camera import CameraParams
from nyud.records import Frame


@dataclass(frozen=True)
class VisiblePlanesConfig(BaselineConfig):
    #: largest angle between a support surface's normal and the up direction (degrees)
    max_tilt_deg: float = 10.0
    #: a support surface must lie at least this far below the camera (metres)
    below_camera: float = 0.1


def visible_support_mask(geometry, config: VisiblePlanesConfig) -> np.ndarray:
    """Pixels on up-facing surfaces below the camera (see the module docstring)."""
    cos_tilt = np.cos(np.radians(config.max_tilt_deg))
    with np.errstate(invalid="ignore"):
        facing_up = geometry.room_normals[..., 2] >= cos_tilt
        # room frame: the floor is at height 0 and the camera at -floor_height
        below = geometry.room_points[..., 2] <= -geometry.floor_height - config.below_camera
    return facing_up & below & geometry.valid


class VisibleSupportPlanes(Baseline):
    """Visible horizontal support surfaces, no completion (see the module docstring)."""

    name = "extent-visible-planes"
    task = "extent"
    summary = "visible up-facing surfaces below the camera; no completion"
    Config = VisiblePlanesConfig

    def fit(self, train: TrainingSet) -> None:
        """Nothing to learn."""

    def predict(self, frame: Frame, *, camera: CameraParams, regions=None) -> FramePrediction:
        geometry = analyse_frame(frame, camera, GeometryConfig())
        mask = visible_support_mask(geometry, self.config)
        return FramePrediction(labels=mask.astype(np.uint16), info={"extent_pixels": int(mask.sum())})

    def state(self) -> dict:
        return {}

    def set_state(self, state: dict) -> None:
        pass
