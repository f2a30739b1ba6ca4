"""The thesis's published numbers (``thesis_numbers.json``), to show *beside* ours.

The data file holds exactly the printed values, as strings, keyed by table id, row and column
(the row and column names of :data:`nyud.leaderboard.tables.TABLES`), with the dataset they were
measured on (NYU Depth V1 for Tables 4.1–4.3, NYU Depth V2 for the others), the protocol, the
line of the thesis text, and the thesis's own inconsistencies where a number is printed twice.
Tables and pages show them as separate rows marked "reported in the thesis"; they are never
averaged, bolded or ranked together with results measured by nyud.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from functools import lru_cache
from importlib import resources

REPORTED = "reported in the thesis"
_NUMBER = re.compile(r"^\s*(-?\d+(?:\.\d+)?)(?:\s*±\s*(\d+(?:\.\d+)?))?\s*$")


@dataclass(frozen=True)
class ThesisValue:
    """One printed value: the text as printed, and its mean (and ± spread) as numbers."""

    text: str
    mean: float
    std: float | None = None


@dataclass(frozen=True)
class ThesisTable:
    """The printed numbers of one thesis table (or the note that it is a plot only)."""

    id: str
    dataset: str
    printed_as: str
    line: int
    protocol: str
    rows: dict[str, dict[str, ThesisValue]] = field(default_factory=dict)
    printed_labels: dict[str, str] = field(default_factory=dict)
    plot_only: bool = False
    inconsistencies: tuple[str, ...] = ()

    @property
    def label(self) -> str:
        """``"reported in the thesis (NYU Depth V2, Table 7.3)"``."""
        return f"{REPORTED} ({self.dataset}, {self.printed_as})"

    def value(self, row_labels: tuple[str, ...] | str, column: str) -> ThesisValue | None:
        return self.rows.get(row_key(row_labels), {}).get(column)


def row_key(labels: tuple[str, ...] | str) -> str:
    """The data file's row key of a table row: its labels joined by ``" / "``."""
    return labels if isinstance(labels, str) else " / ".join(labels)


def parse_value(text: str) -> ThesisValue:
    """``"40.9 ± 3.0"`` -> ``ThesisValue("40.9 ± 3.0", 40.9, 3.0)``; ``ValueError`` if not a number."""
    match = _NUMBER.match(text)
    if match is None:
        raise ValueError(f"not a printed number: {text!r}")
    return ThesisValue(text, float(match.group(1)), None if match.group(2) is None else float(match.group(2)))


@lru_cache(maxsize=1)
def thesis_tables() -> dict[str, ThesisTable]:
    """Every table of the data file, by table id."""
    data = json.loads(resources.files("nyud.leaderboard").joinpath("thesis_numbers.json")
                      .read_text(encoding="utf-8"))
    notes: dict[str, list[str]] = {}
    for item in data["inconsistencies"]:
        for table_id in item["tables"]:
            notes.setdefault(table_id, []).append(item["text"])
    out = {}
    for table_id, table in data["tables"].items():
        rows, printed = {}, {}
        for key, values in table["rows"].items():
            if "printed_label" in values:
                printed[key] = values["printed_label"]
            rows[key] = {column: parse_value(text) for column, text in values.items()
                         if column != "printed_label"}
        out[table_id] = ThesisTable(table_id, table["dataset"], table["printed_as"], int(table["line"]),
                                    table["protocol"], rows, printed, bool(table.get("plot_only")),
                                    tuple(notes.get(table_id, ())))
    return out


def thesis_table(table_id: str) -> ThesisTable | None:
    return thesis_tables().get(table_id)
