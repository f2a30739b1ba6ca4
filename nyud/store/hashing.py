"""Content hashes of stored arrays, frames and whole dataset versions.

An array's hash covers its dtype, shape and bytes in C order, so two arrays hash alike exactly
when ``np.array_equal`` holds and dtype and shape agree::

    sha256( "<dtype.str>|<shape>|" + array.tobytes(order="C") )

JSON-able metadata is hashed in canonical form (sorted keys, no spaces). A frame's hash
combines its arrays' and metadata's hashes in name order; a version's content hash combines the
vocabulary, camera, splits and every frame's hash, and nothing else (not the time, name,
version or parent), so rebuilding the same inputs gives the same content hash.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np


def hash_array(array: np.ndarray) -> str:
    array = np.ascontiguousarray(array)
    digest = hashlib.sha256(f"{array.dtype.str}|{array.shape}|".encode())
    digest.update(array.reshape(-1).view(np.uint8).data)
    return digest.hexdigest()


def canonical_json(value: Any) -> str:
    return json.dumps(value, sort_keys=True, separators=(",", ":"), ensure_ascii=False)


def hash_json(value: Any) -> str:
    return hashlib.sha256(canonical_json(value).encode("utf-8")).hexdigest()


def combine(parts: Mapping[str, str]) -> str:
    """Hash of a name -> hash mapping (order-independent)."""
    return hash_json(dict(sorted(parts.items())))


def hash_file(path: str | Path, chunk: int = 1 << 20) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        while block := handle.read(chunk):
            digest.update(block)
    return digest.hexdigest()
