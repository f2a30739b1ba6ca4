"""``nyud export``: a dataset version as nyu_depth_v2_labeled.mat, PNG folders or COCO JSON."""

from __future__ import annotations

import json
from pathlib import Path

from nyud.cli.common import add_store_argument, parse_dataset_ref, store_root


def register(subparsers) -> None:
    from nyud.export import FORMATS

    parser = subparsers.add_parser(
        "export", help="export a dataset version (nyu-mat, png, coco)",
        description="Write NAME@VERSION in a format existing tools read: nyu-mat = "
                    "nyu_depth_v2_labeled.mat (MATLAB v7.3, official layout) + splits.mat + "
                    "support_labels.mat; png = per-frame RGB / 16-bit depth (mm) / label / "
                    "instance PNGs; coco = COCO instance-segmentation JSON with RLE masks.")
    parser.add_argument("dataset", help="NAME@VERSION (NAME alone = latest)")
    parser.add_argument("--format", required=True, choices=FORMATS)
    parser.add_argument("-o", "--output", type=Path, required=True, help="output folder")
    parser.add_argument("--split-set", default="default",
                        help="split set for splits.mat / per-part COCO files (default: default)")
    parser.add_argument("--part", default=None,
                        help="png: export only this part (train, test, ...) of --split-set")
    parser.add_argument("--all-frames", action="store_true",
                        help="nyu-mat/png: also export frames without annotation")
    parser.add_argument("--allow-unfilled", action="store_true",
                        help="nyu-mat: write rawDepths as depths for frames without filled depth")
    parser.add_argument("--compression", choices=("gzip", "none"), default="gzip",
                        help="nyu-mat: HDF5 compression of the arrays (default gzip, level 1)")
    parser.add_argument("--no-support", action="store_true",
                        help="nyu-mat: do not write support_labels.mat")
    parser.add_argument("--no-images", action="store_true",
                        help="coco: do not copy the RGB images")
    parser.add_argument("--force", action="store_true",
                        help="replace an earlier nyud export in OUTPUT (a non-empty folder is "
                             "otherwise refused, so old files never mix with new ones)")
    parser.add_argument("--json", action="store_true", help="print the report as JSON")
    add_store_argument(parser)
    parser.set_defaults(func=run)


def run(args) -> int:
    from nyud.export import export
    from nyud.store import DatasetStore

    ref = parse_dataset_ref(args.dataset)
    store = DatasetStore(store_root(args))
    with store.open(ref.name, ref.version) as ds:
        if args.format == "nyu-mat":
            options = dict(split_set=args.split_set, annotated_only=not args.all_frames,
                           allow_unfilled=args.allow_unfilled, support=not args.no_support,
                           compression=None if args.compression == "none" else "gzip")
        elif args.format == "png":
            options = dict(annotated_only=not args.all_frames, split_set=args.split_set,
                           part=args.part)
        else:
            options = dict(split_set=args.split_set, images=not args.no_images)
        report = export(ds, args.format, args.output, force=args.force, store_root=store.root,
                        **options)
        label = ds.ref
    if args.json:
        print(json.dumps(report.to_dict(), indent=1))
        return 0
    print(f"exported {label} as {report.format}: {report.frames} frames -> {report.out_dir}")
    for note in report.notes:
        print(f"  note: {note}")
    return 0
