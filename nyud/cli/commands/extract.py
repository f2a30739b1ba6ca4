"""``nyud extract SCENES -o FRAMES``: raw dumps -> synchronised, selected, registered frames."""

from __future__ import annotations

import sys
from pathlib import Path

from nyud.camera import CameraParams

#: exit status when every frame extracted but some scene's dump gave no usable frame at all
#: (all depth files unusable, INDEX.txt only, nothing matched); 1: frames failed
EXIT_SCENE_WITHOUT_FRAMES = 3


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "extract", help="synchronise, select and register frames of raw scene dumps",
        description="Read every scene folder of a raw Kinect dump (NYU layout), synchronise the "
                    "streams as the NYU toolbox does, select frames, register depth to the RGB "
                    "camera and write FRAMES/<scene>/<depth stem>.npz + .json, FRAMES/camera.json "
                    "and FRAMES/extract-report.json. Scenes run in parallel on dask; a second run "
                    "skips frames whose outputs verify. Exit status: 0 done, 1 some frames failed, "
                    "2 bad input, 3 some scene's dump gave no usable frame (each scene without frames "
                    "is named in a WARNING). See "
                    "docs/capture.md.")
    parser.add_argument("scenes", type=Path, help="folder of scene folders (or one scene folder)")
    parser.add_argument("-o", "--output", type=Path, required=True, help="frames folder to write")
    parser.add_argument("--camera", type=Path, default=None,
                        help="camera parameters JSON (nyud calibrate); default: the published "
                             "NYU Depth V2 calibration")
    parser.add_argument("--select", default="all",
                        help="all | every:SECONDS | nyu-v2[:K] (at most K distinct viewpoints per "
                             "scene) | labelled:DIR (frames with DIR/<scene>/<stem>.xml); "
                             "default all")
    parser.add_argument("--reject-blur", type=float, default=None, metavar="RATIO",
                        help="drop frames whose sharpness (variance of the Laplacian) is below "
                             "RATIO x the scene median, before selecting (e.g. 0.5)")
    parser.add_argument("--max-gap", type=float, default=None, metavar="SECONDS",
                        help="drop depth frames whose nearest RGB is farther than this in time "
                             "(the toolbox has no limit); reported")
    parser.add_argument("--order", choices=("lexicographic", "numeric"), default="lexicographic",
                        help="file order for synchronisation: the toolbox's name sort (default) "
                             "or by host time")
    parser.add_argument("--mode", default="toolbox", help="registration mode (default toolbox)")
    parser.add_argument("--scheduler", default=None, metavar="ADDRESS",
                        help="dask scheduler address (default: a local cluster)")
    parser.add_argument("--workers", type=int, default=1,
                        help="local dask worker processes (default 1)")
    parser.set_defaults(func=run)


def run(args) -> int:
    from nyud.capture.extract import ExtractOptions, extract
    from nyud.capture.selection import parse_policy

    camera = CameraParams.load(args.camera) if args.camera else CameraParams.nyu_v2()
    policy = parse_policy(args.select, reject_blur=args.reject_blur)
    options = ExtractOptions(camera=camera, policy=policy, max_gap=args.max_gap,
                             order=args.order, mode=args.mode)
    report = extract(args.scenes, args.output, options, workers=args.workers,
                     scheduler=args.scheduler)
    t = report["totals"]
    problems = ", ".join(f"{n} {k}" for k, n in t["dump_problems"].items()) or "none"
    print(f"{t['scenes']} scenes: {t['selected']} frames selected, {t['written']} written, "
          f"{t['skipped_verified']} already done, {t['failed']} failed, "
          f"{t['sync_dropped_frames']} dropped by --max-gap; dump problems: {problems}")
    print(f"report: {args.output / 'extract-report.json'}")
    for scene in report["scenes"]:
        for failure in scene["failed"]:
            print(f"FAILED {failure['frame']}: {failure['error']}", file=sys.stderr)
        for warning in scene.get("warnings", []):
            print(f"WARNING {warning}", file=sys.stderr)
    if t["failed"]:
        return 1
    return EXIT_SCENE_WITHOUT_FRAMES if t["unusable_scenes"] else 0
