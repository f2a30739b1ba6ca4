"""nyud extract: sync + select + register + write, resumable, identical with 1 or 2 workers."""

from __future__ import annotations

import hashlib
import json
import shutil

import cv2
import numpy as np
import pytest

from nyud import rawdump
from nyud.camera import CameraParams
from nyud.capture import frames as frames_io
from nyud.capture.extract import ExtractOptions, extract
from nyud.capture.registration import register_depth_to_rgb
from nyud.capture.selection import parse_policy
from nyud.cli import main
from nyud.errors import InputFormatError
from nyud.records import AccelSample


def make_scene(folder, n=4, *, t0=1300000000.0, seed=0, blur_index=None):
    """A 640x480 dump of a textured wall ~1.8 m away with a hole, 10 Hz frames."""
    rng = np.random.default_rng(seed)
    texture = cv2.resize((rng.random((30, 40, 3)) * 255).astype(np.uint8), (640, 480),
                         interpolation=cv2.INTER_NEAREST)
    with rawdump.RawDumpWriter(folder) as writer:
        for i in range(n):
            t = t0 + i / 10
            raw = np.full((480, 640), 900, np.uint16) + rng.integers(0, 5, (480, 640)).astype(np.uint16)
            raw[200:260, 300:380] = 2047
            rgb = np.roll(texture, 7 * i, axis=1)
            if i == blur_index:
                rgb = cv2.GaussianBlur(rgb, (0, 0), 4)
            writer.write_accel(t - 0.01, i, AccelSample(0, -819, 30))
            writer.write_depth(t, 1000 + i, raw)
            writer.write_rgb(t + 0.012, 2000 + i, rgb)
    return folder


@pytest.fixture(scope="module")
def scenes(tmp_path_factory):
    root = tmp_path_factory.mktemp("scenes")
    make_scene(root / "kitchen_0001", n=3, seed=1)
    make_scene(root / "living_room_0002k", n=2, seed=2, t0=1300000100.0)
    return root


def _hashes(folder):
    return {p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*.npz"))}


def test_extract_writes_registered_frames(scenes, tmp_path):
    out = tmp_path / "frames"
    cam = CameraParams.nyu_v2()
    report = extract(scenes, out, ExtractOptions(camera=cam), use_dask=False)
    assert report["totals"]["written"] == 5 and report["totals"]["failed"] == 0
    frames = list(frames_io.read_extracted_frames(out, verify=True))
    assert [f.frame_id.split("/")[0] for f in frames] == ["kitchen_0001"] * 3 + ["living_room_0002k"] * 2
    f = frames[0]
    assert f.scene_type == "kitchen" and frames[-1].scene_type == "living_room"
    scene = scenes / "kitchen_0001"
    meta = frames_io.read_frame_meta(out, f.frame_id)
    raw = rawdump.read_depth_pgm(scene / meta["sources"]["depth"])
    rgb = rawdump.read_rgb_ppm(scene / meta["sources"]["rgb"])
    expected = register_depth_to_rgb(raw, rgb, cam)
    np.testing.assert_array_equal(f.depth, expected.depth)
    np.testing.assert_array_equal(f.rgb, expected.rgb)
    np.testing.assert_array_equal(f.raw_depth, raw)
    assert f.accel == AccelSample(0, -819, 30)
    assert f.depth_time == pytest.approx(1300000000.0)
    assert f.rgb_time - f.depth_time == pytest.approx(0.012, abs=1e-6)
    assert meta["sources"]["depth"] == f.frame_id.split("/")[1] + ".pgm"
    assert np.isnan(f.depth).any() and np.isfinite(f.depth).mean() > 0.5
    assert frames_io.read_camera(out).to_dict() == cam.to_dict()
    saved = json.loads((out / "extract-report.json").read_text())
    assert saved["totals"]["scenes"] == 2


def test_resume_skips_verified_and_redoes_damaged(scenes, tmp_path):
    out = tmp_path / "frames"
    opts = ExtractOptions(camera=CameraParams.nyu_v2())
    extract(scenes, out, opts, use_dask=False)
    before = _hashes(out)
    again = extract(scenes, out, opts, use_dask=False)
    assert again["totals"]["skipped_verified"] == 5 and again["totals"]["written"] == 0
    victim = sorted(out.rglob("*.npz"))[1]
    victim.write_bytes(victim.read_bytes()[:100])
    third = extract(scenes, out, opts, use_dask=False)
    assert third["totals"]["written"] == 1 and third["totals"]["skipped_verified"] == 4
    assert _hashes(out) == before
    # a different camera is a different input: everything is redone
    other = CameraParams.from_dict({**CameraParams.nyu_v2().to_dict(), "max_depth": 8.0})
    fourth = extract(scenes, out, ExtractOptions(camera=other), use_dask=False)
    assert fourth["totals"]["written"] == 5


def test_labelled_selection_and_stale_removal(scenes, tmp_path):
    out = tmp_path / "frames"
    extract(scenes, out, ExtractOptions(camera=CameraParams.nyu_v2()), use_dask=False)
    stems = sorted(p.stem for p in (scenes / "kitchen_0001").glob("d-*.pgm"))
    labelme = tmp_path / "labelme"
    (labelme / "kitchen_0001").mkdir(parents=True)
    (labelme / "kitchen_0001" / f"{stems[1]}.xml").write_text("<annotation/>")
    (labelme / "kitchen_0001" / "d-1.000000-1.xml").write_text("<annotation/>")
    opts = ExtractOptions(camera=CameraParams.nyu_v2(), policy=parse_policy(f"labelled:{labelme}"))
    report = extract(scenes, out, opts, use_dask=False)
    assert frames_io.list_frame_ids(out) == [f"kitchen_0001/{stems[1]}"]
    kitchen = report["scenes"][0]
    assert kitchen["labelled_not_found"] == ["d-1.000000-1"]
    assert len(kitchen["removed_stale"]) == 2 and kitchen["skipped_verified"] == 1


def test_blur_rejection_and_distinct_views(tmp_path):
    scenes = tmp_path / "scenes"
    make_scene(scenes / "office_0001", n=5, blur_index=2)
    opts = ExtractOptions(camera=CameraParams.nyu_v2(),
                          policy=parse_policy("nyu-v2:2", reject_blur=0.5))
    report = extract(scenes, tmp_path / "frames", opts, use_dask=False)
    scene = report["scenes"][0]
    blurred_stem = sorted(p.stem for p in (scenes / "office_0001").glob("d-*.pgm"))[2]
    assert [b["frame"] for b in scene["blurred"]] == [blurred_stem]
    assert scene["selected"] == 2 and report["totals"]["written"] == 2


def test_max_gap_reported(tmp_path):
    scenes = tmp_path / "scenes"
    scene = make_scene(scenes / "office_0001", n=3)
    for p in sorted(scene.glob("r-*.ppm"))[1:]:
        p.unlink()  # frames 2 and 3 now match the first RGB, 0.1 and 0.2 s away
    opts = ExtractOptions(camera=CameraParams.nyu_v2(), max_gap=0.05)
    report = extract(scenes, tmp_path / "frames", opts, use_dask=False)
    assert report["totals"]["sync_dropped_frames"] == 2 and report["totals"]["written"] == 1
    assert report["totals"]["dump_problems"] == {"missing": 2}


def test_cli_on_the_real_frame(anchors, tmp_path, capsys):
    scene = tmp_path / "scenes" / "basement_0001a"
    scene.mkdir(parents=True)
    shutil.copy(anchors / "nyu/open3d/NYU_depth.pgm", scene / "d-1316653580.471513-1316138413.pgm")
    shutil.copy(anchors / "nyu/open3d/NYU_color.ppm", scene / "r-1316653580.484909-1316500621.ppm")
    out = tmp_path / "frames"
    code = main(["--quiet", "extract", str(tmp_path / "scenes"), "-o", str(out), "--workers", "1"])
    assert code == 0
    assert "1 written" in capsys.readouterr().out
    (frame,) = frames_io.read_extracted_frames(out)
    assert frame.frame_id == "basement_0001a/d-1316653580.471513-1316138413"
    expected = register_depth_to_rgb(rawdump.read_depth_pgm(anchors / "nyu/open3d/NYU_depth.pgm"),
                                     rawdump.read_rgb_ppm(anchors / "nyu/open3d/NYU_color.ppm"))
    np.testing.assert_array_equal(frame.depth, expected.depth)
    assert frame.accel is None and frame.accel_time is None
    assert main(["extract", str(tmp_path / "nothing"), "-o", str(out)]) == 2


@pytest.mark.slow
def test_one_and_two_dask_workers_agree(scenes, tmp_path):
    opts = ExtractOptions(camera=CameraParams.nyu_v2())
    extract(scenes, tmp_path / "w1", opts, workers=1)
    extract(scenes, tmp_path / "w2", opts, workers=2)
    h1, h2 = _hashes(tmp_path / "w1"), _hashes(tmp_path / "w2")
    assert len(h1) == 5 and h1 == h2
    local = tmp_path / "local"
    extract(scenes, local, opts, use_dask=False)
    assert _hashes(local) == h1


@pytest.mark.slow
def test_external_scheduler(scenes, tmp_path):
    from dask.distributed import LocalCluster

    opts = ExtractOptions(camera=CameraParams.nyu_v2())
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                      dashboard_address=":0") as cluster:
        report = extract(scenes, tmp_path / "ext", opts, scheduler=cluster.scheduler_address)
    assert report["totals"]["written"] == 5
    local = tmp_path / "local"
    extract(scenes, local, opts, use_dask=False)
    assert _hashes(tmp_path / "ext") == _hashes(local)


def test_bad_options(scenes, tmp_path):
    from nyud.errors import UserError

    with pytest.raises(UserError, match="registration mode"):
        extract(scenes, tmp_path / "x", ExtractOptions(camera=CameraParams.nyu_v2(), mode="magic"))
    with pytest.raises(UserError, match="must be outside"):
        extract(scenes, scenes, ExtractOptions(camera=CameraParams.nyu_v2()), use_dask=False)
    with pytest.raises(UserError, match="workers"):
        extract(scenes, tmp_path / "y", ExtractOptions(camera=CameraParams.nyu_v2()), workers=0)


def test_plan_scene_every_k_seconds(tmp_path):
    from nyud.capture.extract import plan_scene
    from nyud.capture.reader import scan_scene

    scene = make_scene(tmp_path / "office_0001", n=5)  # depth every 0.1 s
    opts = ExtractOptions(camera=CameraParams.nyu_v2(), policy=parse_policy("every:0.15"))
    chosen, info = plan_scene(scan_scene(scene), opts)
    stems = sorted(p.stem for p in scene.glob("d-*.pgm"))
    assert [f.stem for f in chosen] == [stems[0], stems[2], stems[4]]
    assert info["selected"] == 3 and info["sync"]["frames"] == 5
    all_opts = ExtractOptions(camera=CameraParams.nyu_v2())
    assert len(plan_scene(scan_scene(scene), all_opts)[0]) == 5


@pytest.mark.parametrize("accel", [{"x": 0, "y": -819, "zz": 3}, [0, 1, 2], {"x": 0, "y": 1, "z": 1.5},
                                   {"x": 0, "y": 99999, "z": 0}])
def test_sidecar_with_bad_accel_is_an_input_format_error(scenes, tmp_path, accel):
    out = tmp_path / "frames"
    extract(scenes, out, ExtractOptions(camera=CameraParams.nyu_v2()), use_dask=False)
    fid = frames_io.list_frame_ids(out)[0]
    path = frames_io.frame_paths(out, fid).meta
    meta = json.loads(path.read_text())
    meta["accel"] = accel
    path.write_text(json.dumps(meta))
    with pytest.raises(InputFormatError) as err:
        frames_io.read_extracted_frame(out, fid)
    assert err.value.field == "accel" and str(path) in str(err.value)


def test_a_frame_failing_now_loses_its_earlier_output(scenes, tmp_path):
    src = tmp_path / "scenes"
    shutil.copytree(scenes, src)
    out = tmp_path / "frames"
    opts = ExtractOptions(camera=CameraParams.nyu_v2())
    extract(src, out, opts, use_dask=False)
    depth = sorted((src / "kitchen_0001").glob("d-*.pgm"))[1]
    depth.write_bytes(depth.read_bytes()[:-2] + b"\xff\xff")  # a 16-bit sample: fails to decode
    report = extract(src, out, opts, use_dask=False)
    (failed,) = report["scenes"][0]["failed"]
    paths = frames_io.frame_paths(out, failed["frame"])
    assert not paths.meta.exists() and not paths.npz.exists()
    assert failed["frame"] not in frames_io.list_frame_ids(out)
    assert len(frames_io.list_frame_ids(out)) == 4
