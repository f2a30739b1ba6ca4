"""Small I/O helpers shared by every writer: atomic file writes.

A file is written to a temporary name in the same folder, flushed and fsync'ed, then renamed
over the target, so a reader sees either the old file or the complete new one, never half.
"""

from __future__ import annotations

import contextlib
import errno
import os
import shutil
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


def fsync_directory(folder: str | Path, *, strict: bool = False) -> None:
    """fsync a folder, making renames and new names in it durable.

    Where folders cannot be fsync'ed (``EINVAL``/``EBADF``/``ENOTSUP``: some file systems and
    platforms) this is a no-op; with ``strict``, any other error (``EIO``, ``ENOSPC``) raises.
    """
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        if strict:
            raise
        return
    try:
        os.fsync(fd)
    except OSError as exc:
        if strict and exc.errno not in (errno.EINVAL, errno.EBADF, errno.ENOTSUP, errno.EROFS):
            raise
    finally:
        os.close(fd)


def display_path(path: str | Path) -> str:
    """``path`` as printable text: bytes that are not UTF-8 shown as ``\\xNN`` escapes."""
    return os.fsencode(str(path)).decode("utf-8", "backslashreplace")


def check_utf8_name(path: str | Path, *, what: str) -> None:
    """Refuse a file or folder whose name is not valid UTF-8 (it cannot become a frame id:
    HDF5 names, JSON and the exports' paths are UTF-8), naming it readably."""
    from nyud.errors import UserError

    try:
        Path(path).name.encode("utf-8")
    except UnicodeEncodeError:
        raise UserError(f"the {what} name is not valid UTF-8 (frame ids are UTF-8 text); rename it",
                        path=display_path(path)) from None


#: head room every writer leaves free beyond its estimate (HDF5 metadata, manifests, reports)
RESERVE_BYTES = 8 << 20


def free_bytes(folder: str | Path) -> int:
    """Free bytes on the file system of ``folder`` (or of its nearest existing parent)."""
    probe = Path(folder)
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    return shutil.disk_usage(probe).free


def ensure_free_space(folder: str | Path, needed: int, *, what: str) -> None:
    """Raise :class:`nyud.errors.UserError` unless ``needed`` + :data:`RESERVE_BYTES` bytes are free.

    Writers call this before each large write, so a full disk stops them with a clear message
    (and their cleanup) instead of failing inside a library that cannot report it: HDF5 turns
    ``ENOSPC`` into errors h5py can only print from destructors, then may crash.
    """
    from nyud.errors import UserError

    free = free_bytes(folder)
    want = int(needed) + RESERVE_BYTES
    if free < want:
        raise UserError(f"not enough free disk space to {what}", path=folder, field="disk",
                        expected=f">= {want / 1e6:.1f} MB free", got=f"{free / 1e6:.1f} MB")


@contextlib.contextmanager
def exclusive_lock(path: str | Path):
    """Hold an exclusive advisory ``flock`` on the file ``path`` (created if missing, kept after
    release), waiting for it. Where the platform or file system has no ``flock`` it yields unlocked:
    the callers' work is then merely unserialised, never wrong on one machine."""
    try:
        import fcntl
    except ImportError:  # not POSIX
        yield
        return
    with open(path, "a") as handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX)
            locked = True
        except OSError:  # e.g. a network file system without locks
            locked = False
        try:
            yield
        finally:
            if locked:
                fcntl.flock(handle, fcntl.LOCK_UN)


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
