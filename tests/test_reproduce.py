"""`nyud reproduce`: protocols by table, content-hash resume, and the real-data path
(`--dataset`) on a small official-layout .mat written by `nyud export` and read back by
`nyud import nyu-mat`."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
from store_fixtures import fill_version, make_frame

from nyud.baselines import registry
from nyud.baselines.interface import Baseline, FramePrediction
from nyud.cli import main
from nyud.reproduce import (
    PRESETS,
    SEGMENTATION_METHOD,
    Job,
    hash_tree,
    plan_jobs,
    protocol_for,
    protocol_split_config,
    reproduce,
    split_sets_for,
)
from tests.baseline_fixtures import ConstantStructure


def test_protocol_is_keyed_by_the_leaderboard_table():
    assert protocol_for("semantic-rgbd-sift-3d-prior-crf").split_sets == "random_*"      # Table 4.2/4.3
    assert protocol_for("semantic-rgb-sift-srgb-unary").name == "random-60-40"          # Table 4.1
    assert protocol_for("region-features-masked-windows").split_sets == "thirds"        # Table 5.3
    assert protocol_for("support-lp").split_sets == "default"                           # Table 7.3
    assert protocol_for("some-new-method").split_sets == "default"


def test_split_sets_and_the_fallback_is_said():
    available = ["default", "thirds", "random_00", "random_01"]
    assert split_sets_for(protocol_for("semantic-rgbd-sift-crf"), available) == (["random_00", "random_01"], None)
    chosen, note = split_sets_for(protocol_for("region-features-masked-windows"), ["default"])
    assert chosen == ["default"] and "no split set 'thirds'" in note
    splits = {"default": {"train": [], "test": ["a"]}, "random_00": {"train": [], "test": ["a"]}}
    jobs, notes = plan_jobs([("semantic-rgbd-sift-crf", "semantic"), ("support-lp", "support")], splits)
    assert jobs == [Job("semantic-rgbd-sift-crf", "semantic", "random_00", "random-60-40"),
                    Job("support-lp", "support", "default", "default")] and notes == []
    # multi-split protocols run last, one split set at a time across their methods
    splits["random_01"] = {"train": [], "test": ["a"]}
    jobs, _ = plan_jobs([("semantic-rgbd-sift-crf", "semantic"), ("semantic-rgb-sift-crf", "semantic"),
                         ("support-lp", "support")], splits)
    assert [(j.method, j.split_set) for j in jobs] == [
        ("support-lp", "default"), ("semantic-rgbd-sift-crf", "random_00"), ("semantic-rgb-sift-crf", "random_00"),
        ("semantic-rgbd-sift-crf", "random_01"), ("semantic-rgb-sift-crf", "random_01")]
    # within a split set by job_order: the semantic network trainers first, Unary Only (cached fits) last
    jobs, _ = plan_jobs([("semantic-rgbd-sift-unary", "semantic"), ("semantic-rgbd-sift-3d-prior-crf", "semantic"),
                         ("semantic-rgbd-sift-crf", "semantic")], {"random_00": splits["random_00"]})
    assert [j.method for j in jobs] == ["semantic-rgbd-sift-crf", "semantic-rgbd-sift-3d-prior-crf",
                                        "semantic-rgbd-sift-unary"]
    on_segments = Job("support-lp", "support", "default", "default", segmentation="instance-greedy-rgbd")
    assert on_segments.slug == "support-lp.segmentation" and on_segments.model_slug == "support-lp"


def test_presets_are_the_synth_presets():
    from nyud.reproduce import Preset
    from nyud.synth.generator import PRESETS as SYNTH_PRESETS
    from nyud.synth.generator import preset_config

    for name in ("demo", "benchmark"):
        assert PRESETS[name].synth == preset_config(name)               # one list of sizes
        assert PRESETS[name].synth_args()[:2] == ["--preset", name]
        assert "--scenes" not in PRESETS[name].synth_args()
    assert PRESETS["benchmark"].scenes == SYNTH_PRESETS["benchmark"]["scenes"]
    assert PRESETS["benchmark"].reduced is None and PRESETS["benchmark"].completion
    assert "8 + 8 images, not 80 + 80" in PRESETS["demo"].reduced
    tiny = Preset("tiny", synth_preset="demo", synth_overrides=(("scenes", 3),), random_splits=2)
    assert tiny.scenes == 3 and tiny.synth_args()[-2:] == ["--scenes", "3"]
    assert "2 of the thesis's 10 random" in tiny.reduced
    assert [s["name"] for s in PRESETS["benchmark"].splits["sets"]] == ["default", "thirds", "random"]
    # the demo adds stage 48's small split set: whole scenes, a few in train and test, most unused
    assert [s["name"] for s in PRESETS["demo"].splits["sets"]] == ["default", "thirds", "random", "completion-demo"]
    from nyud import splits as sp

    frames = [f"room_{k:02d}/f{j}" for k in range(12) for j in range(3)]
    # the demo's default split covers the NYU-13 classes: class 5 only in room 3 goes to test
    assert PRESETS["demo"].splits["sets"][0]["cover"] == "nyu13" and "cover" not in PRESETS["benchmark"].splits["sets"][0]
    shows = {f: {1, 5} if f.startswith("room_03") else {1} for f in frames}
    made = sp.make_splits(sp.parse_config(PRESETS["demo"].splits), frames, {f: f.split("/")[0] for f in frames},
                          classes_of=lambda class_set: shows)
    assert any(f.startswith("room_03") for f in made["default"]["test"])
    small = made["completion-demo"]
    scenes = {part: {f.split("/")[0] for f in ids} for part, ids in small.items()}
    assert len(scenes["train"]) == 1 and len(scenes["test"]) == 2 and not scenes["train"] & scenes["test"]
    assert len(small["unused"]) == 27


def test_hash_tree_is_by_content(tmp_path):
    (tmp_path / "a").mkdir()
    (tmp_path / "a" / "x.bin").write_bytes(b"12")
    first = hash_tree(tmp_path / "a")
    (tmp_path / "a" / "x.bin").write_bytes(b"13")
    assert hash_tree(tmp_path / "a") != first
    (tmp_path / "a" / "x.bin").write_bytes(b"12")
    assert hash_tree(tmp_path / "a") == first and hash_tree(tmp_path / "none") == "missing"
    (tmp_path / "a" / "completion").mkdir()
    (tmp_path / "a" / "completion" / "y.npz").write_bytes(b"later")
    assert hash_tree(tmp_path / "a", exclude=("completion",)) == first != hash_tree(tmp_path / "a")


class _Entry:
    def __init__(self, cls):
        self.cls = cls

    def load(self):
        return self.cls


@pytest.fixture
def official_layout_store(tmp_path):
    """A tiny dataset exported as nyu_depth_v2_labeled.mat + splits.mat and imported back, as a
    user would import the official files."""
    from nyud.store import DatasetStore

    made = DatasetStore(tmp_path / "made")
    with made.create("tiny", "1.0.0", names=("wall", "floor", "table", "cup"),
                     camera=None) as writer:
        ids = fill_version(writer, n=6, scenes=("bedroom_0001", "kitchen_0002", "office_0003"))
        # scene-disjoint, as the official split is; no random or thirds split sets
        writer.set_splits({"default": {"train": [i for i in ids if not i.startswith("kitchen")],
                                       "test": [i for i in ids if i.startswith("kitchen")]}})
    assert make_frame(0).frame_id in ids
    export = tmp_path / "export"
    assert main(["--quiet", "export", "tiny@1.0.0", "--format", "nyu-mat", "-o", str(export),
                 "--store", str(tmp_path / "made")]) == 0
    store = tmp_path / "store"
    assert main(["--quiet", "import", "nyu-mat", str(export / "nyu_depth_v2_labeled.mat"), "--name", "nyu",
                 "--version", "1.0.0", "--splits", str(export / "splits.mat"), "--store", str(store)]) == 0
    return store


class HalvesSegmentation(Baseline):
    """Stands in for the segmentation method: two regions per frame, the left and right halves."""

    name = SEGMENTATION_METHOD
    task = "instance"

    def fit(self, train):
        pass

    def predict(self, frame, *, camera, regions=None):
        labels = np.ones(frame.depth.shape, np.uint16)
        labels[:, labels.shape[1] // 2:] = 2
        return FramePrediction(labels=labels)

    def state(self):
        return {}

    def set_state(self, state):
        pass


def test_reproduce_an_imported_dataset_and_resume(official_layout_store, tmp_path, monkeypatch):
    from nyud import splits as sp
    from nyud.store import DatasetStore

    monkeypatch.setattr(registry, "_targets", lambda: {"constant-structure": _Entry(ConstantStructure),
                                                       SEGMENTATION_METHOD: _Entry(HalvesSegmentation)})
    store = DatasetStore(official_layout_store)
    with store.open("nyu", "1.0.0") as ds:
        before, own, scenes = ds.content_hash, ds.splits, {f: f.split("/")[0] for f in ds.frame_ids}
    out = tmp_path / "out"
    skip = ("shapes-benchmark",)
    run = reproduce(out, dataset="nyu@1.0.0", store_root=official_layout_store, log=lambda line: None, skip=skip)
    assert run.failed == []
    # the protocols' split sets were missing: stored in the next patch version, 1.0.0 unchanged
    assert any("stored nyu@1.0.1" in n for n in run.notes)
    with store.open("nyu", "1.0.0") as ds:
        assert ds.content_hash == before and set(ds.splits) == {"default"}
    with store.open("nyu", "1.0.1") as ds:
        made = ds.splits
        assert ds.frame_ids == list(scenes) and made["default"] == own["default"]
    assert sorted(made) == ["default", "random_00", "random_01", "random_02", "random_03", "random_04",
                            "random_05", "random_06", "random_07", "random_08", "random_09", "thirds"]
    for name in ("random_03", "thirds"):   # by scene: no room in two parts; seeded as the build does
        parts = [{scenes[f] for f in made[name][p]} for p in made[name]]
        assert sum(len(p) for p in parts) == len(set().union(*parts)) == 3
    assert [len(made["thirds"][p]) for p in ("train", "val", "test")] == [2, 2, 2]
    config = sp.parse_config(protocol_split_config(0, 10, default=False))
    assert {k: made[k] for k in made if k != "default"} == sp.make_splits(config, list(scenes), scenes)

    result = json.loads((out / "results" / "constant-structure.json").read_text())
    assert result["dataset"]["name"] == "nyu" and result["dataset"]["version"] == "1.0.1"
    assert result["split_set"] == "default" and result["metrics"]["structure_accuracy"] is not None
    # the Segmentation column: on the segmentation method's regions (the training frames segmented too)
    on_segments = json.loads((out / "results" / "constant-structure.segmentation.json").read_text())
    assert on_segments["regions"] == "segmentation" and result["regions"] == "ground-truth"
    assert (out / "submissions" / SEGMENTATION_METHOD).is_dir()
    assert (out / "submissions" / f"{SEGMENTATION_METHOD}.train" / "manifest.json").is_file()
    assert (out / "leaderboard" / "index.html").is_file()
    assert (out / "leaderboard" / "tables" / "nyu@1.0.1" / "table-7.4.md").is_file()
    summary = json.loads((out / "reproduce-summary.json").read_text())
    assert summary["dataset"] == "nyu@1.0.1" and "total" in summary["timings_s"]

    # unchanged inputs: every step is skipped
    again = reproduce(out, dataset="nyu@1.0.0", store_root=official_layout_store, log=lambda line: None, skip=skip)
    assert sorted(again.skipped) == sorted(["protocol-splits", "baseline constant-structure",
                                            f"baseline {SEGMENTATION_METHOD}",
                                            f"segment training frames ({SEGMENTATION_METHOD})",
                                            "baseline constant-structure.segmentation"])

    # an output that no longer hashes to what was recorded is made again
    (out / "results" / "constant-structure.json").write_text("{}")
    third = reproduce(out, dataset="nyu@1.0.0", store_root=official_layout_store, log=lambda line: None, skip=skip)
    assert "baseline constant-structure" in third.timings
    # each invocation's wall and CPU time is kept: a run done in pieces has its total
    import nyud.reproduce as rp

    state = rp.State(out / rp.STATE_FILE)
    assert [r["steps_run"] for r in state.runs] == [5, 0, 1]
    redone = state.steps["baseline constant-structure"]["seconds"]
    assert state.runs[2]["wall_s"] >= redone - 0.1 and all(r["cpu_s"] > 0 for r in state.runs)
    assert state.runs[2]["steps_cpu_s"] == pytest.approx(state.steps["baseline constant-structure"]["cpu_seconds"], abs=0.06)
    assert state.runs[1]["steps_cpu_s"] == 0
    assert state.totals() == (pytest.approx(sum(r["wall_s"] for r in state.runs)),
                              pytest.approx(sum(r["cpu_s"] for r in state.runs)), 3)
    assert json.loads((out / "results" / "constant-structure.json").read_text())["method"] == "constant-structure"

    # a fresh reproduction finds the derived version and reuses it (nothing stored twice)
    fresh = reproduce(tmp_path / "out2", dataset="nyu@1.0.0", store_root=official_layout_store,
                      log=lambda line: None, skip=skip, methods=["constant-structure"])
    assert store.versions("nyu") == ["1.0.0", "1.0.1"] and fresh.failed == []


def test_cli_refuses_a_missing_dataset_version(tmp_path, capsys):
    code = main(["reproduce", "--dataset", "nope@1.0.0", "--store", str(tmp_path / "empty"),
                 "-o", str(tmp_path / "out")])
    assert code == 2 and "nope" in capsys.readouterr().err


def test_shape_benchmark_step_runs_the_preset_protocol_once(tmp_path, monkeypatch):
    """Figure 8.4's step: synth-shapes + shapes-benchmark with the preset's size, resumable."""
    import nyud.reproduce as rp

    calls = []

    def fake_cli(argv):
        calls.append(list(argv))
        out = Path(argv[argv.index("-o") + 1])
        out.mkdir(parents=True, exist_ok=True)
        (out / ("shapes.json" if argv[0] == "synth-shapes" else "figure-8.4.json")).write_text(" ".join(argv))

    monkeypatch.setattr(rp, "_cli", fake_cli)
    run = rp.Reproduction(tmp_path, workers=2)
    demo = PRESETS["demo"]
    rp.run_shapes_benchmark(run, rp.State(tmp_path / rp.STATE_FILE), per_shape=demo.shapes_per_shape,
                            protocol=demo.shapes_protocol)
    assert calls[0][:2] == ["synth-shapes", "-o"] and calls[0][-2:] == ["--per-shape", "1"]
    assert calls[1][0] == "shapes-benchmark" and calls[1][calls[1].index("--protocol") + 1] == "demo"
    assert (tmp_path / "results" / "figure-8.4" / "figure-8.4.json").is_file()
    again = rp.Reproduction(tmp_path, workers=2)
    rp.run_shapes_benchmark(again, rp.State(tmp_path / rp.STATE_FILE), per_shape=1, protocol="demo")
    assert len(calls) == 2 and again.skipped == ["synth-shapes", "shapes-benchmark"]
    rp.run_shapes_benchmark(again, rp.State(tmp_path / rp.STATE_FILE))          # the full 80 + 80
    assert calls[2][-2:] == ["--per-shape", "10"] and calls[3][calls[3].index("--protocol") + 1] == "full"


def test_too_few_scenes_for_the_protocol_splits_is_said_not_fatal(tmp_path):
    import nyud.reproduce as rp
    from nyud.store import DatasetStore

    with DatasetStore(tmp_path / "store").create("two", "1.0.0", names=("wall", "floor", "table", "cup"),
                                                 camera=None) as writer:
        fill_version(writer, n=4)               # two scenes: no scene-disjoint thirds possible
    run = rp.Reproduction(tmp_path / "out", store_root=tmp_path / "store", log=lambda line: None)
    assert rp.ensure_protocol_splits(run, rp.State(tmp_path / "state.json"), "two@1.0.0") == "two@1.0.0"
    assert "too few scenes" in run.notes[0] and DatasetStore(tmp_path / "store").versions("two") == ["1.0.0"]


def _square(x):
    return x * x


def test_run_jobs_reports_each_job_as_it_finishes():
    # reproduce records a baseline job the moment it finishes, so a stopped run resumes after it
    from nyud.parallel import run_jobs

    seen = []
    results = run_jobs(_square, [(i,) for i in range(5)], workers=2, processes=False,
                       on_result=lambda i, r: seen.append((i, r)))
    assert results == [0, 1, 4, 9, 16]
    assert sorted(seen) == [(i, i * i) for i in range(5)]


def _record_steps(path: str, who: str, count: int) -> None:
    import nyud.reproduce as rp

    state = rp.State(Path(path))
    state.begin_run(workers=1)
    for i in range(count):
        state.record(f"{who} {i}", rp.StepRecord(f"key-{who}-{i}", "out", 0.0, ""))
    state.end_run()


def test_concurrent_invocations_on_one_folder_keep_every_recorded_step(tmp_path):
    # e.g. `--methods` split over two machines of a cluster, one DIR: each write merges under a
    # lock, so neither drops the other's steps (before, the last writer's whole file won)
    import multiprocessing

    import nyud.reproduce as rp

    path = tmp_path / rp.STATE_FILE
    first = rp.State(path)                       # interleaved in one process: a stale in-memory copy
    first.begin_run(workers=1)
    first.record("a", rp.StepRecord("ka", "oa", 1.0, ""))
    second = rp.State(path)
    second.begin_run(workers=1)
    second.record("b", rp.StepRecord("kb", "ob", 2.0, ""))
    first.record("c", rp.StepRecord("kc", "oc", 3.0, ""))   # `first` never read "b"
    first.end_run()
    second.end_run()
    merged = rp.State(path)
    assert sorted(merged.steps) == ["a", "b", "c"] and merged.steps["b"]["key"] == "kb"
    assert [r["steps_run"] for r in merged.runs] == [2, 1] and len({r["id"] for r in merged.runs}) == 2

    ctx = multiprocessing.get_context("spawn")
    procs = [ctx.Process(target=_record_steps, args=(str(path), f"p{k}", 15)) for k in range(4)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(60)
    assert [p.exitcode for p in procs] == [0] * 4
    final = rp.State(path)
    assert len(final.steps) == 3 + 4 * 15 and len(final.runs) == 2 + 4
    assert sorted(r["steps_run"] for r in final.runs) == [1, 2, 15, 15, 15, 15]


def test_a_version_with_every_protocol_split_set_is_used_as_it_is(tmp_path):
    # a version `nyud reproduce --preset` built already has random_00..09 and thirds: no new patch
    import nyud.reproduce as rp
    from nyud.store import DatasetStore

    with DatasetStore(tmp_path / "store").create("full", "1.0.0", names=("wall", "floor", "table", "cup"),
                                                 camera=None) as writer:
        ids = fill_version(writer, n=4)
        half = {"train": ids[:2], "test": ids[2:]}
        writer.set_splits({"default": half, "thirds": {"train": ids[:1], "val": ids[1:2], "test": ids[2:]},
                           **{f"random_{i:02d}": half for i in range(10)}})
    run = rp.Reproduction(tmp_path / "out", store_root=tmp_path / "store", log=lambda line: None)
    assert rp.ensure_protocol_splits(run, rp.State(tmp_path / "state.json"), "full@1.0.0") == "full@1.0.0"
    assert run.notes == [] and DatasetStore(tmp_path / "store").versions("full") == ["1.0.0"]
    # fewer random splits than the protocol's ten (a demo-preset version): used, and said
    with DatasetStore(tmp_path / "store").create("few", "1.0.0", names=("wall", "floor", "table", "cup"),
                                                 camera=None) as writer:
        ids = fill_version(writer, n=4)
        half = {"train": ids[:2], "test": ids[2:]}
        writer.set_splits({"default": half, "thirds": {"train": ids[:1], "val": ids[1:2], "test": ids[2:]},
                           "random_00": half, "random_01": half})
    assert rp.ensure_protocol_splits(run, rp.State(tmp_path / "state.json"), "few@1.0.0") == "few@1.0.0"
    assert run.notes == ["few@1.0.0 has 2 of the protocol's 10 random_* split sets (random_00, random_01): "
                         "their tables average those 2, not the thesis's 10"]


def _first_plus(shared, i):
    return shared[0] + i


def test_run_jobs_sends_an_argument_every_job_shares_once():
    """An argument every job shares (here one list) is scattered once and the results are the
    plain calls' (a frame-parallel predict ships one model, not one per frame)."""
    from nyud.parallel import _scatter_shared, run_jobs

    shared = [10]
    assert run_jobs(_first_plus, [(shared, i) for i in range(4)], workers=1, processes=False) == [10, 11, 12, 13]

    class Client:                     # records what would be sent
        sent = []

        def scatter(self, value, broadcast, hash):
            self.sent.append(value)
            return f"future-{len(self.sent)}"

    holder = Client()                 # split.load: a new bound method per job, all equal
    jobs = _scatter_shared(Client(), [(shared, holder.scatter, i, "x") for i in range(3)])
    assert Client.sent == [shared, holder.scatter]             # the object and the equal bound methods, once
    assert jobs == [("future-1", "future-2", i, "x") for i in range(3)]


# -- --set, --split-sets and a lone job's workers -------------------------------------------------
from dataclasses import dataclass as _dataclass  # noqa: E402


@_dataclass(frozen=True)
class WorkersConfig:
    k: int = 1
    workers: int = 1


class WorkersStructure(ConstantStructure):
    """Like ConstantStructure, with a result-independent ``workers`` field; records the workers
    it was fitted with, so the test sees what reproduce gave it."""

    name = "workers-structure"
    Config = WorkersConfig

    def fit(self, train):
        self.value = 4
        self.fitted_with = self.config.workers

    def state(self):
        return {"value": self.value, "fitted_with": self.fitted_with}

    def set_state(self, state):
        self.value, self.fitted_with = state["value"], state["fitted_with"]


@pytest.mark.parametrize("argv, said", [
    (["--set", "nope-*:k=1"], "no registered baseline matches"),
    (["--set", "constant-structure:nokey=1"], "unknown config key"),
    (["--set", "constant-structure:k=abc"], "wrong type"),
    (["--set", "k=2"], "METHOD:KEY=VALUE"),
    (["--set", "constant-structure:k"], "METHOD:KEY=VALUE"),
    (["--split-sets", "rnd_*"], "matches none of the multi-split"),
])
def test_bad_set_or_split_sets_fail_before_any_work(tmp_path, monkeypatch, capsys, argv, said):
    monkeypatch.setattr(registry, "_targets", lambda: {"constant-structure": _Entry(ConstantStructure)})
    out = tmp_path / "out"
    code = main(["reproduce", "--preset", "demo", "-o", str(out), *argv])
    err = capsys.readouterr().err
    assert code == 2 and said in err and err.count("\n") == 1
    assert not out.exists()            # nothing made: no synthesis started


def test_overrides_split_sets_and_the_protocol_count_are_planned_and_said(monkeypatch):
    import nyud.reproduce as rp

    monkeypatch.setattr(registry, "_targets", lambda: {"constant-structure": _Entry(ConstantStructure),
                                                       "workers-structure": _Entry(WorkersStructure)})
    parsed = rp.parse_overrides(["*-structure:k=3", "constant-structure:k=2", "workers-structure:workers=2"],
                                registry.available())
    run = rp.Reproduction(Path("unused"), overrides=parsed, split_set_patterns=("random_0[01]",), log=lambda s: None)
    assert run.overrides_for("constant-structure") == (("k", "2"),)              # the last one given wins
    assert run.overrides_for("workers-structure") == (("k", "3"), ("workers", "2"))
    # execution-only keys are not protocol changes and stay out of the resume key
    assert rp.normalised_changes("workers-structure", (("k", "3"), ("workers", "2"))) == {"k": 3}
    assert rp.override_note("workers-structure", (("workers", "2"),)) == ""
    assert rp.override_note("constant-structure", (("k", "2"),)) == "reduced/changed: k=2 (protocol 1)"
    plain = Job("constant-structure", "structure", "default", "default")
    parts = {"step": "baseline", "method": plain.method}
    assert rp.job_key(parts, plain) == rp.hash_json(parts)                        # unchanged without --set
    assert rp.job_key(parts, Job("workers-structure", "structure", "default", "default",
                                 overrides=(("workers", "2"),))) == rp.hash_json(parts)
    assert rp.job_key(parts, Job("constant-structure", "structure", "default", "default",
                                 overrides=(("k", "2"),))) != rp.hash_json(parts)
    # file names: a job of the protocol keeps its slug; a changed one gets <slug>.set-<6 hex>,
    # the same for the same change however spelled, and for every split set of the method
    assert plain.slug == "constant-structure"
    assert Job("workers-structure", "structure", "default", "default", overrides=(("workers", "2"),)).slug \
        == "workers-structure"
    restated = Job("constant-structure", "structure", "default", "default", overrides=(("k", "1"),))
    assert restated.slug == "constant-structure" and rp.job_key(parts, restated) == rp.hash_json(parts)
    changed = Job("constant-structure", "structure", "default", "default", overrides=(("k", "2"),))
    assert re.fullmatch(r"constant-structure\.set-[0-9a-f]{6}", changed.slug)
    assert Job("constant-structure", "structure", "default", "default", overrides=(("k", "02"),)).slug == changed.slug
    assert Job("constant-structure", "structure", "default", "default", overrides=(("k", "3"),)).slug != changed.slug
    assert Job("constant-structure", "structure", "random_01", "random-60-40", overrides=(("k", "2"),)).slug \
        == f"constant-structure@random_01{changed.suffix}"
    # --split-sets narrows the multi-split protocol only, and the count of its split sets is kept
    half = {"train": [], "test": ["a"]}
    splits = {"default": half, **{f"random_{i:02d}": half for i in range(10)}}
    jobs, _ = plan_jobs([("semantic-rgbd-sift-crf", "semantic"), ("support-lp", "support")], splits,
                        split_set_patterns=run.split_set_patterns, overrides=run.overrides_for,
                        ran=run.split_sets_run)
    assert [(j.method, j.split_set) for j in jobs] == [("support-lp", "default"), ("semantic-rgbd-sift-crf", "random_00"),
                                                       ("semantic-rgbd-sift-crf", "random_01")]
    assert run.split_sets_run == {"random-60-40": {"split_sets": ["random_00", "random_01"], "of": 10, "methods": 1}}
    rp.say_split_sets(run)
    assert "2 of the dataset's 10 split sets run (random_00, random_01)" in run.notes[-1]
    assert "PARTIAL" in run.notes[-1]


def test_reproduce_set_marks_a_changed_protocol_and_a_lone_job_gets_the_workers(official_layout_store, tmp_path,
                                                                               monkeypatch):
    from nyud.baselines import artifacts

    monkeypatch.setattr(registry, "_targets", lambda: {"constant-structure": _Entry(ConstantStructure),
                                                       "workers-structure": _Entry(WorkersStructure)})
    out, lines = tmp_path / "out", []
    common = dict(dataset="nyu@1.0.0", store_root=official_layout_store, skip=("shapes-benchmark",), page=False)
    # a lone local job with --workers 2: its method is fitted with workers=2, the result is the
    # protocol's (workers is execution-only) and unchanged from one worker's
    from nyud.baselines import submission

    predicted_with, predict_split = [], submission.predict_split

    def recording_predict_split(model, split, *, workers=1, **kwargs):
        predicted_with.append(workers)   # the fixture's classes live here, not in spawned workers
        return predict_split(model, split, workers=1, **kwargs)

    monkeypatch.setattr(submission, "predict_split", recording_predict_split)
    run = reproduce(out, workers=2, methods=["workers-structure"], log=lines.append, **common)
    assert run.failed == [] and any("--set workers=2" in line for line in lines)
    assert predicted_with == [2]                                          # ... and predicted on them
    assert artifacts.load(out / "models" / "workers-structure.zip", expected=WorkersStructure).fitted_with == 2
    two = json.loads((out / "results" / "workers-structure.json").read_text())
    assert "protocol" not in two["config"] and two["config"]["workers"] == 2
    one_out = tmp_path / "one"
    reproduce(one_out, workers=1, methods=["workers-structure"], log=lambda s: None, **common)
    one = json.loads((one_out / "results" / "workers-structure.json").read_text())
    assert one["config"]["workers"] == 1 and one["metrics"] == two["metrics"] and predicted_with == [2, 1]
    # ... and a rerun with other workers does not run it again (not in the resume key)
    again = reproduce(out, workers=1, methods=["workers-structure"], log=lambda s: None, **common)
    assert "baseline workers-structure" in again.skipped

    # --set of a result-changing key: marked as a reduced/changed protocol everywhere, and under
    # its own file names: the protocol's model, submission and result are kept beside it
    protocol = reproduce(out, workers=1, methods=["constant-structure"], log=lambda s: None, **common)
    assert protocol.failed == []
    kept = {f: hash_tree(out / f) for f in ("models/constant-structure.zip", "submissions/constant-structure",
                                           "results/constant-structure.json")}
    lines.clear()
    changed = reproduce(out, workers=1, methods=["constant-structure"], log=lines.append,
                        overrides=["constant-*:k=2"], **common)
    assert changed.failed == []
    slug = Job("constant-structure", "structure", "default", "default", overrides=(("k", "2"),)).slug
    assert slug.startswith("constant-structure.set-")
    result = json.loads((out / "results" / f"{slug}.json").read_text())
    assert result["config"]["k"] == 2 and result["config"]["protocol"] == "reduced/changed: k=2 (protocol 1)"
    assert (out / "models" / f"{slug}.zip").is_file() and (out / "submissions" / slug / "manifest.json").is_file()
    assert {f: hash_tree(out / f) for f in kept} == kept                  # nothing of the protocol's replaced
    from nyud.leaderboard.store import ResultsStore

    with ResultsStore(out / "leaderboard.sqlite") as db:                 # both results are in the store
        configs = [r.config for r in db.results(method="constant-structure")]
    assert sorted(c.get("protocol", "") for c in configs) == ["", "reduced/changed: k=2 (protocol 1)"]
    state = json.loads((out / "reproduce-state.json").read_text())
    files = [f"models/{slug}.zip", f"submissions/{slug}", f"results/{slug}.json", f"logs/{slug}.log"]
    assert state["steps"][f"baseline {slug}"]["settings"] == {
        "set": {"k": "2"}, "reduced": "reduced/changed: k=2 (protocol 1)", "files": files}
    assert "settings" not in state["steps"]["baseline constant-structure"] or \
        not state["steps"]["baseline constant-structure"]["settings"]
    assert state["runs"][-1]["set"] == ["constant-*:k=2"]
    summary = json.loads((out / "reproduce-summary.json").read_text())
    assert summary["overrides"][f"baseline {slug}"]["set"] == {"k": "2"}
    assert any("REDUCED/CHANGED protocol" in line and f"{slug.removeprefix('constant-structure')}.*" in line
               for line in lines)
    assert any(f"own names: models/{slug}.zip" in line for line in lines)   # the log names what it wrote
    same = reproduce(out, workers=1, methods=["constant-structure"], log=lambda s: None,
                     overrides=["constant-structure:k=2"], **common)
    assert f"baseline {slug}" in same.skipped                             # same override: resumed
    plain = reproduce(out, workers=1, methods=["constant-structure"], log=lambda s: None, **common)
    assert "baseline constant-structure" in plain.skipped                 # the protocol's run: resumed too
    assert "protocol" not in json.loads((out / "results" / "constant-structure.json").read_text())["config"]


@_dataclass(frozen=True)
class CutConfig:
    cut: float = 0.5


class CutSegmentation(HalvesSegmentation):
    """The segmentation stand-in with a result-changing field: the column where the two regions meet."""

    Config = CutConfig

    def predict(self, frame, *, camera, regions=None):
        labels = np.ones(frame.depth.shape, np.uint16)
        labels[:, int(labels.shape[1] * self.config.cut):] = 2
        return FramePrediction(labels=labels)


def test_set_of_the_segmentation_method_gives_its_own_segmentation_columns(official_layout_store, tmp_path,
                                                                          monkeypatch):
    from nyud.baselines.segments import read_segments

    monkeypatch.setattr(registry, "_targets", lambda: {"constant-structure": _Entry(ConstantStructure),
                                                       SEGMENTATION_METHOD: _Entry(CutSegmentation)})
    out, lines = tmp_path / "out", []
    common = dict(dataset="nyu@1.0.0", store_root=official_layout_store, skip=("shapes-benchmark",), page=False)
    assert reproduce(out, log=lambda s: None, **common).failed == []
    kept = {f: hash_tree(out / f) for f in (f"submissions/{SEGMENTATION_METHOD}", f"submissions/{SEGMENTATION_METHOD}.train",
                                           "results/constant-structure.segmentation.json")}
    changed = reproduce(out, log=lines.append, overrides=[f"{SEGMENTATION_METHOD}:cut=0.25"], **common)
    assert changed.failed == []
    seg = Job(SEGMENTATION_METHOD, "instance", "default", "default", overrides=(("cut", "0.25"),)).slug
    on = Job("constant-structure", "structure", "default", "default", segmentation=SEGMENTATION_METHOD,
             segmentation_overrides=(("cut", "0.25"),))
    assert seg.startswith(f"{SEGMENTATION_METHOD}.set-") and on.segmentation_slug == seg
    assert on.slug.startswith("constant-structure.segmentation.set-") and on.suffix != seg[len(SEGMENTATION_METHOD):]
    # its own segmentation of the test and the training frames, with the override's regions
    for part in (seg, f"{seg}.train"):
        manifest = json.loads((out / "submissions" / part / "manifest.json").read_text())
        assert manifest["config"]["protocol"] == "reduced/changed: cut=0.25 (protocol 0.5)"
        first = read_segments(out / "submissions" / part, [manifest_frame(out / "submissions" / part)])
        (regions,) = first.values()
        assert (regions[:, : regions.shape[1] // 4] == 1).all() and (regions[:, regions.shape[1] // 4:] == 2).all()
    assert f"segment training frames ({seg})" in changed.timings
    # its own Segmentation-column result, marked: the structure method itself is the protocol's
    result = json.loads((out / "results" / f"{on.slug}.json").read_text())
    assert result["regions"] == "segmentation" and result["config"]["k"] == 1
    assert result["config"]["protocol"] == (f"reduced/changed: regions of {SEGMENTATION_METHOD} "
                                            "[cut=0.25 (protocol 0.5)]")
    assert {f: hash_tree(out / f) for f in kept} == kept              # the protocol's segmentation columns kept
    assert "baseline constant-structure" in changed.skipped            # on ground truth: not touched by the override
    state = json.loads((out / "reproduce-state.json").read_text())
    assert state["steps"][f"baseline {on.slug}"]["settings"]["segmentation_set"] == {SEGMENTATION_METHOD: {"cut": "0.25"}}
    assert any("Segmentation columns of Tables 7.3/7.4 run on this segmentation" in line for line in lines)
    again = reproduce(out, log=lambda s: None, overrides=[f"{SEGMENTATION_METHOD}:cut=.25"], **common)
    assert {f"baseline {seg}", f"segment training frames ({seg})", f"baseline {on.slug}"} <= set(again.skipped)


def manifest_frame(submission: Path) -> str:
    """One frame id of a submission folder (its first region map)."""
    return sorted(p.relative_to(submission).with_suffix("").as_posix() for p in submission.rglob("*.png"))[0]


def test_a_segmentation_manifest_that_is_not_json_is_named(tmp_path):
    from nyud.baselines.segments import segmentation_protocol
    from nyud.errors import InputFormatError

    (tmp_path / "seg").mkdir()
    assert segmentation_protocol(tmp_path / "seg") is None               # hand-made: no manifest, no mark
    (tmp_path / "seg" / "manifest.json").write_text("{not json")
    with pytest.raises(InputFormatError) as caught:
        segmentation_protocol(tmp_path / "seg")
    assert "manifest.json" in str(caught.value)
    # a frame without a map: one message naming the submission and the file (was a TypeError)
    from nyud.baselines.segments import read_segments
    from nyud.errors import UserError

    with pytest.raises(UserError) as missing:
        read_segments(tmp_path / "seg", ["bedroom_0001/1"])
    assert str(tmp_path / "seg") in str(missing.value) and "bedroom_0001/1.png" in str(missing.value)
