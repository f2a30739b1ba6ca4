"""``nyud diff A B``: frames, labels and splits that differ between two dataset versions."""

from __future__ import annotations

import json
from dataclasses import asdict

from nyud.cli.common import add_store_argument, parse_dataset_ref, store_root
from nyud.store import DatasetStore, diff


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "diff", help="compare two dataset versions",
        description="List added, removed and changed frames, label changes and split changes "
                    "from version A to version B. B may be a bare version of A's dataset.")
    parser.add_argument("a", help="NAME@VERSION")
    parser.add_argument("b", help="NAME@VERSION or VERSION")
    parser.add_argument("--json", action="store_true", help="machine-readable output")
    add_store_argument(parser)
    parser.set_defaults(func=run)


def run(args) -> int:
    store = DatasetStore(store_root(args))
    ref_a = parse_dataset_ref(args.a)
    ref_b = parse_dataset_ref(args.b if "@" in args.b else f"{ref_a.name}@{args.b}")
    with store.open(ref_a.name, ref_a.version) as a, store.open(ref_b.name, ref_b.version) as b:
        report = diff(a, b)
    if args.json:
        print(json.dumps({**asdict(report), "kind": report.kind()}, indent=1))
    else:
        print(f"{report.a} -> {report.b} ({report.kind()} change)")
        print(report.to_markdown())
    return 0
