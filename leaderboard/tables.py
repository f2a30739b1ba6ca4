"""The thesis's results tables, regenerated from the results store.

Each table is *data*: a :class:`TableSpec` says which task, method names, metric keys and
config filters go into which row and column (:data:`TABLES`). :func:`compute_table` turns a
spec and the stored results into a :class:`Table` of numbers (no formatting);
:mod:`nyud.leaderboard.render` writes it as Markdown, LaTeX and CSV.

Aggregation (one rule for every table)
--------------------------------------
For each cell the candidate results are those of the cell's method and task on the chosen
dataset version and split whose ``config`` matches the column's filter (a missing config key
takes :data:`CONFIG_DEFAULTS`, e.g. ``regions = ground_truth``). The region source is read by
:func:`region_source`: the result's top-level ``regions`` (written by ``nyud score``), else
``config.regions``, spelled ``ground_truth``/``ground-truth`` alike. Of those, the latest recorded
result of each ``split_set`` is taken, and the cell is the mean over split sets; its spread is
the sample standard deviation (``ddof = 1``) over split sets, shown as ``mean ± std`` in the
tables that report it (4.1–4.3: thesis section 4.6, "10 different train/test splits"). Cells
marked ``per_image`` (5.2's "Average Number of Regions") are the mean ± std over images of the
per-image values instead. Fractions are shown in per cent, as in the thesis.

A row with no result at all is left out and named in the table's notes; a row with some cells
missing shows "—" there. Nothing is ever filled in.

Reduced or changed protocols
----------------------------
A result whose ``config.protocol`` says it departs from the protocol (:func:`reduced_protocol`:
anything but ``"full"``; ``nyud baseline fit --set``/``--frames`` and ``nyud reproduce --set``
write ``"reduced/changed: ..."``, the table drivers ``"reduced: ..."``) is used in a cell only
when the method has no full-protocol result for that column; such a cell is marked
:data:`REDUCED_MARK`, is bold only among cells reduced the same way (never beside full-protocol
cells), and the table's notes say what was changed. A table whose
protocol averages several split sets (``TableSpec.protocol_split_sets``: ten for Tables
4.1-4.3) says how many of them each cell averages, so a partial run is never shown as the full one.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

#: config values assumed for results that do not state them
CONFIG_DEFAULTS: dict[str, Any] = {"regions": "ground_truth"}

GT = {"regions": "ground_truth"}
SEG = {"regions": "segmentation"}


@dataclass(frozen=True)
class ColumnSpec:
    """One value column.

    Attributes
    ----------
    header
        Column title; ``group`` is the title spanning several columns (e.g. "Ground Truth").
    metric
        The result's metric key (``metrics[metric]``; ``per_image[frame][metric]`` when
        ``per_image``).
    config
        Config filter: only results whose ``config`` has these values.
    percent
        The metric is a fraction shown in per cent; ``None`` (default): as the task registry
        declares it (the task's ``fraction_keys``).
    per_image
        Mean ± std over the per-image values rather than over split sets.
    best
        ``"max"``/``"min"``: mark the best value of the column (bold), as the thesis does;
        ``"registry"`` (default): the direction the task registry declares for the metric (its
        leaderboard column, else its headline's direction); ``None``: no mark.
    """

    header: str
    metric: str
    group: str = ""
    config: dict[str, Any] = field(default_factory=dict)
    percent: bool | None = None
    per_image: bool = False
    best: str | None = "registry"

    @property
    def title(self) -> str:
        return f"{self.group}: {self.header}" if self.group else self.header


@dataclass(frozen=True)
class RowSpec:
    """One row: its label cells and the method each column reads (``methods[i]`` for column i).

    ``metrics[i]``, when given and not ``None``, replaces column i's metric key for this row
    (Table 8.1 reads both of its rows from one matched-FPR comparison). ``oracle`` rows (methods
    that see the ground truth, e.g. Table 5.2's biased and ground-truth trees) are shown but
    never ranked: no best mark goes to or is taken away by them.
    """

    labels: tuple[str, ...]
    methods: tuple[str, ...]
    metrics: tuple[str | None, ...] = ()
    oracle: bool = False

    def metric(self, index: int, column: ColumnSpec) -> str:
        return (self.metrics[index] if index < len(self.metrics) else None) or column.metric


@dataclass(frozen=True)
class TableSpec:
    """One thesis table."""

    id: str
    title: str
    section: str
    task: str
    label_headers: tuple[str, ...]
    columns: tuple[ColumnSpec, ...]
    rows: tuple[RowSpec, ...]
    show_std: bool = False
    caption: str = ""
    #: row labels shown only among the thesis's numbers (a method the thesis compares with and
    #: nyud does not implement; never a row of ours)
    thesis_only_rows: tuple[tuple[str, ...], ...] = ()
    #: comparable fields this table does NOT split on, because its rows read keys that compare
    #: across them (Table 8.1: ``occupancy``, its score-map row reads the matched-FPR keys)
    joins: tuple[str, ...] = ()
    #: how many split sets the table's protocol averages (Tables 4.1-4.3: the ten random 60/40
    #: splits of thesis section 4.6); a cell over fewer is a partial protocol and is said to be
    protocol_split_sets: int = 1

    def __post_init__(self) -> None:
        object.__setattr__(self, "columns", tuple(resolve_column(self, c) for c in self.columns))

    @property
    def methods(self) -> list[str]:
        seen: dict[str, None] = {}
        for row in self.rows:
            for method in row.methods:
                seen.setdefault(method, None)
        return list(seen)

    @property
    def slug(self) -> str:
        return "table-" + self.id


def resolve_column(spec: TableSpec, column: ColumnSpec) -> ColumnSpec:
    """``column`` with per cent and best direction read from the task registry.

    Raises ``ValueError`` when a metric the table reads is not a result key of its task (the
    registry is the one list of what a task's results hold).
    """
    from dataclasses import replace

    from nyud.metrics.tasks import get_task

    task = get_task(spec.task)
    metrics = {column.metric} | {row.metric(i, column) for row in spec.rows
                                 for i, c in enumerate(spec.columns) if c is column}
    unknown = sorted(m for m in metrics if m not in task.result_keys)
    if unknown:
        raise ValueError(f"Table {spec.id}: {', '.join(unknown)} not a result key of task {task.name!r} "
                         f"({', '.join(task.result_keys)})")
    percent = column.metric in task.fraction_keys if column.percent is None else column.percent
    best = column.best
    if best == "registry":
        declared = {c.key: c.higher_is_better for c in task.columns}
        higher = declared.get(column.metric, task.higher_is_better if column.metric == task.headline else True)
        best = "max" if higher else "min"
    return replace(column, percent=percent, best=best)


def _same(labels: str | tuple[str, ...], method: str, n: int, *, oracle: bool = False) -> RowSpec:
    labels = (labels,) if isinstance(labels, str) else labels
    return RowSpec(labels, (method,) * n, oracle=oracle)


def _unary_crf(label: str, stem: str) -> RowSpec:
    return RowSpec((label,), (f"{stem}-unary", f"{stem}-crf"))


_CLASS_ACC = "class_accuracy"
_UNARY_CRF = (ColumnSpec("Unary Only", _CLASS_ACC), ColumnSpec("CRF", _CLASS_ACC))
#: Tables 4.1-4.3: which classes (the thesis never names NYU V1's 12; nyud's nyuv1 is derived)
_NYUV1 = (" Classes: the results' declared class set; nyud's nyuv1 (12 classes + background) is "
          "derived, the thesis never names its 12 (section 4.6).")

#: every regenerated table of the thesis (numbering as in the thesis)
TABLES: tuple[TableSpec, ...] = (
    TableSpec(
        "4.1", "A comparison of unary appearance terms", "4.6", "semantic", ("Descriptor",), _UNARY_CRF,
        (_unary_crf("RGB-SIFT (S_RGB)", "semantic-rgb-sift-srgb"),
         _unary_crf("RGB-SIFT (S_RGBD)", "semantic-rgb-sift"),
         _unary_crf("Depth-SIFT", "semantic-depth-sift"),
         _unary_crf("Depth-SPIN", "semantic-depth-spin"),
         _unary_crf("RGBD-SIFT", "semantic-rgbd-sift"),
         _unary_crf("RGB-SIFT/D-SPIN", "semantic-rgb-sift-depth-spin")),
        show_std=True,
        caption="Mean per-pixel class accuracy (mean diagonal of the confusion matrix, %), mean ± std "
                "over split sets. All rows use S_RGBD super-pixels apart from the first." + _NYUV1,
        protocol_split_sets=10),
    TableSpec(
        "4.2", "A comparison of location priors", "4.6", "semantic", ("Descriptor",), _UNARY_CRF,
        (_unary_crf("RGB-SIFT", "semantic-rgb-sift-srgb"),
         _unary_crf("RGB-SIFT+2D Priors", "semantic-rgb-sift-2d-prior"),
         _unary_crf("RGBD-SIFT", "semantic-rgbd-sift"),
         _unary_crf("RGBD-SIFT+2D Priors", "semantic-rgbd-sift-2d-prior"),
         _unary_crf("RGBD-SIFT+3D Priors", "semantic-rgbd-sift-3d-prior"),
         _unary_crf("RGBD-SIFT+3D Priors (abs)", "semantic-rgbd-sift-3d-prior-abs")),
        show_std=True,
        caption="Mean per-pixel class accuracy (%), mean ± std over split sets; no spatial "
                "transition potential." + _NYUV1,
        protocol_split_sets=10),
    TableSpec(
        "4.3", "A comparison of spatial transition potentials", "4.6", "semantic", ("Type",),
        (ColumnSpec("CRF", _CLASS_ACC),),
        tuple(_same(label, method, 1) for label, method in (
            ("None", "semantic-rgbd-sift-3d-prior-crf"),
            ("RGB Edges", "semantic-rgbd-sift-3d-prior-crf-rgb-edges"),
            ("Depth Edges", "semantic-rgbd-sift-3d-prior-crf-depth-edges"),
            ("RGB + Depth Edges", "semantic-rgbd-sift-3d-prior-crf-rgb-depth-edges"),
            ("Super-Pixel Edges", "semantic-rgbd-sift-3d-prior-crf-sp-edges"),
            ("Super-Pixel + RGB Edges", "semantic-rgbd-sift-3d-prior-crf-sp-rgb-edges"),
            ("Super-Pixel + Depth Edges", "semantic-rgbd-sift-3d-prior-crf-sp-depth-edges"))),
        show_std=True,
        caption="Mean per-pixel class accuracy (%), mean ± std over split sets; RGBD-SIFT + 3D "
                "prior unaries on S_RGBD super-pixels." + _NYUV1,
        protocol_split_sets=10),
    TableSpec(
        "5.2", "Segmentation results on the testing set (coverage upper bound of region proposals)",
        "5.9.2", "tree", ("Input", "Algorithm"),
        (ColumnSpec("Weighted CUB", "weighted_cub"),
         ColumnSpec("Unweighted CUB", "unweighted_cub"),
         ColumnSpec("Average Number of Regions", "num_regions", percent=False, per_image=True, best=None)),
        tuple(_same(labels, method, 3) for labels, method in (
            (("RGB", "Hoiem et al. [17]"), "proposals-hoiem"),
            (("RGB", "Zhile and Shakhnarovich [34]"), "proposals-zhile-shakhnarovich"),
            (("RGB", "Isola et al."), "proposals-isola"),
            (("RGB+D", "Tree from Greedy Tree Inference"), "proposals-greedy-tree"),
            (("RGB+D", "Gupta et al. [15]"), "proposals-gupta"))) + (
            # nyud's own rows (not in the thesis's Table 5.2, so no thesis numbers beside them)
            _same(("Depth", "Greedy tree, depth features (nyud)"), "proposals-greedy-tree-depth", 3),
            _same(("RGB+D", "UCM tree on nyud's RGB-D boundaries"), "proposals-ucm-rgbd", 3),
            _same(("RGB+D + GT", "Biased UCM tree (oracle)"), "proposals-biased-ucm-rgbd", 3, oracle=True),
            _same(("GT", "Height-1 ground-truth tree (oracle)"), "proposals-gt-height1", 3, oracle=True)),
        caption="Weighted and unweighted coverage upper bound (%) of each proposal tree (task "
                "tree: weighted and unweighted CUB each its own optimal cut) and the number of "
                "regions it proposes per image (mean ± std over images); the thesis prints no "
                "unweighted CUB. The last four rows are nyud's own (the thesis's Table 5.2 has "
                "no such rows): the depth-only greedy tree (thesis Figure 5.3), the UCM tree on "
                "nyud's learned boundaries (a Gupta-style tree, not Gupta et al.'s code), and two "
                "oracles that see the ground truth (the biased tree of section 5.4, the height-1 "
                "ground-truth tree), which are never ranked."),
    TableSpec(
        "5.3", "A comparison of region-feature descriptors on ground truth regions", "5.9.3",
        "region-classes", ("Features",),
        (ColumnSpec("Accuracy", "region_accuracy"),
         ColumnSpec("Conf Matrix Mean Diagonal", "region_class_accuracy")),
        tuple(_same(label, method, 2) for label, method in (
            ("Normal Windows", "region-features-normal-windows"),
            ("Mask-Blurred Windows", "region-features-mask-blurred-windows"),
            ("Masked Windows [13]", "region-features-masked-windows"),
            ("RGBD Features [32]", "region-features-rgbd"),
            ("Sparse Coded Sift + RGBD Features [38]", "region-features-sift-rgbd"),
            ("Unblurred Windows + RGBD Features", "region-features-unblurred-windows-rgbd"),
            ("Mask-Blurred Windows + RGBD Features", "region-features-mask-blurred-windows-rgbd"),
            ("Masked Windows + RGBD Features", "region-features-masked-windows-rgbd"))),
        caption="Semantic class accuracy (%) of ground-truth instance regions from each region "
                "descriptor: per region, and the mean diagonal of the confusion matrix; one "
                "random train/val/test split of equal sizes. Computed by the Table 5.3 driver "
                "(task region-classes), not by nyud score: its results are marked reported."),
    TableSpec(
        "5.4", "Segmentation results (weighted coverage)", "5.9.4", "instance", ("Algorithm",),
        (ColumnSpec("Weighted Coverage", "weighted_coverage"),),
        tuple(_same(label, method, 1) for label, method in (
            ("Greedy Tree Inference", "instance-greedy-rgbd"),
            ("Jia et al. [19]", "instance-jia"),
            ("Global Tree Inference - SEG Trees, SIFT Features", "instance-global-seg-sift"),
            ("Global Tree Inference - SEG Trees, CNN Features", "instance-global-seg-cnn"),
            ("Global Tree Inference - SEG + GT Trees, CNN Features", "instance-global-seg-gt-cnn"),
            ("Global Tree Inference - GT-SEG Trees, CNN Features", "instance-global-gtseg-cnn"))),
        caption="Weighted coverage (%)."),
    TableSpec(
        "5.5", "Evaluating the use of the Coverage Loss", "5.9.4", "instance", ("Loss Function",),
        (ColumnSpec("Weighted Coverage", "weighted_coverage"),),
        (_same("Hamming Loss", "instance-global-seg-cnn-hamming", 1),
         _same("Weighted Coverage Loss", "instance-global-seg-cnn", 1)),
        caption="Weighted coverage (%) of the same model trained with each loss."),
    TableSpec(
        "6.3", "Evaluating subselection models", "6.5.1", "instance", ("Model",),
        (ColumnSpec("Weighted Coverage", "weighted_coverage"),
         ColumnSpec("Unweighted Coverage", "unweighted_coverage"),
         ColumnSpec("Purity", "purity")),
        tuple(_same(label, method, 3) for label, method in (
            ("Tree Cutting, Complete (Section 5.5)", "instance-global-seg-gt-cnn"),
            ("Tree Cutting, Incomplete", "instance-global-seg-gt-cnn-incomplete"),
            ("Subselection Model", "instance-exemplar-subselection"))),
        caption="Coverage and purity (%)."),
    TableSpec(
        "6.4", "Evaluating Pixel and Superpixel Assignment", "6.5.2", "instance", ("Model",),
        (ColumnSpec("Weighted Cov.", "weighted_coverage", group="Input"),
         ColumnSpec("Unweighted Cov.", "unweighted_coverage", group="Input"),
         ColumnSpec("Weighted Cov.", "weighted_coverage", group="Predictions"),
         ColumnSpec("Unweighted Cov.", "unweighted_coverage", group="Predictions")),
        (RowSpec(("Pixels",), ("instance-exemplar-pixels-input",) * 2 + ("instance-exemplar-pixels",) * 2),
         RowSpec(("Superpixels",), ("instance-exemplar-superpixels-input",) * 2
                 + ("instance-exemplar-superpixels",) * 2)),
        caption="Coverage (%) of the stage-2 input regions and of the assigned regions."),
    TableSpec(
        "6.5", "Evaluating exemplar-based models using weighted and unweighted coverage scores",
        "6.5.3", "instance", ("Model",),
        (ColumnSpec("Weighted", "weighted_coverage"), ColumnSpec("Unweighted", "unweighted_coverage")),
        tuple(_same(label, method, 2) for label, method in (
            ("Tree Cutting model: Greedy Inference", "instance-greedy-rgbd"),
            ("Tree Cutting Model: Global Inference", "instance-global-seg-gt-cnn"),
            ("Two-Stage Exemplar Model", "instance-exemplar-two-stage"),
            ("Joint Model, Unary and Agreement Potentials", "instance-exemplar-joint-ua"),
            ("Joint Model, Unary, Agreement and Pairwise Potentials", "instance-exemplar-joint-uap"))),
        caption="Weighted and unweighted coverage (%)."),
    TableSpec(
        "7.3", "Results of the various approaches to support inference", "7.3.1", "support",
        ("Algorithm",),
        (ColumnSpec("Type Agnostic", "support_type_agnostic", group="Ground Truth", config=GT),
         ColumnSpec("Type Aware", "support_type_aware", group="Ground Truth", config=GT),
         ColumnSpec("Type Agnostic", "support_type_agnostic", group="Segmentation", config=SEG),
         ColumnSpec("Type Aware", "support_type_aware", group="Segmentation", config=SEG)),
        tuple(_same(label, method, 4) for label, method in (
            ("Image Plane Rules", "support-image-plane-rules"),
            ("Structure Class Rules", "support-structure-class-rules"),
            ("Support Classifier", "support-classifier"),
            ("Energy Min (LP)", "support-lp"))),
        caption="Support accuracy (%): regions whose support is correctly inferred / labelled "
                "regions, on ground-truth regions and on segmented regions (config regions). "
                "SIFT codes (Table 7.2 A1, Tables 7.3/7.4): OMP, 3 atoms, max-pooled; not the ECCV'12 "
                "code's non-negative lasso (lambda 0.1, Params.m), which measured ~12 CPU s per 640 x 480 "
                "frame at K = 1000 against the 0.3 s feature budget (bench_baselines.py)."),
    TableSpec(
        "7.4", "Predicting structure classes", "7.3.2", "structure", ("Algorithm",),
        (ColumnSpec("G. T.", "structure_accuracy", group="Overall", config=GT),
         ColumnSpec("Seg.", "structure_accuracy", group="Overall", config=SEG),
         ColumnSpec("G. T.", "structure_mean_class_accuracy", group="Mean Class", config=GT),
         ColumnSpec("Seg.", "structure_mean_class_accuracy", group="Mean Class", config=SEG)),
        (_same("Classifier", "structure-classifier", 4), _same("Energy Min (LP)", "structure-lp", 4)),
        caption="Structure-class accuracy (%): overall and mean of the confusion-matrix diagonal. "
                "The thesis prints this table as Figure 7.3."),
    TableSpec(
        "8.1", "Evaluating single frame scene completion", "8.5.2", "completion", ("Algorithm",),
        (ColumnSpec("Accuracy", "completion_accuracy"), ColumnSpec("FPR", "completion_fpr"),
         ColumnSpec("TPR", "completion_tpr")),
        (_same("Visible cells only (no completion)", "completion-visible", 3),
         _same("Support-surface extrusion (ours, after Guo and Hoiem)", "completion-support-extrusion", 3),
         _same("Our method", "completion-ccrf", 3),
         RowSpec(("Support-surface scores (ours), at our method's FPR",), ("completion-support-scores",) * 3,
                 metrics=("completion_scores_accuracy", "completion_scores_fpr", "completion_scores_tpr"))),
        caption="Occupancy accuracy, false-positive and true-positive rates (%) of each method's "
                "binary completion over the evaluated voxels of the camera-aligned grid (task "
                "completion, one result per method). As the thesis thresholds Ruiqi and Hoiem's "
                "heat map at our method's FPR, the last row thresholds our support-surface score "
                "map (completion-support-scores) at completion-ccrf's FPR (`nyud score "
                "--completion-fpr F`; `nyud reproduce` passes F). Ruiqi and Hoiem's method itself "
                "is not implemented by nyud (the support-surface baselines are our own, after "
                "them); it is shown only among the numbers reported in the thesis.",
        thesis_only_rows=(("Ruiqi and Hoiem",),), joins=("occupancy",)),
)

TABLES_BY_ID = {spec.id: spec for spec in TABLES}


def protocol_split_sets_of(method: str) -> int:
    """How many split sets the protocol of ``method``'s table averages (1 outside Tables 4.1-4.3)."""
    return max([spec.protocol_split_sets for spec in TABLES if method in spec.methods], default=1)


@dataclass
class Cell:
    """One computed value (in display units: per cent for fractions)."""

    mean: float
    std: float | None
    n: int
    method: str
    metric: str
    result_ids: tuple[int, ...]
    best: bool = False
    #: the split sets averaged (a column's best is marked only among cells over the same sets)
    split_sets: tuple[str, ...] = ()
    #: what its results change from the protocol (their ``config.protocol``); empty: full protocol
    reduced: tuple[str, ...] = ()


@dataclass
class TableRow:
    labels: tuple[str, ...]
    methods: tuple[str, ...]
    cells: list[Cell | None]


@dataclass
class Table:
    """A computed table: the spec, the dataset it is on, its rows and its notes."""

    spec: TableSpec
    dataset: str | None
    dataset_hash: str | None
    split: str
    rows: list[TableRow]
    missing_methods: list[str]
    notes: list[str]
    #: the thesis's printed numbers of this table (shown beside ours, never mixed in)
    thesis: Any = None
    #: the comparable fields its results share (``(("class_set", "nyu40"),)``): results that
    #: differ in one (:func:`nyud.leaderboard.schema.comparison_key`) are never in one table
    group: tuple = ()

    @property
    def is_empty(self) -> bool:
        return not self.rows

    @property
    def group_label(self) -> str:
        """``"class set nyu40"`` (empty without comparable fields)."""
        from nyud.leaderboard.schema import describe_field

        return ", ".join(describe_field(name, value) for name, value in self.group)

    @property
    def slug(self) -> str:
        """File stem and page anchor: ``table-4.1`` or, per group, ``table-4.1-nyu40``."""
        import re

        from nyud.leaderboard.schema import describe_field

        def word(name, value) -> str:  # a flag by its words ("complete-cuts"), not "True"
            return describe_field(name, value) if isinstance(value, bool) else (
                "unstated" if value is None else str(value))

        parts = [re.sub(r"[^A-Za-z0-9.]+", "-", word(name, value)).strip("-") for name, value in self.group]
        return "-".join([self.spec.slug, *parts])

    def thesis_rows(self) -> list[tuple[tuple[str, ...], list]]:
        """``[(row labels, [ThesisValue | None per column])]`` of the rows the thesis prints."""
        if self.thesis is None or not self.thesis.rows:
            return []
        out = []
        for labels in [row.labels for row in self.spec.rows] + list(self.spec.thesis_only_rows):
            values = [self.thesis.value(labels, column.title) for column in self.spec.columns]
            if any(v is not None for v in values):
                out.append((labels, values))
        return out


def normalise_regions(value: Any) -> Any:
    """One spelling of a region source: ``"ground-truth"``/``"Ground_Truth"`` -> ``"ground_truth"``."""
    if isinstance(value, str):
        return value.strip().lower().replace("-", "_").replace(" ", "_")
    return value


def _parts(result) -> tuple[dict, dict]:
    """``(top-level extra fields, config)`` of a stored result or a result dict."""
    if isinstance(result, dict):
        return result, result.get("config") or {}
    return getattr(result, "extra", None) or {}, result.config or {}


def explicit_region_source(result) -> str | None:
    """The region source a result states (top-level ``regions`` first, then ``config.regions``),
    normalised; ``None`` when it states none."""
    top, config = _parts(result)
    value = top.get("regions", config.get("regions"))
    return None if value is None else normalise_regions(value)


def region_source(result) -> str:
    """The regions a result was scored on: ``"ground_truth"`` (the default) or ``"segmentation"``.

    ``nyud score`` writes it as the top-level ``regions`` key (``"ground-truth"`` or
    ``"segmentation"``); older or hand-made results state it as ``config.regions``. The top-level
    key wins, as it is what the scorer actually used.
    """
    stated = explicit_region_source(result)
    return CONFIG_DEFAULTS["regions"] if stated is None else stated


def _result_matches(result, wanted: dict) -> bool:
    """Does a result's config (with :data:`CONFIG_DEFAULTS` and its region source) match ``wanted``?"""
    _, config = _parts(result)
    effective = {**CONFIG_DEFAULTS, **config, "regions": region_source(result)}
    return all(effective.get(key) == (normalise_regions(value) if key == "regions" else value)
               for key, value in wanted.items())


#: the mark after a cell whose results ran a reduced or changed protocol
REDUCED_MARK = "†"


def reduced_protocol(result) -> str | None:
    """What a result changes from its protocol (its ``config.protocol``), or ``None`` when it ran
    the full protocol (no ``protocol`` key, or ``"full"``)."""
    _, config = _parts(result)
    value = config.get("protocol")
    if value is None or (isinstance(value, str) and value.strip().lower() in ("", "full")):
        return None
    return str(value)


def _latest_per_split_set(results: Iterable) -> list:
    latest: dict[str, Any] = {}
    for result in results:  # results come oldest first: later ones replace earlier ones
        latest[result.split_set] = result
    return [latest[key] for key in sorted(latest)]


def mean_std(values: Sequence[float]) -> tuple[float, float | None]:
    """Mean and sample standard deviation (``ddof = 1``; ``None`` for fewer than 2 values)."""
    array = np.asarray(values, dtype=np.float64)
    if array.size >= 2:
        return float(array.mean()), float(array.std(ddof=1))
    return float(array.mean()), None


def _cell(column: ColumnSpec, method: str, metric: str, candidates: list, per_image_of) -> Cell | None:
    full = [r for r in candidates if reduced_protocol(r) is None]
    # a cell never mixes protocols: full-protocol results when there are any, else the reduced ones
    chosen = _latest_per_split_set(full or candidates)
    if not chosen:
        return None
    if column.per_image:
        values = [v for r in chosen for frame in per_image_of(r.id).values()
                  if isinstance(v := frame.get(metric), int | float) and math.isfinite(v)]
        if not values:  # no per-image values: fall back to the aggregates
            values = [r.metrics[metric] for r in chosen
                      if isinstance(r.metrics.get(metric), int | float)]
    else:
        values = [r.metrics[metric] for r in chosen
                  if isinstance(r.metrics.get(metric), int | float)
                  and math.isfinite(r.metrics[metric])]
    if not values:
        return None
    scale = 100.0 if column.percent else 1.0
    mean, std = mean_std([v * scale for v in values])
    reduced = tuple(dict.fromkeys(note for r in chosen if (note := reduced_protocol(r)) is not None))
    return Cell(mean, std, len(values), method, metric, tuple(r.id for r in chosen),
                split_sets=tuple(sorted(r.split_set for r in chosen)), reduced=reduced)


def comparable_groups(spec: TableSpec, results: Sequence) -> list[tuple[tuple, list]]:
    """The results of ``spec``'s task split by the task's comparable fields (class set, cut type,
    occupancy kind, ...: :func:`nyud.leaderboard.schema.comparison_key`, the region source
    excepted, which the columns' config filters choose), oldest first within each group."""
    from nyud.leaderboard.schema import comparison_key

    groups: dict[tuple, list] = {}
    for result in results:
        if result.task == spec.task:
            key = tuple((f, v) for f, v in comparison_key(result)[3:]
                        if f != "regions" and f not in spec.joins)
            groups.setdefault(key, []).append(result)
    return sorted(groups.items(), key=lambda item: repr(item[0]))


def compute_table(spec: TableSpec, results: Sequence, *, dataset: str | None = None,
                  dataset_hash: str | None = None, split: str = "test", per_image_of=None,
                  group: tuple = ()) -> Table:
    """Fill a table spec from stored results.

    Parameters
    ----------
    spec
        The table.
    results
        :class:`~nyud.leaderboard.store.StoredResult` objects, oldest first, all on one dataset
        version and split (the caller filters).
    per_image_of
        ``result_id -> {frame: {metric: value}}`` (e.g. ``ResultsStore.per_image``), needed only
        by ``per_image`` columns.
    """
    per_image_of = per_image_of or (lambda _id: {})
    by_method: dict[str, list] = {}
    for result in results:
        if result.task == spec.task:
            by_method.setdefault(result.method, []).append(result)
    rows: list[TableRow] = []
    notes: list[str] = []
    missing: list[str] = []
    absent_rows: list[str] = []
    gaps: dict[tuple[int, str], list[str]] = {}
    for row in spec.rows:
        cells = []
        for index, (column, method) in enumerate(zip(spec.columns, row.methods)):
            candidates = [r for r in by_method.get(method, []) if _result_matches(r, column.config)]
            cells.append(_cell(column, method, row.metric(index, column), candidates, per_image_of))
        for method in dict.fromkeys(row.methods):
            if method not in by_method and method not in missing:
                missing.append(method)
        if all(cell is None for cell in cells):
            present = [m for m in dict.fromkeys(row.methods) if m in by_method]
            if present:  # results exist, but none with a value this table shows
                absent_rows.append(f"{' / '.join(row.labels)} ({', '.join(present)})")
            continue
        for index, (method, cell) in enumerate(zip(row.methods, cells)):
            if cell is None and method in by_method:
                gaps.setdefault((index, row.metric(index, spec.columns[index])), []).append(method)
        rows.append(TableRow(row.labels, row.methods, cells))
    for (index, metric), methods in gaps.items():
        column = spec.columns[index]
        filters = "".join(f", {k}={v}" for k, v in column.config.items())
        notes.append(f"Column '{column.title}' (metric '{metric}'{filters}) has no value "
                     f"for: {', '.join(methods)}.")
    unranked = _mark_best(spec, rows)
    if unranked:
        notes.append(f"No best value marked in {', '.join(repr(t) for t in unranked)}: its cells "
                     "average different split sets (compared only over the same sets).")
    if absent_rows:
        notes.insert(0, "Left out, their results have no value for this table's metrics or "
                        f"config filters: {'; '.join(absent_rows)}.")
    if missing:
        notes.insert(0, "No results yet for: " + ", ".join(missing) + ".")
    counts = {cell.n for row in rows for cell, column in zip(row.cells, spec.columns)
              if cell is not None and not column.per_image}
    if counts and counts != {1}:
        notes.append(f"Values are means over {', '.join(map(str, sorted(counts)))} split sets.")
    partial = sorted(n for n in counts if n < spec.protocol_split_sets)
    if partial:
        notes.append(f"PARTIAL PROTOCOL: the protocol averages {spec.protocol_split_sets} split sets; "
                     f"cells here average {', '.join(map(str, partial))} of them (not the full protocol).")
    reduced = {}
    for row in rows:
        for cell in row.cells:
            if cell is not None and cell.reduced:
                reduced.setdefault(cell.method, dict.fromkeys(cell.reduced))
    if reduced:
        said = "; ".join(f"{method}: {' | '.join(changes)}" for method, changes in reduced.items())
        notes.append(f"{REDUCED_MARK} REDUCED/CHANGED PROTOCOL (not comparable with the protocol's results, never "
                     f"marked best beside them): {said}.")
    from nyud.leaderboard.thesis import thesis_table

    if group:
        said = ", ".join(f"{f.replace('_', ' ')} {'not stated' if v is None else v}" for f, v in group)
        notes.append(f"Results with {said} only (results that differ in it are in a table of their own).")
    return Table(spec, dataset, dataset_hash, split, rows, missing, notes, thesis_table(spec.id), group)


def _mark_best(spec: TableSpec, rows: list[TableRow]) -> list[str]:
    """Bold each column's best cell; returns the columns left unmarked because their cells
    average different split sets (a mean over sets is compared only over the same sets)."""
    unranked = []
    oracles = {row.labels for row in spec.rows if row.oracle}
    for index, column in enumerate(spec.columns):
        cells = [row.cells[index] for row in rows
                 if row.cells[index] is not None and row.labels not in oracles]
        # like with like: the full-protocol cells when there are any; reduced ones only among
        # cells reduced the same way
        full = [cell for cell in cells if not cell.reduced]
        cells = full or (cells if len({cell.reduced for cell in cells}) == 1 else [])
        if column.best is None or len(cells) < 2:
            continue
        if len({cell.split_sets for cell in cells if not column.per_image}) > 1:
            unranked.append(column.title)
            continue
        pick = max if column.best == "max" else min
        best = pick(cell.mean for cell in cells)
        for cell in cells:
            cell.best = round(cell.mean, 1) == round(best, 1)
    return unranked


@dataclass
class TablesReport:
    """What :func:`write_tables` wrote."""

    files: list[Path] = field(default_factory=list)
    tables: list[Table] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    def lines(self) -> list[str]:
        return [str(path) for path in self.files] + [f"note: {note}" for note in self.notes]


def dataset_versions(store, *, dataset: str | None = None, split: str = "test") -> list[tuple[str, str]]:
    """``[(NAME@VERSION, content hash)]`` of the stored results (filtered), in first-seen order."""
    seen: dict[str, str] = {}
    for result in store.results(dataset=dataset, split=split):
        seen.setdefault(result.dataset, result.dataset_hash)
    return list(seen.items())


def compute_tables(store, *, dataset: str | None = None, split: str = "test",
                   specs: Sequence[TableSpec] = TABLES) -> list[Table]:
    """Every table for every dataset version in the store (or the one asked for)."""
    tables = []
    for name_version, content_hash in dataset_versions(store, dataset=dataset, split=split):
        results = store.results(dataset=name_version, split=split)
        for spec in specs:
            computed = [compute_table(spec, members, dataset=name_version, dataset_hash=content_hash,
                                      split=split, per_image_of=store.per_image, group=group)
                        for group, members in comparable_groups(spec, results)]
            # a group whose results fill none of the table's cells (e.g. instance results that
            # declare no class set, for a table of class accuracies) makes no table of its own;
            # a table with no results at all is listed once, without a group
            filled = [t for t in computed if not t.is_empty]
            tables += filled or [compute_table(spec, [], dataset=name_version,
                                               dataset_hash=content_hash, split=split,
                                               per_image_of=store.per_image)]
    return tables


def write_tables(store, out_dir: str | Path, *, dataset: str | None = None, split: str = "test",
                 specs: Sequence[TableSpec] = TABLES) -> TablesReport:
    """Write every table as ``OUT/<name>@<version>/table-<id>.{md,tex,csv}`` plus a combined
    ``tables.md`` per dataset version and ``OUT/README.md``."""
    from nyud.io import atomic_write_text
    from nyud.leaderboard import render

    out_dir = Path(out_dir)
    report = TablesReport()
    report.tables = compute_tables(store, dataset=dataset, split=split, specs=specs)
    by_dataset: dict[str, list[Table]] = {}
    for table in report.tables:
        by_dataset.setdefault(table.dataset or "", []).append(table)
    for name_version, tables in by_dataset.items():
        folder = out_dir / name_version
        for table in tables:
            for suffix, text in (("md", render.markdown(table)), ("tex", render.latex(table)),
                                 ("csv", render.csv(table))):
                path = folder / f"{table.slug}.{suffix}"
                atomic_write_text(path, text)
                report.files.append(path)
        combined = folder / "tables.md"
        atomic_write_text(combined, render.markdown_document(tables))
        report.files.append(combined)
        empty = list(dict.fromkeys(t.spec.id for t in tables if t.is_empty))
        if empty:
            report.notes.append(f"{name_version}: no results yet for tables {', '.join(empty)}")
    if not by_dataset:
        report.notes.append("the results store holds no results"
                            + (f" for {dataset}" if dataset else "") + f" on split {split!r}")
    readme = out_dir / "README.md"
    atomic_write_text(readme, render.index_document(by_dataset, report.notes))
    report.files.append(readme)
    return report
