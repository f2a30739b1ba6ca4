"""Scoring a submission against a dataset version's ground truth (``nyud score``).

:func:`score_submission` opens the submission (:mod:`nyud.metrics.submission`), checks its
manifest against the dataset, streams the split's frames through the task's metric accumulator,
and returns a ``nyud.result/1`` record (docs/ARCHITECTURE.md "Submissions and results"). Every
problem found anywhere — manifest, missing/extra/duplicate frames, image size or pixel format,
unreadable PNGs, labels out of range, NaN, malformed JSON, wrong dataset version — is collected
and raised at the end as one :class:`nyud.errors.SubmissionError` whose ``problems`` lists them
all; no result is produced for a submission with problems.

What a task's submission holds and how a frame is scored is the task's own module
(:mod:`nyud.metrics.tasks`, one per task); this module only indexes the submission's files
against the task's payload, streams frames and assembles the result. The ground truth is any
object following :class:`GroundTruth` (a :class:`nyud.store.DatasetVersion`, or an in-memory
stand-in in tests). Frames are scored in
chunks; with ``scheduler`` given, chunks run as dask tasks and their accumulators are merged —
integer counts merge exactly and float lists are summed with ``math.fsum``, so the result equals
the single-process one bit for bit.
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable
from dataclasses import dataclass, field, replace
from datetime import UTC, datetime
from typing import Any, Protocol, runtime_checkable

import numpy as np

from nyud import __version__
from nyud.errors import SubmissionError
from nyud.metrics.options import ScoreOptions
from nyud.metrics.submission import (
    MANIFEST,
    Limits,
    Submission,
    open_submission,
    problem,
    strict_json_loads,
)
from nyud.metrics.tasks import FrameInput, FrameProblem, Payload, Task, get_task

__all__ = ["GroundTruth", "ScoreOptions", "FrameProblem", "score_submission", "submission_digest",
           "RESULT_SCHEMA"]

RESULT_SCHEMA = "nyud.result/1"
MAX_LISTED_PROBLEMS = 200


@runtime_checkable
class GroundTruth(Protocol):
    """What the scorer needs from a dataset version (``nyud.store.DatasetVersion`` has it).

    ``names`` (the vocabulary), ``read_extent(frame_id)`` and ``read_extras(frame_id)`` are
    optional: only the tasks that need them use them.
    """

    name: str
    version: str
    content_hash: str
    frame_ids: list[str]
    splits: dict[str, dict[str, list[str]]]

    def read_annotation(self, frame_id: str): ...


# ------------------------------------------------------------------------------------ chunks
@dataclass
class ChunkResult:
    """What scoring a chunk of frames yields (merged across chunks)."""

    accumulator: Any
    per_image: dict[str, dict] = field(default_factory=dict)
    problems: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)


@dataclass(frozen=True)
class _Job:
    """Everything a chunk needs besides its frames (picklable: shipped to dask workers)."""

    task: Task
    ctx: Any
    options: ScoreOptions


def score_chunk(submission: Submission, ground_truth, job: _Job, frame_ids: list[str],
                json_payloads: dict[str, dict], members: dict[str, dict[str, str]]) -> ChunkResult:
    """Score ``frame_ids`` (a dask task when a scheduler is used)."""
    submission = replace(submission, _zip=None)  # own archive handle: chunks may run in threads
    out = ChunkResult(job.task.accumulator(job.ctx, job.options))
    for fid in frame_ids:
        annotation = ground_truth.read_annotation(fid)
        if annotation is None:
            out.skipped.append(fid)
            continue
        entries = {name: payload[fid] for name, payload in json_payloads.items() if fid in payload}
        frame = FrameInput(fid, annotation, ground_truth, members.get(fid, {}), entries,
                           submission.read)
        try:
            out.per_image[fid] = job.task.score_frame(job.ctx, job.options, out.accumulator, frame)
        except FrameProblem as exc:
            out.problems.extend(exc.problems)
        except SubmissionError as exc:
            out.problems.extend(exc.problems or [str(exc)])
    submission.close()
    return out


def _merge_chunks(job: _Job, chunks: Iterable[ChunkResult]) -> ChunkResult:
    total = ChunkResult(job.task.accumulator(job.ctx, job.options))
    for chunk in chunks:
        total.accumulator.merge(chunk.accumulator)
        total.per_image.update(chunk.per_image)
        total.problems.extend(chunk.problems)
        total.skipped.extend(chunk.skipped)
    return total


# ------------------------------------------------------------------------------------ files
def _index_files(sub: Submission, payload: Payload, frame_ids: list[str], split_label: str,
                 problems: list[str]) -> tuple[dict[str, dict[str, str]], list[str]]:
    """Match the submission's files to the payload: ``{frame_id: {key: member}}`` and the
    JSON files present; missing/extra/duplicate/unexpected files become problems."""
    lower = {fid.lower(): fid for fid in frame_ids}
    # longest suffix first, so that ".tree.npz" is not read as a frame "<stem>.tree" + ".npz"
    suffixes = sorted(((sfx.lower(), f.key) for f in payload.frame_files for sfx in f.suffixes),
                      key=lambda t: -len(t[0]))
    claims: dict[tuple[str, str], list[str]] = {}
    json_present = []
    for name in sorted(sub.files):
        if name == MANIFEST or _ignorable(name):
            continue
        if name in payload.json_files:
            json_present.append(name)
            continue
        low = name.lower()
        match = next(((sfx, key) for sfx, key in suffixes if low.endswith(sfx)), None)
        if match is None:
            problems.append(problem("unexpected file for this task", where=name,
                                    expected=payload.describe(), got=name))
            continue
        stem = low[: -len(match[0])]
        claims.setdefault((stem, match[1]), []).append(name)
    members: dict[str, dict[str, str]] = {}
    for (stem, key), names in sorted(claims.items()):
        fid = lower.get(stem)
        if len(names) > 1:
            problems.append(problem("duplicate frame: several files for one frame",
                                    where=", ".join(sorted(names))))
        if fid is None:
            problems.append(problem("extra frame: not in the split", where=names[0],
                                    expected=f"a frame of {split_label}", got=names[0]))
            continue
        members.setdefault(fid, {})[key] = names[0]
    return members, json_present


def _read_json_payloads(sub: Submission, payload: Payload, present: list[str], expected: set[str],
                        split_label: str, problems: list[str]) -> dict[str, dict]:
    out = {}
    for json_name in payload.json_files:
        if json_name not in present:
            problems.append(problem(f"the submission has no {json_name}", where=str(sub.path)))
            out[json_name] = {}
            continue
        try:
            body = strict_json_loads(sub.read(json_name))
        except SubmissionError as exc:
            problems.extend(f"{json_name}: {p}" for p in (exc.problems or [str(exc)]))
            out[json_name] = {}
            continue
        if not isinstance(body, dict):
            problems.append(problem("must be an object {frame_id: ...}", where=json_name,
                                    got=type(body).__name__))
            out[json_name] = {}
            continue
        for fid in sorted(set(body) - expected):
            problems.append(problem("extra frame: not in the split", where=f"{json_name}: frame {fid}",
                                    expected=f"a frame of {split_label}", got=fid))
        out[json_name] = body
    return out


def submission_digest(sub: Submission) -> str:
    """``sha256:...`` of what was scored.

    A zip: the SHA-256 of the archive's bytes. A folder: the SHA-256 of the listing
    ``"<relative path>\0<sha256 of its bytes>\n"`` of every file, sorted by path (so the same
    files give the same digest wherever the folder lies; ``sha256sum`` of each file and of that
    listing reproduce it).
    """
    digest = hashlib.sha256()
    if sub.kind == "zip":
        with open(sub.path, "rb") as handle:
            for block in iter(lambda: handle.read(1 << 20), b""):
                digest.update(block)
        return "sha256:" + digest.hexdigest()
    for name in sorted(sub.files):
        file_hash = hashlib.sha256()
        with open(sub.path / sub.prefix / name, "rb") as handle:
            for block in iter(lambda: handle.read(1 << 20), b""):
                file_hash.update(block)
        digest.update(f"{name}\0{file_hash.hexdigest()}\n".encode())
    return "sha256:" + digest.hexdigest()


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
        Metric conventions (:class:`ScoreOptions`).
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
    task = get_task(manifest.task)
    if manifest.dataset_name != ground_truth.name or manifest.dataset_version != ground_truth.version:
        problems.append(problem("submission is for another dataset version", where="manifest.json",
                                field="dataset", expected=f"{ground_truth.name}@{ground_truth.version}",
                                got=manifest.dataset))
    split_set = _pick(split_set, manifest.split_set, "default", "split_set", problems)
    split = _pick(split, manifest.split, "test", "split", problems)
    split_label = f"{split_set}/{split}"
    frame_ids = list(ground_truth.splits.get(split_set, {}).get(split, []))
    if split_set not in ground_truth.splits or split not in ground_truth.splits[split_set]:
        available = {s: sorted(parts) for s, parts in ground_truth.splits.items()}
        problems.append(problem("the dataset has no such split", field="split",
                                expected=f"one of {available}", got=split_label))
    names = _dataset_names(ground_truth, frame_ids)
    context_problems: list[str] = []
    ctx = task.context(manifest.raw, ground_truth, names, options, context_problems)
    problems.extend(context_problems)
    payload = task.layout(ctx)
    members, json_present = _index_files(sub, payload, frame_ids, split_label, problems)
    json_payloads = _read_json_payloads(sub, payload, json_present, set(frame_ids), split_label,
                                        problems)
    job = _Job(task, ctx, options)
    if context_problems:  # e.g. no class set: frames cannot be read against it
        _raise(sub, problems)
    chunks = [frame_ids[i:i + options.chunk_size] for i in range(0, len(frame_ids), options.chunk_size)]
    results = _run_chunks(sub, ground_truth, job, chunks, json_payloads, members, scheduler)
    total = _merge_chunks(job, results)
    problems.extend(total.problems)
    if problems:
        _raise(sub, problems)
    output = task.finish(ctx, options, total.accumulator)
    result = {
        "schema": RESULT_SCHEMA,
        "method": manifest.method,
        "config": manifest.config,
        "task": task.name,
        "dataset": {"name": ground_truth.name, "version": ground_truth.version,
                    "content_hash": ground_truth.content_hash},
        "split": split,
        "split_set": split_set,
        "metrics": _finite(output.metrics),
        "per_image": {fid: total.per_image[fid] for fid in frame_ids if fid in total.per_image},
        "nyud_version": __version__,
        "scored_at": datetime.now(UTC).replace(microsecond=0).isoformat().replace("+00:00", "Z"),
        "counts": {"frames": len(total.per_image), **output.counts},
        "frames_scored": len(total.per_image),
        "frames_without_annotation": sorted(total.skipped),
        "options": options.to_dict(),
        "submission": {"path": str(sub.path), "kind": sub.kind, "sha256": submission_digest(sub)},
        "provenance": "scored",
        **output.fields,
    }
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


def _run_chunks(sub, ground_truth, job, chunks, json_payloads, members, scheduler):
    if scheduler is None:
        from nyud.progress import track

        return [score_chunk(sub, ground_truth, job, c, json_payloads, members)
                for c in track(chunks, total=len(chunks), desc=f"scoring {job.task.name}")]
    import dask

    def payloads_of(chunk):  # ship each task only its own frames' predictions
        return {name: {fid: body[fid] for fid in chunk if fid in body}
                for name, body in json_payloads.items()}

    tasks = [dask.delayed(score_chunk)(sub, ground_truth, job, c, payloads_of(c),
                                       {f: members[f] for f in c if f in members}) for c in chunks]
    if "://" in scheduler or scheduler.count(":") == 1:
        from dask.distributed import Client

        with Client(scheduler) as client:
            return list(client.compute(tasks, sync=True))
    return list(dask.compute(*tasks, scheduler=scheduler))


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
