"""``nyud synth-shapes`` and ``nyud shapes-benchmark``: the shape benchmark of Figure 8.4."""

from __future__ import annotations

from pathlib import Path

from nyud.errors import UserError


def register(subparsers) -> None:
    synth = subparsers.add_parser(
        "synth-shapes", help="write the 16-prototype planar-surface shape set (thesis Figure 8.4)",
        description="Write 8 training and 8 test prototype shapes (desks, tables, beds, counters, ...), each "
                    "randomly rotated and occluded PER_SHAPE times, as ternary PNGs with their truth "
                    "(docs/extent.md).")
    synth.add_argument("-o", "--output", type=Path, required=True, help="output folder (new or empty)")
    synth.add_argument("--seed", type=int, default=0, help="seed (default 0)")
    synth.add_argument("--per-shape", type=int, default=10, help="images per prototype (default 10: 80 + 80)")
    synth.add_argument("--size", type=int, default=128, help="image side in pixels (default 128)")
    synth.set_defaults(func=run_synth)

    bench = subparsers.add_parser(
        "shapes-benchmark", help="tune four in-painting methods on the training shapes and score the test shapes",
        description="Graph cut (4- and 8-connected), patch-based in-painting and the CCRF: parameters chosen on "
                    "the training images only, boundary-band error against band width on the test images "
                    "(figure-8.4.json/.md/.png in OUT).")
    bench.add_argument("shapes", type=Path, help="folder written by nyud synth-shapes")
    bench.add_argument("-o", "--output", type=Path, required=True, help="folder for the report")
    bench.add_argument("--protocol", choices=("full", "demo"), default="full",
                       help="full: every parameter grid; demo: smaller grids (reduced protocol, said in the report)")
    bench.add_argument("--workers", type=int, default=1, help="local dask workers (default 1)")
    bench.add_argument("--scheduler", default=None, metavar="ADDRESS", help="address of a running dask scheduler")
    bench.set_defaults(func=run_benchmark)


def run_synth(args) -> int:
    from nyud.synth.shapes import write_shape_set

    out: Path = args.output
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise UserError("output must be a new or empty folder", path=out)
    if args.per_shape < 1 or args.size < 32:
        raise UserError("need --per-shape >= 1 and --size >= 32", path=out)
    count = write_shape_set(out, seed=args.seed, size=args.size, per_shape=args.per_shape)
    print(f"wrote {count} shape images to {out}")
    return 0


def run_benchmark(args) -> int:
    from nyud.baselines.extent.shape_benchmark import DEMO_GRIDS, GRIDS, run_benchmark, write_report
    from nyud.synth.shapes import read_shape_set

    images = read_shape_set(args.shapes)
    grids = GRIDS if args.protocol == "full" else DEMO_GRIDS
    protocol = "full protocol" if args.protocol == "full" else "reduced demo protocol: smaller parameter grids"
    results = run_benchmark(images, grids=grids, workers=args.workers, scheduler=args.scheduler)
    args.output.mkdir(parents=True, exist_ok=True)
    write_report(results, args.output, protocol=protocol, images=len(images))
    print((args.output / "figure-8.4.md").read_text())
    return 0
