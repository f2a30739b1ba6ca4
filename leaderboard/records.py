"""Results a driver computes itself, recorded beside the scored ones (always "reported").

Some thesis tables are produced by a driver that computes its numbers without a submission
(Table 5.3: region descriptors compared on ground-truth regions, task ``region-classes``). The
driver builds one ``nyud.result/1`` record per table row with :func:`reported_result` and stores
them with :func:`record_results` (or writes them as JSON for ``nyud leaderboard add``). They
are marked "reported": ``nyud score`` did not compute them (docs/leaderboard.md).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from datetime import UTC
from pathlib import Path
from typing import Any


def reported_result(*, task: str, method: str, dataset: Any, split: str, metrics: Mapping[str, Any],
                    split_set: str = "default", counts: Mapping[str, int] | None = None,
                    fields: Mapping[str, Any] | None = None, config: Mapping[str, Any] | None = None,
                    per_image: Mapping[str, Mapping[str, Any]] | None = None) -> dict:
    """A validated ``nyud.result/1`` record with provenance ``"reported"``.

    Parameters
    ----------
    task
        A registry task (:func:`nyud.metrics.tasks.get_task`), e.g. ``"region-classes"``.
    dataset
        The dataset version: an object with ``name``, ``version`` and ``content_hash``
        attributes (``nyud.baselines.data.DatasetInfo``) or a dict with those keys.
    metrics, counts
        Aggregate metrics (the task's result keys; fractions in [0, 1]) and integer counts.
    fields
        Extra top-level fields, e.g. the task's comparable fields (``{"class_set": "inst20"}``).
    config
        The method's settings (JSON values), shown on its page; say a reduced protocol here.

    Raises
    ------
    nyud.errors.ValidationError
        The record breaks the schema (the message names the field).
    """
    from datetime import datetime

    from nyud import __version__
    from nyud.leaderboard.schema import SCHEMA, validate_result

    if isinstance(dataset, Mapping):
        ref = {key: dataset.get(key) for key in ("name", "version", "content_hash")}
    else:
        ref = {key: getattr(dataset, key, None) for key in ("name", "version", "content_hash")}
    record = {**dict(fields or {}), "schema": SCHEMA, "method": method, "task": task,
              "config": dict(config or {}), "dataset": ref, "split": split, "split_set": split_set,
              "metrics": dict(metrics), "per_image": {k: dict(v) for k, v in (per_image or {}).items()},
              "nyud_version": __version__, "provenance": "reported",
              "scored_at": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ")}
    if counts:
        record["counts"] = {key: int(value) for key, value in counts.items()}
    return validate_result(record, source=f"{method} ({task})")


def record_results(results: Iterable[dict], *, db: str | Path | None = None,
                   datasets: Any = None, check_dataset: bool = True) -> list[int]:
    """Store records of :func:`reported_result` (all checked before any is written); their ids.

    ``db``: the results store (default ``$NYUD_HOME/leaderboard.sqlite``); ``datasets``: the
    dataset store root the results' dataset versions are checked against (default store).
    """
    from nyud.leaderboard.schema import validate_result
    from nyud.leaderboard.store import ResultsStore, default_db_path

    records = [validate_result({**r, "provenance": "reported"}) for r in results]
    with ResultsStore(Path(db) if db is not None else default_db_path(), datasets=datasets) as store:
        if check_dataset:
            for record in records:
                store.check_dataset(record)
        return [store.add(record, check_dataset=False) for record in records]
