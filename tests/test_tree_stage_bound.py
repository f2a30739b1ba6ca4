"""Figure 5.4's per-stage scores of the ``tree`` task on a hand-made tree, computed by hand.

Image: one row of 8 pixels. Ground truth ``g1 = px 0-3``, ``g2 = px 4-5``, ``g3 = px 6-7``
(weights 4/8, 2/8, 2/8). Leaves ``L0 = px 0-1``, ``L1 = px 2``, ``L2 = px 3-4`` (straddles g1 and
g2, one pixel each), ``L3 = px 5``, ``L4 = px 6``, ``L5 = px 7``. Stage 1: ``A = L0+L1`` and
``B = L4+L5``; stage 2: ``C = A+L2+L3`` (a merge across the g1/g2 edge); stage 3: the root
``D = C+B``.
"""

from __future__ import annotations

import numpy as np
import pytest

from nyud.metrics.cub import SegmentationTree, coverage_upper_bound
from nyud.metrics.tasks.tree import (
    StageRow,
    oracle_grouping_coverage,
    stage_curves,
    tree_above_stage,
)

TARGET = np.array([[1, 1, 1, 1, 2, 2, 3, 3]])
LEAF = np.array([[0, 0, 1, 2, 2, 3, 4, 5]])
#        L0 L1 L2 L3 L4 L5  A  B  C  D
PARENT = [6, 6, 8, 8, 7, 7, 8, 9, 9, -1]
STAGE = np.array([0, 0, 0, 0, 0, 0, 1, 1, 2, 3])

# Oracle (each region joins its majority ground-truth region; L2's tie goes to g1, the first id):
#   stages 0-1: groups px 0-4 | px 5 | px 6-7 -> g1 4/5, g2 max(1/6, 1/2) = 1/2, g3 1
#               (4*.8 + 2*.5 + 2*1) / 8 = 0.775
#   stage 2:    C (px 0-5) -> g1, B -> g3: g1 4/6, g2 2/6, g3 1 -> (8/3 + 2/3 + 2) / 8 = 2/3
#   stage 3:    D alone: g1 4/8, g2 2/8, g3 2/8 -> (2 + .5 + .5) / 8 = 0.375
ORACLE = [0.775, 0.775, 2 / 3, 0.375]
# Best complete cut using the regions of stage s and coarser:
#   stage 0-1: {A, L2, L3, B}: g1 A 3/4, g2 L3 1/2, g3 B 1 -> (3 + 1 + 2) / 8 = 0.75
#              (beats {C, B} = 2/3, {L0, L1, L2, L3, B} = 5/8 + ... = (2 + 1 + 2) / 8, {D})
#   stage 2:   {C, B} = 2/3 (beats {D});   stage 3: {D} = 0.375
TREE_CUB = [0.75, 0.75, 2 / 3, 0.375]
# The stage's partition itself: leaves (2 + 1 + 1) / 8, then {A, L2, L3, B}, {C, B}, {D}
COVERAGE = [0.5, 0.75, 2 / 3, 0.375]


def test_stage_bounds_equal_the_hand_computation():
    tree = SegmentationTree(LEAF, np.array(PARENT))
    for s in range(4):
        above = tree_above_stage(tree, STAGE, s)
        assert oracle_grouping_coverage(above.leaf_map, TARGET) == pytest.approx(ORACLE[s], abs=1e-12)
        assert coverage_upper_bound(above, TARGET).score == pytest.approx(TREE_CUB[s], abs=1e-12)
    # the partitions: 6 leaves, then 4, 2, 1 regions, each a union of the stage's nodes
    assert [tree_above_stage(tree, STAGE, s).leaves.size for s in range(4)] == [6, 4, 2, 1]
    # kept nodes keep their order: B (node 7) becomes 0, C (node 8) 1
    assert np.array_equal(tree_above_stage(tree, STAGE, 2).leaf_map, [[1, 1, 1, 1, 1, 1, 0, 0]])
    assert tree_above_stage(tree, STAGE, 1).num_nodes == 6  # A, L2, L3, B + C + D


def test_oracle_leaves_mostly_unlabelled_regions_alone():
    # px 0-3 unlabelled (0): region 1 (px 2-5) is half labelled -> joins g2; region 0 stays alone
    target = np.array([[0, 0, 0, 0, 2, 2, 2, 2]])
    part = np.array([[0, 0, 1, 1, 1, 1, 2, 2]])
    # groups: {1, 2} -> g2: IoU(px 4-7, px 2-7) = 4/6
    assert oracle_grouping_coverage(part, target) == pytest.approx(4 / 6)
    assert oracle_grouping_coverage(part, target, min_labelled=0.75) == pytest.approx(2 / 4)


def test_stage_curves_average_images_and_carry_the_last_stage():
    a = [StageRow(0, 0.9, 0.8, 0.5, 10, 10), StageRow(2, 0.7, 0.6, 0.6, 3, 13)]
    b = [StageRow(0, 0.5, 0.4, 0.3, 6, 6)]
    curves = stage_curves([a, b])
    assert curves["cub_by_stage"] == {"0": pytest.approx(0.7), "2": pytest.approx(0.6)}
    assert curves["tree_cub_by_stage"]["2"] == pytest.approx(0.5)
    assert curves["segments_by_stage"] == {"0": 8.0, "2": 4.5}
    assert curves["regions_by_stage"]["2"] == 9.5
