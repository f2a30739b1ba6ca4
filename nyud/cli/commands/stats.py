"""``nyud stats``: statistics of a dataset version (or annotation folder), optionally beside real label maps."""

from __future__ import annotations

from pathlib import Path

from nyud.cli.common import add_store_argument, parse_dataset_ref, store_root
from nyud.errors import UserError


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "stats", help="dataset statistics (classes, objects, unlabelled share, depth, support), vs real label maps",
        description="Compute a dataset's statistics frame by frame: frames per scene and scene type, pixels per "
                    "class, labelled objects per image, unlabelled share, missing-depth share and depth histogram, "
                    "support relations by type and support-chain depth, region sizes. --compare puts a folder or "
                    ".tgz of real label maps (in the --classes numbering, 0 = unlabelled; e.g. the 654 NYU V2 test "
                    "maps) beside them with the total-variation distance of the class distributions. "
                    "See docs/dataset-statistics.md.")
    parser.add_argument("dataset", help="NAME@VERSION in the store, or an annotation folder (nyud labelme import)")
    parser.add_argument("--split", default=None, help="only this split part (train/test/...; default: all frames)")
    parser.add_argument("--split-set", default="default", help="split set of --split (default 'default')")
    parser.add_argument("--classes", default="nyu13", choices=("nyu13", "nyu40", "structure"),
                        help="class set of the pixel statistics (default nyu13)")
    parser.add_argument("--compare", type=Path, default=None, metavar="DIR|TGZ",
                        help="real label maps (PNG folder or .tgz) in the --classes numbering")
    parser.add_argument("-o", "--output", type=Path, default=None, help="write stats.json and figures here")
    parser.add_argument("--workers", type=int, default=1, help="dask worker processes (default 1: in-process)")
    parser.add_argument("--scheduler", default=None, metavar="ADDRESS", help="a running dask scheduler")
    add_store_argument(parser)
    parser.set_defaults(func=run)


def run(args) -> int:
    from nyud.datastats import sources
    from nyud.datastats.report import comparison, format_text, write_report

    folder = Path(args.dataset)
    if folder.is_dir() and (folder / "vocabulary.json").is_file():
        if args.split:
            raise UserError("--split needs a dataset version, not an annotation folder", field="split")
        stats = sources.annotation_folder_statistics(folder, classes=args.classes)
        meta = {"dataset": str(folder), "source": "annotations", "split": None, "classes": args.classes}
    else:
        ref = parse_dataset_ref(args.dataset)
        root = store_root(args)
        from nyud.store import DatasetStore

        version = DatasetStore(root).resolve(ref.name, ref.version)
        stats = sources.dataset_statistics(root, ref.name, version, split=args.split, split_set=args.split_set,
                                           classes=args.classes, workers=args.workers, scheduler=args.scheduler)
        meta = {"dataset": f"{ref.name}@{version}", "source": "store", "split": args.split,
                "split_set": args.split_set if args.split else None, "classes": args.classes}
    if stats.frames == 0:
        raise UserError("no frames to compute statistics of", field="dataset", got=args.dataset)
    compare = None
    if args.compare is not None:
        reference = sources.label_map_statistics(args.compare, classes=args.classes)
        compare = comparison(stats, reference)
        meta["compare_with"] = str(args.compare)
    summary = stats.compute()
    print(format_text(summary, compare, title=f"{meta['dataset']}" + (f" ({args.split})" if args.split else "")))
    if args.output is not None:
        files = write_report(args.output, summary, compare, meta=meta)
        print(f"wrote {len(files)} files -> {args.output}")
    return 0
