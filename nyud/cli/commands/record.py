"""``nyud record --source SOURCE -o DIR``: record a Kinect (or a replay) as an NYU raw dump."""

from __future__ import annotations

import json
import sys
from pathlib import Path


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "record", help="record a Kinect, a replayed dump or synthetic data as an NYU raw dump",
        description="Write every depth, RGB and accelerometer observation of SOURCE as NYU "
                    "raw-dump files (d-/r-/a- files + INDEX.txt) in the scene folder DIR, "
                    "crash-safely: after a kill or a full disk the dump is valid up to the last "
                    "complete frame. Checks the free disk space first. See docs/capture.md.")
    parser.add_argument("--source", required=True,
                        help="kinect[:INDEX] (needs the kinect extra) | replay:DIR (an existing "
                             "dump) | synthetic (generate a scene with nyud.synth) | "
                             "synthetic:DIR (a scene of a `nyud synth` output)")
    parser.add_argument("-o", "--output", type=Path, required=True,
                        help="scene folder to create, e.g. dumps/bedroom_0001")
    parser.add_argument("--duration", type=float, default=None, metavar="S",
                        help="stop after S seconds")
    parser.add_argument("--max-frames", type=int, default=None, metavar="N",
                        help="stop after N depth and N RGB images")
    parser.add_argument("--scene", default=None,
                        help="scene folder to replay inside a replay/synthetic DIR (default the "
                             "first); for a generated synthetic source, the scene index")
    parser.add_argument("--seed", type=int, default=0,
                        help="seed of a generated synthetic source (default 0)")
    parser.add_argument("--speed", type=float, default=None,
                        help="replay pacing: 1 = real time (default: as fast as possible)")
    parser.add_argument("--restamp", action="store_true",
                        help="replay with current host times instead of the recorded ones")
    parser.set_defaults(func=run)


def run(args) -> int:
    from nyud.capture.recorder import record
    from nyud.capture.sources import open_source

    source = open_source(args.source, speed=args.speed, restamp=args.restamp, scene=args.scene,
                         seed=args.seed, duration=args.duration)
    report = record(source, args.output, duration=args.duration, max_frames=args.max_frames)
    for name, error in report.skipped:
        print(f"SKIPPED {name}: {error}", file=sys.stderr)
    print(json.dumps(report.to_dict()))
    return 1 if report.stopped == "disk full" else 0
