"""``nyud synth``: generate the synthetic NYU-style capture set (docs/synthetic-capture.md)."""

from __future__ import annotations

from pathlib import Path

from nyud.errors import UserError


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "synth", help="generate synthetic NYU-style RGB-D captures with exact ground truth",
        description="Generate procedural indoor scenes as NYU raw dumps (d-/r-/a- files, INDEX.txt), LabelMe and "
                    "support annotations of up to 3 frames per scene, exact truth and calibration sequences. "
                    "Output is byte-identical for a given seed, whatever the number of workers.")
    parser.add_argument("--preset", default=None, choices=("demo", "benchmark", "nyu-v2"),
                        help="named size: demo (12 scenes, what make demo uses), benchmark (150 scenes, ~450 "
                             "labelled frames), nyu-v2 (464 scenes as thesis Table 3.2, <= 3 labelled frames each); "
                             "--scenes/--duration/--labelled override it")
    parser.add_argument("--scenes", type=int, default=None, help="number of scenes (default 12)")
    parser.add_argument("--seed", type=int, default=0, help="master seed (default 0)")
    parser.add_argument("-o", "--output", type=Path, required=True, help="output folder")
    parser.add_argument("--duration", type=float, default=None,
                        help="seconds of capture per scene, ~30 frames per second per camera (default 1.0)")
    parser.add_argument("--labelled", type=int, default=None, help="labelled frames per scene, at most 3 (default 3)")
    parser.add_argument("--calibration-views", type=int, default=18,
                        help="checkerboard views seen by both cameras, plus N//3 RGB-only views (default 18, 0 = none)")
    parser.add_argument("--workers", type=int, default=None,
                        help="local dask worker processes (default: number of CPUs, at most the task count)")
    parser.add_argument("--scheduler", default=None, metavar="ADDRESS",
                        help="address of a running dask scheduler, e.g. tcp://host:8786 (workers must see the output)")
    parser.set_defaults(func=run)


def run(args) -> int:
    import os

    from nyud.synth import generate
    from nyud.synth.generator import preset_config

    out: Path = args.output
    if out.exists() and not out.is_dir():
        raise UserError("output exists and is not a folder", path=out)
    if out.is_dir() and (out / "scenes").exists() and any((out / "scenes").iterdir()):
        raise UserError("output folder already holds a synthetic capture; choose an empty folder", path=out)
    config = preset_config(args.preset or "demo", scenes=args.scenes, seed=args.seed, duration=args.duration,
                           labelled_per_scene=args.labelled, calibration_views=args.calibration_views)
    workers = args.workers if args.workers is not None else max(1, min(os.cpu_count() or 1, config.scenes + 1))
    if workers < 1:
        raise UserError("need at least one worker", field="workers", expected=">= 1", got=workers)
    summary = generate(out, config, workers=workers, scheduler=args.scheduler)
    n_labelled = sum(len(s["labelled"]) for s in summary["scenes"])
    print(f"{len(summary['scenes'])} scenes, {n_labelled} labelled frames -> {out}")
    return 0
