"""Import of synthetic-capture-like LabelMe XML + support JSON (docs/synthetic-capture.md layout)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from nyud.annotations import vocab
from nyud.annotations.importer import import_labelme, import_labelme_folder
from nyud.annotations.io import read_annotations
from nyud.annotations.labelme import labelme_xml
from nyud.annotations.support import to_nyu_rows, validate_support
from nyud.cli import main
from nyud.records import RegionKey, SupportType

FLOOR, WALL, TABLE, CUP, BOOK, NIGHT = (vocab.names_to_ids[n] for n in
                                        ("floor", "wall", "table", "cup", "book", "night stand"))


def _rect(x0, y0, x1, y1):
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], float)


def _frame(root, scene, stem, objects, relations, size=(480, 640)):
    (root / "labelme" / scene).mkdir(parents=True, exist_ok=True)
    (root / "labelme" / scene / f"{stem}.xml").write_bytes(
        labelme_xml(objects, *size, filename=f"{stem}.jpg", folder=scene))
    if relations is not None:
        (root / "support" / scene).mkdir(parents=True, exist_ok=True)
        (root / "support" / scene / f"{stem}.json").write_text(
            json.dumps({"frame_id": f"{scene}/{stem}", "relations": relations}))


@pytest.fixture
def synth_like(tmp_path):
    objects = [("wall1", _rect(0, 0, 639, 250)), ("floor1", _rect(0, 380, 639, 479)),
               ("table1", _rect(100, 250, 400, 420)),
               ("cup2", _rect(150, 200, 170, 249)),
               ("cup1", _rect(305, 225, 315, 249)), ("book1", _rect(290, 240, 340, 249)),
               # an occluded cup seen in two pieces: two polygons, one instance
               ("cup3", _rect(500, 300, 505, 318)), ("cup3", _rect(515, 300, 520, 318)),
               ("night stand1", _rect(480, 320, 600, 430))]
    relations = [{"supported": "cup2", "supporter": "table1", "type": 1},
                 {"supported": "book1", "supporter": "table1", "type": 1},
                 {"supported": "cup1", "supporter": "book1", "type": 1},
                 {"supported": "table1", "supporter": "floor1", "type": 1},
                 {"supported": "night stand1", "supporter": None, "type": 1},
                 {"supported": "cup3", "supporter": "night stand1", "type": 1},
                 {"supported": "wall1", "supporter": "floor1", "type": 1}]
    _frame(tmp_path, "bedroom_0001", "d-1.0-1", objects, relations)
    bad_relations = [{"supported": "table1", "supporter": "sofa1", "type": 1},   # no sofa
                     {"supported": "table1", "supporter": "table1", "type": 1},  # self
                     {"supported": "table1", "supporter": None, "type": 3},      # type
                     {"supported": "floor1", "supporter": "table1", "type": 1},  # floor
                     {"supported": "table1", "supporter": "floor1", "type": 2}]  # fine
    _frame(tmp_path, "bedroom_0001", "d-2.0-2", objects[:3], bad_relations)
    _frame(tmp_path, "kitchen_0002", "d-3.0-3", objects[:3], None)
    (tmp_path / "support" / "kitchen_0002").mkdir(parents=True)
    (tmp_path / "support" / "kitchen_0002" / "d-9.0-9.json").write_text('{"relations": []}')
    return tmp_path


def test_relations_are_keyed_by_label_and_instance(synth_like):
    anns, report = import_labelme(synth_like / "labelme", support_dir=synth_like / "support")
    a = anns["bedroom_0001/d-1.0-1"]
    assert sorted(a.region_keys()) == sorted([(WALL, 1), (FLOOR, 1), (TABLE, 1), (CUP, 1), (CUP, 2),
                                              (BOOK, 1), (CUP, 3), (NIGHT, 1)])
    # the two cup3 pieces are one region
    assert ((a.labels == CUP) & (a.instances == 3)).sum() == 2 * 6 * 19
    rel = {(r.supported, r.supporter): r.type for r in a.support}
    assert rel[(RegionKey(CUP, 2), RegionKey(TABLE, 1))] == SupportType.FROM_BELOW
    assert rel[(RegionKey(CUP, 1), RegionKey(BOOK, 1))] == SupportType.FROM_BELOW
    assert (RegionKey(NIGHT, 1), None) in rel
    assert len(a.support) == 7 and validate_support(a) == []
    rows, dropped = to_nyu_rows(a)
    assert not dropped and len(rows) == 8  # 7 relations + the floor row
    problems = [p for p in report.problems if "d-1.0-1" in p.path]
    assert problems == []


def test_bad_relations_are_reported_and_dropped(synth_like):
    anns, report = import_labelme(synth_like / "labelme", support_dir=synth_like / "support")
    b = anns["bedroom_0001/d-2.0-2"]
    assert [(r.supported, r.supporter, r.type) for r in b.support] == [
        (RegionKey(TABLE, 1), RegionKey(FLOOR, 1), SupportType.FROM_BEHIND)]
    path = str(synth_like / "support" / "bedroom_0001" / "d-2.0-2.json")
    msgs = [(p.object, p.message) for p in report.problems if p.path == path]
    assert ("relation 0", "names no object of the annotation: 'sofa1'") in msgs
    assert any(o == "relation 1" and "cannot support itself" in m for o, m in msgs)
    assert any(o == "relation 2" and "type must be 1" in m for o, m in msgs)
    assert any("floor regions need no support" in m for _, m in msgs)
    assert len(msgs) == 4
    orphan = [p for p in report.problems if p.path.endswith("d-9.0-9.json")]
    assert orphan and "without a LabelMe annotation" in orphan[0].message
    assert anns["kitchen_0002/d-3.0-3"].support == ()


def test_folder_import_then_cli_validate_and_show(synth_like, tmp_path, capsys):
    out = tmp_path / "ann"
    report = import_labelme_folder(synth_like / "labelme", out, support_dir=synth_like / "support")
    assert report.imported == 3
    back = read_annotations(out)
    assert back["bedroom_0001/d-1.0-1"].names == vocab.names
    assert len(back["bedroom_0001/d-1.0-1"].support) == 7
    assert main(["--quiet", "support", "validate", str(out)]) == 0
    assert "3 frame(s), 8 relation(s): no problems" in capsys.readouterr().out
    png = tmp_path / "s.png"
    assert main(["--quiet", "support", "show", str(out / "bedroom_0001" / "d-1.0-1.npz"),
                 "-o", str(png)]) == 0
    assert png.stat().st_size > 1000
    # mapping the imported labels to the 40 classes works because the vocabulary is NYU's
    labels40 = vocab.map_labels(back["bedroom_0001/d-1.0-1"].labels, to="nyu40")
    assert set(np.unique(labels40).tolist()) == {0, 1, 2, 7, 32, 40}  # book, cup: otherprop


def test_smaller_on_top_changes_what_is_visible(synth_like):
    later, _ = import_labelme(synth_like / "labelme", support_dir=synth_like / "support")
    smaller, _ = import_labelme(synth_like / "labelme", overlap="smaller")
    a, b = later["bedroom_0001/d-1.0-1"], smaller["bedroom_0001/d-1.0-1"]
    # later: book1 (drawn after cup1) hides the bottom of cup1; smaller: cup1 is on top
    cup1 = lambda x: ((x.labels == CUP) & (x.instances == 1)).sum()  # noqa: E731
    assert cup1(b) > cup1(a)


def test_support_file_problems(synth_like):
    path = synth_like / "support" / "bedroom_0001" / "d-1.0-1.json"
    doc = json.loads(path.read_text())
    doc["frame_id"] = "bedroom_0001/another"
    doc["relations"].append({"supported": 7, "type": 1})
    doc["relations"].append({"supported": "cup2", "supporter": 5, "type": 1})
    path.write_text(json.dumps(doc))
    (synth_like / "support" / "bedroom_0001" / "d-2.0-2.json").write_text("{broken")
    (synth_like / "support" / "kitchen_0002" / "d-3.0-3.json").write_text("")
    anns, report = import_labelme(synth_like / "labelme", support_dir=synth_like / "support")
    by_path = {}
    for p in report.problems:
        by_path.setdefault(p.path.rsplit("/", 1)[-1], []).append((p.object, p.message))
    first = by_path["d-1.0-1.json"]
    assert any("differs from 'bedroom_0001/d-1.0-1'" in m for _, m in first)
    assert ("relation 7", "relation needs a 'supported' name") in first
    assert any(o == "relation 8" and "'supporter' must be a name or null" in m for o, m in first)
    assert len(anns["bedroom_0001/d-1.0-1"].support) == 7  # the good relations are kept
    assert any("malformed JSON" in m for _, m in by_path["d-2.0-2.json"])
    assert any("empty support file" in m for _, m in by_path["d-3.0-3.json"])
    assert anns["bedroom_0001/d-2.0-2"].support == ()
