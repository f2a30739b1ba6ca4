"""An on-disk cache of computed values (features, training steps), shared by the baselines.

Keys are derived from *everything* the cached value depends on, so an entry can never be stale:

- ``frame_content_hash(frame)``: every array of the frame (RGB, measured, filled and raw depth)
  and its accelerometer reading and id;
- ``annotation_content_hash(annotation)``: labels, instances, the name vocabulary, the support
  relations, and the version of the class tables names are mapped through;
- the config (a JSON-able dict) and a code version (bump it when the computation changes).

:func:`cache_key` combines them; changing any one input changes the key
(``tests/test_baselines_cache.py`` checks each). Entries are packed state
(:mod:`nyud.baselines.serialization`: arrays + JSON, scikit-learn models as skops), never
pickles, written atomically: a shared ``$NYUD_CACHE`` cannot make a reader run code. An entry
that cannot be read for any reason (damaged, foreign, of an older format) is recomputed.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np

from nyud.io import atomic_write_bytes

ENTRY_SUFFIX = ".npz"


def array_digest(arrays: Iterable[np.ndarray | None]) -> str:
    """SHA-256 over the dtype, shape and bytes of each array (None counts as absent)."""
    digest = hashlib.sha256()
    for array in arrays:
        if array is None:
            digest.update(b"none;")
            continue
        a = np.ascontiguousarray(array)
        digest.update(f"{a.dtype.str}{a.shape};".encode())
        digest.update(a.tobytes())
    return digest.hexdigest()


def frame_content_hash(frame) -> str:
    """The content hash of a :class:`nyud.records.Frame`: id, images and accelerometer."""
    accel = getattr(frame, "accel", None)
    accel_values = None if accel is None else [float(accel.x), float(accel.y), float(accel.z)]
    head = json.dumps({"frame_id": getattr(frame, "frame_id", ""), "accel": accel_values},
                      sort_keys=True).encode()
    arrays = [getattr(frame, name, None) for name in ("rgb", "depth", "filled_depth", "raw_depth")]
    return hashlib.sha256(head + array_digest(arrays).encode()).hexdigest()


def annotation_content_hash(annotation) -> str:
    """The content hash of a :class:`nyud.records.Annotation`: labels, instances, names, support
    relations, and the class-table version of :mod:`nyud.annotations.vocab` (labels derived from
    names, e.g. structure classes, change with it)."""
    from nyud.annotations.vocab import TABLE_VERSION

    relations = sorted(
        [list(map(int, r.supported)), None if r.supporter is None else list(map(int, r.supporter)),
         int(r.type)] for r in annotation.support)
    head = json.dumps({"names": list(annotation.names), "support": relations,
                       "class_tables": TABLE_VERSION}, sort_keys=True).encode()
    return hashlib.sha256(head + array_digest([annotation.labels, annotation.instances]).encode()).hexdigest()


def cache_key(kind: str, *, code_version: int | str, config: dict | None = None,
              frame: str = "", annotation: str = "", inputs: Iterable[str] = (),
              arrays: Iterable[np.ndarray] = ()) -> str:
    """The key of a cached value.

    Parameters
    ----------
    kind
        What is cached (e.g. ``"support-features"``, ``"codebook"``).
    code_version
        The version of the code computing it.
    config
        Every setting the value depends on (JSON-able; keys sorted).
    frame, annotation
        :func:`frame_content_hash` / :func:`annotation_content_hash` of the inputs.
    inputs
        Keys of other cached values it is computed from (e.g. the training frames' keys).
    arrays
        Any further array inputs (e.g. a region map).
    """
    body = json.dumps({"kind": kind, "code": code_version, "config": config or {}, "frame": frame,
                       "annotation": annotation, "inputs": list(inputs)},
                      sort_keys=True, default=str).encode()
    return hashlib.sha256(body + array_digest(list(arrays)).encode()).hexdigest()


class FeatureCache:
    """``get``/``put``/``memo`` of packed values under ``directory`` (no-op when it is None)."""

    def __init__(self, directory: str | Path | None) -> None:
        self.directory = None if directory is None else Path(directory)
        self.hits = 0
        self.misses = 0

    def _path(self, key: str) -> Path:
        return self.directory / key[:2] / f"{key}{ENTRY_SUFFIX}"

    def get(self, key: str) -> Any:
        """The value under ``key``, or None (missing or unreadable: it will be recomputed)."""
        if self.directory is None:
            return None
        from nyud.baselines.serialization import unpack

        try:
            value, header = unpack(self._path(key).read_bytes(), source=self._path(key))
            if header.get("meta", {}).get("key") != key:  # an entry copied under another name
                raise ValueError("key mismatch")
        except Exception:  # noqa: BLE001 - any unreadable entry is recomputed, never fatal
            self.misses += 1
            return None
        self.hits += 1
        return value

    def put(self, key: str, value: Any) -> None:
        if self.directory is not None:
            from nyud.baselines.serialization import pack

            atomic_write_bytes(self._path(key), pack(value, meta={"key": key}))

    def memo(self, key: str, compute: Callable[[], Any]) -> Any:
        """``compute()``, or its cached value under ``key`` (an exact memo: the key must name
        every input of the computation)."""
        value = self.get(key)
        if value is None:
            value = compute()
            self.put(key, value)
        return value
