"""Issue 13 items 13-16 through the CLI: non-UTF-8 scene names, per-frame fill failures,
extract's reporting of unusable scenes, and outputs nested in the raw dumps."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from nyud import rawdump
from nyud.capture import frames as frames_io
from nyud.cli import main
from nyud.records import Frame
from tests.test_build import make_inputs
from tests.test_capture_io_extract import make_scene


def nyud(*argv):
    return main(["--quiet", *map(str, argv)])


def _small_frame(i: int, depth_all_missing: bool = False) -> Frame:
    rng = np.random.default_rng(i)
    depth = rng.uniform(1.0, 3.0, (30, 40)).astype(np.float32)
    depth[5:12, 8:20] = np.nan
    if depth_all_missing:
        depth[:] = np.nan
    return Frame(rgb=rng.integers(0, 256, (30, 40, 3), dtype=np.uint8), depth=depth,
                 frame_id=f"office_0001/d-{i}.5-{i}", scene_id="office_0001", scene_type="office")


def test_one_frame_without_depth_does_not_abort_fill(tmp_path, capsys):
    frames = tmp_path / "frames"
    for i in range(3):
        frames_io.write_extracted_frame(frames, _small_frame(i, depth_all_missing=(i == 1)))
    out = tmp_path / "filled"
    assert nyud("fill", frames, "-o", out, "--mode", "default") == 1
    err = capsys.readouterr().err
    assert "FAILED office_0001/d-1.5-1" in err and "no measured depth" in err
    report = json.loads((out / "fill-report.json").read_text())
    assert [e["status"] for e in report["frames"]] == ["filled", "failed", "filled"]
    assert report["totals"]["failed"] == 1
    assert frames_io.list_frame_ids(out) == ["office_0001/d-0.5-0", "office_0001/d-2.5-2"]


def _eight_bit_depth_scene(folder):
    """A scene whose only depth file is an 8-bit PGM (maxval 255), with its RGB image."""
    folder.mkdir(parents=True)
    t = 1300000200.0
    depth = rawdump.format_filename("d", t, 1)
    (folder / depth).write_bytes(b"P5 640 480 255\n" + bytes(640 * 480))
    (folder / rawdump.format_filename("r", t + 0.01, 2)).write_bytes(
        rawdump.encode_rgb_ppm(np.zeros((480, 640, 3), np.uint8)))
    return depth


def test_extract_names_wrong_maxval_and_warns_about_scenes_without_frames(tmp_path, capsys):
    root = tmp_path / "dumps"
    make_scene(root / "kitchen_0001", n=1)
    depth_name = _eight_bit_depth_scene(root / "bedroom_0002")
    index_only = root / "office_0003"
    index_only.mkdir()
    (index_only / rawdump.INDEX_NAME).write_text("d-1300000300.000000-1.pgm\nr-1300000300.010000-2.ppm\n")
    assert nyud("extract", root, "-o", tmp_path / "frames") == 3
    err = capsys.readouterr().err
    assert "WARNING scene bedroom_0002 gave no frames: all 1 depth files are unusable (wrong-maxval)" in err
    assert "WARNING scene office_0003 gave no frames: only INDEX.txt" in err
    report = json.loads((tmp_path / "frames" / "extract-report.json").read_text())
    problems = {p["file"]: p for s in report["scenes"] for p in s["dump_problem_files"]}
    assert problems[depth_name]["kind"] == "wrong-maxval" and "maxval 255" in problems[depth_name]["detail"]
    assert report["totals"]["written"] == 1 and report["totals"]["unusable_scenes"] == 2


def test_extract_refuses_an_output_around_the_scene(tmp_path, capsys):
    scene = make_scene(tmp_path / "dumps" / "kitchen_0001", n=1)
    before = sorted(p.name for p in scene.iterdir())
    assert nyud("extract", scene, "-o", tmp_path / "dumps") == 2
    assert "outside the scenes folders" in capsys.readouterr().err
    assert nyud("extract", scene, "-o", scene / "frames") == 2
    assert sorted(p.name for p in scene.iterdir()) == before
    # a selection that chooses none of a usable scene's frames: a warning, not an error
    (tmp_path / "no-labels").mkdir()
    capsys.readouterr()
    assert nyud("extract", scene, "-o", tmp_path / "frames", "--select",
                f"labelled:{tmp_path / 'no-labels'}") == 0
    assert "WARNING scene kitchen_0001 gave no frames: the selection" in capsys.readouterr().err


def test_non_utf8_scene_folders_are_refused_where_scenes_are_found(tmp_path, capsys):
    bad = os.fsdecode(b"bedroom_\xff0001")
    root = tmp_path / "dumps"
    make_scene(root / bad, n=1)
    assert nyud("extract", root, "-o", tmp_path / "frames") == 2
    err = capsys.readouterr().err
    assert "not valid UTF-8" in err and "bedroom_\\xff0001" in err
    frames, ann = make_inputs(tmp_path / "in", n=3)
    (frames / "bedroom_0001").rename(frames / bad)          # as an older extract left it
    assert nyud("fill", frames, "-o", tmp_path / "filled") == 2
    assert "not valid UTF-8" in capsys.readouterr().err
    assert nyud("build", "--frames", frames, "--annotations", ann, "--name", "x", "--version",
                "1.0.0", "--store", tmp_path / "store") == 2
    assert "not valid UTF-8" in capsys.readouterr().err


@pytest.mark.parametrize("command", ["extract", "labelme"])
def test_read_only_outputs_of_capture_commands_are_one_line(tmp_path, capsys, monkeypatch, command):
    import errno
    import tempfile

    ro = tmp_path / "ro"
    real_mkdir, real_mkstemp = os.mkdir, tempfile.mkstemp

    def refuse(path):
        raise OSError(errno.EROFS, os.strerror(errno.EROFS), str(path))

    monkeypatch.setattr(os, "mkdir", lambda p, *a, **k: refuse(p) if str(p).startswith(str(ro)) else real_mkdir(p, *a, **k))
    monkeypatch.setattr(tempfile, "mkstemp", lambda *a, dir=None, **k: refuse(dir) if str(dir).startswith(str(ro))
                        else real_mkstemp(*a, dir=dir, **k))
    if command == "extract":
        scene = make_scene(tmp_path / "dumps" / "kitchen_0001", n=1)
        argv = ("extract", scene, "-o", ro / "frames")
    else:
        (tmp_path / "labelme").mkdir()
        argv = ("labelme", "import", tmp_path / "labelme", "-o", ro / "annotations")
    assert nyud(*argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"nyud: {ro}") and "Read-only file system" in err[0], err
