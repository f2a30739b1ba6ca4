"""``nyud fill`` end to end on extracted frames made from the real NYU raw frame."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest

from nyud.camera import CameraParams
from nyud.capture import frames as frames_io
from nyud.capture.registration import register_depth_to_rgb
from nyud.cli import main
from nyud.records import Frame


def _tree_hashes(folder):
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture()
def frames_dir(tmp_path, anchors):
    folder = anchors / "nyu" / "open3d"
    raw = np.frombuffer((folder / "NYU_depth.pgm").read_bytes()[17:], "<u2").reshape(480, 640)
    rgb = np.frombuffer((folder / "NYU_color.ppm").read_bytes()[15:], np.uint8).reshape(480, 640, 3)
    reg = register_depth_to_rgb(raw, rgb)
    out = tmp_path / "frames"
    frame = Frame(rgb=reg.rgb, depth=reg.depth, raw_depth=raw.copy(), frame_id="office_0001/d-1.5-7",
                  scene_id="office_0001", scene_type="office", depth_time=1.5)
    frames_io.write_extracted_frame(out, frame, meta={"registration": {"mode": "toolbox"}})
    small = Frame(rgb=reg.rgb[200:260, 300:380].copy(), depth=reg.depth[200:260, 300:380].copy(),
                  frame_id="office_0001/d-2.5-9", scene_id="office_0001", scene_type="office")
    frames_io.write_extracted_frame(out, small)
    frames_io.write_camera(out, CameraParams.nyu_v2())
    return out


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["toolbox", "default"])
@pytest.mark.parametrize("method", ["colorization", "cross-bf"])
def test_fill_command_writes_filled_frames_and_leaves_inputs_alone(frames_dir, tmp_path, method, mode, capsys):
    before = _tree_hashes(frames_dir)
    out = tmp_path / f"filled-{method}"
    args = ["--quiet", "fill", str(frames_dir), "-o", str(out), "--method", method, "--mode", mode]
    assert main(args) == 0
    assert _tree_hashes(frames_dir) == before
    filled = list(frames_io.read_extracted_frames(out, verify=True))
    assert [f.frame_id for f in filled] == ["office_0001/d-1.5-7", "office_0001/d-2.5-9"]
    for frame, original in zip(filled, frames_io.read_extracted_frames(frames_dir)):
        assert frame.filled_depth is not None and np.isfinite(frame.filled_depth).all()
        np.testing.assert_array_equal(frame.depth, original.depth)
        known = np.isfinite(original.depth)
        # filled values stay close to the measurements where there are measurements
        assert np.median(np.abs(frame.filled_depth[known] - original.depth[known])) < 0.03
        if mode == "default":  # measurements are kept as they are
            np.testing.assert_array_equal(frame.filled_depth[known], original.depth[known])
        assert 1.0 < frame.filled_depth.min() and frame.filled_depth.max() < 7.0
    meta = frames_io.read_frame_meta(out, "office_0001/d-1.5-7")
    assert meta["fill"]["method"] == method and meta["fill"]["mode"] == mode
    assert meta["registration"] == {"mode": "toolbox"}
    assert (out / "camera.json").is_file()
    report = json.loads((out / "fill-report.json").read_text())
    assert report["totals"]["filled"] == 2
    # a second run resumes: nothing to do
    assert main(args) == 0
    assert json.loads((out / "fill-report.json").read_text())["totals"]["skipped"] == 2
    assert "2 frames" in capsys.readouterr().out


def test_fill_command_user_errors(frames_dir, tmp_path, capsys):
    assert main(["--quiet", "fill", str(tmp_path / "missing"), "-o", str(tmp_path / "o")]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert main(["--quiet", "fill", str(frames_dir), "-o", str(frames_dir / "inside")]) == 2
    assert "outside" in capsys.readouterr().err
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["--quiet", "fill", str(empty), "-o", str(tmp_path / "o2")]) == 2
    assert "no extracted frames" in capsys.readouterr().err


def test_fill_command_names_the_frame_without_depth(tmp_path, capsys):
    folder = tmp_path / "frames"
    blank = Frame(rgb=np.zeros((20, 20, 3), np.uint8), depth=np.full((20, 20), np.nan, np.float32),
                  frame_id="kitchen_0002/d-3.0-1", scene_id="kitchen_0002", scene_type="kitchen")
    frames_io.write_extracted_frame(folder, blank)
    # reported per frame (issue 13): FAILED line, exit 1, and the report is still written
    assert main(["--quiet", "fill", str(folder), "-o", str(tmp_path / "o"), "--method", "cross-bf"]) == 1
    err = capsys.readouterr().err
    assert "FAILED kitchen_0002/d-3.0-1" in err and "no measured depth" in err
    assert (tmp_path / "o" / "fill-report.json").is_file()


@pytest.mark.slow
def test_fill_on_two_dask_workers_gives_identical_files(frames_dir, tmp_path):
    one, two = tmp_path / "one", tmp_path / "two"
    assert main(["--quiet", "fill", str(frames_dir), "-o", str(one), "--method", "cross-bf"]) == 0
    assert main(["--quiet", "fill", str(frames_dir), "-o", str(two), "--method", "cross-bf",
                 "--workers", "2"]) == 0
    hashes_one = {k: v for k, v in _tree_hashes(one).items() if k.endswith(".npz")}
    assert len(hashes_one) == 2 and hashes_one == {k: v for k, v in _tree_hashes(two).items() if k.endswith(".npz")}
