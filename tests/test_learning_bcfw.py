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


def test_warm_start_same_optimum_fewer_passes_and_spread():
    """A dual point is λ- and n-free (DualState): a run warm-started from another slack weight's
    state, or from a subset's state spread over all blocks, certifies the same optimum as a cold
    start (primal values within the two gaps) and starts with a valid gap (≥ 0)."""
    from nyud.baselines.learning.bcfw import DualState

    rng = np.random.default_rng(5)
    X = list(rng.standard_normal((20, 3)))
    Y = list(rng.integers(0, 3, 20))
    model = Multiclass(3, 3)
    cfg = BCFWConfig(slack_weight=10.0, max_passes=300, gap_tolerance=1e-3, averaging=False)
    cold = fit_bcfw(model, X, Y, cfg)
    first = fit_bcfw(model, X, Y, BCFWConfig(**{**vars(cfg), "slack_weight": 1.0}))
    warm = fit_bcfw(model, X, Y, cfg, start=first.state)
    assert cold.status == warm.status == "converged" and warm.warm_start and not cold.warm_start
    assert abs(cold.primal - warm.primal) <= cold.gap + warm.gap
    assert warm.passes < cold.passes
    assert warm.trace[0].gap >= -1e-12 and warm.trace[0].dual > 0  # a dual-feasible start
    # the state reproduces the weights: w = Σ_i Ψ_i / (λ n)
    np.testing.assert_allclose(warm.state.psi.sum(axis=0) / (bcfw_lambda(10.0) * len(X)), warm.w_last,
                               rtol=1e-9, atol=1e-12)
    # a subset's state spread over all blocks (the others at the ground-truth corner)
    part = fit_bcfw(model, X[:12], Y[:12], cfg)
    spread = part.state.spread(range(12), len(X))
    assert np.array_equal(spread.psi[:12], part.state.psi) and not spread.psi[12:].any()
    assert not spread.loss[12:].any()
    full = fit_bcfw(model, X, Y, cfg, start=spread)
    assert full.status == "converged" and abs(full.primal - cold.primal) <= full.gap + cold.gap
    assert np.array_equal(DualState.zeros(3, 2).psi, np.zeros((3, 2)))
    with pytest.raises(ValueError, match="blocks"):
        fit_bcfw(model, X, Y, cfg, start=DualState.zeros(3, 9))


def test_pass_records_count_oracle_cpu_and_each_finished_pass():
    X, Y = separable(n=6)
    model = Multiclass(3, 4)
    finished = []
    result = fit_bcfw(model, X, Y, BCFWConfig(slack_weight=2.0, max_passes=3, gap_tolerance=0.0, batch_size=2),
                      on_pass=finished.append)
    assert [r.epoch for r in finished] == [0, 1, 2]
    # the gap sweep (6 oracles) + the pass without its first batch (answered by the sweep)
    assert [r.oracle_calls for r in finished] == [6 + 4] * 3
    assert result.oracle_calls == 3 * 10 + 6 + 6  # + the last sweep + the averaged iterate's
    assert all(r.oracle_cpu_seconds >= 0 and r.seconds > 0 for r in finished)
    assert result.oracle_cpu_seconds >= sum(r.oracle_cpu_seconds for r in finished)
    report = result.report()
    assert report["trace"][0]["oracle_calls"] == 10 and report["warm_start"] is False


def test_resume_from_a_checkpoint_file_continues_exactly(tmp_path):
    """A run stopped after pass j and resumed from its checkpoint file (npz, no pickles) ends
    with the same iterates, averages, dual point, trace and counts as the run never stopped."""
    from nyud.baselines.learning.bcfw import load_checkpoint, save_checkpoint

    rng = np.random.default_rng(3)
    X, Y = list(rng.standard_normal((15, 3))), list(rng.integers(0, 3, 15))
    model = Multiclass(3, 3)
    cfg = BCFWConfig(slack_weight=5.0, max_passes=6, gap_tolerance=0.0, batch_size=2, seed=4)
    saved = []
    whole = fit_bcfw(model, X, Y, cfg, checkpoint=saved.append)
    assert [c.epoch for c in saved] == list(range(1, 7)) and saved[-1].k == whole.block_updates
    path = tmp_path / "pass-2.npz"
    save_checkpoint(path, saved[1])
    back = load_checkpoint(path)
    assert back.epoch == 2 and back.rng_state == saved[1].rng_state and back.trace == saved[1].trace
    resumed = fit_bcfw(model, X, Y, cfg, resume=back)
    np.testing.assert_array_equal(resumed.w, whole.w)
    np.testing.assert_array_equal(resumed.w_last, whole.w_last)
    np.testing.assert_array_equal(resumed.state.psi, whole.state.psi)
    np.testing.assert_array_equal(resumed.state.loss, whole.state.loss)
    assert [(r.epoch, r.primal, r.dual, r.gap) for r in resumed.trace] == \
        [(r.epoch, r.primal, r.dual, r.gap) for r in whole.trace]
    assert (resumed.passes, resumed.block_updates, resumed.oracle_calls, resumed.gap) == \
        (whole.passes, whole.block_updates, whole.oracle_calls, whole.gap)
    assert resumed.seconds >= back.seconds  # the stopped segment's time is counted
    # a checkpoint of another problem is refused
    with pytest.raises(ValueError, match="slack weight"):
        fit_bcfw(model, X, Y, BCFWConfig(**{**vars(cfg), "slack_weight": 1.0}), resume=back)
    with pytest.raises(ValueError, match="blocks"):
        fit_bcfw(model, X[:5], Y[:5], cfg, resume=back)


def test_a_corrupt_checkpoint_names_its_file(tmp_path):
    from nyud.baselines.learning.bcfw import load_checkpoint
    from nyud.errors import UserError

    bad = tmp_path / "pass-1.npz"
    bad.write_bytes(b"PK\x03\x04 not a zip")
    with pytest.raises(UserError) as err:
        load_checkpoint(bad)
    assert "pass-1.npz" in str(err.value)
    other = tmp_path / "other.npz"
    np.savez(other, meta=np.array('{"schema": "something-else"}'), w=np.zeros(2), w_avg=np.zeros(2),
             w_blocks=np.zeros((1, 2)), ell_blocks=np.zeros(1))
    with pytest.raises(UserError, match="schema"):
        load_checkpoint(other)
