"""Tests of the byte-exact NYU raw-dump formats (nyud.rawdump) on the real NYU anchor frame."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nyud.errors import InputFormatError, UserError, ValidationError
from nyud.rawdump import (
    ACCEL_DUMP_SIZE,
    RawDumpWriter,
    decode_accel_dump,
    decode_depth_pgm,
    decode_rgb_ppm,
    encode_accel_dump,
    encode_depth_pgm,
    encode_rgb_ppm,
    format_filename,
    parse_filename,
    parse_index,
    read_accel_dump,
    read_depth_pgm,
    read_rgb_ppm,
)
from nyud.records import AccelSample


@pytest.fixture(scope="module")
def nyu_depth_path(anchors):
    return anchors / "nyu" / "open3d" / "NYU_depth.pgm"


@pytest.fixture(scope="module")
def nyu_color_path(anchors):
    return anchors / "nyu" / "open3d" / "NYU_color.ppm"


# -- real anchor frames -------------------------------------------------------------------------
def test_real_depth_values(nyu_depth_path):
    raw = read_depth_pgm(nyu_depth_path)
    assert raw.shape == (480, 640) and raw.dtype == np.uint16
    # nyu-formats.md section 14 reference numbers
    assert int(raw.min()) == 839
    assert int(raw.max()) == 2047
    assert int((raw == 2047).sum()) == 22199


def test_real_depth_matches_opencv_byteswapped(nyu_depth_path):
    ours = read_depth_pgm(nyu_depth_path)
    theirs = cv2.imread(str(nyu_depth_path), cv2.IMREAD_UNCHANGED)  # PGM standard: big-endian
    assert theirs.dtype == np.uint16
    np.testing.assert_array_equal(ours, theirs.byteswap())


def test_real_depth_reencodes_byte_identically(nyu_depth_path):
    data = nyu_depth_path.read_bytes()
    assert encode_depth_pgm(decode_depth_pgm(data)) == data


def test_real_color_matches_opencv(nyu_color_path):
    ours = read_rgb_ppm(nyu_color_path)
    theirs = cv2.imread(str(nyu_color_path), cv2.IMREAD_COLOR)[:, :, ::-1]  # BGR -> RGB
    assert ours.shape == (480, 640, 3)
    np.testing.assert_array_equal(ours, theirs)
    np.testing.assert_allclose(ours.reshape(-1, 3).mean(axis=0), [90.9, 90.7, 91.0], atol=0.1)
    assert encode_rgb_ppm(ours) == nyu_color_path.read_bytes()


# -- round trips ----------------------------------------------------------------------------------
@settings(max_examples=30, deadline=None)
@given(st.integers(1, 9), st.integers(1, 9), st.integers(0, 2**32 - 1))
def test_depth_round_trip_and_opencv(h, w, seed):
    rng = np.random.default_rng(seed)
    raw = rng.integers(0, 2048, size=(h, w)).astype(np.uint16)
    data = encode_depth_pgm(raw)
    assert data.startswith(b"P5 %d %d 65535\n" % (w, h))
    np.testing.assert_array_equal(decode_depth_pgm(data), raw)
    buf = np.frombuffer(data, np.uint8)
    np.testing.assert_array_equal(cv2.imdecode(buf, cv2.IMREAD_UNCHANGED).byteswap(), raw)


def test_rgb_round_trip_and_opencv():
    rng = np.random.default_rng(1)
    rgb = rng.integers(0, 256, size=(5, 7, 3)).astype(np.uint8)
    data = encode_rgb_ppm(rgb)
    assert data[:11] == b"P6 7 5 255\n"
    np.testing.assert_array_equal(decode_rgb_ppm(data), rgb)
    np.testing.assert_array_equal(cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)[:, :, ::-1], rgb)


def test_full_size_headers():
    assert encode_depth_pgm(np.zeros((480, 640), np.uint16))[:17] == b"P5 640 480 65535\n"
    assert len(encode_depth_pgm(np.zeros((480, 640), np.uint16))) == 614417
    assert encode_rgb_ppm(np.zeros((480, 640, 3), np.uint8))[:15] == b"P6 640 480 255\n"
    assert len(encode_rgb_ppm(np.zeros((480, 640, 3), np.uint8))) == 921615


def test_accel_layout_by_hand():
    data = encode_accel_dump(AccelSample(x=1, y=-2, z=819, tilt_angle=-3, tilt_status=4))
    assert len(data) == ACCEL_DUMP_SIZE == 12
    assert data == bytes([1, 0, 0xFE, 0xFF, 0x33, 0x03, 0xFD, 0, 4, 0, 0, 0])
    assert decode_accel_dump(data) == AccelSample(1, -2, 819, -3, 4)


@given(st.integers(-32768, 32767), st.integers(-32768, 32767), st.integers(-32768, 32767),
       st.integers(-128, 127), st.sampled_from([0, 1, 4]))
def test_accel_round_trip(x, y, z, tilt, status):
    sample = AccelSample(x, y, z, tilt, status)
    assert decode_accel_dump(encode_accel_dump(sample)) == sample


# -- file names -----------------------------------------------------------------------------------
@pytest.mark.parametrize("name,kind,host,dev", [
    ("r-1294886887.778664-289581113.ppm", "r", 1294886887.778664, 289581113),
    ("d-1316653580.471513-1316138413.pgm", "d", 1316653580.471513, 1316138413),
    ("r-1339729868.166858-2965701968.ppm", "r", 1339729868.166858, 2965701968),
    ("d-12942.665769-31455701.pgm", "d", 12942.665769, 31455701),
])
def test_real_names_parse_and_reformat(name, kind, host, dev):
    parsed = parse_filename(name)
    assert (parsed.kind, parsed.host_time, parsed.device_timestamp) == (kind, host, dev)
    assert parsed.stem == name.rsplit(".", 1)[0]
    assert format_filename(kind, host, dev) == name


def test_filename_uses_printf_f():
    assert format_filename("a", 1.5, 0) == "a-1.500000-0.dump"
    assert format_filename("d", 1316653580.4715132, 7) == "d-1316653580.471513-7.pgm"


@pytest.mark.parametrize("bad", ["x-1.0-2.pgm", "d-1.0-2.ppm", "d-1.0.pgm", "INDEX.txt", "d--1.0-2.pgm",
                                 "d-1.0-99999999999.pgm"])
def test_bad_names(bad):
    with pytest.raises(InputFormatError) as err:
        parse_filename(bad)
    assert bad in str(err.value)


def test_format_rejects_bad_values():
    with pytest.raises(ValidationError):
        format_filename("q", 1.0, 1)
    with pytest.raises(ValidationError):
        format_filename("d", 1.0, 2**32)


# -- bad input ------------------------------------------------------------------------------------
@pytest.mark.parametrize("mutate,field", [
    (lambda d: b"", "size"),
    (lambda d: d[:10], "header"),
    (lambda d: d[:-1], "size"),
    (lambda d: d + b"\0", "size"),
    (lambda d: b"P2" + d[2:], "header"),
    (lambda d: d.replace(b"65535", b"255", 1), "maxval"),
])
def test_depth_decode_errors_name_path_and_field(nyu_depth_path, mutate, field):
    data = mutate(nyu_depth_path.read_bytes())
    with pytest.raises(InputFormatError) as err:
        decode_depth_pgm(data, path="scene/d-1.0-2.pgm")
    assert err.value.field == field
    assert "scene/d-1.0-2.pgm" in str(err.value)


def test_big_endian_depth_is_rejected():
    raw = np.full((2, 2), 1000, np.uint16)
    data = b"P5 2 2 65535\n" + raw.astype(">u2").tobytes()
    with pytest.raises(InputFormatError) as err:
        decode_depth_pgm(data)
    assert err.value.field == "samples"


def test_rgb_and_accel_decode_errors(tmp_path):
    with pytest.raises(InputFormatError) as err:
        decode_rgb_ppm(b"P6 2 2 255\n" + b"\0" * 11, path="x.ppm")
    assert err.value.field == "size"
    empty = tmp_path / "a-1.000000-2.dump"
    empty.write_bytes(b"")
    with pytest.raises(InputFormatError) as err:
        read_accel_dump(empty)
    assert err.value.field == "size" and str(empty) in str(err.value)
    with pytest.raises(InputFormatError):
        read_depth_pgm(tmp_path / "missing.pgm")


def test_encoders_validate():
    with pytest.raises(ValidationError):
        encode_depth_pgm(np.full((2, 2), 2048, np.uint16))
    with pytest.raises(ValidationError):
        encode_depth_pgm(np.zeros((2, 2), np.int32))
    with pytest.raises(ValidationError):
        encode_rgb_ppm(np.zeros((2, 2), np.uint8))


# -- writer ---------------------------------------------------------------------------------------
def test_writer_files_and_index(tmp_path):
    raw = np.full((3, 4), 900, np.uint16)
    rgb = np.zeros((3, 4, 3), np.uint8)
    with RawDumpWriter(tmp_path / "bedroom_0001") as w:
        p1 = w.write_depth(10.5, 100, raw)
        p2 = w.write_rgb(10.51, 101, rgb)
        p3 = w.write_accel(10.52, 101, AccelSample(0, -819, 0))
        with pytest.raises(UserError):
            w.write_depth(10.5, 100, raw)  # never overwrite
    scene = tmp_path / "bedroom_0001"
    names = parse_index((scene / "INDEX.txt").read_text())
    assert names == ["d-10.500000-100.pgm", "r-10.510000-101.ppm", "a-10.520000-101.dump"]
    assert [p.name for p in (p1, p2, p3)] == names
    assert sorted(p.name for p in scene.iterdir()) == sorted(names + ["INDEX.txt"])  # no temp files
    np.testing.assert_array_equal(read_depth_pgm(p1), raw)
    assert read_accel_dump(p3).y == -819
    # reopening appends to the index
    with RawDumpWriter(scene) as w:
        w.write_depth(11.0, 200, raw)
    assert parse_index((scene / "INDEX.txt").read_text())[-1] == "d-11.000000-200.pgm"


def test_reopening_after_crash_keeps_broken_index_line_separate(tmp_path):
    scene = tmp_path / "s"
    scene.mkdir()
    (scene / "INDEX.txt").write_bytes(b"a-1.000000-2.dump\nr-1.01")  # crash mid-append
    with RawDumpWriter(scene) as w:
        w.write_depth(1.0, 2, np.full((3, 4), 900, np.uint16))
    text = (scene / "INDEX.txt").read_text()
    assert text == "a-1.000000-2.dump\nr-1.01\nd-1.000000-2.pgm\n"
    assert parse_index(text) == ["a-1.000000-2.dump", "r-1.01", "d-1.000000-2.pgm"]
    # a complete index is left alone
    with RawDumpWriter(scene) as w:
        w.write_depth(2.0, 3, np.full((3, 4), 900, np.uint16))
    assert (scene / "INDEX.txt").read_text().endswith("d-1.000000-2.pgm\nd-2.000000-3.pgm\n")


def test_index_drops_unfinished_last_line():
    assert parse_index("a-1.0-2.dump\nd-1.0-2.p") == ["a-1.0-2.dump"]
    assert parse_index("") == []


def test_shared_atomic_writer_refuses_existing_target(tmp_path):
    """nyud.io.atomic_write_bytes(overwrite=False), which RawDumpWriter uses: the old file stays."""
    from nyud.io import atomic_write_bytes

    target = tmp_path / "sub" / "f.bin"
    atomic_write_bytes(target, b"first", overwrite=False, fsync_dir=True)
    with pytest.raises(FileExistsError) as info:
        atomic_write_bytes(target, b"second", overwrite=False)
    assert info.value.filename == str(target)
    assert target.read_bytes() == b"first"
    assert [p.name for p in target.parent.iterdir()] == ["f.bin"]  # no temporary file left
    atomic_write_bytes(target, b"third")  # the default still replaces
    assert target.read_bytes() == b"third"


def test_parse_pnm_header_is_public_and_reads_comments():
    from nyud.rawdump import parse_pnm_header

    assert parse_pnm_header(b"P5 640 480 65535\n" + b"\0" * 4, b"P5", "x.pgm") == (640, 480, 65535, 17)
    assert parse_pnm_header(b"P6\n# made by hand\n2 1\n255\n" + b"\0" * 6, b"P6", "x.ppm")[:3] == (2, 1, 255)
    with pytest.raises(InputFormatError):
        parse_pnm_header(b"P6 2 1 255\n", b"P5", "x.pgm")
