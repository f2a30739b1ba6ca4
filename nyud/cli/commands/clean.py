"""``nyud clean``: remove what writers that did not finish left behind."""

from __future__ import annotations

from pathlib import Path

from nyud.cli.common import add_store_argument, store_root


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "clean", help="remove leftovers of builds and exports that did not finish",
        description="Remove the hidden temporary version folders (.tmp-VERSION-*) that a killed "
                    "or crashed `nyud build` / `nyud import` / `nyud split` left in the store, "
                    "and, with --exports DIR, the temporary folders and files of unfinished "
                    "exports into DIR. Refused (exit 2) while a build of the dataset is running. "
                    "--dry-run only lists them.")
    parser.add_argument("--exports", type=Path, action="append", default=[], metavar="DIR",
                        help="also clean unfinished exports in DIR (the parent of an export's "
                             "output folder, or the folder itself for nyu-mat files); repeatable")
    parser.add_argument("--dry-run", action="store_true", help="list, do not remove")
    add_store_argument(parser)
    parser.set_defaults(func=run)


def run(args) -> int:
    from nyud.export import _remove, leftovers
    from nyud.io import display_path
    from nyud.store import DatasetStore

    store = DatasetStore(store_root(args))
    found = store.leftovers()
    export_found = [p for folder in args.exports for p in leftovers(folder)]
    if args.dry_run:
        for path in [*found, *export_found]:
            print(f"would remove {display_path(path)}")
        print(f"{len(found) + len(export_found)} leftover(s)")
        return 0
    removed = store.clean()
    for path in export_found:
        _remove(path)
    for path in [*removed, *export_found]:
        print(f"removed {display_path(path)}")
    print(f"{len(removed) + len(export_found)} leftover(s) removed from {store.root}"
          + (f" and {', '.join(map(str, args.exports))}" if args.exports else ""))
    return 0
