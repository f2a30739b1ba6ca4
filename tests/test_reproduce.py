"""`nyud reproduce`: protocols by table, content-hash resume, and the real-data path
(`--dataset`) on a small official-layout .mat written by `nyud export` and read back by
`nyud import nyu-mat`."""

from __future__ import annotations

import json

import pytest
from store_fixtures import fill_version, make_frame

from nyud.baselines import registry
from nyud.cli import main
from nyud.reproduce import (
    PRESETS,
    Job,
    hash_tree,
    plan_jobs,
    protocol_for,
    reproduce,
    split_sets_for,
)
from tests.baseline_fixtures import ConstantStructure


def test_protocol_is_keyed_by_the_leaderboard_table():
    assert protocol_for("semantic-rgbd-sift-3d-prior-crf").split_sets == "random_*"      # Table 4.2/4.3
    assert protocol_for("semantic-rgb-sift-srgb-unary").name == "random-60-40"          # Table 4.1
    assert protocol_for("region-features-masked-windows").split_sets == "thirds"        # Table 5.3
    assert protocol_for("extent-ccrf").split_sets == "shapes"                           # Figure 8.4
    assert protocol_for("support-lp").split_sets == "default"                           # Table 7.3
    assert protocol_for("some-new-method").split_sets == "default"


def test_split_sets_and_the_fallback_is_said():
    available = ["default", "thirds", "random_00", "random_01"]
    assert split_sets_for(protocol_for("semantic-rgbd-sift-crf"), available) == (["random_00", "random_01"], None)
    chosen, note = split_sets_for(protocol_for("extent-ccrf"), available)
    assert chosen == ["default"] and "no split set 'shapes'" in note
    splits = {"default": {"train": [], "test": ["a"]}, "random_00": {"train": [], "test": ["a"]}}
    jobs, notes = plan_jobs([("semantic-rgbd-sift-crf", "semantic"), ("support-lp", "support")], splits)
    assert jobs == [Job("semantic-rgbd-sift-crf", "semantic", "random_00", "random-60-40"),
                    Job("support-lp", "support", "default", "default")] and notes == []


def test_presets():
    assert PRESETS["benchmark"].random_splits == 10 and PRESETS["benchmark"].reduced is None
    assert PRESETS["benchmark"].scenes == 150 and PRESETS["demo"].scenes == 12
    from nyud.reproduce import Preset

    assert "2 of the thesis's 10 random" in Preset("small", scenes=3, random_splits=2).reduced
    assert [s["name"] for s in PRESETS["demo"].splits["sets"]] == ["default", "thirds", "random"]


def test_hash_tree_is_by_content(tmp_path):
    (tmp_path / "a").mkdir()
    (tmp_path / "a" / "x.bin").write_bytes(b"12")
    first = hash_tree(tmp_path / "a")
    (tmp_path / "a" / "x.bin").write_bytes(b"13")
    assert hash_tree(tmp_path / "a") != first
    (tmp_path / "a" / "x.bin").write_bytes(b"12")
    assert hash_tree(tmp_path / "a") == first and hash_tree(tmp_path / "none") == "missing"


class _Entry:
    def __init__(self, cls):
        self.cls = cls

    def load(self):
        return self.cls


@pytest.fixture
def official_layout_store(tmp_path):
    """A tiny dataset exported as nyu_depth_v2_labeled.mat + splits.mat and imported back, as a
    user would import the official files."""
    from nyud.store import DatasetStore

    made = DatasetStore(tmp_path / "made")
    with made.create("tiny", "1.0.0", names=("wall", "floor", "table", "cup"),
                     camera=None) as writer:
        ids = fill_version(writer, n=4)
        # scene-disjoint, as the official split is
        writer.set_splits({"default": {"train": [i for i in ids if i.startswith("bedroom")],
                                       "test": [i for i in ids if i.startswith("kitchen")]}})
    assert make_frame(0).frame_id in ids
    export = tmp_path / "export"
    assert main(["--quiet", "export", "tiny@1.0.0", "--format", "nyu-mat", "-o", str(export),
                 "--store", str(tmp_path / "made")]) == 0
    store = tmp_path / "store"
    assert main(["--quiet", "import", "nyu-mat", str(export / "nyu_depth_v2_labeled.mat"), "--name", "nyu",
                 "--version", "1.0.0", "--splits", str(export / "splits.mat"), "--store", str(store)]) == 0
    return store


def test_reproduce_an_imported_dataset_and_resume(official_layout_store, tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(registry, "_targets", lambda: {"constant-structure": _Entry(ConstantStructure)})
    out = tmp_path / "out"
    run = reproduce(out, dataset="nyu@1.0.0", store_root=official_layout_store, log=lambda line: None)
    assert run.failed == [] and run.notes == []
    result = json.loads((out / "results" / "constant-structure.json").read_text())
    assert result["dataset"]["name"] == "nyu" and result["split_set"] == "default"
    assert result["metrics"]["structure_accuracy"] is not None
    assert (out / "leaderboard" / "index.html").is_file()
    assert (out / "leaderboard" / "tables" / "nyu@1.0.0" / "table-7.4.md").is_file()
    summary = json.loads((out / "reproduce-summary.json").read_text())
    assert summary["dataset"] == "nyu@1.0.0" and "total" in summary["timings_s"]

    # unchanged inputs: every step is skipped
    again = reproduce(out, dataset="nyu@1.0.0", store_root=official_layout_store, log=lambda line: None)
    assert again.skipped == ["baseline constant-structure"] and "baseline constant-structure" not in again.timings

    # an output that no longer hashes to what was recorded is made again
    (out / "results" / "constant-structure.json").write_text("{}")
    third = reproduce(out, dataset="nyu@1.0.0", store_root=official_layout_store, log=lambda line: None)
    assert third.skipped == [] and "baseline constant-structure" in third.timings
    assert json.loads((out / "results" / "constant-structure.json").read_text())["method"] == "constant-structure"


def test_cli_refuses_a_missing_dataset_version(tmp_path, capsys):
    code = main(["reproduce", "--dataset", "nope@1.0.0", "--store", str(tmp_path / "empty"),
                 "-o", str(tmp_path / "out")])
    assert code == 2 and "nope" in capsys.readouterr().err
