"""``nyud import nyu-mat FILE``: a dataset version from an official-layout labelled .mat file."""

from __future__ import annotations

import json
from pathlib import Path

from nyud.cli.common import add_store_argument, store_root


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "import", help="import nyu_depth_v2_labeled.mat as a dataset version",
        description="Stream a MATLAB v7.3 file with the layout of nyu_depth_v2_labeled.mat "
                    "(the official 2.8 GB file or a `nyud export --format nyu-mat` output) frame "
                    "by frame into the store as NAME@VERSION. With --splits the trainNdxs/"
                    "testNdxs of splits.mat become the default split set exactly; with "
                    "--support the relations of support_labels.mat are converted from NYU "
                    "region numbering to (label, instance) identities.")
    parser.add_argument("format", choices=("nyu-mat",), help="input format")
    parser.add_argument("file", type=Path, help="the labelled .mat file")
    parser.add_argument("--name", required=True, help="dataset name")
    parser.add_argument("--version", required=True, help="version, MAJOR.MINOR.PATCH")
    parser.add_argument("--parent", default=None, help="parent version, if any")
    parser.add_argument("--splits", type=Path, default=None, metavar="SPLITS_MAT",
                        help="splits.mat with 1-based trainNdxs/testNdxs")
    parser.add_argument("--support", type=Path, default=None, metavar="SUPPORT_MAT",
                        help="support_labels.mat (supportLabels cell)")
    parser.add_argument("--allow-scene-overlap", action="store_true",
                        help="accept a split that puts one scene in two parts")
    parser.add_argument("--json", action="store_true", help="print the report as JSON")
    add_store_argument(parser)
    parser.set_defaults(func=run)


def run(args) -> int:
    from nyud.export.nyu_mat import import_nyu_mat
    from nyud.store import DatasetStore

    report = import_nyu_mat(args.file, DatasetStore(store_root(args)), args.name, args.version,
                            splits=args.splits, support=args.support, parent=args.parent,
                            allow_scene_overlap=args.allow_scene_overlap)
    if args.json:
        print(json.dumps(report.to_dict(), indent=1))
        return 0
    print(f"imported {args.file} as {report.name}@{report.version}: {report.frames} frames, "
          f"content hash {report.content_hash[:16]}")
    for note in report.notes:
        print(f"  note: {note}")
    return 0
