"""Tolerant reading of raw Kinect dumps: real NYU scene folders and the ones nyud records.

Real dumps are irregular: files listed in ``INDEX.txt`` but absent, files present but not
listed, zero-length or truncated files (a full disk, an interrupted copy), stray files, and
temporary files of an interrupted write. :func:`scan_scene` looks at a scene folder *without
decoding the images* (it reads only the PNM headers to check each file's size) and returns the
usable names plus one :class:`DumpProblem` per irregularity, each naming its file. Nothing is
dropped silently: every file is either usable or in the problem list, and
:meth:`DumpScan.counts` totals them for the extraction report.

The byte formats themselves are :mod:`nyud.rawdump`'s (depth PGMs are little-endian despite
the PGM header; nyu-formats.md §1).

Problem kinds
-------------
``missing``      listed in INDEX.txt but not in the folder
``unlisted``     a valid dump file not listed in INDEX.txt (still used: the toolbox ignores
                 INDEX.txt and lists the folder)
``no-index``     the folder has no INDEX.txt (still read, from the listing)
``empty``        zero-length file (not used)
``wrong-size``   size differs from what the header declares (truncated or padded; not used)
``bad-header``   not a decodable PGM/PPM header (not used)
``wrong-maxval`` a PGM/PPM whose maxval is not the stream's (depth 65535, RGB 255; not used)
``bad-name``     starts with ``d``/``r``/``a`` but is not ``<kind>-<host>-<device>.<ext>``
``temporary``    a temporary file left by an interrupted atomic write (ignored)
``extra``        any other file (ignored)
``undecodable``  a matched file that failed to decode at extraction time (see ``extract``)
"""

from __future__ import annotations

import os
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from nyud import rawdump
from nyud.errors import InputFormatError, UserError
from nyud.records import AccelSample

__all__ = ["DumpProblem", "DumpScan", "RawFrame", "scan_scene", "read_raw_frame", "find_scenes",
           "is_scene_dir"]

#: bytes of a file read to parse a PNM header (fakenect's headers are 15-17 bytes)
_HEADER_PROBE = 256


@dataclass(frozen=True)
class DumpProblem:
    """One irregularity in a dump folder."""

    file: str
    kind: str
    detail: str

    def to_dict(self) -> dict:
        return {"file": self.file, "kind": self.kind, "detail": self.detail}


@dataclass
class DumpScan:
    """What :func:`scan_scene` found: the usable dump files and every problem."""

    scene_dir: Path
    names: list[str] = field(default_factory=list)
    index: list[str] | None = None
    problems: list[DumpProblem] = field(default_factory=list)

    @property
    def scene_id(self) -> str:
        return self.scene_dir.name

    def counts(self) -> dict[str, int]:
        """Number of problems of each kind."""
        return dict(sorted(Counter(p.kind for p in self.problems).items()))

    def add(self, file: str, kind: str, detail: str) -> None:
        self.problems.append(DumpProblem(file, kind, detail))


#: the only maxval each stream's PNM files may have (fakenect: 16-bit depth, 8-bit RGB)
_MAXVAL = {"d": 65535, "r": 255}


def _expected_size(kind: str, head: bytes, path: Path) -> int:
    """File size implied by a dump file's header (raises InputFormatError if unparseable or if
    the maxval is not the stream's, field ``maxval``)."""
    if kind == "a":
        return rawdump.ACCEL_DUMP_SIZE
    magic, bytes_per_sample = (b"P5", 2) if kind == "d" else (b"P6", 3)
    # the header parser is rawdump's; only the header bytes are read here
    width, height, maxval, offset = rawdump.parse_pnm_header(head, magic, path)
    if maxval != _MAXVAL[kind]:
        raise InputFormatError(f"maxval {maxval}: {'depth PGMs have 16-bit' if kind == 'd' else 'RGB PPMs have 8-bit'} "
                               f"samples (maxval {_MAXVAL[kind]})", path=path, field="maxval",
                               expected=_MAXVAL[kind], got=maxval)
    return offset + width * height * bytes_per_sample


def _check_file(path: Path, kind: str, size: int) -> tuple[str, str] | None:
    """``(problem kind, detail)`` if a dump file cannot be used, else ``None``."""
    if size == 0:
        return "empty", "zero-length file"
    if kind == "a":
        expected = rawdump.ACCEL_DUMP_SIZE
    else:
        with open(path, "rb") as handle:
            head = handle.read(_HEADER_PROBE)
        try:
            expected = _expected_size(kind, head, path)
        except InputFormatError as exc:
            if exc.field == "maxval":
                return "wrong-maxval", exc.message
            return "bad-header", exc.message + (f" (got {exc.got!r})" if exc.got is not None else "")
    if size != expected:
        what = "truncated" if size < expected else "padded"
        return "wrong-size", f"{what}: {size} bytes, header implies {expected}"
    return None


def scan_scene(scene_dir: str | os.PathLike) -> DumpScan:
    """Inventory one scene folder of a raw dump, tolerating every irregularity.

    Returns the names usable for synchronisation (in listing order; :func:`nyud.capture.sync.
    synchronise` sorts them as the toolbox does) and a problem for each file that is not usable,
    each listed name that is absent, and each usable file the index does not list.
    """
    scene_dir = Path(scene_dir)
    if not scene_dir.is_dir():
        raise UserError("not a scene folder", path=scene_dir)
    scan = DumpScan(scene_dir)
    entries = {e.name: e for e in os.scandir(scene_dir)}
    index_path = scene_dir / rawdump.INDEX_NAME
    if index_path.is_file():
        scan.index = rawdump.parse_index(index_path.read_text(encoding="ascii", errors="replace"))
    else:
        scan.add(rawdump.INDEX_NAME, "no-index", "no INDEX.txt; reading the folder listing")
    listed = set(scan.index or ())
    for name in sorted(entries):
        if name == rawdump.INDEX_NAME:
            continue
        entry = entries[name]
        if name.startswith(".") and name.endswith(".tmp"):
            scan.add(name, "temporary", "left by an interrupted write; ignored")
            continue
        if name[:1] not in ("d", "r", "a"):
            scan.add(name, "extra", "not a dump file; ignored")
            continue
        try:
            parsed = rawdump.parse_filename(name)
        except InputFormatError as exc:
            scan.add(name, "bad-name", exc.message)
            continue
        if not entry.is_file():
            scan.add(name, "extra", "not a regular file; ignored")
            continue
        bad = _check_file(Path(entry.path), parsed.kind, entry.stat().st_size)
        if bad is not None:
            scan.add(name, *bad)
            continue
        scan.names.append(name)
        if scan.index is not None and name not in listed:
            scan.add(name, "unlisted", "not in INDEX.txt; used anyway")
    if scan.index is not None:
        for name in dict.fromkeys(scan.index):
            if name not in entries:
                scan.add(name, "missing", "listed in INDEX.txt but not in the folder")
    return scan


@dataclass
class RawFrame:
    """The decoded files of one synchronised frame."""

    raw_depth: np.ndarray
    rgb: np.ndarray
    accel: AccelSample | None


def read_raw_frame(scene_dir: Path, depth: str, rgb: str, accel: str | None) -> RawFrame:
    """Decode the three files of a frame (raises :class:`InputFormatError` naming the file)."""
    raw = rawdump.read_depth_pgm(scene_dir / depth)
    image = rawdump.read_rgb_ppm(scene_dir / rgb)
    sample = rawdump.read_accel_dump(scene_dir / accel) if accel else None
    return RawFrame(raw, image, sample)


def is_scene_dir(path: Path) -> bool:
    """A folder is a scene if it has an INDEX.txt or any ``d-*.pgm`` file."""
    if (path / rawdump.INDEX_NAME).is_file():
        return True
    return any(n.startswith("d-") and n.endswith(".pgm") for n in os.listdir(path))


def find_scenes(root: str | os.PathLike, *, max_depth: int = 3) -> list[Path]:
    """The scene folders under ``root`` (sorted by path), or ``[root]`` if it is itself a scene.

    Scenes may be nested up to ``max_depth`` levels, as in the NYU V2 raw release
    (``bedrooms_part1/bedroom_0001``); a scene folder's own subfolders are not searched. Two
    scenes with the same folder name are refused (their frame ids would collide).
    """
    root = Path(root)
    if not root.is_dir():
        raise UserError("the scenes folder does not exist", path=root)
    if is_scene_dir(root):
        from nyud.io import check_utf8_name

        check_utf8_name(root.resolve(), what="scene folder")
        return [root]
    scenes: list[Path] = []
    level = [root]
    for _ in range(max_depth):
        nxt = []
        for folder in level:
            for child in sorted(p for p in folder.iterdir() if p.is_dir() and not p.name.startswith(".")):
                (scenes if is_scene_dir(child) else nxt).append(child)
        level = nxt
    if not scenes:
        raise UserError("no scene folders (with INDEX.txt or d-*.pgm files) found", path=root)
    from nyud.io import check_utf8_name

    seen: dict[str, Path] = {}
    for scene in scenes:
        check_utf8_name(scene, what="scene folder")
        if scene.name in seen:
            raise UserError("two scene folders have the same name (frame ids would collide)",
                            path=scene, expected="unique scene names", got=str(seen[scene.name]))
        seen[scene.name] = scene
    return sorted(scenes)
