"""Tables 7.3/7.4 in one process: fit, predict, score and record every support/structure method.

``python -m nyud.baselines.support.run_tables --dataset D@V --out DIR [--set K=V ...]
[--segmentation-train SUB --segmentation-test SUB] [--workers N] [--methods M ...]``

runs, for each of the six methods of :mod:`.methods`, exactly the commands a user would type,

    nyud baseline fit M --dataset D@V --split-set default --cache DIR/cache/baseline-features -o DIR/models/M.zip
    nyud baseline predict M --model ... --split test --diagnostics ... -o DIR/submissions/M
    nyud score DIR/submissions/M --split test -o DIR/results/M.json --record --db DIR/leaderboard.sqlite

through :func:`nyud.cli.main` in this one process, so the libraries are imported once instead of
eighteen times (about 4 CPU-seconds each) and the six methods share the feature cache and the
memoised training steps (SIFT dictionary, D_m, D_s). With ``--segmentation-train`` and
``--segmentation-test`` (instance submissions of the training and test frames) it runs the
Segmentation columns instead: each method is trained on the training frames' segments with the
ground truth transferred onto them (``fit --segmentation``, as the ECCV'12 code) and predicts
the test frames' segments; files are named ``M.segmentation.*``. ``--workers N`` extracts the
features of the first method's frames (ground-truth regions or segments) on one local dask
cluster of N processes started for the run, and predicts that method's frames on it (the rest
read the cache).
Results are the same as running the commands one by one.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from nyud.baselines.tables import STRUCTURE_METHODS, SUPPORT_METHODS

METHODS = SUPPORT_METHODS + STRUCTURE_METHODS


def commands(method: str, *, dataset: str, out: Path, overrides: list[str], segmentation: tuple[Path, Path] | None,
             workers: int, store: str | None = None, train_frames: int | None = None,
             scheduler: str | None = None) -> list[list[str]]:
    """The three ``nyud`` command lines (fit, predict, score) of one method (``scheduler``: a
    running dask scheduler's address for the parallel parts, instead of ``--workers``)."""
    suffix = ".segmentation" if segmentation else ""
    model = out / "models" / f"{method}{suffix}.zip"
    submission = out / "submissions" / f"{method}{suffix}"
    where = ["--store", store] if store else []
    cache = ["--cache", str(out / "cache" / "baseline-features")]
    parallel = ["--scheduler", scheduler] if scheduler else (["--workers", str(workers)] if workers > 1 else [])
    sets = [a for kv in overrides for a in ("--set", kv)]
    fit = ["--quiet", "baseline", "fit", method, "--dataset", dataset, "--split-set", "default", *cache, *sets,
           *where, "-o", str(model)]
    predict = ["--quiet", "baseline", "predict", method, "--model", str(model), "--dataset", dataset, "--split", "test",
               *cache, *where, "--diagnostics", str(out / "results" / f"{method}{suffix}.diagnostics.json"),
               "-o", str(submission)]
    if train_frames is not None:
        fit += ["--frames", str(train_frames)]
    if segmentation:
        fit += ["--segmentation", str(segmentation[0])]
        predict += ["--segmentation", str(segmentation[1])]
    # features extracted ahead in parallel (ground-truth regions, or the segments as fit and
    # predict read them), then frame-parallel prediction
    fit += parallel
    predict += parallel
    score = ["--quiet", "score", str(submission), "--split", "test", *where, "-o",
             str(out / "results" / f"{method}{suffix}.json"), "--record", "--db", str(out / "leaderboard.sqlite")]
    return [fit, predict, score]


@contextmanager
def _cluster(workers: int) -> Iterator[str | None]:
    """The address of a local dask cluster of ``workers`` processes for the run (``None`` for 1)."""
    if workers <= 1:
        yield None
        return
    from nyud.parallel import dask_client

    with dask_client(workers) as client:
        yield client.scheduler.address


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m nyud.baselines.support.run_tables", description=__doc__.splitlines()[0])
    p.add_argument("--dataset", required=True, help="NAME@VERSION")
    p.add_argument("--out", type=Path, required=True, help="folder of models/, submissions/, results/, cache/")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--segmentation-train", type=Path, default=None)
    p.add_argument("--segmentation-test", type=Path, default=None)
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--train-frames", type=int, default=None, metavar="N",
                   help="train on the first N training frames only (a reduced protocol)")
    p.add_argument("--methods", nargs="+", default=list(METHODS), choices=METHODS)
    p.add_argument("--store", default=None, help="dataset store (default: $NYUD_HOME)")
    args = p.parse_args(argv)
    if (args.segmentation_train is None) != (args.segmentation_test is None):
        p.error("give both --segmentation-train and --segmentation-test, or neither")
    from nyud.cli import main as nyud

    segmentation = (args.segmentation_train, args.segmentation_test) if args.segmentation_train else None
    for folder in ("models", "submissions", "results"):
        (args.out / folder).mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    with _cluster(args.workers) as address:
        for k, method in enumerate(args.methods):
            # only the first method extracts features (in parallel, on the one local cluster
            # started here: its workers import the libraries once); the others find them cached
            for argv_ in commands(method, dataset=args.dataset, out=args.out, overrides=args.overrides,
                                  segmentation=segmentation, workers=1, store=args.store,
                                  train_frames=args.train_frames, scheduler=address if k == 0 else None):
                code = nyud(argv_)
                if code != 0:
                    print(f"run_tables: `nyud {' '.join(argv_)}` failed (exit {code})", file=sys.stderr)
                    return code
    print(f"run_tables: {len(args.methods)} methods ({'segmentation' if segmentation else 'ground-truth'} "
          f"regions) in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
