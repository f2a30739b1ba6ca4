"""``nyud score SUBMISSION``: score a submission against its dataset version's ground truth."""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

from nyud.cli.common import add_store_argument, parse_dataset_ref, store_root
from nyud.errors import DatasetError, DependencyError, SubmissionError, UserError


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "score", help="score a submission (folder or zip) and optionally record it",
        description="Check a submission (docs/submission-format.md) against the ground truth of "
                    "the dataset version its manifest names, and compute the task's metrics "
                    "(docs/metrics.md). Every problem of a bad submission is listed and the exit "
                    "code is 2; the submission is never modified. Prints a table; -o writes the "
                    "result JSON (nyud.result/1).")
    parser.add_argument("submission", type=Path, help="submission folder or .zip")
    parser.add_argument("--split", default=None,
                        help="split to score (default: the manifest's, else 'test')")
    parser.add_argument("--split-set", default=None,
                        help="split set (default: the manifest's, else 'default')")
    parser.add_argument("--dataset", default=None,
                        help="score against NAME@VERSION instead of the manifest's dataset "
                             "(a mismatch is reported as a problem)")
    parser.add_argument("-o", "--output", type=Path, default=None, help="write the result JSON here")
    parser.add_argument("--json", action="store_true", help="print the result JSON instead of the table")
    parser.add_argument("--record", action="store_true", help="add the result to the leaderboard store")
    parser.add_argument("--db", type=Path, default=None,
                        help="leaderboard SQLite file for --record (default: the leaderboard's)")
    parser.add_argument("--nyu-compat", action="store_true",
                        help="reproduce the ECCV'12 evaluation code exactly: eval_seg.m + "
                             "normalize_conf_mat.m (gt>0 & pred>0 pixels, class mean over all K), "
                             "evaluate_support_predictions.m (duplicate rows counted, "
                             "correct/predicted) and get_ground_truth_support_relns.m row order")
    parser.add_argument("--unpredicted", choices=("error", "drop"), default=None,
                        help="semantic/structure: unpredicted pixels/regions count as errors "
                             "(default) or are dropped (NYU eval_seg.m)")
    parser.add_argument("--coverage", choices=("nyu", "bsds"), default="nyu",
                        help="instance coverage convention: NYU mean of images (default) or "
                             "BSDS pooled whole-image covering")
    parser.add_argument("--support-missing", choices=("error", "drop"), default=None,
                        help="support: labelled regions without a prediction count as errors "
                             "(default) or are dropped (NYU)")
    parser.add_argument("--widths", default=None,
                        help="extent: comma-separated boundary-band widths in pixels")
    parser.add_argument("--min-region-pixels", type=int, default=None,
                        help="drop ground-truth regions smaller than this (default 0; 10, "
                             "ECCV'12's MIN_PIXELS_PER_REGION, under --nyu-compat)")
    parser.add_argument("--cub-incomplete", action="store_true",
                        help="tree: incomplete cuts (at most one region per leaf-to-root path)")
    parser.add_argument("--cub-time-limit", type=float, default=None, metavar="SECONDS",
                        help="tree: CP-SAT time limit per image (a cut not proved optimal is "
                             "reported as a lower bound, never as the CUB)")
    parser.add_argument("--cub-stage-time-limit", type=float, default=None, metavar="SECONDS",
                        help="tree: CP-SAT time limit per per-stage CUB solve (default 10, or "
                             "--cub-time-limit; 0 = none); a stage cut not proved optimal is "
                             "counted and its stage reported as a lower bound")
    parser.add_argument("--completion-fpr", type=float, default=None, metavar="FPR",
                        help="completion, score maps: also report the accuracy at this "
                             "false-positive rate (the binary method's, Table 8.1)")
    parser.add_argument("--scheduler", default=None,
                        help="score on dask: 'threads', 'processes' or a scheduler ADDRESS "
                             "(default: this process)")
    add_store_argument(parser)
    parser.set_defaults(func=run)


def run(args) -> int:
    from nyud.io import atomic_write_text
    from nyud.metrics.report import render_table
    from nyud.metrics.scoring import ScoreOptions, score_submission
    from nyud.metrics.submission import open_submission, problem
    from nyud.store import DatasetStore

    options = ScoreOptions(unpredicted=args.unpredicted, coverage_convention=args.coverage,
                           support_missing=args.support_missing,
                           min_region_pixels=args.min_region_pixels, nyu_compat=args.nyu_compat,
                           cub_complete=not args.cub_incomplete, cub_time_limit=args.cub_time_limit,
                           cub_stage_time_limit=args.cub_stage_time_limit,
                           completion_fpr=args.completion_fpr)
    if args.widths:
        widths = parse_widths(args.widths)
        options = dataclasses.replace(options, widths=widths)
    # which dataset: --dataset, else the manifest's
    sub = open_submission(args.submission)
    sub.close()
    if args.dataset:
        ref = parse_dataset_ref(args.dataset)
    elif sub.manifest is None:
        _fail(args.submission, sub.problems)
    else:
        ref = parse_dataset_ref(sub.manifest.dataset)
    store = DatasetStore(store_root(args))
    try:
        ground_truth = store.open(ref.name, ref.version)
    except DatasetError as exc:
        _fail(args.submission, [*sub.problems, problem(
            f"no such dataset version in the store {store_root(args)} ({exc.message})",
            where="manifest.json", field="dataset", expected="an existing NAME@VERSION",
            got=str(ref))])
    result = score_submission(args.submission, ground_truth, split=args.split,
                              split_set=args.split_set, options=options, scheduler=args.scheduler)
    text = json.dumps(result, indent=1, sort_keys=False) + "\n"
    if args.output:
        atomic_write_text(args.output, text)
    if args.record:
        try:
            from nyud.leaderboard.store import ResultsStore
        except ImportError as exc:
            raise DependencyError("--record needs nyud.leaderboard (the leaderboard part is not "
                                  f"installed: {exc})") from None
        result_id = ResultsStore(args.db, datasets=store).add(result, source=args.output)
        print(f"recorded as result {result_id} in {args.db or 'the default leaderboard'}", file=sys.stderr)
    sys.stdout.write(text if args.json else render_table(result))
    return 0


def parse_widths(text: str) -> tuple[int, ...]:
    """``--widths``: comma-separated positive integers (pixels), else :class:`UserError`."""
    try:
        widths = tuple(int(w.strip()) for w in text.split(","))
    except ValueError:
        widths = ()
    if not widths or any(w <= 0 for w in widths):
        raise UserError("widths are comma-separated positive integers (pixels)", field="--widths",
                        expected="e.g. 1,2,4,8", got=text)
    return widths


def _fail(path, problems: list[str]) -> None:
    lines = "\n".join(f"  - {p}" for p in problems)
    raise SubmissionError(f"{len(problems)} problem{'s' if len(problems) != 1 else ''} in the "
                          f"submission:\n{lines}", path=path, problems=problems)
