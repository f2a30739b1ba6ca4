"""``nyud verify NAME@VERSION``: re-hash every file and array of a dataset version."""

from __future__ import annotations

import sys

from nyud.cli.common import add_store_argument, parse_dataset_ref, store_root
from nyud.store import DatasetStore


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "verify", help="re-hash a dataset version against its manifest",
        description="Re-hash every stored file and array of NAME@VERSION and report any that do "
                    "not match the manifest. Exit 0 when all match, 1 otherwise.")
    parser.add_argument("dataset", help="NAME@VERSION (NAME alone = latest)")
    add_store_argument(parser)
    parser.set_defaults(func=run)


def run(args) -> int:
    ref = parse_dataset_ref(args.dataset)
    store = DatasetStore(store_root(args))
    version = store.resolve(ref.name, ref.version)
    report = store.verify(ref.name, version)
    for problem in report.problems:
        print(f"MISMATCH {problem}", file=sys.stderr)
    status = "OK" if report.ok else f"FAILED ({len(report.problems)} problems)"
    print(f"{ref.name}@{version}: {status}: {report.checked_files} files, {report.checked_arrays} arrays checked")
    return 0 if report.ok else 1
