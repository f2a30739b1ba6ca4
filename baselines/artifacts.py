"""Versioned model artifacts: a trained baseline saved with what it was trained on.

An artifact is a zip file with

- ``artifact.json``: ``{"schema": "nyud.baseline-model/2", "method", "task", "state_version",
  "config", "dataset": {name, version, content_hash, split, split_set}, "nyud_version",
  "versions": {"numpy", "scikit-learn", "skops", "nyud"}, "created_at"}``;
- ``state.npz``: the :meth:`~nyud.baselines.interface.Baseline.state` as arrays + a JSON tree,
  scikit-learn estimators as skops bytes (:mod:`nyud.baselines.serialization`).

Nothing is a pickle: loading an artifact (a downloaded model, a shared one) never runs code
from it. Artifacts of the old pickle format (``nyud.baseline-model/1``, ``state.pkl``) are
refused with one message (retrain, or re-save with the nyud that wrote them).
"""

from __future__ import annotations

import dataclasses
import io
import json
import zipfile
from datetime import UTC, datetime
from pathlib import Path

from nyud.baselines.interface import Baseline, DatasetInfo, parse_config
from nyud.errors import InputFormatError, UserError
from nyud.io import atomic_write_bytes

SCHEMA = "nyud.baseline-model/2"
#: the pickle-based schema of earlier nyud versions: refused, never unpickled
PICKLE_SCHEMA = "nyud.baseline-model/1"
STATE_MEMBER = "state.npz"


def save(model: Baseline, path: str | Path) -> None:
    """Write ``model`` (trained) to ``path`` atomically."""
    if model.trained_on is None:
        raise UserError("the model has not been trained", field="model", expected="fit() first", got="untrained")
    from nyud import __version__
    from nyud.baselines.serialization import pack, versions

    try:
        state = pack(model.state())
    except TypeError as exc:
        raise UserError(f"{model.name}'s state cannot be saved without pickle ({exc})", field="state",
                        expected="arrays, JSON values, nyud dataclasses, scikit-learn estimators",
                        got="another object") from None
    meta = {
        "schema": SCHEMA,
        "method": model.name,
        "task": model.task,
        "state_version": model.state_version,
        "config": dataclasses.asdict(model.config),
        "dataset": model.trained_on.to_dict(),
        "nyud_version": __version__,
        "versions": versions(),
        "created_at": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
    }
    cuts = [str(c) for c in getattr(model, "protocol_cuts", ())]
    if cuts:  # e.g. `fit --frames N`: part of the model's reduced protocol (interface.protocol_note)
        meta["protocol_cuts"] = cuts
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as archive:
        archive.writestr("artifact.json", json.dumps(meta, indent=2, sort_keys=True) + "\n")
        archive.writestr(STATE_MEMBER, state)
    atomic_write_bytes(path, buffer.getvalue())


#: keys ``artifact.json`` must have, and their JSON types
REQUIRED_META: dict[str, type | tuple[type, ...]] = {
    "schema": str, "method": str, "task": str, "state_version": int, "config": dict, "dataset": dict,
}


def _open(path: Path) -> zipfile.ZipFile:
    try:
        return zipfile.ZipFile(path)
    except FileNotFoundError:
        raise InputFormatError("model artifact not found", path=path) from None
    except IsADirectoryError:
        raise InputFormatError("model artifact is a folder, not a zip file", path=path) from None
    except (zipfile.BadZipFile, OSError) as exc:
        raise InputFormatError(f"not a nyud model artifact: not a readable zip file ({exc})",
                               path=path, field="zip") from None


def _member(archive: zipfile.ZipFile, path: Path, name: str) -> bytes:
    try:
        return archive.read(name)
    except KeyError:
        raise InputFormatError(f"the model artifact has no {name}", path=path, field=name) from None
    except (zipfile.BadZipFile, OSError, ValueError, EOFError) as exc:  # CRC / zlib / truncation
        raise InputFormatError(f"the model artifact's {name} is damaged ({exc})", path=path, field=name) from None


def read_meta(path: str | Path) -> dict:
    """The ``artifact.json`` of an artifact (checked for the schema and the required keys)."""
    path = Path(path)
    with _open(path) as archive:
        raw = _member(archive, path, "artifact.json")
    try:
        meta = json.loads(raw)
    except (ValueError, RecursionError) as exc:  # JSONDecodeError, UnicodeDecodeError, nesting
        raise InputFormatError(f"not a nyud model artifact ({exc})", path=path, field="artifact.json") from None
    if not isinstance(meta, dict):
        raise InputFormatError("artifact.json is not a JSON object", path=path, field="artifact.json",
                               expected="object", got=type(meta).__name__)
    if meta.get("schema") == PICKLE_SCHEMA:
        raise InputFormatError("a pickle-format model artifact of an earlier nyud: it is not loaded "
                               "(loading a pickle can run code); retrain the model", path=path,
                               field="schema", expected=SCHEMA, got=PICKLE_SCHEMA)
    if meta.get("schema") != SCHEMA:
        raise InputFormatError("unsupported model artifact schema", path=path, field="schema",
                               expected=SCHEMA, got=meta.get("schema"))
    for key, kind in REQUIRED_META.items():
        if key not in meta:
            raise InputFormatError("artifact.json lacks a required key", path=path, field=key,
                                   expected="present", got="missing")
        if not isinstance(meta[key], kind) or isinstance(meta[key], bool):
            names = " | ".join(k.__name__ for k in (kind if isinstance(kind, tuple) else (kind,)))
            raise InputFormatError("artifact.json key has the wrong type", path=path, field=key,
                                   expected=names, got=type(meta[key]).__name__)
    return meta


def load(path: str | Path, expected: type[Baseline] | None = None) -> Baseline:
    """Load an artifact; with ``expected``, refuse one saved by another method.

    A damaged artifact (not a zip, members missing, ``artifact.json`` not an object or lacking
    keys, ``state.npz`` not packed state of this method, a scikit-learn model this
    scikit-learn cannot read) raises :class:`~nyud.errors.InputFormatError` naming the file and
    the field, and the library versions that wrote it.
    """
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
    try:
        config = parse_config(cls.Config, dict(meta["config"]))
    except UserError as exc:
        raise InputFormatError(f"the model artifact's config is not valid: {exc.message}", path=path,
                               field=f"config.{exc.field}" if exc.field else "config",
                               expected=exc.expected, got=exc.got) from None
    model = cls(config)
    from nyud.baselines.serialization import unpack, versions

    with _open(path) as archive:
        raw = _member(archive, path, STATE_MEMBER)
    try:
        state, _ = unpack(raw, source=path)
    except InputFormatError as exc:
        saved = meta.get("versions") or {}
        here = versions()
        message = exc.message + (f" (at {exc.field})" if exc.field else "")
        if isinstance(saved, dict) and saved and saved != here:
            message += f" (saved with {_versions_text(saved)}; this is {_versions_text(here)})"
        raise InputFormatError(message, path=path, field=STATE_MEMBER, expected=exc.expected,
                               got=exc.got) from None
    try:
        model.set_state(state)
    except (KeyError, TypeError, ValueError, AttributeError, IndexError) as exc:
        raise InputFormatError(f"state.npz does not hold a {cls.name} state ({type(exc).__name__}: {exc})",
                               path=path, field=STATE_MEMBER) from None
    cuts = meta.get("protocol_cuts", [])
    if not isinstance(cuts, list) or not all(isinstance(c, str) for c in cuts):
        raise InputFormatError("artifact.json protocol_cuts must be a list of strings", path=path,
                               field="protocol_cuts", expected="list of strings", got=type(cuts).__name__)
    model.protocol_cuts = list(cuts)
    try:
        model.trained_on = DatasetInfo.from_dict(meta["dataset"])
    except TypeError as exc:
        raise InputFormatError(f"artifact.json dataset is not valid ({exc})", path=path, field="dataset") from None
    return model


def _versions_text(v: dict) -> str:
    return ", ".join(f"{k} {v[k]}" for k in sorted(v) if isinstance(v.get(k), str))
