"""Byte-reproducible writers for the truth files (npz with fixed zip timestamps, sorted JSON)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from nyud.io import atomic_write_bytes, atomic_write_text, npz_bytes

#: zlib level of the truth archives (smaller files than the extracted frames' level 1)
NPZ_COMPRESSLEVEL = 6


def write_npz(path: str | Path, arrays: dict[str, np.ndarray]) -> None:
    """An ``.npz`` whose bytes depend only on the arrays (:func:`nyud.io.npz_bytes`), atomically."""
    atomic_write_bytes(path, npz_bytes(arrays, compresslevel=NPZ_COMPRESSLEVEL))


def write_json(path: str | Path, data, *, compact: bool = False) -> None:
    """Sorted JSON, indented by 1, or ``compact`` (no whitespace): the large truth files (a scene's
    parts and meshes, every dumped file's pose) are compact, since ``json`` encodes indented output
    in pure Python (~30 % of a scene's CPU time) and compact output in C."""
    if compact:
        text = json.dumps(data, separators=(",", ":"), sort_keys=True, default=_default)
    else:
        text = json.dumps(data, indent=1, sort_keys=True, default=_default)
    atomic_write_text(path, text + "\n")


def _default(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")
