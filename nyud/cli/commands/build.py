"""``nyud build``: frames + annotations + splits -> a new, versioned dataset in the store."""

from __future__ import annotations

import json
from pathlib import Path

from nyud.cli.common import add_store_argument, store_root


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "build", help="build a dataset version from extracted frames and annotations",
        description="Store the annotated frames of FRAMES (nyud extract / nyud fill) with their "
                    "annotations (nyud labelme import) and split sets as NAME@VERSION. The "
                    "version must follow the parent by the semantic-version rules (new frames "
                    "or annotations: minor; corrected labels: patch; schema change: major); a "
                    "wrong bump is refused naming the expected version. The CHANGELOG is the "
                    "diff against the parent.")
    parser.add_argument("--frames", type=Path, required=True, help="extracted frames folder")
    parser.add_argument("--annotations", type=Path, required=True, help="annotation folder")
    parser.add_argument("--name", required=True, help="dataset name")
    parser.add_argument("--version", required=True, help="new version, MAJOR.MINOR.PATCH")
    parser.add_argument("--parent", default=None,
                        help="parent version (default: the latest existing version, if any)")
    parser.add_argument("--splits", default=None, metavar="CONFIG",
                        help="split configuration JSON, a `nyud split -o` file, or a preset "
                             "(default, scene-disjoint, nyu-v1, thirds); default: scene-disjoint 60/40")
    parser.add_argument("--allow-scene-overlap", action="store_true",
                        help="accept split sets that put one scene in two parts")
    parser.add_argument("--all-frames", action="store_true",
                        help="also store frames without annotation (default: the labelled set)")
    parser.add_argument("--extents", type=Path, default=None, metavar="DIR",
                        help="support-extent ground truth DIR/<scene_id>/<depth stem>.npz (key "
                             "'extent', bool, the frame's size; e.g. `nyud.synth.extent."
                             "write_extents`), stored for the frames that have one (adding "
                             "them to an existing version is a minor change); docs/extent.md")
    parser.add_argument("--completion", type=Path, default=None, metavar="DIR",
                        help="scene-completion ground truth DIR/<scene_id>/<depth stem>.npz (keys "
                             "'completion_occupied', 'completion_evaluated', bool (128, 96, 128); "
                             "`nyud synth-completion` writes them); docs/extent.md")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    add_store_argument(parser)
    parser.set_defaults(func=run)


def run(args) -> int:
    from nyud.build import build
    from nyud.store import DatasetStore

    result = build(args.frames, args.annotations, name=args.name, version=args.version,
                   store=DatasetStore(store_root(args)), parent=args.parent, splits=args.splits,
                   all_frames=args.all_frames, allow_scene_overlap=args.allow_scene_overlap,
                   extents=args.extents, completion=args.completion)
    if args.json:
        print(json.dumps(result.to_dict(), indent=1))
        return 0
    print(f"built {result.name}@{result.version} ({result.bump}"
          f"{', parent ' + result.parent if result.parent else ''}): {result.frames} frames, "
          f"{result.annotated} annotated"
          f"{f', {result.extents} with extents' if result.extents else ''}"
          f", content hash {result.content_hash[:16]}")
    by_set: dict[str, list[str]] = {}
    for row in result.splits:
        by_set.setdefault(row["split_set"], []).append(
            f"{row['part']} {row['frames']} frames / {row['scenes']} scenes")
    for k, (set_name, parts) in enumerate(by_set.items()):
        if k == 4 and len(by_set) > 5:
            print(f"  ... and {len(by_set) - 4} more split sets ({', '.join(list(by_set)[4:])})")
            break
        print(f"  split {set_name}: {', '.join(parts)}")
    for note in result.notes:
        print(f"  note: {note}")
    return 0
