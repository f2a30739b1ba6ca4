"""``nyud split``: make (and check) split sets for a dataset version."""

from __future__ import annotations

import json
from pathlib import Path

from nyud.cli.common import add_store_argument, parse_dataset_ref, store_root


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "split", help="make train/test split sets for a dataset version",
        description="Make the split sets of CONFIG for the frames of NAME@VERSION, "
                    "deterministically from the seed: random (NYU V1: 10 splits of 60/40), "
                    "scene-disjoint, train/val/test thirds, or 1-based index lists such as NYU "
                    "V2's splits.mat. Splits that put a scene in two parts are refused unless "
                    "--allow-scene-overlap. Prints a summary; -o writes them as a file for "
                    "`nyud build --splits`; --new-version stores them as a new (patch) version.")
    parser.add_argument("dataset", help="NAME@VERSION (NAME alone = latest)")
    parser.add_argument("--splits", default=None, metavar="CONFIG",
                        help="split configuration JSON or preset (default: scene-disjoint 60/40)")
    parser.add_argument("--index-lists", type=Path, default=None, metavar="SPLITS_MAT",
                        help="use the trainNdxs/testNdxs of a splits.mat as the default split")
    parser.add_argument("--seed", type=int, default=None, help="override the config's seed")
    parser.add_argument("--allow-scene-overlap", action="store_true",
                        help="accept split sets that put one scene in two parts")
    parser.add_argument("-o", "--output", type=Path, default=None,
                        help="write {\"splits\": ...} JSON here")
    parser.add_argument("--new-version", default=None, metavar="VERSION",
                        help="store a new version of the dataset with these split sets")
    add_store_argument(parser)
    parser.set_defaults(func=run)


def run(args) -> int:
    from nyud import splits as sp
    from nyud.io import atomic_write_text
    from nyud.store import DatasetStore

    ref = parse_dataset_ref(args.dataset)
    store = DatasetStore(store_root(args))
    if args.index_lists is not None:
        config = sp.parse_config({"sets": [{"name": "default", "kind": "index-lists",
                                            "path": str(args.index_lists.resolve())}]})
    else:
        config = sp.load_config(args.splits)
    if args.seed is not None:
        config.seed = args.seed
    if args.allow_scene_overlap:
        config.allow_scene_overlap = True
    with store.open(ref.name, ref.version) as ds:
        scene_of = {f: e.get("scene_id") or f.partition("/")[0]
                    for f, e in ds.manifest["frames"].items()}
        from nyud.build import dataset_frame_classes

        made = sp.make_splits(config, ds.frame_ids, scene_of,
                              classes_of=lambda class_set: dataset_frame_classes(ds, class_set))
        version = ds.version
    for row in sp.summarise(made, scene_of):
        print(f"{row['split_set']}/{row['part']}: {row['frames']} frames, {row['scenes']} scenes")
    if args.output is not None:
        atomic_write_text(args.output, json.dumps(
            {"allow_scene_overlap": config.allow_scene_overlap, "splits": made}, indent=1) + "\n")
        print(f"wrote {args.output}")
    if args.new_version is not None:
        from nyud.build import resplit

        result = resplit(store, ref.name, version, args.new_version, config)
        print(f"stored {result.name}@{result.version} ({result.bump} change from {result.parent}), "
              f"content hash {result.content_hash[:16]}")
    return 0
