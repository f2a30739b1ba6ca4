"""An on-disk cache of per-frame features, so several methods share one extraction.

Entries are keyed by the SHA-256 of everything the features depend on: the feature code
version, the feature config, the RGB intrinsics, and the bytes of the frame's RGB, depth and
region map. A changed frame, camera or config therefore never hits a stale entry. Entries are
pickles written atomically; an unreadable entry is recomputed.
"""

from __future__ import annotations

import hashlib
import json
import pickle
from pathlib import Path

import numpy as np

from nyud.io import atomic_write_bytes

#: bump when :mod:`.features` changes what it computes
FEATURE_VERSION = 5


def feature_key(arrays: list[np.ndarray], params: dict) -> str:
    digest = hashlib.sha256()
    digest.update(json.dumps({"v": FEATURE_VERSION, **params}, sort_keys=True, default=str).encode())
    for array in arrays:
        a = np.ascontiguousarray(array)
        digest.update(str((a.dtype.str, a.shape)).encode())
        digest.update(a.tobytes())
    return digest.hexdigest()


class FeatureCache:
    """``get``/``put`` of pickled objects under ``directory`` (no-op when ``directory`` is None)."""

    def __init__(self, directory: str | Path | None) -> None:
        self.directory = None if directory is None else Path(directory)
        self.hits = 0
        self.misses = 0

    def _path(self, key: str) -> Path:
        return self.directory / key[:2] / f"{key}.pkl"

    def get(self, key: str):
        if self.directory is None:
            return None
        try:
            value = pickle.loads(self._path(key).read_bytes())
        except (OSError, pickle.UnpicklingError, EOFError, AttributeError, ImportError):
            self.misses += 1
            return None
        self.hits += 1
        return value

    def put(self, key: str, value) -> None:
        if self.directory is not None:
            atomic_write_bytes(self._path(key), pickle.dumps(value, protocol=pickle.HIGHEST_PROTOCOL))

    def memo(self, key: str, compute):
        """``compute()``, or its cached value under ``key`` (an exact memo: the key must name
        every input of the computation)."""
        value = self.get(key)
        if value is None:
            value = compute()
            self.put(key, value)
        return value


def text_key(*parts) -> str:
    """A cache key from JSON-able parts (strings, numbers, lists, dicts)."""
    return hashlib.sha256(json.dumps([FEATURE_VERSION, *parts], sort_keys=True, default=str).encode()).hexdigest()
