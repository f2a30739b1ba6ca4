"""Benchmark plots from the results store (matplotlib, PNG + SVG).

One function per figure, each taking the stored results of one dataset version and returning a
:class:`matplotlib.figure.Figure` or raising :class:`NoData` with the reason it cannot be drawn
(the plot is then skipped and the reason reported: nothing is ever faked).

=========================  =======================================================  ==========
plot                       data it needs                                            thesis
=========================  =======================================================  ==========
per-class-improvement      ``per_class_accuracy`` of semantic-rgb-sift-srgb-crf and  Fig. 4.5
                           of semantic-rgbd-sift-crf / semantic-rgbd-sift-3d-prior-crf
per-class-accuracy         ``per_class_accuracy`` of any semantic method
confusion-<method>         ``confusion`` of a semantic method (row-normalised)
structure-confusion-<m>    ``structure_confusion`` of a structure method             Fig. 7.3
coverage-features          ``weighted/unweighted_coverage`` of instance-greedy-rgb,  Fig. 5.3
                           -depth, -rgbd
cub-per-stage              ``cub_by_stage`` (+ ``tree_cub_by_stage``, coverage)       Fig. 5.4
cub-vs-regions             ``weighted_cub`` and ``num_regions`` per method            Table 5.2
boundary-band-error        ``boundary_band_error`` {band width px: error}             Fig. 8.4
<task>-summary             the task's registry columns (fractions) per method        Tables 7.3/7.4
shapes-benchmark           ``figure-8.4.json`` of ``nyud shapes-benchmark``          Fig. 8.4
support-drawings           ``nyud.annotations.drawing`` and the dataset store         Fig. 3.4
=========================  =======================================================  ==========

Values from several split sets are averaged (latest result per split set, as the tables do).
Class names come from a result's optional top-level ``class_names`` list; without it classes
are numbered.
"""

from __future__ import annotations

import io
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from nyud.leaderboard.tables import _latest_per_split_set, _result_matches, dataset_versions

BASELINE_45 = "semantic-rgb-sift-srgb-crf"
IMPROVED_45 = ("semantic-rgbd-sift-crf", "semantic-rgbd-sift-3d-prior-crf")
FEATURES_53 = (("RGB", "instance-greedy-rgb"), ("Depth", "instance-greedy-depth"),
               ("RGBD", "instance-greedy-rgbd"))


def summary_metrics(task: str) -> tuple[tuple[str, str], ...]:
    """(label, metric key) of a task's summary plot: its registry columns that are fractions."""
    from nyud.metrics.tasks import get_task

    spec = get_task(task)
    return tuple((c.label, c.key) for c in spec.columns if c.key in spec.fraction_keys)


#: structure classes in NYU's mapToNYUSuperClass numbering 1..4 (docs/ARCHITECTURE.md)
STRUCTURE_CLASSES = ("ground", "structure", "furniture", "prop")
MAX_BARS_METHODS = 8
MAX_CONFUSIONS = 6


class NoData(Exception):
    """A plot cannot be drawn from the stored results; the message says what is missing."""


@dataclass
class Plot:
    name: str
    title: str
    caption: str
    files: list[Path] = field(default_factory=list)
    method: str | None = None  # set for a method's visual results (nyud.leaderboard.drawings)


@dataclass
class PlotsReport:
    plots: list[Plot] = field(default_factory=list)
    skipped: list[tuple[str, str]] = field(default_factory=list)  # (plot name, reason)
    dataset: str | None = None

    def lines(self) -> list[str]:
        out = [str(path) for plot in self.plots for path in plot.files]
        from nyud.leaderboard.drawings import is_failure

        # "failed": a drawer broke (a bug); "skipped": nothing to draw yet (no data)
        return out + [f"{'failed' if is_failure(reason) else 'skipped'} {name}: {reason}"
                      for name, reason in self.skipped]


# -- selecting values --------------------------------------------------------------------------
def _chosen(results: Sequence, method: str, task: str, config: dict | None = None) -> list:
    from nyud.leaderboard.tables import reduced_protocol

    matching = [r for r in results if r.method == method and r.task == task
                and _result_matches(r, config or {"regions": "ground_truth"})]
    # as the tables: the full-protocol results when there are any, never mixed with reduced ones
    full = [r for r in matching if reduced_protocol(r) is None]
    return _latest_per_split_set(full or matching)


def _scalar(results: Sequence, method: str, task: str, metric: str) -> float | None:
    values = [r.metrics[metric] for r in _chosen(results, method, task)
              if isinstance(r.metrics.get(metric), int | float) and math.isfinite(r.metrics[metric])]
    return float(np.mean(values)) if values else None


def _vector(results: Sequence, method: str, metric: str, task: str = "semantic") -> np.ndarray | None:
    rows = [np.array([np.nan if v is None else v for v in r.metrics[metric]], dtype=float)
            for r in _chosen(results, method, task) if isinstance(r.metrics.get(metric), list)]
    if not rows or len({len(row) for row in rows}) != 1:
        return None
    with np.errstate(all="ignore"):
        return np.nanmean(np.vstack(rows), axis=0) if len(rows) > 1 else rows[0]


def _curve(results: Sequence, method: str, task: str, metric: str) -> tuple[np.ndarray, np.ndarray] | None:
    curves = []
    for r in _chosen(results, method, task):
        value = r.metrics.get(metric)
        if isinstance(value, dict) and value:
            items = sorted((float(k), float(v)) for k, v in value.items() if v is not None)
        elif isinstance(value, list) and value:
            items = [(float(i + 1), float(v)) for i, v in enumerate(value) if v is not None]
        else:
            continue
        curves.append(items)
    if not curves:
        return None
    xs = sorted({x for curve in curves for x, _ in curve})
    table = np.full((len(curves), len(xs)), np.nan)
    for i, curve in enumerate(curves):
        for x, y in curve:
            table[i, xs.index(x)] = y
    with np.errstate(all="ignore"):
        return np.array(xs), np.nanmean(table, axis=0)


def _class_names(results: Sequence, method: str, count: int) -> list[str]:
    for r in reversed(_chosen(results, method, "semantic")):
        names = r.extra.get("class_names")
        if isinstance(names, list) and len(names) == count:
            return [str(n) for n in names]
    return [f"class {k}" for k in range(1, count + 1)]


def _methods(results: Sequence, task: str, metric: str) -> list[str]:
    return list(dict.fromkeys(r.method for r in results if r.task == task and metric in r.metrics))


# -- figures -----------------------------------------------------------------------------------
def _figure(width: float = 8.0, height: float = 4.5):
    from matplotlib.figure import Figure

    figure = Figure(figsize=(width, height), layout="constrained")
    return figure, figure.add_subplot()


def _bars(ax, labels: Sequence[str], series: Sequence[tuple], *, value_labels: bool = True) -> None:
    """Grouped bars; ``series`` items are ``(name, values)`` or ``(name, values, errors)``
    (errors: std over split sets, drawn as error bars where given). Each bar carries its value."""
    count = max(len(series), 1)
    width = 0.8 / count
    x = np.arange(len(labels))
    small = len(labels) * count > 24
    for i, item in enumerate(series):
        name, values = item[0], np.asarray(item[1], dtype=float)
        errors = np.asarray(item[2], dtype=float) if len(item) > 2 and item[2] is not None else None
        if errors is not None and not np.any(np.isfinite(errors)):
            errors = None
        bars = ax.bar(x + (i - (count - 1) / 2) * width, values, width, label=name,
                      yerr=None if errors is None else np.nan_to_num(errors), capsize=3 if errors is not None else 0)
        if value_labels:
            ax.bar_label(bars, labels=["" if not np.isfinite(v) else f"{v:.1f}" for v in values],
                         fontsize=6 if small else 7, padding=2, rotation=90 if small else 0)
    ax.set_xticks(x, labels, rotation=45 if len(labels) > 6 else 0, ha="right" if len(labels) > 6 else "center")
    ax.grid(axis="y", alpha=0.3)
    ax.margins(y=0.12)  # room above the tallest bar for its value label


def _legend_outside(figure, ax, **kwargs) -> None:
    """The legend beside the axes, never over the data."""
    handles, labels = ax.get_legend_handles_labels()
    if handles:
        figure.legend(handles, labels, loc="outside right upper", fontsize="small", **kwargs)


def _integer_axis(axis) -> None:
    from matplotlib.ticker import MaxNLocator

    axis.set_major_locator(MaxNLocator(integer=True))


def _stats(results: Sequence, method: str, task: str, metric: str, config: dict | None = None):
    """``(mean, std or nan, n)`` of a metric over the split sets (latest result of each)."""
    values = [r.metrics[metric] for r in _chosen(results, method, task, config)
              if isinstance(r.metrics.get(metric), int | float) and math.isfinite(r.metrics[metric])]
    if not values:
        return np.nan, np.nan, 0
    return float(np.mean(values)), float(np.std(values, ddof=1)) if len(values) > 1 else np.nan, len(values)


def plot_per_class_improvement(results: Sequence):
    """Fig. 4.5: per-class accuracy gain over RGB-SIFT (S_RGB) + CRF, in percentage points."""
    base = _vector(results, BASELINE_45, "per_class_accuracy")
    if base is None:
        raise NoData(f"needs per_class_accuracy of {BASELINE_45}")
    series = [(m, (v - base) * 100) for m in IMPROVED_45
              if (v := _vector(results, m, "per_class_accuracy")) is not None and len(v) == len(base)]
    if not series:
        raise NoData(f"needs per_class_accuracy of {' or '.join(IMPROVED_45)}")
    figure, ax = _figure()
    _bars(ax, _class_names(results, BASELINE_45, len(base)), series)
    ax.axhline(0, color="black", linewidth=0.8)
    ax.set_title("Per-class improvement over RGB-SIFT (S_RGB) + CRF\n(thesis Fig. 4.5)", fontsize=10)
    ax.set_xlabel("class")
    ax.set_ylabel("class accuracy gain (percentage points)")
    _legend_outside(figure, ax)
    return figure


def plot_per_class_accuracy(results: Sequence):
    """Per-class accuracy (%) of the semantic methods (the best few by class accuracy)."""
    methods = [m for m in _methods(results, "semantic", "per_class_accuracy")
               if _vector(results, m, "per_class_accuracy") is not None]
    if not methods:
        raise NoData("no semantic result has per_class_accuracy")
    methods.sort(key=lambda m: -(_scalar(results, m, "semantic", "class_accuracy") or 0.0))
    methods = methods[:MAX_BARS_METHODS]
    size = len(_vector(results, methods[0], "per_class_accuracy"))
    methods = [m for m in methods if len(_vector(results, m, "per_class_accuracy")) == size]
    figure, ax = _figure(max(8.0, 0.5 * size + 3), 4.5)
    _bars(ax, _class_names(results, methods[0], size),
          [(m, _vector(results, m, "per_class_accuracy") * 100) for m in methods])
    ax.set_ylim(0, 100)
    ax.set_ylim(0, 110)
    ax.set_title("Per-class accuracy of semantic segmentation methods", fontsize=10)
    ax.set_xlabel("class")
    ax.set_ylabel("class accuracy (%)")
    _legend_outside(figure, ax)
    return figure


def plot_confusion(results: Sequence, method: str, *, task: str = "semantic", key: str = "confusion",
                   names: Sequence[str] | None = None):
    """Row-normalised confusion matrix (% of each ground-truth class), summed over split sets.

    ``task="structure", key="structure_confusion"`` draws the structure-class confusion
    (classes ground, structure, furniture, prop).
    """
    matrices = [np.asarray(r.metrics[key], dtype=float) for r in _chosen(results, method, task)
                if isinstance(r.metrics.get(key), list)]
    if not matrices or len({m.shape for m in matrices}) != 1 or matrices[0].ndim != 2 \
            or matrices[0].shape[0] != matrices[0].shape[1]:
        raise NoData(f"no square {key} matrix for {method}")
    counts = np.sum(matrices, axis=0)
    totals = counts.sum(axis=1, keepdims=True)
    with np.errstate(all="ignore"):
        percent = np.where(totals > 0, counts / totals * 100, 0.0)
    size = counts.shape[0]
    names = list(names) if names is not None and len(names) == size else _class_names(results, method, size)
    figure, ax = _figure(max(5.0, 0.45 * size + 3), max(4.5, 0.45 * size + 2))
    image = ax.imshow(percent, cmap="viridis", vmin=0, vmax=100)
    ax.set_xticks(range(size), names, rotation=90)
    ax.set_yticks(range(size), names)
    if size <= 15:
        for i in range(size):
            for j in range(size):
                ax.text(j, i, f"{percent[i, j]:.0f}", ha="center", va="center", fontsize=7,
                        color="white" if percent[i, j] < 50 else "black")
    ax.set_title(f"{'Structure-class c' if task == 'structure' else 'C'}onfusion matrix\n{method}", fontsize=10)
    ax.set_xlabel("predicted class")
    ax.set_ylabel("ground-truth class")
    figure.colorbar(image, ax=ax, label="% of ground-truth pixels")
    return figure


def plot_coverage_features(results: Sequence):
    """Fig. 5.3: weighted and unweighted coverage of greedy tree inference, RGB / Depth / RGBD."""
    rows = [(label, _scalar(results, m, "instance", "weighted_coverage"),
             _scalar(results, m, "instance", "unweighted_coverage")) for label, m in FEATURES_53]
    rows = [row for row in rows if row[1] is not None or row[2] is not None]
    if not rows:
        raise NoData("needs weighted/unweighted_coverage of " + ", ".join(m for _, m in FEATURES_53))
    figure, ax = _figure(6.5, 4.5)
    _bars(ax, [r[0] for r in rows],
          [("weighted", [np.nan if r[1] is None else r[1] * 100 for r in rows]),
           ("unweighted", [np.nan if r[2] is None else r[2] * 100 for r in rows])])
    ax.set_ylim(0, 100)
    ax.set_ylim(0, 110)
    ax.set_title("Greedy tree inference by feature set\n(thesis Fig. 5.3)", fontsize=10)
    ax.set_xlabel("features")
    ax.set_ylabel("coverage (%)")
    _legend_outside(figure, ax, title="coverage")
    return figure


def plot_cub_per_stage(results: Sequence):
    """Fig. 5.4: the oracle upper bound after each merging stage (``cub_by_stage``, falling as
    merging mistakes accumulate), beside the best tree cut from that stage up
    (``tree_cub_by_stage``) and the coverage of the stage's segmentation."""
    methods = _methods(results, "tree", "cub_by_stage")
    if not methods:
        raise NoData("no tree result has cub_by_stage")
    figure, ax = _figure(7.0, 4.5)
    for method in methods:
        curve = _curve(results, method, "tree", "cub_by_stage")
        if curve is None:
            continue
        (line,) = ax.plot(curve[0], curve[1] * 100, marker="o", label=f"{method}: upper bound (oracle)")
        tree_cub = _curve(results, method, "tree", "tree_cub_by_stage")
        if tree_cub is not None:
            ax.plot(tree_cub[0], tree_cub[1] * 100, marker="^", linestyle=":", color=line.get_color(),
                    label=f"{method}: CUB of the tree from that stage up")
        coverage = _curve(results, method, "tree", "weighted_coverage_by_stage")
        if coverage is not None:
            ax.plot(coverage[0], coverage[1] * 100, marker="s", linestyle="--", color=line.get_color(),
                    label=f"{method}: weighted coverage")
    ax.set_title("Upper bound per merging stage\n(thesis Fig. 5.4)", fontsize=10)
    ax.set_xlabel("merging stage (0 = initial regions)")
    _integer_axis(ax.xaxis)
    ax.set_ylabel("weighted score (%)")
    ax.grid(alpha=0.3)
    _legend_outside(figure, ax)
    return figure


def plot_cub_vs_regions(results: Sequence, per_image_of: Callable[[int], dict]):
    """Weighted CUB against the number of proposed regions per image (Table 5.2 as a plot)."""
    points = []
    for method in _methods(results, "tree", "weighted_cub"):
        chosen = _chosen(results, method, "tree")
        cub = _scalar(results, method, "tree", "weighted_cub")
        counts = [v for r in chosen for frame in per_image_of(r.id).values()
                  if isinstance(v := frame.get("num_regions"), int | float)]
        if not counts:
            counts = [r.metrics["num_regions"] for r in chosen
                      if isinstance(r.metrics.get("num_regions"), int | float)]
        if cub is not None and counts:
            points.append((method, float(np.mean(counts)),
                           float(np.std(counts, ddof=1)) if len(counts) > 1 else 0.0, cub * 100))
    if not points:
        raise NoData("no tree result has both weighted_cub and num_regions")
    figure, ax = _figure(7.0, 4.5)
    for method, mean, std, cub in points:
        ax.errorbar(mean, cub, xerr=std, fmt="o", capsize=4, label=method)
    ax.set_title("Coverage upper bound vs number of regions", fontsize=10)
    ax.set_xlabel("regions per image (mean ± std over images)")
    ax.set_ylabel("weighted CUB (%)")
    ax.grid(alpha=0.3)
    _legend_outside(figure, ax)
    return figure


def plot_boundary_band_error(results: Sequence):
    """Fig. 8.4: pixel error inside the band around the true boundary vs the band's width."""
    methods = _methods(results, "extent", "boundary_band_error")
    curves = [(m, c) for m in methods if (c := _curve(results, m, "extent", "boundary_band_error"))]
    if not curves:
        raise NoData("no extent result has boundary_band_error")
    figure, ax = _figure(7.0, 4.5)
    for method, (x, y) in curves:
        ax.plot(x, y * 100, marker="o", label=method)
    ax.set_title("Boundary-band error vs band width (thesis Fig. 8.4)", fontsize=10)
    ax.set_xlabel("width of the evaluation band (pixels)")
    _integer_axis(ax.xaxis)
    ax.set_ylabel("pixel classification error (%)")
    ax.grid(alpha=0.3)
    _legend_outside(figure, ax)
    return figure


def plot_task_summary(results: Sequence, task: str):
    """Headline metrics (%) of every method of a task, on ground-truth and segmented regions."""
    metrics = summary_metrics(task)
    variants = [("", {"regions": "ground_truth"}), (" (segmentation)", {"regions": "segmentation"})]
    labels, series_values = [], {label: [] for label, _ in metrics}
    series_errors = {label: [] for label, _ in metrics}
    for method in dict.fromkeys(r.method for r in results if r.task == task):
        for suffix, config in variants:
            stats = {label: _stats(results, method, task, key, config) for label, key in metrics}
            if not any(n for _, _, n in stats.values()):
                continue
            n = max(n for _, _, n in stats.values())
            from nyud.leaderboard.tables import protocol_split_sets_of, reduced_protocol

            full = protocol_split_sets_of(method)
            reduced = any(reduced_protocol(r) is not None for r in _chosen(results, method, task, config))
            labels.append(f"{method}{suffix}\n(n = {n}" + (f" of {full}" if full > 1 else "") + ")"
                          + ("\nreduced/changed protocol" if reduced else ""))
            for label, _ in metrics:
                mean, std, _n = stats[label]
                series_values[label].append(mean * 100)
                series_errors[label].append(std * 100)
    if not labels:
        raise NoData(f"no {task} result has " + " or ".join(key for _, key in metrics))
    figure, ax = _figure(max(6.5, 1.1 * len(labels) + 3), 4.8)
    _bars(ax, labels, [(label, values, series_errors[label]) for label, values in series_values.items()])
    if len(labels) <= 6:
        ax.tick_params(axis="x", labelrotation=20)
    ax.set_ylim(0, 110)
    ax.set_title(f"{task.capitalize()} results per method", fontsize=10)
    ax.set_xlabel("method (n = split sets averaged; error bars ± std where n > 1)")
    ax.set_ylabel("accuracy / score (%)")
    _legend_outside(figure, ax, title="metric")
    return figure


def _no_data(reason: str):
    raise NoData(reason)


# -- writing -----------------------------------------------------------------------------------
def save_figure(figure, stem: Path) -> list[Path]:
    """Write ``stem.png`` and ``stem.svg`` atomically; returns the paths."""
    from nyud.io import atomic_write_bytes

    paths = []
    for fmt, metadata in (("png", {"Software": None}), ("svg", {"Date": None, "Creator": None})):
        buffer = io.BytesIO()
        # PNG at zlib level 2 (a fifth of the default level's encoding time, ~20 % larger files)
        extra = {"pil_kwargs": {"compress_level": 2}} if fmt == "png" else {}
        figure.savefig(buffer, format=fmt, dpi=110, metadata=metadata, **extra)
        if fmt == "png" and figure.get_layout_engine() is not None:
            # the layout engine (constrained layout) runs at every draw: the SVG keeps the
            # PNG's layout instead of computing the same one again
            figure.set_layout_engine("none")
        path = stem.with_suffix("." + fmt)
        atomic_write_bytes(path, buffer.getvalue())
        paths.append(path)
    return paths


def _plans(results: Sequence, per_image_of) -> list[tuple[str, str, Callable[[], Any]]]:
    """(name, caption, draw) for every plot that could apply to these results."""
    plans: list[tuple[str, str, Callable[[], Any]]] = [
        ("per-class-improvement", "Per-class accuracy gain over RGB-SIFT (S_RGB) + CRF for models adding "
         "depth and 3D location priors (thesis Fig. 4.5).", lambda: plot_per_class_improvement(results)),
        ("per-class-accuracy", "Per-class accuracy of the best semantic methods.",
         lambda: plot_per_class_accuracy(results)),
    ]
    semantic = _methods(results, "semantic", "confusion")
    semantic.sort(key=lambda m: -(_scalar(results, m, "semantic", "class_accuracy") or 0.0))
    if not semantic:
        plans.append(("confusion", "Confusion matrices.",
                      lambda: _no_data("no semantic result has a confusion matrix")))
    for method in semantic[:MAX_CONFUSIONS]:
        plans.append((f"confusion-{method}", f"Row-normalised confusion matrix of {method}.",
                      lambda m=method: plot_confusion(results, m)))
    structure = _methods(results, "structure", "structure_confusion")
    for method in structure[:MAX_CONFUSIONS]:
        plans.append((f"structure-confusion-{method}", f"Row-normalised structure-class confusion of {method}.",
                      lambda m=method: plot_confusion(results, m, task="structure", key="structure_confusion",
                                                      names=STRUCTURE_CLASSES)))
    plans += [
        ("coverage-features", "Weighted and unweighted coverage of greedy tree inference with RGB, "
         "depth and RGBD features (thesis Fig. 5.3).", lambda: plot_coverage_features(results)),
        ("cub-per-stage", "Oracle upper bound after each merging stage (thesis Fig. 5.4).",
         lambda: plot_cub_per_stage(results)),
        ("cub-vs-regions", "Weighted CUB against regions per image (thesis Table 5.2).",
         lambda: plot_cub_vs_regions(results, per_image_of)),
        ("boundary-band-error", "Pixel error in a band around the true boundary vs band width "
         "(thesis Fig. 8.4). The thesis gives Figure 8.4 only as a plot (no printed numbers), so "
         "no thesis values are shown beside ours.", lambda: plot_boundary_band_error(results)),
    ]
    from nyud.metrics.tasks import task_names

    for task in task_names():
        if summary_metrics(task):
            plans.append((f"{task}-summary", f"Headline {task} metrics per method (the task's "
                          "leaderboard columns).", lambda t=task: plot_task_summary(results, t)))
    return plans


FIGURE_84_SCHEMA = "nyud.figure-8.4/1"
FIGURE_84_CAPTION = ("Boundary-band error against band width of the four in-painting methods on the "
                     "synthetic test shapes, parameters tuned on the training shapes (thesis Fig. 8.4, "
                     "`nyud shapes-benchmark`). The thesis gives Figure 8.4 only as a plot (no printed "
                     "numbers): no thesis values are shown beside ours.")


def read_figure_84(path: str | Path) -> dict:
    """The report of ``nyud shapes-benchmark`` (``figure-8.4.json``, or the folder holding it).

    Raises
    ------
    nyud.errors.InputFormatError
        Not that file, or a field is malformed (the message names it).
    """
    import json

    from nyud.errors import InputFormatError, UserError

    path = Path(path)
    if path.is_dir():
        path = path / "figure-8.4.json"
    if not path.is_file():
        raise UserError("no shape-benchmark report here (written by `nyud shapes-benchmark -o DIR`)",
                        path=path, expected="figure-8.4.json", got="missing")
    try:
        payload = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise InputFormatError(f"not valid JSON: {exc}", path=path) from None
    if not isinstance(payload, dict) or payload.get("schema") != FIGURE_84_SCHEMA:
        raise InputFormatError("not a shape-benchmark report", path=path, field="schema",
                               expected=FIGURE_84_SCHEMA, got=payload.get("schema") if isinstance(payload, dict) else None)
    methods = payload.get("methods")
    if not isinstance(methods, list) or not methods:
        raise InputFormatError("no methods", path=path, field="methods", expected="a non-empty list")
    for k, entry in enumerate(methods):
        curve = entry.get("boundary_band_error") if isinstance(entry, dict) else None
        ok = isinstance(curve, dict) and curve and all(
            isinstance(v, int | float) and math.isfinite(v) and 0 <= v <= 1 for v in curve.values())
        try:
            ok = ok and all(float(w) >= 0 for w in curve)
        except ValueError:
            ok = False
        if not ok:
            raise InputFormatError("malformed curve", path=path, field=f"methods[{k}].boundary_band_error",
                                   expected="{band width px: error fraction in [0, 1]}", got=curve)
    return payload


def plot_shapes_benchmark(payload: dict):
    """Fig. 8.4 from ``nyud shapes-benchmark``: band error (%) against band width, per method."""
    figure, ax = _figure(8.0, 5.6)
    for entry in payload["methods"]:
        curve = sorted((float(w), v) for w, v in entry["boundary_band_error"].items())
        params = ", ".join(f"{k}={v:g}" if isinstance(v, int | float) else f"{k}={v}"
                           for k, v in (entry.get("params") or {}).items())
        label = str(entry.get("label") or entry.get("method"))
        ax.plot([w for w, _ in curve], [100 * v for _, v in curve], marker="o",
                label=f"{label} ({params})" if params else label)
    import textwrap

    images = payload.get("images")
    protocol = str(payload.get("protocol", "")) + (f", {images // 2} test shapes" if isinstance(images, int) else "")
    ax.set_title("\n".join(["Shape benchmark (thesis Fig. 8.4)", *textwrap.wrap(protocol, 80)]), fontsize=10)
    ax.set_xlabel("width of the evaluation band (pixels)")
    _integer_axis(ax.xaxis)
    ax.set_ylabel("pixel error in the band (%)")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    # long labels (method + parameters): below the axes, so the plot keeps the full width
    handles, labels = ax.get_legend_handles_labels()
    if handles:
        figure.legend(handles, labels, loc="outside lower center", fontsize="small",
                      ncols=2 if len(labels) > 2 else 1, title="method (parameters)")
    return figure


REAL_FRAME_CAPTION = ("Chapter 8's single-frame pipeline on the real NYU V2 sample frame "
                      "(../shared/anchors/nyu/rcnn-depth-demo-data): planes of section 8.2 coloured by class, "
                      "and the scene boundary of section 8.3.6 seen from above (observed free space and wall "
                      "points; the CCRF-completed room interior outlined). The planes are labelled by the "
                      "hand-written height rules, not a learned classifier: no real training data ships "
                      "here. A picture that it runs, not a score.")
PLANE_COLOURS = {"floor": "#377eb8", "wall": "#984ea3", "ceiling": "#ff7f00", "internal": "#4daf4a"}


def plot_real_frame(folder: str | Path):
    """The real frame through planes, classes and the scene boundary (:data:`REAL_FRAME_CAPTION`)."""
    from matplotlib.patches import Patch

    from nyud.baselines.extent.completion import PLANE_CLASSES
    from nyud.baselines.extent.real_frame import run_real_frame
    from nyud.leaderboard.drawers.common import dim, hex_rgb

    run = run_real_frame(folder)
    image = dim(run.rgb, 0.8).astype(np.float64)
    for plane, k in zip(run.planes.planes, run.classes):
        colour = np.array(hex_rgb(PLANE_COLOURS[PLANE_CLASSES[k]]), np.float64)
        rows, cols = run.planes.rows[plane.points], run.planes.cols[plane.points]
        for dr in (0, 1):          # the planes are found on every 2nd pixel: paint 2 x 2 blocks
            for dc in (0, 1):
                r = np.minimum(rows + dr, image.shape[0] - 1)
                c = np.minimum(cols + dc, image.shape[1] - 1)
                image[r, c] = 0.35 * image[r, c] + 0.65 * colour
    from matplotlib.figure import Figure

    figure = Figure(figsize=(11.0, 4.6), layout="constrained")
    left, right = figure.subplots(1, 2, width_ratios=[1.3, 1.0])
    left.imshow(image.clip(0, 255).astype(np.uint8))
    left.set_axis_off()
    left.set_title(f"planes (section 8.2): {len(run.classes)} found, classes by height rules", fontsize=9)
    observed = run.completion.floor_plan_observed
    top = np.full(observed.shape + (3,), 0.85)
    top[observed == 1] = np.array(hex_rgb("#a6cee3")) / 255
    top[observed == 0] = 0.1
    right.imshow(top, origin="lower", interpolation="nearest")
    right.contour(run.completion.floor_plan.astype(float), levels=[0.5], colors="#e41a1c", linewidths=1.2)
    right.set_title("scene boundary from above (section 8.3.6)", fontsize=9)
    right.set_xticks([])
    right.set_yticks([])
    from matplotlib.lines import Line2D

    handles = [Patch(facecolor=PLANE_COLOURS[name], label=f"{name} plane") for name in PLANE_CLASSES]
    handles += [Patch(facecolor="#a6cee3", label="observed free space"), Patch(facecolor="0.1", label="wall points"),
                Patch(facecolor="0.85", label="unknown"),
                Line2D([0], [0], color="#e41a1c", lw=1.2, label="completed room boundary (CCRF)")]
    figure.legend(handles=handles, loc="outside lower center", ncol=4, fontsize="small", frameon=False)
    figure.suptitle("A real NYU V2 frame through chapter 8's single-frame pipeline", fontsize=10)
    return figure


def write_plots(store, out_dir: str | Path, *, dataset: str | None = None, split: str = "test",
                datasets_root: str | Path | None = None,
                submissions_root: str | Path | None = None,
                figure_8_4: str | Path | None = None, real_frame: str | Path | None = None,
                workers: int = 1, side_tasks: Sequence[Callable[[], Any]] = ()) -> PlotsReport:
    """Draw every plot that has data into ``OUT/<name>@<version>/<plot>.{png,svg}``.

    ``figure_8_4`` (``figure-8.4.json`` of ``nyud shapes-benchmark``) is drawn into
    ``OUT/shapes/shapes-benchmark.{png,svg}`` (the synthetic shapes are no dataset version);
    ``real_frame`` (a folder with the real sample's ``images.png`` and ``depth.png``) into
    ``OUT/real-frame/completion-real-frame.{png,svg}`` (:func:`plot_real_frame`).
    Returns a report with the plots written and, for each plot that was not drawn, why.
    ``workers > 1``: the plots are written, the real frame run and the method drawings drawn
    in that many forked processes (same files, same report). ``side_tasks``: the caller's own
    work (zero-argument callables writing their own files, e.g. the site's dataset statistics),
    run in the same map, after the real frame and before the plots; their outcomes are dropped.
    """
    from nyud.leaderboard import drawings

    out_dir = Path(out_dir)
    report = PlotsReport(dataset=dataset)
    # Planned here, done in one map over `workers` forked processes (see _run_all): each plot
    # written (PNG + SVG), the real frame run, drawn and written, each method drawing drawn.
    # Every item writes its own files and the outcomes come back in plan order, so the files and
    # the report are the same whatever `workers` is.
    tasks: list[Callable[[], Any]] = []
    # what the report lists, in order: ("skipped", name, reason), ("plot", task, name, caption),
    # or ("drawings", name_version, plan, first task)
    layout: list[tuple] = []

    def task(run: Callable[[], Any]) -> int:
        tasks.append(run)
        return len(tasks) - 1

    if figure_8_4 is None:
        layout.append(("skipped", "shapes/shapes-benchmark", "no figure-8.4.json given (`nyud leaderboard "
                       "html --figure-8.4 PATH`; written by `nyud shapes-benchmark`)"))
    else:
        payload = read_figure_84(figure_8_4)   # a malformed report is refused here, before any work
        caption = FIGURE_84_CAPTION + f" Protocol: {payload.get('protocol', 'not stated')}."
        figure = plot_shapes_benchmark(payload)
        layout.append(("plot", task(lambda f=figure: _save(f, out_dir / "shapes" / "shapes-benchmark")),
                       "shapes/shapes-benchmark", caption))
    if real_frame is None:
        layout.append(("skipped", "real-frame/completion-real-frame", "no real frame given (`nyud leaderboard "
                       "html --real-frame DIR`, e.g. ../shared/anchors/nyu/rcnn-depth-demo-data)"))
    else:
        # the longest item (chapter 8's pipeline on the frame, then the drawing): run in a
        # worker, first, while the others draw the rest
        layout.append(("plot", task(lambda: _save(plot_real_frame(real_frame),
                                                  out_dir / "real-frame" / "completion-real-frame",
                                                  suptitle=True)),
                       "real-frame/completion-real-frame", REAL_FRAME_CAPTION))
    for side_task in side_tasks:
        task(side_task)
    versions = dataset_versions(store, dataset=dataset, split=split)
    if not versions:
        layout.append(("skipped", "all plots", "the results store holds no results"
                       + (f" for {dataset}" if dataset else "") + f" on split {split!r}"))
    for name_version, _hash in versions:
        results = store.results(dataset=name_version, split=split)
        folder = out_dir / name_version
        for name, caption, draw in _plans(results, store.per_image):
            # drawn here (some read the results store, whose connection is not for forked
            # processes), written in the workers
            try:
                figure = draw()
            except NoData as reason:
                layout.append(("skipped", f"{name_version}/{name}", str(reason)))
                continue
            layout.append(("plot", task(lambda f=figure, stem=folder / name: _save(f, stem)),
                           f"{name_version}/{name}", caption))
        plan = drawings.plan_drawings(results, folder, datasets_root=datasets_root,
                                      submissions_root=submissions_root, per_image_of=store.per_image)
        first = len(tasks)
        for item in plan:
            if drawings.is_drawing_job(item):
                task(lambda job=item: drawings.render_drawing(job))
        layout.append(("drawings", name_version, plan, first))
    try:
        outcomes = _run_all(tasks, workers)
    finally:
        drawings.release_drawings()
    for entry in layout:
        if entry[0] == "skipped":
            report.skipped.append(entry[1:])
        elif entry[0] == "plot":
            _, index, name, caption = entry
            title, files = outcomes[index]
            report.plots.append(Plot(name, title, caption, files))
        else:
            _, name_version, plan, first = entry
            jobs = sum(1 for item in plan if drawings.is_drawing_job(item))
            drawn, skipped = drawings.collect_drawings(plan, outcomes[first:first + jobs])
            report.plots.extend(drawn)
            report.skipped.extend((f"{name_version}/{n}", why) for n, why in skipped)
    return report


def _save(figure, stem: Path, *, suptitle: bool = False) -> tuple[str, list[Path]]:
    """``(title, files)`` of one figure saved (:func:`save_figure`); the title is its first axes'
    or, with ``suptitle`` (the real frame's), its figure-level title."""
    if suptitle:
        title = figure.texts[0].get_text() if figure.texts else "real frame"
    else:
        title = figure.axes[0].get_title() if figure.axes else ""
    return title, save_figure(figure, stem)


#: the work :func:`_run_all` hands to its forked workers (by index: a closure is not sent
#: through a pipe, the fork gives each worker the parent's copy)
_TASKS: list = []


def _run_task(index: int):
    return _TASKS[index]()


def _run_all(tasks: Sequence[Callable[[], Any]], workers: int) -> list:
    """``[task() for task in tasks]``, in ``workers`` forked processes, outcomes in task order."""
    global _TASKS
    from nyud.leaderboard.drawings import _map_in_processes

    _TASKS = list(tasks)
    try:
        return _map_in_processes(_run_task, range(len(_TASKS)), workers)
    finally:
        _TASKS = []
