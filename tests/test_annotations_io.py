"""Annotation folders: write/read round trips and clear errors naming the file."""

from __future__ import annotations

import json

import numpy as np
import pytest

from nyud.annotations import vocab
from nyud.annotations.io import (
    VOCABULARY_FILE,
    frame_ids,
    read_annotation,
    read_annotations,
    read_vocabulary,
    write_annotations,
)
from nyud.errors import InputFormatError, ValidationError
from nyud.records import Annotation, RegionKey, SupportRelation, SupportType

FRAME = "kitchen_0001/d-1316653580.471513-1316138413"


def _annotation(names, frame_id=FRAME, seed=0):
    rng = np.random.default_rng(seed)
    labels = rng.integers(0, 4, size=(6, 7)).astype(np.uint16)
    instances = np.where(labels > 0, rng.integers(1, 3, size=labels.shape), 0).astype(np.uint16)
    support = (SupportRelation(RegionKey(1, 1), RegionKey(2, 1), SupportType.FROM_BELOW),
               SupportRelation(RegionKey(3, 2), None, SupportType.FROM_BEHIND))
    return Annotation(labels, instances, names, support, frame_id=frame_id)


def test_round_trip_keeps_arrays_support_and_vocabulary(tmp_path):
    names = vocab.names
    a = _annotation(names)
    b = _annotation(names, "bedroom_0002/d-1.0-2", seed=1)
    paths = write_annotations(tmp_path, {a.frame_id: a, b.frame_id: b}, names)
    assert paths[0] == tmp_path / "kitchen_0001" / "d-1316653580.471513-1316138413.npz"
    assert read_vocabulary(tmp_path) == names
    assert frame_ids(tmp_path) == sorted([a.frame_id, b.frame_id])
    back = read_annotations(tmp_path)
    for original in (a, b):
        got = back[original.frame_id]
        np.testing.assert_array_equal(got.labels, original.labels)
        np.testing.assert_array_equal(got.instances, original.instances)
        assert got.labels.dtype == np.uint16 and got.instances.dtype == np.uint16
        assert got.support == original.support
        assert got.names == names and got.frame_id == original.frame_id
    assert not list(tmp_path.rglob("*.tmp"))


def test_vocabulary_mismatch_and_bad_frame_ids_are_refused(tmp_path):
    names = ("wall", "floor", "cup")
    a = _annotation(names)
    with pytest.raises(ValidationError, match="another vocabulary"):
        write_annotations(tmp_path, {FRAME: a}, ("wall", "floor", "cup", "x"))
    with pytest.raises(ValidationError, match="frame id"):
        write_annotations(tmp_path, {"no-scene": a}, names)
    with pytest.raises(ValidationError, match="another frame id"):
        write_annotations(tmp_path, {"s_1/d-2": a}, names)
    assert not tmp_path.joinpath(VOCABULARY_FILE).exists()  # nothing written on refusal
    write_annotations(tmp_path, {FRAME: a}, names)
    b = _annotation(("floor", "wall", "cup"), "s_1/d-2")
    with pytest.raises(ValidationError, match="another vocabulary"):
        write_annotations(tmp_path, {"s_1/d-2": b}, b.names)
    # appending names keeps the stored labels valid, so it is allowed
    c = _annotation(names + ("extra",), "s_1/d-3")
    write_annotations(tmp_path, {"s_1/d-3": c}, c.names)
    assert read_vocabulary(tmp_path) == c.names


def test_errors_name_the_file(tmp_path):
    names = ("wall", "floor", "cup")
    write_annotations(tmp_path, {FRAME: _annotation(names)}, names)
    path = tmp_path / (FRAME + ".npz")
    path.write_bytes(b"")
    with pytest.raises(InputFormatError, match="empty annotation file") as info:
        read_annotations(tmp_path)
    assert str(path) in str(info.value)
    path.write_bytes(b"garbage that is not a zip")
    with pytest.raises(InputFormatError, match="not a readable") as info:
        read_annotation(tmp_path, FRAME)
    assert str(path) in str(info.value)
    with pytest.raises(InputFormatError, match="no annotation for this frame"):
        read_annotation(tmp_path, "other_0001/d-1")
    # labels beyond the vocabulary
    np.savez(path, labels=np.full((2, 2), 9, np.uint16), instances=np.ones((2, 2), np.uint16),
             support=np.zeros((0, 5), np.int32), frame_id=np.array(FRAME))
    with pytest.raises(InputFormatError, match="beyond the vocabulary") as info:
        read_annotations(tmp_path)
    assert str(path) in str(info.value)
    (tmp_path / VOCABULARY_FILE).write_text(json.dumps({"schema": "other"}))
    with pytest.raises(InputFormatError, match="schema"):
        read_annotations(tmp_path)
    with pytest.raises(InputFormatError, match="no vocabulary.json"):
        read_annotations(tmp_path / "kitchen_0001")
