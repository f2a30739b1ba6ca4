"""How one frame and its annotation are laid out in the version's HDF5 file.

``data.h5`` holds one group per frame at ``/frames/<frame_id>`` (frame ids contain one ``/``,
so scenes become sub-groups). Each frame group has datasets, chunked by row bands and
gzip-compressed (level 1, with byte shuffling) so one frame is read without touching the others:

=================  ==========  ========================================================
dataset            dtype       content
=================  ==========  ========================================================
``rgb``            uint8       (H, W, 3)
``depth``          float32     (H, W) measured metres, NaN = none
``filled_depth``   float32     (H, W), optional
``raw_depth``      uint16      (H, W), optional
``labels``         uint16      (H, W), only for annotated frames
``instances``      uint16      (H, W), only for annotated frames
``support``        int32       (N, 5) rows ``[label, instance, supporter label, supporter
                               instance, type]``; supporter ``(-1, -1)`` = hidden floor
                               (the annotation folders' layout: one codec,
                               :func:`nyud.annotations.io.support_to_array`)
``extra:<name>``   any         optional named per-frame ground truth beyond the
                               annotation, e.g. ``extra:extent`` (bool (H, W): the full
                               extent of the frame's surfaces, for scene-completion scoring)
=================  ==========  ========================================================

and a ``meta`` attribute: canonical JSON of scene id/type, timestamps and accelerometer sample.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np

from nyud.annotations.io import support_from_array, support_to_array
from nyud.records import AccelSample, Annotation, Frame
from nyud.store.hashing import canonical_json

FRAME_ARRAYS = ("rgb", "depth", "filled_depth", "raw_depth")
ANNOTATION_ARRAYS = ("labels", "instances", "support")
EXTRA_PREFIX = "extra:"


def frame_id_problem(frame_id) -> str | None:
    """Why ``frame_id`` cannot name a stored frame, or ``None`` if it can.

    The rules of :func:`nyud.annotations.io.frame_path` (``"<scene_id>/<depth stem>"``: exactly
    one ``/``, no empty, ``.`` or ``..`` part) plus: no control characters and valid UTF-8
    (HDF5 names are UTF-8; a folder name that is not becomes a lone surrogate in Python). Frame
    ids become paths in every export, so an id such as ``../x`` would write outside the output.
    """
    if not isinstance(frame_id, str) or not frame_id:
        return "a frame id is a non-empty string"
    parts = frame_id.split("/")
    if len(parts) != 2 or not all(parts):
        return "a frame id is '<scene_id>/<depth file stem>' (exactly one '/')"
    if any(p in (".", "..") for p in parts):
        return "a frame id has no '.' or '..' parts"
    if any(ord(c) < 32 or ord(c) == 127 or "\x80" <= c <= "\x9f" for c in frame_id) or "\\" in frame_id:
        return "a frame id has no control characters or backslashes"
    try:
        frame_id.encode("utf-8")
    except UnicodeEncodeError:
        return "a frame id is valid UTF-8 (a file or folder name that is not cannot be stored)"
    return None


@dataclass(frozen=True)
class EncodedFrame:
    """A frame flattened to named arrays plus JSON metadata (what is stored and hashed)."""

    arrays: dict[str, np.ndarray]
    meta: dict


def frame_meta(frame: Frame) -> dict:
    accel = None
    if frame.accel is not None:
        a = frame.accel
        accel = [int(a.x), int(a.y), int(a.z), int(a.tilt_angle), int(a.tilt_status)]
    return {
        "scene_id": frame.scene_id,
        "scene_type": frame.scene_type,
        "rgb_time": frame.rgb_time,
        "depth_time": frame.depth_time,
        "accel_time": frame.accel_time,
        "accel": accel,
    }


def encode(frame: Frame, annotation: Annotation | None,
           extras: dict[str, np.ndarray] | None = None) -> EncodedFrame:
    arrays: dict[str, np.ndarray] = {"rgb": frame.rgb, "depth": frame.depth}
    if frame.filled_depth is not None:
        arrays["filled_depth"] = frame.filled_depth
    if frame.raw_depth is not None:
        arrays["raw_depth"] = frame.raw_depth
    if annotation is not None:
        arrays["labels"] = annotation.labels
        arrays["instances"] = annotation.instances
        arrays["support"] = support_to_array(annotation.support)
    for name, array in (extras or {}).items():
        arrays[f"{EXTRA_PREFIX}{name}"] = np.asarray(array)
    return EncodedFrame(arrays={k: np.ascontiguousarray(v) for k, v in arrays.items()}, meta=frame_meta(frame))


def decode_frame(frame_id: str, arrays: dict[str, np.ndarray], meta: dict) -> Frame:
    accel = AccelSample(*meta["accel"]) if meta.get("accel") else None
    return Frame(
        rgb=arrays["rgb"], depth=arrays["depth"], filled_depth=arrays.get("filled_depth"),
        raw_depth=arrays.get("raw_depth"), accel=accel, rgb_time=meta.get("rgb_time"),
        depth_time=meta.get("depth_time"), accel_time=meta.get("accel_time"), frame_id=frame_id,
        scene_id=meta.get("scene_id", ""), scene_type=meta.get("scene_type", ""),
    )


def decode_annotation(frame_id: str, arrays: dict[str, np.ndarray], names: tuple[str, ...]) -> Annotation | None:
    if "labels" not in arrays:
        return None
    return Annotation(labels=arrays["labels"], instances=arrays["instances"], names=names,
                      support=support_from_array(arrays.get("support", np.zeros((0, 5), np.int32)),
                                                 frame=frame_id),
                      frame_id=frame_id)


def meta_to_attr(meta: dict) -> str:
    return canonical_json(meta)


def meta_from_attr(text: str | bytes) -> dict:
    return json.loads(text.decode() if isinstance(text, bytes) else text)
