"""Thesis Tables 7.3 and 7.4 from ``nyud score`` results of the support/structure baselines.

``python -m nyud.baselines.tables RESULTS_DIR -o TABLE.md`` reads ``<method>.json`` results
(``nyud.result/1``) and, where present, ``<method>.diagnostics.json`` (LP tightness), and writes
a Markdown file with both tables side by side with the thesis's published figures (NYU Depth V2,
ground-truth regions) for reference. The metrics themselves are ``nyud.metrics``', unchanged.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from nyud.errors import InputFormatError, NyudError

#: (row label, method) of Table 7.3 and the thesis's ground-truth-region figures (agnostic, aware)
TABLE_7_3 = (
    ("Image Plane Rules", "support-image-plane-rules", (63.9, 50.7)),
    ("Structure Class Rules", "support-structure-class-rules", (72.0, 57.7)),
    ("Support Classifier", "support-classifier", (70.1, 63.4)),
    ("Energy Min (LP)", "support-lp", (75.9, 72.6)),
)
#: Table 7.4: (row label, method, thesis overall, thesis mean-class) on ground-truth regions
TABLE_7_4 = (
    ("Classifier", "structure-classifier", (79.9, 79.2)),
    ("Energy Min (LP)", "structure-lp", (80.3, 80.3)),
)


def _pct(value) -> str:
    return "n/a" if value is None else f"{100 * float(value):.1f}"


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


def render(results: Path) -> str:
    """The Markdown text of both tables from the results in ``results``.

    A result or diagnostics file that is not valid JSON, or lacks the fields read here, raises
    :class:`~nyud.errors.InputFormatError` naming the file and the field.
    """
    def load(method: str) -> dict | None:
        path = results / f"{method}.json"
        return _read_json(path) if path.exists() else None

    def metrics(method: str) -> dict:
        r = load(method)
        return {} if r is None else _section(r, results / f"{method}.json", "metrics", {})

    lines = []
    dataset = None
    for _, method, _ in TABLE_7_3 + TABLE_7_4:
        r = load(method)
        if r:
            d = _section(r, results / f"{method}.json", "dataset")
            dataset = (f"{d.get('name', '?')}@{d.get('version', '?')} "
                       f"({r.get('split_set', 'default')}/{r.get('split', 'test')})")
            break
    lines.append(f"# Support and structure inference on {dataset or '?'}, ground-truth regions\n")
    lines.append("## Table 7.3: predicting support relationships (accuracy %)\n")
    lines.append("| Algorithm | Type Agnostic | Type Aware | thesis (NYU v2): agnostic | aware |")
    lines.append("|---|---|---|---|---|")
    for label, method, (t_ag, t_aw) in TABLE_7_3:
        m = metrics(method)
        lines.append(f"| {label} | {_pct(m.get('support_type_agnostic'))} | {_pct(m.get('support_type_aware'))} "
                     f"| {t_ag} | {t_aw} |")
    lines.append("\n## Table 7.4: predicting structure classes (accuracy %)\n")
    lines.append("| Algorithm | Overall | Mean Class | thesis (NYU v2): overall | mean class |")
    lines.append("|---|---|---|---|---|")
    for label, method, (t_o, t_m) in TABLE_7_4:
        m = metrics(method)
        lines.append(f"| {label} | {_pct(m.get('structure_accuracy'))} | "
                     f"{_pct(m.get('structure_mean_class_accuracy'))} | {t_o} | {t_m} |")
    diag = results / "support-lp.diagnostics.json"
    if diag.exists():
        s = _section(_read_json(diag), diag, "summary")
        if "lp_tight_frames" in s and "frames" in s:
            lines.append(f"\nLP relaxation tight (integral optimum) in {s['lp_tight_frames']}/{s['frames']} "
                         "test frames (thesis: 1394/1449).")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m nyud.baselines.tables", description=__doc__.split("\n")[0])
    parser.add_argument("results", type=Path, help="folder of <method>.json results")
    parser.add_argument("-o", "--output", type=Path, help="Markdown file to write (default: stdout)")
    args = parser.parse_args(argv)
    try:
        text = render(args.results)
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
