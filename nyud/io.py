"""Small I/O helpers shared by every writer: atomic file writes.

A file is written to a temporary name in the same folder, flushed and fsync'ed, then renamed
over the target, so a reader sees either the old file or the complete new one, never half.
"""

from __future__ import annotations

import errno
import os
import tempfile
from pathlib import Path


def atomic_write_bytes(path: str | Path, data: bytes, *, overwrite: bool = True,
                       fsync_dir: bool = False) -> None:
    """Write ``data`` to ``path`` atomically (temporary file + fsync + rename).

    Parameters
    ----------
    overwrite
        ``False`` refuses an existing target: the complete temporary file is hard-linked to
        ``path``, which fails if ``path`` exists, so no concurrent writer can be overwritten
        either (where the file system has no hard links: an existence check, then rename).
        Raises :class:`FileExistsError` naming ``path``.
    fsync_dir
        Also fsync the folder after the rename, so that the new name itself survives a crash
        (crash-safe dumps whose index lists only durable files).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if not overwrite and path.exists():
        raise FileExistsError(errno.EEXIST, "refusing to overwrite an existing file", str(path))
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        # mkstemp creates 0600; give the file the mode a plain open() would (0666 & ~umask)
        os.fchmod(fd, 0o666 & ~_umask())
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        if overwrite:
            os.replace(tmp, path)
        else:
            _link_new(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    if fsync_dir:
        fsync_directory(path.parent)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _link_new(tmp: str, path: Path) -> None:
    """Give the finished temporary file the name ``path`` only if that name is free."""
    try:
        os.link(tmp, path)  # atomic, and fails with FileExistsError if path exists
    except FileExistsError:
        raise FileExistsError(errno.EEXIST, "refusing to overwrite an existing file", str(path)) from None
    except OSError:  # no hard links here (some network/FAT file systems)
        if path.exists():
            raise FileExistsError(errno.EEXIST, "refusing to overwrite an existing file", str(path)) from None
        os.replace(tmp, path)
        return
    os.unlink(tmp)


def fsync_directory(folder: str | Path) -> None:
    """fsync a folder, making renames and new names in it durable (no-op where unsupported)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    atomic_write_bytes(path, text.encode("utf-8"))


#: zip member timestamp of :func:`npz_bytes` (the earliest a zip can hold): no clock in the bytes
_ZIP_EPOCH = (1980, 1, 1, 0, 0, 0)


def npz_bytes(arrays: dict, *, compresslevel: int = 1) -> bytes:
    """A compressed ``.npz`` (readable by ``np.load``) whose bytes depend only on the arrays.

    ``numpy.savez_compressed`` stamps the current time into the zip entries; this writes the
    same layout with members in name order and a fixed timestamp, so that the same arrays give
    byte-identical files (reproducible outputs, resumable runs verified by hash).
    """
    import io
    import zipfile

    import numpy as np

    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        for key in sorted(arrays):
            member = io.BytesIO()
            np.lib.format.write_array(member, np.ascontiguousarray(arrays[key]), allow_pickle=False)
            info = zipfile.ZipInfo(f"{key}.npy", date_time=_ZIP_EPOCH)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            archive.writestr(info, member.getvalue(), compresslevel=compresslevel)
    return buffer.getvalue()
