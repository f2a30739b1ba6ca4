"""Versioned model artifacts: a trained baseline saved with what it was trained on.

An artifact is a zip file with

- ``artifact.json``: ``{"schema": "nyud.baseline-model/1", "method", "task", "state_version",
  "config", "dataset": {name, version, content_hash, split, split_set}, "nyud_version",
  "created_at"}``;
- ``state.pkl``: the pickled :meth:`~nyud.baselines.interface.Baseline.state`.

Pickles execute code when loaded: load only artifacts you made or trust.
"""

from __future__ import annotations

import dataclasses
import io
import json
import pickle
import zipfile
from datetime import UTC, datetime
from pathlib import Path

from nyud.baselines.interface import Baseline, DatasetInfo, parse_config
from nyud.errors import InputFormatError, UserError
from nyud.io import atomic_write_bytes

SCHEMA = "nyud.baseline-model/1"


def save(model: Baseline, path: str | Path) -> None:
    """Write ``model`` (trained) to ``path`` atomically."""
    if model.trained_on is None:
        raise UserError("the model has not been trained", field="model", expected="fit() first", got="untrained")
    from nyud import __version__

    meta = {
        "schema": SCHEMA,
        "method": model.name,
        "task": model.task,
        "state_version": model.state_version,
        "config": dataclasses.asdict(model.config),
        "dataset": model.trained_on.to_dict(),
        "nyud_version": __version__,
        "created_at": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
    }
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as archive:
        archive.writestr("artifact.json", json.dumps(meta, indent=2, sort_keys=True) + "\n")
        archive.writestr("state.pkl", pickle.dumps(model.state(), protocol=pickle.HIGHEST_PROTOCOL))
    atomic_write_bytes(path, buffer.getvalue())


def read_meta(path: str | Path) -> dict:
    """The ``artifact.json`` of an artifact (checked for the schema)."""
    path = Path(path)
    try:
        with zipfile.ZipFile(path) as archive:
            meta = json.loads(archive.read("artifact.json"))
    except FileNotFoundError:
        raise InputFormatError("model artifact not found", path=path) from None
    except (zipfile.BadZipFile, KeyError, json.JSONDecodeError) as exc:
        raise InputFormatError(f"not a nyud model artifact ({exc})", path=path, field="artifact.json") from None
    if meta.get("schema") != SCHEMA:
        raise InputFormatError("unsupported model artifact schema", path=path, field="schema",
                               expected=SCHEMA, got=meta.get("schema"))
    return meta


def load(path: str | Path, expected: type[Baseline] | None = None) -> Baseline:
    """Load an artifact; with ``expected``, refuse one saved by another method."""
    from nyud.baselines import registry

    path = Path(path)
    meta = read_meta(path)
    cls = registry.get(meta["method"]) if expected is None else expected
    if meta["method"] != cls.name:
        raise UserError("the model artifact was trained by another method", path=path, field="method",
                        expected=cls.name, got=meta["method"])
    if meta.get("state_version") != cls.state_version:
        raise InputFormatError("the model artifact's state version is not this code's", path=path,
                               field="state_version", expected=cls.state_version, got=meta.get("state_version"))
    config = parse_config(cls.Config, {k: v for k, v in meta["config"].items()})
    model = cls(config)
    with zipfile.ZipFile(path) as archive:
        model.set_state(pickle.loads(archive.read("state.pkl")))
    model.trained_on = DatasetInfo.from_dict(meta["dataset"])
    return model
