"""Global tree-cut baselines end to end on tiny toy scenes (SEG trees + SIFT, reduced settings),
and the Table 5.3 driver's split and mean-diagonal against hand computation."""

from __future__ import annotations

import numpy as np
import pytest

from nyud.baselines.interface import Sample, TrainingSet
from nyud.baselines.segmentation.global_methods import GlobalCutConfig, SegTreesSift
from nyud.baselines.segmentation.region_features_table import mean_diagonal, split_thirds
from nyud.baselines.toyscenes import VOCABULARY, random_scene, render
from nyud.metrics.coverage import coverage_scores
from nyud.regions import region_map


def _toy_samples(rng, count: int = 4) -> tuple[list[Sample], object]:
    """``count`` small rendered toy frames with their annotations, and the camera intrinsics."""
    samples, intr = [], None
    for k in range(count):
        frame, ann, intr = render(random_scene(rng), width=96, height=72, pitch_deg=12, names=VOCABULARY,
                                  frame_id=f"toy_{k:04d}/d-0.0-{k}", seed=k)
        samples.append(Sample(frame, ann))
    return samples, intr


def test_split_thirds_and_mean_diagonal():
    part = split_thirds(9, seed=0)
    assert np.bincount(part).tolist() == [3, 3, 3]
    assert split_thirds(9, seed=0).tolist() == part.tolist()
    # class 1: 2 of 2 right, class 2: 1 of 3 right -> (1 + 1/3) / 2
    assert mean_diagonal(np.array([1, 1, 2, 2, 2]), np.array([1, 1, 2, 1, 1])) == pytest.approx(2 / 3)


@pytest.mark.slow
def test_seg_trees_sift_fits_predicts_and_round_trips():
    rng = np.random.default_rng(4)
    samples, intr = [], None
    for k in range(4):
        frame, ann, intr = render(random_scene(rng), width=128, height=96, pitch_deg=12, names=VOCABULARY,
                                  frame_id=f"toy_{k:04d}/d-0.0-{k}", seed=k)
        samples.append(Sample(frame, ann))
    cfg = GlobalCutConfig(slack_weights="10", max_passes=4, boundary_rounds=8, boundary_pixels=800,
                          ucm_thresholds="0.25,0.5,0.75", sift_atoms=16)
    model = SegTreesSift(cfg)
    model.train(TrainingSet.from_samples(samples[:3], intr))
    report = model.report_
    assert report["train_frames"] == 3 and report["slack_weight"] == 10.0
    assert report["lambda_bcfw"] == pytest.approx(0.1)
    assert report["bcfw"]["inexact_oracles"] == 0 and report["bcfw"]["gap"] >= -1e-9
    test = samples[3]
    pred = model.predict(test.frame, camera=intr)
    truth, _ = region_map(test.annotation.labels, test.annotation.instances)
    assert pred.labels.shape == truth.shape and pred.labels.min() >= 1  # a complete cut
    assert set(pred.region_classes) == set(np.unique(pred.labels).tolist())
    assert all(1 <= c <= 20 for c in pred.region_classes.values())
    assert coverage_scores(pred.labels.astype(np.int64), truth).weighted > 0.8  # toy scenes are easy
    again = SegTreesSift(cfg)
    again.set_state(model.state())
    np.testing.assert_array_equal(again.predict(test.frame, camera=intr).labels, pred.labels)


@pytest.mark.slow
def test_seg_plus_gt_trees_train_on_both_tree_kinds_and_gtseg_reads_the_truth():
    """SEG + GT trees (Table 5.4): every training frame gives a UCM tree (coverage loss) and a
    height-1 ground-truth tree (Hamming loss); GT-SEG trees are biased by the test truth."""
    from nyud.baselines.segmentation.global_methods import GTSegTreesCNN, SegGTTreesCNN

    rng = np.random.default_rng(7)
    samples, intr = _toy_samples(rng)
    cfg = GlobalCutConfig(slack_weights="10", max_passes=3, boundary_rounds=6, boundary_pixels=600,
                          ucm_thresholds="0.3,0.6", cnn_epochs=1, cnn_hidden=8, cnn_max_windows=64)
    train = TrainingSet.from_samples(samples[:3], intr)
    test = samples[3]
    truth, _ = region_map(test.annotation.labels, test.annotation.instances)

    model = SegGTTreesCNN(cfg)
    model.train(train)
    report = model.report_
    assert report["train_frames"] == 3 and report["train_trees"] == 6  # SEG + GT per frame
    assert report["bcfw"]["inexact_oracles"] == 0
    pred = model.predict(test.frame, camera=intr)
    assert pred.labels.shape == truth.shape and pred.labels.min() >= 1  # a complete cut
    assert all(1 <= c <= 20 for c in pred.region_classes.values())

    upper = GTSegTreesCNN(cfg)
    assert upper.uses_ground_truth
    upper.train(train)
    with pytest.raises(Exception, match="ground truth"):
        upper.predict(test.frame, camera=intr)
    biased = upper.predict(test.frame, camera=intr, regions=truth)
    assert set(biased.region_classes) == set(np.unique(biased.labels).tolist())
    # toy scenes are easy, and the biased tree contains the ground-truth regions themselves
    assert coverage_scores(pred.labels.astype(np.int64), truth).weighted > 0.8
    assert coverage_scores(biased.labels.astype(np.int64), truth).weighted > 0.8


def test_table_53_rows_are_recorded_and_appear_in_the_leaderboard_table(tmp_path):
    from nyud.baselines.segmentation.region_features_table import ROWS, table_results
    from nyud.leaderboard.records import record_results
    from nyud.leaderboard.store import ResultsStore
    from nyud.leaderboard.tables import TABLES, compute_tables

    rows = {method: {"title": title, "region_accuracy": 0.5 + k / 100, "region_class_accuracy": 0.25,
                     "C": 1.0} for k, (title, method, _, _) in enumerate(ROWS)}
    report = {"rows": rows, "frames": 9, "regions": 30, "regions_per_part": [10, 10, 10], "cnn": {},
              "scale": 0.5, "seed": 0}
    dataset = {"name": "synthetic", "version": "1.0.0", "content_hash": "ab" * 32}
    results = table_results(report, dataset, reduced="a test")
    assert {r["task"] for r in results} == {"region-classes"} and len(results) == len(ROWS)
    assert all(r["provenance"] == "reported" and r["counts"] == {"regions": 10} for r in results)
    db = tmp_path / "lb.sqlite"
    assert len(record_results(results, db=db, check_dataset=False)) == len(ROWS)
    with ResultsStore(db) as store:
        table = next(t for t in compute_tables(store, specs=[s for s in TABLES if s.id == "5.3"]))
    values = {row.methods[0]: [c.mean for c in row.cells] for row in table.rows}
    for k, (_, method, _, _) in enumerate(ROWS):  # per cent, as the table shows them
        assert values[method] == pytest.approx([50 + k, 25.0])


@pytest.mark.slow
def test_shared_work_trains_and_predicts_exactly_as_alone():
    """Models sharing a SharedWork memo (the demo's global_demo driver) compute the common steps
    once and end with the very weights and predictions of their own separate training."""
    from nyud.baselines.segmentation.global_methods import (
        SegTreesCNN,
        SegTreesCNNHamming,
        SharedWork,
    )

    rng = np.random.default_rng(5)
    samples, intr = _toy_samples(rng)
    cfg = GlobalCutConfig(slack_weights="10", max_passes=2, boundary_rounds=6, boundary_pixels=600,
                          ucm_thresholds="0.3,0.6", cnn_epochs=1, cnn_hidden=8, cnn_max_windows=64)
    train = TrainingSet.from_samples(samples[:3], intr)
    alone = SegTreesCNN(cfg)
    alone.train(train)
    shared = SharedWork()
    first, second = SegTreesCNNHamming(cfg), SegTreesCNN(cfg)
    for model in (first, second):
        model.shared = shared
        model.train(train)
    assert shared.hits > 0 and second.boundary_ is first.boundary_ and second.cnn_ is first.cnn_
    np.testing.assert_array_equal(second.w_, alone.w_)
    assert second.phi_scale_ == alone.phi_scale_
    for model in (first, second):
        model.predict(samples[3].frame, camera=intr)  # the test frame's base is computed once
    np.testing.assert_array_equal(second.predict(samples[3].frame, camera=intr).labels,
                                  alone.predict(samples[3].frame, camera=intr).labels)


@pytest.mark.slow
def test_two_dask_workers_train_the_same_model_and_the_report_is_written(tmp_path):
    """Features and BCFW oracles on 2 dask worker processes give the very weights of the serial
    run; the slack weight is chosen on validation frames with warm starts, and the training
    report (phases, every pass's gap, oracle CPU, time-outs) is written next to the model."""
    import json

    rng = np.random.default_rng(6)
    samples, intr = _toy_samples(rng, count=5)
    train = TrainingSet.from_samples(samples, intr)
    base = dict(slack_weights="1,10", validation_fraction=0.4, max_passes=2, boundary_rounds=4,
                boundary_pixels=300, ucm_thresholds="0.3,0.6", sift_atoms=8)
    serial = SegTreesSift(GlobalCutConfig(**base))
    serial.training_report_path = tmp_path / "serial.training.json"
    serial.train(train)
    parallel = SegTreesSift(GlobalCutConfig(**base, workers=2))
    parallel.train(train)
    np.testing.assert_array_equal(serial.w_, parallel.w_)
    assert serial.c_ == parallel.c_
    # frame-parallel prediction (what `nyud reproduce` runs for a lone job) gives the serial one
    from nyud.baselines.submission import predict_split

    test = TrainingSet.from_samples(samples[:2], intr)
    one, two = predict_split(parallel, test), predict_split(parallel, test, workers=2)
    assert list(one) == list(two)
    for fid in one:
        np.testing.assert_array_equal(one[fid].labels, two[fid].labels)
        assert one[fid].region_classes == two[fid].region_classes
    report = json.loads((tmp_path / "serial.training.json").read_text())
    assert report["status"] == "done" and report["train_frames"] == 5
    assert set(report["phases"]) == {"frame_inputs", "boundary_and_semantic_training",
                                     "trees_features_targets", "slack_weight_choice", "final_bcfw"}
    runs = report["validation"]["runs"]
    assert [r["slack_weight"] for r in runs] == [1.0, 10.0]
    assert not runs[0]["bcfw"]["warm_start"] and runs[1]["bcfw"]["warm_start"]
    assert report["bcfw"]["warm_start"] and report["bcfw"]["inexact_oracles"] == 0
    trace = report["bcfw"]["trace"]
    assert [r["epoch"] for r in trace] == list(range(len(trace))) and len(trace) >= 2
    assert all(r["gap"] >= -1e-9 and r["oracle_cpu_seconds"] >= 0 for r in trace)


@pytest.mark.slow
def test_a_stopped_training_continues_from_its_checkpoints_to_the_same_model(tmp_path, monkeypatch):
    """A fit stopped in the middle of its BCFW runs (here: after the 4th pass checkpoint, in the
    validation grid's second run) and started again with the same inputs continues from the
    saved passes and ends with the very weights and slack weight of a fit never stopped;
    checkpoints of other inputs are removed, not resumed."""
    import json

    from nyud.baselines.learning import bcfw
    from nyud.baselines.segmentation import global_methods

    rng = np.random.default_rng(6)
    samples, intr = _toy_samples(rng, count=4)
    train = TrainingSet.from_samples(samples, intr)
    cfg = GlobalCutConfig(slack_weights="1,10", validation_fraction=0.5, max_passes=3, gap_tolerance=0.0,
                          boundary_rounds=4, boundary_pixels=300, ucm_thresholds="0.3,0.6", sift_atoms=8)
    whole = SegTreesSift(cfg)
    whole.train(train)

    folder = tmp_path / "model.checkpoint"
    folder.mkdir()
    (folder / "key.json").write_text(json.dumps({"key": "another training"}))
    (folder / "bcfw-final-C10.npz").write_bytes(b"not this training's")
    saved = []

    def stop_after_four(path, checkpoint):
        bcfw.save_checkpoint(path, checkpoint)
        saved.append(path.name)
        if len(saved) == 4:
            raise KeyboardInterrupt

    monkeypatch.setattr(global_methods, "save_checkpoint", stop_after_four)
    stopped = SegTreesSift(cfg)
    stopped.checkpoint_dir = folder
    with pytest.raises(KeyboardInterrupt):
        stopped.train(train)
    assert saved == ["bcfw-validation-C1.npz"] * 3 + ["bcfw-validation-C10.npz"]
    assert not (folder / "bcfw-final-C10.npz").exists()  # the other training's file is gone
    monkeypatch.setattr(global_methods, "save_checkpoint", bcfw.save_checkpoint)
    again = SegTreesSift(cfg)
    again.checkpoint_dir = folder
    again.training_report_path = tmp_path / "again.training.json"
    again.train(train)
    np.testing.assert_array_equal(again.w_, whole.w_)
    assert again.c_ == whole.c_
    report = json.loads((tmp_path / "again.training.json").read_text())
    # C = 1 had finished its 3 passes (only its last sweeps again), C = 10 had done one
    assert [(r["stage"], r["slack_weight"], r["at_pass"]) for r in report["resumed"]] == [
        ("validation", 1.0, 3), ("validation", 10.0, 1)]
    runs = report["validation"]["runs"]
    assert [r["weighted_coverage"] for r in runs] == [r["weighted_coverage"] for r in whole.report_["validation"]["runs"]]


@pytest.mark.slow
def test_the_fit_cache_serves_the_per_frame_work_and_changes_nothing(tmp_path, monkeypatch):
    """With a cache (``nyud baseline fit --cache``) a second fit on the same dataset version reads
    the learned parts and every frame's trees, features and targets back instead of computing them,
    and ends with the very weights of a fit without the cache; a method with the other loss shares
    the learned parts but not the frames (their targets differ); a lost learned entry makes every
    frame entry miss (they are keyed by the learned parts they were computed with)."""
    import dataclasses
    import json

    from nyud.baselines.cache import FeatureCache
    from nyud.baselines.segmentation import global_methods
    from nyud.baselines.segmentation.global_methods import SegTreesCNN, SegTreesCNNHamming
    from nyud.baselines.serialization import unpack

    rng = np.random.default_rng(5)
    samples, intr = _toy_samples(rng, count=3)
    inline = TrainingSet.from_samples(samples, intr)
    train = dataclasses.replace(inline, info=dataclasses.replace(inline.info, content_hash="cd" * 32))
    cfg = GlobalCutConfig(slack_weights="10", max_passes=2, boundary_rounds=6, boundary_pixels=600,
                          ucm_thresholds="0.3,0.6", cnn_epochs=1, cnn_hidden=8, cnn_max_windows=64)
    plain = SegTreesCNN(cfg)
    plain.train(train)

    calls = {"trees": 0, "inputs": 0}
    real_trees, real_inputs = global_methods._training_trees, global_methods._training_inputs

    def counted_trees(*args):
        calls["trees"] += 1
        return real_trees(*args)

    def counted_inputs(*args):
        calls["inputs"] += 1
        return real_inputs(*args)

    monkeypatch.setattr(global_methods, "_training_trees", counted_trees)
    monkeypatch.setattr(global_methods, "_training_inputs", counted_inputs)

    def fit(cls, report):
        model = cls(cfg)
        model.cache = FeatureCache(tmp_path / "cache")
        model.training_report_path = tmp_path / report
        model.train(train)
        return model, json.loads((tmp_path / report).read_text())["phases"]

    first, phases = fit(SegTreesCNN, "first.json")
    assert calls == {"trees": 3, "inputs": 3} and phases["trees_features_targets"]["cached_frames"] == 0
    np.testing.assert_array_equal(first.w_, plain.w_)
    entries = sorted(tmp_path.joinpath("cache").rglob("*.npz"))
    assert len(entries) == 4  # the learned parts + 3 frames

    second, phases = fit(SegTreesCNN, "second.json")
    assert calls == {"trees": 3, "inputs": 3}  # nothing computed again
    assert phases["frame_inputs"]["cached"] and phases["trees_features_targets"]["cached_frames"] == 3
    np.testing.assert_array_equal(second.w_, plain.w_)
    assert second.phi_scale_ == plain.phi_scale_ and second.c_ == plain.c_
    test = samples[0].frame
    np.testing.assert_array_equal(second.predict(test, camera=intr).labels, plain.predict(test, camera=intr).labels)

    _, phases = fit(SegTreesCNNHamming, "hamming.json")  # same learned parts, other targets
    assert calls == {"trees": 6, "inputs": 3} and phases["frame_inputs"]["cached"]

    for path in tmp_path.joinpath("cache").rglob("*.npz"):  # lose the learned entry (the others stay)
        value, _ = unpack(path.read_bytes())
        if "token" in value:
            path.write_bytes(b"damaged")
    third, phases = fit(SegTreesCNN, "third.json")
    assert calls == {"trees": 9, "inputs": 6} and phases["trees_features_targets"]["cached_frames"] == 0
    np.testing.assert_array_equal(third.w_, plain.w_)


def test_fit_cache_keys_name_the_settings_the_features_read(tmp_path):
    """The fit cache's keys change with a setting of the per-frame work and with a user's ONNX
    model's content, not with a BCFW-only setting; an unreadable model file does not raise here
    (its loader reports it, naming the file)."""
    from nyud.baselines.segmentation.fit_cache import feature_settings, frame_key, learned_key

    keys = ("workers", "scheduler", "verbose")

    def key(cfg):
        return learned_key("ab" * 32, ["f1", "f2"], "cam", "cnn", feature_settings(cfg, keys))

    base = key(GlobalCutConfig())
    assert key(GlobalCutConfig(max_passes=3, slack_weights="1", workers=4)) == base
    assert key(GlobalCutConfig(boundary_rounds=7)) != base
    model = tmp_path / "m.onnx"
    model.write_bytes(b"one")
    first = key(GlobalCutConfig(cnn_model=str(model)))
    model.write_bytes(b"two")
    assert key(GlobalCutConfig(cnn_model=str(model))) != first
    assert feature_settings(GlobalCutConfig(cnn_model=str(tmp_path / "missing.onnx")), keys)["cnn_model_sha256"] is None
    settings = feature_settings(GlobalCutConfig(), keys)
    one = frame_key("ab" * 32, "f1", "cam", ["seg"], "coverage", "cnn", settings, "t1")
    assert one != frame_key("ab" * 32, "f1", "cam", ["seg"], "hamming", "cnn", settings, "t1")
    assert one != frame_key("ab" * 32, "f1", "cam", ["seg"], "coverage", "cnn", settings, "t2")
