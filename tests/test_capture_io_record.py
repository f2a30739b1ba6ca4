"""nyud record: sources, limits, disk check, and a dump that survives kill -9."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from nyud import rawdump
from nyud.capture import recorder
from nyud.capture.reader import read_raw_frame, scan_scene
from nyud.capture.sources import KinectSource, ReplaySource, SyntheticSource, open_source
from nyud.capture.sync import synchronise
from nyud.cli import main
from nyud.errors import DependencyError, UserError
from nyud.records import AccelSample


def make_dump(folder, n, *, size=(480, 640), rate=10.0):
    rng = np.random.default_rng(3)
    h, w = size
    with rawdump.RawDumpWriter(folder) as wr:
        for i in range(n):
            t = 1000.0 + i / rate
            wr.write_accel(t, i, AccelSample(i, -819, 3))
            wr.write_depth(t + 0.001, i, rng.integers(500, 1100, (h, w)).astype(np.uint16))
            wr.write_rgb(t + 0.002, i, rng.integers(0, 255, (h, w, 3)).astype(np.uint8))
    return folder


def test_replay_round_trip_is_byte_identical(tmp_path):
    src = make_dump(tmp_path / "src", 4, size=(24, 32))
    rep = recorder.record(ReplaySource(src), tmp_path / "copy", check_space=False)
    assert (rep.depth, rep.rgb, rep.accel, rep.frames) == (4, 4, 4, 4)
    assert rep.stopped == "source ended"
    assert (tmp_path / "copy" / "INDEX.txt").read_bytes() == (src / "INDEX.txt").read_bytes()
    for name in rawdump.parse_index((src / "INDEX.txt").read_text()):
        assert (tmp_path / "copy" / name).read_bytes() == (src / name).read_bytes()


def test_limits_and_restamp(tmp_path):
    src = make_dump(tmp_path / "src", 6, size=(24, 32))
    rep = recorder.record(ReplaySource(src, restamp=True), tmp_path / "a", max_frames=2,
                          check_space=False)
    assert rep.stopped == "max-frames" and rep.depth == 2 and rep.rgb == 2
    first = rawdump.parse_filename(rawdump.parse_index((tmp_path / "a" / "INDEX.txt").read_text())[0])
    assert abs(first.host_time - time.time()) < 60
    # paced replay of a 10 Hz capture for 0.25 s of capture time: frames at 0, 0.1, 0.2 s
    t0 = time.monotonic()
    rep = recorder.record(ReplaySource(src, speed=1.0), tmp_path / "b", duration=0.25,
                          check_space=False)
    assert rep.stopped == "duration" and (rep.depth, rep.rgb, rep.accel) == (3, 3, 3)
    assert time.monotonic() - t0 >= 0.2  # paced: the 0.2 s span took real time
    with pytest.raises(UserError, match="not empty"):
        recorder.record(ReplaySource(src), tmp_path / "a", check_space=False)
    with pytest.raises(UserError):
        recorder.record(ReplaySource(src), tmp_path / "c", max_frames=0)


def test_disk_space_check(tmp_path):
    assert recorder.estimate_bytes(None, 10) == 10 * recorder.BYTES_PER_FRAME + recorder.MARGIN_BYTES
    assert recorder.estimate_bytes(1.0, 1000) == 31 * recorder.BYTES_PER_FRAME + recorder.MARGIN_BYTES
    assert recorder.estimate_bytes(None, None) == recorder.OPEN_ENDED_BYTES
    with pytest.raises(UserError, match="free disk space"):
        recorder.check_disk_space(tmp_path / "new" / "scene", 1 << 62)
    assert recorder.check_disk_space(tmp_path / "new", 1) > 0


def test_kinect_missing_is_a_clear_dependency_error(tmp_path, capsys):
    try:
        import freenect  # noqa: F401
        pytest.skip("freenect bindings are installed here")
    except ImportError:
        pass
    with pytest.raises(DependencyError, match="pip install 'nyud\\[kinect\\]'"):
        KinectSource().open()
    assert main(["record", "--source", "kinect", "-o", str(tmp_path / "k")]) == 2
    assert "libfreenect" in capsys.readouterr().err
    assert not (tmp_path / "k").exists()


@pytest.mark.slow
def test_generated_synthetic_source(tmp_path):
    rep = recorder.record(open_source("synthetic", duration=0.3), tmp_path / "syn",
                          check_space=False)
    assert rep.stopped in ("source ended", "duration") and rep.depth >= 5 and rep.accel > rep.depth
    scan = scan_scene(tmp_path / "syn")
    assert scan.problems == []
    assert len(synchronise(scan.names).frames) == rep.depth


def test_open_source(tmp_path):
    make_dump(tmp_path / "synth" / "scenes" / "bedroom_0001", 1, size=(8, 8))
    assert isinstance(open_source(f"synthetic:{tmp_path / 'synth'}"), SyntheticSource)
    assert isinstance(open_source(f"replay:{tmp_path / 'synth/scenes'}"), ReplaySource)
    assert isinstance(open_source("kinect"), KinectSource)
    assert isinstance(open_source("synthetic"), SyntheticSource)
    for bad in ("synthetic:/nonexistent", "replay:/nonexistent", "webcam"):
        with pytest.raises(UserError):
            open_source(bad)


@pytest.mark.slow
def test_kill_minus_nine_leaves_a_valid_dump(tmp_path):
    src = make_dump(tmp_path / "src", 40, rate=20.0)  # 2 s of 640x480 frames at 20 Hz
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "nyud", "--quiet", "record", "--source", f"replay:{src}",
           "--speed", "1", "-o", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.time() + 30
    while time.time() < deadline:  # wait until a few frames are on disk, then kill mid-run
        index = out / "INDEX.txt"
        if index.exists() and index.read_text().count("\n") >= 12:
            break
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=10)
    assert proc.returncode == -signal.SIGKILL
    scan = scan_scene(out)
    assert set(scan.counts()) <= {"temporary", "unlisted"}
    listed = rawdump.parse_index((out / "INDEX.txt").read_text())
    assert 12 <= len(listed) < 120
    sync = synchronise(scan.names)
    assert len(sync.frames) >= 4
    for f in sync.frames:  # every frame up to the last complete one decodes
        raw = read_raw_frame(out, f.depth, f.rgb, f.accel)
        assert raw.raw_depth.shape == (480, 640)
        assert (Path(out) / f.depth).read_bytes() == (src / f.depth).read_bytes()


def test_cli_record_replay(tmp_path, capsys):
    src = make_dump(tmp_path / "src", 3, size=(16, 16))
    assert main(["--quiet", "record", "--source", f"replay:{src}", "--max-frames", "2",
                 "-o", str(tmp_path / "out")]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["frames"] == 2 and report["stopped"] == "max-frames"


def test_full_disk_stops_cleanly_and_keeps_what_was_written(tmp_path, monkeypatch):
    import errno

    src = make_dump(tmp_path / "src", 5, size=(24, 32))
    real_write = rawdump.RawDumpWriter._write
    calls = {"n": 0}

    def filling_disk(self, kind, host_time, device_timestamp, payload):
        calls["n"] += 1
        if calls["n"] > 7:  # the 8th file does not fit
            raise OSError(errno.ENOSPC, "No space left on device")
        return real_write(self, kind, host_time, device_timestamp, payload)

    monkeypatch.setattr(rawdump.RawDumpWriter, "_write", filling_disk)
    rep = recorder.record(ReplaySource(src), tmp_path / "full", check_space=False)
    assert rep.stopped == "disk full" and rep.depth + rep.rgb + rep.accel == 7
    scan = scan_scene(tmp_path / "full")
    assert scan.problems == [] and len(scan.names) == 7
    assert len(synchronise(scan.names).frames) == 2


class _FakeFreenect:
    """Stands in for libfreenect's Python module: three depth/video events, then Kill."""

    class Kill(Exception):
        pass

    def __init__(self, devices=1):
        self.devices = devices

    def init(self):
        return object()

    def num_devices(self, ctx):
        return self.devices

    def shutdown(self, ctx):
        pass

    def update_tilt_state(self, dev):
        pass

    def get_tilt_state(self, dev):
        class State:
            accelerometer_x, accelerometer_y, accelerometer_z = 1, -819, 2
            tilt_angle, tilt_status = 4, 0
        return State()

    def runloop(self, depth, video, body, dev):
        for i in range(3):
            body(dev, None)  # before the first frame: no accelerometer dump (as record.c)
            depth(dev, np.full((480, 640), 800 + i, np.uint16), 1000 + i)
            video(dev, np.full((480, 640, 3), i, np.uint8), 2000 + i)
            body(dev, None)
        raise self.Kill


def test_kinect_source_with_fake_bindings(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "freenect", _FakeFreenect())
    rep = recorder.record(KinectSource(), tmp_path / "live", check_space=False)
    # a tilt-state dump after every loop iteration once a frame has arrived: 1 + 2 + 2
    assert (rep.depth, rep.rgb, rep.accel) == (3, 3, 5) and rep.stopped == "source ended"
    scan = scan_scene(tmp_path / "live")
    assert scan.problems == []
    frames = synchronise(scan.names).frames
    assert len(frames) == 3
    raw = read_raw_frame(tmp_path / "live", frames[2].depth, frames[2].rgb, frames[2].accel)
    assert int(raw.raw_depth[0, 0]) == 802 and raw.accel == AccelSample(1, -819, 2, 4, 0)
    monkeypatch.setitem(sys.modules, "freenect", _FakeFreenect(devices=0))
    with pytest.raises(DependencyError, match="no Kinect found"):
        KinectSource().open()


def test_record_onto_an_existing_file_is_a_user_error(tmp_path):
    target = tmp_path / "not_a_folder"
    target.write_text("x")
    with pytest.raises(UserError) as err:
        recorder.record(SyntheticSource(), target, max_frames=1, check_space=False)
    assert str(target) in str(err.value)
