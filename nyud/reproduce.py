"""``nyud reproduce``: the whole benchmark in one command, resumable by content hash.

    nyud reproduce --preset demo|benchmark [--workers N | --scheduler ADDRESS] [-o DIR]
    nyud reproduce --dataset NAME@VERSION [--store ROOT] [-o DIR]

With a preset: synthesise the rooms (``nyud synth``), extract and register the labelled frames,
fill their depth, import the LabelMe polygons and support relations, and build the dataset
version with the protocol's split sets. With ``--dataset``: use a version already in the store
(e.g. the official ``nyu_depth_v2_labeled.mat`` imported with ``nyud import nyu-mat --splits
splits.mat``). Then every registered baseline (``nyud baseline list``: the entry-point registry,
so baselines other packages add are included) is fitted, run and scored with the protocol of
the leaderboard table it belongs to (:data:`PROTOCOLS`), and the tables, plots and page are
regenerated.

Protocols (keyed by the leaderboard table, :func:`protocol_for`)
-----------------------------------------------------------------
============  ==============================================================  ============
tables        split sets                                                       thesis
============  ==============================================================  ============
4.1 4.2 4.3   every ``random_*`` split set: ten random 60/40 splits            §4.6
5.3           ``thirds``: one random train/val/test split of equal sizes       §5.9.3
Fig. 8.4      ``shapes``: the 80 train / 80 test synthetic shapes              §8.5.1
other         ``default`` (the official 795/654 split after an nyu-mat import) —
============  ==============================================================  ============

A protocol whose split sets the dataset lacks falls back to ``default`` and says so (in the
log and in the step record); nothing is silently substituted.

Resuming
--------
Every step has an *input key*: the SHA-256 of its parameters, the nyud version and the content
hashes of what it reads (files hashed by content; a dataset version by its manifest's content
hash). ``DIR/reproduce-state.json`` records each finished step's key and the content hash of
what it wrote. A step is skipped when its key is unchanged and its outputs still hash to what was
recorded; otherwise it is run again (and so is everything after it, whose keys change).

Parallelism
-----------
Synthesis, extraction and filling run scene- and frame-parallel on dask (``--workers`` local
processes or ``--scheduler ADDRESS``); the baseline jobs (method × split set) run in parallel on
the same cluster, each one ``nyud baseline fit`` + ``predict`` + ``nyud score --record`` (the
results store takes concurrent writers).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from nyud import __version__
from nyud.errors import UserError
from nyud.io import atomic_write_text

STATE_FILE = "reproduce-state.json"


@dataclass(frozen=True)
class Preset:
    """A synthetic dataset size and its split sets (the demo and the full benchmark)."""

    name: str
    scenes: int
    seed: int = 0
    labelled: int = 3
    duration: float = 1.0
    calibration_views: int = 18
    dataset: str = "synthetic"
    version: str = "1.0.0"
    random_splits: int = 10
    extents: bool = True

    @property
    def splits(self) -> dict:
        """The split configuration of the build (nyud.splits): scene-disjoint default, equal
        thirds (Table 5.3) and ``random_splits`` random scene-level 60/40 splits (Tables 4.1-4.3)."""
        return {"seed": self.seed,
                "sets": [{"name": "default", "kind": "scene-disjoint", "train": 0.6},
                         {"name": "thirds", "kind": "thirds"},
                         {"name": "random", "kind": "random", "count": self.random_splits, "train": 0.6,
                          "by": "scene"}]}

    @property
    def reduced(self) -> str | None:
        """What this preset leaves out of the full protocol, or ``None``."""
        if self.random_splits < 10:
            return (f"reduced protocol: {self.random_splits} of the thesis's 10 random 60/40 splits "
                    "for Tables 4.1-4.3 (the full protocol is `nyud reproduce --preset benchmark`)")
        return None


PRESETS = {
    # what `make demo` runs: 12 rooms, 3 labelled frames each (the demo's budget; its method
    # stages run reduced protocols on it and say so)
    "demo": Preset("demo", scenes=12),
    # the full protocol: about 150 rooms, ~450 labelled frames, ten random splits
    "benchmark": Preset("benchmark", scenes=150),
}


@dataclass(frozen=True)
class Protocol:
    """Which split sets a table's methods are trained and scored on."""

    name: str
    split_sets: str  # "default", "thirds", "shapes", or "random_*" (a prefix)
    reference: str


PROTOCOLS = {
    "random-60-40": Protocol("random-60-40", "random_*", "thesis §4.6: ten random 60/40 train/test splits"),
    "equal-thirds": Protocol("equal-thirds", "thirds", "thesis §5.9.3: one random train/val/test split of equal sizes"),
    "shapes-80-80": Protocol("shapes-80-80", "shapes", "thesis §8.5.1: 80 train / 80 test synthetic shapes"),
    "default": Protocol("default", "default", "the dataset's default split (the official 795/654 split for NYU V2)"),
}
#: the leaderboard table -> protocol; tables not named use "default"
TABLE_PROTOCOLS = {"4.1": "random-60-40", "4.2": "random-60-40", "4.3": "random-60-40",
                   "5.3": "equal-thirds", "fig-8.4": "shapes-80-80"}
#: per-frame ground truth (dataset extras) a task's scoring needs; its methods are not run without it
TASK_GROUND_TRUTH = {"extent": ("extent",), "completion": ("completion_occupied", "completion_evaluated")}
#: methods of thesis Figure 8.4 (a plot, not a table): boundary-band error on the shape set
FIGURE_8_4_METHODS = ("extent-graphcut-4", "extent-graphcut-8", "extent-patchmatch", "extent-ccrf")


def table_of(method: str) -> str | None:
    """The leaderboard table a method's results belong to (``fig-8.4`` for Figure 8.4)."""
    from nyud.leaderboard.tables import TABLES

    for spec in TABLES:
        if method in spec.methods:
            return spec.id
    return "fig-8.4" if method in FIGURE_8_4_METHODS else None


def protocol_for(method: str) -> Protocol:
    return PROTOCOLS[TABLE_PROTOCOLS.get(table_of(method) or "", "default")]


def split_sets_for(protocol: Protocol, available: Sequence[str]) -> tuple[list[str], str | None]:
    """The split sets of ``available`` a protocol runs on, and a note when it falls back."""
    if protocol.split_sets.endswith("*"):
        chosen = sorted(s for s in available if s.startswith(protocol.split_sets[:-1]))
    else:
        chosen = [protocol.split_sets] if protocol.split_sets in available else []
    if chosen:
        return chosen, None
    return ["default"], (f"the dataset has no split set '{protocol.split_sets}' for protocol "
                         f"{protocol.name} ({protocol.reference}); ran on 'default' instead")


# -- hashing -----------------------------------------------------------------------------------
def _sha() -> Any:
    return hashlib.sha256()


def hash_json(value: Any) -> str:
    return hashlib.sha256(json.dumps(value, sort_keys=True, default=str).encode()).hexdigest()


def hash_tree(path: Path) -> str:
    """Content hash of a file or folder: every file's relative path and bytes, in name order."""
    path = Path(path)
    digest = _sha()
    if path.is_file():
        files = [path]
        base = path.parent
    elif path.is_dir():
        files = sorted(p for p in path.rglob("*") if p.is_file())
        base = path
    else:
        return "missing"
    for file in files:
        digest.update(file.relative_to(base).as_posix().encode() + b"\0")
        with open(file, "rb") as handle:
            digest.update(hashlib.file_digest(handle, "sha256").digest())
    return digest.hexdigest()


# -- steps -------------------------------------------------------------------------------------
@dataclass
class StepRecord:
    key: str
    outputs: str
    seconds: float
    note: str = ""


class State:
    """``DIR/reproduce-state.json``: the finished steps."""

    def __init__(self, path: Path):
        self.path = path
        self.steps: dict[str, dict] = {}
        if path.is_file():
            try:
                self.steps = json.loads(path.read_text(encoding="utf-8")).get("steps", {})
            except (json.JSONDecodeError, UnicodeDecodeError, AttributeError):
                self.steps = {}  # an unreadable state only means "run everything again"

    def done(self, name: str, key: str, outputs: Callable[[], str]) -> bool:
        record = self.steps.get(name)
        return bool(record) and record.get("key") == key and record.get("outputs") == outputs()

    def record(self, name: str, record: StepRecord) -> None:
        self.steps[name] = asdict(record)
        atomic_write_text(self.path, json.dumps({"schema": "nyud.reproduce-state/1", "steps": self.steps},
                                                indent=1, sort_keys=True) + "\n")


@dataclass
class Reproduction:
    """Where a reproduction writes, and how it runs."""

    out: Path
    workers: int = 1
    scheduler: str | None = None
    store_root: Path | None = None
    methods: tuple[str, ...] | None = None
    log: Callable[[str], None] = print
    skip: tuple[str, ...] = ()
    timings: dict[str, float] = field(default_factory=dict)
    skipped: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    failed: list[str] = field(default_factory=list)

    @property
    def datasets(self) -> Path:
        return self.store_root or self.out / "datasets"

    @property
    def db(self) -> Path:
        return self.out / "leaderboard.sqlite"

    def parallel_args(self) -> list[str]:
        return ["--scheduler", self.scheduler] if self.scheduler else ["--workers", str(self.workers)]

    def step(self, state: State, name: str, key: str, outputs: Callable[[], str], run: Callable[[], str | None]) -> None:
        """Run ``run`` unless ``name`` is done with ``key``; record it."""
        if state.done(name, key, outputs):
            self.log(f"reproduce: {name}: unchanged (inputs {key[:12]}), skipped")
            self.skipped.append(name)
            return
        self.log(f"reproduce: {name} ...")
        t0 = time.perf_counter()
        note = run() or ""
        seconds = time.perf_counter() - t0
        self.timings[name] = seconds
        state.record(name, StepRecord(key, outputs(), round(seconds, 2), note))
        self.log(f"reproduce: {name}: done in {seconds:.1f} s" + (f" ({note})" if note else ""))


def _cli(argv: Sequence[str]) -> None:
    """Run one nyud command in this process; a failure stops the reproduction with its message."""
    from nyud.cli import main

    code = main(["--quiet", *argv])
    if code != 0:
        raise UserError(f"step failed: nyud {' '.join(argv)} (exit {code})")


# -- the dataset -------------------------------------------------------------------------------
def build_preset(run: Reproduction, state: State, preset: Preset) -> str:
    """Synth -> extract -> fill -> LabelMe import -> build; returns ``NAME@VERSION``."""
    out = run.out
    synth, frames, filled, annotations = out / "synth", out / "frames", out / "frames-filled", out / "annotations"
    # the synthesis depends on these only (not on the split sets or the dataset name)
    params = {k: getattr(preset, k) for k in ("scenes", "seed", "labelled", "duration", "calibration_views")}
    synth_key = hash_json({"step": "synth", **params, "nyud": __version__})

    def do_synth():
        _rmtree(synth)
        args = ["synth", "--scenes", str(preset.scenes), "--seed", str(preset.seed),
                "--labelled", str(preset.labelled), "--duration", str(preset.duration),
                "--calibration-views", str(preset.calibration_views), "-o", str(synth)]
        _cli(args + run.parallel_args())
    run.step(state, "synth", synth_key, lambda: hash_tree(synth), do_synth)
    synth_hash = state.steps["synth"]["outputs"]

    extract_key = hash_json({"step": "extract", "synth": synth_hash, "nyud": __version__})

    def do_extract():
        _rmtree(frames)
        _cli(["extract", str(synth / "scenes"), "-o", str(frames), "--select", f"labelled:{synth / 'labelme'}",
              *run.parallel_args()])
    run.step(state, "extract", extract_key, lambda: hash_tree(frames), do_extract)

    fill_key = hash_json({"step": "fill", "frames": state.steps["extract"]["outputs"], "method": "colorization",
                          "nyud": __version__})

    def do_fill():
        _rmtree(filled)
        _cli(["fill", str(frames), "-o", str(filled), "--method", "colorization", *run.parallel_args()])
    run.step(state, "fill", fill_key, lambda: hash_tree(filled), do_fill)

    import_key = hash_json({"step": "labelme-import", "labelme": hash_tree(synth / "labelme"),
                            "support": hash_tree(synth / "support"), "nyud": __version__})

    def do_import():
        _rmtree(annotations)
        _cli(["labelme", "import", str(synth / "labelme"), "--support", str(synth / "support"),
              "-o", str(annotations)])
    run.step(state, "labelme-import", import_key, lambda: hash_tree(annotations), do_import)

    ref = f"{preset.dataset}@{preset.version}"
    config = out / "split-config.json"
    atomic_write_text(config, json.dumps(preset.splits, indent=1) + "\n")
    build_key = hash_json({"step": "build", "frames": state.steps["fill"]["outputs"],
                           "annotations": state.steps["labelme-import"]["outputs"],
                           "extents": hash_tree(synth / "extents") if preset.extents else None,
                           "splits": preset.splits,
                           "nyud": __version__})

    def do_build():
        from nyud.store import DatasetStore

        store = DatasetStore(run.datasets)
        if preset.version in _versions(store, preset.dataset):
            raise UserError(f"{ref} is already in the store {run.datasets} but was built from other "
                            "inputs; versions are immutable, so reproduce into a new -o folder "
                            "(or remove that store)", path=run.datasets)
        args = ["build", "--frames", str(filled), "--annotations", str(annotations), "--name", preset.dataset,
                "--version", preset.version, "--splits", str(config), "--store", str(run.datasets)]
        if preset.extents and (synth / "extents").is_dir():
            args += ["--extents", str(synth / "extents")]
        _cli(args)
    run.step(state, "build", build_key, lambda: _dataset_hash(run.datasets, ref), do_build)
    return ref


def _versions(store, name: str) -> list[str]:
    try:
        return list(store.versions(name))
    except Exception:  # noqa: BLE001 - no such dataset yet
        return []


def _dataset_hash(root: Path, ref: str) -> str:
    from nyud.cli.common import parse_dataset_ref
    from nyud.store import DatasetStore

    parsed = parse_dataset_ref(ref)
    try:
        with DatasetStore(root).open(parsed.name, parsed.version) as ds:
            return ds.content_hash
    except Exception:  # noqa: BLE001 - missing or unreadable: the step must run
        return "missing"


def _rmtree(path: Path) -> None:
    import shutil

    if path.exists():
        shutil.rmtree(path)


# -- baselines ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class Job:
    """One baseline on one split set: fit on ``train``, predict and score ``test``."""

    method: str
    task: str
    split_set: str
    protocol: str

    @property
    def slug(self) -> str:
        return self.method if self.split_set == "default" else f"{self.method}@{self.split_set}"


def plan_jobs(methods: Sequence[tuple[str, str]], splits: dict) -> tuple[list[Job], list[str]]:
    """Every (method, split set) job of the registered methods, and the fallback notes."""
    jobs, notes = [], []
    for method, task in methods:
        protocol = protocol_for(method)
        chosen, note = split_sets_for(protocol, list(splits))
        if note:
            notes.append(f"{method}: {note}")
        jobs += [Job(method, task, s, protocol.name) for s in chosen if "test" in splits.get(s, {})]
    return jobs, notes


def run_job(job: Job, ref: str, datasets: str, out: str, db: str) -> dict:
    """``nyud baseline fit`` + ``predict`` + ``nyud score --record`` of one job (in a worker).

    A failing job returns ``{"error": message}``: one broken baseline never stops the others.
    """
    t0 = time.perf_counter()
    try:
        return _run_job(job, ref, datasets, out, db)
    except Exception as exc:  # noqa: BLE001 - reported per job, the reproduction goes on
        return {"error": f"{type(exc).__name__}: {exc}", "seconds": time.perf_counter() - t0}


def _run_job(job: Job, ref: str, datasets: str, out: str, db: str) -> dict:
    root = Path(out)
    model = root / "models" / f"{job.slug}.zip"
    submission = root / "submissions" / job.slug
    result = root / "results" / f"{job.slug}.json"
    cache = root / "cache" / "baseline-features"
    t0 = time.perf_counter()
    _rmtree(submission)
    log = root / "logs" / f"{job.slug}.log"
    log.parent.mkdir(parents=True, exist_ok=True)
    # the commands' output (and a failure's list of problems) goes to the job's log, not the console
    with open(log, "w", encoding="utf-8") as handle, contextlib.redirect_stdout(handle), \
            contextlib.redirect_stderr(handle):
        try:
            _fit_predict_score(job, ref, datasets, root, db, model, submission, result, cache)
        except UserError as exc:
            raise UserError(f"{exc} (details: {log})") from None
    return {"result": str(result), "seconds": time.perf_counter() - t0}


def _fit_predict_score(job: Job, ref: str, datasets: str, root: Path, db: str, model: Path,
                       submission: Path, result: Path, cache: Path) -> None:
    common = ["--dataset", ref, "--split-set", job.split_set, "--store", datasets, "--cache", str(cache)]
    _cli(["baseline", "fit", job.method, *common, "-o", str(model)])
    _cli(["baseline", "predict", job.method, "--model", str(model), *common, "--split", "test",
          "--diagnostics", str(root / "results" / f"{job.slug}.diagnostics.json"), "-o", str(submission)])
    _cli(["score", str(submission), "--split", "test", "--split-set", job.split_set, "--store", datasets,
          "-o", str(result), "--record", "--db", db])


def run_baselines(run: Reproduction, state: State, ref: str) -> None:
    from nyud.baselines import registry
    from nyud.cli.common import parse_dataset_ref
    from nyud.store import DatasetStore

    parsed = parse_dataset_ref(ref)
    with DatasetStore(run.datasets).open(parsed.name, parsed.version) as ds:
        splits, content_hash = ds.splits, ds.content_hash
        probe = next(iter(ds.frame_ids), None)
        extras = set(ds.extra_names(probe)) if probe is not None else set()
    names = registry.available()
    if run.methods is not None:
        unknown = sorted(set(run.methods) - set(names))
        if unknown:
            raise UserError("no such baseline", field="--methods", expected=f"some of {names}", got=unknown)
        names = [n for n in names if n in run.methods]
    if run.skip:
        from fnmatch import fnmatchcase

        left_out = [n for n in names if any(fnmatchcase(n, pattern) for pattern in run.skip)]
        if left_out:
            run.notes.append(f"not run here (--skip {' '.join(run.skip)}): {', '.join(left_out)}")
            run.log(f"reproduce: {run.notes[-1]}")
        names = [n for n in names if n not in left_out]
    methods = [(n, registry.get(n).task) for n in names]
    for task, needed in TASK_GROUND_TRUTH.items():
        if set(needed) <= extras:
            continue
        lacking = [n for n, t in methods if t == task]
        if lacking:
            run.notes.append(f"{ref} has no {task} ground truth ({', '.join(needed)}): not run: "
                             f"{', '.join(lacking)}")
            run.log(f"reproduce: {run.notes[-1]}")
        methods = [(n, t) for n, t in methods if t != task]
    jobs, notes = plan_jobs(methods, splits)
    for note in notes:
        run.log(f"reproduce: reduced protocol: {note}")
    run.notes += notes
    todo = []
    for job in jobs:
        key = hash_json({"step": "baseline", "method": job.method, "split_set": job.split_set,
                         "dataset": content_hash, "nyud": __version__})
        name = f"baseline {job.slug}"
        result = run.out / "results" / f"{job.slug}.json"
        if state.done(name, key, lambda r=result: hash_tree(r)):
            run.skipped.append(name)
            continue
        todo.append((job, key, name))
    run.log(f"reproduce: {len(jobs)} baseline jobs ({len(methods)} methods), {len(jobs) - len(todo)} "
            f"unchanged, {len(todo)} to run")
    if not todo:
        return
    for folder in ("models", "submissions", "results"):
        (run.out / folder).mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    args = [(job, ref, str(run.datasets), str(run.out), str(run.db)) for job, _key, _name in todo]
    if run.workers > 1 or run.scheduler:
        from nyud.parallel import run_jobs

        outcomes = run_jobs(run_job, args, workers=run.workers, scheduler=run.scheduler,
                            desc="baselines", key="baseline")
    else:
        outcomes = [run_job(*a) for a in args]
    for (job, key, name), outcome in zip(todo, outcomes):
        result = run.out / "results" / f"{job.slug}.json"
        if "error" in outcome:
            run.failed.append(f"{job.slug}: {outcome['error']}")
            run.log(f"reproduce: FAILED {job.slug}: {outcome['error']}")
            continue
        state.record(name, StepRecord(key, hash_tree(result), round(outcome["seconds"], 2), job.protocol))
        run.timings[name] = outcome["seconds"]
    run.timings["baselines (wall)"] = time.perf_counter() - t0


#: the segmentation the Segmentation columns of Tables 7.3/7.4 run on (thesis section 7.3: the
#: greedy instance segmentation of section 5.2)
SEGMENTATION_METHOD = "instance-greedy-rgbd"


def run_segmentation_columns(run: Reproduction, state: State, ref: str) -> None:
    """The Segmentation columns of Tables 7.3/7.4, after the baseline jobs: the training frames
    are segmented with the default split's ``instance-greedy-rgbd`` model, and every support /
    structure method that ran on ground-truth regions is trained on those segments (ground truth
    transferred, as the ECCV'12 code) and run on the test submission's segments
    (:mod:`nyud.baselines.support.run_tables`)."""
    from nyud.baselines.support.run_tables import METHODS
    from nyud.baselines.support.run_tables import main as run_tables

    methods = [m for m in METHODS if (run.out / "results" / f"{m}.json").is_file()]
    model = run.out / "models" / f"{SEGMENTATION_METHOD}.zip"
    test_seg = run.out / "submissions" / SEGMENTATION_METHOD
    if not methods:
        return
    if not (model.is_file() and test_seg.is_dir()):
        run.notes.append(f"Segmentation columns of Tables 7.3/7.4 not run: no {SEGMENTATION_METHOD} "
                         "model and test submission (default split)")
        run.log(f"reproduce: {run.notes[-1]}")
        return
    train_seg = run.out / "submissions" / f"{SEGMENTATION_METHOD}.train"
    key = hash_json({"step": "segmentation-columns", "model": hash_tree(model), "test": hash_tree(test_seg),
                     "methods": methods, "dataset": _dataset_hash(run.datasets, ref), "nyud": __version__})

    def outputs() -> str:
        return hash_json([hash_tree(run.out / "results" / f"{m}.segmentation.json") for m in methods])

    def go() -> str:
        _cli(["--quiet", "baseline", "predict", SEGMENTATION_METHOD, "--model", str(model), "--dataset", ref,
              "--split", "train", "--store", str(run.datasets), *run.parallel_args(), "-o", str(train_seg)])
        code = run_tables(["--dataset", ref, "--out", str(run.out), "--store", str(run.datasets),
                           "--segmentation-train", str(train_seg), "--segmentation-test", str(test_seg),
                           "--methods", *methods])
        if code:
            raise UserError("the Segmentation columns of Tables 7.3/7.4 failed", field="run_tables", got=code)
        return f"{len(methods)} methods on {SEGMENTATION_METHOD}"

    try:
        run.step(state, "segmentation columns (Tables 7.3/7.4)", key, outputs, go)
    except UserError as exc:        # like a failed baseline job: reported, the reproduction goes on
        run.failed.append(f"segmentation columns: {exc}")
        run.log(f"reproduce: FAILED segmentation columns: {exc}")


def regenerate(run: Reproduction) -> Path | None:
    """Tables, plots and page from the results store (always rewritten: they are cheap)."""
    if not run.db.is_file():
        run.log("reproduce: no results were recorded; no tables, plots or page")
        return None
    from nyud.leaderboard.site import write_site
    from nyud.leaderboard.store import ResultsStore

    t0 = time.perf_counter()
    with ResultsStore(run.db) as store:
        index = write_site(store, run.out / "leaderboard", datasets_root=run.datasets,
                           submissions_root=run.out / "submissions")
    run.timings["leaderboard"] = time.perf_counter() - t0
    return index


def reproduce(out: Path, *, preset: str | Preset | None = None, dataset: str | None = None, workers: int = 1,
              scheduler: str | None = None, store_root: Path | None = None,
              methods: Sequence[str] | None = None, log: Callable[[str], None] = print,
              page: bool = True, skip: Sequence[str] = ()) -> Reproduction:
    """Run (or resume) a reproduction; returns what ran, what was skipped and the timings."""
    if (preset is None) == (dataset is None):
        raise UserError("give exactly one of --preset and --dataset", field="--preset/--dataset")
    if isinstance(preset, str):
        if preset not in PRESETS:
            raise UserError("no such preset", field="--preset", expected=sorted(PRESETS), got=preset)
        preset = PRESETS[preset]
    import warnings

    warnings.filterwarnings("ignore", message="Port .* is already in use", category=UserWarning)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    run = Reproduction(out, workers, scheduler, store_root, tuple(methods) if methods else None, log,
                       skip=tuple(skip))
    state = State(out / STATE_FILE)
    t0 = time.perf_counter()
    if preset is not None:
        if preset.reduced:
            log(f"reproduce: preset {preset.name}: {preset.reduced}")
            run.notes.append(preset.reduced)
        ref = build_preset(run, state, preset)
    else:
        ref = dataset
        if _dataset_hash(run.datasets, ref) == "missing":
            from nyud.cli.common import parse_dataset_ref
            from nyud.store import DatasetStore

            parsed = parse_dataset_ref(ref)
            DatasetStore(run.datasets).open(parsed.name, parsed.version)  # raises the store's message
    run_baselines(run, state, ref)
    run_segmentation_columns(run, state, ref)
    index = regenerate(run) if page else None
    run.timings["total"] = time.perf_counter() - t0
    summary = {"dataset": ref, "preset": None if preset is None else preset.name, "workers": workers, "scheduler": scheduler,
               "timings_s": {k: round(v, 1) for k, v in run.timings.items()},
               "skipped_unchanged": run.skipped, "notes": run.notes, "failed": run.failed,
               "page": None if index is None else str(index), "nyud": __version__,
               "python": sys.version.split()[0]}
    atomic_write_text(out / "reproduce-summary.json", json.dumps(summary, indent=1) + "\n")
    if index is not None:
        log(f"reproduce: page {index}")
    log(f"reproduce: finished in {run.timings['total']:.1f} s ({len(run.skipped)} unchanged steps skipped"
        + (f", {len(run.failed)} baseline job(s) FAILED" if run.failed else "")
        + f"); summary {out / 'reproduce-summary.json'}")
    return run
