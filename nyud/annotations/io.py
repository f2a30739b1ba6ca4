"""Annotation folders: one shared vocabulary, one ``.npz`` per frame.

Layout (docs/annotations.md)::

    ANNOTATIONS/vocabulary.json                 {"schema": "nyud.annotations/1", "names": [...]}
    ANNOTATIONS/<scene_id>/<depth stem>.npz     labels, instances, support, frame_id

Each ``.npz`` holds

- ``labels``: ``(H, W)`` uint16, 1-based indices into ``names`` (0 = unlabelled);
- ``instances``: ``(H, W)`` uint16 instance within class (0 where unlabelled);
- ``support``: ``(K, 5)`` int32 rows ``[supported label, supported instance, supporter label,
  supporter instance, type]``, supporter ``(-1, -1)`` = hidden floor (NYU ``-1``); relations are
  keyed by the stable ``(label, instance)`` region identity, not by a per-image numbering;
- ``frame_id``: the frame id as a 0-d unicode array.

Every file is written atomically (:func:`nyud.io.atomic_write_bytes`); readers name the file in
every error.
"""

from __future__ import annotations

import io
import json
import zipfile
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path

import numpy as np

from nyud.errors import InputFormatError, ValidationError
from nyud.io import atomic_write_bytes, atomic_write_text
from nyud.records import Annotation, RegionKey, SupportRelation, SupportType

SCHEMA = "nyud.annotations/1"
VOCABULARY_FILE = "vocabulary.json"
#: supporter columns for "supported by the hidden floor"
HIDDEN_FLOOR = (-1, -1)


def frame_path(folder: str | Path, frame_id: str, suffix: str = ".npz") -> Path:
    """``<folder>/<scene_id>/<depth stem><suffix>`` for a frame id ``"<scene_id>/<depth stem>"``."""
    parts = frame_id.split("/")
    if len(parts) != 2 or not all(parts) or any(p in (".", "..") for p in parts):
        raise ValidationError("a frame id is '<scene_id>/<depth file stem>'", field="frame_id",
                              expected="'<scene_id>/<stem>'", got=frame_id)
    return Path(folder) / parts[0] / (parts[1] + suffix)


def support_to_array(relations: Sequence[SupportRelation]) -> np.ndarray:
    """``(K, 5)`` int32 rows ``[label, instance, supporter label, supporter instance, type]``."""
    rows = []
    for rel in relations:
        supporter = HIDDEN_FLOOR if rel.supporter is None else tuple(rel.supporter)
        rows.append((*rel.supported, *supporter, int(rel.type)))
    return np.array(rows, dtype=np.int32).reshape(-1, 5)


def support_from_array(rows: np.ndarray, *, path: str | Path | None = None,
                       frame: str | None = None) -> tuple[SupportRelation, ...]:
    """Inverse of :func:`support_to_array`."""
    rows = np.asarray(rows)
    if rows.ndim != 2 or rows.shape[1] != 5:
        raise InputFormatError("support must be a K x 5 array", path=path, frame=frame,
                               field="support", expected="(K, 5)", got=rows.shape)
    relations = []
    for row in rows.astype(np.int64):
        supporter = None if tuple(row[2:4]) == HIDDEN_FLOOR else RegionKey(int(row[2]), int(row[3]))
        try:
            relations.append(SupportRelation(RegionKey(int(row[0]), int(row[1])), supporter,
                                             SupportType(int(row[4]))))
        except ValueError:
            raise InputFormatError("support type must be 1 or 2", path=path, frame=frame,
                                   field="support", expected="1 or 2", got=int(row[4])) from None
        except ValidationError as exc:
            raise InputFormatError(exc.message, path=path, frame=frame, field="support",
                                   expected=exc.expected, got=exc.got) from None
    return tuple(relations)


def encode_annotation(annotation: Annotation) -> bytes:
    """The ``.npz`` bytes of one annotation (compressed)."""
    buffer = io.BytesIO()
    np.savez_compressed(buffer, labels=annotation.labels, instances=annotation.instances,
                        support=support_to_array(annotation.support),
                        frame_id=np.array(annotation.frame_id))
    return buffer.getvalue()


def decode_annotation(data: bytes, names: Sequence[str], *, path: str | Path | None = None,
                      frame_id: str | None = None) -> Annotation:
    """Read one ``.npz`` written by :func:`encode_annotation`."""
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as npz:
            missing = {"labels", "instances", "support"} - set(npz.files)
            if missing:
                raise InputFormatError("annotation file lacks arrays", path=path, frame=frame_id,
                                       field=sorted(missing)[0],
                                       expected="labels, instances, support", got=sorted(npz.files))
            labels, instances, support = npz["labels"], npz["instances"], npz["support"]
            stored_id = str(npz["frame_id"]) if "frame_id" in npz.files else frame_id
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise InputFormatError(f"not a readable .npz annotation file ({exc})", path=path,
                               frame=frame_id) from None
    if frame_id is not None and stored_id != frame_id:
        raise InputFormatError("frame id inside the file does not match its path", path=path,
                               field="frame_id", expected=frame_id, got=stored_id)
    try:
        return Annotation(labels=labels, instances=instances, names=tuple(names),
                          support=support_from_array(support, path=path, frame=frame_id),
                          frame_id=stored_id or "")
    except ValidationError as exc:
        raise InputFormatError(exc.message, path=path, frame=frame_id, field=exc.field,
                               expected=exc.expected, got=exc.got) from None


def write_vocabulary(folder: str | Path, vocabulary: Sequence[str]) -> None:
    """Write ``vocabulary.json``; refuse to change the vocabulary of a non-empty folder."""
    folder = Path(folder)
    vocabulary = [str(n) for n in vocabulary]
    if len(set(vocabulary)) != len(vocabulary):
        dupes = sorted({n for n in vocabulary if vocabulary.count(n) > 1})
        raise ValidationError("vocabulary names must be unique", field="names",
                              expected="unique names", got=dupes[:10])
    target = folder / VOCABULARY_FILE
    if target.exists():
        existing = read_vocabulary(folder)
        if list(existing) != vocabulary:
            # only extending at the end keeps existing label files valid
            if list(existing) != vocabulary[: len(existing)]:
                raise ValidationError("folder already holds annotations in another vocabulary",
                                      path=target, field="names",
                                      expected=f"{len(existing)} names as stored (or an extension)",
                                      got=f"{len(vocabulary)} different names")
    atomic_write_text(target, json.dumps({"schema": SCHEMA, "names": vocabulary}, indent=1) + "\n")


def read_vocabulary(folder: str | Path) -> tuple[str, ...]:
    """The ``names`` of an annotation folder."""
    path = Path(folder) / VOCABULARY_FILE
    if not path.is_file():
        raise InputFormatError("not an annotation folder (no vocabulary.json)", path=path)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputFormatError(f"malformed JSON ({exc})", path=path) from None
    except RecursionError:
        raise InputFormatError("malformed JSON (nested too deeply)", path=path) from None
    if not isinstance(doc, dict) or doc.get("schema") != SCHEMA:
        raise InputFormatError("unknown vocabulary schema", path=path, field="schema",
                               expected=SCHEMA, got=doc.get("schema") if isinstance(doc, dict) else doc)
    names = doc.get("names")
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        raise InputFormatError("names must be a list of strings", path=path, field="names",
                               expected="list of str", got=type(names).__name__)
    return tuple(names)


def write_annotation(folder: str | Path, annotation: Annotation) -> Path:
    """Write one frame's ``.npz`` (the folder's vocabulary must already be written)."""
    path = frame_path(folder, annotation.frame_id)
    atomic_write_bytes(path, encode_annotation(annotation))
    return path


def write_annotations(folder: str | Path, annotations: Mapping[str, Annotation],
                      vocabulary: Sequence[str]) -> list[Path]:
    """Write annotations keyed by frame id, all in one vocabulary.

    Parameters
    ----------
    folder
        Output folder (created); existing frames with other ids are kept.
    annotations
        ``{frame_id: Annotation}``; each ``Annotation.names`` must equal ``vocabulary`` and
        ``Annotation.frame_id`` (if set) the key.
    vocabulary
        The shared class-name vocabulary (``names[k - 1]`` = name of label ``k``).

    Returns
    -------
    The written ``.npz`` paths.
    """
    vocabulary = tuple(vocabulary)
    checked = []
    for frame_id, annotation in annotations.items():
        frame_path(folder, frame_id)  # validates the id before anything is written
        if annotation.frame_id and annotation.frame_id != frame_id:
            raise ValidationError("annotation keyed by another frame id", frame=frame_id,
                                  field="frame_id", expected=frame_id, got=annotation.frame_id)
        if tuple(annotation.names) != vocabulary:
            raise ValidationError("annotation uses another vocabulary than the folder's",
                                  frame=frame_id, field="names",
                                  expected=f"{len(vocabulary)} folder names",
                                  got=f"{len(annotation.names)} names")
        if annotation.frame_id != frame_id:
            annotation = Annotation(annotation.labels, annotation.instances, annotation.names,
                                    annotation.support, frame_id=frame_id)
        checked.append(annotation)
    write_vocabulary(folder, vocabulary)
    return [write_annotation(folder, a) for a in checked]


def frame_ids(folder: str | Path) -> list[str]:
    """The frame ids stored in an annotation folder, sorted."""
    folder = Path(folder)
    return sorted(f"{p.parent.name}/{p.stem}" for p in folder.glob("*/*.npz"))


def read_annotation(folder: str | Path, frame_id: str,
                    names: Sequence[str] | None = None) -> Annotation:
    """Read one frame's annotation."""
    names = read_vocabulary(folder) if names is None else names
    path = frame_path(folder, frame_id)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise InputFormatError("no annotation for this frame", path=path, frame=frame_id) from None
    if not data:
        raise InputFormatError("empty annotation file", path=path, frame=frame_id)
    return decode_annotation(data, names, path=path, frame_id=frame_id)


def iter_annotations(folder: str | Path) -> Iterator[Annotation]:
    """Yield every annotation of a folder in frame-id order (one in memory at a time)."""
    names = read_vocabulary(folder)
    for frame_id in frame_ids(folder):
        yield read_annotation(folder, frame_id, names)


def read_annotations(folder: str | Path) -> dict[str, Annotation]:
    """Every annotation of a folder, ``{frame_id: Annotation}`` in frame-id order.

    Raises
    ------
    InputFormatError
        Naming the file, if the folder has no ``vocabulary.json`` or a frame file is corrupt.
    """
    return {a.frame_id: a for a in iter_annotations(folder)}
