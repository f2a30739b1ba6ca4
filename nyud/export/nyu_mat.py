"""``nyu_depth_v2_labeled.mat``: export a dataset version in its exact layout, and import one.

The official labelled file of NYU Depth V2 is a MATLAB v7.3 MAT-file, i.e. an HDF5 file whose
first 512 bytes are a MATLAB header block (HDF5 user block). MATLAB stores arrays column-major,
so HDF5 (and h5py) see every dimension reversed (nyu-formats.md section 9):

===================  ======================  ========  =============================================
variable             h5py shape              dtype     content
===================  ======================  ========  =============================================
``images``           (N, 3, W, H)            uint8     RGB; frame = ``images[i].transpose(2, 1, 0)``
``depths``           (N, W, H)               float32   in-painted depth, metres (thesis 3.2.4)
``rawDepths``        (N, W, H)               float32   projected measured depth, metres, 0 = hole
``labels``           (N, W, H)               uint16    1-based into ``names`` (3.2.5), 0 = none
``instances``        (N, W, H)               uint8     instance within the class
``accelData``        (4, N)                  double    ``[x, y, z, tilt]`` per frame
``names``            (1, C)                  cell      object references to ``#refs#/*`` char arrays
``scenes``           (1, N)                  cell      scene ids (``bedroom_0001``)
``sceneTypes``       (1, N)                  cell      scene types (``bedroom``)
``rawRgbFilenames``  (1, N)                  cell      ``<scene>/r-<time>-<stamp>.ppm``
``rawDepthFilenames`` (1, N)                 cell      ``<scene>/d-<time>-<stamp>.pgm``
===================  ======================  ========  =============================================

A MATLAB char array (a 1 x L row) is stored as uint16 of shape (L, 1) with attributes
``MATLAB_class = "char"`` and ``MATLAB_int_decode = 2``; the empty string as MATLAB does, a
``uint64 [0, 0]`` shape vector with ``MATLAB_empty = 1``. Every variable carries its
``MATLAB_class`` (``uint8``, ``single``, ``uint16``, ``double``, ``cell``). ``namesToIds`` (a
``containers.Map`` object, kept by MATLAB in the opaque ``#subsystem#`` group) is not written:
no public loader reads it, they rebuild it as ``{names[k]: k + 1}``.

``accelData`` holds the raw accelerometer counts and tilt of ``get_accel_data.m``
(``[accelerometer_x; accelerometer_y; accelerometer_z; tilt_angle]``). Values that are not
integral (a file whose accelData was converted to angles) are kept verbatim in the imported
version's build config and written back unchanged on export.

The importer streams frame by frame (one frame's arrays in memory at a time, HDF5 chunk cache
bounded), so the 2.8 GB official file imports in well under 2 GB of memory.
"""

from __future__ import annotations

import datetime as _dt
import os
import struct
import tempfile
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from nyud.errors import DatasetError, InputFormatError, ValidationError
from nyud.export import DatasetLike, ExportReport, iter_records, prepare_output, select_frames
from nyud.records import AccelSample, Annotation, Frame

#: size of the MATLAB header block (HDF5 user block) of a v7.3 MAT-file
HEADER_BYTES = 512
#: the variables of nyu_depth_v2_labeled.mat that this module writes and reads
ARRAY_VARIABLES = ("images", "depths", "rawDepths", "labels", "instances")
STRING_VARIABLES = ("scenes", "sceneTypes", "rawRgbFilenames", "rawDepthFilenames")
LABELED_FILE = "nyu_depth_v2_labeled.mat"
SPLITS_FILE = "splits.mat"
SUPPORT_FILE = "support_labels.mat"
#: HDF5 chunk cache per dataset for reading: bounded (what keeps import memory small) but
#: large enough to hold one frame's slab of chunks even when a file's chunks span several
#: frames, so sequential frame reads decompress every chunk once
READ_CACHE_BYTES = 32 * 1024 * 1024
READ_CACHE_SLOTS = 10007


# -- the MATLAB v7.3 container ---------------------------------------------------------------

def mat73_header(created: _dt.datetime | None = None) -> bytes:
    """The 512-byte header block MATLAB writes in front of the HDF5 data of a v7.3 file.

    116 bytes of descriptive text padded with spaces, 8 bytes of subsystem-data offset (zeros:
    no subsystem data), the version ``0x0200`` and the endian indicator ``IM`` (little-endian),
    then zeros up to 512 bytes; HDF5 ignores the block (its superblock starts at byte 512).
    """
    created = created or _dt.datetime.now(_dt.UTC)
    text = (f"MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: "
            f"{created.strftime('%a %b %d %H:%M:%S %Y')} HDF5 schema 1.00 .").encode("ascii")
    block = text.ljust(116, b" ")[:116] + b"\x00" * 8 + struct.pack("<H", 0x0200) + b"IM"
    return block.ljust(HEADER_BYTES, b"\x00")


def is_mat73(path: str | Path) -> bool:
    """True if ``path`` starts with a MATLAB 7.3 header block followed by an HDF5 signature."""
    with open(path, "rb") as handle:
        head = handle.read(HEADER_BYTES + 8)
    return head.startswith(b"MATLAB 7.3 MAT-file") and head[HEADER_BYTES:] == b"\x89HDF\r\n\x1a\n"


def _matlab_class(obj, name: str) -> None:
    obj.attrs.create("MATLAB_class", np.bytes_(name))


class _Refs:
    """Writes the ``#refs#`` group: the char arrays that cell arrays point to."""

    def __init__(self, h5) -> None:
        self.group = h5.create_group("#refs#")
        self.count = 0
        # MATLAB keeps a canonical empty array as #refs#/a
        empty = self.group.create_dataset(self._next_name(), data=np.zeros(2, dtype=np.uint64),
                                          track_times=False)
        _matlab_class(empty, "canonical empty")
        empty.attrs.create("MATLAB_empty", np.uint8(1))

    def _next_name(self) -> str:
        # a, b, ..., z, ba, bb, ... (base-26 letters, like MATLAB's own #refs# names)
        k, letters = self.count, ""
        while True:
            letters = chr(ord("a") + k % 26) + letters
            k //= 26
            if k == 0:
                break
        self.count += 1
        return letters

    def char(self, text: str):
        """A char array for ``text``; returns its object reference."""
        codes = [ord(c) for c in text]
        if any(c > 0xFFFF for c in codes):
            raise ValidationError("MATLAB char arrays hold UTF-16 code units only", field="string",
                                  expected="characters below U+10000", got=text)
        if codes:
            data = np.array(codes, dtype=np.uint16).reshape(-1, 1)
            ds = self.group.create_dataset(self._next_name(), data=data, track_times=False)
        else:
            ds = self.group.create_dataset(self._next_name(), data=np.zeros(2, dtype=np.uint64),
                                           track_times=False)
            ds.attrs.create("MATLAB_empty", np.uint8(1))
        _matlab_class(ds, "char")
        ds.attrs.create("MATLAB_int_decode", np.int32(2))
        return ds.ref


@dataclass
class NyuMatFrame:
    """One frame as the labelled file holds it (row-major numpy, before/after the transposes).

    ``depth`` and ``raw_depth`` are metres with 0 for "no value" (the file's convention).
    """

    rgb: np.ndarray            # (H, W, 3) uint8
    depth: np.ndarray          # (H, W) float32, in-painted
    raw_depth: np.ndarray      # (H, W) float32, 0 = hole
    labels: np.ndarray         # (H, W) uint16
    instances: np.ndarray      # (H, W) uint8
    accel: np.ndarray          # (4,) float64
    scene: str = ""
    scene_type: str = ""
    raw_rgb_filename: str = ""
    raw_depth_filename: str = ""


class NyuMatWriter:
    """Write a ``nyu_depth_v2_labeled.mat``-layout file frame by frame.

    ::

        with NyuMatWriter(path, n=..., height=480, width=640, names=names) as w:
            for i, rec in enumerate(records):
                w.write(i, rec)

    The file is written under a temporary name and renamed into place on a clean exit; the
    MATLAB header block is written last.
    """

    def __init__(self, path: str | Path, *, n: int, height: int, width: int,
                 names: Sequence[str], compression: str | None = "gzip", level: int = 1,
                 created: _dt.datetime | None = None) -> None:
        import h5py

        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{self.path.name}.", suffix=".tmp", dir=self.path.parent)
        # mkstemp makes 0600; the finished file gets the mode a plain open() would (umask)
        os.fchmod(fd, 0o666 & ~_umask())
        os.close(fd)
        self.tmp = Path(tmp)
        self.n, self.height, self.width = int(n), int(height), int(width)
        self.created = created
        self.h5 = h5py.File(self.tmp, "w", userblock_size=HEADER_BYTES, libver="earliest")
        self.refs = _Refs(self.h5)
        opts = {} if compression in (None, "none") else {"compression": "gzip",
                                                        "compression_opts": int(level)}
        n, h, w = self.n, self.height, self.width

        def array(name, shape, dtype, cls):
            chunks = (1, *shape[1:]) if n else None
            ds = self.h5.create_dataset(name, shape=shape, dtype=dtype, chunks=chunks,
                                        track_times=False, **(opts if n else {}))
            _matlab_class(ds, cls)
            return ds

        self.images = array("images", (n, 3, w, h), np.uint8, "uint8")
        self.depths = array("depths", (n, w, h), np.float32, "single")
        self.raw_depths = array("rawDepths", (n, w, h), np.float32, "single")
        self.labels = array("labels", (n, w, h), np.uint16, "uint16")
        self.instances = array("instances", (n, w, h), np.uint8, "uint8")
        self.accel = self.h5.create_dataset("accelData", shape=(4, n), dtype=np.float64,
                                            track_times=False)
        _matlab_class(self.accel, "double")
        self.strings = {}
        for name in STRING_VARIABLES:
            ds = self.h5.create_dataset(name, shape=(1, n), dtype=h5py.ref_dtype, track_times=False)
            _matlab_class(ds, "cell")
            self.strings[name] = ds
        names_ds = self.h5.create_dataset("names", shape=(1, len(names)), dtype=h5py.ref_dtype,
                                          track_times=False)
        _matlab_class(names_ds, "cell")
        for k, name in enumerate(names):
            names_ds[0, k] = self.refs.char(name)
        self.written = 0

    def write(self, i: int, rec: NyuMatFrame) -> None:
        """Store frame ``i`` (0-based) of the file."""
        h, w = self.height, self.width
        where = {"frame": rec.raw_depth_filename or f"#{i + 1}"}
        if rec.rgb.shape != (h, w, 3):
            raise ValidationError("all frames of a .mat file share one image size", field="rgb",
                                  expected=(h, w, 3), got=rec.rgb.shape, **where)
        for key in ("depth", "raw_depth", "labels", "instances"):
            if getattr(rec, key).shape != (h, w):
                raise ValidationError("all frames of a .mat file share one image size", field=key,
                                      expected=(h, w), got=getattr(rec, key).shape, **where)
        # MATLAB is column-major: the HDF5 array of an H x W x 3 image is its full transpose
        self.images[i] = rec.rgb.transpose(2, 1, 0)
        self.depths[i] = rec.depth.astype(np.float32, copy=False).T
        self.raw_depths[i] = rec.raw_depth.astype(np.float32, copy=False).T
        self.labels[i] = rec.labels.astype(np.uint16, copy=False).T
        self.instances[i] = rec.instances.astype(np.uint8, copy=False).T
        self.accel[:, i] = np.asarray(rec.accel, dtype=np.float64).reshape(4)
        for name, text in (("scenes", rec.scene), ("sceneTypes", rec.scene_type),
                           ("rawRgbFilenames", rec.raw_rgb_filename),
                           ("rawDepthFilenames", rec.raw_depth_filename)):
            self.strings[name][0, i] = self.refs.char(text)
        self.written += 1

    def close(self) -> None:
        """Finish the file: check every frame was written, write the header, rename, fsync
        the folder (so the new name survives a power loss)."""
        from nyud.io import fsync_directory

        try:
            self.h5.flush()
            self.h5.close()
        except (OSError, RuntimeError) as exc:
            self.abort()
            raise DatasetError(f"writing the file failed ({str(exc).splitlines()[0]})",
                               path=self.path) from None
        if self.written != self.n:
            self.abort()
            raise DatasetError("not every frame was written", path=self.path,
                               expected=self.n, got=self.written)
        try:
            with open(self.tmp, "r+b") as handle:
                handle.write(mat73_header(self.created))
                handle.flush()
                os.fsync(handle.fileno())
            os.replace(self.tmp, self.path)
        except BaseException:
            self.abort()
            raise
        fsync_directory(self.path.parent, strict=True)

    def abort(self) -> None:
        try:
            self.h5.close()
        except Exception:  # noqa: BLE001 - already failing; just release the file
            pass
        self.tmp.unlink(missing_ok=True)

    def __enter__(self) -> NyuMatWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


# -- reading ---------------------------------------------------------------------------------

class NyuMatFile:
    """Read a ``nyu_depth_v2_labeled.mat``-layout file frame by frame (h5py, bounded cache).

    Parameters
    ----------
    path
        The MATLAB v7.3 file (the official one or an export of ours).
    """

    def __init__(self, path: str | Path) -> None:
        import h5py

        self.path = Path(path)
        if not self.path.is_file():
            raise InputFormatError("file not found", path=self.path)
        try:
            self.h5 = h5py.File(self.path, "r", rdcc_nbytes=READ_CACHE_BYTES,
                                rdcc_nslots=READ_CACHE_SLOTS)
        except OSError as exc:
            raise InputFormatError(f"not an HDF5 / MATLAB v7.3 file ({exc})", path=self.path,
                                   expected="MATLAB 7.3 MAT-file (save -v7.3)") from None
        try:
            self._check_layout()
            self.names = tuple(self._cell_strings("names"))
        except BaseException:
            self.h5.close()
            raise

    def _check_layout(self) -> None:
        missing = [v for v in (*ARRAY_VARIABLES, "names") if v not in self.h5]
        if missing:
            present = ", ".join(sorted(k for k in self.h5 if not k.startswith("#")))
            raise InputFormatError("variable missing from the labelled .mat file", path=self.path,
                                   field=missing[0],
                                   expected=", ".join((*ARRAY_VARIABLES, "names")),
                                   got=present)
        images = self.h5["images"]
        if images.ndim != 4 or images.shape[1] != 3:
            raise InputFormatError("images must be (N, 3, W, H) in h5py (MATLAB H x W x 3 x N)",
                                   path=self.path, field="images", expected="(N, 3, W, H)",
                                   got=images.shape)
        self.n, _, self.width, self.height = (int(s) for s in images.shape)
        for name in ARRAY_VARIABLES[1:]:
            shape = self.h5[name].shape
            if tuple(shape) != (self.n, self.width, self.height):
                raise InputFormatError("array shape disagrees with images", path=self.path,
                                       field=name, expected=(self.n, self.width, self.height),
                                       got=tuple(shape))

    def _string(self, ref) -> str:
        target = self.h5[ref]
        if "MATLAB_empty" in target.attrs and int(np.asarray(target.attrs["MATLAB_empty"])):
            return ""
        codes = np.asarray(target[()]).ravel()
        return "".join(map(chr, codes.astype(np.int64)))

    def _cell_strings(self, name: str) -> list[str]:
        cell = self.h5[name]
        return [self._string(ref) for ref in np.asarray(cell[()]).ravel()]

    def strings(self, name: str) -> list[str]:
        """A cellstr variable (``scenes``, ``rawRgbFilenames``, ...); empty strings if absent."""
        if name not in self.h5:
            return [""] * self.n
        values = self._cell_strings(name)
        if len(values) != self.n:
            raise InputFormatError("cell array length disagrees with the number of frames",
                                   path=self.path, field=name, expected=self.n, got=len(values))
        return values

    def accel(self) -> np.ndarray:
        """``accelData`` as a (4, N) float64 array (NaN if the file has none)."""
        if "accelData" not in self.h5:
            return np.full((4, self.n), np.nan)
        data = np.asarray(self.h5["accelData"][()], dtype=np.float64)
        if data.shape == (self.n, 4) and self.n != 4:  # tolerate an untransposed writer
            data = data.T
        if data.shape != (4, self.n):
            raise InputFormatError("accelData must be (4, N) in h5py (MATLAB N x 4)",
                                   path=self.path, field="accelData", expected=(4, self.n),
                                   got=data.shape)
        return data

    def __len__(self) -> int:
        return self.n

    def read(self, i: int, strings: Mapping[str, list[str]] | None = None,
             accel: np.ndarray | None = None) -> NyuMatFrame:
        """Frame ``i`` (0-based), transposed back to row-major ``(H, W[, 3])``."""
        h5 = self.h5
        strings = strings or {}

        def s(name):
            return strings[name][i] if name in strings else ""

        def array(name):
            try:
                return h5[name][i]
            except (OSError, RuntimeError) as exc:  # e.g. a corrupt chunk: "filter returned failure"
                where = s("rawDepthFilenames") or f"#{i + 1}"
                raise InputFormatError(f"cannot read frame {i + 1} ({str(exc).splitlines()[0]})",
                                       path=self.path, frame=where, field=name) from None

        return NyuMatFrame(
            rgb=np.ascontiguousarray(array("images").transpose(2, 1, 0)),
            depth=np.ascontiguousarray(array("depths").T),
            raw_depth=np.ascontiguousarray(array("rawDepths").T),
            labels=np.ascontiguousarray(array("labels").T),
            instances=np.ascontiguousarray(array("instances").T),
            accel=(accel[:, i] if accel is not None else np.full(4, np.nan)),
            scene=s("scenes"), scene_type=s("sceneTypes"),
            raw_rgb_filename=s("rawRgbFilenames"), raw_depth_filename=s("rawDepthFilenames"),
        )

    def __iter__(self) -> Iterator[NyuMatFrame]:
        strings = {name: self.strings(name) for name in STRING_VARIABLES}
        accel = self.accel()
        for i in range(self.n):
            yield self.read(i, strings, accel)

    def close(self) -> None:
        self.h5.close()

    def __enter__(self) -> NyuMatFile:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# -- records <-> frames ----------------------------------------------------------------------

def accel_vector(accel: AccelSample | None) -> np.ndarray:
    """``[x, y, z, tilt_angle]`` raw counts (``get_accel_data.m``), NaN if there is no sample."""
    if accel is None:
        return np.full(4, np.nan)
    return np.array([accel.x, accel.y, accel.z, accel.tilt_angle], dtype=np.float64)


def accel_from_vector(values: np.ndarray) -> AccelSample | None:
    """Inverse of :func:`accel_vector` when the values are integral raw counts, else None."""
    v = np.asarray(values, dtype=np.float64)
    if not np.all(np.isfinite(v)) or not np.all(v == np.round(v)):
        return None
    if not (np.all(np.abs(v[:3]) <= 32767) and -128 <= v[3] <= 127):
        return None
    return AccelSample(int(v[0]), int(v[1]), int(v[2]), int(v[3]))


def frame_id_from_filename(raw_depth_filename: str, scene: str, index: int) -> str:
    """``bedroom_0001/d-1294.56-2965.pgm`` -> ``bedroom_0001/d-1294.56-2965`` (our frame id).

    Without a usable file name the id is ``<scene>/frame_<index + 1:05d>``.
    """
    name = raw_depth_filename.replace("\\", "/").strip("/")
    if name:
        parts = name.split("/")
        stem = parts[-1][:-4] if parts[-1].lower().endswith(".pgm") else parts[-1]
        folder = parts[-2] if len(parts) >= 2 else scene
        if folder and stem:
            return f"{folder}/{stem}"
    return f"{scene or 'scene'}/frame_{index + 1:05d}"


def record_to_frame(rec: NyuMatFrame, names: tuple[str, ...], frame_id: str,
                    ) -> tuple[Frame, Annotation, dict]:
    """A file frame as our records; the third value lists what could not be kept exactly.

    ``rawDepths`` 0 -> NaN (our "no measurement"); ``depths`` becomes ``filled_depth`` when it
    is finite everywhere. Instances on unlabelled pixels (not allowed by :class:`Annotation`)
    are cleared and counted.
    """
    notes: dict = {}
    raw = rec.raw_depth.astype(np.float32, copy=True)
    if np.any(raw < 0) or np.isinf(raw).any():
        raise InputFormatError("rawDepths must be metres >= 0 (0 = hole)", frame=frame_id,
                               field="rawDepths", expected=">= 0", got=float(np.nanmin(raw)))
    raw[raw == 0] = np.nan
    filled = rec.depth.astype(np.float32, copy=False)
    if not np.isfinite(filled).all():
        notes["depths_not_finite"] = True
        filled = None
    instances = rec.instances.astype(np.uint16)
    stray = (rec.labels == 0) & (instances != 0)
    if stray.any():
        notes["instances_on_unlabelled"] = int(stray.sum())
        instances[stray] = 0
    scene = rec.scene or frame_id.split("/")[0]
    frame = Frame(rgb=rec.rgb, depth=raw, filled_depth=filled, accel=accel_from_vector(rec.accel),
                  frame_id=frame_id, scene_id=scene, scene_type=rec.scene_type or _scene_type(scene))
    if frame.accel is None and np.all(np.isfinite(rec.accel)):
        notes["accel"] = [float(v) for v in rec.accel]
    annotation = Annotation(labels=rec.labels.astype(np.uint16, copy=False), instances=instances,
                            names=names, frame_id=frame_id)
    return frame, annotation, notes


def _scene_type(scene: str) -> str:
    # get_scene_type_from_scene.m: drop the trailing "_<digits><letter?>"
    import re

    match = re.search(r"_\d+\w?$", scene)
    return scene[: match.start()] if match else scene


def frame_to_record(frame: Frame, annotation: Annotation | None, *, allow_unfilled: bool = False,
                    provenance: Mapping | None = None) -> NyuMatFrame:
    """Our records as a file frame (NaN -> 0 in ``rawDepths``; instances must fit uint8)."""
    fid = frame.frame_id
    provenance = provenance or {}
    raw = np.nan_to_num(frame.depth, nan=0.0).astype(np.float32)
    if frame.filled_depth is not None:
        filled = frame.filled_depth
    elif allow_unfilled:
        filled = raw
    else:
        raise DatasetError("frame has no filled (in-painted) depth for 'depths'; run `nyud fill` "
                           "before building, or export with --allow-unfilled (writes rawDepths "
                           "there)", frame=fid, field="filled_depth")
    h, w = frame.height, frame.width
    if annotation is None:
        labels = np.zeros((h, w), np.uint16)
        instances = np.zeros((h, w), np.uint8)
    else:
        labels = annotation.labels
        if annotation.instances.size and int(annotation.instances.max()) > 255:
            raise ValidationError("instance index too large for the file's uint8 'instances'",
                                  frame=fid, field="instances", expected="<= 255",
                                  got=int(annotation.instances.max()))
        instances = annotation.instances.astype(np.uint8)
    accel = accel_vector(frame.accel)
    if frame.accel is None and fid in provenance.get("accel", {}):
        accel = np.asarray(provenance["accel"][fid], dtype=np.float64)
    depth_name = provenance.get("rawDepthFilenames", {}).get(fid, f"{fid}.pgm")
    rgb_name = provenance.get("rawRgbFilenames", {}).get(fid, "")
    return NyuMatFrame(rgb=frame.rgb, depth=filled, raw_depth=raw, labels=labels,
                       instances=instances, accel=accel, scene=frame.scene_id,
                       scene_type=frame.scene_type, raw_rgb_filename=rgb_name,
                       raw_depth_filename=depth_name)


# -- splits.mat and support_labels.mat -------------------------------------------------------

def mat5_text_header(created: _dt.datetime | None = None) -> bytes:
    """The 116-byte descriptive text of a MATLAB v5 header (as in NYU's own splits.mat)."""
    created = created or _dt.datetime.now(_dt.UTC)
    text = (f"MATLAB 5.0 MAT-file, Platform: GLNXA64, Created on: "
            f"{created.strftime('%a %b %d %H:%M:%S %Y')}").encode("ascii")
    return text.ljust(116, b" ")[:116]


def write_splits_mat(path: str | Path, split: Mapping[str, Sequence[str]],
                     frame_order: Sequence[str], created: _dt.datetime | None = None,
                     ) -> dict[str, np.ndarray]:
    """``splits.mat`` (MATLAB v5): ``<part>Ndxs`` uint16 (n, 1), 1-based into ``frame_order``.

    Frames of the split that are not in ``frame_order`` (not exported) are left out. The
    header's creation time is ``created`` (the dataset's), so exports are byte-reproducible.
    """
    import io

    import scipy.io

    from nyud.io import atomic_write_bytes
    from nyud.splits import split_to_index_lists

    order = set(frame_order)
    kept = {part: [f for f in ids if f in order] for part, ids in split.items()}
    lists = split_to_index_lists(kept, frame_order)
    buffer = io.BytesIO()
    scipy.io.savemat(buffer, {f"{part}Ndxs": idx for part, idx in lists.items()},
                     format="5", do_compression=False, oned_as="column")
    data = mat5_text_header(created) + buffer.getvalue()[116:]
    atomic_write_bytes(path, data)
    return lists


def read_splits_mat(path: str | Path, frame_order: Sequence[str]) -> dict[str, list[str]]:
    """The split of a ``splits.mat`` as frame ids (``trainNdxs`` -> ``train``, ...)."""
    import scipy.io

    from nyud.splits import index_list_split

    try:
        mat = scipy.io.loadmat(path)
    except FileNotFoundError:
        raise InputFormatError("splits file not found", path=path) from None
    except Exception as exc:  # scipy raises several types on a non-MAT file
        raise InputFormatError(f"not a readable MATLAB file ({exc})", path=path) from None
    lists = {k[: -len("Ndxs")]: np.asarray(v).ravel() for k, v in mat.items()
             if k.endswith("Ndxs") and not k.startswith("__")}
    if not lists:
        raise InputFormatError("no <part>Ndxs variable (trainNdxs, testNdxs)", path=path,
                               field="trainNdxs")
    return index_list_split(frame_order, lists)


def _nyu_crop(shape: tuple[int, int]) -> bool:
    # the NYU support numbering is defined on the 427 x 561 crop of 480 x 640 images; other
    # sizes (synthetic data) are numbered uncropped
    from nyud.annotations.support import NYU_IMAGE_SHAPE

    return tuple(shape) == NYU_IMAGE_SHAPE


def support_rows(annotation: Annotation | None) -> tuple[np.ndarray, int]:
    """NYU ``[supported, supporter, type]`` rows of one frame and the count of relations that
    have no NYU region id (cropped away or under 10 pixels): :func:`nyud.annotations.support.to_nyu_rows`."""
    if annotation is None:
        return np.zeros((0, 3)), 0
    from nyud.annotations import support as nyu_support

    rows, dropped = nyu_support.to_nyu_rows(annotation, crop=_nyu_crop(annotation.shape))
    return rows, len(dropped)


# -- export ----------------------------------------------------------------------------------

def export_nyu_mat(ds: DatasetLike, out_dir: str | Path, *, split_set: str = "default",
                   compression: str | None = "gzip", level: int = 1, allow_unfilled: bool = False,
                   annotated_only: bool = True, support: bool = True,
                   created: _dt.datetime | None = None) -> ExportReport:
    """Write ``nyu_depth_v2_labeled.mat``, ``splits.mat`` and ``support_labels.mat``.

    Parameters
    ----------
    ds
        The dataset version (frames in its stored order; index files refer to that order).
    split_set
        Which split set becomes ``splits.mat`` (skipped, with a note, if absent).
    compression, level
        HDF5 filter of the image arrays: ``"gzip"`` (deflate, which MATLAB reads) or ``None``.
    allow_unfilled
        Write ``rawDepths`` as ``depths`` for frames without filled depth instead of refusing.
    annotated_only
        Export only annotated frames (the labelled set); otherwise unlabelled frames get 0 labels.
    support
        Also write ``support_labels.mat``.
    """
    out_dir = prepare_output(out_dir)
    report = ExportReport("nyu-mat", out_dir)
    ids = select_frames(ds, annotated_only=annotated_only)
    if not ids:
        raise DatasetError("nothing to export: the dataset has no (annotated) frames",
                           field="frames")
    first = ds.read_frame(ids[0])
    provenance = (getattr(ds, "config", None) or {}).get("nyu_mat", {})
    if created is None and getattr(ds, "manifest", None):
        try:
            created = _dt.datetime.fromisoformat(ds.manifest["created"])
        except (KeyError, ValueError):
            created = None
    rows_per_image: list[np.ndarray] = []
    dropped = 0
    mat_path = out_dir / LABELED_FILE
    from nyud.progress import track

    with NyuMatWriter(mat_path, n=len(ids), height=first.height, width=first.width,
                      names=ds.names, compression=compression, level=level,
                      created=created) as writer:
        for i, (frame, annotation) in enumerate(track(iter_records(ds, ids, out_dir), total=len(ids),
                                                      desc="nyu-mat")):
            writer.write(i, frame_to_record(frame, annotation, allow_unfilled=allow_unfilled,
                                            provenance=provenance))
            if support:
                rows, lost = support_rows(annotation)
                rows_per_image.append(rows)
                dropped += lost
    report.frames = len(ids)
    report.files.append(mat_path)
    if split_set in ds.splits:
        write_splits_mat(out_dir / SPLITS_FILE, ds.splits[split_set], ids, created)
        report.files.append(out_dir / SPLITS_FILE)
    else:
        report.notes.append(f"no split set '{split_set}': splits.mat not written")
    if support:
        from nyud.annotations.support import write_support_mat

        write_support_mat(out_dir / SUPPORT_FILE, rows_per_image)
        report.files.append(out_dir / SUPPORT_FILE)
        if dropped:
            report.notes.append(f"{dropped} support relation(s) have no NYU region id (region "
                                "cropped away or under 10 pixels) and are not in support_labels.mat")
    return report


# -- import ----------------------------------------------------------------------------------

@dataclass
class ImportReport:
    """What ``nyud import nyu-mat`` stored."""

    name: str
    version: str
    frames: int
    content_hash: str
    notes: list[str]

    def to_dict(self) -> dict:
        return {"name": self.name, "version": self.version, "frames": self.frames,
                "content_hash": self.content_hash, "notes": list(self.notes)}


def import_nyu_mat(path: str | Path, store, name: str, version: str, *,
                   splits: str | Path | None = None, support: str | Path | None = None,
                   parent: str | None = None, camera=None,
                   allow_scene_overlap: bool = False) -> ImportReport:
    """Build a dataset version from a ``nyu_depth_v2_labeled.mat``-layout file, streaming.

    Parameters
    ----------
    path
        The labelled file (MATLAB v7.3).
    store
        A :class:`nyud.store.DatasetStore`.
    splits
        Optional ``splits.mat`` (``trainNdxs``/``testNdxs``, 1-based in file order): becomes the
        ``default`` split set, reproduced exactly.
    support
        Optional ``support_labels.mat``, converted from NYU region numbering to our
        ``(label, instance)`` relations.
    parent
        Optional parent version: the semantic-version rules of :mod:`nyud.build` are checked
        against it and the CHANGELOG is the diff.
    """
    from nyud.progress import track
    from nyud.store.encoding import frame_id_problem
    from nyud.store.store import check_dataset_name

    check_dataset_name(name)
    notes: list[str] = []
    provenance: dict[str, dict] = {"rawRgbFilenames": {}, "rawDepthFilenames": {}, "accel": {}}
    if support:
        from nyud.annotations.support import read_support_mat

        support_cells = read_support_mat(support)
    else:
        support_cells = None
    with NyuMatFile(path) as mat:
        if support_cells is not None and len(support_cells) != mat.n:
            raise InputFormatError("support labels must have one cell per frame", path=support,
                                   field="supportLabels", expected=mat.n, got=len(support_cells))
        strings = {v: mat.strings(v) for v in STRING_VARIABLES}
        accel = mat.accel()
        ids: list[str] = []
        seen: set[str] = set()
        for i in range(mat.n):
            fid = frame_id_from_filename(strings["rawDepthFilenames"][i], strings["scenes"][i], i)
            problem = frame_id_problem(fid)
            if problem is not None:  # e.g. "../../x.pgm" would become a path outside exports
                raise InputFormatError(f"frame {i + 1}: {problem}", path=path,
                                       field="rawDepthFilenames", got=strings["rawDepthFilenames"][i])
            if fid in seen:
                fid = f"{fid}_{i + 1:05d}"
            seen.add(fid)
            ids.append(fid)
        split_sets = {"default": read_splits_mat(splits, ids)} if splits else {}
        config = {"source": {"format": "nyu-mat", "file": str(Path(path).name),
                             "splits": str(Path(splits).name) if splits else None,
                             "support": str(Path(support).name) if support else None}}
        stray = 0
        not_finite: list[str] = []
        parent_ds = None
        if parent is None and store.versions(name):
            parent = store.versions(name)[-1]
            notes.append(f"parent defaults to the latest version, {parent}")
        if parent is not None:
            from nyud.build import plausible_successor

            plausible_successor(parent, version)
            parent_ds = store.open(name, parent)

        def annotation_of(fid: str) -> Annotation:
            # re-read one frame's annotation (the version check diffs changed frames only)
            i = ids.index(fid)
            _, ann, _ = record_to_frame(mat.read(i, strings, accel), mat.names, fid)
            return _with_support(ann, support_cells[i]) if support_cells is not None else ann

        with store.create(name, version, names=mat.names, camera=camera, parent=parent,
                          config=config) as writer:
            for i in track(range(mat.n), total=mat.n, desc="import"):
                rec = mat.read(i, strings, accel)
                frame, annotation, frame_notes = record_to_frame(rec, mat.names, ids[i])
                stray += frame_notes.get("instances_on_unlabelled", 0)
                if frame_notes.get("depths_not_finite"):
                    not_finite.append(ids[i])
                if "accel" in frame_notes:
                    provenance["accel"][ids[i]] = frame_notes["accel"]
                if rec.raw_rgb_filename:
                    provenance["rawRgbFilenames"][ids[i]] = rec.raw_rgb_filename
                if rec.raw_depth_filename != f"{ids[i]}.pgm":
                    provenance["rawDepthFilenames"][ids[i]] = rec.raw_depth_filename
                if support_cells is not None:
                    annotation = _with_support(annotation, support_cells[i])
                writer.add_frame(frame, annotation)
            # file provenance the records have no field for (raw RGB file names, non-count
            # accelData): kept in the config, which the content hash does not cover
            writer.config["nyu_mat"] = {k: v for k, v in provenance.items() if v}
            if split_sets:
                from nyud.splits import validate_splits

                scene_of = {f: writer.frames[f]["scene_id"] for f in writer.frames}
                validate_splits(split_sets, scene_of, allow_scene_overlap=allow_scene_overlap)
                writer.set_splits(split_sets)
            if parent_ds is not None:
                from nyud.build import check_against_parent

                with parent_ds:
                    _, writer.changelog = check_against_parent(writer, parent_ds, annotation_of)
            else:
                writer.changelog = (f"- Imported from {Path(path).name}: {mat.n} frames, "
                                    f"{len(mat.names)} class names.\n")
        if stray:
            notes.append(f"{stray} pixels had an instance on label 0; set to 0")
        if not_finite:
            notes.append(f"{len(not_finite)} frame(s) have NaN/inf in 'depths': stored without "
                         f"filled depth, e.g. {not_finite[0]}")
    with store.open(name, version) as ds:
        return ImportReport(name, version, len(ids), ds.content_hash, notes)


def _with_support(annotation: Annotation, rows: np.ndarray) -> Annotation:
    from nyud.annotations import support as nyu_support

    relations = nyu_support.from_nyu_rows(rows, annotation.labels, annotation.instances,
                                          crop=_nyu_crop(annotation.shape),
                                          frame=annotation.frame_id, names=annotation.names)
    return Annotation(labels=annotation.labels, instances=annotation.instances,
                      names=annotation.names, support=tuple(relations),
                      frame_id=annotation.frame_id)
