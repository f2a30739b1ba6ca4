"""``nyud reproduce``: the whole benchmark (or the demo) in one resumable command.

    nyud reproduce --preset demo|benchmark [--workers N | --scheduler ADDRESS] [-o DIR]
    nyud reproduce --dataset NAME@VERSION [--store ROOT] [-o DIR]
        [--set METHOD:KEY=VALUE ...] [--split-sets PATTERN ...]

See :mod:`nyud.reproduce` and docs/leaderboard.md ("One command to reproduce").
"""

from __future__ import annotations

import os
from pathlib import Path

from nyud.cli.common import add_store_argument, default_store_root


def register(subparsers) -> None:
    from nyud.reproduce import PRESETS

    parser = subparsers.add_parser(
        "reproduce", help="synthesise/build, run every baseline with its table's protocol, regenerate the page",
        description="With --preset: synthesise the rooms (the sizes of `nyud synth --preset`), write their "
                    "scene-completion truth, extract, fill, import and build the dataset version (split "
                    "sets, support extents, completion truth); with --dataset: use a version already in "
                    "the store (e.g. the official .mat imported with `nyud import nyu-mat`), adding the "
                    "protocols' missing split sets as a new patch version. Then fit, predict and score "
                    "every registered baseline with its leaderboard table's protocol (ten random 60/40 "
                    "splits for Tables 4.1-4.3, equal train/val/test thirds for Table 5.3, the default "
                    "split elsewhere; support and structure also on the segmentation's regions), run "
                    "the Figure 8.4 shape benchmark (80/80 shapes; the demo preset a reduced one) and "
                    "regenerate tables, plots and page. Resumable: finished steps whose inputs are "
                    "unchanged (by content hash) are skipped.")
    what = parser.add_mutually_exclusive_group(required=True)
    what.add_argument("--preset", choices=sorted(PRESETS),
                      help="demo (nyud synth's demo capture, reduced Figure 8.4) or benchmark (the full protocol)")
    what.add_argument("--dataset", metavar="NAME@VERSION", help="an existing dataset version")
    parser.add_argument("-o", "--output", type=Path, default=Path("reproduce-output"), metavar="DIR",
                        help="work and output folder (default: reproduce-output); rerunning resumes")
    how = parser.add_mutually_exclusive_group()
    how.add_argument("--workers", type=int, default=os.cpu_count() or 1,
                     help="local dask worker processes (default: the number of CPUs)")
    how.add_argument("--scheduler", default=None, metavar="ADDRESS",
                     help="a running dask scheduler, e.g. tcp://host:8786 (workers must see DIR)")
    parser.add_argument("--methods", nargs="+", default=None, metavar="NAME",
                        help="only these registered baselines (default: every one)")
    parser.add_argument("--skip", nargs="+", default=(), metavar="PATTERN",
                        help="leave out the baselines matching these glob patterns, and `shapes-benchmark` "
                             "for Figure 8.4 (said in the log)")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="METHOD:KEY=VALUE",
                        help="give the baselines matching METHOD (a glob) `nyud baseline fit --set KEY=VALUE` "
                             "(repeatable; the last one of a key wins). A key other than an execution-only "
                             "one (workers, scheduler, verbose) makes a reduced/changed protocol: marked in "
                             "the results, tables and page; in the job's resume key, state and summary; written under "
                             "its own names <slug>.set-XXXXXX beside the protocol's files (of the segmentation "
                             "method: the Segmentation columns' own segmentation and jobs too)")
    parser.add_argument("--split-sets", nargs="+", default=None, metavar="PATTERN",
                        help="run only the matching split sets of the multi-split protocols (e.g. random_00 "
                             "of Tables 4.1-4.3); the log, summary and page say how many of them were run")
    parser.add_argument("--no-page", action="store_true",
                        help="do not regenerate tables, plots and page at the end (`nyud leaderboard html` does)")
    add_store_argument(parser)
    parser.set_defaults(func=run)


def run(args) -> int:
    from nyud.reproduce import reproduce

    store = args.store
    if store is None and args.dataset is not None:
        store = default_store_root()
    done = reproduce(args.output, preset=args.preset, dataset=args.dataset, workers=max(1, args.workers),
                     scheduler=args.scheduler, store_root=store, methods=args.methods,
                     page=not args.no_page, skip=args.skip, overrides=args.overrides,
                     split_sets=args.split_sets)
    return 1 if done.failed else 0
