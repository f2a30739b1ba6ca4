"""Chapter 5 methods end to end on hand-made box scenes: the greedy tree separates what depth
separates, every tree output keeps the tree invariants, states round-trip without pickles, and
tree submissions read back."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from nyud.baselines.hierarchy.trees import check_tree
from nyud.baselines.interface import Sample, TrainingSet
from nyud.baselines.segmentation.methods import (
    BiasedUCMTree,
    GreedyRGBD,
    GreedyRGBDTree,
    GroundTruthTree,
    SegmentationConfig,
    UCMTree,
)
from nyud.baselines.toyscenes import VOCABULARY, Box, random_scene, render
from nyud.metrics.cub import SegmentationTree, coverage_upper_bound
from nyud.regions import region_map

W, H = 160, 120
GREY = (128, 128, 128)


def _texture(frame, ann, rng, name="wall"):
    """Paint the wall instances with strong random colour blotches (a textured wall)."""
    wall = np.isin(ann.labels, [ann.names.index(name) + 1])
    blotch = rng.integers(0, 255, (H // 8 + 1, W // 8 + 1, 3)).repeat(8, 0).repeat(8, 1)[:H, :W]
    rgb = frame.rgb.copy()
    rgb[wall] = blotch[wall]
    return dataclasses.replace(frame, rgb=rgb)


def _grey(boxes):
    return [dataclasses.replace(b, colour=GREY) for b in boxes]


@pytest.fixture(scope="module")
def trained():
    rng = np.random.default_rng(3)
    samples = []
    for i in range(4):
        frame, ann, intr = render(_grey(random_scene(rng)), width=W, height=H, seed=i, names=VOCABULARY,
                                  frame_id=f"toy_{i:04d}/d-{i}.0-0")
        samples.append(Sample(_texture(frame, ann, rng), ann))
    train = TrainingSet.from_samples(samples, intr)
    config = SegmentationConfig(boundary_rounds=20, boundary_pixels=3000, overseg_regions=1500,
                                overseg_min_size=5)
    tree_model = GreedyRGBDTree(config).train(train)
    return tree_model, intr, samples


def _depth_scene(rng):
    boxes = [
        Box("floor", (-3.0, 0.0, -0.05), (3.0, 6.0, 0.0), GREY),
        Box("wall", (-3.0, 4.0, 0.0), (3.0, 4.1, 3.0), GREY),
        Box("table", (-0.7, 1.8, 0.0), (0.0, 2.2, 0.8), (120, 70, 30)),   # near box
        Box("bed", (0.0, 3.0, 0.0), (0.7, 3.4, 1.3), (120, 70, 30)),      # far box, same colour, touching in the image
    ]
    frame, ann, _ = render(boxes, width=W, height=H, seed=9, names=VOCABULARY, frame_id="toy_9999/d-9.0-0")
    return _texture(frame, ann, rng), ann


def test_greedy_segmentation_separates_what_depth_separates(trained):
    tree_model, intr, _ = trained
    frame, ann = _depth_scene(np.random.default_rng(5))
    seg_model = GreedyRGBD.from_trained(tree_model)
    labels = seg_model.predict(frame, camera=intr).labels.astype(np.int64)
    near = ann.labels == VOCABULARY.index("table") + 1
    far = ann.labels == VOCABULARY.index("bed") + 1
    assert near.sum() > 200 and far.sum() > 200
    # the RGB is identical across the two boxes: only depth tells them apart
    assert np.allclose(frame.rgb[near].mean(0), frame.rgb[far].mean(0), atol=10)
    near_major = np.bincount(labels[near]).argmax()
    far_major = np.bincount(labels[far]).argmax()
    assert near_major != far_major
    # and neither box's main region leaks far into the other box
    assert (labels[far] == near_major).mean() < 0.1
    assert (labels[near] == far_major).mean() < 0.1
    # the segmentation is coarser than the oversegmentation (it merged something)
    assert np.unique(labels).size < 0.5 * seg_model.predict(frame, camera=intr).info["regions_per_stage"][0]


def test_every_tree_output_keeps_the_invariants(trained):
    tree_model, intr, samples = trained
    frame, ann = _depth_scene(np.random.default_rng(6))
    regions, _ = region_map(ann.labels, ann.instances)
    outputs = {"greedy": tree_model.predict(frame, camera=intr)}
    levels = {"ucm_thresholds": np.array([0.02, 0.05, 0.1, 0.2, 0.4])}
    ucm = UCMTree(tree_model.config)
    ucm.set_state({"cue_set": "rgbd", "boundary": tree_model.state()["boundary"], **levels})
    outputs["ucm"] = ucm.predict(frame, camera=intr)
    biased = BiasedUCMTree(tree_model.config)
    biased.set_state({"cue_set": "rgbd", "boundary": tree_model.state()["boundary"], **levels})
    outputs["biased"] = biased.predict(frame, camera=intr, regions=regions)
    outputs["gt"] = GroundTruthTree().predict(frame, camera=intr, regions=regions)
    for name, pred in outputs.items():
        tree = SegmentationTree(pred.labels.astype(np.int64) - 1, pred.tree["parent"])
        check_tree(tree, pred.tree["stage"])  # nesting, completeness, single root, stages
        cub = coverage_upper_bound(tree, regions).weighted
        if name in ("biased", "gt"):
            assert cub == pytest.approx(1.0), name
        else:
            assert 0.3 < cub <= 1.0, name


def test_state_round_trips_through_the_shared_serialization(trained):
    """State goes through nyud.baselines.serialization (estimators as skops bytes, no pickle)."""
    from nyud.baselines.serialization import pack, unpack

    tree_model, intr, samples = trained
    import io

    raw = pack(tree_model.state())
    with np.load(io.BytesIO(raw), allow_pickle=False) as npz:  # every member is a plain array
        assert all(npz[k].dtype != object for k in npz.files)
    state, _ = unpack(raw)
    assert all(hasattr(c, "predict_proba") for c in state["stages"])
    again = GreedyRGBDTree(tree_model.config)
    again.set_state(state)
    frame = samples[0].frame
    a = tree_model.predict(frame, camera=intr)
    b = again.predict(frame, camera=intr)
    assert np.array_equal(a.labels, b.labels) and np.array_equal(a.tree["parent"], b.tree["parent"])
    # the UCM method's learned levels travel with its state too
    ucm = UCMTree(tree_model.config)
    ucm.set_state({**tree_model.state(), "ucm_thresholds": np.array([0.05, 0.1, 0.2])})
    back = UCMTree(tree_model.config)
    back.set_state(unpack(pack(ucm.state()))[0])
    assert back.ucm_thresholds_ == (0.05, 0.1, 0.2)


def test_tree_submission_reads_back(trained, tmp_path):
    from nyud.baselines.segmentation.evaluate import read_tree_submission
    from nyud.baselines.submission import write_submission

    tree_model, intr, samples = trained
    split = TrainingSet.from_samples(samples[:1], intr)
    preds = {samples[0].frame.frame_id: tree_model.predict(samples[0].frame, camera=intr)}
    write_submission(tmp_path / "sub", tree_model, split, preds)
    manifest, trees = read_tree_submission(tmp_path / "sub")
    assert manifest["task"] == "tree"
    tree, stage = trees[samples[0].frame.frame_id]
    assert np.array_equal(tree.parent, preds[samples[0].frame.frame_id].tree["parent"])


@pytest.fixture(scope="module")
def toy_store(tmp_path_factory):
    from nyud.camera import CameraParams
    from nyud.store import DatasetStore

    rng = np.random.default_rng(11)
    root = tmp_path_factory.mktemp("store")
    samples, intr = [], None
    for i in range(3):
        frame, ann, intr = render(random_scene(rng), width=W, height=H, seed=i, names=VOCABULARY,
                                  frame_id=f"toy_{i:04d}/d-{i}.0-0")
        samples.append((frame, ann))
    with DatasetStore(root).create("toy", "1.0.0", names=VOCABULARY, camera=CameraParams(rgb=intr, depth=intr)) as w:
        for frame, ann in samples:
            w.add_frame(frame, ann)
        ids = [f.frame_id for f, _ in samples]
        w.set_splits({"default": {"train": ids[:2], "test": ids[2:]}})
    return root


def test_nyud_score_reads_our_tree_submissions(toy_store, tmp_path):
    """fit -> predict -> ``nyud score`` for the ground-truth tree: CUB 1 through the tree task."""
    import json

    from nyud.cli import main

    model, sub, out = tmp_path / "gt.zip", tmp_path / "gt-sub", tmp_path / "gt.json"
    common = ["--store", str(toy_store)]
    assert main(["--quiet", "baseline", "fit", "proposals-gt-height1", "--dataset", "toy@1.0.0", "-o", str(model),
                 *common]) == 0
    assert main(["--quiet", "baseline", "predict", "proposals-gt-height1", "--model", str(model),
                 "--dataset", "toy@1.0.0", "-o", str(sub), *common]) == 0
    db = tmp_path / "leaderboard.sqlite"
    assert main(["--quiet", "score", str(sub), *common, "-o", str(out), "--record", "--db", str(db)]) == 0
    result = json.loads(out.read_text())
    assert result["task"] == "tree"
    assert result["metrics"]["weighted_cub"] == pytest.approx(1.0)
    # recorded on the leaderboard as a tree result (what Table 5.2 reads)
    from nyud.leaderboard.store import ResultsStore

    with ResultsStore(db, datasets=toy_store) as store:
        rows = store.results(task="tree")
    assert [r.method for r in rows] == ["proposals-gt-height1"]
    assert rows[0].metrics["weighted_cub"] == pytest.approx(1.0)
    # and Table 5.2 shows it, as nyud's own oracle row (no thesis number, never ranked)
    from nyud.leaderboard.tables import TABLES_BY_ID, compute_table

    table = compute_table(TABLES_BY_ID["5.2"], rows)
    assert [row.labels for row in table.rows] == [("GT", "Height-1 ground-truth tree (oracle)")]
    assert table.rows[0].cells[0].mean == pytest.approx(100.0) and not table.rows[0].cells[0].best


def test_frame_by_frame_training_is_the_whole_split_training(trained):
    # the fit streams the frames (a benchmark split's cues do not fit in memory); it must learn
    # exactly what training on every frame's arrays held at once learns
    from nyud.baselines.hierarchy.greedy import GreedyMerger
    from nyud.baselines.segmentation.pipeline import (
        fit_boundary_classifier,
        frame_inputs,
        split_arrays,
    )

    tree_model, intr, samples = trained
    config = tree_model.config
    arrays = split_arrays(TrainingSet.from_samples(samples, intr), cue_set="rgbd", geometry=config.geometry(),
                          annotated_only=True)
    boundary = fit_boundary_classifier(arrays, config.boundary("rgbd"))
    merger = GreedyMerger(config.greedy("rgbd")).fit([frame_inputs(a, boundary, config.oversegment())
                                                      for a in arrays])
    probe = arrays[1].cues
    assert np.array_equal(boundary.predict_map(probe), tree_model.boundary_.predict_map(probe))
    assert merger.training_pairs_ == tree_model.merger_.training_pairs_
    frame = frame_inputs(arrays[2], boundary, config.oversegment())
    group = np.arange(frame.n_leaves)
    adj, x = frame.sums("rgbd").features(group)
    for ours, theirs in zip(merger.classifiers_, tree_model.merger_.classifiers_):
        assert np.array_equal(ours.predict_proba(x), theirs.predict_proba(x))
