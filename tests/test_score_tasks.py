"""The task registry and the tasks it added: tree, instance with classes, completion.

Each scored value is checked against a direct call of the metric (or a hand count), and each
malformed payload against the one problem it must produce."""

from __future__ import annotations

import importlib
import json
import pkgutil
from dataclasses import dataclass

import numpy as np
import pytest

from nyud.errors import SubmissionError
from nyud.io import npz_bytes
from nyud.metrics.coverage import coverage_scores, gt_region_ids
from nyud.metrics.cub import SegmentationTree, coverage_upper_bound
from nyud.metrics.options import ScoreOptions
from nyud.metrics.scoring import score_submission
from nyud.metrics.semantic import confusion_matrix, scores_from_confusion
from nyud.metrics.tasks import all_tasks, get_task, task_names
from nyud.metrics.tasks.tree import oracle_grouping_coverage
from tests.test_score_submission import SHAPE, MemoryGroundTruth, make_annotation, write_png


@pytest.fixture
def gt():
    anns = {a.frame_id: a for a in (make_annotation(i) for i in range(4))}
    ids = list(anns)
    return MemoryGroundTruth(annotations=anns, splits={"default": {"train": ids[:1], "test": ids[1:]}})


def manifest(root, task, **extra):
    root.mkdir(exist_ok=True)
    (root / "manifest.json").write_text(json.dumps(
        {"method": "m", "task": task, "dataset": "toy@1.0.0", "split": "test", **extra}))
    return root


# ------------------------------------------------------------------------------ registry
def test_registry_declares_every_task_once_with_consistent_keys():
    names = task_names()
    assert names == tuple(t.name for t in all_tasks()) and len(set(names)) == len(names)
    assert {"semantic", "instance", "tree", "support", "structure", "extent", "completion"} <= set(names)
    for task in all_tasks():
        assert task.headline in task.result_keys, task
        assert task.columns[0].key == task.headline, task
        assert all(c.key in task.result_keys for c in task.columns), task
    with pytest.raises(Exception, match="unknown task"):
        get_task("depth")


def test_schema_cli_and_baselines_read_the_registry():
    from nyud.baselines import interface
    from nyud.leaderboard import schema

    assert schema.TASKS == task_names() == interface.TASKS
    assert {"weighted_cub", "completion_accuracy"} <= schema.FRACTION_METRICS


def test_no_public_metrics_name_is_also_a_submodule():
    import nyud.metrics as metrics

    submodules = {m.name for m in pkgutil.iter_modules(metrics.__path__)}
    assert not submodules & set(metrics.__all__)
    # `from nyud.metrics import coverage` is the module, whatever was imported before
    importlib.import_module("nyud.metrics.cub")
    from nyud.metrics import coverage

    assert coverage.__name__ == "nyud.metrics.coverage"


# ------------------------------------------------------------------------------ tree
def block_tree(shape=SHAPE):
    """Leaves: 4x4 blocks; stage 1: 2x2 leaves; stage 2: left/right halves; stage 3: root."""
    h, w = shape
    rows, cols = h // 4, w // 4
    leaf = (np.arange(h)[:, None] // 4) * cols + np.arange(w)[None, :] // 4
    n_leaves = rows * cols
    parent, stage = [], []
    level1 = {}
    for r in range(rows):
        for c in range(cols):
            level1.setdefault((r // 2, c // 2), len(level1))
    base1 = n_leaves
    base2 = base1 + len(level1)
    half = cols // 4  # level-1 columns per half
    root = base2 + 2
    for r in range(rows):
        for c in range(cols):
            parent.append(base1 + level1[(r // 2, c // 2)])
            stage.append(0)
    for (_, c2), _ in sorted(level1.items(), key=lambda kv: kv[1]):
        parent.append(base2 + (0 if c2 < half else 1))
        stage.append(1)
    parent += [root, root, -1]
    stage += [2, 2, 3]
    return leaf, np.array(parent), np.array(stage)


def write_tree(root, fid, leaf, parent, stage=None, *, as_json=False):
    write_png(root / f"{fid}.png", leaf + 1)
    if as_json:
        body = {"parent": parent.tolist(), **({"stage": stage.tolist()} if stage is not None else {})}
        (root / f"{fid}.tree.json").write_text(json.dumps(body))
    else:
        arrays = {"parent": parent, **({"stage": stage} if stage is not None else {})}
        (root / f"{fid}.tree.npz").write_bytes(npz_bytes(arrays))


def test_tree_scores_equal_direct_cub_and_stage_curves(tmp_path, gt):
    root = manifest(tmp_path / "t", "tree")
    leaf, parent, stage = block_tree()
    test_ids = gt.splits["default"]["test"]
    for k, fid in enumerate(test_ids):
        write_tree(root, fid, leaf, parent, stage, as_json=k == 0)  # both encodings
    result = score_submission(root, gt)
    tree = SegmentationTree(leaf, parent)
    cubs, ucubs, leaves_cov = [], [], []
    for fid in test_ids:
        a = gt.annotations[fid]
        target = gt_region_ids(a.labels, a.instances)
        w = coverage_upper_bound(tree, target)
        u = coverage_upper_bound(tree, target, weighted=False)
        assert result["per_image"][fid]["weighted_cub"] == w.score
        assert result["per_image"][fid]["unweighted_cub"] == u.score
        cubs.append(w.score)
        ucubs.append(u.score)
        leaves_cov.append(coverage_scores(leaf + 1, target).weighted)
    m = result["metrics"]
    assert m["weighted_cub"] == pytest.approx(np.mean(cubs), abs=1e-15)
    assert m["unweighted_cub"] == pytest.approx(np.mean(ucubs), abs=1e-15)
    assert m["num_regions"] == parent.size and m["num_leaves"] == leaf.max() + 1
    # Figure 5.4 (tests/test_tree_stage_bound.py has the hand computation): stage 0's tree CUB
    # uses the whole tree, the last stage only the root; the oracle bound of the leaves is the
    # grouping of the leaves, and it never exceeds that of the finer stage here
    assert m["tree_cub_by_stage"]["0"] == pytest.approx(m["weighted_cub"], abs=1e-12)
    oracle0 = [oracle_grouping_coverage(leaf, gt_region_ids(gt.annotations[f].labels, gt.annotations[f].instances))
               for f in test_ids]
    assert m["cub_by_stage"]["0"] == pytest.approx(np.mean(oracle0), abs=1e-12)
    assert m["cub_by_stage"]["3"] <= m["cub_by_stage"]["0"]
    assert m["regions_by_stage"] == {"0": 48.0, "1": 60.0, "2": 62.0, "3": 63.0}
    assert m["segments_by_stage"] == {"0": 48.0, "1": 12.0, "2": 2.0, "3": 1.0}
    assert m["weighted_coverage_by_stage"]["0"] == pytest.approx(np.mean(leaves_cov), abs=1e-12)
    assert m["weighted_coverage_by_stage"]["3"] == pytest.approx(m["tree_cub_by_stage"]["3"], abs=1e-12)
    assert result["counts"]["images_not_optimal"] == 0 and result["cub_complete"] is True


@pytest.mark.parametrize("damage, needle", [
    (lambda leaf, p, s: (leaf, np.where(np.arange(p.size) == 60, -1, p), s), "exactly one root"),
    (lambda leaf, p, s: (np.where(leaf == 0, -1, leaf), p, s), "value 0 is not allowed"),
    (lambda leaf, p, s: (np.where(leaf == 1, 0, leaf), p, s), "every leaf has pixels"),
    (lambda leaf, p, s: (np.where(leaf == 0, 48, leaf), p, s), "inner nodes"),
    (lambda leaf, p, s: (leaf, p, np.where(np.arange(s.size) == 62, 1, s)), "never decrease"),
    (lambda leaf, p, s: (leaf, p, np.where(np.arange(s.size) == 0, 1, s)), "0 for leaves"),
    (lambda leaf, p, s: (leaf, np.r_[p[:-1], 63, -1], np.r_[s, 3]), "at least two children"),
    (lambda leaf, p, s: (leaf, np.where(np.arange(p.size) == 61, 61, p), s), "its own parent"),
])
def test_malformed_trees_are_listed_problems(tmp_path, gt, damage, needle):
    root = manifest(tmp_path / "t", "tree")
    leaf, parent, stage = block_tree()
    test_ids = gt.splits["default"]["test"]
    for fid in test_ids:
        write_tree(root, fid, leaf, parent, stage)
    bad_leaf, bad_parent, bad_stage = damage(leaf, parent, stage)
    write_tree(root, test_ids[0], bad_leaf, bad_parent, bad_stage)
    with pytest.raises(SubmissionError) as info:
        score_submission(root, gt)
    assert any(needle in p and test_ids[0] in p for p in info.value.problems), info.value.problems


def test_tree_npz_is_read_without_unpickling(tmp_path, gt):
    import io

    root = manifest(tmp_path / "t", "tree")
    leaf, parent, _ = block_tree()
    for fid in gt.splits["default"]["test"]:
        write_tree(root, fid, leaf, parent)
    buffer = io.BytesIO()
    np.savez(buffer, parent=np.array([object()], dtype=object))  # an object array = a pickle
    fid = gt.splits["default"]["test"][0]
    (root / f"{fid}.tree.npz").write_bytes(buffer.getvalue())
    with pytest.raises(SubmissionError, match="unreadable array"):
        score_submission(root, gt)


# ------------------------------------------------------------------------------ instance + classes
def test_instance_with_classes_scores_the_implied_labels(tmp_path, gt):
    from nyud.metrics.classsets import resolve_class_set
    from nyud.metrics.coverage import PurityAccumulator
    from nyud.regions import region_map

    root = manifest(tmp_path / "i", "instance", classes="nyu40")
    nyu40 = resolve_class_set("nyu40", gt.names)
    payload, conf = {}, None
    purity = PurityAccumulator()
    for fid in gt.splits["default"]["test"]:
        a = gt.annotations[fid]
        regions, keys = region_map(a.labels, a.instances)
        write_png(root / f"{fid}.png", regions + 5)  # any ids
        purity.update(regions + 5, gt_region_ids(a.labels, a.instances))
        # every region's nyu40 class, except that the table (label 3) is called "chair" (5)
        classes = {r + 5: (5 if k.label == 3 else int(nyu40.lut[k.label])) for r, k in
                   enumerate(keys, start=1)}
        payload[fid] = {str(r): c for r, c in classes.items() if c}
        implied = np.zeros_like(regions)
        for r, c in classes.items():
            implied[regions + 5 == r] = c
        implied[regions == 0] = 0
        c = confusion_matrix(implied, nyu40.map(a.labels), 40)
        conf = c if conf is None else conf + c
    (root / "classes.json").write_text(json.dumps(payload))
    result = score_submission(root, gt)
    assert result["metrics"]["weighted_coverage"] == 1.0
    # purity (Table 6.3) from the scorer's one histogram = the purity function's own
    assert result["metrics"]["purity"] == purity.compute()["purity"] < 1  # region 5 = unlabelled area
    assert result["metrics"]["mean_region_purity"] == purity.compute()["mean_region_purity"]
    expected = scores_from_confusion(conf)
    assert result["metrics"]["class_accuracy"] == pytest.approx(expected.class_accuracy, abs=1e-15)
    # wall, floor, cup right; table wrong: 3 of the 4 classes present
    assert result["metrics"]["class_accuracy"] == pytest.approx(3 / 4)
    assert result["class_set"] == "nyu40" and len(result["class_names"]) == 40
    # a class beyond the set, and a missing classes.json, are problems
    payload[gt.splits["default"]["test"][0]] = {"6": 41}
    (root / "classes.json").write_text(json.dumps(payload))
    with pytest.raises(SubmissionError, match=r"1\.\.40"):
        score_submission(root, gt)
    (root / "classes.json").unlink()
    with pytest.raises(SubmissionError, match="no classes.json"):
        score_submission(root, gt)


def test_semantic_in_a_declared_class_set(tmp_path, gt):
    from nyud.metrics.classsets import resolve_class_set

    nyu13 = resolve_class_set("nyu13", gt.names)
    root = manifest(tmp_path / "s", "semantic", classes="nyu13")
    for fid in gt.splits["default"]["test"]:
        write_png(root / f"{fid}.png", nyu13.map(gt.annotations[fid].labels))
    result = score_submission(root, gt)
    # a perfect prediction in the 13-class set scores 1 (not 0, nor 4/13)
    assert result["metrics"]["class_accuracy"] == 1.0 and result["class_set"] == "nyu13"
    (root / "manifest.json").write_text(json.dumps({"method": "m", "task": "semantic",
                                                    "dataset": "toy@1.0.0", "classes": "nyu12"}))
    with pytest.raises(SubmissionError, match="unknown class set"):
        score_submission(root, gt)


# ------------------------------------------------------------------------------ completion
@dataclass
class VolumeGroundTruth(MemoryGroundTruth):
    volumes: dict = None

    def read_extras(self, frame_id):
        return self.volumes.get(frame_id, {})


def completion_truth(gt, *, skip=None):
    from nyud.metrics.completion import GRID_SHAPE

    volumes = {}
    for i, fid in enumerate(gt.splits["default"]["test"]):
        if fid == skip:
            continue
        occupied = np.zeros(GRID_SHAPE, bool)
        occupied[:, 40:60, 10 + i: 50] = True
        evaluated = np.zeros(GRID_SHAPE, bool)
        evaluated[:64] = True
        volumes[fid] = {"completion_occupied": occupied, "completion_evaluated": evaluated}
    return VolumeGroundTruth(annotations=gt.annotations, splits=gt.splits, volumes=volumes)


def test_completion_binary_and_scores_against_hand_counts(tmp_path, gt):
    from nyud.metrics.completion import GRID_SHAPE, voxel_centres

    truth = completion_truth(gt)
    binary = manifest(tmp_path / "b", "completion")
    scores = manifest(tmp_path / "s", "completion", occupancy="scores")
    tp = fp = tn = fn = 0
    for fid in truth.splits["default"]["test"]:
        occ, ev = truth.volumes[fid]["completion_occupied"], truth.volumes[fid]["completion_evaluated"]
        guess = np.zeros(GRID_SHAPE, bool)
        guess[:, 45:70, 20:50] = True
        (binary / f"{fid}.npz").parent.mkdir(parents=True, exist_ok=True)
        (binary / f"{fid}.npz").write_bytes(npz_bytes({"occupancy": guess}))
        (scores / f"{fid}.npz").parent.mkdir(parents=True, exist_ok=True)
        (scores / f"{fid}.npz").write_bytes(npz_bytes({"scores": guess.astype(np.float32) * 0.9}))
        tp += int((guess & occ & ev).sum())
        fp += int((guess & ~occ & ev).sum())
        fn += int((~guess & occ & ev).sum())
        tn += int((~guess & ~occ & ev).sum())
    b = score_submission(binary, truth)
    assert b["metrics"]["completion_accuracy"] == (tp + tn) / (tp + fp + tn + fn)
    assert b["metrics"]["completion_fpr"] == fp / (fp + tn)
    assert b["counts"]["completion_cells"] == tp + fp + tn + fn
    s = score_submission(scores, truth, options=ScoreOptions(completion_fpr=b["metrics"]["completion_fpr"]))
    # the same cells detected at 0.5, and at the matched FPR
    assert s["metrics"]["completion_accuracy"] == b["metrics"]["completion_accuracy"]
    assert s["metrics"]["completion_scores_accuracy"] == b["metrics"]["completion_accuracy"]
    x, y, z = voxel_centres()
    assert (x[0], y[0], z[0]) == pytest.approx((-3.175, -2.375, 0.325))
    assert (x.size, y.size, z.size) == GRID_SHAPE[::-1]


def test_completion_problems(tmp_path, gt):
    from nyud.metrics.completion import GRID_SHAPE

    test_ids = gt.splits["default"]["test"]
    truth = completion_truth(gt, skip=test_ids[0])
    root = manifest(tmp_path / "b", "completion")
    for k, fid in enumerate(test_ids):
        (root / f"{fid}.npz").parent.mkdir(parents=True, exist_ok=True)
        grid = np.zeros(GRID_SHAPE if k != 1 else (10, 10, 10), bool)
        arrays = {"occupancy": grid} if k != 2 else {"occupancy": grid.astype(np.float32)}
        (root / f"{fid}.npz").write_bytes(npz_bytes(arrays))
    with pytest.raises(SubmissionError) as info:
        score_submission(root, truth)
    text = "\n".join(info.value.problems)
    assert len(info.value.problems) == 3, text
    assert "no scene-completion ground truth" in text and test_ids[0] in text
    assert "wrong grid shape" in text and "must be a bool array" in text


def test_class_set_confusion_equals_mapping_the_pixels():
    from nyud.annotations import vocab
    from nyud.metrics.classsets import resolve_class_set

    rng = np.random.default_rng(3)
    names = vocab.names[:60]
    labels = rng.integers(0, len(names) + 1, (20, 30)).astype(np.uint16)
    for name in ("nyu13", "nyu40", "structure", "vocabulary"):
        cs = resolve_class_set(name, names)
        pred = rng.integers(0, cs.num_classes + 1, (20, 30)).astype(np.uint16)
        assert np.array_equal(cs.confusion(pred, labels), confusion_matrix(pred, cs.map(labels), cs.num_classes))
        wide = labels.astype(np.int32)  # other integer types take the checked conversion
        assert np.array_equal(cs.confusion(pred, wide), cs.confusion(pred, labels))


def test_class_set_confusion_hand_computed_and_refusals(monkeypatch):
    """Names (wall, floor, chair, zzz) -> nyu40 classes (1, 2, 5, none)."""
    from nyud.errors import ValidationError
    from nyud.metrics import classsets, overlap

    cs = classsets.resolve_class_set("nyu40", ("wall", "floor", "chair", "zzz"))
    labels = np.array([[1, 2, 3], [4, 0, 3]], np.uint16)   # wall floor chair / zzz unlabelled chair
    pred = np.array([[1, 1, 5], [7, 9, 0]], np.uint16)
    expected = np.zeros((41, 41), np.int64)
    expected[1, 1] = expected[2, 1] = expected[5, 5] = expected[5, 0] = 1  # zzz, unlabelled: not counted
    for lut16 in (True, False):  # OpenCV's 16-bit LUT and the numpy fallback
        monkeypatch.setattr(overlap, "_cv2_lut16", lambda v=lut16: v)
        assert np.array_equal(cs.confusion(pred, labels), expected)
        with pytest.raises(ValidationError, match="out of range") as bad:
            cs.confusion(pred, np.where(labels == 4, 5, labels).astype(np.uint16))  # not a name
        assert bad.value.field == "labels" and bad.value.got == "0..5"
        with pytest.raises(ValidationError, match="out of range") as bad:
            cs.confusion(np.where(pred == 9, 41, pred).astype(np.uint16), labels)
        assert bad.value.field == "prediction"


def test_support_duplicates_listed_by_default_counted_with_nyu_compat(tmp_path, gt):
    from nyud.metrics.support import relations_from_annotation, support_counts

    root = manifest(tmp_path / "sup", "support")
    payload, expected = {}, None
    for fid in gt.splits["default"]["test"]:
        # --nyu-compat scores ECCV'12's ground-truth regions (at least 10 pixels)
        rows, _ = relations_from_annotation(gt.annotations[fid], min_pixels=10)
        first = {}
        for a, b, t in rows.tolist():
            first.setdefault(a, [a, b, t])
        pred = list(first.values())
        pred.append([pred[0][0], -1, 1])  # a second, wrong supporter for the first region
        payload[fid] = pred
        c = support_counts(pred, rows, duplicates="count")
        expected = c if expected is None else expected + c
    (root / "support.json").write_text(json.dumps(payload))
    with pytest.raises(SubmissionError, match="one prediction per region"):
        score_submission(root, gt)
    result = score_submission(root, gt, options=ScoreOptions(nyu_compat=True))
    # evaluate_support_predictions.m: every row counts; correct / predicted rows
    assert result["counts"]["support_predicted"] == expected.predicted
    assert result["metrics"]["support_type_agnostic"] == expected.agnostic / expected.predicted
    assert result["options"]["support_duplicates"] == "count"
    with pytest.raises(Exception, match="nyu-compat"):
        ScoreOptions(nyu_compat=True, support_missing="error")


def test_a_driver_recorded_task_is_refused_by_the_scorer(tmp_path, gt):
    root = manifest(tmp_path / "r", "region-classes")
    with pytest.raises(SubmissionError, match="recorded by its driver, not scored"):
        score_submission(root, gt)


def test_stage_cuts_not_proved_optimal_are_lower_bounds_never_the_cub():
    """Per-stage CUB (Figure 5.4): a default time limit per solve; a stage where one image's cut
    was not proved optimal reports its mean as a lower bound, and the count says how many."""
    from nyud.metrics.options import STAGE_CUB_TIME_LIMIT, ScoreOptions
    from nyud.metrics.tasks.tree import StageRow, stage_curves

    assert ScoreOptions().stage_time_limit == STAGE_CUB_TIME_LIMIT
    assert ScoreOptions(cub_time_limit=3.0).stage_time_limit == 3.0
    assert ScoreOptions(cub_stage_time_limit=0).stage_time_limit is None  # 0: until optimal
    recorded = ScoreOptions(cub_stage_time_limit=2.5).to_dict()
    assert ScoreOptions.from_dict(recorded).stage_time_limit == 2.5
    # image A: stages 0 and 1 optimal; image B: stage 0 optimal, stage 1 stopped by the limit
    a = [StageRow(0, 0.9, 0.8, 0.5, 10, 10), StageRow(1, 0.85, 0.7, 0.6, 4, 16)]
    b = [StageRow(0, 0.7, 0.6, 0.4, 8, 8), StageRow(1, 0.65, 0.5, 0.5, 3, 13, optimal=False)]
    curves = stage_curves([a, b])
    assert curves["tree_cub_by_stage"] == {"0": pytest.approx(0.7)}
    assert curves["tree_cub_lower_bound_by_stage"] == {"1": pytest.approx(0.6)}
    assert curves["cub_by_stage"] == {"0": pytest.approx(0.8), "1": pytest.approx(0.75)}
    assert "tree_cub_lower_bound_by_stage" not in stage_curves([a])
