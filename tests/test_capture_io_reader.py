"""Tolerant dump reading on the real NYU raw frame and on deliberately broken dumps."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from nyud import rawdump
from nyud.capture.reader import find_scenes, read_raw_frame, scan_scene
from nyud.capture.sync import synchronise
from nyud.errors import InputFormatError, UserError
from nyud.records import AccelSample

REAL_DEPTH = "d-1316653580.471513-1316138413.pgm"
REAL_RGB = "r-1316653580.484909-1316500621.ppm"


def make_scene(folder, n=3, *, t0=1000.0, size=(48, 64), seed=0):
    """A small valid dump: per frame an accel sample, a depth and an RGB file (30 Hz)."""
    rng = np.random.default_rng(seed)
    h, w = size
    with rawdump.RawDumpWriter(folder) as writer:
        for i in range(n):
            t = t0 + i / 30
            writer.write_accel(t - 0.004, 100 + i, AccelSample(10, -800, 50 + i))
            writer.write_depth(t, 100 + i, rng.integers(600, 1000, (h, w)).astype(np.uint16))
            writer.write_rgb(t + 0.008, 200 + i, rng.integers(0, 255, (h, w, 3)).astype(np.uint8))
    return folder


def test_real_nyu_frame(anchors, tmp_path):
    scene = tmp_path / "basement_0001a"
    scene.mkdir()
    shutil.copy(anchors / "nyu/open3d/NYU_depth.pgm", scene / REAL_DEPTH)
    shutil.copy(anchors / "nyu/open3d/NYU_color.ppm", scene / REAL_RGB)
    scan = scan_scene(scene)
    assert sorted(scan.names) == [REAL_DEPTH, REAL_RGB]
    assert scan.counts() == {"no-index": 1}  # real dumps may come without INDEX.txt
    sync = synchronise(scan.names)
    (frame,) = sync.frames
    assert frame.rgb == REAL_RGB and frame.accel is None
    raw = read_raw_frame(scene, frame.depth, frame.rgb, frame.accel)
    # reference numbers of nyu-formats.md §14 (little-endian samples)
    assert raw.raw_depth.min() == 839 and raw.raw_depth.max() == 2047
    assert int((raw.raw_depth == 2047).sum()) == 22199
    assert raw.rgb.shape == (480, 640, 3)
    assert np.allclose(raw.rgb.reshape(-1, 3).mean(0), (90.9, 90.7, 91.0), atol=0.1)


def test_clean_dump_has_no_problems(tmp_path):
    scene = make_scene(tmp_path / "office_0001")
    scan = scan_scene(scene)
    assert scan.problems == [] and len(scan.names) == 9
    assert len(scan.index) == 9


def test_every_irregularity_is_reported(tmp_path):
    scene = make_scene(tmp_path / "office_0002", n=4)
    names = sorted(p.name for p in scene.iterdir() if p.name != "INDEX.txt")
    depths = [n for n in names if n.startswith("d")]
    rgbs = [n for n in names if n.startswith("r")]
    accels = [n for n in names if n.startswith("a")]
    (scene / depths[0]).unlink()                                   # listed but absent
    data = (scene / rgbs[1]).read_bytes()
    (scene / rgbs[1]).write_bytes(data[: len(data) // 2])          # truncated
    (scene / accels[2]).write_bytes(b"")                           # zero length
    (scene / "notes.txt").write_text("hello")                      # stray file
    shutil.copy(scene / depths[1], scene / "d-2000.000000-1.pgm")  # valid but unlisted
    (scene / "d-garbage.pgm").write_bytes(b"P5 1 1 65535\n\0\0")   # bad name
    (scene / f".{depths[2]}.x1.tmp").write_bytes(b"P5")            # interrupted write
    (scene / "r-3000.000000-1.ppm").write_bytes(b"P6 oops")        # bad header
    scan = scan_scene(scene)
    assert scan.counts() == {"bad-header": 1, "bad-name": 1, "empty": 1, "extra": 1,
                             "missing": 1, "temporary": 1, "unlisted": 1, "wrong-size": 1}
    by_kind = {p.kind: p for p in scan.problems}
    assert by_kind["missing"].file == depths[0]
    assert by_kind["wrong-size"].file == rgbs[1] and "truncated" in by_kind["wrong-size"].detail
    assert by_kind["empty"].file == accels[2]
    assert by_kind["unlisted"].file == "d-2000.000000-1.pgm"
    # usable = everything on disk that is a complete dump file
    assert rgbs[1] not in scan.names and accels[2] not in scan.names
    assert "d-2000.000000-1.pgm" in scan.names
    # nothing silently lost: every file in the folder is usable, the index, or a problem
    on_disk = {p.name for p in scene.iterdir()} - {"INDEX.txt"}
    accounted = set(scan.names) | {p.file for p in scan.problems if p.kind != "unlisted"}
    assert on_disk <= accounted


def test_index_with_unfinished_last_line(tmp_path):
    scene = make_scene(tmp_path / "office_0003", n=2)
    with open(scene / "INDEX.txt", "ab") as fh:
        fh.write(b"d-99.0000")  # a crash while appending
    scan = scan_scene(scene)
    assert scan.problems == [] and len(scan.names) == 6


def test_decoding_errors_name_the_file(tmp_path):
    scene = make_scene(tmp_path / "office_0004", n=1)
    depth = next(p.name for p in scene.iterdir() if p.name.startswith("d"))
    raw = (scene / depth).read_bytes()
    big_endian = raw[:17] + np.frombuffer(raw[17:], "<u2").astype(">u2").tobytes()
    (scene / depth).write_bytes(big_endian)
    with pytest.raises(InputFormatError, match=depth):
        read_raw_frame(scene, depth, depth.replace("d-", "r-"), None)


def test_find_scenes(tmp_path):
    make_scene(tmp_path / "b_0001", n=1)
    make_scene(tmp_path / "a_0001", n=1)
    (tmp_path / "not_a_scene").mkdir()
    assert [p.name for p in find_scenes(tmp_path)] == ["a_0001", "b_0001"]
    assert find_scenes(tmp_path / "a_0001") == [tmp_path / "a_0001"]
    with pytest.raises(UserError):
        find_scenes(tmp_path / "not_a_scene")
    # the NYU V2 raw release nests scenes in per-category parts
    nested = tmp_path / "raw"
    make_scene(nested / "bedrooms_part1" / "bedroom_0001", n=1)
    make_scene(nested / "kitchens_part2" / "kitchen_0003", n=1)
    assert [p.name for p in find_scenes(nested)] == ["bedroom_0001", "kitchen_0003"]
    make_scene(nested / "bedrooms_part2" / "bedroom_0001", n=1)
    with pytest.raises(UserError, match="same name"):
        find_scenes(nested)
    with pytest.raises(UserError):
        scan_scene(tmp_path / "missing")


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.tuples(st.integers(0, 8), st.sampled_from(["truncate", "empty", "delete", "garble"])),
                max_size=6))
def test_any_damage_is_reported_never_raised(tmp_path_factory, damage):
    scene = make_scene(tmp_path_factory.mktemp("dmg") / "office_0009", n=3)
    files = sorted(p for p in scene.iterdir() if p.name != "INDEX.txt")
    for idx, how in damage:
        path = files[idx]
        if not path.exists():
            continue
        if how == "truncate":
            path.write_bytes(path.read_bytes()[: max(1, path.stat().st_size // 3)])
        elif how == "empty":
            path.write_bytes(b"")
        elif how == "delete":
            path.unlink()
        else:
            path.write_bytes(b"\x00garbage" * 3)
    scan = scan_scene(scene)
    damaged = {files[i].name for i, _ in damage}
    usable = set(scan.names)
    reported = {p.file for p in scan.problems}
    for name in (p.name for p in files):
        assert (name in usable) != (name in reported)  # exactly one of the two
        if name not in damaged:
            assert name in usable
    for f in synchronise(scan.names).frames:  # every usable frame decodes
        read_raw_frame(scene, f.depth, f.rgb, f.accel)
