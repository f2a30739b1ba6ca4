"""``nyud versions NAME``: list the versions of a dataset in the store."""

from __future__ import annotations

import json

from nyud.cli.common import add_store_argument, store_root
from nyud.errors import DatasetError
from nyud.store import DatasetStore


def register(subparsers) -> None:
    parser = subparsers.add_parser("versions", help="list the versions of a dataset",
                                   description="List the versions of a dataset in the store, oldest first. A "
                                               "version whose manifest does not check is listed "
                                               "as INVALID with the reason (exit 1).")
    parser.add_argument("name", nargs="?", help="dataset name (omit to list datasets)")
    parser.add_argument("--json", action="store_true", help="machine-readable output")
    add_store_argument(parser)
    parser.set_defaults(func=run)


def run(args) -> int:
    store = DatasetStore(store_root(args))
    if args.name is None:
        rows = [{"dataset": name, "versions": store.versions(name)} for name in store.datasets()]
        if args.json:
            print(json.dumps(rows, indent=1))
        else:
            for row in rows:
                print(f"{row['dataset']}: {', '.join(row['versions'])}")
        return 0
    store.resolve(args.name)  # raises a clear error for an unknown dataset
    rows = []
    for version in store.versions(args.name):
        try:
            with store.open(args.name, version) as ds:
                manifest = ds.manifest
        except DatasetError as exc:  # listed, not trusted: the others are still shown
            rows.append({"version": version, "invalid": str(exc)})
            continue
        rows.append({"version": version, "parent": manifest["parent"], "created": manifest["created"],
                     "frames": manifest["counts"]["frames"], "content_hash": manifest["content_hash"]})
    if args.json:
        print(json.dumps(rows, indent=1))
    else:
        for row in rows:
            if "invalid" in row:
                print(f"{args.name}@{row['version']}  INVALID: {row['invalid']}")
                continue
            print(f"{args.name}@{row['version']}  frames={row['frames']}  parent={row['parent'] or '-'}  "
                  f"created={row['created']}  hash={row['content_hash'][:16]}")
    return 1 if any("invalid" in row for row in rows) else 0
