"""Scoring a submission against a dataset version's ground truth (``nyud score``).

:func:`score_submission` opens the submission (:mod:`nyud.metrics.submission`), checks its
manifest against the dataset, streams the split's frames through the task's metric accumulator,
and returns a ``nyud.result/1`` record (docs/ARCHITECTURE.md "Submissions and results"). Every
problem found anywhere — manifest, missing/extra/duplicate frames, image size or pixel format,
unreadable PNGs, labels out of range, NaN, malformed JSON, wrong dataset version — is collected
and raised at the end as one :class:`nyud.errors.SubmissionError` whose ``problems`` lists them
all; no result is produced for a submission with problems.

The ground truth is any object following :class:`GroundTruth` (a
:class:`nyud.store.DatasetVersion`, or an in-memory stand-in in tests). Frames are scored in
chunks; with ``scheduler`` given, chunks run as dask tasks and their accumulators are merged —
integer counts merge exactly and float lists are summed with ``math.fsum``, so the result equals
the single-process one bit for bit.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field, replace
from datetime import UTC, datetime
from typing import Any, Protocol, runtime_checkable

import numpy as np

from nyud import __version__
from nyud.errors import SubmissionError
from nyud.metrics.coverage import CoverageAccumulator, coverage_from_histogram, gt_region_ids
from nyud.metrics.extent import DEFAULT_WIDTHS, BoundaryBandAccumulator, band_counts
from nyud.metrics.overlap import joint_histogram
from nyud.metrics.semantic import SemanticAccumulator, confusion_matrix, scores_from_confusion
from nyud.metrics.structure import (
    StructureAccumulator,
    label_structure_table,
    region_structure_classes,
    structure_confusion,
    structure_dict,
)
from nyud.metrics.submission import (
    JSON_FILES,
    PNG_TASKS,
    Limits,
    Submission,
    decode_label_png,
    is_nan_like,
    open_submission,
    problem,
    strict_json_loads,
)
from nyud.metrics.support import (
    SupportAccumulator,
    relations_from_annotation,
    support_counts,
    transfer_support,
)

RESULT_SCHEMA = "nyud.result/1"
#: accumulator outputs that are counts, reported under "counts" rather than "metrics"
COUNT_KEYS = ("images", "support_labelled", "support_predicted", "support_correct_agnostic",
              "support_correct_aware")
MAX_LISTED_PROBLEMS = 200


@runtime_checkable
class GroundTruth(Protocol):
    """What the scorer needs from a dataset version (``nyud.store.DatasetVersion`` has it).

    ``read_extent(frame_id) -> bool (H, W) | None`` is optional: only the extent task uses it.
    """

    name: str
    version: str
    content_hash: str
    frame_ids: list[str]
    splits: dict[str, dict[str, list[str]]]

    def read_annotation(self, frame_id: str): ...


@dataclass(frozen=True)
class ScoreOptions:
    """Metric conventions (defaults: the NYU reference conventions; docs/metrics.md).

    Attributes
    ----------
    unpredicted
        Semantic and structure: ``"error"`` (default) counts unpredicted pixels/regions as
        wrong; ``"drop"`` skips them (NYU ``eval_seg.m``).
    coverage_convention
        ``"nyu"`` (mean of per-image coverage, unlabelled ignored) or ``"bsds"`` (pooled).
    support_missing
        ``"error"`` (default): labelled regions without a prediction count as wrong;
        ``"drop"``: NYU's Σcorrect / Σpredicted.
    widths
        Boundary-band widths for the extent task.
    min_region_pixels
        Region-size threshold of the ground-truth region numbering (0 = every region; 10 =
        ECCV'12's ``MIN_PIXELS_PER_REGION``).
    structure_mapping
        ``name -> structure class`` overriding :func:`nyud.annotations.vocab.structure_class`.
    chunk_size
        Frames per scoring task.
    """

    unpredicted: str = "error"
    coverage_convention: str = "nyu"
    support_missing: str = "error"
    widths: tuple[int, ...] = DEFAULT_WIDTHS
    min_region_pixels: int = 0
    structure_mapping: dict[str, int] | None = None
    chunk_size: int = 64

    def to_dict(self) -> dict:
        return {"unpredicted": self.unpredicted, "coverage_convention": self.coverage_convention,
                "support_missing": self.support_missing, "widths": list(self.widths),
                "min_region_pixels": self.min_region_pixels,
                "structure_mapping": "custom" if self.structure_mapping else "nyud.annotations.vocab"}


class FrameProblem(Exception):
    """Problems with one frame's prediction (collected, not shown as a traceback)."""

    def __init__(self, problems: list[str]):
        super().__init__("; ".join(problems))
        self.problems = problems


# ------------------------------------------------------------------------------------ tasks
@dataclass
class _Task:
    """Per-task logic: a fresh accumulator, and scoring one frame into it."""

    name: str
    options: ScoreOptions
    num_classes: int = 0
    segmented: bool = False  # support/structure on the submission's own segmentation

    def accumulator(self):
        o = self.options
        if self.name == "semantic":
            return SemanticAccumulator(self.num_classes, unpredicted=o.unpredicted)
        if self.name == "instance":
            return CoverageAccumulator(o.coverage_convention)
        if self.name == "support":
            return SupportAccumulator(missing=o.support_missing)
        if self.name == "structure":
            return StructureAccumulator(unpredicted=o.unpredicted)
        return BoundaryBandAccumulator(o.widths)

    def score(self, acc, fid: str, annotation, prediction, ground_truth) -> dict:
        o = self.options
        if self.name == "semantic":
            _check_range(prediction, 0, self.num_classes, f"{fid}.png", "label")
            conf = confusion_matrix(prediction, annotation.labels, self.num_classes)
            acc.add_confusion(conf)
            # per image: class accuracy over the classes present in this image's ground truth
            return scores_from_confusion(conf, o.unpredicted,
                                         class_mean="present").to_dict(with_confusion=False)
        if self.name == "instance":
            target = gt_region_ids(annotation.labels, annotation.instances)
            if o.min_region_pixels:
                from nyud.regions import region_map

                target, _ = region_map(annotation.labels, annotation.instances, o.min_region_pixels)
            settings = acc.settings
            result = coverage_from_histogram(joint_histogram(target, prediction), settings)
            acc.add(result)
            return result.to_dict()
        if self.name == "extent":
            reader = getattr(ground_truth, "read_extent", None)
            truth = reader(fid) if reader is not None else None
            if truth is None:
                raise FrameProblem([problem("the dataset has no extent ground truth for this frame",
                                            where=fid)])
            _check_range(prediction, 0, 1, f"{fid}.png", "extent value")
            errors, sizes = band_counts(prediction, np.asarray(truth), o.widths)
            acc.add(errors, sizes)
            return {"boundary_band_error": {str(w): (float(e / s) if s else None)
                                            for w, e, s in zip(o.widths, errors, sizes)}}
        if self.name == "support":
            entry, segments = prediction
            gt_rows, regions = relations_from_annotation(annotation, is_floor=_floor_test(o),
                                                         min_pixels=o.min_region_pixels)
            if segments is not None:  # segmented regions: transfer the GT (section 7.3.1)
                gt_rows = transfer_support(gt_rows, regions, segments)
                valid = _present_ids(segments)
            else:
                valid = range(1, int(regions.max()) + 1 if regions.size else 1)
            rows = _support_rows(entry, fid, valid)
            counts = support_counts(rows, gt_rows)
            acc.add(counts)
            d = counts.to_dict(o.support_missing)
            return {"support_type_agnostic": d["support_type_agnostic"],
                    "support_type_aware": d["support_type_aware"]}
        # structure
        from nyud.regions import region_map

        entry, segments = prediction
        lut = label_structure_table(annotation.names, o.structure_mapping)
        if segments is None:
            regions, _ = region_map(annotation.labels, annotation.instances, o.min_region_pixels)
            valid = range(1, int(regions.max()) + 1 if regions.size else 1)
        else:
            regions, valid = segments, _present_ids(segments)
        # a region's truth: the majority structure class of its pixels' labels
        truth = region_structure_classes(regions, annotation.labels, lut)
        pred = _structure_map(entry, fid, valid)
        conf = structure_confusion(pred, truth)
        acc.add_confusion(conf)
        # per image: mean class accuracy over the structure classes the image has (as semantic)
        return structure_dict(scores_from_confusion(conf, o.unpredicted, class_mean="present"),
                              with_confusion=False)


def _present_ids(segments: np.ndarray) -> set[int]:
    ids = np.flatnonzero(np.bincount(segments.ravel())) if segments.size else np.zeros(0, int)
    return {int(i) for i in ids if i != 0}


def _floor_test(options: ScoreOptions) -> Callable[[str], bool]:
    from nyud.metrics.structure import structure_class_of

    return lambda name: structure_class_of(name, options.structure_mapping) == 1


def _check_range(image: np.ndarray, low: int, high: int, fid: str, what: str) -> None:
    if image.size and int(image.max()) > high:
        bad = int(np.count_nonzero(image > high))
        raise FrameProblem([problem(f"{what} out of range in {bad} pixels", where=fid,
                                    expected=f"{low}..{high}", got=int(image.max()))])


def _describe(valid) -> str:
    if isinstance(valid, range):
        return f"{valid.start}..{valid.stop - 1}"
    return f"a region id of the frame's segmentation PNG ({len(valid)} regions)"


def _support_rows(entry: Any, fid: str, valid) -> list[list[int]]:
    where = f"support.json: frame {fid}"
    if not isinstance(entry, list):
        raise FrameProblem([problem("must be a list of [supported, supporter, type] rows",
                                    where=where, got=type(entry).__name__)])
    problems, rows, seen = [], [], set()
    for k, row in enumerate(entry):
        if not (isinstance(row, list) and len(row) == 3):
            problems.append(problem("a row is [supported, supporter, type]", where=where,
                                    field=f"[{k}]", got=row))
            continue
        if any(is_nan_like(v) for v in row) or not all(
                isinstance(v, int) and not isinstance(v, bool) for v in row):
            problems.append(problem("row values must be integers (no NaN)", where=where,
                                    field=f"[{k}]", got=row))
            continue
        a, b, t = row
        if a not in valid:
            problems.append(problem("supported region id out of range", where=where, field=f"[{k}][0]",
                                    expected=_describe(valid), got=a))
        elif b not in (-1, 0) and b not in valid:
            problems.append(problem("supporter out of range (-1 hidden floor, 0 floor row)", where=where,
                                    field=f"[{k}][1]", expected=f"-1, 0 or {_describe(valid)}", got=b))
        elif (b == 0) != (t == 0) or t not in (0, 1, 2):
            problems.append(problem("type must be 1 or 2, and 0 exactly for floor rows [id, 0, 0]",
                                    where=where, field=f"[{k}][2]", expected="1 | 2 (0 with supporter 0)",
                                    got=row))
        elif a == b:
            problems.append(problem("a region cannot support itself", where=where, field=f"[{k}]", got=row))
        elif a in seen:
            problems.append(problem("one prediction per region", where=where, field=f"[{k}]",
                                    expected=f"region {a} once", got="again"))
        else:
            seen.add(a)
            rows.append(row)
    if problems:
        raise FrameProblem(problems)
    return rows


def _structure_map(entry: Any, fid: str, valid) -> dict[int, int]:
    where = f"structure.json: frame {fid}"
    if not isinstance(entry, dict):
        raise FrameProblem([problem('must be an object {"<region id>": class}', where=where,
                                    got=type(entry).__name__)])
    problems, out = [], {}
    for key, value in entry.items():
        try:
            region = int(key)
        except ValueError:
            region = None
        if region is None or str(region) != key.strip() or region not in valid:
            problems.append(problem("region id out of range", where=where, field=key,
                                    expected=_describe(valid), got=key))
            continue
        if is_nan_like(value) or not isinstance(value, int) or isinstance(value, bool) \
                or not 1 <= value <= 4:
            problems.append(problem("structure class must be an integer 1..4", where=where,
                                    field=key, expected="1 | 2 | 3 | 4", got=value))
            continue
        out[region] = value
    if problems:
        raise FrameProblem(problems)
    return out


# ------------------------------------------------------------------------------------ chunks
@dataclass
class ChunkResult:
    """What scoring a chunk of frames yields (merged across chunks)."""

    accumulator: Any
    per_image: dict[str, dict] = field(default_factory=dict)
    problems: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)


def score_chunk(submission: Submission, ground_truth, task: _Task, frame_ids: list[str],
                json_payload: dict | None, png_names: dict[str, str]) -> ChunkResult:
    """Score ``frame_ids`` (a dask task when a scheduler is used)."""
    submission = replace(submission, _zip=None)  # own archive handle: chunks may run in threads
    out = ChunkResult(task.accumulator())
    for fid in frame_ids:
        annotation = ground_truth.read_annotation(fid)
        if annotation is None:
            out.skipped.append(fid)
            continue
        try:
            if task.name in PNG_TASKS:
                name = png_names.get(fid)
                if name is None:
                    raise FrameProblem([problem("missing prediction", where=f"{fid}.png")])
                image, problems = decode_label_png(submission.read(name), where=name,
                                                   shape=annotation.shape)
                if problems:
                    raise FrameProblem(problems)
                prediction = image
            else:
                if fid not in json_payload:
                    raise FrameProblem([problem("missing prediction", where=f"{JSON_FILES[task.name]}: frame {fid}")])
                segments = None
                if task.segmented:
                    name = png_names.get(fid)
                    if name is None:
                        raise FrameProblem([problem("missing segmentation (manifest regions: "
                                                    "segmentation)", where=f"{fid}.png")])
                    segments, problems = decode_label_png(submission.read(name), where=name,
                                                          shape=annotation.shape)
                    if problems:
                        raise FrameProblem(problems)
                prediction = (json_payload[fid], segments)
            out.per_image[fid] = task.score(out.accumulator, fid, annotation, prediction, ground_truth)
        except FrameProblem as exc:
            out.problems.extend(exc.problems)
        except SubmissionError as exc:
            out.problems.extend(exc.problems or [str(exc)])
    submission.close()
    return out


def _merge_chunks(task: _Task, chunks: Iterable[ChunkResult]) -> ChunkResult:
    total = ChunkResult(task.accumulator())
    for chunk in chunks:
        total.accumulator.merge(chunk.accumulator)
        total.per_image.update(chunk.per_image)
        total.problems.extend(chunk.problems)
        total.skipped.extend(chunk.skipped)
    return total


# ------------------------------------------------------------------------------------ scoring
def score_submission(path, ground_truth: GroundTruth, *, split: str | None = None,
                     split_set: str | None = None, options: ScoreOptions | None = None,
                     scheduler: str | None = None, limits: Limits | None = None) -> dict:
    """Score a submission folder or zip against ``ground_truth``; returns the result record.

    Parameters
    ----------
    path
        The submission (folder or zip; never modified).
    ground_truth
        A :class:`GroundTruth` (e.g. ``DatasetStore(root).open(name, version)``).
    split, split_set
        Which frames; default the manifest's, else ``"test"`` of ``"default"``. Given and
        different from the manifest's, it is a problem.
    options
        Metric conventions.
    scheduler
        None (one process), a dask scheduler name (``"threads"``, ``"processes"``,
        ``"synchronous"``) or a dask.distributed address (``tcp://host:8786``).

    Raises
    ------
    SubmissionError
        With ``problems`` listing every problem found.
    """
    options = options or ScoreOptions()
    sub = open_submission(path, limits=limits or Limits())
    problems = list(sub.problems)
    manifest = sub.manifest
    if manifest is None:
        _raise(sub, problems)
    task_name = manifest.task
    if manifest.dataset_name != ground_truth.name or manifest.dataset_version != ground_truth.version:
        problems.append(problem("submission is for another dataset version", where="manifest.json",
                                field="dataset", expected=f"{ground_truth.name}@{ground_truth.version}",
                                got=manifest.dataset))
    split_set = _pick(split_set, manifest.split_set, "default", "split_set", problems)
    split = _pick(split, manifest.split, "test", "split", problems)
    frame_ids = list(ground_truth.splits.get(split_set, {}).get(split, []))
    if split_set not in ground_truth.splits or split not in ground_truth.splits[split_set]:
        available = {s: sorted(parts) for s, parts in ground_truth.splits.items()}
        problems.append(problem("the dataset has no such split", field="split",
                                expected=f"one of {available}", got=f"{split_set}/{split}"))
    names = _dataset_names(ground_truth, frame_ids)
    regions_kind = manifest.raw.get("regions", "ground-truth")
    if task_name in JSON_FILES and regions_kind not in ("ground-truth", "segmentation"):
        problems.append(problem("unknown region source", where="manifest.json", field="regions",
                                expected="ground-truth | segmentation", got=regions_kind))
    segmented = task_name in JSON_FILES and regions_kind == "segmentation"
    task = _Task(task_name, options, len(names), segmented)
    expected = set(frame_ids)
    png_names: dict[str, str] = {}
    json_payload: dict | None = None
    if task_name in PNG_TASKS or segmented:
        lower = {fid.lower(): fid for fid in frame_ids}
        for key, members in sorted(sub.png_frames.items()):
            fid = lower.get(key)
            if len(members) > 1:
                problems.append(problem("duplicate frame: several files for one frame",
                                        where=", ".join(sorted(members))))
            if fid is None:
                problems.append(problem("extra frame: not in the split", where=members[0],
                                        expected=f"a frame of {split_set}/{split}", got=members[0][:-4]))
                continue
            png_names[fid] = members[0]
        other = [n for n in sub.files if not n.lower().endswith(".png") and n != "manifest.json"
                 and not _ignorable(n)]
    if task_name not in PNG_TASKS:
        json_name = JSON_FILES[task_name]
        json_payload = _read_json_payload(sub, json_name, expected, split_set, split, problems)
        other = [n for n in sub.files if n not in ("manifest.json", json_name) and not _ignorable(n)
                 and not (segmented and n.lower().endswith(".png"))]
    for name in sorted(other):
        problems.append(problem("unexpected file for this task", where=name,
                                expected=_expected_files(task_name), got=name))
    if json_payload is None and task_name not in PNG_TASKS:
        json_payload = {}
    chunks = [frame_ids[i:i + options.chunk_size] for i in range(0, len(frame_ids), options.chunk_size)]
    results = _run_chunks(sub, ground_truth, task, chunks, json_payload, png_names, scheduler)
    total = _merge_chunks(task, results)
    problems.extend(total.problems)
    if problems:
        _raise(sub, problems)
    metrics = _finite(_aggregate(task, total.accumulator))
    # integer counts go beside the metrics, so that leaderboards show only scores
    counts = {key: metrics.pop(key) for key in COUNT_KEYS if key in metrics}
    if task_name == "semantic":
        metrics["class_names"] = list(names)
    result = {
        "schema": RESULT_SCHEMA,
        "method": manifest.method,
        "config": manifest.config,
        "task": task_name,
        "dataset": {"name": ground_truth.name, "version": ground_truth.version,
                    "content_hash": ground_truth.content_hash},
        "split": split,
        "split_set": split_set,
        "metrics": metrics,
        "per_image": {fid: total.per_image[fid] for fid in frame_ids if fid in total.per_image},
        "nyud_version": __version__,
        "scored_at": datetime.now(UTC).replace(microsecond=0).isoformat().replace("+00:00", "Z"),
        "counts": {"frames": len(total.per_image), **counts},
        "frames_scored": len(total.per_image),
        "frames_without_annotation": sorted(total.skipped),
        "options": options.to_dict(),
        "submission": {"path": str(sub.path), "kind": sub.kind},
    }
    if task_name in JSON_FILES:
        result["regions"] = "segmentation" if segmented else "ground-truth"
    return result


def _pick(given: str | None, manifest_value: str | None, default: str, key: str,
          problems: list[str]) -> str:
    if given and manifest_value and given != manifest_value:
        problems.append(problem(f"the manifest is for another {key}", where="manifest.json", field=key,
                                expected=given, got=manifest_value))
    return given or manifest_value or default


def _dataset_names(ground_truth, frame_ids: list[str]) -> tuple[str, ...]:
    names = getattr(ground_truth, "names", None)
    if names:
        return tuple(names)
    for fid in frame_ids:
        ann = ground_truth.read_annotation(fid)
        if ann is not None:
            return tuple(ann.names)
    return ()


def _ignorable(name: str) -> bool:
    base = name.rsplit("/", 1)[-1]
    return base.startswith(".") or base.lower() in {"readme", "readme.md", "readme.txt", "license",
                                                    "license.txt"} or name.startswith("__MACOSX/")


def _expected_files(task: str) -> str:
    if task in PNG_TASKS:
        return "manifest.json and <scene_id>/<depth stem>.png per frame"
    return f"manifest.json and {JSON_FILES[task]}"


def _read_json_payload(sub: Submission, json_name: str, expected: set[str], split_set: str,
                       split: str, problems: list[str]) -> dict | None:
    if json_name not in sub.files:
        problems.append(problem(f"the submission has no {json_name}", where=str(sub.path)))
        return None
    try:
        payload = strict_json_loads(sub.read(json_name))
    except SubmissionError as exc:
        problems.extend(f"{json_name}: {p}" for p in (exc.problems or [str(exc)]))
        return None
    if not isinstance(payload, dict):
        problems.append(problem("must be an object {frame_id: ...}", where=json_name,
                                got=type(payload).__name__))
        return None
    for fid in sorted(set(payload) - expected):
        problems.append(problem("extra frame: not in the split", where=f"{json_name}: frame {fid}",
                                expected=f"a frame of {split_set}/{split}", got=fid))
    return payload


def _run_chunks(sub, ground_truth, task, chunks, json_payload, png_names, scheduler):
    if scheduler is None:
        from nyud.progress import track

        return [score_chunk(sub, ground_truth, task, c, json_payload, png_names)
                for c in track(chunks, total=len(chunks), desc=f"scoring {task.name}")]
    import dask

    def payload_of(chunk):  # ship each task only its own frames' predictions
        if json_payload is None:
            return None
        return {fid: json_payload[fid] for fid in chunk if fid in json_payload}

    tasks = [dask.delayed(score_chunk)(sub, ground_truth, task, c, payload_of(c),
                                       {f: png_names[f] for f in c if f in png_names}) for c in chunks]
    if "://" in scheduler or scheduler.count(":") == 1:
        from dask.distributed import Client

        with Client(scheduler) as client:
            return list(client.compute(tasks, sync=True))
    return list(dask.compute(*tasks, scheduler=scheduler))


def _aggregate(task: _Task, acc) -> dict:
    out = acc.compute()
    return out.to_dict() if task.name == "semantic" else out


def _finite(metrics: dict) -> dict:
    """Drop undefined (None/NaN) aggregates and curve points: the result schema wants numbers."""
    out = {}
    for key, value in metrics.items():
        if value is None or (isinstance(value, float) and not np.isfinite(value)):
            continue
        if isinstance(value, dict):
            value = {k: v for k, v in value.items() if v is not None and np.isfinite(v)}
            if not value:
                continue
        out[key] = value
    return out


def _raise(sub: Submission, problems: list[str]) -> None:
    sub.close()
    shown = problems[:MAX_LISTED_PROBLEMS]
    more = len(problems) - len(shown)
    lines = "\n".join(f"  - {p}" for p in shown) + (f"\n  ... and {more} more" if more else "")
    raise SubmissionError(f"{len(problems)} problem{'s' if len(problems) != 1 else ''} in the "
                          f"submission:\n{lines}", path=sub.path, problems=problems)

