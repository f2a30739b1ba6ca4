"""Coverage, purity, losses: hand-computed cases, properties, slow per-region-mask reference."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from nyud.metrics.coverage import (
    CoverageAccumulator,
    PurityAccumulator,
    coverage_loss,
    coverage_scores,
    gt_region_ids,
    purity,
    surrogate_loss,
)
from nyud.metrics.overlap import joint_histogram
from nyud.regions import region_map


def slow_coverage(pred, gt, target_void=0, prediction_void=0):
    """The straightforward implementation: one boolean mask per region pair."""
    g_ids = [g for g in np.unique(gt) if target_void is None or g != target_void]
    s_ids = [s for s in np.unique(pred) if prediction_void is None or s != prediction_void]
    best = []
    for g in g_ids:
        rg = gt == g
        o = 0.0
        for s in s_ids:
            rs = pred == s
            o = max(o, (rg & rs).sum() / (rg | rs).sum())
        best.append((rg.sum(), o))
    if not best:
        return None, None
    total = sum(n for n, _ in best)
    return sum(n * o for n, o in best) / total, sum(o for _, o in best) / len(best)


def test_hand_computed():
    gt = np.array([[1, 1, 2, 2], [0, 0, 2, 2]])
    pred = np.array([[7, 7, 7, 3], [7, 7, 3, 3]])
    r = coverage_scores(pred, gt)
    # region 1 vs 7: 2 / 5 (the 7-pixels over unlabelled count in the union); region 2 vs 3: 3 / 4
    assert r.best_overlap.tolist() == pytest.approx([2 / 5, 3 / 4])
    assert r.best_match.tolist() == [7, 3]
    assert r.weighted == pytest.approx((2 * 0.4 + 4 * 0.75) / 6)
    assert r.unweighted == pytest.approx((0.4 + 0.75) / 2)
    b = coverage_scores(pred, gt, convention="bsds")  # whole image: unlabelled 0 is a region too
    assert b.num_regions == 3


def test_prediction_void_is_no_region():
    gt = np.array([[1, 1, 1, 1]])
    r = coverage_scores(np.array([[0, 0, 5, 5]]), gt)
    assert r.weighted == pytest.approx(0.5)
    r = coverage_scores(np.array([[0, 0, 0, 0]]), gt)
    assert r.weighted == 0.0


def test_noncontiguous_negative_and_huge_ids():
    gt = np.array([[1, 1, 2, 2]])
    pred = np.array([[-5, -5, 10**12, 10**12]])
    assert coverage_scores(pred, gt).weighted == 1.0
    wide = np.array([[3, 3, 900_000_000, 900_000_000]])
    assert coverage_scores(wide, gt).weighted == 1.0
    h = joint_histogram(np.array([0, 0, 70000]), np.array([-1, 2**40, -1]))
    assert h.counts.tolist() == [[1, 1], [1, 0]]


def test_gt_region_ids_follow_nyu_order():
    labels = np.array([[3, 3, 1, 0]], dtype=np.uint16)
    inst = np.array([[2, 1, 1, 0]], dtype=np.uint16)
    ids = gt_region_ids(labels, inst)
    regions, keys = region_map(labels, inst)
    assert ids[0, 3] == 0
    # same partition, same order as nyud.regions.region_map
    assert np.array_equal(np.argsort(ids.ravel()[:3]), np.argsort(regions.ravel()[:3]))
    assert coverage_scores(regions, ids).weighted == 1.0


def test_purity_and_losses():
    gt = np.array([[1, 1, 2, 2], [1, 1, 2, 0]])
    pred = np.array([[4, 4, 4, 9], [4, 4, 9, 9]])
    p = purity(pred, gt)
    assert p.ids.tolist() == [4, 9]
    assert p.purity.tolist() == pytest.approx([4 / 5, 2 / 3])
    assert p.dominant.tolist() == [1, 2]
    assert purity(pred, gt, count_unlabelled=False).purity.tolist() == pytest.approx([4 / 5, 1.0])
    cov = coverage_scores(pred, gt)
    assert coverage_loss(pred, gt) == pytest.approx(1 - cov.weighted)
    # eq. 5.16: (1/|I|) Σ |r_g| (1 - best): region 1 (4 px) best 4/5 (with 4), region 2 (3 px)
    # best 2/4 (with 9: 2 common pixels, union 4)
    assert cov.best_overlap.tolist() == pytest.approx([0.8, 0.5])
    assert coverage_loss(pred, gt, normalize="image") == pytest.approx(
        (4 * (1 - 0.8) + 3 * (1 - 0.5)) / 8)
    assert surrogate_loss(pred, gt, pred) == 0.0
    assert surrogate_loss(gt, gt, pred) == pytest.approx(-coverage_loss(pred, gt))


label_images = arrays(np.int64, st.tuples(st.integers(1, 5), st.integers(1, 6)),
                      elements=st.integers(-2, 5))


@settings(max_examples=200, deadline=None)
@given(label_images, st.data())
def test_against_slow_reference(gt, data):
    pred = data.draw(arrays(np.int64, gt.shape, elements=st.sampled_from([-7, 0, 1, 3, 10**9])))
    for tv, pv in ((0, 0), (None, None), (0, None)):
        r = coverage_scores(pred, gt, target_void=tv, prediction_void=pv)
        w, u = slow_coverage(pred, gt, tv, pv)
        if w is None:
            assert math.isnan(r.weighted) and r.num_regions == 0
        else:
            assert r.weighted == pytest.approx(w, abs=1e-12)
            assert r.unweighted == pytest.approx(u, abs=1e-12)


@settings(max_examples=100, deadline=None)
@given(label_images, st.permutations(list(range(8))))
def test_properties(gt, perm):
    # perfect prediction -> 1; permuted / shifted ids -> unchanged
    assert coverage_scores(gt + 100, gt + 100, target_void=None).weighted == 1.0
    pred = (gt * 3) % 8
    relabelled = np.asarray(perm)[pred] * 1000 - 7
    a = coverage_scores(pred, gt, target_void=None, prediction_void=None)
    b = coverage_scores(relabelled, gt, target_void=None, prediction_void=None)
    assert a.weighted == b.weighted and a.unweighted == b.unweighted
    # refining a prediction by intersecting it with the ground truth never hurts:
    # IoU(g, s ∩ g) = |s ∩ g| / |g| >= |s ∩ g| / |s ∪ g| = IoU(g, s)
    refined = pred * 100 + (gt + 2)
    c = coverage_scores(refined, gt, target_void=None, prediction_void=None)
    assert np.all(c.best_overlap >= a.best_overlap - 1e-12)
    assert c.weighted >= a.weighted - 1e-12


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(arrays(np.int64, (3, 4), elements=st.integers(0, 3)),
                          arrays(np.int64, (3, 4), elements=st.integers(0, 5))), min_size=1, max_size=8),
       st.integers(0, 8), st.sampled_from(["nyu", "bsds"]))
def test_accumulator_merge_is_order_independent(images, split, convention):
    whole = CoverageAccumulator(convention)
    parts = [CoverageAccumulator(convention), CoverageAccumulator(convention)]
    for i, (gt, pred) in enumerate(images):
        whole.update(pred, gt)
        parts[i < split].update(pred, gt)
    merged = parts[0].merge(parts[1])
    assert merged.compute() == whole.compute()  # bit for bit (math.fsum)


def test_dataset_conventions():
    a_gt, a_pred = np.array([[1, 1]]), np.array([[1, 1]])          # coverage 1
    b_gt, b_pred = np.array([[1, 1, 1, 1, 2, 2]]), np.array([[1, 1, 1, 1, 1, 1]])
    nyu = CoverageAccumulator()
    nyu.update(a_pred, a_gt)
    rb = nyu.update(b_pred, b_gt)
    assert nyu.compute()["weighted_coverage"] == pytest.approx((1 + rb.weighted) / 2)  # mean of images
    bsds = CoverageAccumulator("bsds")
    bsds.update(a_pred, a_gt)
    bsds.update(b_pred, b_gt)
    pooled = (2 * 1 + 4 * (4 / 6) + 2 * (2 / 6)) / 8
    assert bsds.compute()["weighted_coverage"] == pytest.approx(pooled)


@settings(max_examples=150, deadline=None)
@given(st.data(), st.sampled_from(["default", "bincount", "compact", "unique"]))
def test_joint_histogram_every_path_against_counting(data, path):
    """Every counting path (calcHist, bincount, offset lookup, unique) gives the exact pair counts."""
    import collections

    import nyud.metrics.overlap as ov

    shape = data.draw(st.tuples(st.integers(1, 6), st.integers(1, 7)))
    pool = data.draw(st.lists(st.integers(-2**40, 2**40), min_size=1, max_size=6))
    a = data.draw(arrays(np.int64, shape, elements=st.sampled_from(pool)))
    b = data.draw(arrays(np.int64, shape, elements=st.integers(-3, 300)))
    saved = ov._DIRECT_CELLS, ov._LOOKUP_FACTOR
    try:
        if path != "default":
            ov._DIRECT_CELLS = 0          # no direct table
        if path == "unique":
            ov._LOOKUP_FACTOR = 0          # no lookup table either (span > 65536 needed)
        if path == "bincount":
            b = b * 1000                   # codes beyond 16 bits
        h = joint_histogram(a, b)
    finally:
        ov._DIRECT_CELLS, ov._LOOKUP_FACTOR = saved
    expected = collections.Counter(zip(a.ravel().tolist(), b.ravel().tolist()))
    got = {(int(x), int(y)): int(h.counts[i, j]) for i, x in enumerate(h.a_ids)
           for j, y in enumerate(h.b_ids) if h.counts[i, j]}
    assert got == dict(expected)
    assert h.a_ids.tolist() == sorted(set(a.ravel().tolist()))
    assert h.b_ids.tolist() == sorted(set(b.ravel().tolist()))


def test_joint_histogram_of_16_bit_images_with_offsets():
    """uint16 images (one-pass min/max, the offset folded into the histogram's range, present ids
    renumbered when the spans are too wide for 16-bit codes) against counting."""
    import collections

    rng = np.random.default_rng(5)
    spread_a = np.array([0, 7, 2000, 30001, 65535], np.uint16)       # a few ids over a wide range
    spread_b = np.array([3, 900, 41000], np.uint16)
    cases = [(rng.integers(lo_a, lo_a + 40, (9, 11)), rng.integers(lo_b, lo_b + 300, (9, 11)))
             for lo_a, lo_b in ((0, 0), (300, 5), (60000, 2))]
    cases += [(rng.choice(spread_a, (9, 11)), rng.integers(5, 400, (9, 11))),   # renumber a only
              (rng.integers(5, 60, (9, 11)), rng.choice(spread_b, (9, 11))),    # b only
              (rng.choice(spread_a, (9, 11)), rng.choice(spread_b, (9, 11))),   # both
              (rng.integers(0, 20000, (9, 11)), rng.integers(0, 20000, (9, 11)))]  # too many: general path
    for a, b in cases:
        a, b = a.astype(np.uint16), b.astype(np.uint16)
        h = joint_histogram(a, b)
        expected = collections.Counter(zip(a.ravel().tolist(), b.ravel().tolist()))
        got = {(int(x), int(y)): int(h.counts[i, j]) for i, x in enumerate(h.a_ids)
               for j, y in enumerate(h.b_ids) if h.counts[i, j]}
        assert got == dict(expected) and h.counts.dtype == np.int64
        assert h.a_ids.tolist() == sorted(set(a.ravel().tolist()))
        assert h.b_ids.tolist() == sorted(set(b.ravel().tolist()))


def test_purity_accumulator():
    gt = np.array([[1, 1, 2, 2], [1, 1, 2, 0]])
    pred = np.array([[4, 4, 4, 9], [4, 4, 9, 9]])
    acc, a, b = PurityAccumulator(), PurityAccumulator(), PurityAccumulator()
    acc.update(pred, gt)
    acc.update(gt, gt)
    a.update(pred, gt)
    b.update(gt, gt)
    out = acc.compute()
    # pooled over both images: regions 4 (4 of 5 px in gt 1), 9 (2 of 3 in gt 2), then the
    # perfect prediction's regions 1 (4/4) and 2 (3/3); predicted id 0 is "no region"
    assert out["regions"] == 4
    assert out["purity"] == pytest.approx((4 + 2 + 4 + 3) / (5 + 3 + 4 + 3))
    assert out["mean_region_purity"] == pytest.approx((0.8 + 2 / 3 + 1 + 1) / 4)
    assert b.merge(a).compute() == out


@settings(max_examples=100, deadline=None)
@given(label_images, st.data(), st.booleans())
def test_purity_and_loss_against_slow(gt, data, count_unlabelled):
    pred = data.draw(arrays(np.int64, gt.shape, elements=st.integers(-1, 4)))
    p = purity(pred, gt, count_unlabelled=count_unlabelled)
    for s in np.unique(pred):
        if s == 0:
            assert s not in p.ids
            continue
        rs = pred == s
        size = rs.sum() if count_unlabelled else (rs & (gt != 0)).sum()
        best = max([(rs & (gt == g)).sum() for g in np.unique(gt) if g != 0] or [0])
        k = p.ids.tolist().index(s)
        assert p.purity[k] == pytest.approx(best / size if size else 0.0)
    # eq. 5.16 with the per-region-mask computation
    regions = [g for g in np.unique(gt) if g != 0]
    total = 0.0
    for g in regions:
        rg = gt == g
        o = max([(rg & (pred == s)).sum() / (rg | (pred == s)).sum() for s in np.unique(pred) if s != 0] or [0])
        total += rg.sum() * (1 - o)
    assert coverage_loss(pred, gt, normalize="image") == pytest.approx(total / gt.size)
