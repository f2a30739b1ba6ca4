"""Frame synchronisation exactly as the NYU toolbox's ``get_synched_frames.m`` does it.

The Kinect's depth, RGB and accelerometer streams are written as separate files whose names
carry the host time of the write (``d-<host seconds>-<device ts>.pgm``, nyu-formats.md §1;
thesis §3.2.1 "time synchronized image, depth and accelerometer feeds"). The toolbox pairs them
as follows, and :func:`synchronise` reproduces it step for step:

1. list the scene folder and sort the *basenames lexicographically* (ASCII order; equal to
   numeric order only while the host seconds keep their number of digits);
2. split the list into depth (``d``), RGB (``r``) and accelerometer (``a``) files, keeping that
   order; depth is the primary stream: one output frame per depth file;
3. for each depth frame in order, move a pointer over the RGB list (and another over the accel
   list) forward while the next candidate is *not farther* in time than the current one
   (``|t_d - t_next| <= |t_d - t_cur|``: ties advance). The pointers start at the first file
   and are never reset, so an RGB frame may be reused by several depth frames, and a
   candidate earlier than a previous match can never be chosen.

The host time of a file is the toolbox's ``str2double(timeParts{1})``: the first ``-``
separated field after the two-character prefix (:func:`toolbox_host_time`).

The toolbox has no maximum time gap. :func:`synchronise` takes an optional ``max_gap``
(seconds): a depth frame whose matched RGB is farther than that is *dropped* and reported; an
accelerometer sample farther than that is *detached* (the frame keeps no accel) and reported.
With ``max_gap=None`` the result is the toolbox's.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

__all__ = [
    "SyncedFrame",
    "SyncDrop",
    "SyncResult",
    "toolbox_host_time",
    "monotone_nearest",
    "synchronise",
]


@dataclass(frozen=True)
class SyncedFrame:
    """One depth frame with the RGB image and accelerometer sample matched to it.

    ``rgb``/``accel`` are ``None`` only when the scene has no file of that stream (or, for
    ``accel``, when ``max_gap`` detached it).
    """

    depth: str
    rgb: str | None
    accel: str | None
    depth_time: float
    rgb_time: float | None
    accel_time: float | None

    @property
    def stem(self) -> str:
        """The depth file's name without extension: the frame's key within its scene."""
        return self.depth.rsplit(".", 1)[0]

    @property
    def rgb_gap(self) -> float | None:
        return None if self.rgb_time is None else abs(self.depth_time - self.rgb_time)

    @property
    def accel_gap(self) -> float | None:
        return None if self.accel_time is None else abs(self.depth_time - self.accel_time)


@dataclass(frozen=True)
class SyncDrop:
    """A match rejected by ``max_gap`` (or impossible): what, why, and how far apart."""

    depth: str
    stream: str  # "rgb" or "accel"
    other: str | None
    gap: float | None
    reason: str


@dataclass
class SyncResult:
    """Synchronised frames in depth order, plus every rejected match (never silently dropped)."""

    frames: list[SyncedFrame] = field(default_factory=list)
    drops: list[SyncDrop] = field(default_factory=list)
    #: names whose host time could not be parsed (left out of matching, as NaN never wins)
    unparsed: list[str] = field(default_factory=list)

    @property
    def dropped_frames(self) -> list[SyncDrop]:
        """Depth frames removed entirely (no RGB within ``max_gap``, or no RGB at all)."""
        return [d for d in self.drops if d.stream == "rgb"]

    @property
    def detached_accel(self) -> list[SyncDrop]:
        return [d for d in self.drops if d.stream == "accel"]

    def summary(self) -> dict:
        return {
            "frames": len(self.frames),
            "dropped_frames": len(self.dropped_frames),
            "detached_accel": len(self.detached_accel),
            "unparsed_names": len(self.unparsed),
        }


def toolbox_host_time(name: str) -> float:
    """Host timestamp of a dump file name, the toolbox way (NaN if it does not parse).

    MATLAB: ``timeParts = regexp(name(3:end), '-', 'split'); t = str2double(timeParts{1})``,
    e.g. ``d-1316653580.471513-1316138413.pgm`` -> ``1316653580.471513``.
    """
    first = name[2:].split("-", 1)[0]
    try:
        value = float(first)
    except ValueError:
        return math.nan
    # str2double accepts no "inf"/"nan" spellings that fakenect could have written
    return value if math.isfinite(value) else math.nan


def monotone_nearest(primary: Sequence[float], candidates: Sequence[float]) -> list[int]:
    """The toolbox's monotone nearest-in-time pointer, one index into ``candidates`` per primary.

    For each primary time ``t`` in order, the pointer ``j`` (starting at 0, never reset)
    advances while ``|t - c[j+1]| <= |t - c[j]|`` (ties advance). Returns ``[]`` entries only
    when ``candidates`` is empty, in which case the result is empty.

    >>> monotone_nearest([1.0, 2.0, 3.0], [0.9, 2.1, 2.2])
    [0, 1, 2]
    >>> monotone_nearest([1.0], [0.5, 1.5])  # a tie advances
    [1]
    """
    if not candidates:
        return []
    out: list[int] = []
    j = 0
    last = len(candidates) - 1
    for t in primary:
        diff = abs(t - candidates[j])
        while j < last:
            nxt = abs(t - candidates[j + 1])
            # MATLAB: if tmp > tDiff, break. A NaN comparison is false, so NaN advances too.
            if nxt > diff:
                break
            diff = nxt
            j += 1
        out.append(j)
    return out


def _classify(names: Iterable[str]) -> tuple[list[str], list[str], list[str]]:
    depth, rgb, accel = [], [], []
    for name in names:
        # regexp '^d-*' matches any name starting with 'd' ('-*' may match zero dashes)
        if name.startswith("d"):
            depth.append(name)
        elif name.startswith("r"):
            rgb.append(name)
        elif name.startswith("a"):
            accel.append(name)
    return depth, rgb, accel


def synchronise(
    names: Iterable[str],
    *,
    max_gap: float | None = None,
    order: str = "lexicographic",
) -> SyncResult:
    """Synchronise the files of one scene folder as ``get_synched_frames.m`` does.

    Parameters
    ----------
    names
        Basenames of the scene folder (any order; other files such as ``INDEX.txt`` are
        ignored because they start with none of ``d``, ``r``, ``a`` — note that the toolbox's
        test is only the first letter).
    max_gap
        Optional maximum ``|t_depth - t_other|`` in seconds (not in the toolbox). Frames whose
        RGB match is farther are dropped; accel matches farther are detached. Both reported.
    order
        ``"lexicographic"`` (the toolbox: ``sort`` of the basenames) or ``"numeric"`` (sort by
        host time, then name: what the toolbox means when the digit count changes).

    Returns
    -------
    SyncResult
        One :class:`SyncedFrame` per kept depth file, in depth order, and the drops.
    """
    if order not in ("lexicographic", "numeric"):
        raise ValueError(f"order must be 'lexicographic' or 'numeric', got {order!r}")
    result = SyncResult()
    parsed: list[tuple[str, float]] = []
    for name in names:
        if name[:1] not in ("d", "r", "a"):
            continue
        t = toolbox_host_time(name)
        if math.isnan(t):
            result.unparsed.append(name)
            continue
        parsed.append((name, t))
    if order == "lexicographic":
        parsed.sort(key=lambda item: item[0])
    else:
        parsed.sort(key=lambda item: (item[1], item[0]))
    times = dict(parsed)
    depth, rgb, accel = _classify(name for name, _ in parsed)
    t_depth = [times[n] for n in depth]
    t_rgb = [times[n] for n in rgb]
    t_accel = [times[n] for n in accel]
    rgb_idx = monotone_nearest(t_depth, t_rgb)
    accel_idx = monotone_nearest(t_depth, t_accel)
    for i, name in enumerate(depth):
        td = t_depth[i]
        if not rgb:
            result.drops.append(SyncDrop(name, "rgb", None, None, "the scene has no RGB frame"))
            continue
        r_name, tr = rgb[rgb_idx[i]], t_rgb[rgb_idx[i]]
        if max_gap is not None and abs(td - tr) > max_gap:
            result.drops.append(SyncDrop(name, "rgb", r_name, abs(td - tr),
                                         f"nearest RGB is {abs(td - tr):.6f} s away (> max gap {max_gap} s)"))
            continue
        a_name: str | None = None
        ta: float | None = None
        if accel:
            a_name, ta = accel[accel_idx[i]], t_accel[accel_idx[i]]
            if max_gap is not None and abs(td - ta) > max_gap:
                result.drops.append(SyncDrop(name, "accel", a_name, abs(td - ta),
                                             f"nearest accelerometer sample is {abs(td - ta):.6f} s away "
                                             f"(> max gap {max_gap} s)"))
                a_name, ta = None, None
        result.frames.append(SyncedFrame(name, r_name, a_name, td, tr, ta))
    return result
