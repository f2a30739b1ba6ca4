"""Plane detection precision / recall against the synthetic planes' truth (issue 20, section 8.2)."""

import numpy as np

from nyud.baselines.extent.evaluate import (
    PlaneDetectionScore,
    match_planes,
    true_plane_components,
    true_plane_labels,
)


def test_true_plane_labels_assign_pixels_to_their_objects_nearest_face():
    # two pixels of object 1 on its faces z = 0 and x = 1, one of object 1 on neither (curved
    # part), one of object 2 (one face y = 2) on it, one background pixel
    ids = np.array([[1, 1, 1, 2, 0]])
    pts = np.array([[[0.3, 0.4, 0.004], [1.0, 0.2, 0.5], [0.5, 0.5, 0.5], [7.0, 2.0, 1.0], [0, 0, 0]]])
    planes = {1: np.array([[0, 0, 1, 0.0], [1, 0, 0, 1.0]]), 2: np.array([[0, 1, 0, 2.0]])}
    labels = true_plane_labels(ids, pts, planes)
    # faces numbered over objects in id order: object 1 -> 1, 2; object 2 -> 3
    assert labels.tolist() == [[1, 2, 0, 3, 0]]
    # a pixel 2 cm off its face is beyond the 1 cm tolerance
    pts[0, 0, 2] = 0.02
    assert true_plane_labels(ids, pts, planes)[0, 0] == 0


def test_true_plane_components_split_a_face_by_an_occluder_and_drop_small_parts():
    labels = np.zeros((6, 9), np.int32)
    labels[:, :4] = 5          # 24 pixels, left part of face 5
    labels[:, 5:] = 5          # 24 pixels, right part, split by column 4
    labels[0, 4] = 7           # a 1-pixel face
    comps = true_plane_components(labels, min_points=10)
    assert sorted(c.size for c in comps) == [24, 24]
    assert {tuple(np.unique(labels.ravel()[c])) for c in comps} == {(5,)}


def test_match_planes_is_one_to_one_by_iou():
    a, b = np.arange(0, 100), np.arange(100, 200)
    truth = [a, b]
    # a detection covering both true planes has IoU 0.5 with each: it matches one only
    both = np.arange(0, 200)
    score = match_planes([both], truth)
    assert score == PlaneDetectionScore(detected=1, true=2, matched=1)
    assert score.precision == 1.0 and score.recall == 0.5
    # exact detections match both; an extra spurious detection lowers precision
    score = match_planes([a, b, np.arange(300, 320)], truth)
    assert (score.matched, score.precision, score.recall) == (2, 2 / 3, 1.0)
    # IoU below 0.5 never matches: 40 of 100 pixels
    assert match_planes([np.arange(0, 40)], [a]).matched == 0
    # the better of two candidates for one true plane takes it
    score = match_planes([np.arange(0, 90), np.arange(0, 70)], [a])
    assert score.matched == 1 and score.detected == 2
