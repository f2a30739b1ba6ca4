"""Render computed tables (:class:`nyud.leaderboard.tables.Table`) as Markdown, LaTeX and CSV.

Pure functions from a table to text. Values are shown with one decimal, as in the thesis;
``mean ± std`` where the table reports spread (over split sets, or over images for per-image
columns); the best value of a column in bold; "—" for a missing cell. The CSV keeps the numbers
unformatted (mean, and std/n columns where the table has them) for further processing.
"""

from __future__ import annotations

import io
from collections.abc import Sequence

from nyud.leaderboard.tables import REDUCED_MARK, Cell, ColumnSpec, Table

MISSING = "—"


def _has_spread(table: Table, column: ColumnSpec) -> bool:
    return table.spec.show_std or column.per_image


def split_set_count(cell: Cell) -> int:
    """How many split sets a cell averages (1 for a cell of one result)."""
    return max(1, len(cell.split_sets))


def uniform_split_sets(table: Table) -> int | None:
    """The number of split sets every filled cell averages, or ``None`` when they differ."""
    counts = {split_set_count(c) for row in table.rows for c in row.cells if c is not None}
    return counts.pop() if len(counts) == 1 else None


def split_set_note(table: Table) -> str | None:
    """One sentence saying over how many split sets the cells are averaged and what ± is."""
    if not table.rows:
        return None
    per_image = any(column.per_image for column in table.spec.columns)
    images = " (per-image columns: ± over the images)" if per_image else ""
    k = uniform_split_sets(table)
    full = table.spec.protocol_split_sets
    # a partial protocol is said in the same sentence: "n = 1 of the protocol's 10"
    of = "" if full <= 1 else (f" of the protocol's {full}" + (" (PARTIAL PROTOCOL)" if k is not None and k < full
                                                                else ""))
    if k == 1:
        return f"Every cell is one split set (n = 1{of}): no spread over split sets{images}."
    if k is not None:
        return (f"Every cell is the mean over n = {k}{of} split sets; ± is the sample standard "
                f"deviation over them{images}.")
    return ("Cells average different numbers of split sets, given as (n = ...) in each cell"
            + (f", of the protocol's {full}" if full > 1 else "")
            + f"; ± is the sample standard deviation over them{images}.")


def format_cell(table: Table, column: ColumnSpec, cell: Cell | None, *, pm: str = " ± ") -> str:
    """``"43.4 ± 3.3"``, ``"43.4"`` or ``"—"`` (no emphasis); ``" (n = 2)"`` added when the
    table's cells average different numbers of split sets (:func:`split_set_note`)."""
    if cell is None:
        return MISSING
    text = f"{cell.mean:.1f}"
    if cell.std is not None and (column.per_image or split_set_count(cell) > 1):
        text += f"{pm}{cell.std:.1f}"
    if uniform_split_sets(table) is None:
        text += f" (n = {split_set_count(cell)})"
    if cell.reduced:   # a reduced/changed protocol: said in the table's notes
        text += f" {REDUCED_MARK}"
    return text


def _heading(table: Table) -> str:
    group = f" ({table.group_label})" if getattr(table, "group", ()) else ""
    return f"Table {table.spec.id}: {table.spec.title}{group}"


def _provenance(table: Table) -> str:
    where = f"dataset {table.dataset}" if table.dataset else "no dataset"
    if table.dataset_hash:
        where += f" (content hash {table.dataset_hash})"
    return f"{where}, split {table.split}; thesis section {table.spec.section}."


def _md_escape(text: str) -> str:
    return text.replace("|", "\\|")


def markdown(table: Table, *, level: int = 3) -> str:
    """A GitHub-flavoured Markdown table with its heading, caption and notes."""
    spec = table.spec
    out = [f"{'#' * level} {_heading(table)}", "", spec.caption, "", f"On {_provenance(table)}", ""]
    if (sets := split_set_note(table)) is not None:
        out += [sets, ""]
    if table.rows:
        headers = list(spec.label_headers) + [column.title for column in spec.columns]
        out.append("| " + " | ".join(_md_escape(h) for h in headers) + " |")
        out.append("|" + "---|" * len(spec.label_headers) + "---:|" * len(spec.columns))
        for row in table.rows:
            values = []
            for column, cell in zip(spec.columns, row.cells):
                text = format_cell(table, column, cell)
                values.append(f"**{text}**" if cell is not None and cell.best else text)
            out.append("| " + " | ".join([_md_escape(x) for x in row.labels] + values) + " |")
    else:
        out.append("*No results for this table yet.*")
    if table.notes:
        out.append("")
        out.extend(f"- Note: {note}" for note in table.notes)
    out.extend(_markdown_thesis(table))
    return "\n".join(out) + "\n"


def thesis_heading(table: Table) -> str:
    """The line that introduces a table's thesis rows."""
    thesis = table.thesis
    return (f"Reported in the thesis ({thesis.printed_as}, measured on {thesis.dataset} by the "
            f"thesis's authors; {thesis.protocol}). Not measured by nyud, not ranked or averaged "
            "with the rows above.")


def _markdown_thesis(table: Table) -> list[str]:
    thesis = table.thesis
    if thesis is None:
        return []
    out = [""]
    if thesis.plot_only:
        out.append(f"*{thesis.printed_as} of the thesis gives these numbers only as a plot "
                   f"({thesis.protocol}); there are no printed values to show.*")
    rows = table.thesis_rows()
    if rows:
        spec = table.spec
        out += [f"**{thesis_heading(table)}**", ""]
        headers = list(spec.label_headers) + [column.title for column in spec.columns]
        out.append("| " + " | ".join(_md_escape(h) for h in headers) + " |")
        out.append("|" + "---|" * len(spec.label_headers) + "---:|" * len(spec.columns))
        for labels, values in rows:
            cells = [_md_escape(x) for x in labels] + [MISSING if v is None else v.text for v in values]
            out.append("| " + " | ".join(cells) + " |")
    if thesis.inconsistencies:
        out.append("")
        out.extend(f"- Thesis note: {text}" for text in thesis.inconsistencies)
    return out


_LATEX_SPECIAL = {"\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#",
                  "_": r"\_", "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}",
                  "^": r"\textasciicircum{}", "±": r"$\pm$", "—": "---"}


def latex_escape(text: str) -> str:
    return "".join(_LATEX_SPECIAL.get(char, char) for char in text)


def latex(table: Table) -> str:
    """A booktabs ``table`` environment; grouped columns get a ``\\multicolumn`` header."""
    spec = table.spec
    n_labels = len(spec.label_headers)
    lines = [r"% generated by nyud leaderboard tables; needs \usepackage{booktabs}",
             r"\begin{table}[ht]", r"\centering",
             r"\begin{tabular}{" + "l" * n_labels + "r" * len(spec.columns) + "}", r"\toprule"]
    if any(column.group for column in spec.columns):
        spans: list[tuple[str, int]] = []
        for column in spec.columns:
            if spans and spans[-1][0] == column.group:
                spans[-1] = (column.group, spans[-1][1] + 1)
            else:
                spans.append((column.group, 1))
        cells, rules, start = [""] * n_labels, [], n_labels + 1
        for group, width in spans:
            cells.append(rf"\multicolumn{{{width}}}{{c}}{{{latex_escape(group)}}}" if group else "")
            if group:
                rules.append(rf"\cmidrule(lr){{{start}-{start + width - 1}}}")
            start += width
        lines.append(" & ".join(cells) + r" \\")
        lines.append(" ".join(rules))
    headers = list(spec.label_headers) + [column.header for column in spec.columns]
    lines.append(" & ".join(latex_escape(h) for h in headers) + r" \\")
    lines.append(r"\midrule")
    for row in table.rows:
        values = []
        for column, cell in zip(spec.columns, row.cells):
            text = latex_escape(format_cell(table, column, cell))
            values.append(rf"\textbf{{{text}}}" if cell is not None and cell.best else text)
        lines.append(" & ".join([latex_escape(x) for x in row.labels] + values) + r" \\")
    if not table.rows:
        lines.append(rf"\multicolumn{{{n_labels + len(spec.columns)}}}{{c}}{{no results yet}} \\")
    thesis_rows = table.thesis_rows()
    if thesis_rows:
        lines.append(r"\midrule")
        lines.append(rf"\multicolumn{{{n_labels + len(spec.columns)}}}{{l}}{{\emph{{"
                     + latex_escape(f"Reported in the thesis ({table.thesis.dataset}, {table.thesis.printed_as})")
                     + r"}} \\")
        for labels, values in thesis_rows:
            cells = [latex_escape(x) for x in labels]
            cells += [latex_escape(MISSING if v is None else v.text) for v in values]
            lines.append(" & ".join(cells) + r" \\")
    lines += [r"\bottomrule", r"\end{tabular}"]
    caption = f"{spec.title}. {spec.caption} On {_provenance(table)}"
    if (sets := split_set_note(table)) is not None:
        caption += " " + sets
    if table.notes:
        caption += " " + " ".join(table.notes)
    if thesis_rows:
        caption += " " + thesis_heading(table)
    if table.thesis is not None and table.thesis.inconsistencies:
        caption += " " + " ".join(table.thesis.inconsistencies)
    lines += [rf"\caption{{{latex_escape(caption)}}}",
              rf"\label{{tab:nyud-{spec.id.replace('.', '-')}}}", r"\end{table}"]
    return "\n".join(lines) + "\n"


def dataframe(table: Table):
    """The table as a pandas DataFrame of numbers (mean; std and n where reported)."""
    import pandas as pd

    spec = table.spec
    records = []
    ours = f"nyud on {table.dataset}" if table.dataset else "nyud"
    for row in table.rows:
        record: dict = {"source": ours, **dict(zip(spec.label_headers, row.labels))}
        for column, cell in zip(spec.columns, row.cells):
            record[column.title] = None if cell is None else round(cell.mean, 6)
            record[f"{column.title} split sets"] = None if cell is None else split_set_count(cell)
            if _has_spread(table, column):
                record[f"{column.title} std"] = None if cell is None or cell.std is None else round(cell.std, 6)
                record[f"{column.title} n"] = None if cell is None else cell.n
        changes = dict.fromkeys(note for cell in row.cells if cell is not None for note in cell.reduced)
        # "full", or what the row's results changed from the protocol (their config.protocol)
        record["protocol"] = " | ".join(changes) if changes else "full"
        record["methods"] = " ".join(dict.fromkeys(row.methods))
        records.append(record)
    for labels, values in table.thesis_rows():
        record = {"source": table.thesis.label, **dict(zip(spec.label_headers, labels))}
        for column, value in zip(spec.columns, values):
            record[column.title] = None if value is None else value.mean
            record[f"{column.title} split sets"] = None
            if _has_spread(table, column):
                record[f"{column.title} std"] = None if value is None else value.std
                record[f"{column.title} n"] = None
        record["protocol"] = None
        record["methods"] = ""
        records.append(record)
    columns = ["source", *spec.label_headers]
    for column in spec.columns:
        columns += [column.title, f"{column.title} split sets"]
        if _has_spread(table, column):
            columns += [f"{column.title} std", f"{column.title} n"]
    columns += ["protocol", "methods"]
    frame = pd.DataFrame.from_records(records, columns=columns)
    for column in frame.columns:
        if column.endswith((" n", " split sets")):
            frame[column] = frame[column].astype("Int64")
    return frame


def csv(table: Table) -> str:
    """CSV of :func:`dataframe` (empty cells where a value is missing)."""
    buffer = io.StringIO()
    dataframe(table).to_csv(buffer, index=False, lineterminator="\n")
    return buffer.getvalue()


def markdown_document(tables: Sequence[Table]) -> str:
    """Every table of one dataset version in one Markdown page."""
    dataset = tables[0].dataset if tables else None
    head = [f"# Benchmark tables on {dataset}" if dataset else "# Benchmark tables", "",
            "Regenerated by `nyud leaderboard tables` from the results store; the numbering is "
            "the thesis's. Rows without results are left out and named in the notes.", ""]
    return "\n".join(head) + "\n".join(markdown(table, level=2) for table in tables)


def index_document(by_dataset: dict, notes: Sequence[str]) -> str:
    lines = ["# Benchmark tables", "", "Written by `nyud leaderboard tables`.", ""]
    for name_version, tables in by_dataset.items():
        filled = [t.spec.id for t in tables if not t.is_empty]
        lines.append(f"- [{name_version}]({name_version}/tables.md): tables with results: "
                     f"{', '.join(filled) or 'none'}")
    if notes:
        lines.append("")
        lines.extend(f"- Note: {note}" for note in notes)
    return "\n".join(lines) + "\n"
