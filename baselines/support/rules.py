"""The rule-based comparison methods of Table 7.3 (thesis section 7.3.1).

Image-plane rules: a floor classifier assigns ``S_i = g``; otherwise a region completely
surrounded by another region in the image plane is supported from behind by it (the smaller
region is the supported one); otherwise the region directly below it supports it from below.

Structure-class rules: a structure classifier predicts each region's class; floor regions get
``S_i = g``; furniture and structure are supported from below by the nearest floor region; props
from below by the region directly beneath them in the image plane.

In both, a region with no candidate (nothing below it in the image; no floor region) is
assigned the hidden floor (supporter -1), the only supporter left.
"""

from __future__ import annotations

import numpy as np

from nyud.baselines.support import FURNITURE, GROUND, PROP, STRUCTURE
from nyud.baselines.support.features import FrameFeatures
from nyud.baselines.support.labels import HIDDEN


def image_plane_rules(ff: FrameFeatures, floor_prob: np.ndarray, threshold: float = 0.5) -> list[tuple[int, int]]:
    """Per region ``(supporter, type)`` by the image-plane rules (``(0, 0)`` = ground)."""
    out = []
    for i in range(ff.n_regions):
        if floor_prob[i] >= threshold:
            out.append((0, 0))
        elif ff.surrounded_by[i] > 0:
            out.append((int(ff.surrounded_by[i]), 2))
        elif ff.below[i] > 0:
            out.append((int(ff.below[i]), 1))
        else:
            out.append((HIDDEN, 1))
    return out


def box_distance(box_min: np.ndarray, box_max: np.ndarray) -> np.ndarray:
    """``(R, R)`` Euclidean distances between axis-aligned 3D boxes (0 where they overlap): the
    vertical and horizontal gaps of :func:`nyud.baselines.geometry.regions3d.box_gaps` combined."""
    from nyud.baselines.geometry.regions3d import box_gaps

    vertical, horizontal = box_gaps(box_min, box_max)
    return np.hypot(vertical, horizontal)


def structure_class_rules(ff: FrameFeatures, structure: np.ndarray) -> list[tuple[int, int]]:
    """Per region ``(supporter, type)`` by the structure-class rules, given predicted classes 1..4."""
    floors = np.flatnonzero((structure == GROUND) & ff.has_depth)
    dist = box_distance(np.nan_to_num(ff.box_min), np.nan_to_num(ff.box_max))
    out = []
    for i in range(ff.n_regions):
        cls = int(structure[i])
        if cls == GROUND:
            out.append((0, 0))
        elif cls in (FURNITURE, STRUCTURE):
            cand = floors[floors != i]
            if cand.size and ff.has_depth[i]:
                out.append((int(cand[np.argmin(dist[i, cand])]) + 1, 1))
            else:
                out.append((HIDDEN, 1))
        elif cls == PROP and ff.below[i] > 0:
            out.append((int(ff.below[i]), 1))
        else:
            out.append((HIDDEN, 1))
    return out
