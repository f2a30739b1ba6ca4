"""Region maps from a segmentation method's final segmentation, read through its submission.

The Segmentation columns of thesis Tables 7.3 and 7.4 run every support/structure method on a
segmentation method's own final segmentation (section 7.3: "we use the greedy instance
segmentation tree scheme introduced in Section 5.2"). Chapter 7 takes that segmentation through
files, not code: an ``instance`` submission (``nyud baseline predict instance-greedy-rgbd ...``;
one 16-bit PNG of segment ids per frame, ``<frame_id>.png``, 0 = none), a folder or a zip.

:func:`read_segments` reads the split's frames from it and renumbers each map's segments
``1..R`` in increasing order of their ids (0 stays 0): the region ids the predictions use and
the submission's own PNGs carry.
"""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np

from nyud.errors import InputFormatError, UserError


def renumber(segments: np.ndarray) -> np.ndarray:
    """Segment ids renumbered ``1..R`` in increasing order (0 = none kept), int32."""
    ids, inverse = np.unique(segments, return_inverse=True)
    inverse = inverse.reshape(segments.shape)
    if ids.size and ids[0] == 0:
        return inverse.astype(np.int32)
    return (inverse + 1).astype(np.int32)


def _decode(data: bytes, where: str) -> np.ndarray:
    import cv2

    image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if image is None or image.ndim != 2:
        raise InputFormatError("not a single-channel PNG of segment ids", path=where, field="png",
                               expected="(H, W) 8- or 16-bit PNG", got=None if image is None else image.shape)
    return image


def read_segments(path: str | Path, frame_ids, shapes: dict[str, tuple[int, int]] | None = None
                  ) -> dict[str, np.ndarray]:
    """``{frame_id: (H, W) int32 region map 1..R}`` from an instance submission at ``path``.

    Raises ``UserError`` if the submission lacks a frame, ``InputFormatError`` for an unreadable
    PNG or one whose size differs from ``shapes[frame_id]`` (naming the file).
    """
    path = Path(path)
    out = {}
    if path.is_dir():
        def read(name):
            file = path / name
            return file.read_bytes() if file.is_file() else None
        archive = None
    elif path.is_file():
        try:
            archive = zipfile.ZipFile(path)
        except zipfile.BadZipFile:
            raise InputFormatError("the segmentation is neither a folder nor a zip", path=str(path),
                                   field="segmentation", expected="an instance submission", got="unreadable") from None
        names = set(archive.namelist())

        def read(name):
            return archive.read(name) if name in names else None
    else:
        raise UserError("no such segmentation submission", field="--segmentation",
                        expected="an instance submission folder or zip", got=str(path))
    try:
        for fid in frame_ids:
            name = f"{fid}.png"
            data = read(name)
            if data is None:
                raise UserError("the segmentation has no map for a frame of the split", path=str(path),
                                field=name, expected="one PNG per frame", got="missing")
            seg = _decode(data, f"{path}/{name}")
            if shapes is not None and fid in shapes and seg.shape != tuple(shapes[fid]):
                raise InputFormatError("segmentation and frame differ in size", path=f"{path}/{name}",
                                       field="png", expected=tuple(shapes[fid]), got=seg.shape)
            out[fid] = renumber(seg)
    finally:
        if archive is not None:
            archive.close()
    return out


def segmentation_protocol(path: str | Path) -> tuple[str, str] | None:
    """``(method, note)`` when the segmentation submission at ``path`` was made off its method's
    protocol (its manifest's ``config.protocol``, :func:`nyud.baselines.interface.protocol_note`),
    else ``None`` (a protocol segmentation, or a hand-made one without a manifest).

    A region-task model trained or run on such regions is itself a reduced/changed protocol
    (``nyud baseline fit/predict --segmentation`` add it to the model's ``protocol_cuts``).
    Raises ``InputFormatError`` (naming ``manifest.json``) for a manifest that is not a JSON object.
    """
    import json

    from nyud.baselines.interface import REDUCED_PREFIX

    path = Path(path)
    where = f"{path}/manifest.json"
    if path.is_dir():
        file = path / "manifest.json"
        data = file.read_bytes() if file.is_file() else None
    elif zipfile.is_zipfile(path):
        with zipfile.ZipFile(path) as archive:
            data = archive.read("manifest.json") if "manifest.json" in archive.namelist() else None
    else:
        return None   # read_segments says what is wrong with it
    if data is None:
        return None
    try:
        manifest = json.loads(data)
    except (ValueError, UnicodeDecodeError) as exc:
        raise InputFormatError("the segmentation's manifest is not JSON", path=where, field="manifest.json",
                               expected="a JSON object", got=str(exc)) from None
    if not isinstance(manifest, dict):
        raise InputFormatError("the segmentation's manifest is not a JSON object", path=where,
                               field="manifest.json", expected="a JSON object", got=type(manifest).__name__)
    config = manifest.get("config")
    note = config.get("protocol") if isinstance(config, dict) else None
    if not (isinstance(note, str) and note.startswith(REDUCED_PREFIX)):
        return None
    return str(manifest.get("method") or path.name), note
