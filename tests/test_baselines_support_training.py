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
    coef_a = first.ds.model[-1].coef_
    coef_b = second.ds.model[-1].coef_
    assert coef_a.shape != coef_b.shape or not np.allclose(coef_a, coef_b)   # ... the model was not
    again = fit(samples)
    np.testing.assert_array_equal(again.ds.model[-1].coef_, coef_a)  # same labels: the memo holds
