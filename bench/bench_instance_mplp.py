"""Speed of the joint exemplar model's MPLP (thesis §6.2.1, Appendix A; issue 19), one core.

Each Appendix A subproblem's vectorised max-marginals beside the obvious implementation (the
same max-marginals by re-solving the block once per variable and state), checked equal in the
same run, then 20 whole MPLP passes on a pruned problem of superpixel size (2,000 superpixels on a
50x40 grid, 199 tree exemplars, two surviving classes per exemplar, K = 10): target
(issue 19) joint inference after pruning <= 5 s per image.

Not measured: joint inference on 640x480 *pixels* (the dense ``(N, L)`` belief table would need
~300k x 400 floats; the joint methods use SLIC superpixels). The two-stage model and MPLP on a
real frame's pruned problem: ``bench/bench_instance_methods.py``.

Run: ``.venv/bin/python -m pytest -q -s bench/bench_instance_mplp.py --benchmark-only``
"""

from __future__ import annotations

import numpy as np
import pytest
from threadpoolctl import threadpool_limits

from nyud.baselines.inference.mplp import (
    JointExemplarEnergy,
    MPLPConfig,
    agreement_max_marginals,
    cardinality_max_marginals,
    potts_max_marginals,
    solve_mplp,
    tree_max_marginals,
)
from nyud.baselines.inference.potts import grid_edges
from nyud.baselines.inference.tree_cut import tree_cut_dp

NEG = -np.inf


@pytest.fixture(autouse=True)
def one_thread():
    with threadpool_limits(1):
        yield


# -- obvious implementations: one re-solve per variable and state ------------------------------
def tree_mm_obvious(parent, s0, s1):
    out = np.empty((s0.size, 2))
    big = 1e12
    for m in range(s0.size):
        for state in (0, 1):
            score = s1 - s0
            score = np.where(np.isfinite(score), score, -big)
            score = score.copy()
            score[m] = big if state else -big  # force F_m
            cut = tree_cut_dp(parent, score, complete=False).labels
            out[m, state] = np.where(cut, s1, s0).sum()
    return out


def agreement_mm_obvious(e, gq, gb):
    n, k = gq.shape
    mm_b = np.empty(n)
    for i in range(n):
        best = e[0] + gb.sum()
        for c in range(k):
            others = np.delete(np.arange(n), i)
            d = gq[others, c] - gb[others]
            v = e[c + 1] + gb[i] + np.maximum(gq[others, c], gb[others]).sum() + min(0.0, d.max(initial=NEG))
            best = max(best, v)
        mm_b[i] = best
    return mm_b


def cardinality_mm_obvious(w, s0, s1):
    m = s0.size
    wb = w[np.minimum(np.arange(m + 1), w.size - 1)]
    out = np.empty((m, 2))
    for j in range(m):
        others = np.delete(np.arange(m), j)
        eta = np.sort(s1[others] - s0[others])[::-1]
        pref = np.concatenate([[0.0], np.cumsum(eta)])
        base = s0[others].sum()
        out[j, 0] = s0[j] + base + (pref + wb[:m]).max()
        out[j, 1] = s1[j] + base + (pref + wb[1:]).max()
    return out


def potts_mm_obvious(a_i, a_j, w):
    nl = a_i.shape[1]
    off = ~np.eye(nl, dtype=bool)
    table = a_i[:, :, None] + a_j[:, None, :] + np.where(off[None], w[:, None, None], 0.0)
    return table.max(axis=2), table.max(axis=1)


# -- subproblem benchmarks -----------------------------------------------------------------------
def _random_tree(rng, leaves):
    parent = list(np.full(leaves, -1))
    roots = list(range(leaves))
    while len(roots) > 1:
        a, b = sorted(rng.choice(len(roots), 2, replace=False))[::-1]
        new = len(parent)
        parent.append(-1)
        parent[roots[a]] = parent[roots[b]] = new
        roots.pop(a)
        roots.pop(b)
        roots.append(new)
    return np.array(parent)


@pytest.mark.parametrize("impl", ["vectorised", "obvious"])
def test_tree_subproblem_400_nodes(benchmark, impl):
    rng = np.random.default_rng(0)
    parent = _random_tree(rng, 200)
    s0, s1 = rng.normal(size=parent.size), rng.normal(size=parent.size)
    fn = tree_max_marginals if impl == "vectorised" else tree_mm_obvious
    out = benchmark.pedantic(fn, args=(parent, s0, s1), rounds=3 if impl == "obvious" else 20, iterations=1)
    np.testing.assert_allclose(out, tree_max_marginals(parent, s0, s1))


@pytest.mark.parametrize("impl", ["vectorised", "obvious"])
def test_agreement_subproblem_2000_pixels(benchmark, impl):
    rng = np.random.default_rng(0)
    e, gq, gb = rng.normal(size=11), rng.normal(size=(2000, 10)), rng.normal(size=2000)
    if impl == "vectorised":
        out = benchmark(lambda: agreement_max_marginals(e, gq, gb)[2])
    else:
        out = benchmark.pedantic(agreement_mm_obvious, args=(e, gq, gb), rounds=2, iterations=1)
    np.testing.assert_allclose(out, agreement_max_marginals(e, gq, gb)[2])


@pytest.mark.parametrize("impl", ["vectorised", "obvious"])
def test_cardinality_subproblem_400_exemplars(benchmark, impl):
    rng = np.random.default_rng(0)
    w, s0, s1 = rng.normal(size=6), rng.normal(size=400), rng.normal(size=400)
    fn = cardinality_max_marginals if impl == "vectorised" else cardinality_mm_obvious
    out = benchmark.pedantic(fn, args=(w, s0, s1), rounds=3 if impl == "obvious" else 20, iterations=1)
    np.testing.assert_allclose(out, cardinality_max_marginals(w, s0, s1))


@pytest.mark.parametrize("impl", ["vectorised", "obvious"])
def test_pairwise_subproblem_4000_edges_60_labels(benchmark, impl):
    rng = np.random.default_rng(0)
    a_i, a_j, w = rng.normal(size=(4000, 60)), rng.normal(size=(4000, 60)), -rng.random(4000)
    fn = potts_max_marginals if impl == "vectorised" else potts_mm_obvious
    out = benchmark.pedantic(fn, args=(a_i, a_j, w), rounds=5, iterations=1)
    np.testing.assert_allclose(out[0], potts_max_marginals(a_i, a_j, w)[0])


# -- whole MPLP on a pruned superpixel-size problem ---------------------------------------------
def superpixel_problem(rng, *, grid=(50, 40), block=(5, 4), classes=10, kept=2):
    """A pruned joint problem: leaf exemplars are blocks of the superpixel grid, merged at random."""
    h, w = grid
    rows, cols = np.divmod(np.arange(h * w), w)
    leaf_of = (rows // block[0]) * (w // block[1]) + cols // block[1]
    leaves = int(leaf_of.max()) + 1
    parent = _random_tree(rng, leaves)
    m = parent.size
    ex_classes = np.stack([rng.choice(np.arange(1, classes + 1), kept, replace=False) for _ in range(m)])
    label_ex, label_cl = [-1], [0]
    for mm in range(m):
        for c in ex_classes[mm]:
            label_ex.append(mm)
            label_cl.append(int(c))
    label_ex, label_cl = np.array(label_ex), np.array(label_cl)
    # a superpixel may join the exemplars on its leaf's path to the root
    on_path = np.zeros((leaves, m), dtype=bool)
    for leaf in range(leaves):
        v = leaf
        while v >= 0:
            on_path[leaf, v] = True
            v = parent[v]
    allowed = np.zeros((h * w, label_ex.size), dtype=bool)
    allowed[:, 0] = True
    allowed[:, 1:] = on_path[leaf_of][:, label_ex[1:]]
    pix = np.where(allowed, rng.normal(size=allowed.shape), NEG)
    pix[:, 0] = -0.5
    exs = np.full((m, classes + 1), NEG)
    exs[:, 0] = 0.0
    for mm in range(m):
        exs[mm, ex_classes[mm]] = rng.normal(size=kept) - 2.0
    edges = grid_edges((h, w))
    return JointExemplarEnergy(parent=parent, exemplar_score=exs, pixel_score=pix, label_exemplar=label_ex,
                               label_class=label_cl, edges=edges, pair_score=-0.5 * rng.random(len(edges)),
                               cardinality_score=np.tile(-0.1 * np.arange(6.0), (classes, 1)))


def test_joint_mplp_superpixels_20_passes(benchmark):
    import time

    pb = superpixel_problem(np.random.default_rng(0))
    t0 = time.process_time()
    res = benchmark.pedantic(solve_mplp, args=(pb, MPLPConfig(max_passes=20, tolerance=0.0)), rounds=1, iterations=1)
    cpu = time.process_time() - t0
    print(f"\njoint MPLP: N={pb.pixel_score.shape[0]} M={pb.num_exemplars} L={pb.pixel_score.shape[1]} "
          f"F={len(pb.edges)}: {res.iterations} passes, {cpu:.2f} CPU s (target <= 5 s per image: "
          f"{'met' if cpu <= 5 else 'NOT met'}), dual {res.info['dual']:.2f}, "
          f"score {res.info['score']:.2f}, gap {res.info['gap']:.2f}")
    assert np.all(np.diff(res.trace) <= 1e-6 * np.maximum(1, np.abs(np.array(res.trace[1:]))))
