"""The drawing interface (nyud.leaderboard.drawings) and the built-in support / structure / extent
drawers, on a real tiny dataset store and hand-written submissions."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from test_leaderboard_fixtures import make_result

from nyud.leaderboard import drawings
from nyud.leaderboard.drawers.support import judge
from nyud.leaderboard.store import ResultsStore


def _tiny(tmp_path):
    from nyud.records import Annotation, Frame, SupportRelation
    from nyud.store import DatasetStore

    labels = np.zeros((60, 80), np.uint16)
    labels[40:, :] = 1          # floor
    labels[20:40, 20:60] = 2    # table, on the floor
    labels[12:20, 30:40] = 3    # cup, on the table
    instances = (labels > 0).astype(np.uint16)
    fid = "room_0001/d-1.0-1"
    annotation = Annotation(labels, instances, ("floor", "table", "cup"), support=(
        SupportRelation((2, 1), (1, 1), 1), SupportRelation((3, 1), (2, 1), 1)), frame_id=fid)
    frame = Frame(rgb=np.full((60, 80, 3), 90, np.uint8), depth=np.full((60, 80), 2.0, np.float32),
                  frame_id=fid, scene_id="room_0001", scene_type="room")
    extent = np.zeros((60, 80), bool)
    extent[18:42, 15:65] = True
    store = DatasetStore(tmp_path / "datasets")
    with store.create("tiny", "1.0.0", names=("floor", "table", "cup")) as writer:
        writer.add_frame(frame, annotation, extras={"extent": extent})
        writer.set_splits({"default": {"train": [], "test": [fid]}})
    return store, fid, extent


def _submission(folder, task, files):
    folder.mkdir(parents=True)
    manifest = {"method": f"m-{task}", "task": task, "dataset": "tiny@1.0.0", "split": "test"}
    (folder / "manifest.json").write_text(json.dumps(manifest))
    for name, data in files.items():
        path = folder / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data)
    return folder


def test_judge_follows_the_scorer_rule():
    # region 2 on 1 from below, region 3 on 2 from below, region 1 is floor
    truth = np.array([[2, 1, 1], [3, 2, 1], [1, 0, 0]])
    got = judge([(2, 1, 2), (3, 1, 1), (1, 0, 0), (4, 1, 1)], truth)
    assert got == [(2, 1, 2, True, False),   # right supporter, wrong type
                   (3, 1, 1, False, False),  # wrong supporter
                   (1, 0, 0, True, True),    # floor row
                   (4, 1, 1, None, None)]    # no label: not scored


def test_builtin_drawers_are_discovered():
    names = {d.name for d in drawings.drawers()}
    assert {"support-arrows", "structure-classes", "extent-overlay"} <= names
    assert [d.name for d in drawings.drawers("support")] == ["support-arrows"]


def test_method_drawings_from_submissions(tmp_path):
    datasets, fid, extent = _tiny(tmp_path)
    content_hash = datasets.open("tiny", "1.0.0").content_hash
    support = _submission(tmp_path / "subs" / "support-x", "support",
                          {"support.json": json.dumps({fid: [[1, 0, 0], [2, 1, 1], [3, 1, 1]]}).encode()})
    structure = _submission(tmp_path / "subs" / "structure-x", "structure",
                            {"structure.json": json.dumps({fid: {"1": 1, "2": 3, "3": 3}}).encode()})
    predicted = np.zeros((60, 80), np.uint16)
    predicted[20:40, 20:60] = 1
    _ok, png = cv2.imencode(".png", predicted)
    _submission(tmp_path / "subs" / "extent-x", "extent", {f"{fid}.png": png.tobytes()})
    with ResultsStore(tmp_path / "lb.sqlite", datasets=datasets) as db:
        db.add(make_result("support-x", dataset="tiny", content_hash=content_hash,
                           submission={"path": str(support), "kind": "folder"}))
        db.add(make_result("structure-x", "structure", dataset="tiny", content_hash=content_hash,
                           metrics={"structure_accuracy": 0.6, "structure_mean_class_accuracy": 0.5},
                           submission={"path": str(structure), "kind": "folder"}))
        # no recorded path: found under submissions_root/<method>
        db.add(make_result("extent-x", "extent", dataset="tiny", content_hash=content_hash,
                           metrics={"boundary_band_error": {"1": 0.3}}, options={"widths": [1, 4]}))
        db.add(make_result("support-gone", dataset="tiny", content_hash=content_hash,
                           submission={"path": str(tmp_path / "nowhere"), "kind": "folder"}))
        plots, skipped = drawings.write_drawings(db.results(), tmp_path / "out",
                                                 datasets_root=tmp_path / "datasets",
                                                 submissions_root=tmp_path / "subs")
        # two forked workers: the same drawings, files and order
        plots2, skipped2 = drawings.write_drawings(db.results(), tmp_path / "out2",
                                                   datasets_root=tmp_path / "datasets",
                                                   submissions_root=tmp_path / "subs", workers=2)
    assert skipped2 == skipped and len(plots2) == len(plots)
    for one, two in zip(plots, plots2):
        assert (one.name, one.title, one.caption, one.method) == (two.name, two.title, two.caption, two.method)
        assert one.files[0].relative_to(tmp_path / "out") == two.files[0].relative_to(tmp_path / "out2")
        assert one.files[0].read_bytes() == two.files[0].read_bytes()
    by_method = {p.method: p for p in plots}
    assert set(by_method) == {"support-x", "structure-x", "extent-x"}
    for plot in plots:
        image = cv2.imread(str(plot.files[0]))
        assert image is not None and image.shape[0] > 150 and image.shape[1] > 200
    assert by_method["support-x"].title == f"support-x: predicted support, {fid}"
    assert any("support-gone" in name and "not available" in why for name, why in skipped)


def test_support_drawing_counts_correct_regions(tmp_path):
    datasets, fid, _ = _tiny(tmp_path)
    ds = datasets.open("tiny", "1.0.0")
    sub = _submission(tmp_path / "s", "support",
                      {"support.json": json.dumps({fid: [[1, 0, 0], [2, 1, 2], [3, 1, 1]]}).encode()})
    from nyud.leaderboard.drawers.support import draw_support
    from nyud.metrics.submission import open_submission

    results = []
    with ResultsStore(tmp_path / "lb.sqlite", datasets=datasets) as db:
        db.add(make_result("support-x", dataset="tiny", content_hash=ds.content_hash))
        results = db.results()
    figure = draw_support(drawings.FrameView(results[0], fid, ds, open_submission(sub)))
    titles = [ax.get_title() for ax in figure.axes]
    # floor right; table: right supporter, wrong type; cup: wrong supporter
    assert titles == ["type-agnostic: 2/3 regions correct", "type-aware: 1/3 regions correct"]
    assert drawings.has_legend(figure)


def test_segmentation_support_drawing_judges_as_the_scorer(tmp_path):
    """On segmented regions the drawing transfers the ground truth as the scorer does (it once
    called transfer_support with the old signature and drew nothing): its counts are the score's."""
    from nyud.leaderboard.drawers.support import draw_support
    from nyud.metrics.scoring import score_submission
    from nyud.metrics.submission import open_submission

    datasets, fid, _ = _tiny(tmp_path)
    ds = datasets.open("tiny", "1.0.0")
    segments = np.zeros((60, 80), np.uint16)
    segments[40:, :] = 14            # floor
    segments[20:40, 20:40] = 11      # the table, cut in two
    segments[20:40, 40:60] = 12
    segments[12:20, 30:40] = 13      # cup
    _ok, png = cv2.imencode(".png", segments)
    # 11 on the floor (right), 12 on the hidden floor (wrong), cup on 11 (right), floor row
    rows = [[11, 14, 1], [12, -1, 1], [13, 11, 1], [14, 0, 0]]
    sub = _submission(tmp_path / "s", "support",
                      {"support.json": json.dumps({fid: rows}).encode(), f"{fid}.png": png.tobytes()})
    manifest = json.loads((sub / "manifest.json").read_text())
    (sub / "manifest.json").write_text(json.dumps({**manifest, "regions": "segmentation"}))
    record = score_submission(sub, ds)
    assert record["regions"] == "segmentation"
    with ResultsStore(tmp_path / "lb.sqlite", datasets=datasets) as db:
        db.add(record)
        result = db.results()[0]
    figure = draw_support(drawings.FrameView(result, fid, ds, open_submission(sub)))
    counts = record["counts"]
    labelled = counts["support_labelled"]
    assert labelled == 4
    assert [ax.get_title() for ax in figure.axes] == [
        f"type-agnostic: {counts['support_correct_agnostic']}/{labelled} regions correct",
        f"type-aware: {counts['support_correct_aware']}/{labelled} regions correct"]
    assert counts["support_correct_agnostic"] == 3


def test_best_overlap_drawing_shows_the_scored_coverage(tmp_path):
    """Instance drawing: each ground-truth region's best IoU, computed by hand here; the title's
    frame coverage is the scorer's per-image value."""
    from nyud.leaderboard.drawers.common import boundaries
    from nyud.leaderboard.drawers.instance_overlap import draw_best_overlap, frame_coverage
    from nyud.metrics.options import ScoreOptions
    from nyud.metrics.scoring import score_submission
    from nyud.metrics.submission import open_submission

    datasets, fid, _ = _tiny(tmp_path)
    ds = datasets.open("tiny", "1.0.0")
    predicted = np.zeros((60, 80), np.uint16)
    predicted[40:, :] = 1            # the floor, exactly
    predicted[12:40, 20:40] = 2      # left half of the table, the cup and 80 unlabelled px
    predicted[12:40, 40:60] = 3      # right half of the table and 160 unlabelled px
    _ok, png = cv2.imencode(".png", predicted)
    sub = _submission(tmp_path / "i", "instance", {f"{fid}.png": png.tobytes()})
    record = score_submission(sub, ds)
    # by hand (a predicted region's size counts its unlabelled pixels too): floor 1600 px, IoU 1;
    # table 800 px, 400 in each 560-px half: 400 / (800 + 560 - 400); cup 80 px, all in region 2
    table = 400 / (800 + 560 - 400)
    cup = 80 / (80 + 560 - 80)
    weighted = (1600 * 1.0 + 800 * table + 80 * cup) / 2480
    assert record["per_image"][fid]["weighted_coverage"] == pytest.approx(weighted)
    _target, cov = frame_coverage(ds.read_annotation(fid), predicted.astype(np.int64), ScoreOptions())
    assert sorted(cov.best_overlap.tolist()) == pytest.approx(sorted([1.0, table, cup]))
    with ResultsStore(tmp_path / "lb.sqlite", datasets=datasets) as db:
        db.add(record)
        result = db.results()[0]
    figure = draw_best_overlap(drawings.FrameView(result, fid, ds, open_submission(sub)))
    assert drawings.has_legend(figure)
    assert figure.axes[1].get_title() == (f"weighted coverage {100 * weighted:.1f} %, "
                                          f"unweighted {100 * (1 + table + cup) / 3:.1f} %\n"
                                          "(3 ground-truth regions)")
    printed = sorted(t.get_text() for t in figure.axes[1].texts)
    assert printed == sorted(f"{100 * v:.0f}" for v in (1.0, table, cup))
    edge = boundaries(np.array([[1, 1, 2], [1, 1, 2], [3, 3, 3]]))
    assert edge.tolist() == [[False, True, False], [True, True, True], [False, False, False]]


def _draw_support_result(tmp_path, monkeypatch, datasets, drawer):
    """``write_drawings`` of one support result on the tiny dataset with ``drawer`` registered."""
    monkeypatch.setattr(drawings, "_REGISTRY", dict(drawings._REGISTRY))
    drawings.register(drawings.Drawer(drawer.__name__, ("support",), drawer))
    with ResultsStore(tmp_path / "lb.sqlite", datasets=datasets) as db:
        db.add(make_result("support-x", dataset="tiny",
                           content_hash=datasets.open("tiny", "1.0.0").content_hash))
        return drawings.write_drawings(db.results(), tmp_path / "out", datasets_root=tmp_path / "datasets")


def test_a_drawing_without_legend_is_refused(tmp_path, monkeypatch):
    datasets, fid, _ = _tiny(tmp_path)
    from matplotlib.figure import Figure

    def bare(view):
        figure = Figure()
        figure.add_subplot().imshow(view.rgb)
        return figure

    plots, skipped = _draw_support_result(tmp_path, monkeypatch, datasets, bare)
    assert any("bare" in name and "without a legend" in why for name, why in skipped)
    assert not any("bare" in p.name for p in plots)


def test_a_broken_drawer_is_reported_as_failed_not_as_missing_data(tmp_path, monkeypatch):
    from nyud.leaderboard.plots import PlotsReport
    from nyud.leaderboard.site import _skipped_html

    datasets, fid, _ = _tiny(tmp_path)

    def broken(view):
        raise TypeError("bad call")

    _plots, skipped = _draw_support_result(tmp_path, monkeypatch, datasets, broken)
    failed = [(name, why) for name, why in skipped if drawings.is_failure(why)]
    assert [name for name, _ in failed] == [f"drawings/support-x/broken {fid}"]
    assert "TypeError: bad call" in failed[0][1]
    # the support drawer itself has no submission here: missing data, not a failure
    assert any(not drawings.is_failure(why) and "support-arrows" in name for name, why in skipped)
    lines = PlotsReport(skipped=skipped).lines()
    assert [line.split(" ", 1)[0] for line in lines].count("failed") == 1
    html = _skipped_html(skipped)
    assert "1 drawing(s) whose drawer failed (a bug)" in html and "plot(s) without data" in html


def test_drawer_names_are_checked():
    with pytest.raises(ValueError):
        drawings.register(drawings.Drawer("Bad Name", ("support",), lambda v: None))


def test_paint_blends_exactly_the_masked_pixels():
    from nyud.leaderboard.drawers.common import paint

    image = np.array([[[0, 100, 200], [255, 255, 255]], [[10, 20, 30], [40, 50, 60]]], np.uint8)
    mask = np.array([[True, False], [False, True]])
    out = paint(image, mask, "#ff0000", alpha=0.5)
    # by hand: (1 - 0.5) * pixel + 0.5 * (255, 0, 0), truncated to uint8
    assert out[0, 0].tolist() == [127, 50, 100] and out[1, 1].tolist() == [147, 25, 30]
    assert out[0, 1].tolist() == [255, 255, 255] and out[1, 0].tolist() == [10, 20, 30]
    assert image[0, 0].tolist() == [0, 100, 200]       # the input is not modified


def test_instance_image_equals_painting_region_by_region():
    from nyud.leaderboard.drawers.common import paint
    from nyud.leaderboard.drawers.instance_classes import PALETTE, instance_image

    rng = np.random.default_rng(3)
    background = rng.integers(0, 256, (12, 16, 3)).astype(np.uint8)
    regions = rng.integers(0, 40, (12, 16)).astype(np.uint16)
    expected = background
    for r in np.unique(regions):          # the obvious way: one paint per region
        if r > 0:
            expected = paint(expected, regions == r, PALETTE[int(r) % len(PALETTE)], alpha=0.7)
    assert np.array_equal(instance_image(background, regions), expected)


def test_a_reduced_result_is_drawn_only_without_a_full_one_and_from_its_own_submission(tmp_path):
    """`nyud reproduce --set` keeps a changed job's submission beside the protocol's
    (`<method>.set-XXXXXX`): the picture is the protocol's result's; a changed result whose
    recorded path moved is found by that name, never by the protocol's."""
    from types import SimpleNamespace

    def result(protocol, path, scored):
        config = {"protocol": protocol} if protocol else {}
        return SimpleNamespace(method="support-x", task="support", split_set="default", config=config,
                               extra={"submission": {"path": path}, "regions": "ground_truth"}, scored=scored)

    full = result(None, "/gone/support-x", 1)
    changed = result("reduced/changed: k=2 (protocol 1)", "/gone/support-x.set-abc123", 2)
    assert drawings._drawn_results([full, changed]) == [full]
    assert drawings._drawn_results([changed]) == [changed]
    _submission(tmp_path / "subs" / "support-x", "support", {"support.json": b"{}"})
    assert drawings._submission(changed, tmp_path / "subs") is None        # not the protocol's submission
    _submission(tmp_path / "subs" / "support-x.set-abc123", "support", {"support.json": b"{}"})
    found = drawings._submission(changed, tmp_path / "subs")
    assert found is not None and Path(found.path).name == "support-x.set-abc123"
    assert Path(drawings._submission(full, tmp_path / "subs").path).name == "support-x"
