"""Chapter 6's registered methods end to end on small box-world frames (reduced sizes).

One joint model is trained (stage 1, stage 2 over superpixels with τ chosen on a held-out
training frame, the exemplar pruner, the §6.4 scales chosen on that frame); the other
superpixel methods share its state, as they share its parts. The pixel model trains on its own
at half the working resolution.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from nyud.baselines.instance.methods import (
    ExemplarJointUA,
    ExemplarJointUAP,
    ExemplarPixels,
    ExemplarSubselection,
    ExemplarSuperpixels,
    ExemplarSuperpixelsInput,
    ExemplarTwoStage,
    JointConfig,
    cut_instances,
    exemplar_instances,
    region_features,
)
from nyud.baselines.interface import Sample, TrainingSet
from nyud.baselines.serialization import pack, unpack
from nyud.baselines.toyscenes import VOCABULARY, random_scene, render
from nyud.metrics.cub import SegmentationTree
from nyud.regions import region_map

CFG = JointConfig(boundary_rounds=5, boundary_pixels=2000, ucm_thresholds="0.2,0.5,0.8", bcfw_passes=3,
                  max_count=2, ilp_time_limit=10.0, slic_segments=120, assignment_passes=3, mplp_passes=5,
                  tau_grid="0,1", exemplar_scale_grid="1,2", pairwise_scale_grid="1", validation_mplp_passes=3,
                  validation_fraction=0.25)


def test_region_features_cut_and_exemplar_instances_by_hand():
    tree = SegmentationTree(np.array([[0, 0, 1, 1]]), np.array([2, 2, -1]))
    rgb = np.zeros((1, 4, 3), np.uint8)
    rgb[0, 2:] = 255
    f = region_features(tree, rgb, np.array([[0.0, 0.2, 0.4, 0.6]]), None)
    np.testing.assert_allclose(f[:, 1], np.log([0.5, 0.5, 1.0]))
    np.testing.assert_allclose(f[:, 2], [0.0, 1.0, 0.5])
    np.testing.assert_allclose(f[:, 5], [0.1, 0.5, 0.3])
    regions, classes = cut_instances(tree, np.array([0, 4, 0]))
    np.testing.assert_array_equal(regions, [[0, 0, 1, 1]])
    assert classes == {1: 4}
    # overlapping eq. 6.8 exemplars: the root (painted first) loses the leaf's pixels to the leaf
    regions, classes = exemplar_instances(tree, np.array([2, 0]), np.array([7, 3]))
    np.testing.assert_array_equal(regions, [[2, 2, 1, 1]])
    assert classes == {1: 7, 2: 3}


def _samples(n):
    rng = np.random.default_rng(0)
    out = []
    for i in range(n):
        frame, ann, intr = render(random_scene(rng), width=160, height=120, seed=i, noise=0.001, names=VOCABULARY,
                                  frame_id=f"toy_{i:04d}/d-{i}.0-0")
        out.append(Sample(frame, ann))
    return out, intr


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    from nyud.baselines.cache import FeatureCache

    samples, intr = _samples(6)
    model = ExemplarJointUAP(CFG)
    model.cache = FeatureCache(tmp_path_factory.mktemp("exemplar-cache"))  # empty: every part trained
    model.train(TrainingSet.from_samples(samples[:4], intr))
    return model, samples, intr


def test_memoised_parts_are_the_trained_ones_and_skip_the_fit_frames(trained, monkeypatch):
    from nyud.baselines.instance import methods

    model, samples, intr = trained
    assert "memoised_parts" not in model.report_          # the fixture's cache started empty
    prepared = []

    def spy(split, **kw):
        prepared.extend(split.frame_ids)
        return prepare(split, **kw)

    prepare = methods.prepare_frames
    monkeypatch.setattr(methods, "prepare_frames", spy)
    two = ExemplarTwoStage(model.config)
    two.cache = model.cache
    two.train(TrainingSet.from_samples(samples[:4], intr))
    assert two.report_["memoised_parts"] == ["stage1", "stage2"]
    assert prepared == model.report_["validation_frames"]  # its own τ choice only
    for name in ("w_", "mean_", "std_", "w_assign_"):     # the from-scratch model's parts, exactly
        np.testing.assert_array_equal(getattr(two, name), getattr(model, name))
    assert two.tau_ == model.tau_ and two.report_["tau_validation_weighted_coverage"] == \
        model.report_["tau_validation_weighted_coverage"]


def _like(cls, model):
    other = cls(model.config)
    other.set_state(unpack(pack(model.state()))[0])  # the no-pickle archive round trip
    return other


def _check_instances(pred, shape=(120, 160)):
    ids = set(np.unique(pred.labels).tolist()) - {0}
    assert pred.labels.shape == shape and pred.labels.dtype == np.uint16
    assert ids == set(pred.region_classes)                          # every region has a class
    assert all(1 <= c <= 20 for c in pred.region_classes.values())  # inst20


def test_hyper_parameters_are_chosen_on_held_out_training_frames(trained):
    model, samples, _ = trained
    r = model.report_
    train_ids = {s.frame.frame_id for s in samples[:4]}
    assert len(r["validation_frames"]) == 1 and set(r["validation_frames"]) <= train_ids
    assert not set(r["validation_frames"]) & set(r["fit_frames"])
    assert r["tau"] in (0.0, 1.0) and len(r["tau_validation_weighted_coverage"]) == 2
    best = int(np.argmax(r["tau_validation_weighted_coverage"]))
    assert r["tau"] == r["tau_grid"][best]
    assert len(r["scale_validation_weighted_coverage"]) == 2 and r["exemplar_scale"] in (1.0, 2.0)
    # pruning's cost on the training frames is reported; it can only lower the reachable coverage
    assert 0 <= r["pruning_labels_removed"] <= 1
    assert r["pruning_coverage_after"] <= r["pruning_coverage_before"] + 1e-12


def test_stage_one_and_two_stage_share_the_trained_parts(trained):
    model, samples, intr = trained
    sub = _like(ExemplarSubselection, model)
    pred = sub.predict(samples[4].frame, camera=intr)
    _check_instances(pred)
    assert pred.region_classes
    two = _like(ExemplarTwoStage, model)
    pred2 = two.predict(samples[4].frame, camera=intr)
    _check_instances(pred2)
    assert pred2.info["sites"] > 50 and pred2.info["exemplars"] == len(pred.region_classes)


def test_table_6_4_superpixel_rows_start_from_the_ground_truth_exemplars(trained):
    model, samples, intr = trained
    frame = samples[5].frame
    regions, _ = region_map(samples[5].annotation.labels, samples[5].annotation.instances)
    inp = _like(ExemplarSuperpixelsInput, model).predict(frame, camera=intr, regions=regions)
    _check_instances(inp)
    out = _like(ExemplarSuperpixels, model).predict(frame, camera=intr, regions=regions)
    _check_instances(out)
    # stage 2 labels the sites with the input exemplars only
    assert len(out.region_classes) <= inp.info["exemplars"]
    with pytest.raises(Exception, match="ground-truth"):
        _like(ExemplarSuperpixels, model).predict(frame, camera=intr)


def test_joint_models_decode_feasible_instances(trained):
    model, samples, intr = trained
    for m in (model, _like(ExemplarJointUA, model)):
        pred = m.predict(samples[4].frame, camera=intr)
        _check_instances(pred)
        assert np.isfinite(pred.info["score"]) and pred.info["dual"] >= pred.info["score"] - 1e-6
        assert pred.info["exemplar_labels_kept"] <= pred.info["exemplar_labels"]


def test_prediction_is_image_parallel_on_dask_with_identical_results(trained):
    from nyud.baselines.submission import predict_split

    model, samples, intr = trained
    two = _like(ExemplarTwoStage, model)
    split = TrainingSet.from_samples(samples[4:], intr)
    serial = predict_split(two, split)
    parallel = predict_split(two, split, workers=2)
    assert list(serial) == list(parallel)
    for fid in serial:
        np.testing.assert_array_equal(serial[fid].labels, parallel[fid].labels)
        assert serial[fid].region_classes == parallel[fid].region_classes


def test_pixel_sites_at_half_working_resolution():
    samples, intr = _samples(4)
    cfg = dataclasses.replace(CFG, work_scale=0.5, tau_grid="1", bcfw_passes=2, assignment_passes=2,
                              validation_fraction=0.0)
    model = ExemplarPixels(cfg).train(TrainingSet.from_samples(samples[:3], intr))
    assert model.report_["sites"] == "pixels" and model.report_["work_scale"] == 0.5
    regions, _ = region_map(samples[3].annotation.labels, samples[3].annotation.instances)
    pred = model.predict(samples[3].frame, camera=intr, regions=regions)
    _check_instances(pred)                        # brought back to the frame's full size
    assert pred.info["sites"] == 60 * 80          # every working pixel a site


def test_demo_driver_shares_parts_into_loadable_models(trained, tmp_path):
    from nyud.baselines import artifacts
    from nyud.baselines.instance.demo import _shared

    model, samples, intr = trained
    model.trained_on = model.trained_on or TrainingSet.from_samples(samples[:4], intr).info
    sub = _shared(ExemplarSubselection, model)
    artifacts.save(sub, tmp_path / "sub.zip")
    again = artifacts.load(tmp_path / "sub.zip")                   # its own config class, not the joint's
    assert type(again.config).__name__ == "ExemplarConfig"
    np.testing.assert_array_equal(again.predict(samples[4].frame, camera=intr).labels,
                                  sub.predict(samples[4].frame, camera=intr).labels)


def test_training_with_two_workers_is_training_with_one():
    """The config's ``workers`` (``nyud reproduce`` gives a lone job its ``--workers``; an
    execution-only key, not a protocol change) leaves the trained model and its predictions as
    they are with one worker."""
    samples, intr = _samples(4)
    cfg = dataclasses.replace(CFG, tau_grid="1", bcfw_passes=2, assignment_passes=2, validation_fraction=0.0)
    one = ExemplarTwoStage(cfg).train(TrainingSet.from_samples(samples[:3], intr))
    two = ExemplarTwoStage(dataclasses.replace(cfg, workers=2)).train(TrainingSet.from_samples(samples[:3], intr))
    regions, _ = region_map(samples[3].annotation.labels, samples[3].annotation.instances)
    a = one.predict(samples[3].frame, camera=intr, regions=regions)
    b = two.predict(samples[3].frame, camera=intr, regions=regions)
    np.testing.assert_array_equal(a.labels, b.labels)
    assert a.region_classes == b.region_classes
    for key in ("w", "mean", "std", "w_assign"):    # the trained weights, bit for bit
        np.testing.assert_array_equal(one.state()[key], two.state()[key])
    assert one.tau_ == two.tau_
