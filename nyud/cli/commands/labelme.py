"""``nyud labelme import LABELME_DIR -o ANNOTATIONS``: LabelMe XML/JSON -> an annotation folder."""

from __future__ import annotations

import sys
from pathlib import Path


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "labelme", help="import LabelMe annotations (MIT LabelMe XML, labelme JSON)",
        description="Work with LabelMe annotation files. See docs/annotations.md.")
    sub = parser.add_subparsers(dest="labelme_command", metavar="ACTION")
    sub.required = True
    imp = sub.add_parser(
        "import", help="rasterise LabelMe files into label + instance maps",
        description="Import every *.xml (MIT LabelMe) and *.json (labelme) file below LABELME_DIR "
                    "as frame '<folder>/<file stem>': object names are normalised to the NYU V2 "
                    "894-name vocabulary, 'cup2' becomes class cup instance 2, objects with the "
                    "same name are one instance. Bad files and objects are reported in "
                    "ANNOTATIONS/import-report.json and skipped (--strict: fatal).")
    imp.add_argument("labelme_dir", type=Path, help="folder of LabelMe files (<scene>/<stem>.xml)")
    imp.add_argument("-o", "--output", type=Path, required=True, help="annotation folder to write")
    imp.add_argument("--support", type=Path, default=None,
                     help="folder of support files <scene>/<stem>.json to attach")
    imp.add_argument("--overlap", choices=("later", "smaller"), default="later",
                     help="which overlapping object is on top: the later in the file (default, as "
                          "LabelMe draws) or the smaller")
    imp.add_argument("--strict", action="store_true", help="make any problem fatal (exit 2)")
    imp.add_argument("--extend-vocabulary", action="store_true",
                     help="append unknown names to the vocabulary instead of leaving them unlabelled")
    imp.add_argument("--vocabulary", type=Path, default=None,
                     help="text file of class names, one per line, instead of the NYU V2 names")
    imp.set_defaults(func=run_import)


def _read_names(path: Path) -> list[str]:
    from nyud.errors import InputFormatError

    try:
        names = [line.strip() for line in path.read_text(encoding="utf-8").splitlines()]
    except (OSError, UnicodeDecodeError) as exc:
        raise InputFormatError(f"cannot read vocabulary ({exc})", path=path) from None
    names = [n for n in names if n and not n.startswith("#")]
    if not names:
        raise InputFormatError("empty vocabulary file", path=path)
    return names


#: exit status of an import that finished but skipped malformed files (2 = a fatal user error)
EXIT_SKIPPED = 3


def run_import(args) -> int:
    from nyud.annotations.importer import REPORT_FILE, import_labelme_folder

    vocabulary = _read_names(args.vocabulary) if args.vocabulary else None
    report = import_labelme_folder(args.labelme_dir, args.output, support_dir=args.support,
                                   overlap=args.overlap, strict=args.strict,
                                   extend_vocabulary=args.extend_vocabulary, vocabulary=vocabulary)
    problems = report.problems
    for problem in problems[:20]:
        print(f"nyud: {problem}", file=sys.stderr)
    if len(problems) > 20:
        print(f"nyud: ... and {len(problems) - 20} more problems (see the report)", file=sys.stderr)
    relations = sum(f.relations for f in report.files)
    print(f"{report.summary()}; {relations} support relation(s)")
    print(f"wrote {args.output} (report: {args.output / REPORT_FILE})")
    # a script must notice skipped files: a distinct status, not 0 (docs/annotations.md)
    return EXIT_SKIPPED if report.skipped else 0
