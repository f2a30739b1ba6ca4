"""Exemplar subselection (§6.1.1): the cardinality tree cut against brute force, the model's
joint feature against the score it defines, and BCFW training on a hand-made set."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from nyud.baselines.inference.cardinality_cut import CardinalityCutProblem, solve_cardinality_cut
from nyud.baselines.instance.subselection import SubselectionInput, SubselectionModel
from nyud.baselines.learning.bcfw import BCFWConfig, fit_bcfw

PARENT = np.array([4, 4, 5, 5, 6, 6, -1])  # four leaves, two merges, a root


def _brute(pb):
    best, arg = -np.inf, None
    for y in itertools.product(range(pb.num_classes + 1), repeat=pb.num_nodes):
        v = pb.score(np.array(y))
        if v > best:
            best, arg = v, np.array(y)
    return best, arg


@pytest.mark.parametrize("solver", ["highs", "cp-sat"])
@pytest.mark.parametrize("reduce", [True, False])
@pytest.mark.parametrize("seed,complete", [(0, False), (1, False), (2, True), (3, True)])
def test_cardinality_cut_matches_enumeration(seed, complete, reduce, solver):
    rng = np.random.default_rng(seed)
    pb = CardinalityCutProblem(PARENT, rng.normal(size=(7, 2)), rng.normal(size=(2, 3)),
                               rng.normal(size=7) * 0.3, complete=complete)
    res = solve_cardinality_cut(pb, reduce=reduce, solver=solver)
    best, _ = _brute(pb)
    assert res.status == "optimal"
    assert res.energy == pytest.approx(best, abs=1e-6)
    assert res.bound >= best - 1e-6


def test_score_by_hand():
    pb = CardinalityCutProblem(np.array([2, 2, -1]), [[1.0, 2.0], [0.5, -1.0], [3.0, 0.0]],
                               [[0.0, -0.5, -2.0], [0.0, -0.25, -1.0]], [0.1, 0.2, 0.3])
    assert pb.score(np.array([2, 1, 0])) == pytest.approx(2.0 + 0.5 + 0.3 - 0.5 - 0.25)
    assert pb.score(np.array([1, 1, 0])) == pytest.approx(1.5 + 0.3 - 2.0 + 0.0)
    assert pb.score(np.array([1, 0, 1])) == -np.inf                              # two on a path
    assert CardinalityCutProblem(np.array([2, 2, -1]), np.zeros((3, 2)), np.zeros((2, 2)),
                                 complete=True).score(np.array([1, 0, 0])) == -np.inf  # leaf 1 uncovered


def test_joint_feature_gives_the_score_and_the_loss_augmented_score():
    rng = np.random.default_rng(0)
    model = SubselectionModel(num_classes=2, num_features=3, max_count=2)
    x = SubselectionInput(PARENT, rng.normal(size=(7, 3)))
    w = rng.normal(size=model.size)
    target = np.array([1, 2, 0, 0, 0, 0, 0])
    for y in ([0, 0, 0, 0, 0, 0, 1], [1, 1, 2, 0, 0, 0, 0], [0, 0, 0, 0, 2, 1, 0]):
        y = np.array(y)
        assert model.problem(x, w).score(y) == pytest.approx(w @ model.joint_feature(x, y))
        assert model.problem(x, w, target).score(y) == pytest.approx(
            w @ model.joint_feature(x, y) + model.loss(target, y))


def _image(rng):
    """Targets: node 4 (class 1) and nodes 2, 3 (class 2); features say so, with noise."""
    y = np.array([0, 0, 2, 2, 1, 0, 0])
    f = rng.normal(scale=0.2, size=(7, 3))
    f[y == 1, 0] += 1.0
    f[y == 2, 1] += 1.0
    f[y == 0, 2] += 1.0
    return SubselectionInput(PARENT, f), y


def test_bcfw_learns_the_subselection_targets():
    rng = np.random.default_rng(0)
    data = [_image(rng) for _ in range(4)]
    model = SubselectionModel(num_classes=2, num_features=3, max_count=3)
    res = fit_bcfw(model, [d[0] for d in data], [d[1] for d in data],
                   BCFWConfig(slack_weight=100.0, max_passes=15, gap_tolerance=1e-3))
    assert res.gap >= -1e-9
    test_x, test_y = _image(np.random.default_rng(1))
    np.testing.assert_array_equal(model.predict(test_x, res.w), test_y)


def _optima(pb):
    """Every optimal labelling of ``pb`` by enumeration (ties within 1e-9)."""
    vals = {y: pb.score(np.array(y)) for y in itertools.product(range(pb.num_classes + 1), repeat=pb.num_nodes)}
    best = max(vals.values())
    return best, [np.array(y) for y, v in vals.items() if v >= best - 1e-9]


@pytest.mark.parametrize("seed", range(12))
def test_reduction_keeps_every_optimum(seed):
    """The pre-solve reduction (class and subtree dominance under the cardinality steps) never
    removes a pair used by any brute-force optimum, and the reduced solve finds the optimum."""
    from nyud.baselines.inference.cardinality_cut import reduce_cardinality_cut

    rng = np.random.default_rng(100 + seed)
    complete = bool(seed % 3 == 0)
    # sparse, sometimes large cardinality steps and skewed scores so that the rules fire
    card = rng.normal(size=(2, 3)) * rng.choice([0.1, 1.0, 3.0])
    pb = CardinalityCutProblem(PARENT, rng.normal(size=(7, 2)) * 2 - 1, card,
                               rng.normal(size=7) * 0.5, complete=complete)
    red = reduce_cardinality_cut(pb)
    best, optima = _optima(pb)
    for y in optima:
        sel = np.flatnonzero(y > 0)
        assert red.allowed[sel, y[sel] - 1].all()
        assert not red.off[sel].any()
    for solver in ("highs", "cp-sat"):
        res = solve_cardinality_cut(pb, solver=solver)
        assert res.status == "optimal" and res.energy == pytest.approx(best, abs=1e-6)
        assert res.bound >= best - 1e-6


def test_reduction_fires_and_constant_cardinality_is_the_dp():
    """A hopeless node is fixed off; constant weights leave the A.3 DP (no CP-SAT)."""
    from nyud.baselines.inference.cardinality_cut import reduce_cardinality_cut

    s = np.array([[2.0, -5], [1.0, -5], [-9, -9], [-9, -9], [-9, -9], [-9, -9], [-9, -9]])
    pb = CardinalityCutProblem(PARENT, s, np.array([[0.0, 0.5, 0.2], [0.0, -0.1, -0.1]]))
    red = reduce_cardinality_cut(pb)
    assert red.off[2:].all() and not red.off[:2].any()
    assert red.allowed[0].tolist() == [True, False]
    flat = CardinalityCutProblem(PARENT, s, np.full((2, 3), 0.7))
    res = solve_cardinality_cut(flat)
    assert res.info["solver"] == "dp" and res.labels.tolist() == [1, 1, 0, 0, 0, 0, 0]
    assert res.energy == pytest.approx(_optima(flat)[0])
