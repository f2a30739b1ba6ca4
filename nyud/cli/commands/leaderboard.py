"""``nyud leaderboard``: the results store, benchmark tables, plots and the static page.

Subcommands::

    nyud leaderboard add RESULT.json [...] [--db DB] [--store DATASETS]
    nyud leaderboard list [--task T] [--dataset NAME[@VERSION]] [--json] [--db DB]
    nyud leaderboard remove ID [--db DB]
    nyud leaderboard tables [--db DB] -o DIR [--dataset D] [--split test]
    nyud leaderboard plots  [--db DB] -o DIR [--dataset D] [--split test] [--store DATASETS]
    nyud leaderboard html   [--db DB] -o DIR [--dataset D] [--split test] [--store DATASETS]

See docs/leaderboard.md.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from nyud.cli.common import add_store_argument, store_root
from nyud.errors import InputFormatError, UserError


def register(subparsers) -> None:
    from nyud.metrics.tasks import task_names

    parser = subparsers.add_parser(
        "leaderboard", help="results store, benchmark tables, plots and static page",
        description="Record scored results (nyud score -o result.json) in a SQLite store and "
                    "regenerate the thesis's benchmark tables, plots and a static web page from it.")
    sub = parser.add_subparsers(dest="leaderboard_command", metavar="SUBCOMMAND")
    sub.required = True

    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--db", type=Path, default=None,
                        help="results store file (default: $NYUD_HOME/leaderboard.sqlite)")

    add = sub.add_parser("add", parents=[common], help="record result JSON files",
                         description="Validate result JSON files (schema nyud.result/1) and add them; "
                                     "a result whose dataset version/content hash is not in the "
                                     "dataset store is refused. Hand-added results are marked "
                                     "'reported'; --rescore SUBMISSION re-scores one and marks it "
                                     "'scored here' when the numbers agree.")
    add.add_argument("results", nargs="+", type=Path, metavar="RESULT.json")
    add.add_argument("--rescore", type=Path, default=None, metavar="SUBMISSION",
                     help="score SUBMISSION again with the result's options; the result is "
                          "recorded as 'scored here' only if the numbers are the same (one "
                          "RESULT.json). Without it an added result is marked 'reported'.")
    add_store_argument(add)
    add.set_defaults(func=run_add)

    listing = sub.add_parser("list", parents=[common], help="list recorded results",
                             description="List the recorded results, oldest first.")
    listing.add_argument("--task", choices=task_names(), help="only this task")
    listing.add_argument("--dataset", metavar="NAME[@VERSION]", help="only this dataset (version)")
    listing.add_argument("--method", help="only this method")
    listing.add_argument("--json", action="store_true", help="print JSON instead of a table")
    listing.set_defaults(func=run_list)

    remove = sub.add_parser("remove", parents=[common], help="delete a recorded result",
                            description="Delete one result (and its metrics) by id.")
    remove.add_argument("id", type=int, metavar="ID")
    remove.set_defaults(func=run_remove)

    for name, what in (("tables", "benchmark tables of the thesis as Markdown, LaTeX and CSV"),
                       ("plots", "benchmark plots (PNG and SVG)"),
                       ("html", "a static web page: leaderboards per task, tables, plots")):
        cmd = sub.add_parser(name, parents=[common], help=what, description=f"Write the {what}.")
        cmd.add_argument("-o", "--output", type=Path, required=True, metavar="DIR")
        cmd.add_argument("--dataset", metavar="NAME[@VERSION]",
                         help="only results on this dataset (default: every dataset version)")
        cmd.add_argument("--split", default="test", help="evaluation split (default: test)")
        if name != "tables":
            add_store_argument(cmd)  # the dataset store the drawings read frames from
            cmd.add_argument("--submissions", type=Path, default=None, metavar="DIR",
                             help="folder of submissions (DIR/<method>) for the per-method drawings "
                                  "when a result's recorded submission path is gone")
            cmd.add_argument("--figure-8.4", dest="figure_8_4", type=Path, default=None, metavar="PATH",
                             help="figure-8.4.json written by `nyud shapes-benchmark` (or its folder): "
                                  "draw the shape benchmark (thesis Figure 8.4)")
            cmd.add_argument("--real-frame", dest="real_frame", type=Path, default=None, metavar="DIR",
                             help="a real frame's images.png + depth.png (e.g. ../shared/anchors/nyu/"
                                  "rcnn-depth-demo-data): draw it through chapter 8's pipeline")
            cmd.add_argument("--workers", type=int, default=1, metavar="N",
                             help="draw the per-method drawings in N processes (same files; default 1)")
        cmd.set_defaults(func={"tables": run_tables, "plots": run_plots, "html": run_html}[name])


def _open(args, *, datasets=None):
    from nyud.leaderboard.store import ResultsStore, default_db_path

    path = args.db if args.db is not None else default_db_path()
    # only `add` creates a store; reading commands never leave an empty file behind
    if args.leaderboard_command != "add" and not path.exists():
        raise UserError("no results store here (record results with `nyud score --record` or "
                        "`nyud leaderboard add`, or pass --db)", path=path,
                        expected="an existing .sqlite file", got="missing")
    return ResultsStore(path, datasets=datasets)


def run_add(args) -> int:
    from nyud.leaderboard.schema import validate_result

    results = []
    for path in args.results:
        try:
            result = json.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise UserError("result file not found", path=path) from None
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise InputFormatError(f"not valid JSON: {exc}", path=path) from None
        except RecursionError:
            raise InputFormatError("not valid JSON: nested too deeply", path=path) from None
        results.append((path, result))
    if args.rescore is not None:
        if len(results) != 1:
            raise UserError("--rescore checks one result against one submission", field="--rescore",
                            expected="one RESULT.json", got=f"{len(results)} files")
        path, result = results[0]
        results = [(path, rescored(validate_result(result, source=path), args.rescore,
                                   store_root(args), source=path))]
    else:
        # a result file could say anything: only `nyud score` (or --rescore) makes it "scored"
        results = [(path, {**result, "provenance": "reported"} if isinstance(result, dict) else result)
                   for path, result in results]
    with _open(args, datasets=store_root(args)) as store:
        # check every file before recording any, so one bad file does not leave half a batch
        for path, result in results:
            store.check_dataset(validate_result(result, source=path), source=path)
        for path, result in results:
            result_id = store.add(result, source=path)
            print(f"{result_id}\t{result.get('method')}\t{path}")
    return 0


#: result fields that must agree between a result and its re-scoring
RESCORED_FIELDS = ("task", "dataset", "split", "split_set", "metrics", "method")


def rescored(result: dict, submission: Path, datasets_root, *, source=None) -> dict:
    """``result`` marked ``"scored"`` after scoring ``submission`` again to the same numbers.

    Raises
    ------
    UserError
        The re-scoring differs (naming the first differing field), or the submission's SHA-256
        is not the one the result records.
    """
    from nyud.metrics.options import ScoreOptions
    from nyud.metrics.scoring import score_submission
    from nyud.store import DatasetStore

    options = ScoreOptions.from_dict(result.get("options", {}))
    ds = DatasetStore(datasets_root).open(result["dataset"]["name"], result["dataset"]["version"])
    fresh = score_submission(submission, ds, split=result["split"], split_set=result["split_set"],
                             options=options)
    recorded_sha = (result.get("submission") or {}).get("sha256")
    if recorded_sha is not None and recorded_sha != fresh["submission"]["sha256"]:
        raise UserError("the submission is not the one the result was scored from", path=submission,
                        field="submission.sha256", expected=recorded_sha, got=fresh["submission"]["sha256"])
    for key in RESCORED_FIELDS:
        if fresh.get(key) != result.get(key):
            raise UserError("re-scoring the submission gives other numbers: the result is not "
                            "recorded", path=source, field=key, expected=_short(fresh.get(key)),
                            got=_short(result.get(key)))
    return {**result, "provenance": "scored",
            "submission": {**(result.get("submission") or {}), "sha256": fresh["submission"]["sha256"]}}


def _short(value) -> str:
    text = json.dumps(value, sort_keys=True, default=str)
    return text if len(text) <= 120 else text[:117] + "..."


def run_list(args) -> int:
    from nyud.leaderboard.schema import scalar_metrics

    with _open(args) as store:
        results = store.results(task=args.task, dataset=args.dataset, method=args.method)
        if args.json:
            print(json.dumps([{"id": r.id, **r.to_result()} for r in results], indent=2))
            return 0
        if not results:
            print("no results", file=sys.stderr)
            return 0
        import pandas as pd

        from nyud.leaderboard.site import _flat_metrics, is_percent

        def shown(key: str, value: float):
            return (f"{key} (%)", round(100 * value, 1)) if is_percent(key) else (key, round(value, 4))

        def metrics_of(result) -> dict:
            # scalars, and a curve metric (boundary-band error) by its mean over the widths
            flat = {k: v for k, v in _flat_metrics(result.metrics).items() if "[" not in k}
            return {**scalar_metrics(result.metrics), **flat}

        rows = [{"id": r.id, "method": r.method, "task": r.task, "dataset": r.dataset,
                 "split": r.split, "split_set": r.split_set, "scored_at": r.scored_at,
                 **dict(shown(key, value) for key, value in metrics_of(r).items())}
                for r in results]
        print(pd.DataFrame(rows).fillna("").to_string(index=False))
        print("fractions in per cent (%); --json gives the stored values")
    return 0


def run_remove(args) -> int:
    with _open(args) as store:
        store.remove(args.id)
    print(f"removed result {args.id}")
    return 0


def run_tables(args) -> int:
    from nyud.leaderboard.tables import write_tables

    with _open(args) as store:
        report = write_tables(store, args.output, dataset=args.dataset, split=args.split)
    for line in report.lines():
        print(line)
    return 0


def run_plots(args) -> int:
    from nyud.leaderboard.plots import write_plots

    with _open(args) as store:
        report = write_plots(store, args.output, dataset=args.dataset, split=args.split,
                             datasets_root=store_root(args), submissions_root=args.submissions,
                             figure_8_4=args.figure_8_4, real_frame=args.real_frame, workers=args.workers)
    for line in report.lines():
        print(line)
    return 0


def run_html(args) -> int:
    from nyud.leaderboard.site import write_site

    with _open(args) as store:
        index = write_site(store, args.output, dataset=args.dataset, split=args.split,
                           datasets_root=store_root(args), submissions_root=args.submissions,
                           figure_8_4=args.figure_8_4, real_frame=args.real_frame, workers=args.workers)
    print(index)
    return 0


def run(args) -> int:  # the protocol's entry point; each subcommand sets its own func
    return args.func(args)
