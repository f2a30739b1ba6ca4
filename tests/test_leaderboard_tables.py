"""Benchmark tables: specs, aggregation on hand-computed cases, rendering, CLI."""

from __future__ import annotations

import io
import json

import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_leaderboard_fixtures import FIXTURE_HASH, FakeDatasetStore, make_result

from nyud.cli import main
from nyud.leaderboard import render
from nyud.leaderboard.store import ResultsStore
from nyud.leaderboard.tables import (
    TABLES,
    TABLES_BY_ID,
    compute_table,
    compute_tables,
    mean_std,
    write_tables,
)

OTHER_HASH = "sha256:" + "cd" * 32


@pytest.fixture
def store(tmp_path):
    datasets = FakeDatasetStore({("fixture", "1.0.0"): FIXTURE_HASH, ("fixture", "2.0.0"): OTHER_HASH})
    with ResultsStore(tmp_path / "lb.sqlite", datasets=datasets) as db:
        yield db


def semantic(method, value, split_set, **kw):
    return make_result(method, "semantic", metrics={"class_accuracy": value}, split_set=split_set,
                       per_image={}, **kw)


def test_every_thesis_table_is_specified_with_its_shape():
    shapes = {spec.id: (len(spec.rows), len(spec.columns)) for spec in TABLES}
    assert shapes == {"4.1": (6, 2), "4.2": (6, 2), "4.3": (7, 1), "5.2": (9, 3), "5.3": (8, 2), "5.4": (6, 1),
                      "5.5": (2, 1), "6.3": (3, 3), "6.4": (2, 4), "6.5": (5, 2), "7.3": (4, 4),
                      "7.4": (2, 4), "8.1": (4, 3)}
    assert TABLES_BY_ID["7.3"].methods == ["support-image-plane-rules", "support-structure-class-rules",
                                           "support-classifier", "support-lp"]
    assert TABLES_BY_ID["7.4"].methods == ["structure-classifier", "structure-lp"]
    for spec in TABLES:
        assert all(len(row.methods) == len(spec.columns) for row in spec.rows), spec.id
        assert all(len(row.labels) == len(spec.label_headers) for row in spec.rows), spec.id


def test_mean_std_is_sample_std():
    assert mean_std([0.4, 0.42, 0.44]) == pytest.approx((0.42, 0.02))
    assert mean_std([0.5]) == (0.5, None)


def test_table_4_1_mean_and_std_over_split_sets_latest_result_wins(store):
    store.add(semantic("semantic-rgb-sift-srgb-unary", 0.10, "split-0"))  # replaced below
    for i, value in enumerate([0.40, 0.42, 0.44]):
        store.add(semantic("semantic-rgb-sift-srgb-unary", value, f"split-{i}",
                           scored_at=f"2026-01-0{i + 3}T00:00:00Z"))
    store.add(semantic("semantic-rgb-sift-srgb-crf", 0.5, "split-0"))
    table = compute_table(TABLES_BY_ID["4.1"], store.results(), dataset="fixture@1.0.0")
    (row,) = table.rows
    assert row.labels == ("RGB-SIFT (S_RGB)",)
    unary, crf = row.cells
    assert (unary.mean, unary.std, unary.n) == (pytest.approx(42.0), pytest.approx(2.0), 3)
    assert (crf.mean, crf.std, crf.n) == (pytest.approx(50.0), None, 1)
    text = render.markdown(table)
    # the cells average 3 and 1 split sets: each says how many (n = 1 has no spread)
    assert "| RGB-SIFT (S_RGB) | 42.0 ± 2.0 (n = 3) | 50.0 (n = 1) |" in text
    assert "Cells average different numbers of split sets" in text
    assert r"42.0 $\pm$ 2.0 (n = 3)" in render.latex(table)
    frame = render.dataframe(table)
    assert frame.loc[0, "Unary Only split sets"] == 3 and frame.loc[0, "CRF split sets"] == 1
    # every missing method is named; nothing else is in the table
    assert "semantic-depth-spin-unary" in text and "semantic-rgbd-sift-crf" in text
    ours, thesis = text.split("**Reported in the thesis")
    assert "Depth-SIFT |" not in ours
    assert ours.count("\n| ") == 2  # header + the one row
    # the thesis's printed rows follow, separately, naming the dataset they were measured on
    assert "Table 4.1, measured on NYU Depth V1" in thesis
    assert "| RGB-SIFT (S_RGB) | 40.9 ± 3.0 | 43.4 ± 3.3 |" in thesis and thesis.count("\n| ") == 7


def test_rows_with_partial_results_show_a_dash_and_a_note(store):
    store.add(make_result("support-lp", metrics={"support_type_agnostic": 0.759, "support_type_aware": 0.726}))
    store.add(make_result("support-lp", config={"regions": "segmentation"},
                          metrics={"support_type_agnostic": 0.551, "support_type_aware": 0.545}))
    store.add(make_result("support-classifier", config={"regions": "ground_truth"},
                          metrics={"support_type_agnostic": 0.701, "support_type_aware": 0.634}))
    table = compute_table(TABLES_BY_ID["7.3"], store.results(), dataset="fixture@1.0.0")
    assert [row.labels[0] for row in table.rows] == ["Support Classifier", "Energy Min (LP)"]
    classifier, lp = table.rows
    assert [c.mean if c else None for c in lp.cells] == pytest.approx([75.9, 72.6, 55.1, 54.5])
    assert classifier.cells[2] is None and classifier.cells[3] is None
    assert table.missing_methods == ["support-image-plane-rules", "support-structure-class-rules"]
    text = render.markdown(table)
    assert "| Support Classifier | 70.1 | 63.4 | — | — |" in text
    assert "| Energy Min (LP) | **75.9** | **72.6** | 55.1 | 54.5 |"  # best of >= 2 values only in text
    assert "Column 'Segmentation: Type Agnostic' (metric 'support_type_agnostic', regions=segmentation) " \
           "has no value for: support-classifier." in text


def test_6_4_reads_input_and_prediction_columns_from_different_methods(store):
    cov = {"weighted_coverage": 0.676, "unweighted_coverage": 0.583}
    store.add(make_result("instance-exemplar-pixels-input", "instance", metrics=cov))
    store.add(make_result("instance-exemplar-pixels", "instance",
                          metrics={"weighted_coverage": 0.74, "unweighted_coverage": 0.605}))
    table = compute_table(TABLES_BY_ID["6.4"], store.results())
    (row,) = table.rows
    assert [c.mean for c in row.cells] == pytest.approx([67.6, 58.3, 74.0, 60.5])
    tex = render.latex(table)
    assert r"\multicolumn{2}{c}{Input} & \multicolumn{2}{c}{Predictions}" in tex
    assert r"\cmidrule(lr){2-3} \cmidrule(lr){4-5}" in tex


def test_5_2_regions_column_is_mean_std_over_images(store):
    per_image = {"a/d-1": {"num_regions": 100.0, "weighted_cub": 0.5},
                 "a/d-2": {"num_regions": 200.0, "weighted_cub": 0.7},
                 "a/d-3": {"num_regions": 150.0, "weighted_cub": 0.6}}
    store.add(make_result("proposals-gupta", "tree", metrics={"weighted_cub": 0.6, "unweighted_cub": 0.55,
                                                              "num_regions": 150.0}, per_image=per_image))
    table = compute_table(TABLES_BY_ID["5.2"], store.results(), per_image_of=store.per_image)
    (row,) = table.rows
    assert row.labels == ("RGB+D", "Gupta et al. [15]")
    cub, unweighted, regions = row.cells
    assert (cub.mean, cub.std, unweighted.mean) == (pytest.approx(60.0), None, pytest.approx(55.0))
    assert (regions.mean, regions.std, regions.n) == (pytest.approx(150.0), pytest.approx(50.0), 3)
    assert "| RGB+D | Gupta et al. [15] | 60.0 | 55.0 | 150.0 ± 50.0 |" in render.markdown(table)


def test_5_2_has_our_own_tree_rows_and_never_ranks_the_oracles(store):
    cubs = {"proposals-greedy-tree": 0.60, "proposals-greedy-tree-depth": 0.55, "proposals-ucm-rgbd": 0.65,
            "proposals-biased-ucm-rgbd": 0.90, "proposals-gt-height1": 1.0}
    for method, cub in cubs.items():
        store.add(make_result(method, "tree", metrics={"weighted_cub": cub, "unweighted_cub": cub - 0.1,
                                                       "num_regions": 100.0}))
    table = compute_table(TABLES_BY_ID["5.2"], store.results())
    rows = {row.methods[0]: row for row in table.rows}
    assert list(rows) == list(cubs)  # spec order: the thesis's rows first, then ours
    assert rows["proposals-gt-height1"].labels == ("GT", "Height-1 ground-truth tree (oracle)")
    # the best mark goes to the best non-oracle tree (UCM, 65%), not to the oracles (90%, 100%)
    best = [m for m, row in rows.items() if row.cells[0].best]
    assert best == ["proposals-ucm-rgbd"]
    assert rows["proposals-gt-height1"].cells[0].mean == pytest.approx(100.0)
    # thesis numbers only where the thesis prints the row: ours get none
    printed = {labels for labels, _ in table.thesis_rows()}
    assert ("RGB+D", "Tree from Greedy Tree Inference") in printed
    assert not printed & {row.labels for row in table.rows if row.methods[0] != "proposals-greedy-tree"}


def test_empty_table_has_no_rows_and_says_so():
    table = compute_table(TABLES_BY_ID["8.1"], [])
    assert table.is_empty
    assert "*No results for this table yet.*" in render.markdown(table)
    assert ("No results yet for: completion-visible, completion-support-extrusion, completion-ccrf, "
            "completion-support-scores."
            in render.markdown(table))
    frame = pd.read_csv(io.StringIO(render.csv(table)))
    assert list(frame.columns) == ["source", "Algorithm", "Accuracy", "Accuracy split sets", "FPR",
                                   "FPR split sets", "TPR", "TPR split sets", "protocol",
                                   "methods"]
    # no result of ours: only the thesis's two printed rows, marked as such
    assert list(frame["source"]) == ["reported in the thesis (NYU Depth V2, Table 8.1)"] * 2
    assert list(frame["Accuracy"]) == [60.6, 62.6]


def test_csv_holds_numbers_and_latex_escapes(store):
    for i, value in enumerate([0.5, 0.6]):
        store.add(semantic("semantic-rgbd-sift-3d-prior-crf", value, f"s{i}"))
    table = compute_table(TABLES_BY_ID["4.3"], store.results())
    frame = pd.read_csv(io.StringIO(render.csv(table)), keep_default_na=False, na_values=[""])
    assert frame.loc[0, "Type"] == "None"
    assert frame.loc[0, "CRF"] == pytest.approx(55.0)
    assert frame.loc[0, "CRF std"] == pytest.approx(7.0710678, rel=1e-5)
    assert frame.loc[0, "CRF n"] == 2
    tex = render.latex(table)
    assert r"55.0 $\pm$ 7.1" in tex and r"\%" in tex and "\\begin{tabular}{lr}" in tex


def test_write_tables_one_folder_per_dataset_version(store, tmp_path):
    store.add(make_result("support-lp"))
    store.add(make_result("structure-lp", "structure", version="2.0.0", content_hash=OTHER_HASH,
                          metrics={"structure_accuracy": 0.8, "structure_mean_class_accuracy": 0.7}))
    report = write_tables(store, tmp_path / "out")
    names = {p.relative_to(tmp_path / "out").as_posix() for p in report.files}
    for version in ("fixture@1.0.0", "fixture@2.0.0"):
        for spec in TABLES:
            for suffix in ("md", "tex", "csv"):
                assert f"{version}/table-{spec.id}.{suffix}" in names
        assert f"{version}/tables.md" in names
    one = (tmp_path / "out" / "fixture@1.0.0" / "table-7.3.md").read_text()
    two = (tmp_path / "out" / "fixture@2.0.0" / "table-7.3.md").read_text()
    assert "Energy Min (LP) | 50.0 | 25.0" in one and "*No results for this table yet.*" in two
    assert "| Energy Min (LP) | 80.0 | — | 70.0 | — |" in (tmp_path / "out" / "fixture@2.0.0" / "table-7.4.md").read_text()


def test_cli_tables(store, tmp_path, capsys):
    store.add(make_result("support-lp"))
    store.close()
    out = tmp_path / "tables"
    assert main(["--quiet", "leaderboard", "tables", "--db", str(tmp_path / "lb.sqlite"), "-o", str(out)]) == 0
    printed = capsys.readouterr().out
    assert str(out / "fixture@1.0.0" / "table-7.3.csv") in printed
    assert "note: fixture@1.0.0: no results yet for tables 4.1" in printed
    assert main(["leaderboard", "tables", "--db", str(tmp_path / "missing.sqlite"), "-o", str(out)]) == 2


def test_cli_add_list_remove(tmp_path, capsys, monkeypatch):
    import nyud.leaderboard.store as store_module

    monkeypatch.setattr(store_module.ResultsStore, "_dataset_store", lambda self: FakeDatasetStore())
    db = tmp_path / "cli.sqlite"
    good = tmp_path / "good.json"
    good.write_text(json.dumps(make_result("support-lp")))
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(make_result(content_hash="sha256:" + "11" * 32)))
    assert main(["leaderboard", "add", str(good), "--db", str(db)]) == 0
    assert capsys.readouterr().out.startswith("1\tsupport-lp\t")
    other = tmp_path / "other.json"
    other.write_text(json.dumps(make_result("support-classifier")))
    assert main(["leaderboard", "add", str(other), str(bad), "--db", str(db)]) == 2
    err = capsys.readouterr().err
    assert "bad.json" in err and "dataset.content_hash" in err
    with ResultsStore(db, datasets=FakeDatasetStore()) as check:
        assert [r.method for r in check.results()] == ["support-lp"]  # nothing of the bad batch
    broken = tmp_path / "broken.json"
    broken.write_text("{nope")
    assert main(["leaderboard", "add", str(broken), "--db", str(db)]) == 2
    assert "not valid JSON" in capsys.readouterr().err
    assert main(["leaderboard", "list", "--db", str(db), "--task", "support"]) == 0
    listing = capsys.readouterr().out
    assert "support-lp" in listing and "support_type_aware (%)" in listing
    assert " 25.0" in listing and "0.25" not in listing  # make_result's 0.25, in per cent
    assert main(["leaderboard", "list", "--db", str(db), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)[0]["id"] == 1
    assert main(["leaderboard", "remove", "1", "--db", str(db)]) == 0
    assert main(["leaderboard", "remove", "1", "--db", str(db)]) == 2


def test_8_1_places_the_three_completion_results_and_the_thesis_rows_apart(store):
    for method, acc, fpr in (("completion-visible", 0.55, 0.0), ("completion-ccrf", 0.606, 0.1),
                             ("completion-support-extrusion", 0.58, 0.05)):
        store.add(make_result(method, "completion", per_image={}, occupancy="binary", metrics={
            "completion_accuracy": acc, "completion_fpr": fpr, "completion_tpr": 0.4}))
    store.add(make_result("completion-ccrf", "extent", per_image={}, metrics={  # another task: not read
        "boundary_band_error": {"1": 0.3}}))
    table = compute_table(TABLES_BY_ID["8.1"], store.results())
    assert [(row.labels[0], [round(c.mean, 1) for c in row.cells], [c.best for c in row.cells])
            for row in table.rows] == [
        ("Visible cells only (no completion)", [55.0, 0.0, 40.0], [False, True, True]),
        ("Support-surface extrusion (ours, after Guo and Hoiem)", [58.0, 5.0, 40.0], [False, False, True]),
        ("Our method", [60.6, 10.0, 40.0], [True, False, True])]   # FPR: lower is better (registry)
    # the score map, thresholded at the CCRF's FPR, joins the same table on its matched-FPR keys
    store.add(make_result("completion-support-scores", "completion", per_image={}, occupancy="scores", metrics={
        "completion_accuracy": 0.5, "completion_fpr": 0.3, "completion_tpr": 0.9,
        "completion_scores_accuracy": 0.59, "completion_scores_fpr": 0.095, "completion_scores_tpr": 0.45}))
    tables = [t for t in compute_tables(store) if t.spec.id == "8.1"]
    assert len(tables) == 1
    assert [(row.labels[0], [round(c.mean, 1) for c in row.cells]) for row in tables[0].rows][-1] == (
        "Support-surface scores (ours), at our method's FPR", [59.0, 9.5, 45.0])
    assert [(labels, [None if v is None else v.text for v in values]) for labels, values in table.thesis_rows()] == [
        (("Our method",), ["60.6", None, None]), (("Ruiqi and Hoiem",), ["62.6", None, None])]


def test_tables_never_mix_class_sets(store):
    for method, class_set, value in (("semantic-rgbd-sift-crf", "nyu40", 0.5),
                                     ("semantic-rgbd-sift-crf", "nyuv1", 0.7),
                                     ("semantic-rgbd-sift-unary", "nyu40", 0.4)):
        store.add(make_result(method, "semantic", per_image={}, class_set=class_set,
                              metrics={"class_accuracy": value}))
    tables = [t for t in compute_tables(store) if t.spec.id == "4.1"]
    assert [(t.group, t.slug) for t in tables] == [((("class_set", "nyu40"),), "table-4.1-nyu40"),
                                                   ((("class_set", "nyuv1"),), "table-4.1-nyuv1")]
    cells = {t.group[0][1]: [round(c.mean, 1) if c else None for c in t.rows[0].cells] for t in tables}
    assert cells == {"nyu40": [40.0, 50.0], "nyuv1": [None, 70.0]}


def test_results_without_a_class_set_spawn_no_empty_variant_table(store):
    """Instance results of Table 5.x methods declare no class set; Table 6.3's methods declare
    inst20: only table-6.3-inst20 is made, no empty table-6.3-unstated beside it."""
    cov = {"weighted_coverage": 0.6, "unweighted_coverage": 0.5, "purity": 0.7}
    store.add(make_result("instance-global-seg-sift", "instance", per_image={}, metrics=cov))
    store.add(make_result("instance-exemplar-subselection", "instance", per_image={}, metrics=cov,
                          class_set="inst20"))
    tables = [t for t in compute_tables(store) if t.spec.id == "6.3"]
    assert [t.slug for t in tables] == ["table-6.3-inst20"]
    # a results group with rows of its own keeps its clearly labelled table
    store.add(make_result("instance-global-seg-gt-cnn", "instance", per_image={}, metrics=cov))
    tables = [t for t in compute_tables(store) if t.spec.id == "6.3"]
    assert [(t.slug, t.group_label) for t in tables] == [
        ("table-6.3-inst20", "class set inst20"), ("table-6.3-unstated", "class set not stated")]


def test_a_table_without_results_is_listed_once_without_a_group(store):
    store.add(make_result("instance-global-seg-sift", "instance", per_image={},
                          metrics={"weighted_coverage": 0.6}))
    tables = [t for t in compute_tables(store) if t.spec.id == "6.3"]
    assert [(t.slug, t.is_empty) for t in tables] == [("table-6.3", True)]


def test_every_table_reads_result_keys_its_task_declares():
    from nyud.leaderboard.tables import ColumnSpec, RowSpec, TableSpec

    with pytest.raises(ValueError, match="not a result key of task 'semantic'"):
        TableSpec("x", "x", "x", "semantic", ("a",), (ColumnSpec("A", "weighted_coverage"),),
                  (RowSpec(("r",), ("m",)),))


def test_undefined_metrics_are_null_and_left_out(store):
    store.add(make_result("support-lp", metrics={"support_type_agnostic": None, "support_type_aware": None}))
    (stored,) = store.results()
    assert stored.metrics == {"support_type_agnostic": None, "support_type_aware": None}
    table = compute_table(TABLES_BY_ID["7.3"], store.results())
    assert table.is_empty
    assert table.notes[1] == ("Left out, their results have no value for this table's metrics or config "
                              "filters: Energy Min (LP) (support-lp).")


# -- against an obvious implementation ---------------------------------------------------------


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.sampled_from(["s0", "s1", "s2", "s3"]), st.floats(0, 1)), min_size=1, max_size=12))
def test_cell_is_mean_of_latest_value_per_split_set(additions):
    from nyud.leaderboard.store import StoredResult

    results = [StoredResult(id=i, method="semantic-rgbd-sift-3d-prior-crf", config={}, task="semantic",
                            dataset_name="d", dataset_version="1", dataset_hash="h", split="test",
                            split_set=split_set, nyud_version="0", scored_at="t", recorded_at="t",
                            metrics={"class_accuracy": value})
               for i, (split_set, value) in enumerate(additions)]
    latest = {}
    for split_set, value in additions:
        latest[split_set] = value * 100
    values = list(latest.values())
    expected_mean = sum(values) / len(values)
    expected_std = (None if len(values) < 2 else
                    (sum((v - expected_mean) ** 2 for v in values) / (len(values) - 1)) ** 0.5)
    (row,) = compute_table(TABLES_BY_ID["4.3"], results).rows
    cell = row.cells[0]
    assert cell.n == len(values)
    assert cell.mean == pytest.approx(expected_mean, abs=1e-9)
    assert cell.std == (None if expected_std is None else pytest.approx(expected_std, abs=1e-9))


def test_7_3_reads_the_top_level_region_source_written_by_nyud_score(store):
    # `nyud score` writes the region source as the top-level key, spelled "ground-truth"
    store.add(make_result("support-lp", metrics={"support_type_agnostic": 0.55, "support_type_aware": 0.54},
                          regions="segmentation"))
    store.add(make_result("support-lp", metrics={"support_type_agnostic": 0.76, "support_type_aware": 0.73},
                          regions="ground-truth", scored_at="2026-01-03T00:00:00Z"))
    # the top-level key wins over a (stale) config entry; config spellings are normalised too
    store.add(make_result("support-classifier", config={"regions": "ground_truth"},
                          metrics={"support_type_agnostic": 0.61, "support_type_aware": 0.60},
                          regions="segmentation"))
    store.add(make_result("support-classifier", config={"regions": "ground-truth"},
                          metrics={"support_type_agnostic": 0.70, "support_type_aware": 0.63},
                          scored_at="2026-01-03T00:00:00Z"))
    table = compute_table(TABLES_BY_ID["7.3"], store.results(), dataset="fixture@1.0.0")
    classifier, lp = table.rows
    assert [c.mean for c in lp.cells] == pytest.approx([76.0, 73.0, 55.0, 54.0])
    assert [c.mean for c in classifier.cells] == pytest.approx([70.0, 63.0, 61.0, 60.0])


def test_region_source_helper_normalises_and_prefers_the_top_level_key():
    from nyud.leaderboard.tables import region_source
    assert region_source(make_result()) == "ground_truth"
    assert region_source(make_result(regions="ground-truth")) == "ground_truth"
    assert region_source(make_result(config={"regions": "Ground-Truth"})) == "ground_truth"
    assert region_source(make_result(config={"regions": "ground_truth"}, regions="segmentation")) == "segmentation"


def test_table_5_3_reads_driver_recorded_region_classes(tmp_path):
    """The Table 5.3 driver's API: reported results of task region-classes, checked, stored."""
    from nyud.errors import ValidationError
    from nyud.leaderboard.records import record_results, reported_result

    datasets = FakeDatasetStore({("fixture", "1.0.0"): FIXTURE_HASH})
    info = {"name": "fixture", "version": "1.0.0", "content_hash": FIXTURE_HASH}
    made = [reported_result(task="region-classes", method=m, dataset=info, split="test", split_set="thirds",
                            metrics={"region_accuracy": a, "region_class_accuracy": d}, counts={"regions": 40},
                            fields={"class_set": "inst20"}, config={"protocol": "reduced"})
            for m, a, d in (("region-features-masked-windows", 0.6, 0.4), ("region-features-rgbd", 0.5, 0.45))]
    assert {r["provenance"] for r in made} == {"reported"}
    with pytest.raises(ValidationError, match="region_accuracy"):
        reported_result(task="region-classes", method="m", dataset=info, split="test",
                        metrics={"region_accuracy": 60.0})  # per cent is not a fraction
    ids = record_results(made, db=tmp_path / "lb.sqlite", datasets=datasets)
    with ResultsStore(tmp_path / "lb.sqlite", datasets=datasets) as store:
        (table,) = [t for t in compute_tables(store) if t.spec.id == "5.3"]
        assert table.group == (("class_set", "inst20"),) and len(ids) == 2
        cells = {row.labels[0]: [round(c.mean, 1) for c in row.cells] for row in table.rows}
        assert cells == {"Masked Windows [13]": [60.0, 40.0], "RGBD Features [32]": [50.0, 45.0]}
        assert [row.cells[1].best for row in table.rows] == [False, True]
        assert all(r.provenance == "reported" for r in store.results())


def test_best_is_marked_only_among_cells_over_the_same_split_sets(store):
    for method, sets in (("semantic-rgbd-sift-crf", ("s0", "s1")), ("semantic-rgb-sift-crf", ("s0",))):
        for split_set in sets:
            store.add(make_result(method, "semantic", per_image={}, split_set=split_set, class_set="nyu40",
                                  metrics={"class_accuracy": 0.5}))
    table = compute_table(TABLES_BY_ID["4.1"], store.results())
    assert not any(c.best for row in table.rows for c in row.cells if c is not None)
    assert any("No best value marked in 'CRF'" in note for note in table.notes)
    store.add(make_result("semantic-rgb-sift-crf", "semantic", per_image={}, split_set="s1", class_set="nyu40",
                          metrics={"class_accuracy": 0.4}))
    table = compute_table(TABLES_BY_ID["4.1"], store.results())
    assert [c.best for row in table.rows for c in row.cells if c is not None] == [False, True]


def test_a_yes_no_comparable_field_reads_as_words_not_true(store):
    """Table 5.2 is split by cut type: its file, anchor and label say "complete cuts", not True."""
    from nyud.leaderboard.schema import describe_field

    store.add(make_result("proposals-greedy-tree", "tree", per_image={}, cub_complete=True,
                          metrics={"weighted_cub": 0.6, "unweighted_cub": 0.5, "num_regions": 120.0}))
    (table,) = [t for t in compute_tables(store) if t.spec.id == "5.2" and not t.is_empty]
    assert (table.slug, table.group_label) == ("table-5.2-complete-cuts", "complete cuts")
    assert describe_field("cub_complete", False) == "incomplete cuts"
    assert describe_field("class_set", None) == "class set not stated"


def test_a_reduced_protocol_and_a_partial_split_set_run_are_never_shown_as_the_full_protocol(store):
    """Results carrying config.protocol (nyud baseline fit --set/--frames, nyud reproduce --set)
    are marked, kept out of the full-protocol cells and their best marks; a multi-split table
    run on some of its protocol's split sets says "n of 10"."""
    from nyud.leaderboard.site import entry_groups

    note = "reduced/changed: work_scale=0.25 (protocol 1.0)"
    store.add(semantic("semantic-rgb-sift-srgb-unary", 0.40, "random_00"))
    store.add(semantic("semantic-rgb-sift-srgb-unary", 0.90, "random_01", config={"protocol": note},
                       scored_at="2026-02-01T00:00:00Z"))          # newer, but reduced: not mixed in
    store.add(semantic("semantic-rgb-sift-srgb-crf", 0.95, "random_00", config={"protocol": note}))
    store.add(semantic("semantic-rgb-sift-unary", 0.30, "random_00"))
    table = compute_table(TABLES_BY_ID["4.1"], store.results(), dataset="fixture@1.0.0")
    first, second = table.rows
    unary, crf = first.cells
    assert (unary.mean, unary.n, unary.reduced) == (pytest.approx(40.0), 1, ())
    assert crf.reduced == (note,) and crf.mean == pytest.approx(95.0)
    # the reduced 95.0 is the only CRF cell; the best unary is 40.0 among full-protocol cells
    assert unary.best and not second.cells[0].best
    text = render.markdown(table)
    assert "| RGB-SIFT (S_RGB) | **40.0** | 95.0 † |" in text
    assert "REDUCED/CHANGED PROTOCOL" in text and note in text
    assert "n = 1 of the protocol's 10 (PARTIAL PROTOCOL)" in text and "PARTIAL PROTOCOL: the protocol averages 10" in text
    frame = render.dataframe(table)
    assert frame.loc[0, "protocol"] == note and frame.loc[1, "protocol"] == "full"
    # the page ranks a reduced protocol apart and names it; a partial split-set run says so
    labels = [label for (_, _, label), _ in entry_groups(store.results(), "semantic")]
    assert any("REDUCED/CHANGED PROTOCOL" in label for label in labels)
    assert all("PARTIAL PROTOCOL: 1 of its 10 split sets" in label for label in labels)
    # a table outside the multi-split protocols never says "of the protocol's"
    store.add(make_result("support-lp", "support"))
    (t73,) = [t for t in compute_tables(store) if t.spec.id == "7.3"]
    assert "of the protocol's" not in render.markdown(t73) and "PARTIAL" not in render.markdown(t73)
