"""End to end with the real parts: dataset store -> nyud score --record -> tables and page."""

from __future__ import annotations

import json

import pytest
from test_leaderboard_fixtures import make_tiny_store

from nyud.cli import main
from nyud.leaderboard.store import ResultsStore


@pytest.fixture
def tiny_dataset(tmp_path):
    make_tiny_store(tmp_path / "datasets")
    return tmp_path / "datasets"


def _submission(folder, method, rows):
    folder.mkdir()
    (folder / "manifest.json").write_text(json.dumps({
        "method": method, "task": "support", "dataset": "tiny@1.0.0", "split": "test",
        "split_set": "default", "config": {}}))
    (folder / "support.json").write_text(json.dumps({"room_0001/d-1.0-1": rows}))


def test_score_record_then_tables_and_page(tiny_dataset, tmp_path, capsys):
    db = tmp_path / "lb.sqlite"
    # region ids of region_map: 1 floor, 2 table, 3 cup
    _submission(tmp_path / "lp", "support-lp", [[1, 0, 0], [2, 1, 1], [3, 2, 1]])
    _submission(tmp_path / "rules", "support-image-plane-rules", [[1, 0, 0], [2, 1, 1], [3, 1, 2]])
    for name in ("lp", "rules"):
        assert main(["--quiet", "score", str(tmp_path / name), "--record", "--db", str(db),
                     "--store", str(tiny_dataset), "-o", str(tmp_path / f"{name}.json")]) == 0
    recorded = {m: json.loads((tmp_path / f"{m}.json").read_text())["metrics"] for m in ("lp", "rules")}
    with ResultsStore(db, datasets=tiny_dataset) as store:
        assert [r.method for r in store.results()] == ["support-lp", "support-image-plane-rules"]
    capsys.readouterr()
    assert main(["--quiet", "leaderboard", "html", "--db", str(db), "-o", str(tmp_path / "site"),
                 "--store", str(tiny_dataset)]) == 0
    # the dataset page, its statistics computed in the plots' map and read back from their cache
    assert "tiny@1.0.0" in (tmp_path / "site" / "dataset-tiny@1.0.0.html").read_text()
    stats = json.loads((tmp_path / "site" / "datasets" / "tiny@1.0.0" / "stats.json").read_text())
    assert stats["dataset"] == "tiny@1.0.0"
    table = (tmp_path / "site" / "tables" / "tiny@1.0.0" / "table-7.3.md").read_text()
    lp = recorded["lp"]
    rules = recorded["rules"]
    assert (f"| Energy Min (LP) | **{lp['support_type_agnostic'] * 100:.1f}** | "
            f"**{lp['support_type_aware'] * 100:.1f}** | — | — |") in table
    assert f"| Image Plane Rules | {rules['support_type_agnostic'] * 100:.1f} |" in table
    assert "No results yet for: support-structure-class-rules, support-classifier." in table
    page = (tmp_path / "site" / "task-support.html").read_text()
    # rows link to the method page's anchor of their result (method-NAME.html#result-ID)
    assert 'href="method-support-lp.html#result-' in page and "tiny@1.0.0" in page
    # each method's predictions are drawn on the fixed test frames (leaderboard/drawings.py)
    drawn = tmp_path / "site" / "plots" / "tiny@1.0.0" / "drawings" / "support-lp"
    assert (drawn / "support-arrows-room_0001__d-1.0-1.png").is_file()
    # re-recording the very same result file is idempotent
    assert main(["leaderboard", "add", str(tmp_path / "lp.json"), "--db", str(db), "--store", str(tiny_dataset)]) == 0
    assert capsys.readouterr().out.splitlines()[-1].startswith("1\tsupport-lp\t")
