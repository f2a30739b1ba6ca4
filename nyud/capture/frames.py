"""The extracted-frame files: ``FRAMES/<scene_id>/<depth stem>.npz`` + ``.json``.

This is the contract between ``nyud extract`` (writes), ``nyud fill`` (reads and writes a new
folder with ``filled_depth``) and ``nyud build`` (reads). Layout of a frames folder::

    FRAMES/camera.json                      the CameraParams used for registration
    FRAMES/<scene_id>/<depth stem>.npz      arrays: rgb (H,W,3 uint8), depth (H,W float32, NaN
                                            holes), raw_depth (uint16, depth-camera plane),
                                            filled_depth (float32, only after nyud fill)
    FRAMES/<scene_id>/<depth stem>.json     metadata (below); written after the .npz, so its
                                            presence marks a complete frame
    FRAMES/extract-report.json              what nyud extract did (see nyud.capture.extract)

The JSON sidecar holds ``schema`` (``"nyud.frame/1"``), ``frame_id``, ``scene_id``,
``scene_type``, ``depth_time``/``rgb_time``/``accel_time`` (host Unix seconds), ``accel``
(raw counts ``x y z tilt_angle tilt_status`` or null), ``npz_sha256`` (hash of the .npz bytes,
used to verify and resume) and any extra keys the writer passed (``nyud extract`` adds
``sources`` — the raw file names — ``input_key`` and ``registration``).

The ``.npz`` is written deterministically (fixed zip timestamps, sorted members), so equal
frames give byte-identical files and equal hashes, whichever worker wrote them.
"""

from __future__ import annotations

import hashlib
import io
import json
import zipfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from nyud.camera import CameraParams
from nyud.errors import InputFormatError, UserError, ValidationError
from nyud.io import atomic_write_bytes, atomic_write_text, npz_bytes
from nyud.records import AccelSample, Frame

__all__ = [
    "FRAME_SCHEMA",
    "CAMERA_FILE",
    "scene_type_of",
    "frame_paths",
    "encode_npz",
    "write_extracted_frame",
    "read_extracted_frame",
    "read_frame_meta",
    "read_extracted_frames",
    "list_frame_ids",
    "verify_frame",
    "write_camera",
    "read_camera",
]

FRAME_SCHEMA = "nyud.frame/1"
CAMERA_FILE = "camera.json"
_ARRAYS = ("rgb", "depth", "raw_depth", "filled_depth")


def scene_type_of(scene_id: str) -> str:
    """Scene category from a scene id, as the toolbox's ``get_scene_type_from_scene.m``.

    ``ind = regexp(scene, '\\d+\\w?'); sceneType = scene(1:ind-2)``: everything before the
    character preceding the first digit, e.g. ``living_room_0002k`` -> ``living_room``. An id
    without digits is its own type.
    """
    for i, ch in enumerate(scene_id):
        if ch.isdigit():
            return scene_id[: max(i - 1, 0)]
    return scene_id


@dataclass(frozen=True)
class FramePaths:
    npz: Path
    meta: Path


def frame_paths(folder: str | Path, frame_id: str) -> FramePaths:
    """Where frame ``"<scene>/<stem>"`` lives in a frames folder."""
    scene, sep, stem = frame_id.partition("/")
    if not sep or not scene or not stem or "/" in stem or scene in (".", ".."):
        raise UserError("a frame id is '<scene_id>/<depth file stem>'", field="frame_id",
                        expected="scene/stem", got=frame_id)
    base = Path(folder) / scene / stem
    return FramePaths(base.with_name(stem + ".npz"), base.with_name(stem + ".json"))


def encode_npz(arrays: dict[str, np.ndarray]) -> bytes:
    """A ``.npz`` with fixed timestamps: same arrays -> same bytes (:func:`nyud.io.npz_bytes`)."""
    return npz_bytes(arrays, compresslevel=1)


def _accel_to_dict(sample: AccelSample | None) -> dict | None:
    if sample is None:
        return None
    return {"x": int(sample.x), "y": int(sample.y), "z": int(sample.z),
            "tilt_angle": int(sample.tilt_angle), "tilt_status": int(sample.tilt_status)}


_ACCEL_KEYS = ("x", "y", "z", "tilt_angle", "tilt_status")


def _accel_from_dict(accel, path: Path, frame_id: str) -> AccelSample | None:
    """The sidecar's ``accel`` object as an :class:`AccelSample` (``None`` when absent)."""
    if not accel:
        return None
    if not (isinstance(accel, dict) and {"x", "y", "z"} <= set(accel) <= set(_ACCEL_KEYS)):
        raise InputFormatError("bad accelerometer sample in the sidecar", path=path, frame=frame_id,
                               field="accel", expected=f"an object with keys {', '.join(_ACCEL_KEYS)}",
                               got=sorted(accel) if isinstance(accel, dict) else type(accel).__name__)
    if not all(isinstance(v, int) and not isinstance(v, bool) for v in accel.values()):
        raise InputFormatError("accelerometer sample values must be integers", path=path,
                               frame=frame_id, field="accel", expected="integers", got=accel)
    try:
        return AccelSample(**accel)
    except ValidationError as exc:
        raise InputFormatError(f"bad accelerometer sample ({exc})", path=path, frame=frame_id,
                               field="accel") from None


def write_extracted_frame(folder: str | Path, frame: Frame, *, meta: dict | None = None) -> str:
    """Write ``frame`` into a frames folder atomically; returns the ``.npz``'s sha256.

    The ``.npz`` is written first, then the JSON sidecar (carrying the hash), each atomically,
    so a reader never sees a sidecar without its complete arrays. ``meta`` adds keys to the
    sidecar (the standard keys win).
    """
    paths = frame_paths(folder, frame.frame_id)
    arrays = {key: getattr(frame, key) for key in _ARRAYS if getattr(frame, key) is not None}
    payload = encode_npz(arrays)
    digest = hashlib.sha256(payload).hexdigest()
    record = dict(meta or {})
    record.update({
        "schema": FRAME_SCHEMA,
        "frame_id": frame.frame_id,
        "scene_id": frame.scene_id,
        "scene_type": frame.scene_type,
        "depth_time": frame.depth_time,
        "rgb_time": frame.rgb_time,
        "accel_time": frame.accel_time,
        "accel": _accel_to_dict(frame.accel),
        "arrays": sorted(arrays),
        "npz_sha256": digest,
    })
    atomic_write_bytes(paths.npz, payload)
    atomic_write_text(paths.meta, json.dumps(record, indent=1, sort_keys=True) + "\n")
    return digest


def read_frame_meta(folder: str | Path, frame_id: str) -> dict:
    """The JSON sidecar of a frame."""
    path = frame_paths(folder, frame_id).meta
    try:
        meta = json.loads(path.read_text())
    except FileNotFoundError:
        raise InputFormatError("extracted frame metadata not found", path=path, frame=frame_id) from None
    except json.JSONDecodeError as exc:
        raise InputFormatError(f"not valid JSON ({exc.msg})", path=path, frame=frame_id) from None
    if not isinstance(meta, dict) or meta.get("schema") != FRAME_SCHEMA:
        raise InputFormatError("not an extracted-frame sidecar", path=path, frame=frame_id,
                               field="schema", expected=FRAME_SCHEMA,
                               got=meta.get("schema") if isinstance(meta, dict) else type(meta).__name__)
    if meta.get("frame_id", frame_id) != frame_id:
        # a sidecar moved or swapped with another frame's: its arrays belong to another frame
        raise InputFormatError("the sidecar's frame id differs from its path (files moved or "
                               "swapped?)", path=path, frame=frame_id, field="frame_id",
                               expected=frame_id, got=meta.get("frame_id"))
    return meta


def read_extracted_frame(folder: str | Path, frame_id: str, *, verify: bool = False) -> Frame:
    """Read one frame (``verify``: check the ``.npz`` against the sidecar's hash first)."""
    paths = frame_paths(folder, frame_id)
    meta = read_frame_meta(folder, frame_id)
    try:
        data = paths.npz.read_bytes()
    except FileNotFoundError:
        raise InputFormatError("extracted frame arrays not found", path=paths.npz, frame=frame_id) from None
    if verify and hashlib.sha256(data).hexdigest() != meta.get("npz_sha256"):
        raise InputFormatError("frame arrays do not match their recorded hash", path=paths.npz,
                               frame=frame_id, field="npz_sha256", expected=meta.get("npz_sha256"),
                               got=hashlib.sha256(data).hexdigest())
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as npz:
            arrays = {key: npz[key] for key in npz.files}
    except (ValueError, OSError, zipfile.BadZipFile) as exc:
        raise InputFormatError(f"not a readable .npz ({exc})", path=paths.npz, frame=frame_id) from None
    for key in ("rgb", "depth"):
        if key not in arrays:
            raise InputFormatError("extracted frame lacks an array", path=paths.npz, frame=frame_id,
                                   field=key)
    accel = _accel_from_dict(meta.get("accel"), paths.meta, frame_id)
    return Frame(
        rgb=arrays["rgb"], depth=arrays["depth"], filled_depth=arrays.get("filled_depth"),
        raw_depth=arrays.get("raw_depth"),
        accel=accel,
        rgb_time=meta.get("rgb_time"), depth_time=meta.get("depth_time"),
        accel_time=meta.get("accel_time"), frame_id=frame_id,
        scene_id=meta.get("scene_id", frame_id.partition("/")[0]),
        scene_type=meta.get("scene_type", ""),
    )


def list_frame_ids(folder: str | Path) -> list[str]:
    """Ids of the complete frames (those with a JSON sidecar and an .npz), sorted."""
    folder = Path(folder)
    if not folder.is_dir():
        raise UserError("the frames folder does not exist", path=folder)
    from nyud.io import check_utf8_name

    ids = []
    for scene in sorted(p for p in folder.iterdir() if p.is_dir() and not p.name.startswith(".")):
        check_utf8_name(scene, what="scene folder")
        for meta in sorted(scene.glob("*.json")):
            if meta.with_suffix(".npz").is_file():
                check_utf8_name(meta, what="frame file")
                ids.append(f"{scene.name}/{meta.stem}")
    return ids


def read_extracted_frames(folder: str | Path, *, verify: bool = False) -> Iterator[Frame]:
    """Every extracted frame of a frames folder, in frame-id order."""
    for frame_id in list_frame_ids(folder):
        yield read_extracted_frame(folder, frame_id, verify=verify)


def verify_frame(folder: str | Path, frame_id: str) -> bool:
    """Whether the frame's ``.npz`` exists and matches the hash in its sidecar."""
    paths = frame_paths(folder, frame_id)
    try:
        meta = json.loads(paths.meta.read_text())
        data = paths.npz.read_bytes()
    except (OSError, json.JSONDecodeError):
        return False
    return isinstance(meta, dict) and hashlib.sha256(data).hexdigest() == meta.get("npz_sha256")


def write_camera(folder: str | Path, camera: CameraParams) -> None:
    """Write ``FRAMES/camera.json``."""
    camera.save(Path(folder) / CAMERA_FILE)


def read_camera(folder: str | Path) -> CameraParams:
    """Read ``FRAMES/camera.json``."""
    return CameraParams.load(Path(folder) / CAMERA_FILE)
