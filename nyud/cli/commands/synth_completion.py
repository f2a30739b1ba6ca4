"""``nyud synth-completion OUT``: the scene-completion ground truth of a synthetic capture."""

from __future__ import annotations

from pathlib import Path

from nyud.errors import UserError


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "synth-completion", help="write the scene-completion ground truth of a nyud synth output",
        description="For every labelled frame of OUT, the occupancy of the camera-aligned voxel grid "
                    "(5 cm, (128, 96, 128)) from the true object volumes, and the cells evaluated "
                    "(view frustum inside the room), into OUT/completion/ (docs/extent.md). Attach them "
                    "to a build with `nyud build --completion OUT/completion`.")
    parser.add_argument("output", type=Path, help="folder written by nyud synth")
    parser.add_argument("--scenes", nargs="+", default=None, metavar="ID",
                        help="only these scenes (default: every scene)")
    parser.set_defaults(func=run)


def run(args) -> int:
    from nyud.synth.completion import write_completion

    if not (args.output / "scenes.json").is_file():
        raise UserError("not a nyud synth output (no scenes.json)", path=args.output)
    count = write_completion(args.output, scenes=args.scenes)
    print(f"wrote scene-completion ground truth of {count} labelled frame(s) to {args.output / 'completion'}")
    return 0
