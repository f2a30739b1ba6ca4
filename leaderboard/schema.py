"""The scored-result record (``"nyud.result/1"``) and its validation.

A result is what ``nyud score`` writes (docs/ARCHITECTURE.md, "Submissions and results")::

    {"schema": "nyud.result/1", "method": "support-lp", "config": {...}, "task": "support",
     "dataset": {"name": "synthetic", "version": "1.0.0", "content_hash": "..."},
     "split": "test", "split_set": "default",
     "metrics": {"support_type_agnostic": 0.71, "support_type_aware": 0.55},
     "per_image": {"<frame_id>": {"support_type_agnostic": 0.8}},
     "nyud_version": "0.1.0", "scored_at": "2026-01-01T00:00:00Z"}

:func:`validate_result` checks every field and raises one
:class:`~nyud.errors.ValidationError` naming the first bad field (dotted, e.g.
``dataset.content_hash`` or ``metrics.confusion``) with what was expected and what was found.
It returns a normalised copy (``split_set`` defaulted to ``"default"``, ``config`` to ``{}``),
never modifying its input.
"""

from __future__ import annotations

import copy
import math
from datetime import datetime
from typing import Any

from nyud.errors import ValidationError
from nyud.metrics.tasks import all_tasks, task_names

SCHEMA = "nyud.result/1"
#: the tasks (the one registry, :mod:`nyud.metrics.tasks`)
TASKS = task_names()

#: metric keys whose aggregate value is a fraction in [0, 1] (declared by each task)
FRACTION_METRICS = frozenset().union(*(t.fraction_keys for t in all_tasks()))
#: metric keys holding a list of per-class values (NaN/None allowed for absent classes)
LIST_METRICS = frozenset().union(*(t.list_keys for t in all_tasks()))
#: metric keys holding a dict ``str(x) -> value`` (band width, merging stage, ...)
CURVE_METRICS = frozenset().union(*(t.curve_keys for t in all_tasks()))
#: the square confusion matrix (rows: ground truth, columns: prediction; counts)
MATRIX_METRICS = frozenset({"confusion"})
#: how a result came to be: computed by ``nyud score`` (and recorded, or re-scored to the same
#: numbers) or typed in / copied from elsewhere
PROVENANCES = ("scored", "reported")


def _fail(message: str, field: str, expected: Any, got: Any, source: Any) -> None:
    raise ValidationError(message, path=source, field=field, expected=expected, got=_short(got))


def _short(value: Any) -> Any:
    text = repr(value)
    return value if len(text) <= 80 else text[:77] + "..."


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _finite_number(value: Any) -> bool:
    return _is_number(value) and math.isfinite(value)


def _check_str(result: dict, key: str, source: Any, *, prefix: str = "") -> str:
    value = result.get(key)
    if not isinstance(value, str) or not value.strip():
        _fail("missing or empty", prefix + key, "a non-empty string", value, source)
    return value


def validate_result(result: Any, *, source: Any = None) -> dict:
    """Check a result record against the ``nyud.result/1`` schema.

    Parameters
    ----------
    result
        The parsed JSON object.
    source
        Where it came from (a file path), named in error messages.

    Returns
    -------
    dict
        A normalised deep copy: ``split_set`` defaults to ``"default"``, ``config`` and
        ``per_image`` to ``{}``, ``provenance`` to ``"reported"`` (a result is "scored" only when
        ``nyud score`` computed it, see :data:`PROVENANCES`).

    Raises
    ------
    ValidationError
        Naming the first offending field, e.g. ``field 'metrics.support_type_aware'``.
    """
    if not isinstance(result, dict):
        _fail("a result must be a JSON object", "(top level)", "object", type(result).__name__, source)
    result = copy.deepcopy(result)
    if result.get("schema") != SCHEMA:
        _fail("unknown result schema", "schema", SCHEMA, result.get("schema"), source)
    _check_str(result, "method", source)
    task = result.get("task")
    if task not in TASKS:
        _fail("unknown task", "task", " | ".join(TASKS), task, source)
    config = result.setdefault("config", {})
    if not isinstance(config, dict):
        _fail("config must be an object", "config", "object", type(config).__name__, source)
    dataset = result.get("dataset")
    if not isinstance(dataset, dict):
        _fail("dataset must be an object", "dataset", "{name, version, content_hash}", dataset, source)
    for key in ("name", "version", "content_hash"):
        _check_str(dataset, key, source, prefix="dataset.")
    _check_str(result, "split", source)
    result.setdefault("split_set", "default")
    _check_str(result, "split_set", source)
    _check_str(result, "nyud_version", source)
    scored_at = _check_str(result, "scored_at", source)
    try:
        datetime.fromisoformat(scored_at.replace("Z", "+00:00"))
    except ValueError:
        _fail("not an ISO-8601 time", "scored_at", "e.g. 2026-01-01T12:00:00Z", scored_at, source)
    provenance = result.setdefault("provenance", "reported")
    if provenance not in PROVENANCES:
        _fail("unknown provenance", "provenance", " | ".join(PROVENANCES), provenance, source)
    metrics = result.get("metrics")
    if not isinstance(metrics, dict) or not metrics:
        _fail("metrics must be a non-empty object", "metrics", "{key: value, ...}", metrics, source)
    for key, value in metrics.items():
        _check_metric(key, value, source)
    per_image = result.setdefault("per_image", {})
    if not isinstance(per_image, dict):
        _fail("per_image must be an object", "per_image", "{frame_id: {key: value}}", type(per_image).__name__, source)
    for frame_id, values in per_image.items():
        if not isinstance(values, dict):
            _fail("per-image metrics must be an object", f"per_image.{frame_id}", "{key: number}", values, source)
        for key, value in values.items():
            if value is not None and not _is_number(value) and not isinstance(value, list | dict):
                _fail("per-image metric must be a number", f"per_image.{frame_id}.{key}", "number", value, source)
    return result


def _check_metric(key: str, value: Any, source: Any) -> None:
    field = f"metrics.{key}"
    if key in LIST_METRICS:
        if not isinstance(value, list) or not all(v is None or _is_number(v) for v in value):
            _fail("must be a list of numbers (null for absent classes)", field, "[number, ...]", value, source)
    elif key in MATRIX_METRICS:
        if (not isinstance(value, list) or not value
                or not all(isinstance(row, list) and len(row) == len(value) for row in value)
                or not all(_finite_number(v) and v >= 0 for row in value for v in row)):
            _fail("must be a square matrix of non-negative counts", field, "K x K list of lists", value, source)
    elif key in CURVE_METRICS:
        if not isinstance(value, dict) and not isinstance(value, list):
            _fail("must map x (band width / stage) to a value", field, "{x: number} or [number, ...]", value, source)
        items = value.values() if isinstance(value, dict) else value
        if not all(v is None or _finite_number(v) for v in items):
            _fail("curve values must be finite numbers (null where undefined)", field,
                  "finite numbers or null", value, source)
        if isinstance(value, dict):
            for x in value:
                try:
                    float(x)
                except ValueError:
                    _fail("curve keys must be numbers", field, "numeric keys", x, source)
    elif value is None:
        pass  # undefined for this submission (e.g. no labelled region): stored as null
    elif _is_number(value):
        if key in FRACTION_METRICS and not (math.isfinite(value) and 0.0 <= value <= 1.0):
            _fail("is a fraction", field, "0 <= value <= 1 (or null)", value, source)
        if math.isnan(value):
            _fail("aggregate metric is NaN", field, "a number, or null when undefined", value, source)
    elif isinstance(value, list | dict):
        pass  # an unknown structured metric: stored as JSON, shown only where a spec asks for it
    else:
        _fail("metric must be a number, list or object", field, "number", value, source)


def scalar_metrics(metrics: dict) -> dict[str, float]:
    """The metrics that are plain numbers (the columns of a leaderboard)."""
    return {key: float(value) for key, value in metrics.items() if _is_number(value)}


def comparison_key(result) -> tuple:
    """What must be equal for two results to be ranked together (like with like).

    The task, dataset ``NAME@VERSION``, split, the class set (semantic, classed instance), the
    region source (support, structure) and the task's other comparable fields (e.g. complete
    or incomplete cuts for trees). ``result`` is a result dict or a
    :class:`~nyud.leaderboard.store.StoredResult`. Split sets are compared apart: a mean over
    split sets is only compared with means over the same sets.
    """
    from nyud.metrics.tasks import get_task

    if isinstance(result, dict):
        task, top = result["task"], result
        dataset = f"{result['dataset']['name']}@{result['dataset']['version']}"
        split = result["split"]
    else:
        task, top = result.task, result.extra
        dataset, split = result.dataset, result.split
    fields = get_task(task).comparable_fields if task in TASKS else ()
    extras = tuple((f, _normalise(f, top.get(f))) for f in fields)
    return (task, dataset, split, *extras)


#: how a yes/no comparable field reads on the page and in file names (``True``/``False`` don't)
FLAG_WORDS = {"cub_complete": ("complete cuts", "incomplete cuts")}


def describe_field(field: str, value) -> str:
    """A comparable field as a reader sees it: ``"class set nyu40"``, ``"complete cuts"``,
    ``"class set not stated"``."""
    if isinstance(value, bool):
        yes, no = FLAG_WORDS.get(field, (field.replace("_", " "), f"no {field.replace('_', ' ')}"))
        return yes if value else no
    return f"{field.replace('_', ' ')} {'not stated' if value is None else value}"


def _normalise(field: str, value):
    if field == "regions":
        return "segmentation" if value in ("segmentation", "segmented") else "ground-truth"
    return value
