"""Task ``completion``: an occupancy grid per frame in the camera-aligned voxel frame (thesis 8.5.2).

Payload: ``<scene_id>/<stem>.npz`` per frame holding one array, ``occupancy`` (bool) or
``scores`` (float in [0, 1]), of shape ``(Z, Y, X) = (128, 96, 128)`` in the voxel frame of
:mod:`nyud.metrics.completion` (registered RGB camera coordinates, x right, y down, z forward,
5 cm voxels, index ``[k, j, i]`` centred at ``(-3.2 + (i + .5) .05, -2.4 + (j + .5) .05,
0.3 + (k + .5) .05)``). The manifest's ``occupancy`` says which: ``"binary"`` (default) or
``"scores"``. The truth is the dataset version's per-frame extras ``completion_occupied`` (bool)
and ``completion_evaluated`` (bool: the cells scored).

Metrics (pooled over the evaluated cells of all frames): accuracy ``(TP + TN) / N``, FPR and
TPR; score maps at threshold 0.5, and with ``--completion-fpr F`` (the binary method's FPR,
Table 8.1) the accuracy at the largest detection set whose FPR is at most ``F``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nyud.metrics.tasks.spec import Column, FrameFile, FrameProblem, Payload, Task, TaskOutput

GRID_NPZ = FrameFile("grid", (".npz",), "occupancy (bool) or scores (float) on the voxel grid")
KINDS = ("binary", "scores")
TRUTH_KEYS = ("completion_occupied", "completion_evaluated")


@dataclass(frozen=True)
class CompletionContext:
    kind: str = "binary"


class CompletionAccumulator:
    """Binary confusion counts or a score histogram, pooled over frames (exact merge)."""

    def __init__(self, kind: str) -> None:
        from nyud.metrics.completion import OccupancyCounts, ScoreHistogram

        self.kind = kind
        self.binary = OccupancyCounts()
        self.scores = ScoreHistogram()

    def merge(self, other: CompletionAccumulator) -> CompletionAccumulator:
        self.binary = self.binary + other.binary
        self.scores.merge(other.scores)
        return self


def _num(v: float):
    return None if v is None or np.isnan(v) else float(v)


def counts_dict(counts, prefix: str = "completion") -> dict:
    return {f"{prefix}_accuracy": _num(counts.accuracy), f"{prefix}_fpr": _num(counts.fpr),
            f"{prefix}_tpr": _num(counts.tpr)}


class CompletionTask(Task):
    name = "completion"
    summary = "occupancy of a camera-aligned voxel grid per frame (Table 8.1)"
    order = 80
    headline = "completion_accuracy"
    result_keys = ("completion_accuracy", "completion_fpr", "completion_tpr",
                   "completion_scores_accuracy", "completion_scores_fpr", "completion_scores_tpr",
                   "completion_scores_threshold")
    count_keys = ("completion_cells", "completion_occupied_cells")
    fraction_keys = frozenset(k for k in result_keys if k != "completion_scores_threshold")
    plots = ("completion-summary", "completion-real-frame")
    columns = (Column("completion_accuracy", "Accuracy"), Column("completion_fpr", "FPR",
                                                                 higher_is_better=False))
    comparable_fields = ("occupancy",)
    manifest_keys = {"occupancy": "binary (default: arrays 'occupancy') | scores (arrays 'scores')"}

    def context(self, manifest, ground_truth, names, options, problems):
        from nyud.metrics.submission import problem

        kind = manifest.get("occupancy", "binary")
        if kind not in KINDS:
            problems.append(problem("unknown occupancy kind", where="manifest.json", field="occupancy",
                                    expected=" | ".join(KINDS), got=kind))
            kind = "binary"
        return CompletionContext(kind)

    def layout(self, ctx):
        return Payload(frame_files=(GRID_NPZ,))

    def accumulator(self, ctx, options):
        return CompletionAccumulator(ctx.kind)

    def score_frame(self, ctx, options, acc, frame):
        from nyud.metrics.completion import GRID_SHAPE, ScoreHistogram, occupancy_counts
        from nyud.metrics.submission import problem
        from nyud.metrics.tasks.readers import read_npz

        truth = _truth(frame)
        name = frame.member("grid")
        key = "occupancy" if ctx.kind == "binary" else "scores"
        arrays = read_npz(frame.read(name), name, allowed={key: f"the {ctx.kind} grid"},
                          required=(key,), max_bytes=8 * int(np.prod(GRID_SHAPE)))
        grid = arrays[key]
        if grid.shape != GRID_SHAPE:
            raise FrameProblem([problem("wrong grid shape", where=name, field=key,
                                        expected=f"(Z, Y, X) = {GRID_SHAPE}", got=grid.shape)])
        occupied, evaluated = truth
        if ctx.kind == "binary":
            if grid.dtype != np.bool_:
                raise FrameProblem([problem("occupancy must be a bool array", where=name, field=key,
                                            expected="bool", got=str(grid.dtype))])
            counts = occupancy_counts(grid, occupied, evaluated)
            acc.binary = acc.binary + counts
            return counts_dict(counts)
        if grid.dtype.kind != "f" or not np.all(np.isfinite(grid)) or grid.size and (
                float(grid.min()) < 0 or float(grid.max()) > 1):
            raise FrameProblem([problem("scores must be finite floats in [0, 1]", where=name,
                                        field=key, expected="float in [0, 1]",
                                        got=f"{grid.dtype}, {np.nanmin(grid) if grid.size else ''}.."
                                            f"{np.nanmax(grid) if grid.size else ''}")])
        hist = ScoreHistogram(acc.scores.bins)
        hist.update(grid, occupied, evaluated)
        acc.scores.merge(hist)
        return counts_dict(hist.counts_at(0.5))

    def finish(self, ctx, options, acc):
        if ctx.kind == "binary":
            counts = acc.binary
            metrics = counts_dict(counts)
        else:
            counts = acc.scores.counts_at(0.5)
            metrics = counts_dict(counts)
            if options.completion_fpr is not None:
                threshold, matched = acc.scores.at_fpr(options.completion_fpr)
                metrics.update(counts_dict(matched, "completion_scores"))
                metrics["completion_scores_threshold"] = threshold if np.isfinite(threshold) else None
        total = counts.tp + counts.fp + counts.tn + counts.fn
        return TaskOutput(metrics, {"completion_cells": total,
                                    "completion_occupied_cells": counts.tp + counts.fn},
                          {"occupancy": ctx.kind})

    def encode(self, predictions, *, manifest):
        from nyud.io import npz_bytes

        files = {}
        kinds = set()
        for fid, p in predictions.items():
            if p.occupancy is not None:
                kinds.add("binary")
                files[f"{fid}.npz"] = npz_bytes({"occupancy": np.asarray(p.occupancy, dtype=bool)})
            else:
                kinds.add("scores")
                files[f"{fid}.npz"] = npz_bytes({"scores": np.asarray(p.scores, dtype=np.float32)})
        if len(kinds) > 1:
            raise ValueError("a completion submission is all binary occupancy or all scores")
        manifest.setdefault("occupancy", kinds.pop() if kinds else "binary")
        return files


def _truth(frame):
    from nyud.metrics.completion import GRID_SHAPE
    from nyud.metrics.submission import problem

    reader = getattr(frame.ground_truth, "read_extras", None)
    extras = reader(frame.frame_id) if reader is not None else {}
    missing = [k for k in TRUTH_KEYS if k not in extras]
    if missing:
        raise FrameProblem([problem("the dataset version has no scene-completion ground truth for "
                                    "this frame (per-frame extras completion_occupied, "
                                    "completion_evaluated)", where=frame.frame_id,
                                    expected=" + ".join(TRUTH_KEYS), got=f"missing {missing}")])
    occupied = np.asarray(extras["completion_occupied"], dtype=bool)
    evaluated = np.asarray(extras["completion_evaluated"], dtype=bool)
    if occupied.shape != GRID_SHAPE or evaluated.shape != GRID_SHAPE:
        raise FrameProblem([problem("the dataset's completion ground truth has the wrong shape",
                                    where=frame.frame_id, expected=GRID_SHAPE,
                                    got=(occupied.shape, evaluated.shape))])
    return occupied, evaluated


TASK = CompletionTask()
