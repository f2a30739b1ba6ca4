"""The thesis-numbers data file holds exactly the printed values, and tables show them apart."""

from __future__ import annotations

import re

import pytest
from conftest import SHARED

from nyud.leaderboard import render
from nyud.leaderboard.tables import TABLES, TABLES_BY_ID, compute_table
from nyud.leaderboard.thesis import parse_value, thesis_tables

THESIS = SHARED / "docs" / "thesis" / "000_51d670bd6b991bfc.txt"


@pytest.fixture(scope="module")
def thesis_lines():
    if not THESIS.is_file():
        pytest.fail(f"thesis text not found at {THESIS}")
    return THESIS.read_text(encoding="utf-8").splitlines()


def _numbers(line: str) -> list[str]:
    """The printed value cells of a tab-separated thesis table line (LaTeX bold and $ removed)."""
    cells = [re.sub(r"\\textbf\{([^}]*)\}", r"\1", cell).replace("$", "").replace("\\pm", "±")
             for cell in line.split("\t")]
    cells = [re.sub(r"\s+", " ", cell).strip() for cell in cells]
    return [cell for cell in cells if re.fullmatch(r"\d+\.\d+(?: ± \d+\.\d+)?", cell)]


def test_every_value_is_printed_on_the_tables_lines(thesis_lines):
    for table_id, table in thesis_tables().items():
        if table.plot_only:
            assert not table.rows
            continue
        # the table's rows are the lines starting at `line`, in the order of the data file
        block = thesis_lines[table.line - 1: table.line - 1 + len(table.rows)]
        for (key, values), line in zip(table.rows.items(), block):
            label = table.printed_labels.get(key, key.split(" / ")[-1])
            assert label.split(" ")[0] in line.replace("$", ""), (table_id, key, line)
            assert [v.text for v in values.values()] == _numbers(line), (table_id, key, line)


#: rows of ours that the thesis's table does not have (never given thesis numbers)
OURS_ONLY = {
    "8.1": {"Visible cells only (no completion)", "Support-surface extrusion (ours, after Guo and Hoiem)",
            "Support-surface scores (ours), at our method's FPR"},
    "5.2": {"Depth / Greedy tree, depth features (nyud)", "RGB+D / UCM tree on nyud's RGB-D boundaries",
            "RGB+D + GT / Biased UCM tree (oracle)", "GT / Height-1 ground-truth tree (oracle)"},
}


def test_rows_and_columns_are_the_tables_and_datasets_are_named():
    tables = thesis_tables()
    assert {spec.id for spec in TABLES} | {"8.4"} == set(tables)
    for spec in TABLES:
        thesis = tables[spec.id]
        ours = {" / ".join(row.labels) for row in spec.rows}
        assert set(thesis.rows) == (ours | {" / ".join(r) for r in spec.thesis_only_rows}) - OURS_ONLY.get(
            spec.id, set()), spec.id
        assert {c for values in thesis.rows.values() for c in values} <= {c.title for c in spec.columns}
        assert thesis.dataset == ("NYU Depth V1" if spec.id in ("4.1", "4.2", "4.3") else "NYU Depth V2")
    assert tables["8.4"].plot_only and tables["7.4"].printed_as == "Figure 7.3"


def test_the_printed_twice_inconsistencies_are_noted():
    notes = {k: " ".join(t.inconsistencies) for k, t in thesis_tables().items()}
    assert "47.3" in notes["6.5"] and "50.5" in notes["6.5"] and "47.4" in notes["6.3"]
    assert "40.4 / 43.3" in notes["4.2"] and "2.9" in notes["4.3"]
    assert "14.9" in notes["7.3"] and "13.1" in notes["7.3"] and "Figure 7.3" in notes["7.4"]
    assert "only as a plot" in notes["8.4"]


def test_parse_value():
    value = parse_value("40.9 ± 3.0")
    assert (value.text, value.mean, value.std) == ("40.9 ± 3.0", 40.9, 3.0)
    assert parse_value("62.6").std is None
    with pytest.raises(ValueError):
        parse_value("n/a")


def test_thesis_rows_are_never_ranked_with_ours():
    import tempfile
    from pathlib import Path

    from test_leaderboard_fixtures import FakeDatasetStore, make_result

    from nyud.leaderboard.store import ResultsStore

    # our best row is bold; the thesis rows (all higher here) are apart and never bold
    with tempfile.TemporaryDirectory() as tmp, ResultsStore(Path(tmp) / "lb.sqlite",
                                                            datasets=FakeDatasetStore()) as db:
        db.add(make_result("support-lp", metrics={"support_type_agnostic": 0.5, "support_type_aware": 0.4}))
        db.add(make_result("support-classifier", metrics={"support_type_agnostic": 0.3, "support_type_aware": 0.2}))
        results = db.results()
    table = compute_table(TABLES_BY_ID["7.3"], results, dataset="fixture@1.0.0")
    text = render.markdown(table)
    ours, thesis = text.split("**Reported in the thesis")
    assert "**50.0**" in ours and "| Energy Min (LP) | 75.9 | 72.6 | 55.1 | 54.5 |" in thesis
    assert "**" not in thesis.split("\n", 1)[1]  # no bold among the thesis rows
    latex = render.latex(table)
    assert r"\emph{Reported in the thesis (NYU Depth V2, Table 7.3)}" in latex
    csv = render.csv(table)
    assert "nyud on fixture@1.0.0" in csv and "reported in the thesis (NYU Depth V2, Table 7.3)" in csv

