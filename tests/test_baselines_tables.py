"""`python -m nyud.baselines.tables`: optional result fields and broken files."""

from __future__ import annotations

import json

import pytest

from nyud.baselines.tables import main as tables_main
from nyud.baselines.tables import render
from nyud.errors import InputFormatError


def _result(tmp_path, method="support-lp", **fields):
    record = {"method": method.split(".")[0], "metrics": {"support_type_agnostic": 0.5, "support_type_aware": 0.25},
              "dataset": {"name": "toy", "version": "1.0.0"}, "split": "test", **fields}
    (tmp_path / f"{method}.json").write_text(json.dumps(record))


def test_split_set_is_optional_and_defaults_to_default(tmp_path):
    _result(tmp_path)  # no split_set: the schema allows it
    text = render(tmp_path)
    assert "toy@1.0.0 (default/test)" in text and "| Energy Min (LP) | 50.0 | 25.0 | — | — |" in text


def test_broken_result_json_names_the_file(tmp_path, capsys):
    (tmp_path / "support-lp.json").write_text('{"method": "support-lp", "metrics": {')
    with pytest.raises(InputFormatError) as info:
        render(tmp_path)
    assert info.value.path == str(tmp_path / "support-lp.json") and "not valid JSON" in str(info.value)
    assert tables_main([str(tmp_path)]) == 2
    assert "support-lp.json" in capsys.readouterr().err


@pytest.mark.parametrize(("content", "field"), [("[]", None), ('{"metrics": {}}', "dataset"),
                                                 ('{"dataset": {}, "metrics": [1]}', "metrics")])
def test_result_of_the_wrong_shape_names_file_and_field(tmp_path, content, field):
    (tmp_path / "support-lp.json").write_text(content)
    with pytest.raises(InputFormatError) as info:
        render(tmp_path)
    assert info.value.path == str(tmp_path / "support-lp.json") and info.value.field == field


@pytest.mark.parametrize(("content", "field"), [("{oops", None), ('{"frames": {}}', "summary")])
def test_broken_diagnostics_names_the_file(tmp_path, content, field):
    _result(tmp_path, split_set="default")
    (tmp_path / "support-lp.diagnostics.json").write_text(content)
    with pytest.raises(InputFormatError) as info:
        render(tmp_path)
    assert info.value.path == str(tmp_path / "support-lp.diagnostics.json") and info.value.field == field


def test_segmentation_columns_and_one_dataset_split_and_region_source(tmp_path):
    _result(tmp_path)
    _result(tmp_path, method="support-lp.segmentation", regions="segmentation",
            metrics={"support_type_agnostic": 0.4, "support_type_aware": 0.2})
    text = render(tmp_path, ("demo protocol: 64 atoms",))
    assert "| Energy Min (LP) | 50.0 | 25.0 | 40.0 | 20.0 |" in text
    assert "- demo protocol: 64 atoms" in text
    assert "The thesis prints this table as Figure 7.3." in text          # Table 7.4's caption
    assert "| Energy Min (LP) | 75.9 | 72.6 | 55.1 | 54.5 |" in text      # reported in the thesis
    # a segmentation result under the ground-truth file name, another split, another dataset
    _result(tmp_path, method="support-classifier", regions="segmentation")
    with pytest.raises(InputFormatError) as info:
        render(tmp_path)
    assert info.value.field == "regions" and info.value.path.endswith("support-classifier.json")
    _result(tmp_path, method="support-classifier", split="train")
    with pytest.raises(InputFormatError) as info:
        render(tmp_path)
    assert info.value.field == "split"
    _result(tmp_path, method="support-classifier", dataset={"name": "toy", "version": "2.0.0"})
    with pytest.raises(InputFormatError) as info:
        render(tmp_path)
    assert info.value.field == "dataset"
