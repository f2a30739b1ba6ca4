"""Support training labels (every annotated supporter is a positive) and a training cache whose
keys cover the annotations."""

from __future__ import annotations

import dataclasses

import numpy as np

from nyud.baselines.interface import Sample, TrainingSet, parse_config
from nyud.baselines.support.cache import FeatureCache
from nyud.baselines.support.classifiers import BEHIND, BELOW, IS_GROUND_LABEL, NONE, support_targets
from nyud.baselines.support.labels import region_truth
from nyud.baselines.support.methods import SupportClassifierBaseline, SupportClassifierConfig
from nyud.baselines.toyscenes import VOCABULARY, random_scene, render
from nyud.camera import CameraParams
from nyud.records import SupportRelation


def toy(n, seed=0):
    rng = np.random.default_rng(seed)
    out, intr = [], None
    for k in range(n):
        frame, ann, intr = render(random_scene(rng), width=120, height=90, names=VOCABULARY,
                                  pitch_deg=float(rng.uniform(8, 25)), frame_id=f"toy_{k:04d}/d-{k}.0-{k}", seed=k)
        out.append(Sample(frame, ann))
    return out, CameraParams(rgb=intr, depth=intr)



def _coef(model):
    """The fitted weights of a D_s model: the SGD softmax itself, or a pipeline's last step."""
    return model.coef_ if hasattr(model, "coef_") else model[-1].coef_

def test_every_annotated_supporter_is_a_positive():
    samples, _ = toy(1, seed=2)
    ann = samples[0].annotation
    truth = region_truth(ann)
    keys = truth.keys
    floor = next(r for r in range(truth.n_regions) if truth.structure[r] == 1)
    i, j, k = [r for r in range(truth.n_regions) if r != floor][:3]
    # region i rests on j (first listed) and on k, and hangs on the hidden floor's wall too
    support = [SupportRelation(keys[i], keys[j], 1), SupportRelation(keys[i], keys[k], 2),
               SupportRelation(keys[i], keys[k], 1), SupportRelation(keys[j], None, 1)]
    ann2 = dataclasses.replace(ann, support=support)
    truth2 = region_truth(ann2)
    assert truth2.support[i + 1] == (j + 1, 1)                       # the evaluation's first relation
    assert truth2.all_support[i + 1] == ((j + 1, 1), (k + 1, 2), (k + 1, 1))
    y = support_targets(truth2)
    n = truth2.n_regions
    assert y[i, j] == BELOW and y[i, k] == BEHIND                   # both supporters are positives
    assert y[j, n] == BELOW                                          # hidden supporter in column n
    assert y[floor, n] == IS_GROUND_LABEL
    others = [c for c in range(n + 1) if c not in (i, j, k)]
    assert (y[i, others] == NONE).all() and y[i, i] == 0


def test_fitting_twice_with_different_support_annotations_is_not_served_from_the_cache(tmp_path):
    samples, camera = toy(2, seed=5)
    cfg = parse_config(SupportClassifierConfig, ["sift_atoms=4"])

    def fit(samples_):
        model = SupportClassifierBaseline(cfg)
        model.cache = FeatureCache(tmp_path)
        model.fit(TrainingSet.from_samples(samples_, camera))
        return model

    first = fit(samples)
    # the same frames, the same regions; only the support annotations differ
    changed = []
    for s in samples:
        rels = [SupportRelation(r.supported, None, 2) for r in s.annotation.support]
        changed.append(Sample(s.frame, dataclasses.replace(s.annotation, support=rels)))
    second = fit(changed)
    assert second.cache.hits > 0                                     # the features were reused ...
    coef_a = _coef(first.ds.model)
    coef_b = _coef(second.ds.model)
    assert coef_a.shape != coef_b.shape or not np.allclose(coef_a, coef_b)   # ... the model was not
    again = fit(samples)
    np.testing.assert_array_equal(_coef(again.ds.model), coef_a)  # same labels: the memo holds


def test_segment_truth_of_the_ground_truth_regions_is_the_region_truth():
    """Segments equal to the ground-truth regions (ids permuted): the transferred truth is the
    region truth, relabelled (structure classes, every relation, the first-listed one)."""
    from nyud.baselines.support.labels import segment_truth

    samples, _ = toy(1, seed=2)
    ann = samples[0].annotation
    truth = region_truth(ann)
    n = truth.n_regions
    perm = np.random.default_rng(0).permutation(n) + 1          # region r -> segment perm[r - 1]
    segments = np.where(truth.regions > 0, perm[np.maximum(truth.regions, 1) - 1], 0)
    moved = segment_truth(ann, segments)
    assert moved.n_regions == n
    inverse = {int(perm[r]): r + 1 for r in range(n)}           # segment -> region

    def region_of(j):
        return j if j <= 0 else inverse[j]

    for s in range(1, n + 1):
        assert moved.structure[s - 1] == truth.structure[inverse[s] - 1]
    assert {inverse[s]: tuple((region_of(j), t) for j, t in rels) for s, rels in moved.all_support.items()} \
        == truth.all_support
    assert {inverse[s]: (region_of(j), t) for s, (j, t) in moved.support.items()} == truth.support


def test_segment_truth_transfers_by_overlap_as_section_7_3_1():
    """A hand-made case: a cup on a table on the floor. Segment 1 = the cup and the table's two
    left columns, segment 2 = the rest of the table, segment 3 = the floor. By hand: IoU(cup, s1)
    = 6/14 > 0.25, IoU(table, s1) = 8/54 <= 0.25, IoU(table, s2) = 40/48, IoU(floor, s3) = 1, so
    "cup on table" becomes "1 on 2", "table on floor" "2 on 3", and s3 is ground; s1's majority
    structure class is the table's (8 furniture vs 6 prop pixels)."""
    from nyud.baselines.support.labels import IS_GROUND, segment_truth
    from nyud.records import Annotation, RegionKey

    labels = np.zeros((10, 20), np.uint16)
    labels[6:, :] = 1                  # floor rows 6-9
    labels[2:6, 4:16] = 2              # table
    labels[0:2, 6:9] = 3               # cup
    instances = (labels > 0).astype(np.uint16)
    names = ("floor", "table", "cup")
    cup, table = RegionKey(3, 1), RegionKey(2, 1)
    ann = Annotation(labels=labels, instances=instances, names=names,
                     support=[SupportRelation(cup, table, 1), SupportRelation(table, RegionKey(1, 1), 1)])
    segments = np.zeros(labels.shape, np.int32)
    segments[labels == 1] = 3
    segments[labels == 2] = 2
    segments[(labels == 3) | ((labels == 2) & (np.arange(20)[None, :] < 6))] = 1   # cup + 2 table columns
    moved = segment_truth(ann, segments)
    assert moved.all_support == {1: ((2, 1),), 2: ((3, 1),), 3: (IS_GROUND,)}
    assert moved.structure.tolist() == [3, 3, 1]
