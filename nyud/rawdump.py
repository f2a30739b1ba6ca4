"""Byte-exact NYU raw-dump file formats and a crash-safe dump writer.

The NYU Depth raw dumps are the output of libfreenect's ``fakenect record`` (``record.c``;
nyu-formats.md section 1). One folder per scene holds one file per observation:

``d-<host>-<device>.pgm``
    Depth: the header ``b"P5 640 480 65535\\n"`` followed by the 11-bit raw values as uint16 in
    the capture machine's **little-endian** order (the PGM standard says big-endian, so generic
    readers such as OpenCV, PIL or MATLAB ``imread`` see byte-swapped values; the NYU toolbox
    calls ``swapbytes``). 2047 means "no measurement".
``r-<host>-<device>.ppm``
    RGB: ``b"P6 640 480 255\\n"`` followed by 640 * 480 * 3 bytes, row-major RGB.
``a-<host>-<device>.dump``
    Accelerometer: ``struct freenect_raw_tilt_state`` written with ``fwrite``: three int16
    counts (x, y, z, little-endian), int8 tilt angle, one padding byte, int32 tilt status
    (12 bytes).
``INDEX.txt``
    Every file name above, one per line, appended in write order.

``<host>`` is the host time (``gettimeofday``, Unix seconds) printed with C's ``%f`` (six
decimals); ``<device>`` is the uint32 Kinect timestamp printed with ``%u``.

Everything here is pure bytes <-> arrays except :class:`RawDumpWriter`, which writes each file
to a temporary name, fsyncs it, gives it its name (never over an existing file) and fsyncs the
folder (:func:`nyud.io.atomic_write_bytes`), and only then appends its name to ``INDEX.txt``
(flushed and fsynced), so after a crash every name in the index is a complete file.
"""

from __future__ import annotations

import os
import re
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from nyud.errors import InputFormatError, UserError, ValidationError
from nyud.io import atomic_write_bytes
from nyud.records import RAW_DEPTH_INVALID, AccelSample

#: file-name kind letter -> extension, as fakenect's record.c writes them
EXTENSIONS = {"d": "pgm", "r": "ppm", "a": "dump"}
#: the index file of a dump folder
INDEX_NAME = "INDEX.txt"
#: image size of the Kinect streams in the NYU dumps
DUMP_WIDTH, DUMP_HEIGHT = 640, 480
#: ``struct freenect_raw_tilt_state`` on x86/x86-64: 3 x int16, int8, pad, int32 (12 bytes)
ACCEL_STRUCT = struct.Struct("<hhhbxi")
#: size of an ``a-*.dump`` file in bytes
ACCEL_DUMP_SIZE = ACCEL_STRUCT.size
_UINT32_MAX = 2**32 - 1

_NAME_RE = re.compile(r"^(?P<kind>[dra])-(?P<host>\d+(?:\.\d*)?)-(?P<device>\d+)\.(?P<ext>[A-Za-z]+)$")


# -- file names ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class RawFileName:
    """A parsed raw-dump file name ``<kind>-<host_time>-<device_timestamp>.<extension>``.

    Attributes
    ----------
    kind
        ``"d"`` depth, ``"r"`` RGB, ``"a"`` accelerometer.
    host_time
        Host time in Unix seconds (the ``%f`` field).
    device_timestamp
        Kinect device timestamp (uint32, the ``%u`` field).
    extension
        ``"pgm"``, ``"ppm"`` or ``"dump"``.
    name
        The file name exactly as given (basename).
    host_time_text
        The host-time field as written, for exact (string) comparisons.
    """

    kind: str
    host_time: float
    device_timestamp: int
    extension: str
    name: str
    host_time_text: str

    @property
    def stem(self) -> str:
        """The name without its extension, e.g. ``d-1316653580.471513-1316138413``."""
        return self.name[: -(len(self.extension) + 1)]


def format_filename(kind: str, host_time: float, device_timestamp: int) -> str:
    """The file name fakenect writes: ``sprintf("%c-%f-%u.%s", kind, host_time, ts, ext)``.

    Python's ``%f`` formatting rounds the binary double correctly, as glibc's ``printf`` does,
    so the names are identical to the C program's.
    """
    if kind not in EXTENSIONS:
        raise ValidationError("unknown raw-dump file kind", field="kind", expected="d, r or a", got=kind)
    if not (host_time >= 0 and np.isfinite(host_time)):
        raise ValidationError("host time must be finite and non-negative", field="host_time",
                              expected=">= 0", got=host_time)
    device_timestamp = int(device_timestamp)
    if not 0 <= device_timestamp <= _UINT32_MAX:
        raise ValidationError("device timestamp must be a uint32", field="device_timestamp",
                              expected=f"0..{_UINT32_MAX}", got=device_timestamp)
    return f"{kind}-{float(host_time):f}-{device_timestamp:d}.{EXTENSIONS[kind]}"


def parse_filename(name: str | os.PathLike) -> RawFileName:
    """Parse a raw-dump file name (a path is reduced to its basename).

    Raises
    ------
    InputFormatError
        If the name does not follow ``<d|r|a>-<float>-<uint32>.<pgm|ppm|dump>`` or the extension
        does not match the kind.
    """
    base = Path(name).name
    match = _NAME_RE.match(base)
    if match is None:
        raise InputFormatError("not a raw-dump file name", path=name, field="filename",
                               expected="<d|r|a>-<host seconds>-<device timestamp>.<pgm|ppm|dump>", got=base)
    kind, ext = match["kind"], match["ext"]
    if ext != EXTENSIONS[kind]:
        raise InputFormatError(f"a '{kind}-' file must have the extension .{EXTENSIONS[kind]}", path=name,
                               field="extension", expected=EXTENSIONS[kind], got=ext)
    device = int(match["device"])
    if device > _UINT32_MAX:
        raise InputFormatError("device timestamp exceeds uint32", path=name, field="device_timestamp",
                               expected=f"<= {_UINT32_MAX}", got=device)
    return RawFileName(kind=kind, host_time=float(match["host"]), device_timestamp=device,
                       extension=ext, name=base, host_time_text=match["host"])


# -- PNM (PGM / PPM) ------------------------------------------------------------------------------
#: digits a PNM header number may have (a width, height or maxval beyond 10^9 is never real)
MAX_HEADER_DIGITS = 9


def parse_pnm_header(data: bytes, magic: bytes, path) -> tuple[int, int, int, int]:
    """Parse ``<magic> <width> <height> <maxval><single whitespace>``; return (w, h, maxval, offset).

    Comments (``#``) are allowed between tokens as the Netpbm spec permits, although fakenect
    never writes them.
    """
    if len(data) == 0:
        raise InputFormatError("empty file", path=path, field="size", expected="> 0 bytes", got=0)
    if not data.startswith(magic):
        raise InputFormatError("bad magic number", path=path, field="header", expected=magic, got=data[:16])
    pos, tokens = len(magic), []
    while len(tokens) < 3:
        # skip whitespace and comments
        while pos < len(data) and (data[pos:pos + 1].isspace() or data[pos:pos + 1] == b"#"):
            if data[pos:pos + 1] == b"#":
                end = data.find(b"\n", pos)
                pos = len(data) if end < 0 else end + 1
            else:
                pos += 1
        start = pos
        while pos < len(data) and data[pos:pos + 1].isdigit() and pos - start <= MAX_HEADER_DIGITS:
            pos += 1
        if pos == start:
            raise InputFormatError("truncated or malformed header", path=path, field="header",
                                   expected=f"{magic.decode()} <width> <height> <maxval>", got=data[:32])
        if pos - start > MAX_HEADER_DIGITS:
            raise InputFormatError("header number too long", path=path, field="header",
                                   expected=f"at most {MAX_HEADER_DIGITS} digits",
                                   got=data[start:start + 16] + b"...")
        tokens.append(int(data[start:pos]))
    if pos >= len(data) or not data[pos:pos + 1].isspace():
        raise InputFormatError("header not terminated by a whitespace byte", path=path, field="header",
                               expected=f"{magic.decode()} W H MAXVAL\\n", got=data[:32])
    width, height, maxval = tokens
    if width <= 0 or height <= 0:
        raise InputFormatError("image size must be positive", path=path, field="header",
                               expected="width, height > 0", got=(width, height))
    return width, height, maxval, pos + 1


def encode_depth_pgm(raw: np.ndarray) -> bytes:
    """Encode a raw depth image as fakenect does: ``P5 W H 65535\\n`` + little-endian uint16.

    Parameters
    ----------
    raw
        ``(H, W)`` uint16 11-bit Kinect values (2047 = no measurement).
    """
    raw = np.asarray(raw)
    if raw.ndim != 2 or raw.dtype != np.uint16:
        raise ValidationError("raw depth must be a 2-D uint16 array", field="raw_depth",
                              expected="uint16 (H, W)", got=f"{raw.dtype} {raw.shape}")
    if raw.size and int(raw.max()) > RAW_DEPTH_INVALID:
        raise ValidationError("raw depth is 11-bit", field="raw_depth",
                              expected=f"<= {RAW_DEPTH_INVALID}", got=int(raw.max()))
    height, width = raw.shape
    return b"P5 %d %d 65535\n" % (width, height) + raw.astype("<u2", copy=False).tobytes()


def decode_depth_pgm(data: bytes, path: str | os.PathLike | None = None) -> np.ndarray:
    """Decode a fakenect depth PGM into ``(H, W)`` uint16 raw values (little-endian samples).

    Raises
    ------
    InputFormatError
        Empty file, bad or truncated header (field ``header``), maxval other than 65535
        (``maxval``), wrong payload length (``size``), or samples above 2047 (``samples``: the file
        is probably big-endian, i.e. not a fakenect dump).
    """
    width, height, maxval, offset = parse_pnm_header(data, b"P5", path)
    if maxval != 65535:
        raise InputFormatError("depth PGM must have 16-bit samples", path=path, field="maxval",
                               expected=65535, got=maxval)
    expected = offset + width * height * 2
    if len(data) != expected:
        raise InputFormatError("depth PGM has the wrong size (truncated or padded?)", path=path,
                               field="size", expected=f"{expected} bytes", got=f"{len(data)} bytes")
    raw = np.frombuffer(data, dtype="<u2", count=width * height, offset=offset).reshape(height, width)
    top = int(raw.max()) if raw.size else 0
    if top > RAW_DEPTH_INVALID:
        raise InputFormatError("raw depth samples exceed 11 bits (big-endian file, not a fakenect dump?)",
                               path=path, field="samples", expected=f"<= {RAW_DEPTH_INVALID}", got=top)
    return raw.astype(np.uint16)


def encode_rgb_ppm(rgb: np.ndarray) -> bytes:
    """Encode an ``(H, W, 3)`` uint8 RGB image as ``P6 W H 255\\n`` + row-major RGB bytes."""
    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise ValidationError("rgb must be an (H, W, 3) uint8 array", field="rgb",
                              expected="uint8 (H, W, 3)", got=f"{rgb.dtype} {rgb.shape}")
    height, width = rgb.shape[:2]
    return b"P6 %d %d 255\n" % (width, height) + np.ascontiguousarray(rgb).tobytes()


def decode_rgb_ppm(data: bytes, path: str | os.PathLike | None = None) -> np.ndarray:
    """Decode a fakenect RGB PPM into an ``(H, W, 3)`` uint8 array.

    Raises
    ------
    InputFormatError
        Empty file, bad header (``header``), maxval other than 255 (``maxval``) or wrong payload
        length (``size``).
    """
    width, height, maxval, offset = parse_pnm_header(data, b"P6", path)
    if maxval != 255:
        raise InputFormatError("RGB PPM must have 8-bit samples", path=path, field="maxval",
                               expected=255, got=maxval)
    expected = offset + width * height * 3
    if len(data) != expected:
        raise InputFormatError("RGB PPM has the wrong size (truncated or padded?)", path=path,
                               field="size", expected=f"{expected} bytes", got=f"{len(data)} bytes")
    return np.frombuffer(data, dtype=np.uint8, count=width * height * 3, offset=offset).reshape(height, width, 3).copy()


# -- accelerometer dumps ---------------------------------------------------------------------------
def encode_accel_dump(sample: AccelSample) -> bytes:
    """``fwrite`` of ``freenect_raw_tilt_state``: int16 x, y, z (LE), int8 tilt, pad, int32 status."""
    return ACCEL_STRUCT.pack(int(sample.x), int(sample.y), int(sample.z),
                             int(sample.tilt_angle), int(sample.tilt_status))


def decode_accel_dump(data: bytes, path: str | os.PathLike | None = None) -> AccelSample:
    """Decode a 12-byte ``a-*.dump`` file (the toolbox's ``get_accel_data`` rejects other sizes).

    Raises
    ------
    InputFormatError
        If the file is not exactly 12 bytes (field ``size``).
    """
    if len(data) != ACCEL_DUMP_SIZE:
        raise InputFormatError("accelerometer dump has the wrong size" + (" (empty file)" if not data else ""),
                               path=path, field="size", expected=f"{ACCEL_DUMP_SIZE} bytes",
                               got=f"{len(data)} bytes")
    x, y, z, tilt, status = ACCEL_STRUCT.unpack(data)
    return AccelSample(x=x, y=y, z=z, tilt_angle=tilt, tilt_status=status)


# -- reading files ---------------------------------------------------------------------------------
def _read(path: str | os.PathLike) -> bytes:
    try:
        return Path(path).read_bytes()
    except FileNotFoundError:
        raise InputFormatError("file not found", path=path) from None
    except IsADirectoryError:
        raise InputFormatError("is a directory, not a file", path=path) from None


def read_depth_pgm(path: str | os.PathLike) -> np.ndarray:
    """Read a ``d-*.pgm`` file: :func:`decode_depth_pgm` of its bytes."""
    return decode_depth_pgm(_read(path), path=path)


def read_rgb_ppm(path: str | os.PathLike) -> np.ndarray:
    """Read an ``r-*.ppm`` file: :func:`decode_rgb_ppm` of its bytes."""
    return decode_rgb_ppm(_read(path), path=path)


def read_accel_dump(path: str | os.PathLike) -> AccelSample:
    """Read an ``a-*.dump`` file: :func:`decode_accel_dump` of its bytes."""
    return decode_accel_dump(_read(path), path=path)


def parse_index(text: str) -> list[str]:
    """The file names listed in an ``INDEX.txt`` text, in write order (blank lines skipped).

    A final line without its newline (a crash while appending) is dropped, since its name may be
    incomplete.
    """
    lines = text.split("\n")
    complete = lines[:-1]  # the part after the last "\n" is either "" or an unfinished line
    return [line.rstrip("\r") for line in complete if line.strip()]


# -- writing ---------------------------------------------------------------------------------------
class RawDumpWriter:
    """Write a scene folder in the NYU raw-dump layout, crash-safely.

    Every file is written to a hidden temporary name in the scene folder, flushed, fsynced and
    given its name, and the folder is fsynced (:func:`nyud.io.atomic_write_bytes` with
    ``overwrite=False, fsync_dir=True``); only then is its name appended to ``INDEX.txt``
    (flushed + fsynced). An existing file is never overwritten.

    Use as a context manager::

        with RawDumpWriter(out / "bedroom_0001") as w:
            w.write_depth(host_time, device_ts, raw)
    """

    def __init__(self, scene_dir: str | os.PathLike) -> None:
        self.scene_dir = Path(scene_dir)
        self.scene_dir.mkdir(parents=True, exist_ok=True)
        self._index = open(self.scene_dir / INDEX_NAME, "ab")  # noqa: SIM115 - closed in close()
        self._terminate_unfinished_line()
        self.written: list[str] = []

    def _terminate_unfinished_line(self) -> None:
        """End a half-written last line (a crash while appending) so the next name stays separate.

        The broken line then reads back as its own (unparseable) entry, which the reader reports,
        instead of being glued to the next name.
        """
        path = self.scene_dir / INDEX_NAME
        try:
            with open(path, "rb") as f:
                f.seek(0, os.SEEK_END)
                if f.tell() == 0:
                    return
                f.seek(-1, os.SEEK_END)
                last = f.read(1)
        except OSError as e:
            self._index.close()
            raise UserError(f"cannot read the dump index: {e.strerror or e}", path=path) from None
        if last != b"\n":
            self._index.write(b"\n")
            self._index.flush()
            os.fsync(self._index.fileno())

    # context manager
    def __enter__(self) -> RawDumpWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        if not self._index.closed:
            self._index.close()

    def write_depth(self, host_time: float, device_timestamp: int, raw: np.ndarray) -> Path:
        """Write ``d-<host>-<device>.pgm`` from an ``(H, W)`` uint16 raw depth image."""
        return self._write("d", host_time, device_timestamp, encode_depth_pgm(raw))

    def write_rgb(self, host_time: float, device_timestamp: int, rgb: np.ndarray) -> Path:
        """Write ``r-<host>-<device>.ppm`` from an ``(H, W, 3)`` uint8 image."""
        return self._write("r", host_time, device_timestamp, encode_rgb_ppm(rgb))

    def write_accel(self, host_time: float, device_timestamp: int, sample: AccelSample) -> Path:
        """Write ``a-<host>-<device>.dump`` from an accelerometer sample."""
        return self._write("a", host_time, device_timestamp, encode_accel_dump(sample))

    def _write(self, kind: str, host_time: float, device_timestamp: int, payload: bytes) -> Path:
        if self._index.closed:
            raise UserError("the dump writer is closed", path=self.scene_dir)
        name = format_filename(kind, host_time, device_timestamp)
        target = self.scene_dir / name
        try:  # temp + fsync + link/rename + folder fsync (nyud.io), never over an existing file
            atomic_write_bytes(target, payload, overwrite=False, fsync_dir=True)
        except FileExistsError:
            raise UserError("refusing to overwrite an existing dump file", path=target) from None
        self._index.write(name.encode("ascii") + b"\n")
        self._index.flush()
        os.fsync(self._index.fileno())
        self.written.append(name)
        return target
