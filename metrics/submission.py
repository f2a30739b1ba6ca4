"""Reading submissions safely: folder or zip, manifest, PNG and JSON payloads.

A submission (docs/submission-format.md) is a folder or a zip archive holding ``manifest.json``
and, per task, one 16-bit PNG per frame at ``<scene_id>/<depth stem>.png`` (semantic, instance,
extent) or one JSON file (``support.json``, ``structure.json``).

Nothing here writes anywhere: archives are never extracted to disk — members are read into
memory one at a time, after checking their names (no absolute paths, no ``..``, no symlinks),
their number, their declared and actual sizes and their compression ratio (zip bombs). A folder
is walked without following symbolic links, and only its regular files are read (a FIFO,
socket or device file is a problem, never opened). PNG dimensions and pixel format are read from the
``IHDR`` header before any decoding, so a small file cannot decode into a huge image.

Problems are collected, not raised one by one: :class:`Submission` keeps a list of
human-readable problem lines (each naming the file or frame, the field, and expected vs got),
and the scorer raises one :class:`nyud.errors.SubmissionError` with all of them.
"""

from __future__ import annotations

import json
import math
import os
import stat
import struct
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath
from typing import Any

import numpy as np

from nyud.errors import SubmissionError

MANIFEST = "manifest.json"
MANIFEST_KEYS = ("method", "task", "dataset")
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


@dataclass(frozen=True)
class Limits:
    """Safety limits for reading a submission (defaults fit a full NYU V2-size split)."""

    max_files: int = 20_000
    max_member_bytes: int = 64 * 2**20
    max_total_bytes: int = 2 * 2**30
    max_ratio: float = 200.0
    max_json_bytes: int = 256 * 2**20


def problem(message: str, *, where: str | None = None, field: str | None = None,
            expected: Any = None, got: Any = None) -> str:
    """One problem line in the style of :class:`nyud.errors.NyudError`."""
    parts = [p for p in (where, f"field '{field}'" if field else None) if p]
    text = ": ".join(parts + [message])
    if expected is not None or got is not None:
        text += f" (expected {expected if isinstance(expected, str) else repr(expected)}, " \
                f"got {got if isinstance(got, str) else repr(got)})"
    return text


@dataclass(frozen=True)
class Manifest:
    """The submission's ``manifest.json``."""

    method: str
    task: str
    dataset: str
    split: str | None
    split_set: str | None
    config: dict
    raw: dict

    @property
    def dataset_name(self) -> str:
        return self.dataset.partition("@")[0]

    @property
    def dataset_version(self) -> str:
        return self.dataset.partition("@")[2]


@dataclass
class Submission:
    """An opened submission: its manifest, its files, and the problems found so far.

    The object is picklable (it holds only the path and the file index), so dask workers can
    read payloads themselves.
    """

    path: Path
    kind: str  # "folder" or "zip"
    prefix: str
    files: dict[str, int]  # member name (relative to prefix) -> declared size
    limits: Limits
    manifest: Manifest | None = None
    problems: list[str] = field(default_factory=list)
    _zip: Any = field(default=None, repr=False, compare=False)

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        state["_zip"] = None
        return state

    def read(self, name: str) -> bytes:
        """The bytes of member ``name`` (relative to the submission root), size-limited.

        Raises
        ------
        SubmissionError
            The file is larger than allowed, or an archive member cannot be read (bad CRC,
            truncated or corrupt data, unsupported compression): "unreadable archive member".
        """
        limit = self.limits.max_json_bytes if name.endswith(".json") else self.limits.max_member_bytes
        if self.kind == "folder":
            target = self.path / self.prefix / name
            with open(target, "rb") as handle:
                data = handle.read(limit + 1)
        else:
            try:
                if self._zip is None:
                    self._zip = zipfile.ZipFile(self.path)
                with self._zip.open(self.prefix + name) as handle:
                    data = handle.read(limit + 1)
            except (zipfile.BadZipFile, zlib.error, NotImplementedError, OSError, EOFError) as exc:
                message = f"unreadable archive member ({type(exc).__name__}: {exc})"
                raise SubmissionError(message, path=self.path, field=name,
                                      problems=[problem(message, where=name)]) from None
        if len(data) > limit:
            raise SubmissionError(problem("file is larger than allowed", where=name,
                                          expected=f"<= {limit} bytes", got=f"> {limit} bytes"))
        return data

    @property
    def png_frames(self) -> dict[str, list[str]]:
        """Frame id -> member names of the PNGs claiming it (several = duplicates)."""
        frames: dict[str, list[str]] = {}
        for name in self.files:
            if name.lower().endswith(".png"):
                fid = name[: -len(".png")]
                frames.setdefault(fid.lower(), []).append(name)
        return frames

    def close(self) -> None:
        if self._zip is not None:
            self._zip.close()
            self._zip = None


def _safe_member(name: str) -> str | None:
    """Why a member name is unsafe, or None."""
    if not name or "\x00" in name:
        return "empty name or NUL byte"
    if name.startswith(("/", "\\")) or (len(name) > 1 and name[1] == ":"):
        return "absolute path"
    if "\\" in name:
        return "backslash in path"
    parts = PurePosixPath(name).parts
    if any(p == ".." for p in parts):
        return "'..' in path (outside the submission)"
    return None


def _open_zip(path: Path, limits: Limits, problems: list[str]) -> dict[str, int]:
    try:
        archive = zipfile.ZipFile(path)
    except (zipfile.BadZipFile, OSError) as exc:
        raise SubmissionError(f"not a readable zip archive ({exc})", path=path,
                              problems=[problem(f"not a readable zip archive ({exc})", where=str(path))]) from None
    with archive:
        infos = archive.infolist()
        if len(infos) > limits.max_files:
            raise SubmissionError("too many files in the archive", path=path, problems=[problem(
                "too many files in the archive", where=str(path), expected=f"<= {limits.max_files}",
                got=len(infos))])
        files: dict[str, int] = {}
        total = 0
        for info in infos:
            name = info.filename
            why = _safe_member(name)
            if why:
                problems.append(problem(f"unsafe archive member ({why}); not read", where=name))
                continue
            mode = info.external_attr >> 16
            if stat.S_ISLNK(mode):
                problems.append(problem("symbolic link in the archive; not read", where=name))
                continue
            if info.is_dir():
                continue
            if info.flag_bits & 0x1:
                problems.append(problem("encrypted archive member; not read", where=name))
                continue
            total += info.file_size
            if info.file_size > limits.max_member_bytes and not name.endswith(".json"):
                problems.append(problem("file is larger than allowed", where=name,
                                        expected=f"<= {limits.max_member_bytes} bytes", got=info.file_size))
                continue
            if info.compress_size and info.file_size / info.compress_size > limits.max_ratio \
                    and info.file_size > 1 << 20:
                problems.append(problem("suspicious compression ratio (zip bomb?); not read", where=name,
                                        expected=f"<= {limits.max_ratio:g}",
                                        got=round(info.file_size / info.compress_size)))
                continue
            if name in files:
                problems.append(problem("the archive holds this file twice", where=name))
                continue
            files[name] = info.file_size
        if total > limits.max_total_bytes:
            raise SubmissionError("archive uncompresses to more than allowed", path=path, problems=[problem(
                "archive uncompresses to more than allowed", where=str(path),
                expected=f"<= {limits.max_total_bytes} bytes", got=total)])
    return files


def _walk_folder(root: Path, limits: Limits, problems: list[str]) -> dict[str, int]:
    files: dict[str, int] = {}
    total = 0
    for dirpath, dirnames, filenames in os.walk(root, followlinks=False):
        base = Path(dirpath)
        for d in list(dirnames):
            if (base / d).is_symlink():
                problems.append(problem("symbolic link in the submission; not followed",
                                        where=str((base / d).relative_to(root))))
                dirnames.remove(d)
        for f in filenames:
            full = base / f
            rel = full.relative_to(root).as_posix()
            if full.is_symlink():
                problems.append(problem("symbolic link in the submission; not followed", where=rel))
                continue
            info = full.lstat()
            if not stat.S_ISREG(info.st_mode):  # a FIFO would block the reader forever
                kind = ("FIFO" if stat.S_ISFIFO(info.st_mode) else "socket" if stat.S_ISSOCK(info.st_mode)
                        else "device" if stat.S_ISCHR(info.st_mode) or stat.S_ISBLK(info.st_mode)
                        else "special file")
                problems.append(problem(f"not a regular file ({kind}); not read", where=rel,
                                        expected="regular files only", got=kind))
                continue
            size = info.st_size
            total += size
            files[rel] = size
            if len(files) > limits.max_files:
                raise SubmissionError("too many files in the submission", path=root, problems=[problem(
                    "too many files in the submission", where=str(root),
                    expected=f"<= {limits.max_files}", got=f"> {limits.max_files}")])
    if total > limits.max_total_bytes:
        raise SubmissionError("submission is larger than allowed", path=root, problems=[problem(
            "submission is larger than allowed", where=str(root),
            expected=f"<= {limits.max_total_bytes} bytes", got=total)])
    return files


def open_submission(path: str | Path, *, limits: Limits = Limits()) -> Submission:
    """Index a submission folder or zip and read its manifest (problems are collected).

    Raises
    ------
    SubmissionError
        Only when nothing more can be checked: the path does not exist, the archive cannot be
        opened, or a size/count limit is exceeded.
    """
    path = Path(path)
    problems: list[str] = []
    if path.is_dir():
        kind = "folder"
        files = _walk_folder(path, limits, problems)
    elif path.is_file():
        kind = "zip"
        files = _open_zip(path, limits, problems)
    else:
        raise SubmissionError("submission not found (a folder or a .zip)", path=path,
                              problems=[problem("submission not found", where=str(path))])
    prefix = ""
    if MANIFEST not in files:
        # a zip of a folder: everything under one top-level folder holding the manifest
        tops = {n.split("/", 1)[0] for n in files}
        if len(tops) == 1 and f"{next(iter(tops))}/{MANIFEST}" in files:
            prefix = next(iter(tops)) + "/"
            files = {n[len(prefix):]: s for n, s in files.items()}
    sub = Submission(path, kind, prefix, files, limits, problems=problems)
    sub.manifest = _read_manifest(sub)
    return sub


def _read_manifest(sub: Submission) -> Manifest | None:
    if MANIFEST not in sub.files:
        sub.problems.append(problem("the submission has no manifest.json", where=str(sub.path)))
        return None
    try:
        raw = strict_json_loads(sub.read(MANIFEST))
    except SubmissionError as exc:
        sub.problems.extend(p if p.startswith(MANIFEST) else f"{MANIFEST}: {p}" for p in exc.problems or [str(exc)])
        return None
    where = MANIFEST
    if not isinstance(raw, dict):
        sub.problems.append(problem("must be a JSON object", where=where, got=type(raw).__name__))
        return None
    bad = False
    for key in MANIFEST_KEYS:
        if not isinstance(raw.get(key), str) or not raw.get(key, "").strip():
            sub.problems.append(problem("missing or empty", where=where, field=key,
                                        expected="a non-empty string", got=raw.get(key)))
            bad = True
    task = raw.get("task")
    from nyud.metrics.tasks import task_names

    if isinstance(task, str) and task not in task_names():
        sub.problems.append(problem("unknown task", where=where, field="task",
                                    expected=" | ".join(task_names()), got=task))
        bad = True
    elif isinstance(task, str):
        from nyud.metrics.tasks import get_task

        if not get_task(task).scored:
            scored = [name for name in task_names() if get_task(name).scored]
            sub.problems.append(problem("this task is recorded by its driver, not scored from a "
                                        "submission (docs/metrics.md)", where=where, field="task",
                                        expected=" | ".join(scored), got=task))
            bad = True
    dataset = raw.get("dataset")
    if isinstance(dataset, str) and dataset:
        name, sep, version = dataset.partition("@")
        if not name or not sep or not version:
            sub.problems.append(problem("a dataset is named NAME@VERSION", where=where,
                                        field="dataset", expected="NAME@VERSION", got=dataset))
            bad = True
    for key in ("split", "split_set"):
        if key in raw and (not isinstance(raw[key], str) or not raw[key]):
            sub.problems.append(problem("must be a non-empty string", where=where, field=key,
                                        expected="e.g. 'test'", got=raw[key]))
            bad = True
    config = raw.get("config", {})
    if not isinstance(config, dict):
        sub.problems.append(problem("must be an object", where=where, field="config",
                                    expected="{...}", got=type(config).__name__))
        bad = True
    if bad:
        return None
    return Manifest(raw["method"], task, dataset, raw.get("split"), raw.get("split_set"),
                    config, raw)


def strict_json_loads(data: bytes) -> Any:
    """Parse JSON, refusing NaN/Infinity and duplicate keys (the stdlib accepts both)."""
    def no_constants(token: str):
        raise ValueError(f"{token} is not valid JSON (use null)")

    def no_duplicates(pairs):
        seen = {}
        for key, value in pairs:
            if key in seen:
                raise ValueError(f"duplicate key {key!r}")
            seen[key] = value
        return seen

    try:
        text = data.decode("utf-8")
        return json.loads(text, parse_constant=no_constants, object_pairs_hook=no_duplicates)
    except (UnicodeDecodeError, ValueError) as exc:
        raise SubmissionError("malformed JSON", problems=[problem(f"malformed JSON ({exc})")]) from None
    except RecursionError:  # e.g. "[" * 100000: Python's parser gives up, nothing is lost
        raise SubmissionError("malformed JSON", problems=[problem(
            "malformed JSON (nested too deeply)", expected="nesting depth < ~1000")]) from None


@dataclass(frozen=True)
class PngHeader:
    width: int
    height: int
    bit_depth: int
    color_type: int  # 0 grey, 2 RGB, 3 palette, 4 grey+alpha, 6 RGBA


def png_header(data: bytes) -> PngHeader | None:
    """Read a PNG's ``IHDR`` (dimensions and pixel format) without decoding; None if not a PNG."""
    if len(data) < 33 or data[:8] != PNG_SIGNATURE or data[12:16] != b"IHDR":
        return None
    width, height, depth, color = struct.unpack(">IIBB", data[16:26])
    return PngHeader(width, height, depth, color)


def decode_label_png(data: bytes, *, where: str, shape: tuple[int, int]) -> tuple[np.ndarray | None, list[str]]:
    """Decode a 16-bit single-channel PNG of the expected ``(H, W)``; returns (array, problems)."""
    import cv2

    header = png_header(data)
    if header is None:
        return None, [problem("not a PNG file (bad signature or header)", where=where)]
    problems = []
    if (header.height, header.width) != tuple(shape):
        problems.append(problem("wrong image size", where=where, expected=f"{shape[1]}x{shape[0]}",
                                got=f"{header.width}x{header.height}"))
    if header.bit_depth != 16 or header.color_type != 0:
        kinds = {0: "grey", 2: "RGB", 3: "palette", 4: "grey+alpha", 6: "RGBA"}
        problems.append(problem("wrong pixel format", where=where, expected="16-bit greyscale",
                                got=f"{header.bit_depth}-bit {kinds.get(header.color_type, header.color_type)}"))
    if problems:
        return None, problems
    try:
        image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    except cv2.error as exc:
        image = None
        reason = str(exc).strip().splitlines()[-1]
    else:
        reason = "truncated or corrupt image data"
    if image is None or image.shape != tuple(shape) or image.dtype != np.uint16:
        return None, [problem(f"unreadable PNG ({reason})", where=where)]
    return image, []


def is_nan_like(value: Any) -> bool:
    return isinstance(value, float) and (math.isnan(value) or math.isinf(value))
