"""The joint model assembled from the two stages' weights (§6.2, §6.4), solved by MPLP on a hand-made scene."""

from __future__ import annotations

import numpy as np

from nyud.baselines.inference.mplp import MPLPConfig, solve_mplp
from nyud.baselines.instance.assignment import (
    PAIR_FEATURES,
    UNARY_FEATURES,
    AssignmentInput,
    AssignmentModel,
)
from nyud.baselines.instance.joint import instance_map, joint_problem
from nyud.baselines.instance.subselection import SubselectionInput, SubselectionModel

# 8 superpixels in a row; exemplar 0 = superpixels 0-3 (a class-1 object), 1 = 4-7 (class 2), 2 = root
SP = np.repeat(np.arange(8), 2)[None, :]
TRUTH = np.where(SP < 4, 1, 2)


def _scene():
    parent = np.array([2, 2, -1])
    f_ex = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])  # "looks like 1", "like 2", "mixed"
    sub = SubselectionModel(num_classes=2, num_features=3, max_count=2)
    wex = np.array([[1.0, -1.0, -1.0], [-1.0, 1.0, -1.0]])                  # class k likes feature k
    wcard = np.zeros((2, 3))
    w_sub = np.concatenate([wex.ravel(), wcard.ravel()])
    inside = np.zeros((8, 3))
    inside[:4, 0] = inside[4:, 1] = inside[:, 2] = 1.0
    feats = np.zeros((8, 3, len(UNARY_FEATURES)))
    feats[..., 0] = 1.0
    feats[..., 1] = inside
    asg = AssignmentModel(num_classes=2)
    wun = np.zeros((2, len(UNARY_FEATURES)))
    wun[:, 0], wun[:, 1] = -0.5, 1.0                                        # joining an exemplar you are inside pays
    edges = np.stack([np.arange(7), np.arange(1, 8)], axis=1)
    g = np.zeros((7, len(PAIR_FEATURES)))
    g[:, 0] = 1.0
    w_asg = np.concatenate([wun.ravel(), [0.2], np.zeros(len(PAIR_FEATURES) - 1)])
    return (SubselectionInput(parent, f_ex), sub, w_sub,
            AssignmentInput(feats, np.array([1, 2, 1]), edges, g), asg, w_asg)


def test_joint_model_recovers_the_scene_and_pruning_removes_labels():
    ex_in, sub, w_sub, px_in, asg, w_asg = _scene()
    pb = joint_problem(ex_in, sub, w_sub, px_in, asg, w_asg)
    assert pb.pixel_score.shape == (8, 1 + 3 * 2)
    res = solve_mplp(pb, MPLPConfig(max_passes=40))
    e = res.info["exemplar_labels"]
    np.testing.assert_array_equal(e, [1, 2, 0])
    assert np.isfinite(pb.score(e, res.labels))
    assert res.info["dual"] >= res.info["score"] - 1e-9
    regions, classes = instance_map(SP, pb, res.labels)
    np.testing.assert_array_equal(regions, TRUTH)
    assert classes == {1: 1, 2: 2}
    # pruning exemplar 1's class 2 leaves it nothing to be: only class 1 survives for it
    keep = np.array([[True, False], [True, False], [True, True]])
    pruned = joint_problem(ex_in, sub, w_sub, px_in, asg, w_asg, exemplar_keep=keep)
    assert pruned.pixel_score.shape[1] == 1 + 4
    res2 = solve_mplp(pruned, MPLPConfig(max_passes=40))
    assert res2.info["exemplar_labels"][1] != 2
    assert np.isfinite(pruned.score(res2.info["exemplar_labels"], res2.labels))
