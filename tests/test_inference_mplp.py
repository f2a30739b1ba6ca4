"""The joint exemplar model (eq. 6.9) and its MPLP solver (Appendix A) against brute force."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from nyud.baselines.inference.mplp import (
    JointExemplarEnergy,
    MPLPConfig,
    agreement_max_marginals,
    agreement_value,
    cardinality_max_marginals,
    potts_max_marginals,
    solve_mplp,
    tree_max_marginals,
)

NEG = -np.inf


def _on_one_path(parent, chosen):
    """Independent check of 6.12: walk up from every chosen node looking for a chosen ancestor."""
    for v in np.flatnonzero(chosen):
        a = parent[v]
        while a >= 0:
            if chosen[a]:
                return False
            a = parent[a]
    return True


@pytest.mark.parametrize("seed", range(6))
def test_tree_max_marginals_match_enumeration(seed):
    rng = np.random.default_rng(seed)
    parent = np.array([-1, 0, 0, 1, 1, -1] if seed % 2 else [-1, 0, 1, 1, 0, 4])
    s0, s1 = rng.normal(size=6), rng.normal(size=6)
    if seed == 2:
        s1[3] = NEG
    mm = np.full((6, 2), NEG)
    for f in itertools.product((0, 1), repeat=6):
        f = np.array(f)
        if not _on_one_path(parent, f.astype(bool)):
            continue
        v = np.where(f == 1, s1, s0).sum()
        for m in range(6):
            mm[m, f[m]] = max(mm[m, f[m]], v)
    np.testing.assert_allclose(tree_max_marginals(parent, s0, s1), mm)


@pytest.mark.parametrize("seed", range(6))
def test_agreement_max_marginals_match_enumeration(seed):
    rng = np.random.default_rng(seed)
    n, k = 3, 2
    e = rng.normal(size=k + 1)
    gq = rng.normal(size=(n, k))
    gb = rng.normal(size=n)
    if seed % 3 == 1:
        gq[0, 1] = NEG  # a pruned pixel-to-exemplar label
    if seed % 3 == 2:
        gq[:, 0] = NEG  # no pixel may take class 1: E = 1 infeasible
    mm_e, mm_q, mm_b = np.full(k + 1, NEG), np.full((n, k), NEG), np.full(n, NEG)
    for ev in range(k + 1):
        for q in itertools.product(range(k + 1), repeat=n):  # 0 = β, c = q_c
            q = np.array(q)
            # 6.13 in the partitioned space: E = 0 -> all β; E = c -> only q_c/β, at least one q_c
            if ev == 0 and np.any(q > 0):
                continue
            if ev > 0 and (np.any((q > 0) & (q != ev)) or not np.any(q == ev)):
                continue
            v = e[ev] + sum(gb[i] if q[i] == 0 else gq[i, q[i] - 1] for i in range(n))
            mm_e[ev] = max(mm_e[ev], v)
            for i in range(n):
                if q[i] == 0:
                    mm_b[i] = max(mm_b[i], v)
                else:
                    mm_q[i, q[i] - 1] = max(mm_q[i, q[i] - 1], v)
    got_e, got_q, got_b = agreement_max_marginals(e, gq, gb)
    np.testing.assert_allclose(got_e, mm_e)
    np.testing.assert_allclose(got_q, mm_q)
    np.testing.assert_allclose(got_b, mm_b)
    assert agreement_value(e, gq, gb) == pytest.approx(mm_e.max())


@pytest.mark.parametrize("seed", range(6))
def test_cardinality_max_marginals_match_enumeration(seed):
    rng = np.random.default_rng(seed)
    m = 1 + seed  # 1..6 exemplars, including the one-member case
    s0, s1 = rng.normal(size=m), rng.normal(size=m)
    w = rng.normal(size=4)  # counts above 3 take w[3]
    mm = np.full((m, 2), NEG)
    for a in itertools.product((0, 1), repeat=m):
        a = np.array(a)
        v = w[min(a.sum(), 3)] + np.where(a == 1, s1, s0).sum()
        for j in range(m):
            mm[j, a[j]] = max(mm[j, a[j]], v)
    np.testing.assert_allclose(cardinality_max_marginals(w, s0, s1), mm)


def test_potts_max_marginals_match_enumeration():
    rng = np.random.default_rng(0)
    a_i, a_j = rng.normal(size=(5, 4)), rng.normal(size=(5, 4))
    a_i[0, 2] = NEG
    a_j[1, :3] = NEG  # only one label left for j
    w = rng.normal(size=5)
    got_i, got_j = potts_max_marginals(a_i, a_j, w)
    for f in range(5):
        table = a_i[f][:, None] + a_j[f][None, :] + np.where(np.eye(4, dtype=bool), 0.0, w[f])
        np.testing.assert_allclose(got_i[f], table.max(axis=1))
        np.testing.assert_allclose(got_j[f], table.max(axis=0))


def _all_labels(m, k):
    ex = [-1] + [mm for mm in range(m) for _ in range(k)]
    cl = [0] + [c for _ in range(m) for c in range(1, k + 1)]
    return np.array(ex), np.array(cl)


def test_score_is_eq_6_9_by_hand():
    # tree: 0 is the root of 1 and 2; K = 2; pixels 0, 1, 2 on a chain
    ex, cl = _all_labels(3, 2)  # label 1 + 2m + (c-1) = (m, c)
    pb = JointExemplarEnergy(
        parent=[-1, 0, 0],
        exemplar_score=[[0, 1, 2], [0, 3, 4], [0, 5, 6]],
        pixel_score=np.arange(21, dtype=float).reshape(3, 7) / 10,
        label_exemplar=ex, label_class=cl,
        edges=[[0, 1], [1, 2]], pair_score=[-0.5, -0.25],
        cardinality_score=[[0.0, -1.0, -3.0], [0.0, -2.0, -2.5]],
    )
    # E = (0, 2, 1): exemplar 1 class 2 (label 4), exemplar 2 class 1 (label 5)
    e, p = np.array([0, 2, 1]), np.array([4, 4, 5])
    expected = (4 + 5) + (0.4 + 1.1 + 1.9) + (-1.0 - 2.0) + (-0.25)
    assert pb.score(e, p) == pytest.approx(expected)
    assert pb.energy(e, p) == pytest.approx(-expected)
    assert pb.score(np.array([1, 2, 1]), np.array([1, 4, 5])) == NEG        # root and child: 6.12
    assert pb.score(np.array([0, 2, 0]), np.array([4, 4, 5])) == NEG        # pixel on unselected: 6.13 (1)
    assert pb.score(np.array([0, 2, 1]), np.array([4, 4, 0])) == NEG        # selected, no pixel: 6.13 (2)
    assert pb.score(np.array([0, 2, 1]), np.array([3, 4, 5])) == NEG        # wrong class label: 6.13 (3)


def _random_problem(rng, *, prune=False, pair_scale=1.0):
    m, k, n = 3, 2, 3
    ex, cl = _all_labels(m, k)
    es = np.concatenate([np.zeros((m, 1)), rng.normal(size=(m, k))], axis=1)
    ps = rng.normal(size=(n, ex.size))
    ps[:, 0] = rng.normal(size=n) - 0.5
    if prune:
        ps[rng.random(ps.shape) < 0.3] = NEG
        ps[:, 0] = 0.0
        es[0, 2] = NEG
    return JointExemplarEnergy(
        parent=[-1, 0, 0], exemplar_score=es, pixel_score=ps, label_exemplar=ex, label_class=cl,
        edges=[[0, 1], [1, 2], [0, 2]], pair_score=-pair_scale * rng.random(3),
        cardinality_score=rng.normal(size=(k, 3)),
    )


def _brute_force(pb):
    m, n, nl = pb.num_exemplars, pb.pixel_score.shape[0], pb.pixel_score.shape[1]
    best = NEG
    for e in itertools.product(range(pb.num_classes + 1), repeat=m):
        for p in itertools.product(range(nl), repeat=n):
            best = max(best, pb.score(np.array(e), np.array(p)))
    return best


@pytest.mark.parametrize("seed,prune", [(0, False), (1, False), (2, True), (3, True)])
def test_mplp_sandwich_monotone_dual_and_feasible_decoding(seed, prune):
    pb = _random_problem(np.random.default_rng(seed), prune=prune)
    res = solve_mplp(pb, MPLPConfig(max_passes=30, tolerance=0.0))
    opt = _brute_force(pb)
    duals = np.array(res.trace)
    assert np.all(np.diff(duals) <= 1e-9 * np.maximum(1, np.abs(duals[1:])))   # never increases
    assert duals[-1] >= opt - 1e-9                                               # an upper bound
    e = res.info["exemplar_labels"]
    score = pb.score(e, res.labels)
    assert np.isfinite(score) and score <= opt + 1e-9                            # agreement holds
    assert res.energy == pytest.approx(-score)
    assert res.bound <= res.energy + 1e-9
    for s in res.info["primal_trace"]:  # every decoded labelling is feasible
        assert np.isfinite(s)


def test_mplp_without_pairwise_reaches_the_optimum_of_a_separable_case():
    # one exemplar per pixel; no edges: exemplar selection decides everything
    ex, cl = _all_labels(2, 1)
    pb = JointExemplarEnergy(
        parent=[-1, -1], exemplar_score=[[0, 1.0], [0, -0.5]],
        pixel_score=[[0.0, 2.0, NEG], [0.0, NEG, 0.2]], label_exemplar=ex, label_class=cl,
        edges=np.zeros((0, 2)), pair_score=np.zeros(0), cardinality_score=[[0.0, 0.0]],
    )
    res = solve_mplp(pb)
    assert res.status == "optimal"
    assert res.info["score"] == pytest.approx(_brute_force(pb)) == pytest.approx(3.0)
    np.testing.assert_array_equal(res.info["exemplar_labels"], [1, 0])
    np.testing.assert_array_equal(res.labels, [1, 0])


def test_invalid_problem_is_refused():
    ex, cl = _all_labels(1, 1)
    with pytest.raises(ValueError, match="void"):
        JointExemplarEnergy(parent=[-1], exemplar_score=[[0, 1]], pixel_score=[[NEG, 1]],
                            label_exemplar=ex, label_class=cl, edges=np.zeros((0, 2)),
                            pair_score=np.zeros(0), cardinality_score=[[0.0]])


def _larger_problem(rng, pair_sign):
    """A 7-node tree, 3 classes, 12 pixels on a grid, a third of the pixel labels pruned."""
    parent = np.array([4, 4, 5, 5, 6, 6, -1])
    m, k, n = 7, 3, 12
    ex, cl = _all_labels(m, k)
    es = np.concatenate([np.zeros((m, 1)), rng.normal(size=(m, k))], axis=1)
    es[rng.random((m, k + 1)) < 0.2] = NEG
    es[:, 0] = 0.0
    ps = rng.normal(size=(n, ex.size))
    ps[rng.random(ps.shape) < 0.35] = NEG
    ps[:, 0] = rng.normal(size=n) - 0.5
    grid = np.arange(n).reshape(3, 4)
    edges = np.concatenate([np.stack([grid[:, :-1].ravel(), grid[:, 1:].ravel()], 1),
                            np.stack([grid[:-1].ravel(), grid[1:].ravel()], 1)])
    return JointExemplarEnergy(parent=parent, exemplar_score=es, pixel_score=ps, label_exemplar=ex,
                               label_class=cl, edges=edges, pair_score=pair_sign * rng.random(len(edges)),
                               cardinality_score=rng.normal(size=(k, 3)))


@pytest.mark.parametrize("seed,pair_sign", [(0, -1.0), (1, -1.0), (2, 1.0), (3, 0.5)])
def test_sparse_state_follows_the_dense_state(seed, pair_sign):
    """The CSR beliefs (default) give the dense tables' duals and decodings pass by pass, for
    penalising and rewarding Potts terms."""
    pb = _larger_problem(np.random.default_rng(seed), pair_sign)
    dense = solve_mplp(pb, MPLPConfig(max_passes=8, tolerance=0.0, dense=True, refine=False))
    sparse = solve_mplp(pb, MPLPConfig(max_passes=8, tolerance=0.0, refine=False))
    np.testing.assert_allclose(sparse.trace, dense.trace, rtol=1e-10, atol=1e-9)
    np.testing.assert_allclose(sparse.info["primal_trace"], dense.info["primal_trace"], rtol=1e-10, atol=1e-9)
    assert np.all(np.diff(sparse.trace) <= 1e-9 * np.maximum(1, np.abs(np.array(sparse.trace[1:]))))
