"""The core records every part of nyud shares: frames, annotations, support relations.

Conventions (used everywhere in nyud; convert only at the edges, when reading or writing a
foreign format):

- Images are row-major ``(H, W[, C])`` NumPy arrays; ``(0, 0)`` is the top-left pixel.
- **Depth is float32 metres with NaN for "no measurement"** (holes, shadows, out of range).
  NaN cannot be mistaken for a real distance and ``np.isfinite(depth)`` is the valid mask; the
  NYU files' 0-for-hole convention is converted on read and write.
- Raw depth is the Kinect's uint16 11-bit disparity value (2047 = no return), as in the dumps.
- Labels are uint16 indices into a 1-based class-name vocabulary; 0 = unlabelled.
- Instances are uint16 indices *within a class* (1st chair = 1, 2nd chair = 2, ...), 0 where the
  label is 0, as in ``nyu_depth_v2_labeled.mat``. A region is identified by its
  :class:`RegionKey` ``(label, instance)``, which survives crops and renumbering; the NYU
  per-image region numbering is derived from it by :func:`nyud.regions.region_map`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum
from typing import NamedTuple

import numpy as np

from nyud.errors import ValidationError

#: libfreenect's FREENECT_COUNTS_PER_G: raw accelerometer counts per 1 g
ACCEL_COUNTS_PER_G = 819.0
#: standard gravity (m/s^2), as libfreenect uses for its m/s^2 conversion
STANDARD_GRAVITY = 9.80665
#: raw Kinect depth value meaning "no measurement"
RAW_DEPTH_INVALID = 2047


@dataclass(frozen=True)
class AccelSample:
    """One Kinect accelerometer/tilt reading, as dumped in an ``a-*.dump`` file.

    Attributes
    ----------
    x, y, z
        Raw accelerometer counts (int16; ``FREENECT_COUNTS_PER_G = 819`` counts per g).
    tilt_angle
        Raw tilt motor angle (int8, half-degrees: ``degrees = tilt_angle / 2``).
    tilt_status
        Tilt motor status code (0 stopped, 1 limit, 4 moving).
    """

    x: int
    y: int
    z: int
    tilt_angle: int = 0
    tilt_status: int = 0

    def __post_init__(self) -> None:
        for name in ("x", "y", "z"):
            value = getattr(self, name)
            if not -32768 <= int(value) <= 32767:
                raise ValidationError("accelerometer count out of int16 range", field=name,
                                      expected="-32768..32767", got=value)
        if not -128 <= int(self.tilt_angle) <= 127:
            raise ValidationError("tilt angle out of int8 range", field="tilt_angle",
                                  expected="-128..127", got=self.tilt_angle)

    @property
    def acceleration(self) -> np.ndarray:
        """Acceleration in m/s^2 (``raw / 819 * 9.80665``, libfreenect's conversion)."""
        return np.array([self.x, self.y, self.z], dtype=np.float64) / ACCEL_COUNTS_PER_G * STANDARD_GRAVITY

    @property
    def tilt_degrees(self) -> float:
        return self.tilt_angle / 2.0


@dataclass
class Frame:
    """One synchronised RGB-D frame.

    Attributes
    ----------
    rgb
        ``(H, W, 3)`` uint8 RGB image.
    depth
        ``(H, W)`` float32 measured depth in metres, NaN where missing (NYU's ``rawDepths``).
        Registered to ``rgb`` unless the frame comes straight from a raw dump (then it is in
        the depth camera's image plane).
    filled_depth
        Optional ``(H, W)`` float32 hole-filled depth in metres, finite everywhere (NYU's
        ``depths``), produced by :mod:`nyud.capture.fill`.
    raw_depth
        Optional ``(H, W)`` uint16 raw Kinect depth (11-bit disparity, 2047 = none).
    accel
        Optional accelerometer sample nearest in time.
    rgb_time, depth_time, accel_time
        Host timestamps (Unix seconds) of the three streams, if known.
    frame_id
        Stable identifier: ``"<scene_id>/<depth file stem>"`` for frames from a raw dump.
    scene_id
        Scene folder name, e.g. ``"bedroom_0001"``.
    scene_type
        Scene category, e.g. ``"bedroom"`` (``scene_id`` without its trailing number and letter).
    """

    rgb: np.ndarray
    depth: np.ndarray
    filled_depth: np.ndarray | None = None
    raw_depth: np.ndarray | None = None
    accel: AccelSample | None = None
    rgb_time: float | None = None
    depth_time: float | None = None
    accel_time: float | None = None
    frame_id: str = ""
    scene_id: str = ""
    scene_type: str = ""

    def __post_init__(self) -> None:
        where = {"frame": self.frame_id or None}
        rgb, depth = self.rgb, self.depth
        if not isinstance(rgb, np.ndarray) or rgb.ndim != 3 or rgb.shape[2] != 3:
            raise ValidationError("rgb must be an H x W x 3 array", field="rgb",
                                  expected="(H, W, 3)", got=getattr(rgb, "shape", type(rgb).__name__), **where)
        if rgb.dtype != np.uint8:
            raise ValidationError("rgb must be uint8", field="rgb", expected="uint8", got=str(rgb.dtype), **where)
        if not isinstance(depth, np.ndarray) or depth.shape != rgb.shape[:2]:
            raise ValidationError("depth must have the rgb image's height and width", field="depth",
                                  expected=rgb.shape[:2], got=getattr(depth, "shape", None), **where)
        if depth.dtype != np.float32:
            raise ValidationError("depth must be float32 metres (NaN = missing)", field="depth",
                                  expected="float32", got=str(depth.dtype), **where)
        finite = depth[np.isfinite(depth)]
        if finite.size and finite.min() <= 0:
            raise ValidationError("depth must be positive metres with NaN for missing (not 0 or inf)",
                                  field="depth", expected="> 0 or NaN", got=float(finite.min()), **where)
        if np.isinf(depth).any():
            raise ValidationError("depth contains inf", field="depth", expected="finite or NaN", got="inf", **where)
        if self.filled_depth is not None:
            filled = self.filled_depth
            if filled.shape != depth.shape or filled.dtype != np.float32:
                raise ValidationError("filled_depth must be float32 with the depth's shape",
                                      field="filled_depth", expected=f"float32 {depth.shape}",
                                      got=f"{filled.dtype} {filled.shape}", **where)
            if not np.isfinite(filled).all():
                raise ValidationError("filled_depth must be finite everywhere", field="filled_depth",
                                      expected="finite", got="NaN or inf", **where)
        if self.raw_depth is not None:
            raw = self.raw_depth
            if raw.dtype != np.uint16 or raw.ndim != 2:
                raise ValidationError("raw_depth must be a 2-D uint16 array", field="raw_depth",
                                      expected="uint16 (H, W)", got=f"{raw.dtype} {raw.shape}", **where)
            if raw.size and int(raw.max()) > RAW_DEPTH_INVALID:
                raise ValidationError("raw depth is 11-bit", field="raw_depth",
                                      expected=f"<= {RAW_DEPTH_INVALID}", got=int(raw.max()), **where)

    @property
    def height(self) -> int:
        return int(self.rgb.shape[0])

    @property
    def width(self) -> int:
        return int(self.rgb.shape[1])

    @property
    def valid_depth(self) -> np.ndarray:
        """Boolean mask of pixels with a depth measurement."""
        return np.isfinite(self.depth)


class RegionKey(NamedTuple):
    """Stable identity of an annotated region: ``(class label, instance within class)``."""

    label: int
    instance: int


class SupportType(IntEnum):
    """Support relation type, numbered as in NYU's ``support_labels.mat`` (thesis section 7.1)."""

    FROM_BELOW = 1
    FROM_BEHIND = 2


@dataclass(frozen=True)
class SupportRelation:
    """``supported`` is physically supported by ``supporter``.

    ``supporter is None`` means "supported by the hidden floor": a floor that is not visible in
    the image (NYU's supporter id ``-1``). Floor regions themselves carry no relation; the NYU
    ``[id 0 0]`` floor rows are produced on export.
    """

    supported: RegionKey
    supporter: RegionKey | None
    type: SupportType

    def __post_init__(self) -> None:
        object.__setattr__(self, "supported", RegionKey(*self.supported))
        if self.supporter is not None:
            object.__setattr__(self, "supporter", RegionKey(*self.supporter))
        try:
            object.__setattr__(self, "type", SupportType(int(self.type)))
        except ValueError:
            raise ValidationError("support type must be 1 (from below) or 2 (from behind)",
                                  field="type", expected="1 or 2", got=self.type) from None
        if self.supporter == self.supported:
            raise ValidationError("a region cannot support itself", field="supporter",
                                  expected=f"a region other than {tuple(self.supported)}",
                                  got=tuple(self.supporter))


@dataclass
class Annotation:
    """Dense labels of one frame and the support relations between its regions.

    Attributes
    ----------
    labels
        ``(H, W)`` uint16 class labels, indices into ``names`` (1-based); 0 = unlabelled.
    instances
        ``(H, W)`` uint16 instance index within the pixel's class; 0 where ``labels == 0``.
    names
        Class-name vocabulary: ``names[k - 1]`` is the name of label ``k``.
    support
        Support relations between regions of this frame.
    """

    labels: np.ndarray
    instances: np.ndarray
    names: tuple[str, ...]
    support: tuple[SupportRelation, ...] = field(default_factory=tuple)
    frame_id: str = ""

    def __post_init__(self) -> None:
        where = {"frame": self.frame_id or None}
        self.names = tuple(self.names)
        self.support = tuple(self.support)
        for name in ("labels", "instances"):
            array = getattr(self, name)
            if not isinstance(array, np.ndarray) or array.ndim != 2 or array.dtype != np.uint16:
                raise ValidationError(f"{name} must be a 2-D uint16 array", field=name,
                                      expected="uint16 (H, W)",
                                      got=f"{getattr(array, 'dtype', type(array).__name__)} {getattr(array, 'shape', '')}",
                                      **where)
        if self.instances.shape != self.labels.shape:
            raise ValidationError("instances must have the labels' shape", field="instances",
                                  expected=self.labels.shape, got=self.instances.shape, **where)
        if self.labels.size and int(self.labels.max()) > len(self.names):
            raise ValidationError("label index beyond the vocabulary", field="labels",
                                  expected=f"<= {len(self.names)}", got=int(self.labels.max()), **where)
        if np.any(self.instances[self.labels == 0]):
            raise ValidationError("unlabelled pixels must have instance 0", field="instances",
                                  expected=0, got="non-zero instance on label 0", **where)

    @property
    def shape(self) -> tuple[int, int]:
        return (int(self.labels.shape[0]), int(self.labels.shape[1]))

    def region_keys(self) -> list[RegionKey]:
        """Every ``(label, instance)`` present, in NYU order (sorted by label, then instance)."""
        from nyud.regions import region_keys

        return region_keys(self.labels, self.instances)
