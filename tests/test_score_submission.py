"""Scoring submissions: every task against direct metric calls, every problem listed, safe zips,
dask equals one process, and the `nyud score` command on a real dataset store."""

from __future__ import annotations

import json
import os
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import pytest

from nyud.errors import SubmissionError
from nyud.metrics.coverage import coverage_scores
from nyud.metrics.scoring import ScoreOptions, score_submission
from nyud.metrics.semantic import semantic_scores
from nyud.metrics.submission import Limits, open_submission
from nyud.records import Annotation, SupportRelation, SupportType
from nyud.regions import region_map

NAMES = ("wall", "floor", "table", "cup")
SHAPE = (24, 32)


def make_annotation(i: int) -> Annotation:
    h, w = SHAPE
    labels = np.zeros(SHAPE, np.uint16)
    labels[: h // 3] = 1                      # wall
    labels[-h // 4:] = 2                      # floor
    labels[h // 3: h // 3 + 6, 4 + i: 20] = 3  # table
    labels[h // 3 - 3: h // 3, 8:12] = 4      # cup (instance 1)
    labels[h // 3 - 3: h // 3, 14:16] = 4     # cup (instance 2)
    instances = (labels > 0).astype(np.uint16)
    instances[h // 3 - 3: h // 3, 14:16] = 2
    support = (SupportRelation((4, 1), (3, 1), SupportType.FROM_BELOW),
               SupportRelation((4, 2), (3, 1), SupportType.FROM_BELOW),
               SupportRelation((3, 1), (2, 1), SupportType.FROM_BELOW),
               SupportRelation((1, 1), None, SupportType.FROM_BEHIND))
    return Annotation(labels, instances, NAMES, support=support, frame_id=f"room_0001/d-{i}.5-{i}")


@dataclass
class MemoryGroundTruth:
    """The scorer's ground-truth protocol, in memory."""

    name: str = "toy"
    version: str = "1.0.0"
    content_hash: str = "sha256:toy"
    annotations: dict = field(default_factory=dict)
    splits: dict = field(default_factory=dict)
    names: tuple = NAMES

    @property
    def frame_ids(self):
        return list(self.annotations)

    def read_annotation(self, frame_id):
        return self.annotations.get(frame_id)

    def read_extent(self, frame_id):
        ann = self.annotations[frame_id]
        return (ann.labels == 3).astype(np.uint8)


@pytest.fixture
def gt():
    anns = {a.frame_id: a for a in (make_annotation(i) for i in range(6))}
    ids = list(anns)
    return MemoryGroundTruth(annotations=anns, splits={"default": {"train": ids[:2], "test": ids[2:]}})


def write_png(path: Path, image: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    assert cv2.imwrite(str(path), image.astype(np.uint16))


def make_submission(tmp: Path, gt, task: str, predict, *, name="sub", **manifest) -> Path:
    root = tmp / name
    root.mkdir()
    if task == "semantic":
        manifest.setdefault("classes", "vocabulary")
    (root / "manifest.json").write_text(json.dumps({
        "method": "toy-method", "task": task, "dataset": "toy@1.0.0", "split": "test",
        "split_set": "default", "config": {"seed": 1}, **manifest}))
    payload = {}
    for fid in gt.splits["default"]["test"]:
        pred = predict(gt.annotations[fid])
        if task in ("semantic", "instance", "extent"):
            write_png(root / f"{fid}.png", pred)
        else:
            payload[fid] = pred
    if task in ("support", "structure"):
        (root / f"{task}.json").write_text(json.dumps(payload))
    return root


def noisy(labels, seed):
    rng = np.random.default_rng(seed)
    out = labels.copy()
    flip = rng.random(labels.shape) < 0.2
    out[flip] = rng.integers(0, 5, int(flip.sum()))
    return out


def test_semantic_matches_direct_computation(tmp_path, gt):
    sub = make_submission(tmp_path, gt, "semantic", lambda a: noisy(a.labels, a.labels.sum()))
    before = {p: p.read_bytes() for p in sub.rglob("*") if p.is_file()}
    result = score_submission(sub, gt)
    assert result["schema"] == "nyud.result/1" and result["task"] == "semantic"
    assert result["dataset"] == {"name": "toy", "version": "1.0.0", "content_hash": "sha256:toy"}
    conf = None
    for fid in gt.splits["default"]["test"]:
        pred = cv2.imread(str(sub / f"{fid}.png"), cv2.IMREAD_UNCHANGED)
        s = semantic_scores(pred, gt.annotations[fid].labels, 4)
        conf = s.confusion if conf is None else conf + s.confusion
        assert result["per_image"][fid]["pixel_accuracy"] == s.pixel_accuracy
    from nyud.metrics.semantic import scores_from_confusion

    pooled = scores_from_confusion(conf)
    assert result["metrics"]["class_accuracy"] == pooled.class_accuracy
    assert result["metrics"]["confusion"] == conf[1:, 1:].tolist()
    assert result["class_names"] == list(NAMES) and result["class_set"] == "vocabulary"
    assert before == {p: p.read_bytes() for p in sub.rglob("*") if p.is_file()}  # never modified


def test_instance_support_structure_extent(tmp_path, gt):
    def inst(a):
        regions, _ = region_map(a.labels, a.instances)
        out = regions.astype(np.int64) * 7 + 100  # any ids
        out[:, :3] = 0  # "no region"
        return out

    result = score_submission(make_submission(tmp_path, gt, "instance", inst, name="i"), gt)
    fid = gt.splits["default"]["test"][0]
    a = gt.annotations[fid]
    direct = coverage_scores(inst(a), region_map(a.labels, a.instances)[0])
    assert result["per_image"][fid]["weighted_coverage"] == direct.weighted
    per = [result["per_image"][f]["weighted_coverage"] for f in gt.splits["default"]["test"]]
    assert result["metrics"]["weighted_coverage"] == pytest.approx(np.mean(per), abs=1e-15)
    # purity (Table 6.3): pooled over every predicted region of every test image
    from nyud.metrics.coverage import purity

    pur = [purity(inst(gt.annotations[f]), region_map(gt.annotations[f].labels, gt.annotations[f].instances)[0])
           for f in gt.splits["default"]["test"]]
    pooled = sum(float((p.purity * p.sizes).sum()) for p in pur) / sum(int(p.sizes.sum()) for p in pur)
    assert result["metrics"]["purity"] == pytest.approx(pooled, abs=1e-12)
    assert result["per_image"][fid]["purity"] == pytest.approx(pur[0].weighted_mean, abs=1e-12)

    # support: region numbering (1,1) wall=1, (2,1) floor=2, (3,1) table=3, (4,1)=4, (4,2)=5
    def support(a):
        return [[1, -1, 2], [2, 0, 0], [3, 2, 2], [4, 3, 1], [5, 1, 1]]

    result = score_submission(make_submission(tmp_path, gt, "support", support, name="s"), gt)
    m = result["metrics"]
    # 5 labelled regions per image (floor via its [2, 0, 0] row): wall, floor, table correct
    # type-agnostic, table's type wrong, cup 2's supporter wrong
    assert result["counts"]["support_labelled"] == 4 * 5 and "support_labelled" not in m
    assert m["support_type_agnostic"] == pytest.approx(4 / 5)
    assert m["support_type_aware"] == pytest.approx(3 / 5)

    def structure(a):
        return {"1": 2, "2": 1, "3": 3, "4": 4}  # region 5 (a cup) left unpredicted

    result = score_submission(make_submission(tmp_path, gt, "structure", structure, name="c"), gt)
    assert result["metrics"]["structure_accuracy"] == pytest.approx(4 / 5)
    assert result["metrics"]["structure_mean_class_accuracy"] == pytest.approx((1 + 1 + 1 + 0.5) / 4)

    def extent(a):
        e = (a.labels == 3).astype(np.uint16)
        e[:, 0] = 1
        return e

    result = score_submission(make_submission(tmp_path, gt, "extent", extent, name="e"), gt)
    curve = result["metrics"]["boundary_band_error"]
    widths = ScoreOptions().widths
    # expected, the slow obvious way: per pixel, its distance to the nearest boundary pixel
    wrong_in, size_in = np.zeros(len(widths), int), np.zeros(len(widths), int)
    for fid in gt.splits["default"]["test"]:
        truth = gt.read_extent(fid)
        pred = extent(gt.annotations[fid])
        errors, sizes = _slow_band_counts(pred, truth, widths)
        wrong_in += errors
        size_in += sizes
        assert result["per_image"][fid]["boundary_band_error"] == pytest.approx(
            {str(w): e / n for w, e, n in zip(widths, errors, sizes)}, abs=1e-15)
    assert size_in.min() > 0 and wrong_in.max() > 0  # every width defined, some errors
    assert curve == pytest.approx({str(w): e / n for w, e, n in zip(widths, wrong_in, size_in)},
                                  abs=1e-15)


def _slow_band_counts(pred, truth, widths):
    """(errors, band sizes) per width, pixel by pixel (reference for the extent scorer)."""
    import math

    h, w = truth.shape
    steps = ((1, 0), (-1, 0), (0, 1), (0, -1))
    edge = [(i, j) for i in range(h) for j in range(w)
            if any(0 <= i + di < h and 0 <= j + dj < w and truth[i + di, j + dj] != truth[i, j]
                   for di, dj in steps)]
    errors, sizes = [0] * len(widths), [0] * len(widths)
    for i in range(h):
        for j in range(w):
            dist = min(math.hypot(i - a, j - b) for a, b in edge)
            for k, width in enumerate(widths):
                if dist < width:
                    sizes[k] += 1
                    errors[k] += int(pred[i, j] != truth[i, j])
    return errors, sizes


def test_every_problem_is_listed(tmp_path, gt):
    test_ids = gt.splits["default"]["test"]
    sub = make_submission(tmp_path, gt, "semantic", lambda a: a.labels)
    manifest = json.loads((sub / "manifest.json").read_text())
    manifest["dataset"] = "toy@2.0.0"
    (sub / "manifest.json").write_text(json.dumps(manifest))
    (sub / f"{test_ids[0]}.png").unlink()                                       # missing
    write_png(sub / "room_0001/d-99.5-99.png", np.zeros(SHAPE))                 # extra
    write_png(sub / f"{test_ids[1]}.png", np.zeros((10, 10)))                   # wrong size
    cv2.imwrite(str(sub / f"{test_ids[2]}.png"), np.zeros(SHAPE, np.uint8))     # wrong dtype
    bad = np.zeros(SHAPE, np.uint16)
    bad[0, 0] = 9
    write_png(sub / f"{test_ids[3]}.png", bad)                                  # out of range
    (sub / "notes.bin").write_bytes(b"?")                                       # unexpected
    with pytest.raises(SubmissionError) as info:
        score_submission(sub, gt)
    text = "\n".join(info.value.problems)
    assert len(info.value.problems) == 7, text
    for needle in ("another dataset version", "missing prediction", "extra frame", "wrong image size",
                   "wrong pixel format", "label out of range", "unexpected file"):
        assert needle in text
    assert "toy@2.0.0" in str(info.value) and str(sub) in str(info.value)

    # truncated PNG, duplicate frame (case), malformed JSON manifest
    sub2 = make_submission(tmp_path, gt, "semantic", lambda a: a.labels, name="sub2")
    data = (sub2 / f"{test_ids[0]}.png").read_bytes()
    (sub2 / f"{test_ids[0]}.png").write_bytes(data[:60])
    os.link(sub2 / f"{test_ids[1]}.png", sub2 / f"{test_ids[1]}.PNG")
    with pytest.raises(SubmissionError) as info:
        score_submission(sub2, gt)
    text = "\n".join(info.value.problems)
    assert "unreadable PNG" in text and "duplicate frame" in text
    (sub2 / "manifest.json").write_text('{"method": "x", "task": "semantic", "dataset": NaN}')
    with pytest.raises(SubmissionError, match="malformed JSON"):
        score_submission(sub2, gt)


def test_json_task_problems(tmp_path, gt):
    test_ids = gt.splits["default"]["test"]
    sub = make_submission(tmp_path, gt, "support", lambda a: [[1, -1, 2]], name="s")
    payload = json.loads((sub / "support.json").read_text())
    payload[test_ids[0]] = [[1, 2, 1], [1, 3, 1]]        # duplicate prediction for region 1
    payload[test_ids[1]] = [[9, 1, 1]]                   # region id out of range
    payload[test_ids[2]] = [[2, 1, 1.5]]                 # not an integer
    del payload[test_ids[3]]                             # missing
    payload["other/d-1.0-1"] = []                        # extra
    (sub / "support.json").write_text(json.dumps(payload))
    with pytest.raises(SubmissionError) as info:
        score_submission(sub, gt)
    text = "\n".join(info.value.problems)
    assert len(info.value.problems) == 5, text
    for needle in ("one prediction per region", "out of range", "integers", "missing prediction", "extra frame"):
        assert needle in text
    sub2 = make_submission(tmp_path, gt, "structure", lambda a: {"1": 2}, name="c")
    text = (sub2 / "structure.json").read_text().replace("2}", "NaN}", 1)
    (sub2 / "structure.json").write_text(text)
    with pytest.raises(SubmissionError, match="NaN is not valid JSON"):
        score_submission(sub2, gt)


def zip_folder(folder: Path, target: Path, extra=()) -> Path:
    with zipfile.ZipFile(target, "w", zipfile.ZIP_DEFLATED) as z:
        for p in sorted(folder.rglob("*")):
            if p.is_file():
                z.write(p, p.relative_to(folder).as_posix())
        for name, data in extra:
            z.writestr(name, data)
    return target


def test_zip_equals_folder_and_is_read_safely(tmp_path, gt):
    sub = make_submission(tmp_path, gt, "semantic", lambda a: noisy(a.labels, 3))
    from_folder = score_submission(sub, gt)
    archive = zip_folder(sub, tmp_path / "sub.zip")
    from_zip = score_submission(archive, gt)
    assert from_zip["metrics"] == from_folder["metrics"]
    # a zip of the folder itself (one top-level directory) works too
    nested = tmp_path / "nested.zip"
    with zipfile.ZipFile(nested, "w") as z:
        for p in sorted(sub.rglob("*")):
            if p.is_file():
                z.write(p, "sub/" + p.relative_to(sub).as_posix())
    assert score_submission(nested, gt)["metrics"] == from_folder["metrics"]

    evil = zip_folder(sub, tmp_path / "evil.zip", extra=[("../../escape.png", b"x"),
                                                         ("/abs/x.png", b"x")])
    bomb_info = zipfile.ZipInfo("room_0001/bomb.png")
    with zipfile.ZipFile(evil, "a", zipfile.ZIP_DEFLATED) as z:
        z.writestr(bomb_info, b"\0" * (8 << 20), compress_type=zipfile.ZIP_DEFLATED)
        link = zipfile.ZipInfo("room_0001/link.png")
        link.external_attr = (0o120777 << 16)
        z.writestr(link, "/etc/passwd")
    with pytest.raises(SubmissionError) as info:
        score_submission(evil, gt)
    text = "\n".join(info.value.problems)
    assert "'..'" in text and "absolute path" in text and "zip bomb" in text and "symbolic link" in text
    assert not (tmp_path.parent / "escape.png").exists()
    with pytest.raises(SubmissionError, match="too many files"):
        open_submission(archive, limits=Limits(max_files=3))
    with pytest.raises(SubmissionError, match="not a readable zip"):
        score_submission(tmp_path / "sub" / "manifest.json", gt)


def test_dask_equals_single_process_bit_for_bit(tmp_path, gt):
    sub = make_submission(tmp_path, gt, "instance",
                          lambda a: region_map(a.labels, a.instances)[0] % 3)
    options = ScoreOptions(chunk_size=1)
    one = score_submission(sub, gt, options=options)
    threaded = score_submission(sub, gt, options=options, scheduler="threads")
    assert threaded["metrics"] == one["metrics"] and threaded["per_image"] == one["per_image"]
    sem = make_submission(tmp_path, gt, "semantic", lambda a: noisy(a.labels, 5), name="sem")
    a = score_submission(sem, gt, options=options)
    b = score_submission(sem, gt, options=options, scheduler="synchronous")
    assert a["metrics"] == b["metrics"]
    archive = zip_folder(sem, tmp_path / "sem.zip")  # threads reading one archive
    c = score_submission(archive, gt, options=options, scheduler="threads")
    assert c["metrics"] == a["metrics"] and c["per_image"] == a["per_image"]


@pytest.mark.slow
def test_dask_processes_and_cluster(tmp_path, gt):
    sub = make_submission(tmp_path, gt, "semantic", lambda a: noisy(a.labels, 7))
    options = ScoreOptions(chunk_size=2)
    single = score_submission(sub, gt, options=options)
    assert score_submission(sub, gt, options=options, scheduler="processes")["metrics"] == single["metrics"]
    from dask.distributed import LocalCluster

    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=":0") as cluster:
        on_cluster = score_submission(sub, gt, options=options, scheduler=cluster.scheduler_address)
    assert on_cluster["metrics"] == single["metrics"] and on_cluster["per_image"] == single["per_image"]


def test_support_and_structure_on_segmented_regions(tmp_path, gt):
    """Manifest "regions": "segmentation": the GT is transferred to the submitted segments."""
    from nyud.metrics.structure import label_structure_table, region_structure_classes
    from nyud.metrics.support import relations_from_annotation, support_counts, transfer_support

    def segments_of(a):
        regions, _ = region_map(a.labels, a.instances)
        seg = regions.astype(np.int64) * 10 + (np.arange(SHAPE[1]) >= 14)[None, :]
        seg[regions == 0] = 0
        return seg.astype(np.uint16)

    test_ids = gt.splits["default"]["test"]
    for task in ("support", "structure"):
        root = tmp_path / task
        root.mkdir()
        (root / "manifest.json").write_text(json.dumps({
            "method": "seg", "task": task, "dataset": "toy@1.0.0", "regions": "segmentation"}))
        payload, expected = {}, None
        for fid in test_ids:
            a = gt.annotations[fid]
            seg = segments_of(a)
            write_png(root / f"{fid}.png", seg)
            ids = sorted(set(np.unique(seg).tolist()) - {0})
            if task == "support":
                payload[fid] = [[s, -1, 1] if s // 10 == 1 else [s, 11, 1] for s in ids]
                rows, regions = relations_from_annotation(a)
                # floor = label 2 of NAMES (structure class 1)
                c = support_counts(payload[fid], transfer_support(rows, regions, seg, a.labels,
                                                                  floor_labels=[2]))
                expected = c if expected is None else expected + c
            else:
                payload[fid] = {str(s): 4 for s in ids}
        (root / f"{task}.json").write_text(json.dumps(payload))
        result = score_submission(root, gt)
        assert result["regions"] == "segmentation"
        if task == "support":
            assert result["counts"]["support_labelled"] == expected.labelled
            assert result["metrics"]["support_type_agnostic"] == pytest.approx(
                expected.agnostic / expected.labelled)
        else:
            a = gt.annotations[test_ids[0]]
            truth = region_structure_classes(segments_of(a), a.labels, label_structure_table(NAMES))
            assert truth[11] == 2 and truth[40] == 4  # wall -> structure, cup -> prop (majority)
            props = sum(v == 4 for v in truth.values())
            assert result["per_image"][test_ids[0]]["structure_accuracy"] == pytest.approx(
                props / sum(v > 0 for v in truth.values()))
        # a region id that is not a segment of the PNG is reported
        payload[test_ids[0]] = [[999, -1, 1]] if task == "support" else {"999": 1}
        (root / f"{task}.json").write_text(json.dumps(payload))
        with pytest.raises(SubmissionError, match="segmentation PNG"):
            score_submission(root, gt)


def test_per_image_class_accuracy_is_over_the_classes_present_in_the_image(tmp_path):
    # two frames holding only wall (1) and floor (2) of the 4 classes
    anns = {}
    for i in range(2):
        labels = np.ones(SHAPE, np.uint16)
        labels[SHAPE[0] // 2:] = 2
        anns[f"room_0001/d-{i}.5-{i}"] = Annotation(labels, (labels > 0).astype(np.uint16), NAMES,
                                                    frame_id=f"room_0001/d-{i}.5-{i}")
    ids = list(anns)
    truth = MemoryGroundTruth(annotations=anns, splits={"default": {"test": ids}})
    first, second = ids

    def predict(a):
        if a.frame_id == first:
            return a.labels  # perfect
        out = a.labels.copy()
        out[:, : SHAPE[1] // 4] = 2  # a quarter of the wall rows called floor
        return out

    result = score_submission(make_submission(tmp_path, truth, "semantic", predict), truth)
    assert result["per_image"][first]["class_accuracy"] == 1.0  # not 2/4
    # wall 3/4 right, floor all right: mean over the 2 present classes
    assert result["per_image"][second]["class_accuracy"] == pytest.approx((3 / 4 + 1) / 2)
    # pooled, the same rule: the mean over the classes present in the split's truth (2 of 4)
    assert result["metrics"]["class_accuracy"] == pytest.approx(((1 + 3 / 4) / 2 + 1) / 2)
    # --nyu-compat: eval_seg.m + normalize_conf_mat.m, the mean over all K = 4 (absent = 0)
    from nyud.metrics.options import ScoreOptions

    nyu = score_submission(tmp_path / "sub", truth, options=ScoreOptions(nyu_compat=True))
    assert nyu["metrics"]["class_accuracy"] == pytest.approx(((1 + 3 / 4) / 2 + 1) / 4)
    assert nyu["options"]["class_mean"] == "all" and nyu["options"]["unpredicted"] == "drop"


def test_per_image_structure_mean_class_accuracy_is_over_the_classes_present(tmp_path):
    # two frames holding only a wall (structure) region and a floor (ground) region
    anns = {}
    for i in range(2):
        labels = np.ones(SHAPE, np.uint16)
        labels[SHAPE[0] // 2:] = 2
        fid = f"room_0001/d-{i}.5-{i}"
        anns[fid] = Annotation(labels, (labels > 0).astype(np.uint16), NAMES, frame_id=fid)
    truth = MemoryGroundTruth(annotations=anns, splits={"default": {"test": list(anns)}})
    # region 1 = (wall, 1) -> structure 2, region 2 = (floor, 1) -> ground 1: predicted right
    result = score_submission(make_submission(tmp_path, truth, "structure", lambda a: {"1": 2, "2": 1}),
                              truth)
    for fid in anns:
        assert result["per_image"][fid]["structure_mean_class_accuracy"] == 1.0  # not 2/4
        assert result["per_image"][fid]["structure_accuracy"] == 1.0
    # pooled, the same rule (the two classes present); NYU's mean over all four with --nyu-compat
    assert result["metrics"]["structure_mean_class_accuracy"] == 1.0
    from nyud.metrics.options import ScoreOptions

    nyu = score_submission(tmp_path / "sub", truth, options=ScoreOptions(nyu_compat=True))
    assert nyu["metrics"]["structure_mean_class_accuracy"] == pytest.approx(2 / 4)


def test_nyu_compat_drops_ground_truth_regions_below_ten_pixels(tmp_path):
    """ECCV'12 ground-truth regions (Consts.m MIN_PIXELS_PER_REGION = 10): under --nyu-compat a
    3-pixel region is dropped (unlabelled), unless --min-region-pixels says otherwise."""
    from nyud.metrics.options import ScoreOptions

    labels = np.ones(SHAPE, np.uint16)
    labels[0, :3] = 2  # a 3-pixel floor region
    fid = "room_0001/d-0.5-0"
    truth = MemoryGroundTruth(annotations={fid: Annotation(labels, np.ones(SHAPE, np.uint16), NAMES,
                                                           frame_id=fid)},
                              splits={"default": {"test": [fid]}})
    n = SHAPE[0] * SHAPE[1]
    sub = make_submission(tmp_path, truth, "instance", lambda a: np.ones(SHAPE, np.uint16))
    every = score_submission(sub, truth)
    # wall: IoU (n - 3) / n over n - 3 px; floor: IoU 3 / n over 3 px
    assert every["metrics"]["weighted_coverage"] == pytest.approx(((n - 3) ** 2 + 9) / n / n)
    assert every["options"]["min_region_pixels"] == 0
    nyu = score_submission(sub, truth, options=ScoreOptions(nyu_compat=True))
    assert nyu["metrics"]["weighted_coverage"] == pytest.approx((n - 3) / n)  # the wall only
    assert nyu["options"]["min_region_pixels"] == 10
    explicit = score_submission(sub, truth, options=ScoreOptions(nyu_compat=True, min_region_pixels=0))
    assert explicit["metrics"]["weighted_coverage"] == every["metrics"]["weighted_coverage"]
    assert ScoreOptions.from_dict(nyu["options"]).region_min_pixels == 10
