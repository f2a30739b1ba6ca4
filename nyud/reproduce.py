"""``nyud reproduce``: the whole benchmark in one command, resumable by content hash.

    nyud reproduce --preset demo|benchmark [--workers N | --scheduler ADDRESS] [-o DIR]
    nyud reproduce --dataset NAME@VERSION [--store ROOT] [-o DIR]
        [--methods NAME ...] [--skip PATTERN ...] [--split-sets PATTERN ...] [--set METHOD:KEY=VALUE ...]

With a preset: synthesise the rooms (``nyud synth --preset NAME``: the capture sizes are
:data:`nyud.synth.generator.PRESETS`), write their scene-completion truth (``nyud
synth-completion``), extract and register the labelled frames, fill their depth, import the
LabelMe polygons and support relations, and build the dataset version with the protocol's split
sets, the true support extents and the completion truth. With ``--dataset``: use a version
already in the store (e.g. the official ``nyu_depth_v2_labeled.mat`` imported with ``nyud import
nyu-mat --splits splits.mat``); when it lacks the protocols' split sets, a new patch version with
them added is stored (:func:`ensure_protocol_splits`; the given version is never changed). Then
every registered baseline (``nyud baseline list``: the entry-point registry, so baselines other
packages add are included) is fitted, run and scored with the protocol of the leaderboard table
it belongs to (:data:`PROTOCOLS`), the support and structure methods are also run on the regions
of the segmentation method (:data:`SEGMENTATION_METHOD`; the Segmentation columns of Tables
7.3/7.4), the Figure 8.4 shape benchmark runs (``nyud synth-shapes`` + ``nyud
shapes-benchmark``), and the tables, plots and page are regenerated.

Protocols (keyed by the leaderboard table, :func:`protocol_for`)
-----------------------------------------------------------------
============  ==============================================================  ============
tables        split sets                                                       thesis
============  ==============================================================  ============
4.1 4.2 4.3   every ``random_*`` split set: ten random 60/40 splits by scene   §4.6
5.3           ``thirds``: one random train/val/test split of equal sizes       §5.9.3
7.3 7.4       ``default``, on ground-truth regions and on segmented regions    §7.3
Fig. 8.4      the 80 train / 80 test synthetic shapes (not a dataset split)    §8.5.1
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
results store takes concurrent writers). A lone local job runs in this process, and a method
whose config has a ``workers`` field gets ``--workers`` (:func:`lone_job_workers`).

Parts and stated reduced protocols
----------------------------------
``--split-sets PATTERN ...`` runs only the matching split sets of the multi-split protocol
(:func:`plan_jobs`; the log, summary and page say how many of its split sets ran).
``--set METHOD:KEY=VALUE`` passes ``--set KEY=VALUE`` to the matching methods' ``nyud baseline
fit`` (:func:`parse_overrides`, checked before any work); a result-changing key is in the job's
resume key (:func:`job_key`), marks its result as a reduced/changed protocol
(:func:`nyud.baselines.interface.protocol_note`, the mark ``fit --frames`` uses too) and gives
the job its own file names, ``<slug>.set-<6 hex>`` (:attr:`Job.suffix`), so the protocol's files
are never replaced. A changed :data:`SEGMENTATION_METHOD` gives the Segmentation columns their
own segmentation and their own (marked) jobs (:func:`segmentation_jobs`).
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
from nyud.errors import UserError, ValidationError
from nyud.io import atomic_write_text, exclusive_lock
from nyud.parallel import release_free_memory

STATE_FILE = "reproduce-state.json"


@dataclass(frozen=True)
class Preset:
    """A reproduction preset: the capture of ``nyud synth --preset NAME`` plus its protocol.

    The capture's size (scenes, labelled frames per scene, capture duration) comes from the one
    preset list, :data:`nyud.synth.generator.PRESETS` (``synth_preset``); ``synth_overrides``
    (``(("scenes", 3), ...)``, empty for the named presets) only serve small custom runs and tests.
    On top of the capture: the split sets of the build, the extra ground truth the build attaches
    (support extents, scene completion) and the size of the Figure 8.4 shape benchmark.
    """

    name: str
    synth_preset: str = ""
    synth_overrides: tuple[tuple[str, Any], ...] = ()
    seed: int = 0
    calibration_views: int = 18
    dataset: str = "synthetic"
    version: str = "1.0.0"
    random_splits: int = 10
    extents: bool = True
    completion: bool = True
    #: occlusions per prototype of the Figure 8.4 shape set (thesis: 10 -> 80 train + 80 test)
    shapes_per_shape: int = 10
    #: ``nyud shapes-benchmark --protocol``: "full" grids, or the demo's smaller ones
    shapes_protocol: str = "full"
    #: further split sets of the build (``nyud.splits`` specs), for a demo stage's reduced protocol
    extra_split_sets: tuple[dict, ...] = ()
    #: class set the ``default`` split's parts cover (``nyud.splits`` "cover"), or None: the demo's
    #: 12 rooms show some classes in one or two scenes only, which a plain size rule can leave out
    #: of the test part
    cover_classes: str | None = None

    @property
    def synth(self):
        """The :class:`nyud.synth.generator.SynthConfig` this preset synthesises."""
        from nyud.synth.generator import preset_config

        return preset_config(self.synth_preset or self.name, seed=self.seed,
                             calibration_views=self.calibration_views, **dict(self.synth_overrides))

    @property
    def scenes(self) -> int:
        return self.synth.scenes

    def synth_args(self) -> list[str]:
        """``nyud synth`` arguments: the named preset, and the overrides (if any) spelled out."""
        flags = {"scenes": "--scenes", "labelled_per_scene": "--labelled", "duration": "--duration"}
        args = ["--preset", self.synth_preset or self.name, "--seed", str(self.seed),
                "--calibration-views", str(self.calibration_views)]
        for key, value in self.synth_overrides:
            if key not in flags:
                raise UserError("unknown synth override", field="synth_overrides",
                                expected=sorted(flags), got=key)
            args += [flags[key], str(value)]
        return args

    @property
    def splits(self) -> dict:
        """The split configuration of the build (nyud.splits): scene-disjoint default, equal
        thirds (Table 5.3) and ``random_splits`` random scene-level 60/40 splits (Tables 4.1-4.3)."""
        config = protocol_split_config(self.seed, self.random_splits, default=True)
        if self.cover_classes:
            config["sets"][0]["cover"] = self.cover_classes
        config["sets"] += [dict(spec) for spec in self.extra_split_sets]
        return config

    @property
    def reduced(self) -> str | None:
        """What this preset leaves out of the full protocol, or ``None``."""
        cuts = []
        if self.random_splits < 10:
            cuts.append(f"{self.random_splits} of the thesis's 10 random 60/40 splits for Tables 4.1-4.3")
        if self.shapes_per_shape < 10 or self.shapes_protocol != "full":
            cuts.append(f"Figure 8.4's shape benchmark on {self.shapes_per_shape} of 10 occlusions per "
                        f"prototype ({8 * self.shapes_per_shape} + {8 * self.shapes_per_shape} images, "
                        "not 80 + 80)" + (" with smaller parameter grids" if self.shapes_protocol != "full"
                                          else ""))
        if not cuts:
            return None
        return "reduced protocol: " + "; ".join(cuts) + " (the full protocol is `nyud reproduce --preset benchmark`)"


def protocol_split_config(seed: int = 0, random_splits: int = 10, *, default: bool) -> dict:
    """The split sets the protocols need: ``random_*`` (ten random 60/40 splits by scene,
    Tables 4.1-4.3), ``thirds`` (Table 5.3) and, for a new build, a scene-disjoint 60/40
    ``default``."""
    sets = [{"name": "default", "kind": "scene-disjoint", "train": 0.6}] if default else []
    # count 1 would name the set plain "random": keep the random_NN names the protocol looks for
    random = ({"name": "random", "count": random_splits} if random_splits > 1 else {"name": "random_00"})
    sets += [{"name": "thirds", "kind": "thirds"},
             {**random, "kind": "random", "train": 0.6, "by": "scene"}]
    return {"seed": seed, "sets": sets}


#: demo stage 48's reduced protocol for chapter 8's dataset methods (a plane forest per frame
#: costs seconds): one scene (3 frames) trains, two (4 frames) are tested, the other rooms unused
DEMO_COMPLETION_SPLIT = {"name": "completion-demo", "kind": "scene-disjoint", "parts": ["train", "test", "unused"],
                         "fractions": [0.09, 0.12, 0.79]}

PRESETS = {
    # what `make demo` runs: nyud synth's "demo" capture (12 rooms, 3 labelled frames each); its
    # method stages run reduced protocols on it and say so
    "demo": Preset("demo", shapes_per_shape=1, shapes_protocol="demo", extra_split_sets=(DEMO_COMPLETION_SPLIT,),
                   cover_classes="nyu13"),
    # the full protocol: nyud synth's "benchmark" capture (150 rooms, ~450 labelled frames)
    "benchmark": Preset("benchmark"),
}


@dataclass(frozen=True)
class Protocol:
    """Which split sets a table's methods are trained and scored on."""

    name: str
    split_sets: str  # "default", "thirds", or "random_*" (a prefix)
    reference: str


PROTOCOLS = {
    "random-60-40": Protocol("random-60-40", "random_*", "thesis §4.6: ten random 60/40 train/test splits"),
    "equal-thirds": Protocol("equal-thirds", "thirds", "thesis §5.9.3: one random train/val/test split of equal sizes"),
    "default": Protocol("default", "default", "the dataset's default split (the official 795/654 split for NYU V2)"),
}
#: the leaderboard table -> protocol; tables not named use "default"
TABLE_PROTOCOLS = {"4.1": "random-60-40", "4.2": "random-60-40", "4.3": "random-60-40",
                   "5.3": "equal-thirds"}
#: per-frame ground truth (dataset extras) a task's scoring needs; its methods are not run without it
TASK_GROUND_TRUTH = {"extent": ("extent",), "completion": ("completion_occupied", "completion_evaluated")}
#: thesis Figure 8.4 (a plot, not a table; §8.5.1): the four in-painting methods on the 80 train /
#: 80 test synthetic shapes are not dataset baselines but one step, ``nyud synth-shapes`` +
#: ``nyud shapes-benchmark`` (nyud.baselines.extent.shape_benchmark); ``--skip shapes-benchmark``
#: leaves it out. Its report goes to ``DIR/results/figure-8.4/`` (figure-8.4.json, .md, .png).
SHAPES_STEP = "shapes-benchmark"
FIGURE_8_4_DIR = "results/figure-8.4"
#: the segmentation whose regions the Segmentation columns of Tables 7.3/7.4 use (thesis §7.3:
#: the regions of chapter 5's final segmentation), and the tasks predicted on them
SEGMENTATION_METHOD = "instance-greedy-rgbd"
REGION_TASKS = ("support", "structure")
#: the file names of a job run off its protocol by ``--set``: ``<slug>.set-<6 hex digits>`` (Job.suffix)
SET_SUFFIX = ".set-"


def table_of(method: str) -> str | None:
    """The leaderboard table a method's results belong to."""
    from nyud.leaderboard.tables import TABLES

    for spec in TABLES:
        if method in spec.methods:
            return spec.id
    return None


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


def hash_tree(path: Path, exclude: Sequence[str] = ()) -> str:
    """Content hash of a file or folder: every file's relative path and bytes, in name order.

    ``exclude``: top-level entries of a folder left out (e.g. the ``completion/`` truth a later
    step writes into the synthesis folder, which must not change the synthesis's own hash).
    """
    path = Path(path)
    digest = _sha()
    if path.is_file():
        files = [path]
        base = path.parent
    elif path.is_dir():
        files = sorted(p for p in path.rglob("*")
                       if p.is_file() and p.relative_to(path).parts[0] not in exclude)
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
    #: user + system CPU seconds of this process and its finished children (dask workers are
    #: reaped when a step's cluster closes); for a baseline job, the worker's process time
    cpu_seconds: float | None = None
    #: a baseline job's ``--set`` overrides (``{KEY: VALUE}``) and what they change from the
    #: protocol (``reduced``, the note its result carries as ``config.protocol``; empty: none)
    settings: dict = field(default_factory=dict)


def cpu_seconds() -> float:
    """User + system CPU time of this process and of its children that have exited."""
    import resource

    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


class State:
    """``DIR/reproduce-state.json``: the finished steps, and every invocation that ran here.

    ``runs`` has one entry per ``nyud reproduce`` on this ``DIR`` (``started`` UTC, ``wall_s``,
    ``cpu_s`` with the finished dask workers, ``steps_cpu_s`` the sum of its finished steps' own
    CPU time, ``steps_run``), updated at each finished step, so
    an invocation that was stopped counts up to its last finished step (work lost with the
    stop is redone by the next invocation and counted there). A run done in several pieces
    took the sum of its invocations (:meth:`totals`), the pauses between them not included.

    Invocations may run at the same time on one ``DIR`` (e.g. ``--methods`` split over two
    machines of one cluster): every write re-reads the file under an exclusive lock
    (``reproduce-state.json.lock``) and merges into it the steps this invocation finished and its
    own ``runs`` entry (``id``), so one never drops what another recorded.
    """

    def __init__(self, path: Path):
        self.path = path
        self._run: dict | None = None
        self._finished: set[str] = set()   # the steps this invocation recorded
        self.steps, self.runs = self._read()

    def _read(self) -> tuple[dict[str, dict], list[dict]]:
        if not self.path.is_file():
            return {}, []
        try:
            stored = json.loads(self.path.read_text(encoding="utf-8"))
            steps = stored.get("steps", {})
            runs = stored.get("runs", [])
        except (json.JSONDecodeError, UnicodeDecodeError, AttributeError):
            return {}, []  # an unreadable state only means "run everything again"
        steps = {k: v for k, v in steps.items() if isinstance(v, dict)} if isinstance(steps, dict) else {}
        return steps, [r for r in runs if isinstance(r, dict)] if isinstance(runs, list) else []

    def done(self, name: str, key: str, outputs: Callable[[], str]) -> bool:
        record = self.steps.get(name)
        return bool(record) and record.get("key") == key and record.get("outputs") == outputs()

    def begin_run(self, **about) -> None:
        """Start this invocation's entry of ``runs`` (written with the first finished step)."""
        import uuid
        from datetime import UTC, datetime

        self._run = {"id": uuid.uuid4().hex[:12], "started": datetime.now(UTC).isoformat(timespec="seconds"),
                     "wall_s": 0.0, "cpu_s": 0.0, "steps_cpu_s": 0.0, "steps_run": 0, **about}
        self._clock = (time.perf_counter(), cpu_seconds())
        self.runs.append(self._run)

    def _touch(self) -> None:
        if self._run is not None:
            self._run["wall_s"] = round(time.perf_counter() - self._clock[0], 1)
            self._run["cpu_s"] = round(cpu_seconds() - self._clock[1], 1)

    def _write(self) -> None:
        """Merge this invocation's finished steps and ``runs`` entry into the file (see above)."""
        with exclusive_lock(self.path.with_name(self.path.name + ".lock")):
            steps, runs = self._read()
            steps.update({name: self.steps[name] for name in self._finished})
            if self._run is not None:   # this invocation's entry, in its place (appended at first)
                at = next((i for i, r in enumerate(runs) if r.get("id") == self._run["id"]), None)
                if at is None:
                    runs.append(self._run)
                else:
                    runs[at] = self._run
            atomic_write_text(self.path, json.dumps({"schema": "nyud.reproduce-state/1", "steps": steps,
                                                     "runs": runs}, indent=1, sort_keys=True) + "\n")
        self.steps, self.runs = steps, runs

    def record(self, name: str, record: StepRecord) -> None:
        self.steps[name] = asdict(record)
        self._finished.add(name)
        if self._run is not None:
            self._run["steps_run"] += 1
            # the finished steps' own CPU (a baseline job's as its dask worker measured it): unlike
            # `cpu_s`, it counts the workers that are still running, so it holds for a stopped run
            self._run["steps_cpu_s"] = round(self._run.get("steps_cpu_s", 0.0) + (record.cpu_seconds or 0.0), 1)
        self._touch()
        self._write()

    def end_run(self) -> None:
        """Close this invocation's entry (its whole wall and CPU time, the page included)."""
        if self._run is not None:
            self._touch()
            self._write()
            self._run = None

    def totals(self) -> tuple[float, float, int]:
        """``(wall s, CPU s, invocations)`` summed over ``runs``."""
        wall = sum(float(r.get("wall_s") or 0) for r in self.runs)
        cpu = sum(float(r.get("cpu_s") or 0) for r in self.runs)
        return wall, cpu, len(self.runs)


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
    #: ``--set``: ``(METHOD glob, KEY, VALUE)`` in the order given (a later one wins)
    overrides: tuple[tuple[str, str, str], ...] = ()
    #: ``--split-sets``: glob patterns of the multi-split protocols' split sets to run (None: all)
    split_set_patterns: tuple[str, ...] | None = None
    #: per multi-split protocol: the split sets run and how many the protocol has here
    split_sets_run: dict[str, dict] = field(default_factory=dict)
    timings: dict[str, float] = field(default_factory=dict)
    cpu: dict[str, float] = field(default_factory=dict)
    skipped: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    failed: list[str] = field(default_factory=list)
    left_out: list[str] = field(default_factory=list)

    @property
    def datasets(self) -> Path:
        return self.store_root or self.out / "datasets"

    @property
    def db(self) -> Path:
        return self.out / "leaderboard.sqlite"

    def parallel_args(self) -> list[str]:
        return ["--scheduler", self.scheduler] if self.scheduler else ["--workers", str(self.workers)]

    def overrides_for(self, method: str) -> tuple[tuple[str, str], ...]:
        """The ``--set`` overrides whose METHOD pattern matches ``method``: ``((KEY, VALUE), ...)``,
        one per key (the last given wins), in the order the keys were first given."""
        from fnmatch import fnmatchcase

        chosen: dict[str, str] = {}
        for pattern, key, value in self.overrides:
            if fnmatchcase(method, pattern):
                chosen[key] = value
        return tuple(chosen.items())

    def step(self, state: State, name: str, key: str, outputs: Callable[[], str], run: Callable[[], str | None]) -> None:
        """Run ``run`` unless ``name`` is done with ``key``; record it."""
        if state.done(name, key, outputs):
            self.log(f"reproduce: {name}: unchanged (inputs {key[:12]}), skipped")
            self.skipped.append(name)
            return
        self.log(f"reproduce: {name} ...")
        t0, c0 = time.perf_counter(), cpu_seconds()
        note = run() or ""
        seconds, cpu = time.perf_counter() - t0, cpu_seconds() - c0
        self.timings[name] = seconds
        self.cpu[name] = cpu
        state.record(name, StepRecord(key, outputs(), round(seconds, 2), note, round(cpu, 2)))
        self.log(f"reproduce: {name}: done in {seconds:.1f} s (CPU {cpu:.1f} s)" + (f" ({note})" if note else ""))


def _cli(argv: Sequence[str]) -> None:
    """Run one nyud command in this process; a failure stops the reproduction with its message."""
    from nyud.cli import main

    code = main(["--quiet", *argv])
    if code != 0:
        raise UserError(f"step failed: nyud {' '.join(argv)} (exit {code})")


# -- the dataset -------------------------------------------------------------------------------
def build_preset(run: Reproduction, state: State, preset: Preset) -> str:
    """Synth -> completion truth -> extract -> fill -> LabelMe import -> build; returns ``NAME@VERSION``."""
    out = run.out
    synth, frames, filled, annotations = out / "synth", out / "frames", out / "frames-filled", out / "annotations"
    completion = synth / "completion"
    # the synthesis depends on the capture's configuration only (not on split sets or the name)
    synth_key = hash_json({"step": "synth", **asdict(preset.synth), "nyud": __version__})

    def synth_hash() -> str:
        return hash_tree(synth, exclude=("completion",))

    def do_synth():
        _rmtree(synth)
        _cli(["synth", *preset.synth_args(), "-o", str(synth), *run.parallel_args()])
    run.step(state, "synth", synth_key, synth_hash, do_synth)
    synth_done = state.steps["synth"]["outputs"]

    if preset.completion:
        completion_key = hash_json({"step": "completion-truth", "synth": synth_done, "nyud": __version__})

        def do_completion():
            _rmtree(completion)
            return write_completion_truth(run, synth)
        run.step(state, "completion-truth", completion_key, lambda: hash_tree(completion), do_completion)

    extract_key = hash_json({"step": "extract", "synth": synth_done, "nyud": __version__})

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
        report = annotations / "import-report.json"   # where the warnings above are kept
        return f"every warning and error is listed in {report}" if report.is_file() else None
    run.step(state, "labelme-import", import_key, lambda: hash_tree(annotations), do_import)

    ref = f"{preset.dataset}@{preset.version}"
    config = out / "split-config.json"
    atomic_write_text(config, json.dumps(preset.splits, indent=1) + "\n")
    build_key = hash_json({"step": "build", "frames": state.steps["fill"]["outputs"],
                           "annotations": state.steps["labelme-import"]["outputs"],
                           "extents": hash_tree(synth / "extents") if preset.extents else None,
                           "completion": state.steps["completion-truth"]["outputs"] if preset.completion else None,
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
        if preset.completion:
            args += ["--completion", str(completion)]
        _cli(args)
    run.step(state, "build", build_key, lambda: _dataset_hash(run.datasets, ref), do_build)
    return ref


def write_completion_truth(run: Reproduction, synth: Path) -> str:
    """``nyud synth-completion``'s truth for every labelled frame, scene-parallel on dask."""
    from nyud.synth.completion import write_scene_completion

    scenes = json.loads((synth / "scenes.json").read_text(encoding="utf-8"))["scenes"]
    args = [(str(synth), s["id"], list(s["labelled"])) for s in scenes if s["labelled"]]
    if run.workers > 1 or run.scheduler:
        from nyud.parallel import run_jobs

        counts = run_jobs(write_scene_completion, args, workers=run.workers, scheduler=run.scheduler,
                          desc="completion truth", key="completion")
    else:
        counts = [write_scene_completion(*a) for a in args]
    return f"{sum(counts)} labelled frames"


def ensure_protocol_splits(run: Reproduction, state: State, ref: str) -> str:
    """``ref``, or a new patch version of it holding the protocols' missing split sets.

    An imported dataset (e.g. the official NYU V2 ``.mat`` with ``splits.mat``) has only its
    ``default`` split. Tables 4.1-4.3 need the ten random 60/40 splits (``random_00`` ..
    ``random_09``, by scene so no room is in both parts) and Table 5.3 the equal ``thirds``: they
    are made deterministically from seed 0 by :func:`nyud.splits.make_splits` (as ``nyud build``
    makes them), added to the version's own split sets (kept exactly), and stored as the next
    patch version by :func:`nyud.build.resplit` (as ``nyud split --new-version`` does; versions
    are immutable, the given one is never changed). A later run finds that version and reuses it.
    """
    from nyud import splits as sp
    from nyud.build import expected_version, resplit
    from nyud.cli.common import parse_dataset_ref
    from nyud.store import DatasetStore

    parsed = parse_dataset_ref(ref)
    store = DatasetStore(run.datasets)
    with store.open(parsed.name, parsed.version) as ds:
        name, version, content_hash, own = ds.name, ds.version, ds.content_hash, ds.splits
        frame_ids = list(ds.frame_ids)
        scene_of = {f: e.get("scene_id") or f.partition("/")[0] for f, e in ds.manifest["frames"].items()}
    wanted = sp.parse_config(protocol_split_config(0, 10, default=False))
    missing = [spec for spec in wanted.sets if not _has_split_set(spec, own)]
    for spec in wanted.sets:   # e.g. a version the demo preset built (2 random splits): said, kept
        present = sorted(k for k in own if k.startswith(f"{spec.name}_"))
        if spec.count > 1 and 0 < len(present) < spec.count:
            run.notes.append(f"{ref} has {len(present)} of the protocol's {spec.count} {spec.name}_* split sets "
                             f"({', '.join(present)}): their tables average those {len(present)}, not "
                             f"the thesis's {spec.count}")
            run.log(f"reproduce: {run.notes[-1]}")
    if not missing:   # e.g. a version `nyud reproduce --preset` built: it already has them all
        return ref
    config = sp.SplitConfig(seed=wanted.seed, sets=missing)
    key = hash_json({"step": "protocol-splits", "dataset": content_hash, "config": config.to_dict(),
                     "nyud": __version__})
    step = "protocol-splits"
    record = state.steps.get(step)
    if (record and record.get("key") == key and record.get("note")
            and _dataset_hash(run.datasets, record["note"]) == record.get("outputs")):
        run.log(f"reproduce: {step}: unchanged, using {record['note']}")
        run.skipped.append(step)
        return record["note"]
    try:
        made = sp.make_splits(config, frame_ids, scene_of)
    except ValidationError as exc:   # e.g. too few scenes: the protocols fall back to default, said
        run.notes.append(f"{ref}: could not make the protocols' split sets {_set_labels(missing)} ({exc})")
        run.log(f"reproduce: {run.notes[-1]}")
        return f"{name}@{version}"
    merged = sp.SplitConfig(fixed={**own, **made}, allow_scene_overlap=False)
    new_version = expected_version(version, "patch")
    new_ref = f"{name}@{new_version}"
    t0 = time.perf_counter()
    if new_version in _versions(store, name):
        with store.open(name, new_version) as existing:
            same = existing.splits == merged.fixed and existing.config.get("resplit_from") == version
        if not same:
            raise UserError(f"{ref} lacks the split sets {_set_labels(missing)} "
                            f"the protocols need, and its next patch version {new_ref} exists with other "
                            "contents; make them yourself (`nyud split --new-version`) and pass that version",
                            path=run.datasets)
        run.log(f"reproduce: {step}: {new_ref} already holds {ref}'s split sets plus the protocols'; using it")
    else:
        run.log(f"reproduce: {ref} lacks the protocols' split sets {_set_labels(missing)}: storing them "
                f"in {new_ref} (seed 0, by scene; {ref} itself is unchanged)")
        resplit(store, name, version, new_version, merged)
    seconds = time.perf_counter() - t0
    state.record(step, StepRecord(key, _dataset_hash(run.datasets, new_ref), round(seconds, 2), new_ref))
    run.timings[step] = seconds
    run.notes.append(f"{ref} had no {_set_labels(missing)} split sets: made them (seed 0, by scene) "
                     f"and stored {new_ref}, which the baselines ran on")
    return new_ref


def _has_split_set(spec, own: dict) -> bool:
    return any(k.startswith(f"{spec.name}_") for k in own) if spec.count > 1 else spec.name in own


def _set_labels(specs) -> str:
    return ", ".join(f"{s.name}_*" if s.count > 1 else s.name for s in specs)


def run_shapes_benchmark(run: Reproduction, state: State, *, per_shape: int = 10, protocol: str = "full",
                         seed: int = 0) -> None:
    """Figure 8.4 (thesis §8.5.1): ``nyud synth-shapes`` + ``nyud shapes-benchmark`` into
    ``DIR/results/figure-8.4/``; ``per_shape=10`` and ``protocol="full"`` is the thesis's 80/80."""
    shapes, report = run.out / "shapes", run.out / FIGURE_8_4_DIR
    shapes_key = hash_json({"step": "synth-shapes", "seed": seed, "per_shape": per_shape, "nyud": __version__})

    def do_shapes():
        _rmtree(shapes)
        _cli(["synth-shapes", "-o", str(shapes), "--seed", str(seed), "--per-shape", str(per_shape)])
        return f"{8 * per_shape} train + {8 * per_shape} test images"
    run.step(state, "synth-shapes", shapes_key, lambda: hash_tree(shapes), do_shapes)
    bench_key = hash_json({"step": SHAPES_STEP, "shapes": state.steps["synth-shapes"]["outputs"],
                           "protocol": protocol, "nyud": __version__})

    def do_bench():
        _rmtree(report)
        log = run.out / "logs" / f"{SHAPES_STEP}.log"
        log.parent.mkdir(parents=True, exist_ok=True)
        with open(log, "w", encoding="utf-8") as handle, contextlib.redirect_stdout(handle):
            _cli([SHAPES_STEP, str(shapes), "-o", str(report), "--protocol", protocol, *run.parallel_args()])
        return f"{protocol} protocol, {8 * per_shape} + {8 * per_shape} images: {report / 'figure-8.4.md'}"
    run.step(state, SHAPES_STEP, bench_key, lambda: hash_tree(report), do_bench)
    if per_shape < 10 or protocol != "full":
        run.log(f"reproduce: {SHAPES_STEP}: reduced protocol ({8 * per_shape} + {8 * per_shape} images, "
                f"{protocol} parameter grids; the thesis's Figure 8.4: 80 + 80)")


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
    """One baseline on one split set: fit on ``train``, predict and score ``test``.

    With ``segmentation`` (a method's name): the Segmentation columns of Tables 7.3/7.4, as the
    ECCV'12 code runs them: fitted on that method's segments of the training frames with the
    ground truth transferred (``fit --segmentation``, ``submissions/<method>.train``) and run on
    its test submission's segments (``predict --segmentation``), written as ``<slug>.segmentation``.
    """

    method: str
    task: str
    split_set: str
    protocol: str
    segmentation: str | None = None
    #: ``--set METHOD:KEY=VALUE`` overrides of this method, as ``((KEY, VALUE), ...)`` (given to
    #: ``nyud baseline fit --set``; result-changing ones give the job its own file names, :attr:`slug`)
    overrides: tuple[tuple[str, str], ...] = ()
    #: a job on ``segmentation``'s regions: that method's ``--set`` overrides (its segmentation is
    #: the one its own job made with them, :attr:`segmentation_slug`)
    segmentation_overrides: tuple[tuple[str, str], ...] = ()
    #: a score-map job compared at its ``matched_fpr_of`` reference's FPR: the reference's overrides
    reference_overrides: tuple[tuple[str, str], ...] = ()

    @property
    def model_slug(self) -> str:
        return self.method if self.split_set == "default" else f"{self.method}@{self.split_set}"

    @property
    def changes(self) -> dict[str, dict]:
        """What this job runs off its protocol, normalised (:func:`normalised_changes`):
        ``{"set": {KEY: value}, "segmentation": {...}, "reference": {...}}``, empty parts left out;
        ``{}`` for a job of the protocol (no overrides, or execution-only ones such as ``workers``)."""
        out = {}
        if own := normalised_changes(self.method, self.overrides):
            out["set"] = own
        if self.segmentation and (seg := normalised_changes(self.segmentation, self.segmentation_overrides)):
            out["segmentation"] = seg
        if self.reference_overrides and (reference := _matched_fpr_reference(self.method)):
            if ref := normalised_changes(reference, self.reference_overrides):
                out["reference"] = ref
        return out

    @property
    def suffix(self) -> str:
        """``""`` for a job of the protocol; else ``.set-`` + 6 hex digits of :attr:`changes`'
        hash: the job's own file names, so a reduced/changed run never replaces the protocol's
        model, submission and result (both sit side by side and each one resumes)."""
        changes = self.changes
        return f"{SET_SUFFIX}{hash_json(changes)[:6]}" if changes else ""

    @property
    def slug(self) -> str:
        """The job's file names (``models/<slug>.zip``, ``submissions/<slug>``,
        ``results/<slug>.json``, ``logs/<slug>.log``) and its step ``baseline <slug>``; a job of
        the protocol has the names it had before ``--set`` existed."""
        return self.model_slug + (".segmentation" if self.segmentation else "") + self.suffix

    @property
    def segmentation_slug(self) -> str | None:
        """The slug of the segmentation job whose submission this job's regions come from."""
        if not self.segmentation:
            return None
        return Job(self.segmentation, "instance", "default", "default", overrides=self.segmentation_overrides).slug


def plan_jobs(methods: Sequence[tuple[str, str]], splits: dict, *, split_set_patterns: Sequence[str] | None = None,
              overrides: Callable[[str], tuple[tuple[str, str], ...]] | None = None,
              ran: dict[str, dict] | None = None) -> tuple[list[Job], list[str]]:
    """Every (method, split set) job of the registered methods, and the fallback notes.

    ``split_set_patterns`` (``--split-sets``): only the matching split sets of the multi-split
    protocols (``random_*``); ``overrides(method)``: the job's ``--set`` overrides; ``ran``
    (filled in): per multi-split protocol, the split sets run and the protocol's count here.
    """
    from fnmatch import fnmatchcase

    ranked, notes = [], []
    for method, task in methods:
        protocol = protocol_for(method)
        chosen, note = split_sets_for(protocol, list(splits))
        if note:
            notes.append(f"{method}: {note}")
        chosen = [s for s in chosen if "test" in splits.get(s, {})]
        multi = len(chosen) > 1
        if protocol.split_sets.endswith("*") and not note:
            every = list(chosen)
            if split_set_patterns is not None:
                chosen = [s for s in chosen if any(fnmatchcase(s, p) for p in split_set_patterns)]
            if ran is not None:
                ran.setdefault(protocol.name, {"split_sets": chosen, "of": len(every), "methods": 0})["methods"] += 1
        order = job_order(method)
        settings = overrides(method) if overrides else ()
        reference = _matched_fpr_reference(method)
        reference_settings = overrides(reference) if overrides and reference else ()
        ranked += [((multi, rank, order), Job(method, task, s, protocol.name, overrides=settings,
                                              reference_overrides=reference_settings))
                   for rank, s in enumerate(chosen)]
    # single-split protocols first, then the multi-split ones one split set at a time (every method
    # on random_00, then on random_01, ...): a stopped run has whole tables on the first split sets;
    # within a split set by the methods' job_order
    ranked.sort(key=lambda item: item[0])
    return [job for _, job in ranked], notes


def job_order(method: str) -> int:
    """A registered method's ``job_order`` class attribute (default 0; lower runs first within a
    split set). The semantic methods put one model per shared appearance network first, so two
    workers train two networks instead of one waiting on the other's (nyud.baselines.semantic.methods)."""
    from nyud.baselines import registry

    try:
        return int(getattr(registry.get(method), "job_order", 0))
    except UserError:  # not registered here: planned as given
        return 0


def run_job(job: Job, ref: str, datasets: str, out: str, db: str, method_workers: int = 1) -> dict:
    """``nyud baseline fit`` + ``predict`` + ``nyud score --record`` of one job (in a worker).

    ``method_workers > 1``: the job runs alone in this process; a method whose config has a
    ``workers`` field (and no ``--set`` of it) is fitted with that many (:func:`lone_job_workers`).
    A failing job returns ``{"error": message}``: one broken baseline never stops the others.
    """
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        outcome = _run_job(job, ref, datasets, out, db, method_workers)
    except Exception as exc:  # noqa: BLE001 - reported per job, the reproduction goes on
        outcome = {"error": f"{type(exc).__name__}: {exc}", "seconds": time.perf_counter() - t0}
    finally:
        release_free_memory()  # a worker runs job after job: don't carry one job's high-water mark
    return {**outcome, "cpu_seconds": time.process_time() - c0}


def lone_job_workers(job: Job, method_workers: int) -> int | None:
    """The ``workers`` a lone job's method is fitted with, or ``None`` (one worker; the method's
    config has no ``workers`` field; or the user's ``--set`` gives it)."""
    import dataclasses

    from nyud.baselines import registry

    if method_workers <= 1 or any(key == "workers" for key, _ in job.overrides):
        return None
    try:
        fields = {f.name for f in dataclasses.fields(registry.get(job.method).Config)}
    except (UserError, TypeError):
        return None
    return method_workers if "workers" in fields else None


def _run_job(job: Job, ref: str, datasets: str, out: str, db: str, method_workers: int = 1) -> dict:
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
            _fit_predict_score(job, ref, datasets, root, db, model, submission, result, cache, method_workers)
        except UserError as exc:
            raise UserError(f"{exc} (details: {log})") from None
    return {"result": str(result), "seconds": time.perf_counter() - t0}


def _fit_predict_score(job: Job, ref: str, datasets: str, root: Path, db: str, model: Path,
                       submission: Path, result: Path, cache: Path, method_workers: int = 1) -> None:
    common = ["--dataset", ref, "--split-set", job.split_set, "--store", datasets, "--cache", str(cache)]
    # `predict` takes the config from the model artifact, so the overrides reach it through `fit`
    settings = [f"{key}={value}" for key, value in job.overrides]
    if (workers := lone_job_workers(job, method_workers)) is not None:
        settings.append(f"workers={workers}")
    settings = [arg for item in settings for arg in ("--set", item)]
    regions, train_regions = [], []
    if job.segmentation:
        from nyud.baselines import registry

        regions = ["--segmentation", str(root / "submissions" / job.segmentation_slug)]
        if hasattr(registry.get(job.method), "train_segments"):   # the support family trains on segments
            train_regions = ["--segmentation", str(root / "submissions" / f"{job.segmentation_slug}.train")]
    _cli(["baseline", "fit", job.method, *common, *train_regions, *settings, "-o", str(model)])
    # a lone job predicts frame-parallel on the same workers (identical predictions, in frame order)
    predict_workers = ["--workers", str(method_workers)] if method_workers > 1 else []
    _cli(["baseline", "predict", job.method, "--model", str(model), *common, "--split", "test", *regions,
          *predict_workers, "--diagnostics", str(root / "results" / f"{job.slug}.diagnostics.json"),
          "-o", str(submission)])
    _cli(["score", str(submission), "--split", "test", "--split-set", job.split_set, "--store", datasets,
          "-o", str(result), "--record", "--db", db, *matched_fpr_args(job, root)])


def matched_fpr_args(job: Job, root: Path) -> list[str]:
    """``--completion-fpr F`` for a score-map method that declares ``matched_fpr_of``: ``F`` is the
    false-positive rate its reference method's result (same split set) reached — thesis 8.5.2
    compares Ruiqi & Hoiem's heat map with the binary pipeline at the pipeline's FPR. No
    reference result: no argument (the score map is then reported at threshold 0.5 only)."""
    reference = _matched_fpr_reference(job.method)
    if not reference:
        return []
    # the reference as this run made it: with its own --set overrides, from its own files
    reference_job = Job(reference, job.task, job.split_set, job.protocol, overrides=job.reference_overrides)
    ref_result = root / "results" / f"{reference_job.slug}.json"
    try:
        fpr = json.loads(ref_result.read_text(encoding="utf-8"))["metrics"]["completion_fpr"]
    except (OSError, ValueError, KeyError, TypeError):
        return []
    return [] if fpr is None else ["--completion-fpr", repr(float(fpr))]


def parse_overrides(specs: Sequence[str], names: Sequence[str]) -> tuple[tuple[str, str, str], ...]:
    """``--set METHOD:KEY=VALUE`` arguments as ``(METHOD glob, KEY, VALUE)``, each checked against
    the config of every registered method the glob matches (as ``nyud baseline fit --set`` would
    check it), so a bad one fails before any work starts."""
    from fnmatch import fnmatchcase

    from nyud.baselines import registry
    from nyud.baselines.interface import parse_config

    out = []
    for spec in specs:
        pattern, colon, rest = str(spec).partition(":")
        key, eq, value = rest.partition("=")
        pattern, key = pattern.strip(), key.strip()
        if not (colon and eq and pattern and key):
            raise UserError("an override is METHOD:KEY=VALUE (METHOD may be a glob)", field="--set",
                            expected="METHOD:KEY=VALUE, e.g. instance-exemplar-pixels*:work_scale=0.25", got=spec)
        matched = [n for n in names if fnmatchcase(n, pattern)]
        if not matched:
            raise UserError(f"--set {spec}: no registered baseline matches '{pattern}'", field="--set",
                            expected="a name or glob of a registered baseline (`nyud baseline list`)",
                            got=pattern)
        for name in matched:
            try:
                parse_config(registry.get(name).Config, {key: value.strip()})
            except UserError as exc:
                raise UserError(f"--set {spec}: {name}: {exc.message}", field="--set",
                                expected=exc.expected, got=exc.got) from None
        out.append((pattern, key, value.strip()))
    return tuple(out)


def normalised_changes(method: str, overrides: Sequence[tuple[str, str]]) -> dict[str, Any]:
    """The overrides that change a method's protocol, as config values
    (:func:`nyud.baselines.interface.changed_fields`: not the execution-only keys, not a value
    equal to ``Config()``'s), so ``work_scale=.25`` and ``=0.25`` are one change (one resume key,
    one set of file names) and an override that restates the protocol's value is none; ``{}``
    without overrides."""
    if not overrides:
        return {}
    from nyud.baselines import registry
    from nyud.baselines.interface import changed_fields, parse_config

    cls = registry.get(method)
    return dict(sorted(changed_fields(cls, parse_config(cls.Config, dict(overrides))).items()))


def _matched_fpr_reference(method: str) -> str | None:
    from nyud.baselines import registry

    try:
        return getattr(registry.get(method), "matched_fpr_of", None)
    except UserError:  # not registered here
        return None


def override_note(method: str, overrides: Sequence[tuple[str, str]]) -> str:
    """What a job's overrides change from its protocol: its result's ``config.protocol``
    (:func:`nyud.baselines.interface.protocol_note`), or "" when they change nothing."""
    from nyud.baselines import registry
    from nyud.baselines.interface import REDUCED_PREFIX, parse_config, protocol_changes

    cls = registry.get(method)
    changes = protocol_changes(cls, parse_config(cls.Config, dict(overrides)))
    return REDUCED_PREFIX + "; ".join(changes) if changes else ""


def multi_split_names(random_splits: int = 10) -> list[str]:
    """The split-set names of the multi-split protocol (``random_00`` ..)."""
    return [f"random_{i:02d}" for i in range(max(1, random_splits))]


def check_split_set_patterns(patterns: Sequence[str], names: Sequence[str]) -> tuple[str, ...]:
    """``--split-sets`` patterns, each matching at least one of the multi-split protocols' split sets."""
    from fnmatch import fnmatchcase

    for pattern in patterns:
        if not any(fnmatchcase(n, pattern) for n in names):
            raise UserError(f"--split-sets {pattern}: matches none of the multi-split protocols' split sets",
                            field="--split-sets", expected=f"a name or glob of {list(names)}", got=pattern)
    return tuple(patterns)


def selected(run: Reproduction, names: Sequence[str], extra: Sequence[str] = ()) -> tuple[list[str], list[str]]:
    """``names`` narrowed by ``--methods`` (which may also name the ``extra`` steps), and the
    ones of them ``--skip`` leaves out: ``(to run, left out)``."""
    names = list(names)
    if run.methods is not None:
        unknown = sorted(set(run.methods) - set(names) - set(extra))
        if unknown:
            raise UserError("no such baseline", field="--methods", expected=f"some of {[*names, *extra]}",
                            got=unknown)
        names = [n for n in names if n in run.methods]
    from fnmatch import fnmatchcase

    left_out = [n for n in names if any(fnmatchcase(n, pattern) for pattern in run.skip)]
    return [n for n in names if n not in left_out], left_out


def run_baselines(run: Reproduction, state: State, ref: str) -> None:
    """Every selected baseline with its table's protocol, then the region tasks on segmented regions."""
    from nyud.baselines import registry
    from nyud.cli.common import parse_dataset_ref
    from nyud.store import DatasetStore

    parsed = parse_dataset_ref(ref)
    with DatasetStore(run.datasets).open(parsed.name, parsed.version) as ds:
        splits, content_hash = ds.splits, ds.content_hash
        probe = next(iter(ds.frame_ids), None)
        extras = set(ds.extra_names(probe)) if probe is not None else set()
    names, left_out = selected(run, registry.available(), extra=(SHAPES_STEP,))
    if left_out:
        run.left_out += left_out
        run.notes.append(f"not run here (--skip {' '.join(run.skip)}): {len(left_out)} baselines "
                         "(listed in reproduce-summary.json, 'left_out')")
        run.log(f"reproduce: {run.notes[-1]}")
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
    jobs, notes = plan_jobs(methods, splits, split_set_patterns=run.split_set_patterns,
                            overrides=run.overrides_for, ran=run.split_sets_run)
    for note in notes:
        run.log(f"reproduce: reduced protocol: {note}")
    run.notes += notes
    say_split_sets(run)
    say_overrides(run, [name for name, _ in methods])
    todo = []
    for job in jobs:
        todo.append((job, job_key({"step": "baseline", "method": job.method, "split_set": job.split_set,
                                   "dataset": content_hash, "nyud": __version__}, job)))
    t0 = time.perf_counter()
    # a score-map method compared at another method's FPR runs after that method (matched_fpr_args)
    matched = [(job, key) for job, key in todo if getattr(registry.get(job.method), "matched_fpr_of", None)]
    todo = [item for item in todo if item not in matched]
    _run_jobs(run, state, ref, todo, what=f"baseline jobs ({len(methods)} methods)")
    _run_jobs(run, state, ref, [(job, hash_json({"key": key, "reference": matched_fpr_args(job, run.out)}))
                                for job, key in matched],
              what="score-map jobs compared at their reference method's FPR (Table 8.1)")
    _run_jobs(run, state, ref, segmentation_jobs(run, state, methods, splits, content_hash, ref),
              what=f"jobs on {SEGMENTATION_METHOD}'s regions (Segmentation columns of Tables 7.3/7.4)")
    run.timings["baselines (wall)"] = time.perf_counter() - t0


def job_key(parts: dict, job: Job) -> str:
    """A baseline job's resume key: ``parts`` plus its result-changing ``--set`` overrides.

    Execution-only overrides (``workers``, ...; :func:`normalised_changes`) are left out, as are the
    workers a lone job is given, so they never make a finished job run again; a job without
    result-changing overrides has the key it had before ``--set`` existed (a run resumes). With
    them, its :attr:`Job.changes` (its own, its segmentation's, its FPR reference's) are added."""
    changes = job.changes
    return hash_json({**parts, **changes} if changes else parts)


def job_settings(job: Job) -> dict:
    """A job's record of its overrides (``StepRecord.settings``, the summary's ``overrides``):
    ``set`` and ``reduced`` (:func:`override_note`), the segmentation's and FPR reference's
    ``--set`` when they change its result, and ``files``, the names it wrote, when it has its own."""
    settings: dict = {}
    if job.overrides:
        settings = {"set": dict(job.overrides), "reduced": override_note(job.method, job.overrides)}
    changes = job.changes
    if "segmentation" in changes:
        settings["segmentation_set"] = {job.segmentation: dict(job.segmentation_overrides)}
    if "reference" in changes:
        settings["reference_set"] = {_matched_fpr_reference(job.method): dict(job.reference_overrides)}
    if job.suffix:
        settings["files"] = [f"models/{job.slug}.zip", f"submissions/{job.slug}", f"results/{job.slug}.json",
                             f"logs/{job.slug}.log"]
    return settings


def say_split_sets(run: Reproduction) -> None:
    """Log and note how many of each multi-split protocol's split sets run (``--split-sets``)."""
    for name, ran in run.split_sets_run.items():
        k, of = len(ran["split_sets"]), ran["of"]
        protocol = PROTOCOLS[name]
        line = (f"protocol {name} ({protocol.reference}): {k} of the dataset's {of} split sets run"
                + (f" ({', '.join(ran['split_sets'])})" if k < of else "")
                + f" for {ran['methods']} methods; their tables' cells average {k} split sets")
        if k < of:
            line += f" (a PARTIAL protocol, --split-sets {' '.join(run.split_set_patterns or ())}; said on the page)"
            run.notes.append(line)
        run.log(f"reproduce: {line}")


def say_overrides(run: Reproduction, names: Sequence[str]) -> None:
    """Log and note each selected method's ``--set`` overrides and whether they change the protocol."""
    for name in names:
        overrides = run.overrides_for(name)
        if not overrides:
            continue
        note = override_note(name, overrides)
        suffix = Job(name, "", "default", "default", overrides=overrides).suffix
        line = (f"--set {name}: {_said(overrides)}: "
                + (f"a REDUCED/CHANGED protocol ({note}), marked in its results and written under its own "
                   f"names {name}[@SPLIT_SET]{suffix}.* (the protocol's files are kept)"
                   if note else "no change of the protocol (results unchanged, the protocol's file names)"))
        if note and name == SEGMENTATION_METHOD:
            line += (f"; the Segmentation columns of Tables 7.3/7.4 run on this segmentation "
                     f"(submissions/{name}{suffix}), their results marked and named on their own too")
        run.notes.append(line)
        run.log(f"reproduce: {line}")


def segmentation_jobs(run: Reproduction, state: State, methods: Sequence[tuple[str, str]], splits: dict,
                      content_hash: str, ref: str) -> list[tuple[Job, str]]:
    """The support/structure methods again on the regions of :data:`SEGMENTATION_METHOD`
    (default split): its model segments the training frames once (``submissions/<method>.train``),
    then each method is trained on those segments and run on the test submission's (:class:`Job`).

    With ``--set`` of the segmentation method, all of it is that changed job's: its model and
    test submission (``<method>.set-XXXXXX``), its segmentation of the training frames
    (``<method>.set-XXXXXX.train``, its own step) and the region jobs, named on their own
    (:attr:`Job.changes` has ``"segmentation"``) and marked by ``fit/predict --segmentation``
    (the segmentation's ``config.protocol`` becomes a protocol cut of their models)."""
    region_methods = [n for n, t in methods if t in REGION_TASKS]
    if not region_methods or "test" not in splits.get("default", {}):
        return []
    # --set of the segmentation method: its own job made its own segmentation (own file names),
    # and the region jobs run on that one, under their own names (a reduced/changed protocol)
    seg_overrides = run.overrides_for(SEGMENTATION_METHOD)
    seg = Job(SEGMENTATION_METHOD, "instance", "default", "default", overrides=seg_overrides).slug
    changed = f" ({SEGMENTATION_METHOD} with --set {_said(seg_overrides)})" if seg != SEGMENTATION_METHOD else ""
    segments = run.out / "submissions" / seg
    made = state.steps.get(f"baseline {seg}")
    if not made or not segments.is_dir():
        run.notes.append(f"Segmentation columns of Tables 7.3/7.4 not run: no {seg} submission{changed} "
                         "on the default split in this reproduction")
        run.log(f"reproduce: {run.notes[-1]}")
        return []
    seg_model = run.out / "models" / f"{seg}.zip"
    train_segments = run.out / "submissions" / f"{seg}.train"
    if not seg_model.is_file():
        run.notes.append(f"Segmentation columns of Tables 7.3/7.4 not run: no {seg} model{changed}")
        run.log(f"reproduce: {run.notes[-1]}")
        return []

    def segment_training_frames() -> str:
        # `predict` takes the config from the model, so the segmentation's overrides reach it
        _cli(["--quiet", "baseline", "predict", SEGMENTATION_METHOD, "--model", str(seg_model), "--dataset",
              ref, "--split", "train", "--store", str(run.datasets), *run.parallel_args(),
              "-o", str(train_segments)])
        return "training frames segmented for the Segmentation columns" + (
            f"{changed}: {train_segments.name}" if changed else "")

    try:
        run.step(state, f"segment training frames ({seg})",
                 hash_json({"step": "segment-train", "model": hash_tree(seg_model), "dataset": content_hash,
                            "nyud": __version__}), lambda: hash_tree(train_segments), segment_training_frames)
    except UserError as exc:           # like a failed baseline job: reported, the reproduction goes on
        run.failed.append(f"segmenting the training frames with {seg}: {exc}")
        run.log(f"reproduce: FAILED {run.failed[-1]}")
        return []
    todo = []
    for method in region_methods:
        job = Job(method, dict(methods)[method], "default", "default", segmentation=SEGMENTATION_METHOD,
                  overrides=run.overrides_for(method), segmentation_overrides=seg_overrides)
        key = job_key({"step": "baseline-on-segmentation", "method": method, "dataset": content_hash,
                       "segmentation": made["outputs"], "train_segmentation": hash_tree(train_segments),
                       "nyud": __version__}, job)
        todo.append((job, key))
    return todo


def _said(overrides: Sequence[tuple[str, str]]) -> str:
    return " ".join(f"{k}={v}" for k, v in overrides)


def _run_jobs(run: Reproduction, state: State, ref: str, jobs: Sequence[tuple[Job, str]], *, what: str) -> None:
    """Run the jobs whose inputs changed (dask when there are workers); record each success."""
    todo = []
    for job, key in jobs:
        name = f"baseline {job.slug}"
        result = run.out / "results" / f"{job.slug}.json"
        if state.done(name, key, lambda r=result: hash_tree(r)):
            run.skipped.append(name)
            continue
        todo.append((job, key, name))
    if not jobs:
        return
    run.log(f"reproduce: {len(jobs)} {what}, {len(jobs) - len(todo)} unchanged, {len(todo)} to run")
    if not todo:
        return
    for folder in ("models", "submissions", "results"):
        (run.out / folder).mkdir(parents=True, exist_ok=True)
    # one local job runs in this process (below): give its method the workers (config `workers`,
    # result-independent by the methods' promise), so a lone job still uses the cores
    lone = not run.scheduler and run.workers > 1 and len(todo) == 1
    method_workers = run.workers if lone else 1
    args = [(job, ref, str(run.datasets), str(run.out), str(run.db), method_workers) for job, _key, _name in todo]
    if lone and (given := lone_job_workers(todo[0][0], method_workers)):
        run.log(f"reproduce: {todo[0][0].slug}: the only job to run: fitted with --set workers={given} "
                "(its method's own dask workers; identical results for any number)")

    def record(i: int, outcome: dict) -> None:
        # recorded as each job finishes, so a stopped reproduction resumes after its last finished job
        job, key, name = todo[i]
        if "error" in outcome:
            run.failed.append(f"{job.slug}: {outcome['error']}")
            run.log(f"reproduce: FAILED {job.slug}: {outcome['error']}")
            return
        result = run.out / "results" / f"{job.slug}.json"
        settings = job_settings(job)
        state.record(name, StepRecord(key, hash_tree(result), round(outcome["seconds"], 2), job.protocol,
                                      round(outcome["cpu_seconds"], 2), settings))
        run.timings[name] = outcome["seconds"]
        run.cpu[name] = outcome["cpu_seconds"]
        run.log(f"reproduce: {name}: done in {outcome['seconds']:.1f} s (CPU {outcome['cpu_seconds']:.1f} s)")
        if job.suffix:
            run.log(f"reproduce: {name}: off the protocol, so under its own names: {' '.join(settings['files'])} "
                    f"(the protocol's {job.slug.removesuffix(job.suffix)} files are kept)")

    # one local job gains nothing from a cluster (whose start costs seconds)
    if run.scheduler or (run.workers > 1 and len(todo) > 1):
        from nyud.parallel import run_jobs

        run_jobs(run_job, args, workers=run.workers, scheduler=run.scheduler, desc="baselines", key="baseline",
                 on_result=record)
    else:
        for i, a in enumerate(args):
            record(i, run_job(*a))


def regenerate(run: Reproduction) -> Path | None:
    """Tables, plots and page from the results store (always rewritten: they are cheap)."""
    if not run.db.is_file():
        run.log("reproduce: no results were recorded; no tables, plots or page")
        return None
    from nyud.leaderboard.site import write_site
    from nyud.leaderboard.store import ResultsStore

    t0 = time.perf_counter()
    import inspect

    extra = {}
    figure = run.out / FIGURE_8_4_DIR / "figure-8.4.json"
    if figure.is_file():
        # the page shows the shape benchmark when the leaderboard takes it (docs/leaderboard.md)
        if "figure_8_4" in inspect.signature(write_site).parameters:
            extra["figure_8_4"] = figure
        else:
            run.log(f"reproduce: Figure 8.4 report in {figure.parent} (the page does not show it yet)")
    with ResultsStore(run.db) as store:
        index = write_site(store, run.out / "leaderboard", datasets_root=run.datasets,
                           submissions_root=run.out / "submissions", workers=run.workers, **extra)
    run.timings["leaderboard"] = time.perf_counter() - t0
    return index


def reproduce(out: Path, *, preset: str | Preset | None = None, dataset: str | None = None, workers: int = 1,
              scheduler: str | None = None, store_root: Path | None = None,
              methods: Sequence[str] | None = None, log: Callable[[str], None] = print,
              page: bool = True, skip: Sequence[str] = (), overrides: Sequence[str] = (),
              split_sets: Sequence[str] | None = None) -> Reproduction:
    """Run (or resume) a reproduction; returns what ran, what was skipped and the timings.

    ``overrides``: ``--set METHOD:KEY=VALUE`` (METHOD a glob; :func:`parse_overrides`), given to
    the matching methods' ``nyud baseline fit --set KEY=VALUE``; ``split_sets``: ``--split-sets``
    glob patterns, the multi-split protocols' split sets to run (the others are not run). Both
    are checked before any work starts (:class:`~nyud.errors.UserError`, exit 2).
    """
    if (preset is None) == (dataset is None):
        raise UserError("give exactly one of --preset and --dataset", field="--preset/--dataset")
    if isinstance(preset, str):
        if preset not in PRESETS:
            raise UserError("no such preset", field="--preset", expected=sorted(PRESETS), got=preset)
        preset = PRESETS[preset]
    from nyud.baselines import registry

    # bad --set / --split-sets fail here, before any folder is made or any work starts
    parsed_overrides = parse_overrides(overrides, registry.available())
    patterns = None if split_sets is None else check_split_set_patterns(
        split_sets, multi_split_names(preset.random_splits if preset is not None else 10))
    out = Path(out)
    run = Reproduction(out, workers, scheduler, store_root, tuple(methods) if methods else None, log,
                       skip=tuple(skip), overrides=parsed_overrides, split_set_patterns=patterns)
    selected(run, registry.available(), extra=(SHAPES_STEP,))   # an unknown --methods name fails now, not later
    out.mkdir(parents=True, exist_ok=True)
    state = State(out / STATE_FILE)
    state.begin_run(preset=None if preset is None else preset.name, dataset=dataset, workers=workers,
                    scheduler=scheduler, nyud=__version__,
                    **({"set": [f"{m}:{k}={v}" for m, k, v in parsed_overrides]} if parsed_overrides else {}),
                    **({"split_sets": list(patterns)} if patterns is not None else {}))
    t0, c0 = time.perf_counter(), cpu_seconds()
    if preset is not None:
        if preset.reduced:
            log(f"reproduce: preset {preset.name}: {preset.reduced}")
            run.notes.append(preset.reduced)
        ref = build_preset(run, state, preset)
    else:
        if _dataset_hash(run.datasets, dataset) == "missing":
            from nyud.cli.common import parse_dataset_ref
            from nyud.store import DatasetStore

            parsed = parse_dataset_ref(dataset)
            DatasetStore(run.datasets).open(parsed.name, parsed.version)  # raises the store's message
        ref = ensure_protocol_splits(run, state, dataset)
    from fnmatch import fnmatchcase

    if (run.methods is None or SHAPES_STEP in run.methods) and not any(fnmatchcase(SHAPES_STEP, p) for p in run.skip):
        full = preset is None
        run_shapes_benchmark(run, state, per_shape=10 if full else preset.shapes_per_shape,
                             protocol="full" if full else preset.shapes_protocol,
                             seed=0 if full else preset.seed)
    else:
        run.notes.append(f"{SHAPES_STEP} (Figure 8.4) not run here (--skip / --methods)")
        run.log(f"reproduce: {run.notes[-1]}")
    run_baselines(run, state, ref)
    index = regenerate(run) if page else None
    run.timings["total"] = time.perf_counter() - t0
    run.cpu["total"] = cpu_seconds() - c0   # with every dask worker (reaped when its cluster closed)
    state.end_run()
    summary = {"dataset": ref, "preset": None if preset is None else preset.name, "workers": workers, "scheduler": scheduler,
               "timings_s": {k: round(v, 1) for k, v in run.timings.items()},
               "cpu_s": {k: round(v, 1) for k, v in run.cpu.items()},
               "skipped_unchanged": run.skipped, "notes": run.notes, "failed": run.failed,
               "left_out": run.left_out,
               # --set, per job that had overrides: what was given and what it changes
               "overrides": {name: record["settings"] for name, record in sorted(state.steps.items())
                             if name.startswith("baseline ") and record.get("settings")},
               # per multi-split protocol: the split sets run, of how many (cells average these)
               "split_sets": run.split_sets_run,
               "page": None if index is None else str(index), "nyud": __version__,
               "python": sys.version.split()[0]}
    atomic_write_text(out / "reproduce-summary.json", json.dumps(summary, indent=1) + "\n")
    if index is not None:
        log(f"reproduce: page {index}")
    log(f"reproduce: finished in {run.timings['total']:.1f} s, CPU {run.cpu['total']:.1f} s "
        f"({len(run.skipped)} unchanged steps skipped"
        + (f", {len(run.failed)} baseline job(s) FAILED" if run.failed else "")
        + f"); summary {out / 'reproduce-summary.json'}")
    wall, cpu, runs = state.totals()
    if runs > 1:
        log(f"reproduce: all {runs} runs on {out} (resumed; {STATE_FILE}, \"runs\"): {wall:.0f} s wall, "
            f"CPU {cpu:.0f} s, the pauses between them not counted")
    return run
