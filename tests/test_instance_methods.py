"""instance-exemplar-subselection end to end on small box-world frames (reduced sizes)."""

from __future__ import annotations

import numpy as np
import pytest

from nyud.baselines.instance.methods import (
    ExemplarConfig,
    ExemplarSubselection,
    cut_instances,
    region_features,
)
from nyud.baselines.interface import Sample, TrainingSet
from nyud.baselines.serialization import pack, unpack
from nyud.baselines.toyscenes import VOCABULARY, random_scene, render
from nyud.metrics.cub import SegmentationTree

CFG = ExemplarConfig(boundary_rounds=5, boundary_pixels=2000, ucm_thresholds="0.2,0.5,0.8", bcfw_passes=3,
                     max_count=2, ilp_time_limit=10.0, max_train_frames=2)


def test_region_features_and_cut_instances_by_hand():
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


@pytest.fixture(scope="module")
def trained():
    rng = np.random.default_rng(0)
    samples = []
    for i in range(3):
        frame, ann, intr = render(random_scene(rng), width=160, height=120, seed=i, noise=0.001, names=VOCABULARY,
                                  frame_id=f"toy_{i:04d}/d-{i}.0-0")
        samples.append(Sample(frame, ann))
    model = ExemplarSubselection(CFG).train(TrainingSet.from_samples(samples, intr))  # uses the first 2
    return model, samples[2], intr


def test_subselection_trains_and_predicts_an_incomplete_cut(trained):
    model, sample, intr = trained
    assert model.report_["targets_selected"] > 0 and model.report_["frames"] == 2
    pred = model.predict(sample.frame, camera=intr)
    assert pred.labels.shape == sample.frame.rgb.shape[:2] and pred.labels.dtype == np.uint16
    ids = set(np.unique(pred.labels).tolist()) - {0}
    assert ids == set(pred.region_classes) and ids                      # every region has a class
    assert all(1 <= c <= 20 for c in pred.region_classes.values())      # inst20
    # the trained state survives the no-pickle archive and predicts the same
    state, _ = unpack(pack(model.state()))
    again = ExemplarSubselection(CFG)
    again.set_state(state)
    np.testing.assert_array_equal(again.predict(sample.frame, camera=intr).labels, pred.labels)


def test_two_stage_assigns_superpixels_to_the_selected_exemplars():
    from nyud.baselines.instance.methods import ExemplarTwoStage, TwoStageConfig

    rng = np.random.default_rng(0)
    samples = []
    for i in range(3):
        frame, ann, intr = render(random_scene(rng), width=160, height=120, seed=i, noise=0.001, names=VOCABULARY,
                                  frame_id=f"toy_{i:04d}/d-{i}.0-0")
        samples.append(Sample(frame, ann))
    cfg = TwoStageConfig(**{**CFG.__dict__, "slic_segments": 120, "assignment_passes": 3})
    model = ExemplarTwoStage(cfg).train(TrainingSet.from_samples(samples, intr))
    assert model.w_assign_.shape == (20 * 12 + 4,)
    pred = model.predict(samples[2].frame, camera=intr)
    ids = set(np.unique(pred.labels).tolist()) - {0}
    assert pred.labels.shape == (120, 160) and ids == set(pred.region_classes)
    assert all(1 <= c <= 20 for c in pred.region_classes.values())
    assert pred.info["superpixels"] > 50


def test_joint_models_decode_feasible_instances():
    from nyud.baselines.instance.methods import ExemplarJointUA, ExemplarJointUAP, JointConfig

    rng = np.random.default_rng(0)
    samples = []
    for i in range(3):
        frame, ann, intr = render(random_scene(rng), width=160, height=120, seed=i, noise=0.001, names=VOCABULARY,
                                  frame_id=f"toy_{i:04d}/d-{i}.0-0")
        samples.append(Sample(frame, ann))
    cfg = JointConfig(**{**CFG.__dict__, "slic_segments": 120, "assignment_passes": 3, "mplp_passes": 5})
    uap = ExemplarJointUAP(cfg).train(TrainingSet.from_samples(samples, intr))
    ua = ExemplarJointUA(cfg)
    ua.set_state(unpack(pack(uap.state()))[0])  # same training (piecewise weights + pruner)
    for model in (uap, ua):
        pred = model.predict(samples[2].frame, camera=intr)
        ids = set(np.unique(pred.labels).tolist()) - {0}
        assert ids == set(pred.region_classes)
        assert all(1 <= c <= 20 for c in pred.region_classes.values())
        assert np.isfinite(pred.info["score"]) and pred.info["dual"] >= pred.info["score"] - 1e-6
        assert pred.info["exemplar_labels_kept"] <= pred.info["exemplar_labels"]
