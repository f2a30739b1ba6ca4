"""Thesis Tables 7.3 and 7.4 from a folder of ``nyud score`` results: a view of the leaderboard's.

``python -m nyud.baselines.tables RESULTS_DIR [-o TABLE.md] [--note TEXT ...]`` reads the
support/structure baselines' results, ``<method>.json`` (ground-truth regions) and
``<method>.segmentation.json`` (the method run on a segmentation; ``nyud baseline predict
--segmentation``), and renders them with the leaderboard's canonical table specs and renderer
(:data:`nyud.leaderboard.tables.TABLES_BY_ID` ``"7.3"``/``"7.4"``,
:func:`nyud.leaderboard.render.markdown`): one definition of the tables, their four columns and
the thesis's printed numbers (shown beside ours, never ranked with them). Where present,
``<method>[.segmentation].diagnostics.json`` adds the LP's tightness.

Every result must come from one dataset version, split and split set, and each file from the
region source its name says; otherwise (or for a file that is not valid JSON or lacks a field
read here) an :class:`~nyud.errors.InputFormatError` names the file and the field.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from nyud.errors import InputFormatError, NyudError

SUPPORT_METHODS = ("support-image-plane-rules", "support-structure-class-rules", "support-classifier",
                   "support-lp")
STRUCTURE_METHODS = ("structure-classifier", "structure-lp")
#: result file suffix -> the region source its results must state
SOURCES = {"": "ground_truth", ".segmentation": "segmentation"}


def _read_json(path: Path) -> dict:
    """A JSON object from ``path``; :class:`~nyud.errors.InputFormatError` naming it otherwise."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise InputFormatError(f"not valid JSON (line {exc.lineno}, column {exc.colno}: {exc.msg})",
                               path=path) from None
    except UnicodeDecodeError as exc:
        raise InputFormatError(f"not UTF-8 text ({exc.reason})", path=path) from None
    except RecursionError:
        raise InputFormatError("not valid JSON (nested too deeply)", path=path) from None
    if not isinstance(data, dict):
        raise InputFormatError("not a JSON object", path=path, expected="object", got=type(data).__name__)
    return data


def _section(data: dict, path: Path, key: str, default: dict | None = None) -> dict:
    value = data.get(key, default)
    if not isinstance(value, dict):
        raise InputFormatError("expected a JSON object", path=path, field=key, expected="object",
                               got="missing" if value is None else type(value).__name__)
    return value


def _stored(k: int, method: str, data: dict, path: Path):
    """The result as the leaderboard's :class:`~nyud.leaderboard.store.StoredResult`."""
    from nyud.leaderboard.store import StoredResult
    from nyud.leaderboard.tables import region_source

    dataset = _section(data, path, "dataset")
    metrics = _section(data, path, "metrics", {})
    config = data.get("config") or {}
    if not isinstance(config, dict):
        raise InputFormatError("expected a JSON object", path=path, field="config", expected="object",
                               got=type(config).__name__)
    task = data.get("task") or ("support" if method in SUPPORT_METHODS else "structure")
    extra = {"regions": data["regions"]} if "regions" in data else {}
    stored = StoredResult(id=k, method=method, config=config, task=task,
                          dataset_name=str(dataset.get("name", "?")), dataset_version=str(dataset.get("version", "?")),
                          dataset_hash=str(dataset.get("content_hash", "")), split=str(data.get("split", "test")),
                          split_set=str(data.get("split_set", "default")), nyud_version=str(data.get("nyud_version", "")),
                          scored_at=str(data.get("scored_at", "")), recorded_at="", metrics=metrics, extra=extra)
    return stored, region_source(data)


def load_results(results: Path) -> list:
    """The folder's results as stored results, checked to share dataset, split and split set."""
    out, first = [], None
    for method in SUPPORT_METHODS + STRUCTURE_METHODS:
        for suffix, wanted in SOURCES.items():
            path = results / f"{method}{suffix}.json"
            if not path.exists():
                continue
            stored, source = _stored(len(out) + 1, method, _read_json(path), path)
            if source != wanted:
                raise InputFormatError("the result's region source does not match its file name", path=path,
                                       field="regions", expected=wanted, got=source)
            key = (stored.dataset, stored.dataset_hash, stored.split, stored.split_set)
            if first is None:
                first = (key, path)
            elif key != first[0]:
                for name, a, b in zip(("dataset", "dataset.content_hash", "split", "split_set"), key, first[0]):
                    if a != b:
                        raise InputFormatError(f"results from different {name}s in one table ({first[1].name}: {b})",
                                               path=path, field=name, expected=b, got=a)
            out.append(stored)
    return out


def _tightness(results: Path) -> list[str]:
    lines = []
    for suffix, label in (("", "ground-truth regions"), (".segmentation", "segmented regions")):
        diag = results / f"support-lp{suffix}.diagnostics.json"
        if diag.exists():
            s = _section(_read_json(diag), diag, "summary")
            if "lp_tight_frames" in s and "frames" in s:
                repaired = (f"; rounding repaired for the hidden-floor constraints in {s['lp_repaired_frames']}"
                            if s.get("lp_repaired_frames") else "")
                lines.append(f"- LP relaxation tight (integral optimum) in {s['lp_tight_frames']}/{s['frames']} "
                             f"test frames on {label} (thesis: 1394/1449){repaired}.")
    return lines


def render(results: Path, notes: tuple[str, ...] = ()) -> str:
    """The Markdown text of both tables from the results in ``results`` (see the module docstring)."""
    from nyud.leaderboard.render import markdown
    from nyud.leaderboard.tables import TABLES_BY_ID, compute_table

    stored = load_results(results)
    dataset = stored[0].dataset if stored else None
    where = f"{dataset} ({stored[0].split_set}/{stored[0].split})" if stored else "?"
    lines = [f"# Support and structure inference on {where}\n"]
    if notes:
        lines += [f"- {note}" for note in notes] + [""]
    for table_id in ("7.3", "7.4"):
        table = compute_table(TABLES_BY_ID[table_id], stored, dataset=dataset,
                              dataset_hash=stored[0].dataset_hash or None if stored else None,
                              split=stored[0].split if stored else "test")
        lines.append(markdown(table, level=2))
    lines += _tightness(results)
    return "\n".join(lines).rstrip("\n") + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m nyud.baselines.tables", description=__doc__.split("\n")[0])
    parser.add_argument("results", type=Path, help="folder of <method>.json results")
    parser.add_argument("-o", "--output", type=Path, help="Markdown file to write (default: stdout)")
    parser.add_argument("--note", action="append", default=[], help="a note printed above the tables (repeatable)")
    args = parser.parse_args(argv)
    try:
        text = render(args.results, tuple(args.note))
    except NyudError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return exc.exit_code
    if args.output:
        from nyud.io import atomic_write_text

        atomic_write_text(args.output, text)
    else:
        sys.stdout.write(text)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
