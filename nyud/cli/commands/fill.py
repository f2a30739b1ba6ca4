"""``nyud fill FRAMES -o OUT``: in-paint the depth holes of extracted frames (NYU ``depths``)."""

from __future__ import annotations

import sys
from pathlib import Path


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "fill", help="fill the depth holes of extracted frames (colorization or cross-bilateral)",
        description="Read every extracted frame of FRAMES (nyud extract), fill its depth holes as "
                    "the NYU toolbox does and write the frames, with filled_depth added, to OUT "
                    "(same layout, plus OUT/fill-report.json). FRAMES is never modified; frames "
                    "already filled in OUT with the same settings are skipped; a frame that cannot be "
                    "filled is reported (FAILED, exit 1) and the others go on. See "
                    "docs/registration-and-filling.md.")
    parser.add_argument("frames", type=Path, help="extracted frames folder (nyud extract -o)")
    parser.add_argument("-o", "--output", type=Path, required=True, help="folder for the filled frames")
    parser.add_argument("--method", choices=("colorization", "cross-bf"), default="colorization",
                        help="colorization (Levin et al.; the labelled set's depths, default) or "
                             "cross-bf (multi-scale cross-bilateral filter)")
    parser.add_argument("--mode", choices=("toolbox", "default"), default="toolbox",
                        help="toolbox: reproduce the NYU toolbox (10 m = hole, 8-bit cross-bf); "
                             "default: NaN-only holes, no quantisation")
    parser.add_argument("--workers", type=int, default=1,
                        help="local dask worker processes (default 1: no dask, this process)")
    parser.add_argument("--scheduler", default=None, metavar="ADDRESS",
                        help="run on this dask scheduler (its workers must see FRAMES and OUT)")
    parser.set_defaults(func=run)


def run(args) -> int:
    from nyud.capture.fill import FILL_REPORT, fill_frames

    report = fill_frames(args.frames, args.output, method=args.method, mode=args.mode,
                         workers=args.workers, scheduler=args.scheduler)
    t = report["totals"]
    print(f"{t['frames']} frames: {t['filled']} filled ({args.method}, {args.mode} mode), "
          f"{t['skipped']} already done, {t['failed']} failed, {t['completed_pixels']} pixels beyond the method's reach "
          f"set to the nearest filled value; {t['seconds']} s")
    print(f"report: {args.output / FILL_REPORT}")
    failed = [e for e in report["frames"] if e["status"] == "failed"]
    for entry in failed:
        print(f"FAILED {entry['frame']}: {entry['error']}", file=sys.stderr)
    return 1 if failed else 0
