"""Shared validators of submitted predictions: each collects every problem of one frame.

Used by the task modules; each raises one :class:`~nyud.metrics.tasks.spec.FrameProblem` with
all the problems it found (naming the file, frame and field, expected vs got).
"""

from __future__ import annotations

import io
import zipfile
from typing import Any

import numpy as np

from nyud.metrics.submission import is_nan_like, problem, strict_json_loads
from nyud.metrics.tasks.spec import FrameProblem


def check_range(image: np.ndarray, low: int, high: int, where: str, what: str, *,
                meaning: str = "") -> None:
    """Refuse values above ``high`` (images are unsigned, so nothing is below 0)."""
    if image.size and int(image.max()) > high:
        bad = int(np.count_nonzero(image > high))
        raise FrameProblem([problem(f"{what} out of range in {bad} pixels", where=where,
                                    expected=f"{low}..{high}{meaning}", got=int(image.max()))])


def present_ids(segments: np.ndarray) -> set[int]:
    """The non-zero ids of a segmentation image."""
    ids = np.flatnonzero(np.bincount(segments.ravel())) if segments.size else np.zeros(0, int)
    return {int(i) for i in ids if i != 0}


def describe_ids(valid) -> str:
    if isinstance(valid, range):
        return f"{valid.start}..{valid.stop - 1}"
    return f"a region id of the frame's segmentation PNG ({len(valid)} regions)"


def support_rows(entry: Any, where: str, valid, *, duplicates: str = "refuse") -> list[list[int]]:
    """A frame's ``support.json`` rows, every bad row listed (:func:`relation_row_problem`).

    ``duplicates="refuse"``: a second row for one region is a problem; ``"count"`` keeps it
    (ECCV'12 counting).
    """
    from nyud.metrics.support import relation_row_problem

    if not isinstance(entry, list):
        raise FrameProblem([problem("must be a list of [supported, supporter, type] rows",
                                    where=where, got=type(entry).__name__)])
    problems, rows, seen = [], [], set()
    for k, row in enumerate(entry):
        if isinstance(row, list) and any(is_nan_like(v) for v in row):
            why = ("row values must be integers (no NaN)", "", "[int, int, int]")
        else:
            why = relation_row_problem(row, valid_ids=valid)
        if why is not None:
            message, suffix, expected = why
            problems.append(problem(message, where=where, field=f"[{k}]{suffix}", expected=expected,
                                    got=row))
            continue
        if row[0] in seen and duplicates == "refuse":
            problems.append(problem("one prediction per region (duplicates are counted only with "
                                    "--nyu-compat)", where=where, field=f"[{k}]",
                                    expected=f"region {row[0]} once", got="again"))
            continue
        seen.add(row[0])
        rows.append(row)
    if problems:
        raise FrameProblem(problems)
    return rows


def region_class_map(entry: Any, where: str, valid, num_classes: int, what: str) -> dict[int, int]:
    """``{"<region id>": class}`` with classes ``1..num_classes``, every bad entry listed."""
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
                                    expected=describe_ids(valid), got=key))
            continue
        if is_nan_like(value) or not isinstance(value, int) or isinstance(value, bool) \
                or not 1 <= value <= num_classes:
            problems.append(problem(f"{what} must be an integer 1..{num_classes}", where=where,
                                    field=key, expected=f"1..{num_classes}", got=value))
            continue
        out[region] = value
    if problems:
        raise FrameProblem(problems)
    return out


def read_npz(data: bytes, where: str, *, allowed: dict[str, str], required: tuple[str, ...] = (),
             max_bytes: int = 512 * 2**20) -> dict[str, np.ndarray]:
    """The arrays of a submitted ``.npz``, never unpickling (``allow_pickle=False``).

    ``allowed`` maps each accepted array name to its meaning; other names, object arrays,
    missing ``required`` names and arrays larger than ``max_bytes`` are problems.
    """
    try:
        archive = zipfile.ZipFile(io.BytesIO(data))
        names = archive.namelist()
        archive.close()
    except (zipfile.BadZipFile, OSError, EOFError, ValueError) as exc:
        raise FrameProblem([problem(f"not a readable .npz archive ({exc})", where=where)]) from None
    problems = []
    keys = []
    for member in names:
        key = member[:-4] if member.endswith(".npy") else member
        if key not in allowed:
            problems.append(problem("unexpected array in the .npz", where=where, field=key,
                                    expected=" | ".join(allowed), got=key))
        keys.append(key)
    for key in required:
        if key not in keys:
            problems.append(problem("missing array", where=where, field=key,
                                    expected=f"{key}: {allowed[key]}", got="absent"))
    if problems:
        raise FrameProblem(problems)
    out = {}
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as npz:
            for key in keys:
                array = npz[key]
                if array.nbytes > max_bytes:
                    problems.append(problem("array larger than allowed", where=where, field=key,
                                            expected=f"<= {max_bytes} bytes", got=array.nbytes))
                out[key] = array
    except (ValueError, OSError, EOFError, zipfile.BadZipFile, zipfile.LargeZipFile, KeyError) as exc:
        raise FrameProblem([problem(f"unreadable array ({type(exc).__name__}: {exc})",
                                    where=where)]) from None
    if problems:
        raise FrameProblem(problems)
    return out


def read_json_object(data: bytes, where: str) -> Any:
    """A submitted per-frame JSON file (NaN, duplicate keys, deep nesting refused)."""
    from nyud.errors import SubmissionError

    try:
        return strict_json_loads(data)
    except SubmissionError as exc:
        raise FrameProblem([f"{where}: {p}" for p in (exc.problems or [str(exc)])]) from None
