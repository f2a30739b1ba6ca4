"""Issue 13 (and 12 section 7): exports never mix with old files, never land in the store,
follow the umask, and OS / HDF5 errors are one line naming the file (through the CLI)."""

from __future__ import annotations

import errno
import os
import tempfile

import h5py
import pytest

from nyud.cli import main
from nyud.export.nyu_mat import LABELED_FILE, SPLITS_FILE, SUPPORT_FILE
from nyud.store import DatasetStore
from tests.test_export_fixtures import make_dataset, official_like_arrays, write_official_like


def nyud(*argv):
    return main(["--quiet", *map(str, argv)])


@pytest.fixture()
def store(tmp_path):
    store, ds = make_dataset(tmp_path / "store")
    ds.close()
    return store


def test_non_empty_output_refused_and_force_leaves_no_stale_files(store, tmp_path, capsys):
    out = tmp_path / "out"
    assert nyud("export", "tiny@1.0.0", "--format", "nyu-mat", "-o", out, "--store", store.root) == 0
    assert (out / SPLITS_FILE).is_file() and (out / SUPPORT_FILE).is_file()
    assert nyud("export", "tiny@1.0.0", "--format", "nyu-mat", "-o", out, "--no-support",
                "--split-set", "none", "--store", store.root) == 2
    assert "not empty" in capsys.readouterr().err
    assert nyud("export", "tiny@1.0.0", "--format", "nyu-mat", "-o", out, "--no-support",
                "--split-set", "none", "--force", "--store", store.root) == 0
    assert sorted(p.name for p in out.iterdir() if not p.name.startswith(".")) == [LABELED_FILE]
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]   # no temporaries
    # the folder re-imports (the stale splits.mat / support_labels.mat are gone)
    assert nyud("import", "nyu-mat", out / LABELED_FILE, "--name", "back", "--version", "1.0.0",
                "--store", tmp_path / "other") == 0


def test_png_reexport_of_one_part_has_no_stale_frame_folders(store, tmp_path):
    out = tmp_path / "png"
    assert nyud("export", "tiny@1.0.0", "--format", "png", "-o", out, "--store", store.root) == 0
    assert nyud("export", "tiny@1.0.0", "--format", "png", "--part", "test", "-o", out, "--force",
                "--store", store.root) == 0
    with store.open("tiny") as ds:
        test = set(ds.split("test"))
    frame_dirs = {f"{p.parent.name}/{p.name}" for p in out.glob("*/*") if (p / "rgb.png").is_file()}
    assert frame_dirs == test


def test_force_only_replaces_an_earlier_export(store, tmp_path, capsys):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "thesis.tex").write_text("precious")
    assert nyud("export", "tiny@1.0.0", "--format", "png", "-o", mine, "--force",
                "--store", store.root) == 2
    assert "remove it yourself" in capsys.readouterr().err
    assert (mine / "thesis.tex").read_text() == "precious"


@pytest.mark.parametrize("where", ["inside a version", "the store itself", "a parent of the store"])
def test_outputs_in_or_around_the_store_are_refused(store, tmp_path, capsys, where):
    out = {"inside a version": store.path("tiny", "1.0.0") / "x", "the store itself": store.root,
           "a parent of the store": tmp_path}[where]
    assert nyud("export", "tiny@1.0.0", "--format", "png", "-o", out, "--force",
                "--store", store.root) == 2
    assert "outside the dataset store" in capsys.readouterr().err
    assert nyud("verify", "tiny@1.0.0", "--store", store.root) == 0


def test_exported_mat_follows_the_umask(store, tmp_path):
    old = os.umask(0o022)
    try:
        assert nyud("export", "tiny@1.0.0", "--format", "nyu-mat", "-o", tmp_path / "m",
                    "--store", store.root) == 0
    finally:
        os.umask(old)
    for name in (LABELED_FILE, SPLITS_FILE, SUPPORT_FILE):
        assert (tmp_path / "m" / name).stat().st_mode & 0o777 == 0o644, name


def test_mat_writer_fsyncs_its_folder(tmp_path, monkeypatch):
    import nyud.io

    synced = []
    real = nyud.io.fsync_directory
    monkeypatch.setattr(nyud.io, "fsync_directory", lambda f, **kw: (synced.append(str(f)), real(f, **kw)))
    store, ds = make_dataset(tmp_path / "store")
    from nyud.export.nyu_mat import export_nyu_mat

    with ds:
        export_nyu_mat(ds, tmp_path / "direct")
    assert str(tmp_path / "direct") in synced


# -- OS and HDF5 errors: one line, exit 2 ---------------------------------------------------------

@pytest.fixture()
def read_only(monkeypatch, tmp_path):
    """Make everything under ``tmp_path / "ro"`` fail as a read-only file system does (as root,
    permissions cannot show this)."""
    ro = tmp_path / "ro"
    ro.mkdir()
    real_mkdir, real_mkstemp, real_open = os.mkdir, tempfile.mkstemp, os.open

    def refuse(path):
        raise OSError(errno.EROFS, os.strerror(errno.EROFS), str(path))

    def mkdir(path, *a, **kw):
        return refuse(path) if str(path).startswith(str(ro)) else real_mkdir(path, *a, **kw)

    def mkstemp(*a, dir=None, **kw):
        return refuse(dir) if str(dir).startswith(str(ro)) else real_mkstemp(*a, dir=dir, **kw)

    def open_(path, flags, *a, **kw):
        if str(path).startswith(str(ro)) and flags & (os.O_WRONLY | os.O_RDWR | os.O_CREAT):
            refuse(path)
        return real_open(path, flags, *a, **kw)

    monkeypatch.setattr(os, "mkdir", mkdir)
    monkeypatch.setattr(tempfile, "mkstemp", mkstemp)
    monkeypatch.setattr(os, "open", open_)
    return ro


def test_read_only_outputs_are_one_line_errors(store, tmp_path, read_only, capsys):
    from tests.test_build import make_inputs

    frames, ann = make_inputs(tmp_path / "in", n=3)
    runs = {
        "export": ("export", "tiny@1.0.0", "--format", "png", "-o", read_only / "png", "--store", store.root),
        "build": ("build", "--frames", frames, "--annotations", ann, "--name", "b",
                  "--version", "1.0.0", "--store", read_only / "store"),
        "fill": ("fill", frames, "-o", read_only / "filled"),
    }
    for command, argv in runs.items():
        assert nyud(*argv) == 2, command
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith(f"nyud: {read_only}") and "Read-only file system" in err[0], (command, err)


def _corrupt_first_chunk(path, dataset):
    with h5py.File(path, "r") as f:
        info = f[dataset].id.get_chunk_info(0)
        offset, size = info.byte_offset, info.size
    os.chmod(path, 0o644)
    with open(path, "r+b") as handle:
        handle.seek(offset + size // 3)
        handle.write(b"\xff" * 16)


def test_corrupt_chunk_in_the_store_names_file_and_frame(store, tmp_path, capsys):
    data = store.path("tiny", "1.0.0") / "data.h5"
    with store.open("tiny") as ds:
        fid = ds.frame_ids[0]
    _corrupt_first_chunk(data, f"frames/{fid}/rgb")
    assert nyud("export", "tiny@1.0.0", "--format", "png", "-o", tmp_path / "x", "--store", store.root) == 2
    err = capsys.readouterr().err
    assert f"{data}: frame {fid}: field 'rgb'" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "x").exists()
    assert nyud("verify", "tiny@1.0.0", "--store", store.root) == 1


def test_corrupt_chunk_in_an_imported_mat_names_file_and_frame(tmp_path, capsys):
    mat = write_official_like(tmp_path / "x.mat", official_like_arrays(3), frames_per_chunk=1)
    _corrupt_first_chunk(mat, "depths")
    assert nyud("import", "nyu-mat", mat, "--name", "x", "--version", "1.0.0",
                "--store", tmp_path / "store") == 2
    err = capsys.readouterr().err
    assert str(mat) in err and "field 'depths'" in err and "frame" in err
    assert DatasetStore(tmp_path / "store").leftovers() == []


def test_clean_removes_unfinished_exports(tmp_path, capsys):
    parent = tmp_path / "exports"
    (parent / ".mat.export-dead").mkdir(parents=True)
    (parent / ".mat.export-dead" / "nyu_depth_v2_labeled.mat").write_bytes(b"x")
    (parent / ".nyu_depth_v2_labeled.mat.k3j2.tmp").write_bytes(b"x")
    (parent / "keep.txt").write_text("mine")
    assert nyud("clean", "--exports", parent, "--dry-run", "--store", tmp_path / "store") == 0
    assert "2 leftover(s)" in capsys.readouterr().out and len(list(parent.iterdir())) == 3
    assert nyud("clean", "--exports", parent, "--store", tmp_path / "store") == 0
    assert [p.name for p in parent.iterdir()] == ["keep.txt"]
