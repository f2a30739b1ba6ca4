"""Plots: drawn from the right numbers, labelled, saved as PNG + SVG, skipped without data."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from test_leaderboard_fixtures import FakeDatasetStore, make_result, make_tiny_store

from nyud.cli import main
from nyud.leaderboard import plots
from nyud.leaderboard.store import ResultsStore


@pytest.fixture
def store(tmp_path):
    with ResultsStore(tmp_path / "lb.sqlite", datasets=FakeDatasetStore()) as db:
        yield db


def semantic(method, per_class, split_set="default", confusion=None):
    metrics = {"class_accuracy": float(np.mean(per_class)), "per_class_accuracy": per_class}
    if confusion is not None:
        metrics["confusion"] = confusion
    return make_result(method, "semantic", metrics=metrics, split_set=split_set, per_image={},
                       class_names=["wall", "floor", "bed"])


def bar_heights(ax):
    return [round(p.get_height(), 6) for p in ax.patches]


def test_per_class_improvement_is_difference_in_points_averaged_over_splits(store):
    store.add(semantic("semantic-rgb-sift-srgb-crf", [0.5, 0.4, 0.3], "s0"))
    store.add(semantic("semantic-rgb-sift-srgb-crf", [0.7, 0.4, 0.1], "s1"))  # mean 0.6 0.4 0.2
    store.add(semantic("semantic-rgbd-sift-3d-prior-crf", [0.7, 0.5, 0.2], "s0"))
    figure = plots.plot_per_class_improvement(store.results())
    ax = figure.axes[0]
    assert bar_heights(ax) == pytest.approx([10.0, 10.0, 0.0])
    assert [t.get_text() for t in ax.get_xticklabels()] == ["wall", "floor", "bed"]
    assert "percentage points" in ax.get_ylabel() and "Fig. 4.5" in ax.get_title()
    assert [t.get_text() for t in figure.legends[0].get_texts()] == ["semantic-rgbd-sift-3d-prior-crf"]


def test_per_class_improvement_needs_the_baseline(store):
    store.add(semantic("semantic-rgbd-sift-crf", [0.7, 0.5, 0.2]))
    with pytest.raises(plots.NoData, match="semantic-rgb-sift-srgb-crf"):
        plots.plot_per_class_improvement(store.results())


def test_confusion_is_row_normalised(store):
    store.add(semantic("semantic-a", [0.75, 1.0, 0.0], confusion=[[3, 1, 0], [0, 2, 0], [0, 0, 0]]))
    figure = plots.plot_confusion(store.results(), "semantic-a")
    image = figure.axes[0].get_images()[0].get_array()
    assert np.asarray(image) == pytest.approx(np.array([[75, 25, 0], [0, 100, 0], [0, 0, 0]]))
    assert figure.axes[0].get_ylabel() == "ground-truth class"


def test_boundary_band_error_curve_sorted_by_numeric_width(store):
    store.add(make_result("extent-ccrf", "extent", per_image={},
                          metrics={"boundary_band_error": {"10": 0.2, "2": 0.1, "5": 0.15}}))
    figure = plots.plot_boundary_band_error(store.results())
    (line,) = figure.axes[0].get_lines()
    assert list(line.get_xdata()) == [2.0, 5.0, 10.0]
    assert list(line.get_ydata()) == pytest.approx([10.0, 15.0, 20.0])
    assert "pixels" in figure.axes[0].get_xlabel()


def test_cub_vs_regions_uses_per_image_counts(store):
    per_image = {"a": {"num_regions": 100.0}, "b": {"num_regions": 300.0}}
    store.add(make_result("proposals-gupta", "tree", metrics={"weighted_cub": 0.7}, per_image=per_image))
    figure = plots.plot_cub_vs_regions(store.results(), store.per_image)
    (container,) = figure.axes[0].containers
    line = container.lines[0]
    assert list(line.get_xdata()) == [200.0] and list(line.get_ydata()) == pytest.approx([70.0])


def test_write_plots_png_svg_and_skips_with_reasons(store, tmp_path):
    store.add(make_result("support-lp", metrics={"support_type_agnostic": 0.8, "support_type_aware": 0.6}))
    store.add(make_result("support-classifier", metrics={"support_type_agnostic": 0.7, "support_type_aware": 0.5}))
    store.add(make_result("instance-greedy-rgb", "instance", per_image={},
                          metrics={"weighted_coverage": 0.52, "unweighted_coverage": 0.4}))
    store.add(make_result("proposals-hoiem", "tree", per_image={},
                          metrics={"weighted_cub": 0.6, "cub_by_stage": [0.8, 0.7, 0.65],
                                   "weighted_coverage_by_stage": [0.3, 0.45, 0.5]}))
    report = plots.write_plots(store, tmp_path / "plots")
    names = {plot.name.split("/", 1)[1] for plot in report.plots}
    assert {"support-summary", "coverage-features", "cub-per-stage", "instance-summary"} <= names
    skipped = dict((name.split("/", 1)[1], why) for name, why in report.skipped)
    assert "boundary-band-error" in skipped and "per-class-improvement" in skipped
    assert "semantic-summary" in skipped and "drawings" in skipped  # fixture dataset: no frames
    for plot in report.plots:
        png, svg = plot.files
        image = cv2.imread(str(png))
        assert image is not None and image.shape[0] > 100 and image.shape[1] > 100
        assert svg.read_text().lstrip().startswith("<?xml") and plot.title
    assert "Support results per method" in (tmp_path / "plots" / "fixture@1.0.0" / "support-summary.svg").read_text()


def test_plots_cli_on_empty_store_says_why(tmp_path, capsys):
    ResultsStore(tmp_path / "empty.sqlite").close()
    assert main(["leaderboard", "plots", "--db", str(tmp_path / "empty.sqlite"), "-o", str(tmp_path / "p")]) == 0
    assert "skipped all plots: the results store holds no results" in capsys.readouterr().out


def test_structure_confusion_uses_structure_class_names(store):
    store.add(make_result("structure-lp", "structure", per_image={}, metrics={
        "structure_accuracy": 0.5, "structure_mean_class_accuracy": 0.5,
        "structure_confusion": [[1, 1, 0, 0], [0, 2, 0, 0], [0, 0, 0, 0], [0, 0, 1, 1]]}))
    figure = plots.plot_confusion(store.results(), "structure-lp", task="structure", key="structure_confusion",
                                  names=plots.STRUCTURE_CLASSES)
    ax = figure.axes[0]
    assert [t.get_text() for t in ax.get_yticklabels()] == ["ground", "structure", "furniture", "prop"]
    assert np.asarray(ax.get_images()[0].get_array())[0] == pytest.approx([50, 50, 0, 0])


def test_method_drawings_need_the_submission(tmp_path):
    datasets = make_tiny_store(tmp_path / "datasets")
    content_hash = datasets.open("tiny", "1.0.0").content_hash
    with ResultsStore(tmp_path / "lb.sqlite", datasets=datasets) as db:
        db.add(make_result("support-lp", dataset="tiny", content_hash=content_hash))
        report = plots.write_plots(db, tmp_path / "plots", datasets_root=tmp_path / "datasets")
    assert not [p for p in report.plots if p.method]  # nothing drawn without predictions
    (why,) = [why for name, why in report.skipped if "support-arrows" in name]
    assert "submission of support-lp is not available" in why


def test_task_summary_splits_by_the_top_level_region_source(store):
    store.add(make_result("support-lp", metrics={"support_type_agnostic": 0.8, "support_type_aware": 0.6},
                          regions="ground-truth"))
    store.add(make_result("support-lp", metrics={"support_type_agnostic": 0.5, "support_type_aware": 0.4},
                          regions="segmentation"))
    figure = plots.plot_task_summary(store.results(), "support")
    ax = figure.axes[0]
    assert [t.get_text() for t in ax.get_xticklabels()] == ["support-lp\n(n = 1)", "support-lp (segmentation)\n(n = 1)"]
    assert sorted(bar_heights(ax)) == pytest.approx([40.0, 50.0, 60.0, 80.0])


def test_plot_polish_integer_ticks_value_labels_legend_outside(store):
    """Integer quantities get integer ticks, bars carry their values, legends sit beside the
    axes (never over the data), titles fit, error bars where a value is a mean over split sets."""
    store.add(make_result("extent-a", "extent", per_image={}, metrics={"boundary_band_error": {"1": 0.3, "5": 0.2, "10": 0.1}}))
    figure = plots.plot_boundary_band_error(store.results())
    ax = figure.axes[0]
    ticks = [t for t in ax.get_xticks() if ax.get_xlim()[0] <= t <= ax.get_xlim()[1]]
    assert ticks and all(float(t).is_integer() for t in ticks)
    assert ax.get_legend() is None and len(figure.legends) == 1
    for i, offset in enumerate((0.0, 0.1)):
        store.add(make_result("support-x", split_set=f"s{i}",
                              metrics={"support_type_agnostic": 0.5 + offset, "support_type_aware": 0.4 + offset}))
    figure = plots.plot_task_summary(store.results(), "support")
    ax = figure.axes[0]
    labels = [t.get_text() for t in ax.texts]
    assert "55.0" in labels and "45.0" in labels  # value labels: the means in per cent
    assert any("(n = 2)" in t.get_text() for t in ax.get_xticklabels())
    caps = [line for line in ax.lines if len(line.get_xdata()) == 1 or line.get_marker() == "_"]
    errorbars = [c for c in ax.collections if c.__class__.__name__ == "LineCollection"]
    assert errorbars or caps  # ± std over the 2 split sets
    renderer = figure.canvas.get_renderer() if hasattr(figure.canvas, "get_renderer") else None
    if renderer is not None:
        title = ax.title.get_window_extent(renderer)
        assert title.x0 >= 0 and title.x1 <= figure.bbox.width  # not cut off


def test_shape_benchmark_report_is_drawn_and_malformed_ones_named(store, tmp_path):
    """Fig. 8.4 from `nyud shapes-benchmark`'s figure-8.4.json (its write_report format)."""
    import json

    from nyud.errors import InputFormatError

    report = {"schema": "nyud.figure-8.4/1", "protocol": "reduced demo protocol: smaller parameter grids",
              "images": 16, "thesis": "Figure 8.4 is printed only as a plot: no numbers to compare",
              "methods": [{"method": "ccrf", "label": "CCRF", "params": {"cap": 6.0},
                           "boundary_band_error": {"1": 0.2, "3": 0.15, "10": 0.1}},
                          {"method": "patch", "label": "Patch", "params": {"patch": 9},
                           "boundary_band_error": {"1": 0.3, "3": 0.25, "10": 0.2}}]}
    folder = tmp_path / "fig"
    folder.mkdir()
    (folder / "figure-8.4.json").write_text(json.dumps(report))
    out = plots.write_plots(store, tmp_path / "plots", figure_8_4=folder)
    (plot,) = [p for p in out.plots if p.name == "shapes/shapes-benchmark"]
    assert "reduced demo protocol" in plot.title and "only as a plot" in plot.caption
    svg = plot.files[1].read_text()
    assert "CCRF (cap=6)" in svg and "Patch (patch=9)" in svg
    figure = plots.plot_shapes_benchmark(report)
    (line, _) = figure.axes[0].get_lines()
    assert line.get_xdata().tolist() == [1.0, 3.0, 10.0] and line.get_ydata().tolist() == [20.0, 15.0, 10.0]
    report["methods"][1]["boundary_band_error"]["3"] = 1.5
    (folder / "figure-8.4.json").write_text(json.dumps(report))
    with pytest.raises(InputFormatError, match=r"methods\[1\]\.boundary_band_error"):
        plots.write_plots(store, tmp_path / "plots", figure_8_4=folder / "figure-8.4.json")
    skipped = dict(plots.write_plots(store, tmp_path / "p2").skipped)
    assert "figure-8.4.json" in skipped["shapes/shapes-benchmark"]


def test_real_frame_plot_through_the_cli(tmp_path, capsys, anchors):
    """The real NYU V2 sample through chapter 8's pipeline, drawn by `nyud leaderboard plots
    --real-frame`; without the option it is listed as skipped, with why."""
    ResultsStore(tmp_path / "empty.sqlite").close()
    real = anchors / "nyu" / "rcnn-depth-demo-data"
    assert main(["leaderboard", "plots", "--db", str(tmp_path / "empty.sqlite"), "-o", str(tmp_path / "p"),
                 "--real-frame", str(real)]) == 0
    png = tmp_path / "p" / "real-frame" / "completion-real-frame.png"
    image = cv2.imread(str(png))
    assert image is not None and image.shape[1] > 600
    capsys.readouterr()
    assert main(["leaderboard", "plots", "--db", str(tmp_path / "empty.sqlite"), "-o", str(tmp_path / "q")]) == 0
    assert "skipped real-frame/completion-real-frame: no real frame given" in capsys.readouterr().out
    figure = plots.plot_real_frame(real)
    assert figure.legends and len(figure.axes) == 2
    assert "planes (section 8.2)" in figure.axes[0].get_title()
