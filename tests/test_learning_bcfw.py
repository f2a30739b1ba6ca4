"""BCFW structured SVM (baselines/learning/bcfw.py) on a multiclass model: a unary-only SSVM is a
Crammer-Singer multiclass SVM, so scikit-learn's liblinear solver is an independent reference."""

from __future__ import annotations

import numpy as np
import pytest

from nyud.baselines.inference.result import SolveResult
from nyud.baselines.learning.bcfw import (
    BCFWConfig,
    DaskOracles,
    SerialOracles,
    bcfw_lambda,
    fit_bcfw,
)


class Multiclass:
    """φ(x, y) = e_y ⊗ x, Δ = [y ≠ ŷ]; oracles by enumeration of the K classes."""

    def __init__(self, n_classes: int, dim: int) -> None:
        self.k, self.d = n_classes, dim

    def joint_feature(self, x, y):
        out = np.zeros((self.k, self.d))
        out[int(y)] = x
        return out.ravel()

    def loss(self, y_true, y_pred):
        return float(int(y_true) != int(y_pred))

    def scores(self, x, w):
        return w.reshape(self.k, self.d) @ x

    def loss_augmented(self, x, y_true, w):
        s = self.scores(x, w) + (np.arange(self.k) != int(y_true))
        y = int(np.argmax(s))
        return SolveResult(np.array(y), float(s[y]), float(s[y]), "optimal", 0, 0.0)

    def predict(self, x, w):
        return int(np.argmax(self.scores(x, w)))


def separable(n=24, k=3, d=4, seed=0):
    rng = np.random.default_rng(seed)
    centres = 4.0 * np.eye(k, d)
    y = np.arange(n) % k
    X = centres[y] + 0.3 * rng.standard_normal((n, d))
    return list(X), list(y)


def primal_objective(model, X, Y, w, C):
    """Eq. 5.13 at w: ½‖w‖² + (C/n) Σ_i max_y [Δ + w·φ(x_i, y)] − w·φ(x_i, y_i)."""
    slack = [max(model.loss(y, c) + w @ model.joint_feature(x, c) for c in range(model.k))
             - w @ model.joint_feature(x, y) for x, y in zip(X, Y)]
    return 0.5 * w @ w + C / len(X) * sum(slack)


def test_separable_problem_zero_training_loss_gap_decreases():
    X, Y = separable()
    model = Multiclass(3, 4)
    seen = []
    result = fit_bcfw(model, X, Y, BCFWConfig(slack_weight=10.0, max_passes=100, gap_tolerance=1e-3),
                      progress=seen.append)
    assert result.status == "converged"
    assert [r.gap for r in seen] == [r.gap for r in result.trace]  # reported as they happen
    assert [model.predict(x, result.w) for x in X] == [int(y) for y in Y]
    gaps = [r.gap for r in result.trace]
    duals = [r.dual for r in result.trace]
    assert min(gaps) >= -1e-12
    assert gaps[-1] <= 1e-3 < gaps[0]
    assert all(b >= a - 1e-12 for a, b in zip(duals, duals[1:]))  # BCFW never lowers the dual
    assert result.gap >= -1e-12  # the averaged iterate's own certificate
    assert result.inexact_oracles == 0


def test_matches_crammer_singer_svm():
    """BCFW's optimum of eq. 5.13 equals liblinear's Crammer-Singer SVM (C_cs = C / n)."""
    from sklearn.svm import LinearSVC

    rng = np.random.default_rng(3)
    X = list(rng.standard_normal((30, 3)))  # not separable: slack is active
    Y = list(rng.integers(0, 3, 30))
    C = 2.0
    model = Multiclass(3, 3)
    result = fit_bcfw(model, X, Y, BCFWConfig(slack_weight=C, max_passes=400, gap_tolerance=1e-7,
                                              averaging=False))
    svc = LinearSVC(multi_class="crammer_singer", fit_intercept=False, C=C / len(X), tol=1e-10,
                    max_iter=200000).fit(np.array(X), np.array(Y))
    ours = primal_objective(model, X, Y, result.w, C)
    ref = primal_objective(model, X, Y, svc.coef_.ravel(), C)
    assert result.status == "converged"
    assert ours == pytest.approx(ref, rel=1e-4, abs=1e-6)
    # the reported primal is eq. 5.13 divided by C (the BCFW paper's scale)
    assert result.primal == pytest.approx(ours / C, rel=1e-9)


def test_weighted_average_equals_its_definition():
    X, Y = separable(n=9)
    model = Multiclass(3, 4)
    iterates, averages = [], []
    fit_bcfw(model, X, Y, BCFWConfig(slack_weight=5.0, max_passes=3, gap_tolerance=0.0),
             callback=lambda k, w, w_avg: (iterates.append(w.copy()), averages.append(w_avg.copy())))
    for K in (1, 2, 5, len(iterates)):
        definition = 2.0 / (K * (K + 1)) * sum(t * iterates[t - 1] for t in range(1, K + 1))
        np.testing.assert_allclose(averages[K - 1], definition, rtol=1e-12, atol=1e-15)


def test_lambda_conversion_and_batches():
    assert bcfw_lambda(4.0) == 0.25
    X, Y = separable(n=12)
    model = Multiclass(3, 4)
    cfg = BCFWConfig(slack_weight=10.0, max_passes=150, gap_tolerance=1e-3, averaging=False)
    exact = fit_bcfw(model, X, Y, cfg)
    batched = fit_bcfw(model, X, Y, BCFWConfig(**{**vars(cfg), "batch_size": len(X)}))
    assert exact.status == batched.status == "converged"
    # both certify the same optimum: primal values within the gaps of each other
    assert abs(exact.primal - batched.primal) <= exact.gap + batched.gap
    assert batched.oracle_calls < exact.oracle_calls * 2


def test_dask_oracles_identical_to_serial():
    from dask.distributed import Client

    X, Y = separable(n=8)
    model = Multiclass(3, 4)
    cfg = BCFWConfig(slack_weight=3.0, max_passes=4, gap_tolerance=0.0, batch_size=4)
    serial = fit_bcfw(model, X, Y, cfg, oracles=SerialOracles(model, X, Y))
    with Client(processes=False, n_workers=1, threads_per_worker=2, dashboard_address=None) as client:
        parallel = fit_bcfw(model, X, Y, cfg, oracles=DaskOracles(model, X, Y, client))
    np.testing.assert_array_equal(serial.w, parallel.w)
    assert [r.gap for r in serial.trace] == [r.gap for r in parallel.trace]
