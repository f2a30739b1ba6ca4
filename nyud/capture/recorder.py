"""``nyud record``: a frame source into an NYU raw dump, crash-safely.

Each observation becomes one file through :class:`nyud.rawdump.RawDumpWriter` (temporary name,
fsync, rename, then INDEX.txt append + fsync). So after a kill (even ``kill -9``) or a full
disk, every file in the folder is complete, every name in INDEX.txt is a complete file, and
the dump is valid up to the last complete frame; :func:`nyud.capture.reader.scan_scene` then
reports at most a ``temporary`` file (the write that was interrupted) and an ``unlisted`` one
(renamed but not yet indexed).

Before starting, :func:`check_disk_space` refuses to begin if the free space cannot hold the
requested recording (or 1 GB when the length is open-ended).
"""

from __future__ import annotations

import errno
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path

from nyud import rawdump
from nyud.capture.sources import FrameSource
from nyud.errors import UserError

__all__ = ["RecordReport", "check_disk_space", "estimate_bytes", "record"]

#: bytes of one depth + one RGB file at 640x480 plus the accelerometer dumps between them
BYTES_PER_FRAME = (17 + 640 * 480 * 2) + (15 + 640 * 480 * 3) + 4 * rawdump.ACCEL_DUMP_SIZE
#: the Kinect's frame rate
FRAME_RATE = 30.0
#: free space demanded for an open-ended recording
OPEN_ENDED_BYTES = 1 << 30
#: head room kept free beyond the estimate
MARGIN_BYTES = 64 << 20


def estimate_bytes(duration: float | None, max_frames: int | None) -> int:
    """Disk space a recording needs: ``frames x BYTES_PER_FRAME`` (+ margin), where ``frames``
    is ``max_frames`` or ``duration x 30`` (the smaller if both are given)."""
    counts = []
    if max_frames is not None:
        counts.append(max_frames)
    if duration is not None:
        counts.append(int(duration * FRAME_RATE) + 1)
    if not counts:
        return OPEN_ENDED_BYTES
    return min(counts) * BYTES_PER_FRAME + MARGIN_BYTES


def check_disk_space(folder: Path, needed: int) -> int:
    """Raise :class:`UserError` if ``folder``'s file system has less than ``needed`` bytes free."""
    probe = folder
    while not probe.exists():
        probe = probe.parent
    free = shutil.disk_usage(probe).free
    if free < needed:
        raise UserError("not enough free disk space to record", path=probe, field="disk",
                        expected=f">= {needed / 1e6:.0f} MB free", got=f"{free / 1e6:.0f} MB")
    return free


@dataclass
class RecordReport:
    """What a recording wrote and why it stopped."""

    folder: Path
    depth: int = 0
    rgb: int = 0
    accel: int = 0
    stopped: str = ""
    seconds: float = 0.0
    skipped: list[tuple[str, str]] = field(default_factory=list)

    @property
    def frames(self) -> int:
        """Complete frames: depth images with an RGB image to pair with."""
        return min(self.depth, self.rgb)

    def to_dict(self) -> dict:
        return {"folder": str(self.folder), "depth": self.depth, "rgb": self.rgb,
                "accel": self.accel, "frames": self.frames, "stopped": self.stopped,
                "seconds": round(self.seconds, 3),
                "skipped": [{"file": f, "error": e} for f, e in self.skipped]}


def record(source: FrameSource, folder: str | Path, *, duration: float | None = None,
           max_frames: int | None = None, check_space: bool = True) -> RecordReport:
    """Record ``source`` into the scene folder ``folder`` (which must be new or empty).

    Stops when the source ends, after ``duration`` seconds of capture (host time of the
    observations, from the first one), once ``max_frames``
    depth *and* RGB images are written, on Ctrl-C, or when the disk fills up; the reason is in
    :attr:`RecordReport.stopped`.
    """
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise UserError("the output path exists and is not a folder", path=folder)
    if folder.exists() and any(folder.iterdir()):
        raise UserError("the output folder is not empty (a dump is never overwritten)", path=folder)
    if duration is not None and not duration > 0:
        raise UserError("--duration must be positive seconds", field="duration", got=duration)
    if max_frames is not None and max_frames < 1:
        raise UserError("--max-frames must be at least 1", field="max-frames", got=max_frames)
    if check_space:
        check_disk_space(folder, estimate_bytes(duration, max_frames))
    report = RecordReport(folder)
    start = time.monotonic()
    with source, rawdump.RawDumpWriter(folder) as writer:
        start = time.monotonic()  # after the source is open (a device or generator may be slow)
        first: float | None = None
        try:
            for obs in source.observations():
                # duration is capture time (host clock of the stream): wall time for a live
                # Kinect, the recorded span for a replay however fast it runs
                first = obs.host_time if first is None else first
                if duration is not None and obs.host_time - first >= duration:
                    report.stopped = "duration"
                    break
                if obs.kind == "d":
                    writer.write_depth(obs.host_time, obs.device_timestamp, obs.data)
                    report.depth += 1
                elif obs.kind == "r":
                    writer.write_rgb(obs.host_time, obs.device_timestamp, obs.data)
                    report.rgb += 1
                else:
                    writer.write_accel(obs.host_time, obs.device_timestamp, obs.data)
                    report.accel += 1
                if max_frames is not None and report.depth >= max_frames and report.rgb >= max_frames:
                    report.stopped = "max-frames"
                    break
            else:
                report.stopped = "source ended"
        except KeyboardInterrupt:
            report.stopped = "interrupted"
        except OSError as exc:
            if exc.errno not in (errno.ENOSPC, errno.EDQUOT):
                raise
            report.stopped = "disk full"
    report.seconds = time.monotonic() - start
    report.skipped = list(getattr(source, "skipped", []))
    return report
