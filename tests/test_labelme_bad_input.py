"""Every bad-input case of LabelMe import: a clear message naming file and object, the rest
imports, ``--strict`` makes it fatal."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from nyud.annotations import vocab
from nyud.annotations.importer import import_labelme, import_labelme_folder
from nyud.annotations.labelme import first_self_intersection, labelme_xml, parse_file
from nyud.cli import main
from nyud.errors import InputFormatError, UserError

SQUARE = np.array([[2, 2], [12, 2], [12, 12], [2, 12]], float)


def _xml(path, objects, height=20, width=30):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(labelme_xml(objects, height, width, filename=path.stem + ".jpg"))
    return path


def _messages(report, path):
    return [(p.object, p.severity, p.message) for p in report.problems if p.path == str(path)]


@pytest.fixture
def bad_folder(tmp_path):
    root = tmp_path / "labelme"
    scene = root / "office_0001"
    good = _xml(scene / "good.xml", [("table", SQUARE), ("cup2", SQUARE / 2 + 1)])
    few = _xml(scene / "few.xml", [("table", SQUARE[:2]), ("chair", SQUARE)])
    outside = _xml(scene / "outside.xml", [("table", SQUARE + [25, 0])])
    nonnum = scene / "nonnum.xml"
    nonnum.write_text(_xml(scene / "tmp.xml", [("table", SQUARE)]).read_text()
                      .replace("<x>12</x>", "<x>twelve</x>", 1))
    (scene / "tmp.xml").unlink()
    bowtie = _xml(scene / "bowtie.xml", [("table", np.array([[0, 0], [10, 10], [10, 0], [0, 10]], float))])
    (scene / "malformed.xml").write_text("<annotation><object><name>cup</name>")
    (scene / "empty.xml").write_text("")
    (scene / "malformed.json").write_text('{"shapes": [')
    # declared size 20x30 but the image next to it is 40x50
    mism = _xml(scene / "mismatch.xml", [("table", SQUARE)])
    cv2.imwrite(str(scene / "mismatch.jpg"), np.zeros((40, 50, 3), np.uint8))
    unknown = _xml(scene / "unknown.xml", [("flux capacitor", SQUARE)])
    return root, {"good": good, "few": few, "outside": outside, "nonnum": nonnum,
                  "bowtie": bowtie, "mismatch": mism, "unknown": unknown,
                  "malformed": scene / "malformed.xml", "empty": scene / "empty.xml",
                  "malformed_json": scene / "malformed.json"}


def test_each_problem_is_reported_and_the_rest_imports(bad_folder):
    root, f = bad_folder
    anns, report = import_labelme(root)
    table, chair, cup = (vocab.names_to_ids[n] for n in ("table", "chair", "cup"))
    assert _messages(report, f["good"]) == []
    good = anns["office_0001/good"]
    assert sorted(good.region_keys()) == sorted([(table, 1), (cup, 2)])

    [(obj, sev, msg)] = _messages(report, f["few"])
    assert obj == 'object 0 "table"' and sev == "error" and "at least 3 points, got 2" in msg
    assert anns["office_0001/few"].region_keys() == [(chair, 1)]  # the other object stays

    [(obj, sev, msg)] = _messages(report, f["outside"])
    assert obj == 'object 0 "table"' and sev == "warning" and "outside the 30x20 image" in msg
    assert "clipped" in msg
    assert anns["office_0001/outside"].labels[2:13, 27:30].all()  # clipped, still drawn

    [(obj, sev, msg)] = _messages(report, f["nonnum"])
    assert obj == 'object 0 "table"' and sev == "error" and "not numeric" in msg and "twelve" in msg

    [(obj, sev, msg)] = _messages(report, f["bowtie"])
    assert sev == "warning" and "self-intersecting" in msg and "even-odd" in msg
    bow = anns["office_0001/bowtie"].labels > 0
    assert bow[5, 1] and bow[5, 9] and not bow[1, 5]  # the two triangles, not the gaps

    for key, text in (("malformed", "malformed XML"), ("empty", "empty file"),
                      ("malformed_json", "malformed JSON")):
        [(obj, sev, msg)] = _messages(report, f[key])
        assert obj is None and sev == "error" and text in msg
        assert f"office_0001/{f[key].stem}" not in anns

    [(obj, sev, msg)] = _messages(report, f["mismatch"])
    assert "image size mismatch" in msg and "20x30" in msg and "40x50" in msg
    assert anns["office_0001/mismatch"].shape == (40, 50)  # the image wins

    [(obj, sev, msg)] = _messages(report, f["unknown"])
    assert obj == 'object 0 "flux capacitor"' and "unknown name" in msg
    assert report.unknown_names["flux capacitor"][0].startswith(str(f["unknown"]))
    assert not anns["office_0001/unknown"].labels.any()  # not dropped silently: reported
    assert report.skipped == 3 and report.imported == 7


def test_strict_makes_the_first_problem_fatal(bad_folder):
    root, f = bad_folder
    with pytest.raises(InputFormatError, match="--strict"):
        import_labelme(root, strict=True)
    clean = root.parent / "clean"
    _xml(clean / "s_1" / "a.xml", [("table", SQUARE)])
    anns, report = import_labelme(clean, strict=True)
    assert list(anns) == ["s_1/a"] and not report.problems


def test_extend_vocabulary_appends_unknown_names(bad_folder):
    root, f = bad_folder
    anns, report = import_labelme(root, extend_vocabulary=True)
    names = anns["office_0001/good"].names
    assert len(names) == 895 and names[-1] == "flux capacitor"
    assert report.appended_names == ["flux capacitor"]
    assert anns["office_0001/unknown"].region_keys() == [(895, 1)]
    assert all(a.names == names for a in anns.values())


def test_cli_writes_folder_and_report_and_exits_2_on_strict(bad_folder, tmp_path, capsys):
    root, f = bad_folder
    out = tmp_path / "ann"
    # finished, but with skipped files: the documented status 3, not 0
    assert main(["--quiet", "labelme", "import", str(root), "-o", str(out)]) == 3
    captured = capsys.readouterr()
    assert "imported 7 file(s), skipped 3" in captured.out
    assert str(f["few"]) in captured.err
    report = json.loads((out / "import-report.json").read_text())
    assert report["skipped"] == 3 and len(report["problems"]) >= 9
    assert (out / "office_0001" / "good.npz").is_file()
    assert not (out / "office_0001" / "empty.npz").exists()
    capsys.readouterr()
    assert main(["--quiet", "labelme", "import", str(root), "-o", str(tmp_path / "x"), "--strict"]) == 2
    err = capsys.readouterr().err
    assert err.count(str(root)) == 1, err  # the file is named once
    assert not (tmp_path / "x").exists()  # all or nothing: no folder left behind
    assert main(["--quiet", "labelme", "import", str(tmp_path / "nope"), "-o", str(tmp_path / "y")]) == 2


def test_inputs_are_never_modified(bad_folder, tmp_path):
    root, f = bad_folder
    before = {p: p.read_bytes() for p in root.rglob("*") if p.is_file()}
    import_labelme_folder(root, tmp_path / "out")
    assert before == {p: p.read_bytes() for p in root.rglob("*") if p.is_file()}


def test_more_xml_variants(tmp_path):
    # imagesize missing, image next to the file; <deleted>1</deleted>; no <name>; <type> tag
    path = tmp_path / "s_1" / "v.xml"
    path.parent.mkdir()
    cv2.imwrite(str(path.with_suffix(".png")), np.zeros((16, 24, 3), np.uint8))
    path.write_text(
        "<annotation><filename>v.png</filename>"
        "<object><name>cup</name><deleted>1</deleted><polygon><pt><x>1</x><y>1</y></pt></polygon></object>"
        "<object><name></name><polygon><pt><x>1</x><y>1</y></pt></polygon></object>"
        "<object><name>Cups</name><type>polygon</type><occluded>yes</occluded><polygon>"
        "<pt><x>1.5</x><y>1.5</y></pt><pt><x>9</x><y>1</y></pt><pt><x>9</x><y>9</y></pt></polygon></object>"
        "<object><name>plate</name></object></annotation>")
    parsed = parse_file(path)
    assert (parsed.height, parsed.width) == (16, 24) and parsed.deleted == 1
    assert [p.message for p in parsed.problems] == ["object has no <name>",
                                                    "object has neither <polygon> nor <segm>"]
    assert [s.name for s in parsed.shapes] == ["Cups"]
    # no size at all
    path.with_suffix(".png").unlink()
    assert "no image size" in parse_file(path).problems[-1].message


def test_self_intersection_detector():
    assert first_self_intersection(SQUARE) is None
    assert first_self_intersection(np.array([[0, 0], [10, 10], [10, 0], [0, 10]])) == (0, 2)
    # touching at a vertex (figure-of-eight through a shared point) is not a proper crossing
    assert first_self_intersection(np.array([[0, 0], [4, 4], [8, 0], [8, 8], [4, 4], [0, 8]])) is None
    star = np.array([[25, 2], [39, 47], [2, 17], [47, 17], [11, 47]])
    assert first_self_intersection(star) is not None


def test_missing_folder_is_a_user_error(tmp_path):
    with pytest.raises(UserError, match="not found"):
        import_labelme(tmp_path / "missing")
    with pytest.raises(UserError, match="overlap"):
        import_labelme(tmp_path, overlap="biggest")


def test_strict_folder_import_takes_back_what_it_wrote(bad_folder, tmp_path):
    root, f = bad_folder
    out = tmp_path / "strict"
    keep = out / "other_0001" / "kept.npz"
    keep.parent.mkdir(parents=True)
    keep.write_bytes(b"from an earlier run")
    with pytest.raises(InputFormatError, match="--strict"):
        import_labelme_folder(root, out, strict=True)
    assert [p for p in out.rglob("*") if p.is_file()] == [keep]  # only what was there before
    assert keep.read_bytes() == b"from an earlier run"


def test_json_rectangle_with_four_corners_and_bad_shapes(tmp_path):
    doc = {"imageHeight": 20, "imageWidth": 30, "shapes": [
        {"label": "table", "shape_type": "rectangle", "group_id": None,
         "points": [[2, 3], [10, 3], [10, 8], [2, 8]]},
        {"label": "cup", "shape_type": "hexagon", "points": [[1, 1]]},
        {"label": "cup", "points": "nonsense"},
        {"label": "", "points": [[1, 1], [2, 2], [3, 1]]},
        {"label": "cup", "shape_type": "polygon", "points": [[1, 1], [float("nan"), 2], [3, 1]]}]}
    path = tmp_path / "s_1" / "r.json"
    path.parent.mkdir()
    path.write_text(json.dumps(doc).replace("NaN", '"x"'))
    anns, report = import_labelme(tmp_path)
    labels = anns["s_1/r"].labels
    assert (labels > 0).sum() == 9 * 6 and labels[3:9, 2:11].all()
    msgs = [(p.object, p.message) for p in report.problems]
    assert ('shape 1 "cup"', "unknown shape_type 'hexagon' (expected one of polygon, rectangle, "
            "circle, line, linestrip, point, mask)") in msgs
    assert any(o == 'shape 2 "cup"' and "points" in m for o, m in msgs)
    assert any(o == 'shape 3 ""' and "no label" in m for o, m in msgs)
    assert any(o == 'shape 4 "cup"' and "not numeric" in m for o, m in msgs)


def test_implausible_declared_size_is_refused_not_allocated(tmp_path):
    path = tmp_path / "s_1" / "huge.xml"
    path.parent.mkdir()
    path.write_bytes(labelme_xml([("table", SQUARE)], 10**6, 10**6))
    _, report = import_labelme(tmp_path)
    assert report.skipped == 1 and "implausible image size" in report.problems[0].message


_json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-10**6, 10**6) | st.floats(allow_nan=False) | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner, max_size=4),
    max_leaves=20)
_shapes = st.lists(st.fixed_dictionaries(
    {"label": st.one_of(st.text(max_size=8), _json_values),
     "points": st.one_of(st.lists(st.lists(st.floats(-50, 80, allow_nan=False), min_size=2, max_size=2),
                                  max_size=6), _json_values)},
    optional={"shape_type": st.sampled_from(["polygon", "rectangle", "circle", "line", "linestrip",
                                             "point", "mask", "x"]),
              "group_id": st.one_of(st.none(), st.integers(0, 3), _json_values)}), max_size=5)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(doc=st.fixed_dictionaries({"shapes": _shapes},
                                 optional={"imageHeight": _json_values | st.integers(1, 40),
                                           "imageWidth": _json_values | st.integers(1, 40),
                                           "imageData": _json_values}),
       junk=st.binary(max_size=60))
def test_arbitrary_content_never_stops_an_import(tmp_path, doc, junk):
    folder = tmp_path / "fuzz" / "s_1"
    folder.mkdir(parents=True, exist_ok=True)
    doc.setdefault("imageHeight", 20)
    doc.setdefault("imageWidth", 30)
    (folder / "a.json").write_text(json.dumps(doc))
    (folder / "b.xml").write_bytes(b"<annotation>" + junk)
    (folder / "c.json").write_bytes(junk)
    _xml(folder / "good.xml", [("table", SQUARE)])
    anns, report = import_labelme(tmp_path / "fuzz")
    assert "s_1/good" in anns
    for frame in anns.values():
        assert frame.labels.shape == frame.instances.shape
