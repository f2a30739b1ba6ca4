"""Issue 13 item 1: a full disk during `nyud build` and `nyud export` leaves nothing behind, and
earlier versions still verify.

Three ways to fill the disk: a free-space probe that reports the disk filling up (portable),
a write wrapper that makes ``fsync`` fail with ENOSPC (where delayed-allocation file systems
report it), and, where this process may mount one (root on Linux), a real 12 MB tmpfs.
"""

from __future__ import annotations

import errno
import os
import shutil
import subprocess
import sys
from collections import namedtuple
from pathlib import Path

import pytest

from nyud.capture import frames as frames_io
from nyud.cli import main
from nyud.store import DatasetStore
from tests.store_fixtures import make_frame
from tests.test_build import make_inputs

ROOT = Path(__file__).resolve().parent.parent


def nyud(*argv):
    return main(["--quiet", *map(str, argv)])


def _build(frames, ann, version, store):
    return nyud("build", "--frames", frames, "--annotations", ann, "--name", "syn",
                "--version", version, "--store", store)


def _nothing_left(store: Path, export_parent: Path | None = None) -> None:
    leftovers = DatasetStore(store).leftovers()
    assert leftovers == [], leftovers
    if export_parent is not None:
        assert [p for p in export_parent.iterdir() if p.name.startswith(".")] == []


@pytest.fixture()
def built(tmp_path):
    frames, ann = make_inputs(tmp_path / "v1", n=6)
    assert _build(frames, ann, "1.0.0", tmp_path / "store") == 0
    frames2, ann2 = make_inputs(tmp_path / "v2", n=9)          # a minor change: 3 new frames
    return tmp_path / "store", (frames2, ann2)


def _disk_filling_after(monkeypatch, calls: int) -> None:
    """``shutil.disk_usage`` reports plenty of space for ``calls`` probes, then 1 MB."""
    import nyud.io

    real = shutil.disk_usage
    seen = [0]

    def usage(path):
        seen[0] += 1
        total, used, free = real(path)
        return namedtuple("usage", "total used free")(total, used, free if seen[0] <= calls else 1 << 20)

    monkeypatch.setattr(nyud.io.shutil, "disk_usage", usage)


def test_disk_filling_up_during_build_and_export(built, tmp_path, monkeypatch, capsys):
    store, (frames, ann) = built
    _disk_filling_after(monkeypatch, calls=4)
    assert _build(frames, ann, "1.1.0", store) == 2
    assert "not enough free disk space" in capsys.readouterr().err
    _nothing_left(store)
    assert DatasetStore(store).versions("syn") == ["1.0.0"]
    _disk_filling_after(monkeypatch, calls=2)
    out = tmp_path / "exports" / "mat"
    assert nyud("export", "syn@1.0.0", "--format", "nyu-mat", "-o", out, "--store", store) == 2
    assert "not enough free disk space" in capsys.readouterr().err
    assert not out.exists()
    _nothing_left(store, out.parent)
    monkeypatch.undo()
    assert nyud("verify", "syn@1.0.0", "--store", store) == 0


@pytest.mark.skipif(not Path("/proc/self/fd").is_dir(), reason="needs /proc/self/fd")
@pytest.mark.parametrize("command", ["build", "export nyu-mat", "export png"])
def test_enospc_from_a_write_is_one_line_and_leaves_nothing(built, tmp_path, monkeypatch, capsys, command):
    store, (frames, ann) = built
    real_fsync = os.fsync
    watched = str(tmp_path / "store" / "syn" / ".tmp-") if command == "build" else str(tmp_path / "exports" / ".")

    def fsync(fd):
        if os.readlink(f"/proc/self/fd/{fd}").startswith(watched):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real_fsync(fd)

    monkeypatch.setattr(os, "fsync", fsync)
    if command == "build":
        assert _build(frames, ann, "1.1.0", store) == 2
    else:
        fmt = command.split()[1]
        assert nyud("export", "syn@1.0.0", "--format", fmt, "-o", tmp_path / "exports" / fmt,
                    "--store", store) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "No space left on device" in err[0], err
    (tmp_path / "exports").mkdir(exist_ok=True)
    _nothing_left(store, tmp_path / "exports")
    assert not (tmp_path / "exports" / "nyu-mat").exists() and not (tmp_path / "exports" / "png").exists()
    monkeypatch.undo()
    assert DatasetStore(store).versions("syn") == ["1.0.0"]
    assert nyud("verify", "syn@1.0.0", "--store", store) == 0


# -- a real small file system -----------------------------------------------------------------

@pytest.fixture()
def tmpfs(tmp_path, request):
    size = getattr(request, "param", "12m")
    mount = tmp_path / "tmpfs"
    mount.mkdir()
    if sys.platform != "linux" or os.geteuid() != 0 or shutil.which("mount") is None:
        pytest.skip("mounting a tmpfs needs root on Linux")
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(mount)],
                          capture_output=True)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {done.stderr.decode().strip()}")
    try:
        yield mount
    finally:
        subprocess.run(["umount", str(mount)], check=False)


def _big_inputs(root: Path, n: int = 4) -> tuple[Path, Path]:
    """Frames of 240 x 320 random pixels (incompressible: ~1.3 MB stored each)."""
    from nyud.annotations import io as ann_io
    from tests.store_fixtures import NAMES, make_annotation

    annotations = {}
    for i in range(n):
        frame = make_frame(i, scene=f"office_{i % 3:04d}", shape=(240, 320))
        frames_io.write_extracted_frame(root / "frames", frame)
        annotations[frame.frame_id] = make_annotation(frame)
    ann_io.write_annotations(root / "ann", annotations, NAMES)
    return root / "frames", root / "ann"


def _cli(*argv, env_extra=None):
    env = dict(os.environ, PYTHONPATH=str(ROOT), **(env_extra or {}))
    return subprocess.run([sys.executable, "-m", "nyud", "--quiet", *map(str, argv)],
                          capture_output=True, text=True, env=env, cwd=ROOT)


def test_full_tmpfs_during_build_and_export(tmpfs, tmp_path):
    store = tmpfs / "store"
    small_frames, small_ann = make_inputs(tmp_path / "v1", n=3)
    done = _cli("build", "--frames", small_frames, "--annotations", small_ann, "--name", "syn",
                "--version", "1.0.0", "--store", store)
    assert done.returncode == 0, done.stderr
    frames, ann = _big_inputs(tmp_path / "big")
    done = _cli("build", "--frames", frames, "--annotations", ann, "--name", "syn",
                "--version", "2.0.0", "--store", store)
    assert done.returncode == 2 and "not enough free disk space" in done.stderr, done.stderr
    assert "Exception ignored" not in done.stderr and len(done.stderr.strip().splitlines()) == 1
    _nothing_left(store)
    # an export that does not fit: a ballast file leaves less than the reserve free
    ballast = tmpfs / "ballast"
    ballast.write_bytes(b"\0" * (shutil.disk_usage(tmpfs).free - (6 << 20)))
    done = _cli("export", "syn@1.0.0", "--format", "nyu-mat", "-o", tmpfs / "out", "--store", store)
    assert done.returncode == 2 and "not enough free disk space" in done.stderr, done.stderr
    assert sorted(p.name for p in tmpfs.iterdir()) == ["ballast", "store"]
    ballast.unlink()
    assert _cli("verify", "syn@1.0.0", "--store", store).returncode == 0


@pytest.mark.parametrize("tmpfs", ["3m"], indirect=True)
def test_crash_inside_hdf5_is_cleaned_by_nyud_clean(tmpfs, tmp_path):
    """Without the free-space guard HDF5 meets the full disk, h5py cannot report it and the
    process may crash (as issue 13 found): nothing visible is left, and `nyud clean` removes
    the temporary folder."""
    store = tmpfs / "store"
    script = ("import sys, nyud.store.writer as w; w.ensure_free_space = lambda *a, **k: None; "
              "from nyud.cli import main; sys.exit(main(sys.argv[1:]))")

    def unguarded(frames, ann, version):
        return subprocess.run([sys.executable, "-c", script, "--quiet", "build", "--frames", str(frames),
                               "--annotations", str(ann), "--name", "syn", "--version", version,
                               "--store", str(store)], capture_output=True, text=True,
                              env=dict(os.environ, PYTHONPATH=str(ROOT)), cwd=ROOT)

    frames, ann = make_inputs(tmp_path / "v1", n=3)
    assert unguarded(frames, ann, "1.0.0").returncode == 0
    done = unguarded(*_big_inputs(tmp_path / "big", n=6), "2.0.0")
    assert done.returncode != 0
    assert DatasetStore(store).versions("syn") == ["1.0.0"]
    cleaned = _cli("clean", "--store", store)
    assert cleaned.returncode == 0, cleaned.stderr
    _nothing_left(store)
    assert _cli("verify", "syn@1.0.0", "--store", store).returncode == 0
