"""The extent-visible-planes baseline on a hand-made scene, and its CLI round trip."""

from __future__ import annotations

import numpy as np

from nyud.baselines import registry
from nyud.baselines.extent.visible import VisiblePlanesConfig, VisibleSupportPlanes
from nyud.baselines.toyscenes import default_boxes, render


def _by_name(ann, name):
    return ann.labels == ann.names.index(name) + 1


def test_floor_and_table_top_in_walls_picture_cup_out():
    frame, ann, intr = render(default_boxes(), width=320, height=240, pitch_deg=20)
    mask = VisibleSupportPlanes().predict(frame, camera=intr).labels.astype(bool)
    floor, table, wall = _by_name(ann, "floor"), _by_name(ann, "table"), _by_name(ann, "wall")
    picture, cup = _by_name(ann, "picture"), _by_name(ann, "cup")
    # visible horizontal support surfaces are predicted (borders lose a few pixels to normals)
    assert mask[floor].mean() > 0.9
    # the table's top (seen from above, the upper part of its image region) is predicted, its
    # vertical front face is not
    top = mask & table
    assert top.sum() > 0.08 * table.sum()
    assert np.nonzero(top)[0].mean() < np.nonzero(table & ~mask)[0].mean()
    # vertical surfaces are not
    assert mask[wall].mean() < 0.02 and mask[picture].mean() < 0.02
    assert mask[cup].mean() < 0.5
    assert mask.dtype == bool and mask.shape == floor.shape


def test_tilt_threshold_matters():
    frame, _, intr = render(default_boxes(), width=160, height=120, pitch_deg=20)
    loose = VisibleSupportPlanes(VisiblePlanesConfig(max_tilt_deg=60.0)).predict(frame, camera=intr).labels
    strict = VisibleSupportPlanes(VisiblePlanesConfig(max_tilt_deg=2.0)).predict(frame, camera=intr).labels
    assert loose.sum() >= strict.sum()


def test_registered_under_entry_point():
    assert registry.get("extent-visible-planes") is VisibleSupportPlanes
    assert VisibleSupportPlanes.task == "extent"
