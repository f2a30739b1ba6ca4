"""Support relations: NYU support_labels.mat form both ways, validation, drawing, CLI."""

from __future__ import annotations

import h5py
import numpy as np
import pytest
import scipy.io
from hypothesis import given, settings
from hypothesis import strategies as st

from nyud.annotations import vocab
from nyud.annotations.drawing import render_support
from nyud.annotations.io import read_annotations, write_annotations
from nyud.annotations.support import (
    find_cycles,
    from_nyu_rows,
    nyu_regions,
    read_support_mat,
    to_nyu_rows,
    validate_support,
    write_support_mat,
)
from nyud.cli import main
from nyud.errors import InputFormatError, ValidationError
from nyud.records import Annotation, RegionKey, SupportRelation, SupportType

NAMES = vocab.names
FLOOR, TABLE, WALL, CUP, PICTURE = (vocab.names_to_ids[n] for n in
                                    ("floor", "table", "wall", "cup", "picture"))
BELOW, BEHIND = SupportType.FROM_BELOW, SupportType.FROM_BEHIND


def _room(frame_id="kitchen_0001/d-1.5-2") -> Annotation:
    """480 x 640 hand-made room: floor, wall, table, cup 1, a 9-pixel cup 2, a picture above the crop."""
    labels = np.zeros((480, 640), np.uint16)
    instances = np.zeros((480, 640), np.uint16)

    def put(rows, cols, label, inst):
        labels[rows, cols], instances[rows, cols] = label, inst

    put(slice(44, 180), slice(0, 640), WALL, 1)
    put(slice(400, 480), slice(0, 640), FLOOR, 1)
    put(slice(200, 400), slice(100, 300), TABLE, 1)
    put(slice(180, 200), slice(150, 170), CUP, 1)
    put(slice(300, 303), slice(400, 403), CUP, 2)  # 9 px: dropped by the 10-pixel rule
    put(slice(0, 40), slice(300, 340), PICTURE, 1)  # above row 44: cropped away
    support = (
        SupportRelation((CUP, 1), (TABLE, 1), BELOW),
        SupportRelation((TABLE, 1), None, BELOW),  # hidden floor
        SupportRelation((TABLE, 1), (WALL, 1), BEHIND),
        SupportRelation((CUP, 2), (TABLE, 1), BELOW),
        SupportRelation((PICTURE, 1), (WALL, 1), BEHIND),
    )
    return Annotation(labels, instances, NAMES, support, frame_id=frame_id)


def test_nyu_numbering_hand_computed():
    room = _room()
    regions, keys = nyu_regions(room.labels, room.instances)
    assert regions.shape == (427, 561)
    # sorted by label then instance: floor 11, table 19, wall 21, cup 35 (instance 1 only)
    assert keys == [(FLOOR, 1), (TABLE, 1), (WALL, 1), (CUP, 1)]
    rows, dropped = to_nyu_rows(room)
    np.testing.assert_array_equal(rows, [[4, 2, 1], [2, -1, 1], [2, 3, 2], [1, 0, 0]])
    assert rows.dtype == np.float64
    assert dropped == [room.support[3], room.support[4]]
    back = from_nyu_rows(rows, room.labels, room.instances, names=NAMES)
    assert back == room.support[:3]
    # without the crop the picture survives (the 9-pixel cup still does not)
    rows, dropped = to_nyu_rows(room, crop=False)
    assert dropped == [room.support[3]] and len(rows) == 5


@st.composite
def rooms(draw):
    """Random 480 x 640 label maps of rectangles and random relations between surviving regions."""
    labels = np.zeros((480, 640), np.uint16)
    instances = np.zeros((480, 640), np.uint16)
    classes = [FLOOR, TABLE, WALL, CUP, PICTURE]
    for _ in range(draw(st.integers(1, 7))):
        label = draw(st.sampled_from(classes))
        inst = draw(st.integers(1, 3))
        y, x = draw(st.integers(0, 470)), draw(st.integers(0, 630))
        h, w = draw(st.integers(1, 120)), draw(st.integers(1, 120))
        labels[y:y + h, x:x + w], instances[y:y + h, x:x + w] = label, inst
    _, keys = nyu_regions(labels, instances)
    candidates = [k for k in keys if k.label != FLOOR]
    relations = []
    if candidates:
        for _ in range(draw(st.integers(0, 6))):
            a = draw(st.sampled_from(candidates))
            b = draw(st.sampled_from([None] + [k for k in keys if k != a]))
            rel = SupportRelation(a, b, draw(st.sampled_from([BELOW, BEHIND])))
            if rel not in relations:
                relations.append(rel)
    return Annotation(labels, instances, NAMES, tuple(relations), frame_id="s_1/d-1")


@settings(max_examples=25, deadline=None)
@given(rooms())
def test_round_trip_ours_nyu_ours_and_nyu_ours_nyu(room):
    rows, dropped = to_nyu_rows(room)
    assert dropped == []  # relations only between regions that survive
    back = from_nyu_rows(rows, room.labels, room.instances, names=NAMES)
    assert back == room.support
    again, _ = to_nyu_rows(Annotation(room.labels, room.instances, NAMES, back))
    np.testing.assert_array_equal(again, rows)
    # every row refers to a region of the cropped numbering, floor rows exactly for floor
    regions, keys = nyu_regions(room.labels, room.instances)
    assert set(rows[:, 0].astype(int)) <= set(range(1, len(keys) + 1))
    floor_rows = rows[(rows[:, 1] == 0) & (rows[:, 2] == 0)]
    assert sorted(floor_rows[:, 0].astype(int)) == [k + 1 for k, key in enumerate(keys) if key.label == FLOOR]


def test_from_nyu_rows_rejects_bad_rows_naming_frame_and_row():
    room = _room()
    cases = [([[9, 1, 1]], "supported region id outside 1..4"),
             ([[4, 7, 1]], "supporting region id outside"),
             ([[4, 2, 3]], "support type must be 1 or 2"),
             ([[4, 4, 1]], "cannot support itself"),
             ([[2, 0, 0]], "floor row for a region that is not floor"),
             ([[1.5, 2, 1]], "integers")]
    for rows, text in cases:
        with pytest.raises(InputFormatError, match=text) as info:
            from_nyu_rows(np.array(rows, float), room.labels, room.instances, frame="f/1", names=NAMES)
        assert "frame f/1" in str(info.value)
    with pytest.raises(InputFormatError, match="N x 3"):
        from_nyu_rows(np.ones((2, 4)), room.labels, room.instances)
    with pytest.raises(ValidationError, match="480x640"):
        to_nyu_rows(Annotation(np.zeros((10, 10), np.uint16), np.zeros((10, 10), np.uint16), NAMES))
    assert from_nyu_rows(np.zeros((0, 3)), room.labels, room.instances) == ()


def test_validation_reports_every_problem_with_region():
    room = _room()
    ok = Annotation(room.labels, room.instances, NAMES, room.support[:4])
    assert validate_support(ok) == []
    bad = Annotation(room.labels, room.instances, NAMES, (
        SupportRelation((CUP, 1), (TABLE, 1), BELOW),
        SupportRelation((CUP, 7), (TABLE, 1), BELOW),      # 0: missing supported region
        SupportRelation((CUP, 1), (CUP, 9), BELOW),        # 2: missing supporter
        SupportRelation((FLOOR, 1), (WALL, 1), BEHIND),    # 3: supported floor
        SupportRelation((TABLE, 1), (CUP, 1), BELOW),      # 4: cycle cup -> table -> cup
        SupportRelation((CUP, 1), (TABLE, 1), BELOW),      # 5: duplicate of 0
    ))
    issues = validate_support(bad)
    text = [str(i) for i in issues]
    assert any("relation 1" in t and "supported region cup 7" in t and "not in the instance map" in t for t in text)
    assert any("relation 2" in t and "supporter region cup 9" in t for t in text)
    assert any("relation 3" in t and "floor regions need no support" in t for t in text)
    assert any("support cycle" in t and "table 1" in t and "cup 1" in t for t in text)
    assert any("relation 5" in t and "duplicate of relation 0" in t for t in text)
    assert len(issues) == 5
    with pytest.raises(ValidationError, match="cannot support itself"):
        SupportRelation((CUP, 1), (CUP, 1), BELOW)


def test_find_cycles_hand_cases():
    a, b, c, d = (RegionKey(1, k) for k in range(1, 5))
    assert find_cycles({a: [(b, 0)], b: [(c, 1)]}) == []
    [cycle] = find_cycles({a: [(b, 0)], b: [(c, 1)], c: [(a, 2)], d: [(a, 3)]})
    assert {k for _, k in cycle} == {0, 1, 2} and {n for n, _ in cycle} == {a, b, c}
    assert len(find_cycles({a: [(b, 0)], b: [(a, 1)], c: [(d, 2)], d: [(c, 3)]})) == 2


def test_support_mat_round_trip_in_the_eccv12_layout(tmp_path):
    rows = [np.array([[4, 2, 1], [1, 0, 0]], float), np.zeros((0, 3)), np.array([[1, -1, 2]], float)]
    path = tmp_path / "support_labels.mat"
    write_support_mat(path, rows)
    raw = scipy.io.loadmat(path)["supportLabels"]  # what MATLAB's load() gives the ECCV12 code
    assert raw.shape == (3, 1) and raw.dtype == object
    assert raw[0, 0].dtype == np.float64 and raw[0, 0].shape == (2, 3)
    back = read_support_mat(path)
    assert len(back) == 3
    for got, want in zip(back, rows):
        np.testing.assert_array_equal(got, want)


def test_support_mat_v73_hdf5_is_read(tmp_path):
    # MATLAB -v7.3 stores the cell as object references to 3 x N datasets
    path = tmp_path / "support73.mat"
    with h5py.File(path, "w") as f:
        refs = f.create_group("#refs#")
        a = refs.create_dataset("a", data=np.array([[4, 2, 1], [1, 0, 0]], float).T)
        e = refs.create_dataset("b", data=np.array([0, 0], np.uint64))
        cell = f.create_dataset("supportLabels", (1, 2), dtype=h5py.ref_dtype)
        cell[0, 0], cell[0, 1] = a.ref, e.ref
    back = read_support_mat(path)
    np.testing.assert_array_equal(back[0], [[4, 2, 1], [1, 0, 0]])
    assert back[1].shape == (0, 3)
    marked = tmp_path / "marked73.mat"
    with h5py.File(marked, "w") as f:
        e = f.create_group("#refs#").create_dataset("e", data=np.array([0, 3], np.uint64))
        e.attrs["MATLAB_empty"] = np.uint8(1)
        cell = f.create_dataset("supportLabels", (1, 1), dtype=h5py.ref_dtype)
        cell[0, 0] = e.ref
    assert read_support_mat(marked)[0].shape == (0, 3)
    bad = tmp_path / "bad.mat"
    bad.write_bytes(b"not a mat file at all")
    with pytest.raises(InputFormatError, match="bad.mat"):
        read_support_mat(bad)


@pytest.mark.parametrize("entry", [
    np.array([[4, 2, 1], [1, 0, 0]], float),        # N x 3 written untransposed: (2, 3)
    np.array([4.0, 2.0, 1.0]),                       # 1-D data, not an empty marker
    np.ones((2, 2, 3)),
])
def test_support_mat_v73_wrong_shape_is_refused_not_dropped(tmp_path, entry):
    path = tmp_path / "support73.mat"
    with h5py.File(path, "w") as f:
        refs = f.create_group("#refs#")
        good = refs.create_dataset("a", data=np.array([[4, 2, 1]], float).T)
        wrong = refs.create_dataset("b", data=entry)
        cell = f.create_dataset("supportLabels", (1, 2), dtype=h5py.ref_dtype)
        cell[0, 0], cell[0, 1] = good.ref, wrong.ref
    with pytest.raises(InputFormatError) as info:
        read_support_mat(path)
    assert info.value.field == "supportLabels{2}" and "support73.mat" in str(info.value)
    assert info.value.got == entry.shape


def test_render_support_draws_styles_per_type():
    room = _room()
    image = np.full((480, 640, 3), 200, np.uint8)
    import cv2

    png = render_support(room, image)
    drawn = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)[..., ::-1]
    assert drawn.shape[1] == 640 and drawn.shape[0] >= 480
    plain = cv2.imdecode(np.frombuffer(render_support(
        Annotation(room.labels, room.instances, NAMES, ()), image), np.uint8), cv2.IMREAD_COLOR)[..., ::-1]
    changed = np.any(drawn != plain, axis=2)
    green = (np.abs(drawn.astype(int) - [0x2C, 0xA0, 0x2C]).sum(axis=2) < 60) & changed
    orange = (np.abs(drawn.astype(int) - [0xFF, 0x7F, 0x0E]).sum(axis=2) < 60) & changed
    assert green[:480].sum() > 50 and orange[:480].sum() > 50  # arrows of both types
    with pytest.raises(ValueError, match="annotation"):
        render_support(room, np.zeros((10, 10, 3), np.uint8))


def test_cli_export_import_validate_show(tmp_path, capsys):
    room = _room()
    good = Annotation(room.labels, room.instances, NAMES, room.support[:3], frame_id=room.frame_id)
    other = Annotation(room.labels, room.instances, NAMES,
                       (SupportRelation((CUP, 1), (TABLE, 1), BEHIND),), frame_id="kitchen_0001/d-3-4")
    ann = tmp_path / "ann"
    write_annotations(ann, {good.frame_id: good, other.frame_id: other}, NAMES)
    mat = tmp_path / "support_labels.mat"
    assert main(["--quiet", "support", "export", str(ann), "-o", str(mat)]) == 0
    rows = read_support_mat(mat)
    np.testing.assert_array_equal(rows[0], [[4, 2, 1], [2, -1, 1], [2, 3, 2], [1, 0, 0]])
    # import into a copy of the folder with the relations stripped: identical relations back
    bare = tmp_path / "bare"
    write_annotations(bare, {k: Annotation(a.labels, a.instances, NAMES, (), frame_id=k)
                             for k, a in read_annotations(ann).items()}, NAMES)
    out = tmp_path / "out"
    assert main(["--quiet", "support", "import", str(mat), "--annotations", str(bare), "-o", str(out)]) == 0
    got = read_annotations(out)
    assert got[good.frame_id].support == good.support and got[other.frame_id].support == other.support
    assert all(not a.support for a in read_annotations(bare).values())  # input untouched
    assert main(["--quiet", "support", "import", str(mat), "--annotations", str(bare), "-o", str(bare)]) == 2
    assert main(["--quiet", "support", "validate", str(out)]) == 0
    # a broken folder: exit 2, every problem printed with frame and region
    broken = tmp_path / "broken"
    write_annotations(broken, {room.frame_id: room}, NAMES)
    assert main(["--quiet", "support", "validate", str(broken)]) == 0  # picture/cup 2 exist uncropped
    cyc = Annotation(room.labels, room.instances, NAMES, (SupportRelation((CUP, 1), (TABLE, 1), BELOW),
                     SupportRelation((TABLE, 1), (CUP, 1), BELOW)), frame_id=room.frame_id)
    write_annotations(broken, {room.frame_id: cyc}, NAMES)
    capsys.readouterr()
    assert main(["--quiet", "support", "validate", str(broken)]) == 2
    captured = capsys.readouterr()
    assert f"frame {room.frame_id}" in captured.out and "support cycle" in captured.out
    png = tmp_path / "show.png"
    npz = ann / "kitchen_0001" / "d-1.5-2.npz"
    assert main(["--quiet", "support", "show", str(npz), "-o", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert main(["--quiet", "support", "show", str(tmp_path / "nope.npz"), "-o", str(png)]) == 2
    frames = tmp_path / "frames.txt"
    frames.write_text("kitchen_0001/d-3-4\n")
    assert main(["--quiet", "support", "export", str(ann), "-o", str(mat), "--frames", str(frames)]) == 0
    assert len(read_support_mat(mat)) == 1
    frames.write_text("missing/frame\n")
    assert main(["--quiet", "support", "export", str(ann), "-o", str(mat), "--frames", str(frames)]) == 2
