"""The ECCV'12 code's feature and classifier settings (issue 16): convolution dense SIFT on the
reference grid, non-negative lasso codes, the spherical normal-histogram pyramid (Table 7.2 A4)
and softmax regression by mini-batch SGD, each against a direct evaluation of its definition."""

from __future__ import annotations

import numpy as np
import pytest

from nyud.baselines.features.sift import (
    SiftCodebook,
    cell_offsets,
    convolution_sift,
    nonnegative_lasso,
    orientation_channels,
    sample_grid,
)


def test_sample_grid_is_the_reference_grid():
    pts = sample_grid(480, 640, margin=15, stride=10)
    # 1-based 16:10:624 (cols) and 16:10:464 (rows) -> 61 x 45 points
    assert len(pts) == 61 * 45
    assert pts[:, 0].min() == 15 and pts[:, 0].max() == 455
    assert pts[:, 1].min() == 15 and pts[:, 1].max() == 615
    assert set(np.diff(np.unique(pts[:, 1]))) == {10}


def test_convolution_sift_equals_the_direct_cell_sums():
    rng = np.random.default_rng(3)
    img = rng.uniform(0, 1, (70, 80)).astype(np.float32)
    points = np.array([[30, 35], [25, 40], [40, 44]])
    got = convolution_sift(img, points, patch=40)
    channels = orientation_channels(img)
    width = 40 / 4
    rr, cc = np.mgrid[0:70, 0:80]
    expected = []
    for r, c in points:
        cells = []
        for dy in np.rint(cell_offsets(40)):
            for dx in np.rint(cell_offsets(40)):
                wy = np.maximum(0, 1 - np.abs(rr - (r + dy)) / width)
                wx = np.maximum(0, 1 - np.abs(cc - (c + dx)) / width)
                cells.append([(channels[a] * wy * wx).sum() for a in range(8)])
        v = np.array(cells).ravel() + 0.1
        expected.append(v / np.linalg.norm(v))
    np.testing.assert_allclose(got, np.array(expected), rtol=1e-4, atol=1e-6)


def test_orientation_channel_of_a_vertical_edge_is_along_x():
    img = np.zeros((40, 40), np.float32)
    img[:, 20:] = 1.0                           # brightness grows along +x
    ch = orientation_channels(img)
    at_edge = ch[:, 20, 18:22].sum(axis=1)
    # the filters correlate (as MATLAB's filter2), so a rise along +x reads theta = pi
    assert np.argmax(at_edge) == 4
    assert at_edge[0] == pytest.approx(0.0, abs=1e-6)      # the opposite direction gets nothing
    assert at_edge[2] == pytest.approx(0.0, abs=1e-6) and at_edge[6] == pytest.approx(0.0, abs=1e-6)


def test_nonnegative_lasso_matches_scikit_learn():
    from sklearn.linear_model import Lasso

    rng = np.random.default_rng(0)
    atoms = np.abs(rng.normal(size=(40, 32)))
    atoms /= np.linalg.norm(atoms, axis=1, keepdims=True)
    x = np.abs(rng.normal(size=(7, 32)))
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    idx, coef = nonnegative_lasso(x, atoms, 0.05, add=3)
    for i in range(len(x)):
        ref = Lasso(alpha=0.05 / 32, positive=True, fit_intercept=False, tol=1e-12, max_iter=200000)
        ref.fit(atoms.T, x[i])
        full = np.zeros(40)
        np.add.at(full, idx[i], coef[i])
        np.testing.assert_allclose(full, ref.coef_, atol=1e-6)
        assert (full >= 0).all()


def test_lasso_sum_pooling_is_l1_normalised_per_region():
    atoms = np.eye(4, 8, dtype=np.float32)
    book = SiftCodebook(atoms=atoms, coding="lasso", lam=0.1, pooling="sum")
    desc = np.zeros((3, 8), np.float32)
    desc[0, 0], desc[1, 1], desc[2, 0] = 1.0, 0.5, 0.3
    bag = book.pool(np.array([1, 1, 2]), desc, 2)
    # orthonormal atoms: the code is max(0, x_k - lam): region 1 = [0.9, 0.4] -> / 1.3
    np.testing.assert_allclose(bag[0], [0.9 / 1.3, 0.4 / 1.3, 0, 0], atol=1e-6)
    np.testing.assert_allclose(bag[1], [1.0, 0, 0, 0], atol=1e-6)


def test_spherical_pyramid_hand_case_and_batched_form():
    from nyud.baselines.features.regions import spherical_normal_pyramid, spherical_pyramid_blocks

    # a floor patch (normals up) under a wall patch (normals along +x): 2 x 3 cells x (5 + 8)
    up = np.tile([0.0, 0.0, 1.0], (10, 1))
    side = np.tile([1.0, 0.0, 0.0], (10, 1))
    pts = np.column_stack([np.linspace(0, 1, 20), np.zeros(20), np.r_[np.zeros(10), np.linspace(0.5, 1.0, 10)]])
    f = spherical_normal_pyramid(np.vstack([up, side]), pts)
    assert f.shape == (78,)
    whole = f[:13]
    np.testing.assert_allclose(whole[:5], [0.5, 0, 0.5, 0, 0])       # inclination 0 and pi / 2
    np.testing.assert_allclose(whole[5:], [1, 0, 0, 0, 0, 0, 0, 0])  # azimuth 0 for both
    lower, upper = f[13:26], f[26:39]
    np.testing.assert_allclose(lower[:5], [1, 0, 0, 0, 0])           # the lower half is the floor
    np.testing.assert_allclose(upper[:5], [0, 0, 1, 0, 0])

    rng = np.random.default_rng(1)
    labels = rng.integers(0, 4, 300)
    normals = rng.normal(size=(300, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    points = rng.normal(size=(300, 3))
    sign = np.where(rng.uniform(size=300) < 0.5, -1.0, 1.0)
    batched = spherical_pyramid_blocks(labels, 3, normals, points, sign)
    for r in range(1, 4):
        sel = labels == r
        np.testing.assert_allclose(batched[r - 1], spherical_normal_pyramid(normals[sel] * sign[sel, None], points[sel]),
                                   atol=1e-9)


def test_softmax_sgd_one_full_batch_update_is_the_equation():
    from nyud.baselines.learning.softmax_sgd import SoftmaxSGD

    x = np.array([[0.0, 1.0], [1.0, 0.0], [2.0, 2.0], [3.0, 1.0]])
    y = np.array([1, 2, 2, 3])
    model = SoftmaxSGD(eta=0.1, updates=1, batch=4).fit(x, y)
    z = (x - x.mean(axis=0)) / x.std(axis=0)
    onehot = np.eye(3)[[0, 1, 1, 2]]
    # from W = 0 the softmax is uniform: W1 = -eta * z^T (1/3 - Y), b1 = -eta * sum(1/3 - Y)
    np.testing.assert_allclose(model.coef_, -0.1 * z.T @ (1 / 3 - onehot), atol=1e-12)
    np.testing.assert_allclose(model.intercept_, -0.1 * (1 / 3 - onehot).sum(axis=0), atol=1e-12)


def test_softmax_sgd_learns_separable_classes_and_imputes_missing_features():
    from nyud.baselines.learning.softmax_sgd import SoftmaxSGD

    rng = np.random.default_rng(0)
    x = np.vstack([rng.normal(-2, 0.5, (50, 3)), rng.normal(2, 0.5, (50, 3))])
    y = np.r_[np.zeros(50, int), np.ones(50, int)]
    model = SoftmaxSGD(eta=1e-3, updates=500, batch=10).fit(x, y)
    assert (model.predict(x) == y).mean() > 0.97
    p = model.predict_proba(np.array([[np.nan, np.nan, np.nan]]))
    assert p.sum() == pytest.approx(1.0)
    assert 0.2 < p[0, 0] < 0.8                  # a region without features is no sure thing
