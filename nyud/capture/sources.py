"""Frame sources for ``nyud record``: a live Kinect, a replayed dump, the synthetic generator.

A :class:`FrameSource` yields :class:`Observation` s — one depth image, RGB image or
accelerometer sample each, with the host time and the Kinect device timestamp — in the order
they arrive, exactly what fakenect's ``record.c`` turns into ``d-``/``r-``/``a-`` files
(nyu-formats.md §1; thesis §3.2.1: "time synchronized image, depth and accelerometer feeds").

- :class:`KinectSource` — a live Kinect v1 through libfreenect's Python bindings (the optional
  ``kinect`` extra). Missing bindings or no device raise :class:`~nyud.errors.DependencyError`
  saying what to install or plug in.
- :class:`ReplaySource` — the usable files of an existing raw dump (ours or a real NYU scene),
  in their original write order, optionally paced in real time.
- :class:`SyntheticSource` — the synthetic generator (:mod:`nyud.synth`): a scene generated on
  the fly, or a scene of an existing ``nyud synth`` output folder, replayed.

:func:`open_source` parses the CLI's ``--source`` text.
"""

from __future__ import annotations

import queue
import threading
import time
from abc import ABC, abstractmethod
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from nyud import rawdump
from nyud.capture.reader import DumpScan, find_scenes, scan_scene
from nyud.errors import DependencyError, NyudError, UserError
from nyud.records import AccelSample

__all__ = ["Observation", "FrameSource", "KinectSource", "ReplaySource", "SyntheticSource",
           "open_source"]

KINECT_INSTALL_HINT = (
    "the live Kinect source needs libfreenect's Python bindings: install them with "
    "`pip install 'nyud[kinect]'` (PyPI package freenect, which builds against libfreenect: "
    "`apt-get install libfreenect-dev`) or `apt-get install python3-freenect`, and plug in a "
    "Kinect v1 (Xbox 360 model) with its power adapter")


@dataclass(frozen=True)
class Observation:
    """One sample of one stream.

    ``kind`` is ``"d"`` (``data``: ``(480, 640)`` uint16 raw depth), ``"r"`` (``(480, 640, 3)``
    uint8 RGB) or ``"a"`` (an :class:`~nyud.records.AccelSample`).
    """

    kind: str
    host_time: float
    device_timestamp: int
    data: np.ndarray | AccelSample


class FrameSource(ABC):
    """Something that produces Kinect observations; use as a context manager."""

    #: a short description for reports
    description: str = ""

    def open(self) -> None:  # noqa: B027 - optional hook
        """Acquire the device or files (called by ``__enter__``)."""

    def close(self) -> None:  # noqa: B027 - optional hook
        """Release them (called by ``__exit__``)."""

    @abstractmethod
    def observations(self) -> Iterator[Observation]:
        """Yield observations in arrival order until the source is exhausted."""

    def __enter__(self) -> FrameSource:
        self.open()
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# -- replay -----------------------------------------------------------------------------------------
def replay_order(scan: DumpScan) -> list[str]:
    """Usable names in write order: INDEX.txt order, then unlisted files by host time."""
    usable = set(scan.names)
    listed = [n for n in dict.fromkeys(scan.index or ()) if n in usable]
    seen = set(listed)
    rest = sorted((n for n in scan.names if n not in seen),
                  key=lambda n: (rawdump.parse_filename(n).host_time, n))
    return listed + rest


class ReplaySource(FrameSource):
    """Replay the usable files of a raw dump scene folder.

    Parameters
    ----------
    scene_dir
        A scene folder (``d-``/``r-``/``a-`` files, INDEX.txt optional).
    speed
        ``None``: as fast as possible; ``1.0``: real time (sleep the host-time gaps);
        ``2.0``: twice as fast.
    restamp
        Give the observations the current host time (shifted to start now) instead of the
        recorded one.
    """

    def __init__(self, scene_dir: str | Path, *, speed: float | None = None,
                 restamp: bool = False) -> None:
        self.scene_dir = Path(scene_dir)
        self.speed = speed
        self.restamp = restamp
        self.scan: DumpScan | None = None
        self.skipped: list[tuple[str, str]] = []
        self.description = f"replay:{self.scene_dir}"

    def open(self) -> None:
        self.scan = scan_scene(self.scene_dir)

    def observations(self) -> Iterator[Observation]:
        if self.scan is None:
            self.open()
        names = replay_order(self.scan)
        start_wall = time.time()
        first: float | None = None
        for name in names:
            parsed = rawdump.parse_filename(name)
            if first is None:
                first = parsed.host_time
            if self.speed:
                due = start_wall + (parsed.host_time - first) / self.speed
                delay = due - time.time()
                if delay > 0:
                    time.sleep(delay)
            path = self.scene_dir / name
            try:
                data = {"d": rawdump.read_depth_pgm, "r": rawdump.read_rgb_ppm,
                        "a": rawdump.read_accel_dump}[parsed.kind](path)
            except NyudError as exc:  # reported by the recorder, never silently lost
                self.skipped.append((name, str(exc)))
                continue
            host = start_wall + (parsed.host_time - first) if self.restamp else parsed.host_time
            yield Observation(parsed.kind, host, parsed.device_timestamp, data)


class SyntheticSource(ReplaySource):
    """Synthetic Kinect data from :mod:`nyud.synth`.

    With ``folder``: replay a scene of an existing ``nyud synth`` output (``folder`` may be the
    output ``OUT``, its ``scenes/`` folder or one scene folder; ``scene`` picks the scene,
    default the first). Without: :meth:`open` runs the generator
    (:func:`nyud.synth.generator.generate_scene`) for scene ``scene_index`` of seed ``seed``
    into a temporary folder — ``duration`` seconds of capture, no labels, no calibration — and
    the observations are replayed from there in write order (the generator writes through the
    same crash-safe dump writer, so its files are the ground truth of the stream).
    """

    def __init__(self, folder: str | Path | None = None, *, scene: str | None = None,
                 speed: float | None = None, restamp: bool = False, seed: int = 0,
                 scene_index: int = 0, duration: float = 1.0) -> None:
        self._generate = folder is None
        self._tmp: Path | None = None
        self.seed, self.scene_index, self.duration = seed, scene_index, duration
        if folder is None:
            super().__init__(Path("."), speed=speed, restamp=restamp)
            self.description = f"synthetic:seed={seed},scene={scene_index}"
            return
        folder = Path(folder)
        if (folder / "scenes").is_dir():
            folder = folder / "scenes"
        if not folder.is_dir():
            raise UserError("the synthetic output folder does not exist", path=folder)
        if scene is not None:
            scene_dir = folder / scene
            if not scene_dir.is_dir():
                raise UserError("no such scene in the synthetic output", path=scene_dir)
        else:
            scene_dir = find_scenes(folder)[0]
        super().__init__(scene_dir, speed=speed, restamp=restamp)
        self.description = f"synthetic:{scene_dir}"

    def open(self) -> None:
        if self._generate and self._tmp is None:
            import tempfile

            try:
                from nyud.synth.generator import SynthConfig, generate_scene, scene_specs
            except ImportError as exc:
                raise DependencyError(f"the synthetic generator is unavailable ({exc})",
                                      field="nyud.synth") from None
            config = SynthConfig(scenes=self.scene_index + 1, seed=self.seed,
                                 duration=min(max(self.duration, 0.2), 120.0),
                                 labelled_per_scene=0, calibration_views=0)
            spec = scene_specs(config)[self.scene_index]
            self._tmp = Path(tempfile.mkdtemp(prefix="nyud-synthetic-"))
            generate_scene(spec, self._tmp, config)
            self.scene_dir = self._tmp / "scenes" / spec.scene_id
        super().open()

    def close(self) -> None:
        if self._tmp is not None:
            import shutil

            shutil.rmtree(self._tmp, ignore_errors=True)
            self._tmp = None


# -- live Kinect --------------------------------------------------------------------------------------
class KinectSource(FrameSource):
    """A live Kinect v1 through libfreenect's Python bindings (``import freenect``).

    Runs ``freenect.runloop`` in a thread: the depth callback gets 11-bit depth
    (``DEPTH_11BIT``), the video callback RGB (``VIDEO_RGB``), and the loop body reads the tilt
    state after every event iteration — what fakenect's ``record.c`` does — so accelerometer
    samples are more frequent than frames. Host times are ``time.time()`` at arrival.
    """

    description = "kinect"

    def __init__(self, device_index: int = 0) -> None:
        self.device_index = device_index
        self._queue: queue.Queue = queue.Queue(maxsize=256)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None
        self._freenect = None

    def open(self) -> None:
        try:
            import freenect  # type: ignore[import-not-found]
        except ImportError:
            raise DependencyError(KINECT_INSTALL_HINT, field="freenect") from None
        self._freenect = freenect
        try:
            ctx = freenect.init()
            count = freenect.num_devices(ctx)
            freenect.shutdown(ctx)
        except Exception as exc:  # the C library may fail in many ways without USB access
            raise DependencyError(f"libfreenect could not start ({exc}); {KINECT_INSTALL_HINT}",
                                  field="freenect") from None
        if count <= self.device_index:
            raise DependencyError(f"no Kinect found (libfreenect sees {count} device(s)): plug in a "
                                  "Kinect v1 with its power adapter and check USB permissions "
                                  "(udev rule or run as root)", field="device",
                                  expected=f"device {self.device_index}", got=f"{count} devices")
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        fn = self._freenect
        last_ts = [0]
        last_host = [0.0]

        def now() -> float:
            # file names carry the host time with 6 decimals: keep them strictly increasing so
            # two observations in one microsecond cannot collide
            t = max(time.time(), last_host[0] + 1.5e-6)
            last_host[0] = t
            return t

        def depth(dev, data, timestamp):
            last_ts[0] = int(timestamp)
            self._queue.put(Observation("d", now(), int(timestamp), np.asarray(data, np.uint16).copy()))

        def video(dev, data, timestamp):
            last_ts[0] = int(timestamp)
            self._queue.put(Observation("r", now(), int(timestamp), np.asarray(data, np.uint8).copy()))

        def body(dev, ctx):
            if self._stop.is_set():
                raise fn.Kill
            if last_ts[0]:
                fn.update_tilt_state(dev)
                s = fn.get_tilt_state(dev)
                sample = AccelSample(int(s.accelerometer_x), int(s.accelerometer_y),
                                     int(s.accelerometer_z), int(s.tilt_angle), int(s.tilt_status))
                self._queue.put(Observation("a", now(), last_ts[0], sample))

        try:
            fn.runloop(depth=depth, video=video, body=body, dev=self.device_index)
        except BaseException as exc:  # handed to the consumer thread
            self._error = exc
        finally:
            self._queue.put(None)

    def observations(self) -> Iterator[Observation]:
        if self._thread is None:
            self.open()
        while True:
            item = self._queue.get()
            if item is None:
                if self._error is not None and not isinstance(self._error, self._freenect.Kill):
                    raise DependencyError(f"the Kinect stopped: {self._error}", field="device")
                return
            yield item

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)


def open_source(text: str, *, speed: float | None = None, restamp: bool = False,
                scene: str | None = None, seed: int = 0, duration: float | None = None
                ) -> FrameSource:
    """``kinect[:INDEX]`` | ``replay:DIR`` | ``synthetic`` (generate) | ``synthetic:DIR``."""
    kind, _, value = text.partition(":")
    if kind == "kinect" and not value:
        return KinectSource()
    if kind == "kinect":
        try:
            return KinectSource(int(value))
        except ValueError:
            pass
    if kind == "replay" and value:
        path = Path(value)
        if not path.is_dir():
            raise UserError("the dump to replay does not exist", path=path, field="source")
        return ReplaySource(find_scenes(path)[0] if scene is None else path / scene,
                            speed=speed, restamp=restamp)
    if kind == "synthetic" and not value:
        index = 0
        if scene is not None:
            try:
                index = int(scene)
            except ValueError:
                raise UserError("for a generated synthetic source --scene is a scene index",
                                field="scene", expected="0, 1, ...", got=scene) from None
        return SyntheticSource(None, speed=speed, restamp=restamp, seed=seed, scene_index=index,
                               duration=duration if duration is not None else 1.0)
    if kind == "synthetic":
        return SyntheticSource(value, scene=scene, speed=speed, restamp=restamp)
    raise UserError("unknown frame source", field="source",
                    expected="kinect | kinect:INDEX | replay:DIR | synthetic | synthetic:DIR", got=text)
