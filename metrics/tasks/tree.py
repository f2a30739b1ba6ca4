"""Task ``tree``: a segmentation tree per frame, scored by its coverage upper bound (thesis 5.9).

Payload, per frame:

- ``<scene_id>/<stem>.png``: the leaf-region map, 16-bit; pixel value ``v >= 1`` is leaf node
  ``v - 1`` of the parent array; 0 is not allowed (the leaves partition the whole image);
- ``<scene_id>/<stem>.tree.npz`` (arrays ``parent``, optional ``stage``) or
  ``<scene_id>/<stem>.tree.json`` (``{"parent": [...], "stage": [...]}``): ``parent[i]`` is the
  parent node of node ``i``, ``-1`` for the single root; ``stage[i]`` the merging stage that
  created node ``i`` (0 for leaves, never decreasing towards the root).

Checked: one root, no cycles, parents in range, strict nesting (every inner node has at least
two children, so no region equals its parent), completeness (no 0 pixel, every leaf has
pixels, only leaves in the map), stages as above.

Metrics (docs/metrics.md): weighted and unweighted CUB (complete cuts; ``--cub-incomplete``),
regions per image (Table 5.2), and with stages, after each merging stage ``s`` (Figure 5.4):

- ``cub_by_stage``: the thesis's Figure 5.4 upper bound, the weighted coverage an oracle reaches
  by grouping the regions of the stage's partition (:func:`oracle_grouping_coverage`; groups need
  not be connected, so it "allows merges across occlusion boundaries", thesis 5.9.1). Merging
  mistakes are final, so it falls with the stages;
- ``tree_cub_by_stage``: the CUB of the tree made of that partition and the coarser nodes
  (:func:`tree_above_stage`): the best cut using only regions of stage ``s`` and coarser;
- ``weighted_coverage_by_stage`` (the partition itself), ``segments_by_stage`` (its regions) and
  ``regions_by_stage`` (the nodes built up to stage ``s``, CUB vs number of regions).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from nyud.metrics.tasks.spec import Column, FrameFile, FrameProblem, Payload, Task, TaskOutput

LEAF_PNG = FrameFile("png", (".png",), "16-bit leaf map, value v = leaf node v - 1, no 0")
TREE_FILE = FrameFile("tree", (".tree.npz", ".tree.json"), "parent array (+ optional stage)")
MAX_NODES = 1 << 20


@dataclass(frozen=True)
class SubmittedTree:
    """A validated submitted tree: the :class:`~nyud.metrics.cub.SegmentationTree` and stages."""

    tree: object
    stage: np.ndarray | None


def _int_vector(value, where: str, key: str, problems: list[str]) -> np.ndarray | None:
    from nyud.metrics.submission import problem

    array = np.asarray(value) if not isinstance(value, np.ndarray) else value
    if isinstance(value, list) and not all(isinstance(v, int) and not isinstance(v, bool) for v in value):
        problems.append(problem("must be a list of integers", where=where, field=key,
                                expected="[int, ...]", got="other values"))
        return None
    if array.ndim != 1 or array.dtype.kind not in "iu" or array.size == 0 or array.size > MAX_NODES:
        problems.append(problem("must be a 1-D integer array of one entry per node", where=where,
                                field=key, expected=f"(R,) integers, 1 <= R <= {MAX_NODES}",
                                got=f"{array.shape} {array.dtype}"))
        return None
    return array.astype(np.int64)


def validate_tree(leaf_png: np.ndarray, parent, stage, where_png: str, where_tree: str) -> SubmittedTree:
    """Check a submitted tree (see the module docstring); every problem listed at once."""
    from nyud.metrics.cub import SegmentationTree
    from nyud.metrics.submission import problem

    problems: list[str] = []
    parent = _int_vector(parent, where_tree, "parent", problems)
    if stage is not None:
        stage = _int_vector(stage, where_tree, "stage", problems)
    if problems:
        raise FrameProblem(problems)
    n = parent.size
    if stage is not None and stage.size != n:
        problems.append(problem("one stage per node", where=where_tree, field="stage",
                                expected=n, got=stage.size))
    bad = np.flatnonzero((parent < -1) | (parent >= n) | (parent == np.arange(n)))
    if bad.size:
        problems.append(problem("parent out of range or a node its own parent", where=where_tree,
                                field=f"parent[{int(bad[0])}]", expected=f"-1 or 0..{n - 1}",
                                got=int(parent[bad[0]])))
        raise FrameProblem(problems)
    roots = np.flatnonzero(parent == -1)
    if roots.size != 1:
        problems.append(problem("a tree has exactly one root (parent -1)", where=where_tree,
                                field="parent", expected="one -1", got=f"{roots.size} roots"))
    children = np.bincount(parent[parent >= 0], minlength=n)
    single = np.flatnonzero(children == 1)
    if single.size:
        problems.append(problem("strict nesting: an inner node has at least two children (a node "
                                "with one child is the same region as it)", where=where_tree,
                                field=f"parent (node {int(single[0])})", expected=">= 2 children",
                                got=f"{single.size} nodes with one child"))
    # the leaf map: v >= 1 is leaf node v - 1, every leaf used
    if leaf_png.size and int(leaf_png.min()) == 0:
        problems.append(problem("the leaves must cover the image (value 0 is not allowed)",
                                where=where_png, expected="values 1..R",
                                got=f"{int(np.count_nonzero(leaf_png == 0))} pixels of 0"))
    is_leaf = children == 0
    used = np.bincount(leaf_png.ravel(), minlength=n + 1)
    if used.size > n + 1 and used[n + 1:].any():
        problems.append(problem("leaf map value beyond the parent array", where=where_png,
                                expected=f"1..{n}", got=int(leaf_png.max())))
    else:
        used_nodes = used[1:n + 1] > 0
        inner_used = np.flatnonzero(used_nodes & ~is_leaf)
        if inner_used.size:
            problems.append(problem("the leaf map names inner nodes (nodes with children)",
                                    where=where_png, expected="leaf nodes only",
                                    got=f"node {int(inner_used[0])} (value {int(inner_used[0]) + 1})"))
        empty = np.flatnonzero(is_leaf & ~used_nodes)
        if empty.size:
            problems.append(problem("every leaf has pixels (completeness)", where=where_png,
                                    expected="each leaf node in the map",
                                    got=f"{empty.size} leaves without pixels, e.g. node {int(empty[0])}"))
    if stage is not None and stage.size == n:
        if np.any(stage < 0) or np.any(stage[is_leaf] != 0):
            problems.append(problem("stages are >= 0, and 0 for leaves", where=where_tree,
                                    field="stage", expected="0 for leaves", got="other values"))
        has_parent = parent >= 0
        down = np.flatnonzero(has_parent & (stage[np.maximum(parent, 0)] < stage))
        if down.size:
            problems.append(problem("stages never decrease towards the root", where=where_tree,
                                    field=f"stage[{int(down[0])}]",
                                    expected=f"<= stage of its parent ({int(stage[parent[down[0]]])})",
                                    got=int(stage[down[0]])))
    if problems:
        raise FrameProblem(problems)
    from nyud.errors import ValidationError

    try:
        tree = SegmentationTree(leaf_png.astype(np.int64) - 1, parent)  # also refuses cycles
    except ValidationError as exc:
        raise FrameProblem([problem(exc.message, where=where_tree, field=exc.field,
                                    expected=exc.expected, got=exc.got)]) from None
    return SubmittedTree(tree, stage)


def read_tree_file(data: bytes, name: str):
    """``(parent, stage | None)`` from a ``.tree.npz`` or ``.tree.json``."""
    from nyud.metrics.submission import problem
    from nyud.metrics.tasks.readers import read_json_object, read_npz

    if name.lower().endswith(".npz"):
        arrays = read_npz(data, name, allowed={"parent": "parent node per node (-1 root)",
                                               "stage": "merge stage per node"},
                          required=("parent",), max_bytes=8 * MAX_NODES)
        return arrays["parent"], arrays.get("stage")
    body = read_json_object(data, name)
    if not isinstance(body, dict) or "parent" not in body or set(body) - {"parent", "stage"}:
        raise FrameProblem([problem('must be {"parent": [...], "stage": [...] (optional)}',
                                    where=name, got=sorted(body) if isinstance(body, dict)
                                    else type(body).__name__)])
    return body["parent"], body.get("stage")


@dataclass(frozen=True)
class StageRow:
    """One image's scores after merging stage ``stage`` (see the module docstring)."""

    stage: int
    oracle_bound: float
    tree_cub: float
    coverage: float
    segments: int
    nodes: int
    #: whether the solver proved ``tree_cub`` optimal (else it is a lower bound)
    optimal: bool = True


def oracle_grouping_coverage(partition: np.ndarray, target: np.ndarray, *, min_labelled: float = 0.5,
                             target_void: int = 0) -> float:
    """Figure 5.4's oracle upper bound of one partition (thesis 5.9.1).

    The oracle groups the regions of ``partition`` by the ground truth: every region joins the
    labelled ground-truth region ``g`` holding most of its labelled pixels, ``argmax_g |r ∩ g|``;
    a region less than ``min_labelled`` labelled stays alone. The score is the weighted coverage
    (eq. 5.15) of that grouping, ``Σ_g |g|/Σ|g| · max_r IoU(g, r)`` over the grouped regions.
    Groups need not be connected (the thesis's bound "allows merges across occlusion
    boundaries"), so only regions that straddle ground-truth regions lower it: a merge across
    a ground-truth edge is a mistake no later grouping undoes.
    """
    from nyud.metrics.coverage import coverage_scores

    _, region = np.unique(np.asarray(partition).ravel(), return_inverse=True)
    gt_ids, gt = np.unique(np.asarray(target).ravel(), return_inverse=True)
    n = int(region.max()) + 1 if region.size else 0
    hist = np.bincount(region * gt_ids.size + gt, minlength=n * gt_ids.size).reshape(n, gt_ids.size)
    labelled = gt_ids != target_void
    if not labelled.any():
        return float("nan")
    lab = hist[:, labelled]
    major = gt_ids[labelled][lab.argmax(axis=1)]
    joins = lab.sum(axis=1) >= min_labelled * np.maximum(hist.sum(axis=1), 1)
    # group id: the ground-truth id for regions that join, a fresh id for regions left alone
    group = np.where(joins, major, major.max() + 1 + np.arange(n)) if n else np.zeros(0, np.int64)
    _, group = np.unique(group, return_inverse=True)
    grouped = (group[region] + 1).reshape(np.shape(target))
    return coverage_scores(grouped, target, target_void=target_void).weighted


def tree_above_stage(tree, stage: np.ndarray, s: int):
    """The tree whose leaves are the regions after stage ``s`` and whose inner nodes are the
    nodes of stage ``> s`` (the nodes of stage ``<= s`` collapse into the region they form).

    Stages never decrease rootwards, so the nodes of stage ``<= s`` form a forest closed under
    descendants; its roots are the partition after stage ``s``.
    """
    from nyud.metrics.cub import SegmentationTree

    low = np.asarray(stage) <= s
    top = _root_map_of(tree, low)  # each low node's highest low ancestor (itself if high)
    keep = top == np.arange(top.size)  # the high nodes and the roots of the low forest
    new_index = np.cumsum(keep) - 1
    parent = tree.parent[keep]
    new_parent = np.where(parent >= 0, new_index[np.maximum(parent, 0)], -1)
    return SegmentationTree(new_index[top[tree.leaf_map]], new_parent)


def _root_map_of(tree, low: np.ndarray) -> np.ndarray:
    """Each node's highest ancestor-or-self inside ``low`` (itself when not in ``low``)."""
    parent = tree.parent
    up = np.where((parent >= 0) & low & low[np.maximum(parent, 0)], parent, np.arange(parent.size))
    while True:
        nxt = up[up]
        if np.array_equal(nxt, up):
            return up
        up = nxt


@dataclass
class TreeAccumulator:
    """CUB (both objectives), regions per image, and per-stage curves; exact merge."""

    cub: object
    regions: list[int] = field(default_factory=list)
    leaves: list[int] = field(default_factory=list)
    #: per image with stages: [StageRow, ...] sorted by stage
    stage_rows: list[list[StageRow]] = field(default_factory=list)

    def merge(self, other: TreeAccumulator) -> TreeAccumulator:
        self.cub.merge(other.cub)
        self.regions += other.regions
        self.leaves += other.leaves
        self.stage_rows += other.stage_rows
        return self


#: curve key -> the StageRow field it averages
STAGE_CURVES = {"cub_by_stage": "oracle_bound", "tree_cub_by_stage": "tree_cub",
                "weighted_coverage_by_stage": "coverage", "segments_by_stage": "segments",
                "regions_by_stage": "nodes"}
STAGE_LOWER_BOUND = "tree_cub_lower_bound_by_stage"


def stage_curves(stage_rows) -> dict[str, dict[str, float]]:
    """Per stage, the mean over images of every :class:`StageRow` field (an image's tree at
    stage ``s`` is its tree after its last stage ``<= s``). A stage where some image's cut was
    not proved optimal has its tree-CUB mean in ``tree_cub_lower_bound_by_stage`` instead of
    ``tree_cub_by_stage`` (as :class:`~nyud.metrics.cub.CUBAccumulator` does for the CUB)."""
    stages = sorted({r.stage for rows in stage_rows for r in rows})
    out: dict[str, dict[str, float]] = {key: {} for key in (*STAGE_CURVES, STAGE_LOWER_BOUND)}
    for s in stages:
        picked = []
        for rows in stage_rows:
            at = [r for r in rows if r.stage <= s]
            if at:
                picked.append(at[-1])
        if not picked:
            continue
        for key, attr in STAGE_CURVES.items():
            if key == "tree_cub_by_stage" and not all(r.optimal for r in picked):
                key = STAGE_LOWER_BOUND
            out[key][str(s)] = math.fsum(getattr(r, attr) for r in picked) / len(picked)
    if not out[STAGE_LOWER_BOUND]:
        del out[STAGE_LOWER_BOUND]
    return out


class TreeTask(Task):
    name = "tree"
    summary = "a segmentation tree per frame: coverage upper bound (Table 5.2, Figure 5.4)"
    order = 30
    headline = "weighted_cub"
    result_keys = ("weighted_cub", "unweighted_cub", "weighted_cub_lower_bound",
                   "unweighted_cub_lower_bound", "num_regions", "num_regions_std", "num_leaves",
                   *STAGE_CURVES, STAGE_LOWER_BOUND)
    count_keys = ("images", "images_not_optimal", "stage_cuts_not_optimal")
    fraction_keys = frozenset({"weighted_cub", "unweighted_cub", "weighted_cub_lower_bound",
                               "unweighted_cub_lower_bound"})
    curve_keys = frozenset((*STAGE_CURVES, STAGE_LOWER_BOUND))
    plots = ("cub-per-stage", "cub-vs-regions", "tree-summary")
    columns = (Column("weighted_cub", "Weighted CUB"), Column("unweighted_cub", "Unweighted CUB"),
               Column("num_regions", "Regions per image", higher_is_better=False))
    comparable_fields = ("cub_complete",)

    def layout(self, ctx):
        return Payload(frame_files=(LEAF_PNG, TREE_FILE))

    def accumulator(self, ctx, options):
        from nyud.metrics.cub import CUBAccumulator

        return TreeAccumulator(CUBAccumulator(complete=options.cub_complete,
                                              time_limit=options.cub_time_limit))

    def score_frame(self, ctx, options, acc, frame):
        from nyud.metrics.coverage import coverage_scores, gt_region_ids
        from nyud.metrics.cub import coverage_upper_bound

        ann = frame.annotation
        png = frame.label_png("png")
        name = frame.member("tree")
        parent, stage = read_tree_file(frame.read(name), name)
        submitted = validate_tree(png, parent, stage, frame.members["png"], name)
        tree = submitted.tree
        if options.region_min_pixels:
            from nyud.regions import region_map

            target, _ = region_map(ann.labels, ann.instances, options.region_min_pixels)
        else:
            target = gt_region_ids(ann.labels, ann.instances)
        w, u = acc.cub.update(tree, target)
        acc.regions.append(tree.num_nodes)
        acc.leaves.append(int(tree.leaves.size))
        out = {"weighted_cub": _num(w.score), "unweighted_cub": _num(u.score),
               "num_regions": tree.num_nodes, "cub_optimal": int(bool(w.optimal and u.optimal))}  # 0/1: results hold numbers
        if submitted.stage is not None and w.gt_ids.size:
            rows = []
            for s in np.unique(submitted.stage).tolist():
                above = tree_above_stage(tree, submitted.stage, s)
                partition = above.leaf_map  # the regions after stage s
                r = coverage_upper_bound(above, target, complete=options.cub_complete,
                                         time_limit=options.stage_time_limit)
                rows.append(StageRow(int(s), oracle_grouping_coverage(partition, target), r.score,
                                     coverage_scores(partition + 1, target).weighted,
                                     int(above.leaves.size), int(np.count_nonzero(submitted.stage <= s)),
                                     bool(r.optimal)))
            acc.stage_rows.append(rows)
            out["cub_by_stage"] = {str(r.stage): r.oracle_bound for r in rows}
            out["tree_cub_by_stage"] = {str(r.stage): r.tree_cub for r in rows if r.optimal}
            out["stage_cuts_not_optimal"] = sum(not r.optimal for r in rows)
        return out

    def finish(self, ctx, options, acc):
        metrics = acc.cub.compute()
        counts = {"images": metrics.pop("images"), "images_not_optimal": metrics.pop("images_not_optimal")}
        if acc.regions:
            metrics["num_regions"] = float(np.mean(acc.regions))
            metrics["num_regions_std"] = float(np.std(acc.regions, ddof=1)) if len(acc.regions) > 1 else 0.0
            metrics["num_leaves"] = float(np.mean(acc.leaves))
        if acc.stage_rows:
            metrics.update(stage_curves(acc.stage_rows))
            counts["stage_cuts_not_optimal"] = sum(not r.optimal for rows in acc.stage_rows
                                                   for r in rows)
        return TaskOutput(metrics, counts, {"cub_complete": options.cub_complete})

    def encode(self, predictions, *, manifest):
        """``FramePrediction.labels`` = the leaf image (leaf node + 1), ``.tree`` =
        ``{"parent": ..., "stage": ...}`` (stage optional)."""
        from nyud.io import npz_bytes
        from nyud.metrics.tasks.semantic import png_bytes

        files = {}
        for fid, p in predictions.items():
            labels = np.asarray(p.labels)
            if labels.size and int(labels.max()) > 65535:
                raise ValueError(f"{fid}: leaf node indices must be < 65535 for a 16-bit PNG "
                                 "(number the leaves first)")
            files[f"{fid}.png"] = png_bytes(labels)
            arrays = {"parent": np.asarray(p.tree["parent"], dtype=np.int64)}
            if p.tree.get("stage") is not None:
                arrays["stage"] = np.asarray(p.tree["stage"], dtype=np.int64)
            files[f"{fid}.tree.npz"] = npz_bytes(arrays)
        return files


def _root_map(tree) -> np.ndarray:
    """``root[i]``: the root above node ``i`` (pointer jumping, O(R log depth))."""
    root = np.where(tree.parent < 0, np.arange(tree.num_nodes), tree.parent)
    while True:
        nxt = root[root]
        if np.array_equal(nxt, root):
            return root
        root = nxt


def _num(value: float):
    return None if value is None or (isinstance(value, float) and math.isnan(value)) else float(value)


TASK = TreeTask()
