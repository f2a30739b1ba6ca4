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
        raise InputFormatError("not a single-channel PNG of segment ids", file=where, field="png",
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
            raise InputFormatError("the segmentation is neither a folder nor a zip", file=str(path),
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
                raise UserError("the segmentation has no map for a frame of the split", file=str(path),
                                field=name, expected="one PNG per frame", got="missing")
            seg = _decode(data, f"{path}/{name}")
            if shapes is not None and fid in shapes and seg.shape != tuple(shapes[fid]):
                raise InputFormatError("segmentation and frame differ in size", file=f"{path}/{name}",
                                       field="png", expected=tuple(shapes[fid]), got=seg.shape)
            out[fid] = renumber(seg)
    finally:
        if archive is not None:
            archive.close()
    return out
